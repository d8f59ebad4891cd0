#pragma once
/// @file
/// The wire codec of point clouds (issue 13, "Transport"): positions on a
/// grid fine enough that every decoded point is within `max_error_m`
/// (Euclidean) of its original, delta-coded in the cloud's own order,
/// colours (optionally quantised) and status, split into byte planes and
/// compressed with libzstd. Decoding gives the points back in the order they
/// were encoded: point i of the decoded cloud is point i of the original.
///
/// Format, version 1 (all integers little-endian):
///
///     offset size  header (84 bytes)
///      0      4    magic "DPCC"
///      4      1    version (1)
///      5      1    colour bits per channel, 1..8 (8: lossless)
///      6      6    reserved, zero
///     12      8    capture time [ns] (int64)
///     20      8    point count n (uint64)
///     28      8    grid step [m] (float64)
///     36     24    grid origin x, y, z [m] (float64 each)
///     60     16    reserved, zero
///     76      4    payload size [bytes] (uint32)
///     80      4    FNV-1a (32 bit) of bytes 0..79
///     84      …    payload: one zstd frame (with zstd's content checksum)
///
/// The payload decompresses to ceil(n / 32768) blocks of up to 32768 points,
/// each: 3 bytes k_x, k_y, k_z (1..4, the bytes per position code), a zero
/// byte, 3 uint32 escape counts; then per axis k planes of m bytes (plane j
/// holds byte j of each point's code), then per axis its escapes (uint32
/// each); then 3 planes of colour codes (g, r − g, b − g of the deltas of
/// the quantised channels, mod 256) and a plane of status bytes. A position
/// code is zigzag(q_i − q_{i−1}) for the point's grid index q (q_{−1} = 0,
/// carried across blocks); with k < 4 the code 2^(8k) − 1 means "the next
/// escape holds it".
///
/// Error bound: a point p is stored as q = round((p − origin) / step); it
/// decodes to float(origin + q·step). The step is
/// 2·max_error/√3 minus the spacing of floats at the cloud's largest
/// coordinate, so rounding to the grid (≤ step/2 per axis) and back to
/// float stay within max_error in Euclidean norm.
///
/// Colours with b < 8 bits: c → round(c / 2^(8−b)), back min(code·2^(8−b), 255):
/// an error of at most 2^(7−b) per channel (b = 6: ±2, b = 5: ±4).

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <expected>
#include <limits>
#include <memory>
#include <new>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <zstd.h>
#include <zstd_errors.h>

#include <duet/core/input_error.hpp>
#include <duet/perception/point_cloud.hpp>

namespace duet::perception {

/// The most points a cloud may have on the wire (and InputError's int index can name).
inline constexpr std::size_t cloud_codec_max_points = std::size_t{1} << 26;
/// decode_cloud's default limit: 8 M points (two of the largest scans we send).
inline constexpr std::size_t cloud_codec_default_max_points = std::size_t{1} << 23;
inline constexpr std::size_t cloud_codec_header_size = 84;
inline constexpr std::uint8_t cloud_codec_version = 1;

struct CloudCodecConfig {
  double max_error_m = 0.001;  ///< the largest Euclidean position error [m], in [1e-6, 1]
  int colour_bits = 8;         ///< bits kept per colour channel, 1..8 (8: lossless)
  int zstd_level = 1;          ///< zstd's compression level (negative: faster, larger)
  std::size_t max_points = cloud_codec_default_max_points;  ///< encode refuses larger clouds, ≤ cloud_codec_max_points

  static std::expected<CloudCodecConfig, InputError> create(const CloudCodecConfig& c) {
    if (!std::isfinite(c.max_error_m)) return std::unexpected(InputError{InputErrorCode::not_finite, "max_error_m"});
    if (c.max_error_m < 1e-6 || c.max_error_m > 1.0)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "max_error_m"});
    if (c.colour_bits < 1 || c.colour_bits > 8)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "colour_bits"});
    if (c.zstd_level < ZSTD_minCLevel() || c.zstd_level > ZSTD_maxCLevel())
      return std::unexpected(InputError{InputErrorCode::out_of_range, "zstd_level"});
    if (c.max_points < 1 || c.max_points > cloud_codec_max_points)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "max_points"});
    return c;
  }
};

enum class CloudDecodeErrorCode {
  truncated,            ///< the bytes end before the header or the payload it declares
  bad_magic,            ///< not a duet cloud
  unsupported_version,  ///< a version this decoder does not know
  header_checksum,      ///< the header's checksum does not match
  bad_header,           ///< a header field out of its range (checksum right: an encoder's bug)
  too_many_points,      ///< more points than the caller accepts
  trailing_bytes,       ///< bytes after the payload the header declares
  payload_checksum,     ///< zstd's checksum of the payload does not match
  corrupt,              ///< the payload does not decode to the points the header declares
};

