#pragma once
/// @file
/// SO(3) helpers: the log map as a rotation vector.

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace duet {

/// The rotation vector (axis · angle [rad], angle in [0, π]) of rotation R.
[[nodiscard]] inline Eigen::Vector3d log_so3(const Eigen::Matrix3d& R) noexcept {
  // sin θ · axis = vee(R − Rᵀ) / 2 and cos θ = (tr R − 1) / 2.
  const Eigen::Vector3d sin_axis(0.5 * (R(2, 1) - R(1, 2)), 0.5 * (R(0, 2) - R(2, 0)),
                                 0.5 * (R(1, 0) - R(0, 1)));
  const double cos_angle = 0.5 * (R.trace() - 1.0);
  const double sin_angle = sin_axis.norm();
  if (cos_angle > -0.99) {
    // Away from π: θ / sin θ is well conditioned (→ 1 + θ²/6 at 0).
    const double angle = std::atan2(sin_angle, cos_angle);
    const double scale = sin_angle > 1e-12 ? angle / sin_angle : 1.0 + angle * angle / 6.0;
    return scale * sin_axis;
  }
  // Near π the antisymmetric part vanishes; the quaternion route keeps the axis.
  const Eigen::AngleAxisd angle_axis(R);
  return angle_axis.angle() * angle_axis.axis();
}

}  // namespace duet
