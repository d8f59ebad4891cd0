#pragma once
/// @file
/// `PointCloud`: positions, colours and what is known of each colour, as
/// three parallel arrays (the layout the projection, the voxel grid and the
/// wire codec stream through). Which frame the positions are in is the
/// owner's to say in its name: `lidar_cloud`, `base_cloud`.

#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include <Eigen/Core>

namespace duet::perception {

/// An 8-bit sRGB colour.
struct Rgb8 {
  std::uint8_t r = 0, g = 0, b = 0;
  friend constexpr bool operator==(const Rgb8&, const Rgb8&) = default;
};

/// What a point's colour means. Anything but `painted` leaves the colour
/// black: a point the camera did not see is marked, never painted wrongly.
enum class PointStatus : std::uint8_t {
  painted,       ///< coloured by a camera that sees it
  not_in_view,   ///< outside the camera's image, or too close to its lens to be seen
  occluded,      ///< the camera looks at something nearer along this point's ray
  uncoloured,    ///< no camera was asked (a bare LiDAR scan)
};

constexpr std::string_view to_string(PointStatus s) noexcept {
  switch (s) {
    case PointStatus::painted: return "painted";
    case PointStatus::not_in_view: return "not_in_view";
    case PointStatus::occluded: return "occluded";
    case PointStatus::uncoloured: return "uncoloured";
  }
  return "unknown";
}

struct PointCloud {
  std::vector<Eigen::Vector3f> points;  ///< positions [m], in the frame the owner names
  std::vector<Rgb8> colours;            ///< one per point; black unless painted
  std::vector<PointStatus> status;      ///< one per point

  [[nodiscard]] std::size_t size() const noexcept { return points.size(); }
  [[nodiscard]] bool empty() const noexcept { return points.empty(); }
  /// True when the three arrays have one entry per point.
  [[nodiscard]] bool consistent() const noexcept {
    return colours.size() == points.size() && status.size() == points.size();
  }
  void reserve(std::size_t n) {
    points.reserve(n);
    colours.reserve(n);
    status.reserve(n);
  }
  void clear() noexcept {
    points.clear();
    colours.clear();
    status.clear();
  }
  void push_back(const Eigen::Vector3f& p, Rgb8 c = {}, PointStatus s = PointStatus::uncoloured) {
    points.push_back(p);
    colours.push_back(c);
    status.push_back(s);
  }
};

}  // namespace duet::perception