constexpr std::string_view to_string(CloudDecodeErrorCode code) noexcept {
  switch (code) {
    case CloudDecodeErrorCode::truncated: return "truncated";
    case CloudDecodeErrorCode::bad_magic: return "bad magic";
    case CloudDecodeErrorCode::unsupported_version: return "unsupported version";
    case CloudDecodeErrorCode::header_checksum: return "header checksum mismatch";
    case CloudDecodeErrorCode::bad_header: return "bad header";
    case CloudDecodeErrorCode::too_many_points: return "too many points";
    case CloudDecodeErrorCode::trailing_bytes: return "trailing bytes";
    case CloudDecodeErrorCode::payload_checksum: return "payload checksum mismatch";
    case CloudDecodeErrorCode::corrupt: return "corrupt";
  }
  return "unknown";
}

struct CloudDecodeError {
  CloudDecodeErrorCode code;
  std::size_t offset;       ///< the byte of the input the problem was found at
  const char* detail = "";  ///< what is wrong, a static string

  /// "cloud decode: truncated at byte 40: the header needs 84 bytes".
  [[nodiscard]] std::string what() const {
    std::string out = "cloud decode: ";
    out += to_string(code);
    out += " at byte ";
    out += std::to_string(offset);
    if (detail != nullptr && *detail != '\0') {
      out += ": ";
      out += detail;
    }
    return out;
  }
};

