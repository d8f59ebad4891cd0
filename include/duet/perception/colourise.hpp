#pragma once
/// @file
/// Colouring a LiDAR cloud from a 360° camera's equirectangular image, and
/// marking the points the camera cannot see: nearer its lens than it can
/// focus, below the latitude its mount hides, or behind something else.
///
/// Occlusion comes from the cloud itself (the camera has no depth): a point
/// Q of the cloud blocks the camera's line of sight to P when the ray from
/// the camera to P passes within `occluder_radius_m` of Q (Q's footprint)
/// and Q is nearer the camera, along that ray, than P by more than
/// `occlusion_margin_m + occlusion_relative · |P|`. This is the physics of
/// a line of sight, not a depth-buffer test: a depth buffer alone marks
/// every surface seen at a grazing angle as hidden by its own nearer part.
/// Every point blocks, seen or not (a hand before the lens too), except one
/// within `occluder_radius_m` of the camera's centre (inside the camera).
/// Each footprint is entered in every cell of a grid over the image that its
/// cone of rays reaches, so a point is compared with exactly the points that
/// may block it: the grid's cell size changes the speed, never the result.
///
/// What it guarantees: a point is never painted when, between it and the
/// camera (and more than the margin in front of it), lies an object of the
/// cloud sampled more densely than `occluder_radius_m`; a point with no
/// point of the cloud near its line of sight gets the colour of the pixel it
/// falls in.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <numbers>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/core/input_error.hpp>
#include <duet/perception/equirectangular.hpp>
#include <duet/perception/image.hpp>
#include <duet/perception/point_cloud.hpp>
#include <duet/spatial/validation.hpp>

namespace duet::perception {

struct ColouriseConfig {
  double min_range_m = 0.1;                             ///< nearer the camera's centre: not_in_view [m]
  double min_latitude_rad = -std::numbers::pi / 2.0;    ///< below it (the camera's mount): not_in_view [rad]
  int occlusion_cell_px = 4;                            ///< the footprints' grid's square cell [px] (speed only)
  double occluder_radius_m = 0.02;                      ///< a point's footprint: rays within it are blocked [m]
  double occlusion_margin_m = 0.05;                     ///< how much nearer a blocker must be [m] …
  double occlusion_relative = 0.02;                     ///< … plus this fraction of the point's range

