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

/// The largest |q| [rad or m] that a joint position may have, and the
/// largest |p| [m] of a target's translation. Chains refuse limits and
/// offsets beyond 1e6 (Chain::build); beyond it a double no longer holds a
/// micro-radian step (the spacing of doubles near 1e12 is 1e-4), and squares
/// of such numbers overflow long before 1e308. Such input is garbage, not a
/// far-away goal: it gets `out_of_range`, never a solve.
inline constexpr double max_joint_magnitude = 1e6;
inline constexpr double max_position_magnitude = 1e6;

/// `validate_pose`, and a translation of at most `max_position_magnitude`
/// per axis (else `out_of_range`).
[[nodiscard]] inline std::expected<void, InputError> validate_bounded_pose(const Eigen::Isometry3d& T,
                                                                           const char* argument) noexcept {
  if (auto ok = validate_pose(T, argument); !ok) return ok;
  if (!(T.translation().cwiseAbs().maxCoeff() <= max_position_magnitude))
    return std::unexpected(InputError{InputErrorCode::out_of_range, argument});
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

/// `validate_joint_vector`, and every |q_i| at most `max_joint_magnitude`
/// (else `out_of_range` with the joint's index).
template <class Derived>
[[nodiscard]] std::expected<void, InputError> validate_joint_positions(const Eigen::MatrixBase<Derived>& q,
                                                                       int dofs, const char* argument) noexcept {
  if (auto ok = validate_joint_vector(q, dofs, argument); !ok) return ok;
  for (int i = 0; i < dofs; ++i)
    if (std::abs(q[i]) > max_joint_magnitude)
      return std::unexpected(InputError{InputErrorCode::out_of_range, argument, i});
  return {};
}

}  // namespace duet