namespace detail::cloud_codec {

inline constexpr std::uint8_t magic[4] = {'D', 'P', 'C', 'C'};
inline constexpr std::size_t block_points = 32768;
inline constexpr std::size_t block_header_size = 16;
/// The largest block's bytes: 16 header, 12 position planes, 3 colour, 1 status per point.
inline constexpr std::size_t max_block_size = block_header_size + block_points * 16;
/// The fewest payload bytes a point decompresses from, at zstd's best ratio
/// (a 3-byte RLE block header + 1 byte for 128 KiB): 7 bytes per point
/// (3 position, 3 colour, 1 status) from 7 / 32768 bytes.
inline constexpr std::size_t min_bytes_per_point = 7;
inline constexpr std::size_t zstd_max_ratio = 32768;
inline constexpr int window_log_max = 21;
inline constexpr double max_abs_coordinate_m = 1e6;
inline constexpr std::int64_t max_grid_index = (std::int64_t{1} << 31) - 2;

inline std::uint32_t fnv1a(std::span<const std::uint8_t> bytes) noexcept {
  std::uint32_t h = 2166136261u;
  for (std::uint8_t b : bytes) h = (h ^ b) * 16777619u;
  return h;
}

inline void put_u32(std::uint8_t* p, std::uint32_t v) noexcept {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
inline void put_u64(std::uint8_t* p, std::uint64_t v) noexcept {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
inline std::uint32_t get_u32(const std::uint8_t* p) noexcept {
  std::uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= std::uint32_t{p[i]} << (8 * i);
  return v;
}
inline std::uint64_t get_u64(const std::uint8_t* p) noexcept {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= std::uint64_t{p[i]} << (8 * i);
  return v;
}

inline std::uint32_t zigzag(std::int32_t d) noexcept {
  return (static_cast<std::uint32_t>(d) << 1) ^ static_cast<std::uint32_t>(d >> 31);
}
inline std::uint32_t unzigzag(std::uint32_t z) noexcept { return (z >> 1) ^ (0u - (z & 1u)); }

inline std::uint32_t escape_marker(int k) noexcept { return (std::uint32_t{1} << (8 * k)) - 1u; }

struct CCtxFree {
  void operator()(ZSTD_CCtx* c) const noexcept { ZSTD_freeCCtx(c); }
};
struct DCtxFree {
  void operator()(ZSTD_DCtx* d) const noexcept { ZSTD_freeDCtx(d); }
};

/// What the codec reuses from one call to the next on a thread: zstd's
/// contexts, the uncompressed payload, the encoder's codes and the cloud the
/// decoder fills before it is swapped into the caller's (so a decoder called
/// again and again allocates nothing once its buffers are large enough).
/// Buffers only grow: a thread keeps about 16 bytes a point of its largest
/// cloud, twice.
struct Workspace {
  std::unique_ptr<ZSTD_CCtx, CCtxFree> cctx;
  std::unique_ptr<ZSTD_DCtx, DCtxFree> dctx;
  std::vector<std::uint8_t> raw;         ///< the payload, uncompressed
  std::vector<std::uint8_t> compressed;  ///< the payload, compressed (encoder)
  std::vector<std::uint32_t> codes;      ///< one block's position codes, axis by axis (encoder)
  std::vector<std::int32_t> grid;        ///< one block's grid indices on one axis (encoder)
  PointCloud cloud;                      ///< the decoder's result until it is swapped into `out`
};

inline Workspace& workspace() {
  static thread_local Workspace w;
  return w;
}

/// Grows `v` to at least `size` elements (never shrinks: its contents are scratch).
template <class T>
void grow(std::vector<T>& v, std::size_t size) {
  if (v.size() < size) v.resize(size);
}

}  // namespace detail::cloud_codec

/// Replaces `out` with `cloud` on the wire, stamped with `capture_time_ns`.
/// Errors (InputError, `out` unchanged): an inconsistent cloud (wrong_size),
/// more points than config.max_points (out_of_range), a non-finite point
/// (not_finite, index named), a coordinate beyond ±1e6 m, an extent of more
/// than 2^31 grid steps, or a coordinate where floats are coarser than the
/// error bound allows (out_of_range, index named). Only std::bad_alloc can
/// leave `out` half written. The thread's workspace (zstd's context, the
/// uncompressed payload) is reused from call to call.
inline std::expected<void, InputError> encode_cloud(const PointCloud& cloud, std::int64_t capture_time_ns,
                                                    const CloudCodecConfig& config, std::vector<std::uint8_t>& out) {
  namespace cc = detail::cloud_codec;
  if (!cloud.consistent()) return std::unexpected(InputError{InputErrorCode::wrong_size, "cloud"});
  const std::size_t n = cloud.size();
  if (n > config.max_points || n > cloud_codec_max_points)
    return std::unexpected(InputError{InputErrorCode::out_of_range, "cloud"});
  if (auto valid = CloudCodecConfig::create(config); !valid) return std::unexpected(valid.error());

  const auto index_of = [&](auto&& pred) {
    for (std::size_t i = 0; i < n; ++i)
      if (pred(cloud.points[i])) return static_cast<int>(i);
    return -1;
  };
  // The grid: its origin at the cloud's lower corner, its step from the bound.
  // One branch-free pass: a non-finite coordinate fails `|x| <= FLT_MAX`.
  const Eigen::Vector3f* pts = cloud.points.data();
  float lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
  bool finite = true;
  if (n > 0) {
    for (int a = 0; a < 3; ++a) lo[a] = hi[a] = pts[0][a];
  }
  for (std::size_t i = 0; i < n; ++i) {
    for (int a = 0; a < 3; ++a) {
      const float v = pts[i][a];
      finite &= std::abs(v) <= std::numeric_limits<float>::max();
      lo[a] = v < lo[a] ? v : lo[a];
      hi[a] = v > hi[a] ? v : hi[a];
    }
  }
  if (!finite) {
    return std::unexpected(InputError{InputErrorCode::not_finite, "cloud.points", index_of([](const Eigen::Vector3f& p) {
                                        return !std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z());
                                      })});
  }
  double max_abs = 0.0;
  for (int a = 0; a < 3; ++a) max_abs = std::max({max_abs, double{std::abs(lo[a])}, double{std::abs(hi[a])}});
  if (max_abs > cc::max_abs_coordinate_m) {
    return std::unexpected(InputError{InputErrorCode::out_of_range, "cloud.points", index_of([](const Eigen::Vector3f& p) {
                                        return p.cwiseAbs().maxCoeff() > cc::max_abs_coordinate_m;
                                      })});
  }
  // Per axis: ≤ step/2 to the grid, ≤ half a float spacing back to float
  // (≤ margin/2); √3 of that in Euclidean norm, with a little slack for the
  // arithmetic in double.
  const double margin = std::ldexp(max_abs + 2.0, -23);
  const double step = (2.0 * config.max_error_m / std::sqrt(3.0) - margin) * (1.0 - 1e-5);
  if (step < 1e-3 * config.max_error_m) {
    return std::unexpected(InputError{InputErrorCode::out_of_range, "cloud.points", index_of([&](const Eigen::Vector3f& p) {
                                        return p.cwiseAbs().maxCoeff() == static_cast<float>(max_abs);
                                      })});
  }
  const double inv_step = 1.0 / step;
  const double origin[3] = {double{lo[0]}, double{lo[1]}, double{lo[2]}};
  for (int a = 0; a < 3; ++a) {
    if ((double{hi[a]} - origin[a]) * inv_step + 0.5 >= static_cast<double>(cc::max_grid_index)) {
      return std::unexpected(InputError{InputErrorCode::out_of_range, "cloud.points",
                                        index_of([&](const Eigen::Vector3f& p) { return p[a] == hi[a]; })});
    }
  }

  // Every refusal is above: from here on only an allocation failure can stop the encoder.
  cc::Workspace& ws = cc::workspace();
  if (!ws.cctx) ws.cctx.reset(ZSTD_createCCtx());
  if (!ws.cctx) throw std::bad_alloc();
  ZSTD_CCtx* cctx = ws.cctx.get();
  ZSTD_CCtx_reset(cctx, ZSTD_reset_session_and_parameters);
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_compressionLevel, config.zstd_level);
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_windowLog, cc::window_log_max);
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_checksumFlag, 1);
  // zstd ≥ 1.5 stores literals raw at negative levels; ours are the entropy
  // of the cloud, so keep Huffman on them (ZSTD_c_literalCompressionMode =
  // ZSTD_ps_enable, an experimental parameter: a library without it refuses
  // it and the frame is merely larger).
  if (config.zstd_level < 0) ZSTD_CCtx_setParameter(cctx, ZSTD_c_experimentalParam5, 1);

  const std::size_t blocks = (n + cc::block_points - 1) / cc::block_points;
  cc::grow(ws.raw, blocks * cc::block_header_size + 16 * n);
  cc::grow(ws.codes, 3 * cc::block_points);
  const int shift = 8 - config.colour_bits;
  cc::grow(ws.grid, cc::block_points);
  std::uint32_t* const codes = ws.codes.data();
  std::int32_t* const grid = ws.grid.data();
  std::uint8_t* w = ws.raw.data();
  std::int32_t q_prev[3] = {0, 0, 0};
  std::uint8_t c_prev[3] = {0, 0, 0};
  for (std::size_t first = 0; first < n; first += cc::block_points) {
    const std::size_t m = std::min(cc::block_points, n - first);
    const Eigen::Vector3f* p = pts + first;
    // Position codes and, per axis, how many need 1, 2, 3 bytes or more.
    std::size_t at_least[3][3] = {};
    for (int a = 0; a < 3; ++a) {
      std::uint32_t* z = codes + static_cast<std::size_t>(a) * m;
      const double o = origin[a];
      // Three loops the compiler can vectorise: grid indices, their zigzagged deltas, the counts.
      for (std::size_t i = 0; i < m; ++i) grid[i] = static_cast<std::int32_t>((double{p[i][a]} - o) * inv_step + 0.5);
      z[0] = cc::zigzag(grid[0] - q_prev[a]);
      for (std::size_t i = 1; i < m; ++i) z[i] = cc::zigzag(grid[i] - grid[i - 1]);
      const std::int32_t prev = grid[m - 1];
      std::uint32_t n1 = 0, n2 = 0, n3 = 0;  // m ≤ 32768
      for (std::size_t i = 0; i < m; ++i) {
        n1 += z[i] >= 0xFFu;
        n2 += z[i] >= 0xFFFFu;
        n3 += z[i] >= 0xFFFFFFu;
      }
      q_prev[a] = prev;
      at_least[a][0] = n1;
      at_least[a][1] = n2;
      at_least[a][2] = n3;
    }
    int k[3];
    std::uint32_t escapes[3];
    for (int a = 0; a < 3; ++a) {
      k[a] = 4;
      escapes[a] = 0;
      std::size_t best = 4 * m;
      for (int kk = 1; kk <= 3; ++kk) {
        const std::size_t cost = static_cast<std::size_t>(kk) * m + 4 * at_least[a][kk - 1];
        if (cost < best) {
          best = cost;
          k[a] = kk;
          escapes[a] = static_cast<std::uint32_t>(at_least[a][kk - 1]);
        }
      }
      w[a] = static_cast<std::uint8_t>(k[a]);
      cc::put_u32(w + 4 + 4 * a, escapes[a]);
    }
    w[3] = 0;
    w += cc::block_header_size;
    std::uint8_t* esc = w;  // the escapes follow all position planes
    for (int a = 0; a < 3; ++a) esc += static_cast<std::size_t>(k[a]) * m;
    for (int a = 0; a < 3; ++a) {
      const std::uint32_t* z = codes + static_cast<std::size_t>(a) * m;
      const int ka = k[a];
      const std::uint32_t marker = ka < 4 ? cc::escape_marker(ka) : 0xFFFFFFFFu;
      // Planes first (loops without branches), then the rare escapes.
      if (ka == 1) {
        for (std::size_t i = 0; i < m; ++i) w[i] = static_cast<std::uint8_t>(std::min(z[i], 0xFFu));
      } else {
        for (int j = 0; j < ka; ++j) {
          std::uint8_t* plane = w + static_cast<std::size_t>(j) * m;
          for (std::size_t i = 0; i < m; ++i) plane[i] = static_cast<std::uint8_t>(std::min(z[i], marker) >> (8 * j));
        }
      }
      if (escapes[a] > 0) {
        // Without a branch: every code is written, only escapes advance. The
        // 4 bytes past the last escape are the next axis' escapes or the
        // colour planes, both written after this.
        for (std::size_t i = 0; i < m; ++i) {
          cc::put_u32(esc, z[i]);
          esc += 4 * std::size_t{z[i] >= marker};
        }
      }
      w += static_cast<std::size_t>(ka) * m;
    }
    w = esc;
    std::uint8_t* g_plane = w;
    std::uint8_t* r_plane = w + m;
    std::uint8_t* b_plane = w + 2 * m;
    const Rgb8* colours = cloud.colours.data() + first;
    unsigned pr = c_prev[0], pg = c_prev[1], pb = c_prev[2];
    const unsigned half = (1u << shift) >> 1;
    for (std::size_t i = 0; i < m; ++i) {
      const Rgb8 c = colours[i];
      // A channel's code: round(c / 2^shift), 0..2^(8 − shift).
      const unsigned r = (c.r + half) >> shift, g = (c.g + half) >> shift, b = (c.b + half) >> shift;
      const unsigned dg = g - pg;
      g_plane[i] = static_cast<std::uint8_t>(dg);
      r_plane[i] = static_cast<std::uint8_t>(r - pr - dg);
      b_plane[i] = static_cast<std::uint8_t>(b - pb - dg);
      pr = r;
      pg = g;
      pb = b;
    }
    c_prev[0] = static_cast<std::uint8_t>(pr);
    c_prev[1] = static_cast<std::uint8_t>(pg);
    c_prev[2] = static_cast<std::uint8_t>(pb);
    w += 3 * m;
    std::memcpy(w, cloud.status.data() + first, m);
    w += m;
  }
  const auto raw_size = static_cast<std::size_t>(w - ws.raw.data());
  cc::grow(ws.compressed, ZSTD_compressBound(raw_size));
  const std::size_t payload = ZSTD_compress2(cctx, ws.compressed.data(), ws.compressed.size(), ws.raw.data(), raw_size);
  if (ZSTD_isError(payload)) throw std::bad_alloc();  // only memory can fail once the parameters are valid

  // 16 bytes a point at most, and zstd's bound adds < 1 %: the size fits its field.
  static_assert(cloud_codec_max_points * 17 < 0xFFFFFFFFu);
  std::uint8_t h[cloud_codec_header_size] = {};
  std::memcpy(h, cc::magic, 4);
  h[4] = cloud_codec_version;
  h[5] = static_cast<std::uint8_t>(config.colour_bits);
  cc::put_u64(h + 12, static_cast<std::uint64_t>(capture_time_ns));
  cc::put_u64(h + 20, n);
  cc::put_u64(h + 28, std::bit_cast<std::uint64_t>(step));
  for (int a = 0; a < 3; ++a) cc::put_u64(h + 36 + 8 * a, std::bit_cast<std::uint64_t>(origin[a]));
  cc::put_u32(h + 76, static_cast<std::uint32_t>(payload));
  cc::put_u32(h + 80, cc::fnv1a(std::span<const std::uint8_t>(h, 80)));
  out.assign(h, h + cloud_codec_header_size);  // `out`'s capacity reused
  out.insert(out.end(), ws.compressed.data(), ws.compressed.data() + payload);
  return {};
}

