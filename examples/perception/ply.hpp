// Clouds to files: binary little-endian PLY (x y z as float, red green blue
// and duet's status as uchar), readable by CloudCompare, MeshLab, Open3D
// and PCL. Comments carry what the file cannot say otherwise: the frame,
// the capture time and the arms' joint states at it.
#pragma once

#include <bit>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <duet/perception/point_cloud.hpp>

namespace duet::perception {

/// Writes `cloud` to `path`, with one `comment` line per entry of
/// `comments`. False when the file cannot be written.
inline bool write_ply(const std::string& path, const PointCloud& cloud, const std::vector<std::string>& comments) {
  static_assert(std::endian::native == std::endian::little, "the PLY writer writes the host's bytes");
  if (!cloud.consistent()) return false;
  std::ofstream out(path, std::ios::binary);
  if (!out) return false;
  out << "ply\nformat binary_little_endian 1.0\n";
  for (std::string c : comments) {  // one line each: a line break would end the header early
    for (char& ch : c)
      if (ch == '\n' || ch == '\r') ch = ' ';
    out << "comment " << c << "\n";
  }
  out << "element vertex " << cloud.size() << "\n"
      << "property float x\nproperty float y\nproperty float z\n"
      << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
      << "property uchar status\nend_header\n";
  constexpr std::size_t record = 3 * sizeof(float) + 4;
  std::vector<char> bytes(cloud.size() * record);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    char* at = bytes.data() + i * record;
    std::memcpy(at, cloud.points[i].data(), 3 * sizeof(float));
    at[12] = static_cast<char>(cloud.colours[i].r);
    at[13] = static_cast<char>(cloud.colours[i].g);
    at[14] = static_cast<char>(cloud.colours[i].b);
    at[15] = static_cast<char>(static_cast<std::uint8_t>(cloud.status[i]));
  }
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return static_cast<bool>(out);
}

}  // namespace duet::perception
