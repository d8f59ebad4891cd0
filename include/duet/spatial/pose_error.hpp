#pragma once
/// @file
/// The pose error between two frames, as used by IK and the resolved-rate step.

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/spatial/so3.hpp>

namespace duet {

/// A 6-vector [linear (m); angular (rad)] in some frame.
using Vector6d = Eigen::Matrix<double, 6, 1>;

/// The error that takes `base_T_current` to `base_T_target`, in the base
/// frame: [p_target − p_current; log(R_target R_currentᵀ)]. For a small
/// error it is the twist (over one unit of time) that closes it.
[[nodiscard]] inline Vector6d pose_error(const Eigen::Isometry3d& base_T_current,
                                         const Eigen::Isometry3d& base_T_target) noexcept {
  Vector6d e;
  e.head<3>() = base_T_target.translation() - base_T_current.translation();
  e.tail<3>() = log_so3(base_T_target.linear() * base_T_current.linear().transpose());
  return e;
}

}  // namespace duet