/// Replaces `out` with the cloud in `bytes` and returns its capture time
/// [ns]. Any input gives either a cloud of the size its (checksummed) header
/// declares or a typed error naming the byte it was found at; `out` is
/// unchanged on error. Nothing is allocated before the header's sizes are
/// bounded: by `max_points`, and by zstd's best ratio applied to the payload's
/// size (a decompression bomb is `corrupt`). The payload is decompressed and
/// its checksum checked before any point is decoded; the points are decoded
/// into the thread's workspace and swapped into `out` (so `out`'s old
/// buffers are reused by the next call).
inline std::expected<std::int64_t, CloudDecodeError> decode_cloud(std::span<const std::uint8_t> bytes, PointCloud& out,
                                                                  std::size_t max_points = cloud_codec_default_max_points) {
  namespace cc = detail::cloud_codec;
  using Code = CloudDecodeErrorCode;
  const auto fail = [](Code code, std::size_t offset, const char* what) {
    return std::unexpected(CloudDecodeError{code, offset, what});
  };
  const std::uint8_t* h = bytes.data();
  if (bytes.size() < 4) return fail(Code::truncated, bytes.size(), "the header needs 84 bytes");
  if (std::memcmp(h, cc::magic, 4) != 0) return fail(Code::bad_magic, 0, "not \"DPCC\"");
  if (bytes.size() < 5) return fail(Code::truncated, bytes.size(), "the header needs 84 bytes");
  if (h[4] != cloud_codec_version) return fail(Code::unsupported_version, 4, "this decoder reads version 1");
  if (bytes.size() < cloud_codec_header_size) return fail(Code::truncated, bytes.size(), "the header needs 84 bytes");
  if (cc::get_u32(h + 80) != cc::fnv1a(bytes.first(80))) return fail(Code::header_checksum, 80, "of bytes 0..79");

  const int colour_bits = h[5];
  if (colour_bits < 1 || colour_bits > 8) return fail(Code::bad_header, 5, "colour bits not in 1..8");
  for (std::size_t i = 6; i < 76; i = i == 11 ? 60 : i + 1)
    if (h[i] != 0) return fail(Code::bad_header, i, "reserved byte not zero");
  const auto stamp = static_cast<std::int64_t>(cc::get_u64(h + 12));
  const std::uint64_t n64 = cc::get_u64(h + 20);
  if (n64 > max_points || n64 > cloud_codec_max_points) return fail(Code::too_many_points, 20, "more points than allowed");
  const auto n = static_cast<std::size_t>(n64);
  const double step = std::bit_cast<double>(cc::get_u64(h + 28));
  if (!(step >= 1e-9 && step <= 2.0)) return fail(Code::bad_header, 28, "grid step not in [1e-9, 2] m");
  double origin[3];
  for (int a = 0; a < 3; ++a) {
    origin[a] = std::bit_cast<double>(cc::get_u64(h + 36 + 8 * a));
    if (!(std::abs(origin[a]) <= cc::max_abs_coordinate_m))
      return fail(Code::bad_header, static_cast<std::size_t>(36 + 8 * a), "grid origin not within 1e6 m");
  }
  const std::size_t payload = cc::get_u32(h + 76);
  const std::size_t have = bytes.size() - cloud_codec_header_size;
  if (have < payload) return fail(Code::truncated, bytes.size(), "before the end of the payload the header declares");
  if (have > payload) return fail(Code::trailing_bytes, cloud_codec_header_size + payload, "after the payload");
  if (n * cc::min_bytes_per_point > payload * cc::zstd_max_ratio)
    return fail(Code::corrupt, 20, "more points than the payload can hold (a decompression bomb)");

  // The payload: exactly one zstd frame, decompressed whole (at most the
  // largest blocks n points can have), its checksum checked.
  const std::uint8_t* src = h + cloud_codec_header_size;
  const std::size_t frame = ZSTD_findFrameCompressedSize(src, payload);
  if (ZSTD_isError(frame)) return fail(Code::corrupt, cloud_codec_header_size, ZSTD_getErrorName(frame));
  if (frame != payload) return fail(Code::corrupt, cloud_codec_header_size + frame, "bytes after the payload's frame");
  const std::size_t blocks = (n + cc::block_points - 1) / cc::block_points;
  const std::size_t raw_max = blocks * cc::block_header_size + 16 * n;
  const unsigned long long content = ZSTD_getFrameContentSize(src, payload);
  if (content != ZSTD_CONTENTSIZE_UNKNOWN && (content == ZSTD_CONTENTSIZE_ERROR || content > raw_max))
    return fail(Code::corrupt, cloud_codec_header_size, "the payload holds more than its points");
  cc::Workspace& ws = cc::workspace();
  if (!ws.dctx) ws.dctx.reset(ZSTD_createDCtx());
  if (!ws.dctx) throw std::bad_alloc();
  ZSTD_DCtx_reset(ws.dctx.get(), ZSTD_reset_session_and_parameters);
  ZSTD_DCtx_setParameter(ws.dctx.get(), ZSTD_d_windowLogMax, cc::window_log_max);
  cc::grow(ws.raw, std::max<std::size_t>(raw_max, 1));
  const std::size_t raw_size = ZSTD_decompressDCtx(ws.dctx.get(), ws.raw.data(), raw_max, src, payload);
  if (ZSTD_isError(raw_size)) {
    switch (ZSTD_getErrorCode(raw_size)) {
      case ZSTD_error_checksum_wrong: return fail(Code::payload_checksum, bytes.size(), "zstd's content checksum");
      case ZSTD_error_dstSize_tooSmall: return fail(Code::corrupt, cloud_codec_header_size, "the payload holds more than its points");
      default: return fail(Code::corrupt, cloud_codec_header_size, ZSTD_getErrorName(raw_size));
    }
  }
  // Offsets of problems in the decompressed payload are reported at the payload's start.
  const std::size_t at = cloud_codec_header_size;

  PointCloud& decoded = ws.cloud;
  decoded.points.resize(n);
  decoded.colours.resize(n);
  decoded.status.resize(n);
  const int shift = 8 - colour_bits;
  const unsigned max_colour_code = 1u << colour_bits;  // codes run 0..2^bits (checked for bits < 8)
  std::uint32_t q[3] = {0, 0, 0};
  std::uint8_t c[3] = {0, 0, 0};
  const std::uint8_t* rd = ws.raw.data();
  const std::uint8_t* const end = rd + raw_size;
  for (std::size_t first = 0; first < n; first += cc::block_points) {
    const std::size_t m = std::min(cc::block_points, n - first);
    if (static_cast<std::size_t>(end - rd) < cc::block_header_size) return fail(Code::corrupt, at, "the payload ends before its points");
    int k[3];
    std::uint32_t escapes[3];
    std::size_t size = 0;
    for (int a = 0; a < 3; ++a) {
      k[a] = rd[a];
      escapes[a] = cc::get_u32(rd + 4 + 4 * a);
      if (k[a] < 1 || k[a] > 4) return fail(Code::corrupt, at, "a block's bytes per position code not in 1..4");
      if (escapes[a] > (k[a] == 4 ? 0 : m)) return fail(Code::corrupt, at, "a block's escape count out of range");
      size += static_cast<std::size_t>(k[a]) * m + 4 * std::size_t{escapes[a]};
    }
    if (rd[3] != 0) return fail(Code::corrupt, at, "a block's reserved byte not zero");
    rd += cc::block_header_size;
    size += 4 * m;
    if (static_cast<std::size_t>(end - rd) < size) return fail(Code::corrupt, at, "the payload ends before its points");

    const std::uint8_t* planes[3];
    const std::uint8_t* esc[3];
    for (int a = 0; a < 3; ++a) {
      planes[a] = rd;
      rd += static_cast<std::size_t>(k[a]) * m;
    }
    for (int a = 0; a < 3; ++a) {
      esc[a] = rd;
      rd += 4 * std::size_t{escapes[a]};
    }
    const std::uint8_t* g_plane = rd;
    const std::uint8_t* r_plane = rd + m;
    const std::uint8_t* b_plane = rd + 2 * m;
    const std::uint8_t* s_plane = rd + 3 * m;
    rd += 4 * m;

    Eigen::Vector3f* pts = decoded.points.data() + first;
    if (k[0] == 1 && k[1] == 1 && k[2] == 1) {
      // The common case: one byte a code on every axis, all three axes in one pass over the points.
      const std::uint8_t *ex = esc[0], *ey = esc[1], *ez = esc[2];
      const std::uint8_t* const ex_end = ex + 4 * std::size_t{escapes[0]};
      const std::uint8_t* const ey_end = ey + 4 * std::size_t{escapes[1]};
      const std::uint8_t* const ez_end = ez + 4 * std::size_t{escapes[2]};
      const std::uint8_t *px = planes[0], *py = planes[1], *pz = planes[2];
      std::uint32_t qx = q[0], qy = q[1], qz = q[2];
      bool overrun = false;  // more escaped codes than escapes (then the escape read is skipped)
      const auto code = [&overrun](std::uint8_t byte, const std::uint8_t*& e, const std::uint8_t* e_end) {
        std::uint32_t z = byte;
        if (z == 0xFFu) [[unlikely]] {
          if (e == e_end) {
            overrun = true;
            return 0u;
          }
          z = cc::get_u32(e);
          e += 4;
        }
        return z;
      };
      for (std::size_t i = 0; i < m; ++i) {
        qx += cc::unzigzag(code(px[i], ex, ex_end));
        qy += cc::unzigzag(code(py[i], ey, ey_end));
        qz += cc::unzigzag(code(pz[i], ez, ez_end));
        pts[i] = Eigen::Vector3f(static_cast<float>(origin[0] + static_cast<double>(static_cast<std::int32_t>(qx)) * step),
                                 static_cast<float>(origin[1] + static_cast<double>(static_cast<std::int32_t>(qy)) * step),
                                 static_cast<float>(origin[2] + static_cast<double>(static_cast<std::int32_t>(qz)) * step));
      }
      if (overrun) return fail(Code::corrupt, at, "more escaped codes than escapes");
      if (ex != ex_end || ey != ey_end || ez != ez_end) return fail(Code::corrupt, at, "fewer escaped codes than escapes");
      q[0] = qx;
      q[1] = qy;
      q[2] = qz;
    }
    for (int a = 0; a < 3 && !(k[0] == 1 && k[1] == 1 && k[2] == 1); ++a) {
      const std::uint8_t* plane = planes[a];
      const int ka = k[a];
      const std::uint32_t marker = ka < 4 ? cc::escape_marker(ka) : 0xFFFFFFFFu;
      const std::uint8_t* e = esc[a];
      const std::uint8_t* const e_end = e + 4 * std::size_t{escapes[a]};
      std::uint32_t qa = q[a];
      const double o = origin[a];
      if (ka == 1) {  // the common case, kept simple for the compiler
        for (std::size_t i = 0; i < m; ++i) {
          std::uint32_t z = plane[i];
          if (z == 0xFFu) [[unlikely]] {
            if (e == e_end) return fail(Code::corrupt, at, "more escaped codes than escapes");
            z = cc::get_u32(e);
            e += 4;
          }
          qa += cc::unzigzag(z);
          pts[i][a] = static_cast<float>(o + static_cast<double>(static_cast<std::int32_t>(qa)) * step);
        }
      } else {
        for (std::size_t i = 0; i < m; ++i) {
          std::uint32_t z = plane[i];
          for (int j = 1; j < ka; ++j) z |= std::uint32_t{plane[static_cast<std::size_t>(j) * m + i]} << (8 * j);
          if (ka < 4 && z == marker) [[unlikely]] {
            if (e == e_end) return fail(Code::corrupt, at, "more escaped codes than escapes");
            z = cc::get_u32(e);
            e += 4;
          }
          qa += cc::unzigzag(z);
          pts[i][a] = static_cast<float>(o + static_cast<double>(static_cast<std::int32_t>(qa)) * step);
        }
      }
      q[a] = qa;
      if (e != e_end) return fail(Code::corrupt, at, "fewer escaped codes than escapes");
    }
    // Colours and status: the range checks are reductions, checked once a block.
    Rgb8* colours = decoded.colours.data() + first;
    unsigned cr = c[0], cg = c[1], cb = c[2];
    if (shift == 0) {
      for (std::size_t i = 0; i < m; ++i) {
        const unsigned dg = g_plane[i];
        cr = (cr + r_plane[i] + dg) & 0xFFu;
        cg = (cg + dg) & 0xFFu;
        cb = (cb + b_plane[i] + dg) & 0xFFu;
        colours[i] = Rgb8{static_cast<std::uint8_t>(cr), static_cast<std::uint8_t>(cg), static_cast<std::uint8_t>(cb)};
      }
    } else {
      unsigned highest = 0;
      for (std::size_t i = 0; i < m; ++i) {
        const unsigned dg = g_plane[i];
        cr = (cr + r_plane[i] + dg) & 0xFFu;
        cg = (cg + dg) & 0xFFu;
        cb = (cb + b_plane[i] + dg) & 0xFFu;
        highest = std::max(highest, std::max(cr, std::max(cg, cb)));
        colours[i] = Rgb8{static_cast<std::uint8_t>(std::min(cr << shift, 255u)), static_cast<std::uint8_t>(std::min(cg << shift, 255u)),
                          static_cast<std::uint8_t>(std::min(cb << shift, 255u))};
      }
      if (highest > max_colour_code) return fail(Code::corrupt, at, "a colour code out of range");
    }
    c[0] = static_cast<std::uint8_t>(cr);
    c[1] = static_cast<std::uint8_t>(cg);
    c[2] = static_cast<std::uint8_t>(cb);
    unsigned status_bits = 0;
    for (std::size_t i = 0; i < m; ++i) status_bits |= s_plane[i];
    if (status_bits > static_cast<unsigned>(PointStatus::uncoloured)) return fail(Code::corrupt, at, "a status out of range");
    std::memcpy(static_cast<void*>(decoded.status.data() + first), s_plane, m);
  }
  if (rd != end) return fail(Code::corrupt, at, "the payload holds more than its points");
  std::swap(out, decoded);
  return stamp;
}

}  // namespace duet::perception
