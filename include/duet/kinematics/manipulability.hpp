#pragma once
/// @file
/// Yoshikawa's manipulability measure.

#include <cmath>
#include <limits>

#include <duet/kinematics/kinematics_data.hpp>

namespace duet {

namespace detail {

/// |∏ diag R| of the QR of the tall matrix A (rows ≥ cols), by Householder
/// reflections applied in place (A is overwritten). Unblocked: Eigen's
/// HouseholderQR blocks its updates, which at 7 × 6 costs more than the
/// arithmetic. |R_jj| is the norm of column j below the diagonal once the
/// earlier reflections are applied.
template <class Matrix>
[[nodiscard]] double abs_r_diagonal_product(Matrix& A) noexcept {
  // Non-finite in, NaN out: an entry that ends up off R's diagonal would
  // otherwise drop out of the product.
  if (!A.allFinite()) return std::numeric_limits<double>::quiet_NaN();
  const Eigen::Index cols = A.cols();
  double product = 1.0;
  for (Eigen::Index j = 0; j < cols; ++j) {
    // Whole columns with the rows above j zeroed (R's entries there are not
    // needed): fixed sizes, and the reflector leaves those rows alone.
    auto x = A.col(j);
    x.head(j).setZero();
    const double norm = x.norm();
    product *= norm;
    // The reflector v = x − α e_j with α = −sign(x_j)·|x| (no cancellation).
    const double alpha = x[j] >= 0.0 ? -norm : norm;
    x[j] -= alpha;
    const double v_squared = x.squaredNorm();
    if (!(v_squared > 0.0)) return std::isnan(v_squared) ? v_squared : 0.0;  // a zero column: R_jj = 0
    for (Eigen::Index c = j + 1; c < cols; ++c) A.col(c) -= (2.0 * x.dot(A.col(c)) / v_squared) * x;
  }
  return product;
}

}  // namespace detail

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
  auto& tall = data.manipulability_work;
  if constexpr (N == Eigen::Dynamic) {
    if (J.cols() >= 6) tall = J.transpose();
    else tall = J;
  } else if constexpr (N >= 6) {
    tall = J.transpose();
  } else {
    tall = J;
  }
  return detail::abs_r_diagonal_product(tall);
}

}  // namespace duet
