#pragma once
/// @file
/// The equirectangular projection of a 360° camera. Camera frame: x
/// forward, y left, z up. Longitude λ = atan2(y, x) ∈ (−π, π] maps to
/// u = W·(0.5 − λ/2π), latitude φ ∈ [−π/2, π/2] to v = H·(0.5 − φ/π): the
/// image's centre column looks forward, left of it is left (+y), the top
/// row looks up. Pixel (col, row) covers [col, col+1) × [row, row+1).

#include <algorithm>
#include <cmath>
#include <numbers>

#include <Eigen/Core>

namespace duet::perception {

/// Continuous image coordinates [px].
struct ImagePoint {
  double u = 0.0, v = 0.0;
};

/// Where the direction `camera_d` (camera frame, non-zero) lands in a
/// `width` × `height` equirectangular image.
[[nodiscard]] inline ImagePoint equirect_project(const Eigen::Vector3d& camera_d, int width, int height) noexcept {
  const double longitude = std::atan2(camera_d.y(), camera_d.x());
  const double latitude = std::atan2(camera_d.z(), std::hypot(camera_d.x(), camera_d.y()));
  return {static_cast<double>(width) * (0.5 - longitude / (2.0 * std::numbers::pi)),
          static_cast<double>(height) * (0.5 - latitude / std::numbers::pi)};
}

/// The unit direction (camera frame) that lands at (u, v).
[[nodiscard]] inline Eigen::Vector3d equirect_direction(double u, double v, int width, int height) noexcept {
  const double longitude = (0.5 - u / static_cast<double>(width)) * 2.0 * std::numbers::pi;
  const double latitude = (0.5 - v / static_cast<double>(height)) * std::numbers::pi;
  return {std::cos(latitude) * std::cos(longitude), std::cos(latitude) * std::sin(longitude), std::sin(latitude)};
}

/// The pixel a point lands in: the column wraps around (u = W is column 0:
/// atan2(−0, −1) = −π), the row is clamped (the poles' v = 0 and v = H).
struct PixelIndex {
  int col = 0, row = 0;
};
[[nodiscard]] inline PixelIndex equirect_pixel(ImagePoint p, int width, int height) noexcept {
  int col = static_cast<int>(std::floor(p.u));
  col %= width;
  if (col < 0) col += width;
  const int row = std::clamp(static_cast<int>(std::floor(p.v)), 0, height - 1);
  return {col, row};
}

}  // namespace duet::perception
