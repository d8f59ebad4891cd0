#pragma once
/// @file
/// Joint-space helpers shared by the IK solver and the resolved-rate step.

#include <algorithm>
#include <cmath>
#include <random>

#include <Eigen/Core>

#include <duet/core/contract.hpp>
#include <duet/model/chain.hpp>

namespace duet::detail {

/// Limited joints clamped into [q_min, q_max]; continuous joints untouched.
template <int N, class Derived>
void clamp_to_limits(const Chain<N>& chain, Eigen::MatrixBase<Derived>& q) noexcept {
  DUET_EXPECTS(q.size() == chain.dofs(), "q has one entry per joint of the chain");
  for (int i = 0; i < chain.dofs(); ++i) q[i] = std::clamp(q[i], chain.q_min()[i], chain.q_max()[i]);
}

/// Continuous joints moved by whole turns into [−π, π). std::remainder is
/// exact (no rounding in x − n·2π for the double 2π), so for the |q| ≤ 1e6
/// that the solvers accept the result is within n·|2π − fl(2π)| < 5e-11 rad
/// of the true angle.
template <int N, class Derived>
void wrap_to_pi(const Chain<N>& chain, Eigen::MatrixBase<Derived>& q) noexcept {
  DUET_EXPECTS(q.size() == chain.dofs(), "q has one entry per joint of the chain");
  for (int i = 0; i < chain.dofs(); ++i) {
    if (chain.joint(i).type != JointType::continuous) continue;
    double wrapped = std::remainder(q[i], 2.0 * M_PI);  // in [−π, π]
    if (wrapped >= M_PI) wrapped -= 2.0 * M_PI;
    q[i] = wrapped;
  }
}

/// Continuous joints moved by whole turns to within π of `reference`.
template <int N, class Derived, class Reference>
void wrap_near(const Chain<N>& chain, Eigen::MatrixBase<Derived>& q,
               const Eigen::MatrixBase<Reference>& reference) noexcept {
  DUET_EXPECTS(q.size() == chain.dofs() && reference.size() == chain.dofs(),
               "q and reference have one entry per joint of the chain");
  for (int i = 0; i < chain.dofs(); ++i)
    if (chain.joint(i).type == JointType::continuous)
      q[i] = reference[i] + std::remainder(q[i] - reference[i], 2.0 * M_PI);
}

/// A uniform sample inside the limits; continuous joints in [−π, π].
template <int N, class Derived>
void random_configuration(const Chain<N>& chain, std::mt19937_64& rng, Eigen::MatrixBase<Derived>& q) noexcept {
  DUET_EXPECTS(q.size() == chain.dofs(), "q has one entry per joint of the chain");
  for (int i = 0; i < chain.dofs(); ++i) {
    const bool limited = chain.joint(i).limits.has_position_limits();
    const double lo = limited ? chain.q_min()[i] : -M_PI;
    const double hi = limited ? chain.q_max()[i] : M_PI;
    q[i] = lo + (hi - lo) * std::uniform_real_distribution<double>(0.0, 1.0)(rng);
  }
}

}  // namespace duet::detail
