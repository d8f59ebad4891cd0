#pragma once
/// @file
/// Yoshikawa's manipulability measure.

#include <cmath>

#include <duet/kinematics/kinematics_data.hpp>

namespace duet {

/// sqrt(det(J Jᵀ)) of `data.base_J_tool` from the last `compute_tool_jacobian`
/// call (sqrt(det(Jᵀ J)) for chains of fewer than 6 joints). Zero at a
/// singularity; independent of the frame the Jacobian is expressed in.
///
/// Computed as |∏ diag R| of the QR of the tall one of J and Jᵀ, since
/// det(J Jᵀ) = det(Rᵀ R): no squaring, so it stays accurate to round-off near
/// singularities, where a determinant of J Jᵀ would lose half the digits.
template <int N>
[[nodiscard]] double manipulability(KinematicsData<N>& data) noexcept {
  const auto& J = data.base_J_tool;
  if constexpr (N == Eigen::Dynamic) {
    if (J.cols() >= 6) data.manipulability_qr.compute(J.transpose());
    else data.manipulability_qr.compute(J);
  } else if constexpr (N >= 6) {
    data.manipulability_qr.compute(J.transpose());
  } else {
    data.manipulability_qr.compute(J);
  }
  return std::abs(data.manipulability_qr.matrixQR().diagonal().prod());
}

}  // namespace duet