  /// Finite values, non-negative distances, a latitude in [−π/2, π/2], a
  /// cell of 1 … 64 px.
  [[nodiscard]] static std::expected<ColouriseConfig, InputError> create(const ColouriseConfig& c) noexcept {
    const auto bad = [](InputErrorCode code, const char* what) { return std::unexpected(InputError{code, what}); };
    const auto check = [&](double x, const char* what, double lo, double hi) -> std::expected<void, InputError> {
      if (!std::isfinite(x)) return bad(InputErrorCode::not_finite, what);
      if (!(x >= lo && x <= hi)) return bad(InputErrorCode::out_of_range, what);
      return {};
    };
    if (auto ok = check(c.min_range_m, "min_range_m", 0.0, 1e3); !ok) return std::unexpected(ok.error());
    if (auto ok = check(c.min_latitude_rad, "min_latitude_rad", -std::numbers::pi / 2.0, std::numbers::pi / 2.0); !ok)
      return std::unexpected(ok.error());
    if (auto ok = check(c.occluder_radius_m, "occluder_radius_m", 0.0, 10.0); !ok) return std::unexpected(ok.error());
    if (auto ok = check(c.occlusion_margin_m, "occlusion_margin_m", 0.0, 10.0); !ok) return std::unexpected(ok.error());
    if (auto ok = check(c.occlusion_relative, "occlusion_relative", 0.0, 1.0); !ok) return std::unexpected(ok.error());
    if (c.occlusion_cell_px < 1 || c.occlusion_cell_px > 64) return bad(InputErrorCode::out_of_range, "occlusion_cell_px");
    return c;
  }
};

struct ColouriseCounts {
  std::size_t painted = 0, not_in_view = 0, occluded = 0;
};

/// Colours every point of `base_cloud` (positions in base) as the 360°
/// camera at `base_T_camera` sees it in `image`: painted with the pixel its
/// direction falls in, or black and not_in_view / occluded. On an error the
/// cloud is left as it was.
[[nodiscard]] inline std::expected<ColouriseCounts, InputError> colourise_equirect(PointCloud& base_cloud,
                                                                                  const Eigen::Isometry3d& base_T_camera,
                                                                                  const ImageRgb8& image,
                                                                                  const ColouriseConfig& config) {
  const auto bad = [](InputErrorCode code, const char* what, int index = -1) {
    return std::unexpected(InputError{code, what, index});
  };
  if (auto ok = ColouriseConfig::create(config); !ok) return std::unexpected(ok.error());
  if (!base_cloud.consistent()) return bad(InputErrorCode::wrong_size, "base_cloud");
  if (!image.consistent()) return bad(InputErrorCode::wrong_size, "image");
  if (image.pixels.size() > (std::size_t{1} << 28)) return bad(InputErrorCode::out_of_range, "image");
  if (base_cloud.size() >= (std::size_t{1} << 31)) return bad(InputErrorCode::out_of_range, "base_cloud");
  if (auto ok = validate_bounded_pose(base_T_camera, "base_T_camera"); !ok) return std::unexpected(ok.error());
  const std::size_t n = base_cloud.size();
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f& p = base_cloud.points[i];
    if (!p.allFinite()) return bad(InputErrorCode::not_finite, "base_cloud.points", static_cast<int>(i));
    if (!(p.cwiseAbs().maxCoeff() <= static_cast<float>(max_position_magnitude)))
      return bad(InputErrorCode::out_of_range, "base_cloud.points", static_cast<int>(i));
  }

