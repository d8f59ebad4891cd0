// A picture of a cloud: orthographic views from above and from the side,
// nearest point in front, drawn into an RGB image and saved as PNG. The PNG
// is written with uncompressed deflate blocks (valid PNG, no zlib needed).
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include <duet/perception/image.hpp>
#include <duet/perception/point_cloud.hpp>

namespace duet::perception {

/// Which way the view looks: from above (+z towards the viewer, x to the
/// right, y up the image) or from the side (from −y: x right, z up).
enum class ViewDirection { from_above, from_side };

/// Draws `cloud` into `image` (its size is kept) over the box [lo, hi],
/// each point a `dot_px` square, the nearest to the viewer in front;
/// painted points in their colour, the others in `unpainted` (so marked
/// points show as marked, not as black holes).
/// False (and nothing drawn) for an inconsistent cloud, an image size not
/// in 1 … 16384, a box that is not finite and of positive size, or a dot
/// not in 1 … 64 px; points outside the box are left out.
inline bool draw_cloud(const PointCloud& cloud, ViewDirection view, const Eigen::Vector3f& lo, const Eigen::Vector3f& hi,
                       int dot_px, Rgb8 background, Rgb8 unpainted, ImageRgb8& image) {
  if (!cloud.consistent() || image.width < 1 || image.height < 1 || image.width > 16384 || image.height > 16384 ||
      !lo.allFinite() || !hi.allFinite() || !(lo.array() < hi.array()).all() || dot_px < 1 || dot_px > 64)
    return false;
  image.pixels.assign(static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height), background);
  std::vector<float> nearest(image.pixels.size(), std::numeric_limits<float>::infinity());
  const int right = 0, up = view == ViewDirection::from_above ? 1 : 2, depth_axis = view == ViewDirection::from_above ? 2 : 1;
  // From above the viewer is at +z (nearest: the largest z); from the side at −y (nearest: the smallest y).
  const float toward_viewer = view == ViewDirection::from_above ? -1.0f : 1.0f;
  const float span_right = hi[right] - lo[right], span_up = hi[up] - lo[up];
  const float scale = std::min(static_cast<float>(image.width) / span_right, static_cast<float>(image.height) / span_up);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3f& p = cloud.points[i];
    if (!(p.array() >= lo.array()).all() || !(p.array() <= hi.array()).all()) continue;  // NaN too
    const int col = static_cast<int>((p[right] - lo[right]) * scale);
    const int row = image.height - 1 - static_cast<int>((p[up] - lo[up]) * scale);
    const float depth = toward_viewer * p[depth_axis];
    const Rgb8 colour = cloud.status[i] == PointStatus::painted ? cloud.colours[i] : unpainted;
    for (int r = row - dot_px / 2; r <= row + (dot_px - 1) / 2; ++r)
      for (int c = col - dot_px / 2; c <= col + (dot_px - 1) / 2; ++c) {
        if (r < 0 || r >= image.height || c < 0 || c >= image.width) continue;
        const std::size_t k = static_cast<std::size_t>(r) * static_cast<std::size_t>(image.width) +
                              static_cast<std::size_t>(c);
        if (depth < nearest[k]) {
          nearest[k] = depth;
          image.pixels[k] = colour;
        }
      }
  }
  return true;
}

namespace detail {

inline std::uint32_t crc32(const std::uint8_t* data, std::size_t n, std::uint32_t crc = 0) {
  static const std::array<std::uint32_t, 256> table = [] {
    std::array<std::uint32_t, 256> t{};
    for (std::uint32_t k = 0; k < 256; ++k) {
      std::uint32_t c = k;
      for (int b = 0; b < 8; ++b) c = (c & 1u) != 0 ? 0xedb88320u ^ (c >> 1) : c >> 1;
      t[k] = c;
    }
    return t;
  }();
  crc = ~crc;
  for (std::size_t i = 0; i < n; ++i) crc = table[(crc ^ data[i]) & 0xffu] ^ (crc >> 8);
  return ~crc;
}

inline void put32(std::vector<std::uint8_t>& out, std::uint32_t x) {
  for (int s = 24; s >= 0; s -= 8) out.push_back(static_cast<std::uint8_t>(x >> s));
}

inline void chunk(std::ofstream& file, const char (&type)[5], const std::vector<std::uint8_t>& data) {
  std::vector<std::uint8_t> bytes;
  put32(bytes, static_cast<std::uint32_t>(data.size()));
  bytes.insert(bytes.end(), type, type + 4);
  bytes.insert(bytes.end(), data.begin(), data.end());
  std::vector<std::uint8_t> crc;
  put32(crc, crc32(bytes.data() + 4, bytes.size() - 4));
  file.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  file.write(reinterpret_cast<const char*>(crc.data()), 4);
}

}  // namespace detail

/// Saves `image` as an 8-bit RGB PNG. False when it cannot be written.
inline bool write_png(const std::string& path, const ImageRgb8& image) {
  if (!image.consistent()) return false;
  std::ofstream file(path, std::ios::binary);
  if (!file) return false;
  const std::uint8_t signature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  file.write(reinterpret_cast<const char*>(signature), 8);
  std::vector<std::uint8_t> header;
  detail::put32(header, static_cast<std::uint32_t>(image.width));
  detail::put32(header, static_cast<std::uint32_t>(image.height));
  header.insert(header.end(), {8, 2, 0, 0, 0});  // 8 bits, RGB, deflate, no filter choice, no interlace
  detail::chunk(file, "IHDR", header);
  // The scanlines, each after its filter byte (0: none) …
  std::vector<std::uint8_t> raw;
  raw.reserve(image.pixels.size() * 3 + static_cast<std::size_t>(image.height));
  for (int row = 0; row < image.height; ++row) {
    raw.push_back(0);
    for (int col = 0; col < image.width; ++col) {
      const Rgb8& p = image.at(col, row);
      raw.insert(raw.end(), {p.r, p.g, p.b});
    }
  }
  // … in a zlib stream of stored deflate blocks (at most 65535 bytes each).
  std::vector<std::uint8_t> z = {0x78, 0x01};
  for (std::size_t at = 0; at < raw.size() || at == 0;) {
    const std::size_t n = std::min<std::size_t>(65535, raw.size() - at);
    const bool last = at + n == raw.size();
    z.push_back(last ? 1 : 0);
    z.insert(z.end(), {static_cast<std::uint8_t>(n), static_cast<std::uint8_t>(n >> 8),
                       static_cast<std::uint8_t>(~n), static_cast<std::uint8_t>(~n >> 8)});
    z.insert(z.end(), raw.begin() + static_cast<std::ptrdiff_t>(at), raw.begin() + static_cast<std::ptrdiff_t>(at + n));
    at += n;
    if (last) break;
  }
  std::uint32_t a = 1, b = 0;  // Adler-32 of the uncompressed bytes
  for (std::uint8_t x : raw) {
    a = (a + x) % 65521u;
    b = (b + a) % 65521u;
  }
  detail::put32(z, (b << 16) | a);
  detail::chunk(file, "IDAT", z);
  detail::chunk(file, "IEND", {});
  return static_cast<bool>(file);
}

}  // namespace duet::perception
