#pragma once
/// @file
/// Checks of run-time inputs, returning a typed `InputError`; allocation-free.

#include <cmath>
#include <expected>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/core/input_error.hpp>

namespace duet {

/// Tolerance on ‖RᵀR − I‖ (max entry) for a rotation to count as one. Loose
/// enough for poses that went through float or a network, tight enough
/// that the IK does not chase a sheared target.
inline constexpr double rotation_tolerance = 1e-6;

/// A finite, rigid pose: orthonormal rotation with determinant +1, and the
/// homogeneous last row.
[[nodiscard]] inline std::expected<void, InputError> validate_pose(const Eigen::Isometry3d& T,
                                                                   const char* argument) noexcept {
  if (!T.matrix().allFinite()) return std::unexpected(InputError{InputErrorCode::not_finite, argument});
  const Eigen::Matrix3d R = T.linear();
  const double off = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (!(off < rotation_tolerance) || !(R.determinant() > 0.0) ||
      T.matrix().row(3) != Eigen::RowVector4d(0, 0, 0, 1))
    return std::unexpected(InputError{InputErrorCode::not_a_rotation, argument});
  return {};
}

/// A joint vector of `dofs` finite entries.
template <class Derived>
[[nodiscard]] std::expected<void, InputError> validate_joint_vector(const Eigen::MatrixBase<Derived>& q,
                                                                    int dofs, const char* argument) noexcept {
  if (q.size() != dofs) return std::unexpected(InputError{InputErrorCode::wrong_size, argument});
  for (int i = 0; i < dofs; ++i)
    if (!std::isfinite(q[i])) return std::unexpected(InputError{InputErrorCode::not_finite, argument, i});
  return {};
}

}  // namespace duet
