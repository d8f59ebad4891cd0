#pragma once
/// @file
/// A bound on how fast the tool can go at any tick of the limiter's brake
/// from a state, without simulating the brake: what lets the tool speed cap
/// accept most states cheaply. The joints brake at their own rates, so the
/// tool may speed up on the way (their contributions stop cancelling), and
/// the arm keeps turning while it stops, so J does not stay put either.

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

#include <duet/control/braking_guard.hpp>
#include <duet/model/chain.hpp>
#include <duet/safety/rate_limiter.hpp>

namespace duet {

/// For each joint of `chain`, a bound [m] on the distance from its origin
/// to the tool at any q (`Chain::reach` from that joint on): turning about
/// an axis keeps distances to it, so the offsets after the joint, the
/// tool's and the strokes of the prismatic joints after it add up to at
/// most this.
template <int N>
typename Chain<N>::JointVector reach_from_joints(const Chain<N>& chain) {
  typename Chain<N>::JointVector out = Chain<N>::JointVector::Zero(chain.dofs());
  double reach = chain.last_T_tool().translation().norm();
  for (int i = chain.dofs() - 1; i >= 0; --i) {
    out[i] = reach;
    reach += chain.prev_T_joint(i).translation().norm();
    const JointLimits& limits = chain.joint(i).limits;
    if (chain.joint(i).type == JointType::prismatic) reach += std::max(std::abs(limits.lower), std::abs(limits.upper));
  }
  return out;
}

/// Upper bounds on the tool's speed over a stop [m/s, rad/s].
struct ToolSpeedBound {
  double linear = 0.0;
  double angular = 0.0;
};

/// Bounds |v| and |ω| of the tool twist J(q)·q̇ at every tick of
/// `limiter.brake()` from the limiter's state, at every q the stop passes,
/// given base_J_tool at the tick's start (one period before the limiter's
/// position) and `reach_from = reach_from_joints(chain)`:
/// - no joint gets faster than |v| + a²/2J on the brake (its acceleration
///   ramps to zero at the jerk limit before it can only slow down);
/// - an angular column is a unit axis (revolute) or zero (prismatic) at any
///   pose; a linear one is the tool's distance from the axis (revolute) or
///   the unit axis (prismatic), and only the joints after it change that
///   distance, each by at most its reach to the tool times its travel until
///   at rest (`stop_travel`, plus the tick from the start).
/// Allocation-free.
template <int N, class Jacobian>
ToolSpeedBound stop_tool_speed_bound(const Chain<N>& chain, const typename Chain<N>::JointVector& reach_from,
                                     const Jacobian& base_J_tool, const RateLimiter<N>& limiter,
                                     double period_s) noexcept {
  const auto& limits = limiter.limits();
  ToolSpeedBound bound;
  double growth = 0.0;  // how much the linear columns before joint i may grow [m]
  for (int i = chain.dofs() - 1; i >= 0; --i) {
    const double v = limiter.velocity()[i], a = limiter.acceleration()[i];
    const double top = std::abs(v) + a * a / (2.0 * limits.jerk_max[i]);
    bound.linear += (base_J_tool.col(i).template head<3>().norm() + growth) * top;
    bound.angular += base_J_tool.col(i).template tail<3>().norm() * top;
    const double travel =
        period_s * std::abs(v) + stop_travel(v, a, limits.acceleration_max[i], limits.jerk_max[i], period_s);
    growth += (chain.joint(i).type == JointType::prismatic ? 1.0 : reach_from[i]) * travel;
  }
  return bound;
}

}  // namespace duet
