#pragma once
/// @file
/// Merging clouds: a sensor's cloud moved into the base frame by the
/// sensor's extrinsic `base_T_sensor`, appended to the base-frame cloud.

#include <cstddef>
#include <expected>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/core/input_error.hpp>
#include <duet/perception/point_cloud.hpp>
#include <duet/spatial/validation.hpp>

namespace duet::perception {

/// Appends `sensor_cloud` (positions in the sensor's frame, each coordinate
/// within ±1e6 m), moved by `base_T_sensor`, with its colours and status, to
/// `base_cloud` (another cloud). On an error `base_cloud` is left as it was.
[[nodiscard]] inline std::expected<void, InputError> append_transformed(const PointCloud& sensor_cloud,
                                                                        const Eigen::Isometry3d& base_T_sensor,
                                                                        PointCloud& base_cloud) {
  if (!sensor_cloud.consistent()) return std::unexpected(InputError{InputErrorCode::wrong_size, "sensor_cloud"});
  if (!base_cloud.consistent()) return std::unexpected(InputError{InputErrorCode::wrong_size, "base_cloud"});
  if (&sensor_cloud == &base_cloud) return std::unexpected(InputError{InputErrorCode::out_of_range, "base_cloud"});
  if (auto ok = validate_bounded_pose(base_T_sensor, "base_T_sensor"); !ok) return ok;
  for (std::size_t i = 0; i < sensor_cloud.size(); ++i) {
    const Eigen::Vector3f& p = sensor_cloud.points[i];
    if (!p.allFinite())
      return std::unexpected(InputError{InputErrorCode::not_finite, "sensor_cloud.points", static_cast<int>(i)});
    // Bounded (as every position duet takes): the moved point stays finite.
    if (!(p.cwiseAbs().maxCoeff() <= static_cast<float>(max_position_magnitude)))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "sensor_cloud.points", static_cast<int>(i)});
  }
  // Room first: a failed allocation throws before anything is appended.
  const std::size_t total = base_cloud.size() + sensor_cloud.size();
  base_cloud.reserve(total);
  const Eigen::Matrix3f R = base_T_sensor.linear().cast<float>();
  const Eigen::Vector3f t = base_T_sensor.translation().cast<float>();
  for (std::size_t i = 0; i < sensor_cloud.size(); ++i)
    base_cloud.points.push_back(R * sensor_cloud.points[i] + t);
  base_cloud.colours.insert(base_cloud.colours.end(), sensor_cloud.colours.begin(), sensor_cloud.colours.end());
  base_cloud.status.insert(base_cloud.status.end(), sensor_cloud.status.begin(), sensor_cloud.status.end());
  return {};
}

}  // namespace duet::perception