  // Each point in the camera's frame, the pixel and grid cell its direction
  // falls in (−1: not in view), and the cells its footprint reaches.
  constexpr double pi = std::numbers::pi;
  const Eigen::Matrix3d camera_R_base = base_T_camera.linear().transpose();
  const Eigen::Vector3d base_p_camera = base_T_camera.translation();
  const int cell = config.occlusion_cell_px;
  const int cols = (image.width + cell - 1) / cell, rows = (image.height + cell - 1) / cell;
  const double radius = config.occluder_radius_m;
  const auto row_at = [&](double latitude) {
    const double v = static_cast<double>(image.height) * (0.5 - latitude / pi);
    return std::clamp(static_cast<int>(std::floor(v)) / cell, 0, rows - 1);
  };
  const auto col_at = [&](double longitude) {  // any longitude: wraps around
    const double u = static_cast<double>(image.width) * (0.5 - longitude / (2.0 * pi));
    const int col = static_cast<int>(std::floor(u - std::floor(u / image.width) * image.width));
    return std::min(col, image.width - 1) / cell;
  };
  struct Reach {
    int row_first = 0, row_last = -1, col_first = 0, col_count = 0;  // columns wrap around
  };
  std::vector<Eigen::Vector3d> camera_p(n);
  std::vector<int> cell_of(n, -1);
  std::vector<PixelIndex> pixel_of(n);
  std::vector<Reach> reach(n);
  std::vector<std::size_t> first(static_cast<std::size_t>(cols) * static_cast<std::size_t>(rows) + 1, 0);
  const auto for_each_cell = [&](const Reach& r, auto&& f) {
    for (int row = r.row_first; row <= r.row_last; ++row)
      for (int k = 0; k < r.col_count; ++k) f(static_cast<std::size_t>(row * cols + (r.col_first + k) % cols));
  };
  for (std::size_t i = 0; i < n; ++i) {
    camera_p[i] = camera_R_base * (base_cloud.points[i].cast<double>() - base_p_camera);
    const Eigen::Vector3d& p = camera_p[i];
    const double range = p.norm();
    if (!(range > 0.0)) continue;  // at the camera's centre: no direction
    const double latitude = std::atan2(p.z(), std::hypot(p.x(), p.y())), longitude = std::atan2(p.y(), p.x());
    if (range >= config.min_range_m && latitude >= config.min_latitude_rad) {
      pixel_of[i] = equirect_pixel(equirect_project(p, image.width, image.height), image.width, image.height);
      cell_of[i] = (pixel_of[i].row / cell) * cols + pixel_of[i].col / cell;
    }
    // Its footprint blocks the rays within `radius` of it: a cone of half-angle
    // asin(radius / range) around its direction (every point blocks, seen or
    // not: a hand before the lens too). The cone's bounding box in latitude and
    // longitude, widened by a hair for rounding, gives the cells it reaches;
    // round a pole it reaches every column. A point within `radius` of the
    // centre is inside the camera and blocks nothing.
    if (!(range > radius) || radius == 0.0) continue;
    const double alpha = std::asin(radius / range) + 1e-9;
    Reach& r = reach[i];
    r.row_first = row_at(std::min(latitude + alpha, pi / 2.0));
    r.row_last = row_at(std::max(latitude - alpha, -pi / 2.0));
    const double cos_latitude = std::cos(latitude);
    if (latitude + alpha >= pi / 2.0 || latitude - alpha <= -pi / 2.0 || std::sin(alpha) >= cos_latitude) {
      r.col_first = 0;
      r.col_count = cols;
    } else {
      const double half_width = std::asin(std::sin(alpha) / cos_latitude) + 1e-9;
      r.col_first = col_at(longitude + half_width);  // u decreases with longitude
      const int last = col_at(longitude - half_width);
      r.col_count = std::min(cols, (last - r.col_first + cols) % cols + 1);
    }
    for_each_cell(r, [&](std::size_t k) { ++first[k + 1]; });
  }
  // Per cell, the points whose footprint reaches it, contiguous (a counting sort).
  for (std::size_t c = 1; c < first.size(); ++c) first[c] += first[c - 1];
  std::vector<std::uint32_t> members(first.back());
  {
    std::vector<std::size_t> next(first.begin(), first.end() - 1);
    for (std::size_t i = 0; i < n; ++i)
      for_each_cell(reach[i], [&](std::size_t k) { members[next[k]++] = static_cast<std::uint32_t>(i); });
  }

  const double radius2 = radius * radius;
  const auto blocked = [&](std::size_t i) {
    const Eigen::Vector3d& p = camera_p[i];
    const double range = p.norm();
    const Eigen::Vector3d d = p / range;
    const double nearer_than = range - (config.occlusion_margin_m + config.occlusion_relative * range);
    const auto k = static_cast<std::size_t>(cell_of[i]);
    for (std::size_t m = first[k]; m < first[k + 1]; ++m) {
      const Eigen::Vector3d& q = camera_p[members[m]];
      const double along = q.dot(d);
      if (!(along > 0.0 && along < nearer_than)) continue;
      if ((q - along * d).squaredNorm() < radius2) return true;
    }
    return false;
  };

  // Every check passed: only now is the cloud written.
  ColouriseCounts counts;
  for (std::size_t i = 0; i < n; ++i) {
    PointStatus status = PointStatus::not_in_view;
    if (cell_of[i] >= 0) status = blocked(i) ? PointStatus::occluded : PointStatus::painted;
    base_cloud.status[i] = status;
    base_cloud.colours[i] = status == PointStatus::painted ? image.at(pixel_of[i].col, pixel_of[i].row) : Rgb8{};
    (status == PointStatus::painted ? counts.painted
     : status == PointStatus::occluded ? counts.occluded
                                       : counts.not_in_view) += 1;
  }
  return counts;
}

}  // namespace duet::perception
