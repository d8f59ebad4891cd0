#pragma once
/// @file
/// A pinhole camera (a stereo camera's rectified left image) and the cloud
/// of its depth grid. Optical frame: x right, y down, z forward (ROS's);
/// (x, y, z), z > 0, lands at u = fx·x/z + cx, v = fy·y/z + cy [px], pixel
/// centres at +0.5. Depth is z, not the range.

#include <cmath>
#include <cstddef>
#include <expected>
#include <utility>

#include <Eigen/Core>

#include <duet/core/input_error.hpp>
#include <duet/perception/image.hpp>
#include <duet/perception/point_cloud.hpp>

namespace duet::perception {

struct PinholeIntrinsics {
  double fx = 0.0, fy = 0.0;  ///< focal lengths [px], in [1, 1e6]
  double cx = 0.0, cy = 0.0;  ///< principal point [px]
  int width = 0, height = 0;  ///< image size [px], > 0

  /// Finite, positive focal lengths and size, a principal point no further
  /// than the image size outside it (which would be a mistake, not a crop).
  [[nodiscard]] static std::expected<PinholeIntrinsics, InputError> create(double fx, double fy, double cx, double cy,
                                                                           int width, int height) noexcept {
    const auto bad = [](InputErrorCode code, const char* what) { return std::unexpected(InputError{code, what}); };
    if (!std::isfinite(fx) || !std::isfinite(fy)) return bad(InputErrorCode::not_finite, "fx, fy");
    if (!(fx >= 1.0 && fx <= 1e6) || !(fy >= 1.0 && fy <= 1e6)) return bad(InputErrorCode::out_of_range, "fx, fy");
    if (width <= 0 || height <= 0 || width > (1 << 16) || height > (1 << 16))
      return bad(InputErrorCode::out_of_range, "width, height");
    if (!std::isfinite(cx) || !std::isfinite(cy)) return bad(InputErrorCode::not_finite, "cx, cy");
    if (std::abs(cx) > 2.0 * width || std::abs(cy) > 2.0 * height) return bad(InputErrorCode::out_of_range, "cx, cy");
    return PinholeIntrinsics{fx, fy, cx, cy, width, height};
  }
};

/// The cloud of a depth grid (optical frame), one point per pixel whose depth
/// is finite and in [min_depth_m, max_depth_m] (0 < min ≤ max ≤ 1e6 m), in row-major order, on the
/// pixel centre's ray, with the registered colour image's colour (painted).
/// Replaces `camera_cloud`; on an error it is left as it was.
[[nodiscard]] inline std::expected<void, InputError> depth_to_cloud(const DepthImage& depth, const ImageRgb8& colour,
                                                                    const PinholeIntrinsics& K, double min_depth_m,
                                                                    double max_depth_m, PointCloud& camera_cloud) {
  const auto bad = [](InputErrorCode code, const char* what) { return std::unexpected(InputError{code, what}); };
  if (auto ok = PinholeIntrinsics::create(K.fx, K.fy, K.cx, K.cy, K.width, K.height); !ok)
    return std::unexpected(ok.error());  // a K built by hand is checked too
  if (!depth.consistent() || depth.width != K.width || depth.height != K.height)
    return bad(InputErrorCode::wrong_size, "depth");
  if (!colour.consistent() || colour.width != K.width || colour.height != K.height)
    return bad(InputErrorCode::wrong_size, "colour");
  if (!std::isfinite(min_depth_m) || !std::isfinite(max_depth_m))
    return bad(InputErrorCode::not_finite, "min_depth_m, max_depth_m");
  if (!(min_depth_m > 0.0) || !(min_depth_m <= max_depth_m) || !(max_depth_m <= 1e6))
    return bad(InputErrorCode::out_of_range, "min_depth_m, max_depth_m");
  PointCloud out;
  out.reserve(depth.depth_m.size());
  for (int row = 0; row < K.height; ++row) {
    const double y = (row + 0.5 - K.cy) / K.fy;
    for (int col = 0; col < K.width; ++col) {
      const std::size_t i = static_cast<std::size_t>(row) * static_cast<std::size_t>(K.width) +
                            static_cast<std::size_t>(col);
      const double z = depth.depth_m[i];
      if (!(z >= min_depth_m && z <= max_depth_m)) continue;  // NaN fails both
      const double x = (col + 0.5 - K.cx) / K.fx;
      out.push_back(Eigen::Vector3d(x * z, y * z, z).cast<float>(), colour.pixels[i], PointStatus::painted);
    }
  }
  camera_cloud = std::move(out);
  return {};
}

}  // namespace duet::perception
