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
/// to the tool at any q with the prismatic joints within their limits
/// (`Chain::reach` from that joint on): turning about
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

/// The tool's speeds |v| and |ω| of the twist base_J_tool·q̇, exactly.
template <class Jacobian, class QDot>
ToolSpeedBound tool_speeds(const Jacobian& base_J_tool, const QDot& qd) noexcept {
  return {(base_J_tool.template topRows<3>() * qd).norm(), (base_J_tool.template bottomRows<3>() * qd).norm()};
}

namespace detail {
template <int N, class Jacobian, class Offset>
ToolSpeedBound stop_tool_speed_bound(const Chain<N>& chain, const typename Chain<N>::JointVector& reach_from,
                                     const Jacobian& base_J_tool, const RateLimiter<N>& limiter, double period_s,
                                     const Offset& offset_from_J) noexcept {
  const auto& limits = limiter.limits();
  ToolSpeedBound bound;
  double growth = 0.0;  // how much the linear columns before joint i may grow [m]
  for (int i = chain.dofs() - 1; i >= 0; --i) {
    const double v = limiter.velocity()[i], a = limiter.acceleration()[i];
    const double top = std::abs(v) + a * a / (2.0 * limits.jerk_max[i]);
    bound.linear += (base_J_tool.col(i).template head<3>().norm() + growth) * top;
    bound.angular += base_J_tool.col(i).template tail<3>().norm() * top;
    const double travel = offset_from_J(i) + period_s * std::abs(v) +
                          stop_travel(v, a, limits.acceleration_max[i], limits.jerk_max[i], period_s);
    growth += (chain.joint(i).type == JointType::prismatic ? 1.0 : reach_from[i]) * travel;
  }
  return bound;
}
}  // namespace detail

/// Bounds |v| and |ω| of the tool twist J(q)·q̇ at every tick of
/// `limiter.brake()` from the limiter's state, at every q the stop passes,
/// given base_J_tool at the tick's start (one period before the limiter's
/// position) and `reach_from = reach_from_joints(chain)` (so, as it does,
/// with the prismatic joints within their limits):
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
  return detail::stop_tool_speed_bound(chain, reach_from, base_J_tool, limiter, period_s, [](int) { return 0.0; });
}

/// The same bound with base_J_tool taken at q_ref, anywhere: `q_start` is
/// the tick's start (one period before the limiter's position). The joints
/// turn |q_start − q_ref| more on the way from where J was taken, which
/// the columns' growth counts too.
template <int N, class Jacobian, class QRef, class QStart>
ToolSpeedBound stop_tool_speed_bound(const Chain<N>& chain, const typename Chain<N>::JointVector& reach_from,
                                     const Jacobian& base_J_tool, const Eigen::MatrixBase<QRef>& q_ref,
                                     const Eigen::MatrixBase<QStart>& q_start, const RateLimiter<N>& limiter,
                                     double period_s) noexcept {
  return detail::stop_tool_speed_bound(chain, reach_from, base_J_tool, limiter, period_s,
                                       [&](int i) { return std::abs(q_start[i] - q_ref[i]); });
}

/// Bounds |v| and |ω| of the tool twist J(q)·q̇ from the Jacobian at
/// another configuration, `base_J_tool_ref` = J(q_ref), without computing
/// J(q): what lets a simulated stop take the Jacobian only where the joints
/// have turned far enough to matter. With δ = q − q_ref,
/// - an angular column is joint i's axis: only the revolute joints before i
///   turn it, by at most the sum of their |δ_j| (angles of composed
///   rotations add at most);
/// - a linear column is the axis crossed with the tool's offset from the
///   joint: in joint i's frame the offset moves by at most
///   Σ_{j>i} reach_j·|δ_j| (revolute; |δ_j| prismatic), and the frame turns
///   by at most Σ_{j≤i} |δ_j| (revolute), moving the column by that times
///   its length;
/// so |J(q)·q̇| ≤ |J(q_ref)·q̇| + Σ_i |q̇_i|·(how far column i can move), for
/// the linear and the angular rows apart. Exact at q = q_ref.
/// `reach_from = reach_from_joints(chain)`; prismatic positions within
/// their limits (as `reach_from` assumes). Allocation-free.
template <int N, class Jacobian, class QRef, class Q, class QDot>
ToolSpeedBound tool_speed_bound_near(const Chain<N>& chain, const typename Chain<N>::JointVector& reach_from,
                                     const Jacobian& base_J_tool_ref, const Eigen::MatrixBase<QRef>& q_ref,
                                     const Eigen::MatrixBase<Q>& q, const Eigen::MatrixBase<QDot>& qd) noexcept {
  ToolSpeedBound bound = tool_speeds(base_J_tool_ref, qd);
  double turned = 0.0;        // Σ_{j<i} |δ_j| of the revolute joints
  double speed_before = 0.0;  // Σ_{j<i} |q̇_j|
  for (int i = 0; i < chain.dofs(); ++i) {
    const double delta = std::abs(q[i] - q_ref[i]), speed = std::abs(qd[i]);
    const bool revolute = chain.joint(i).type != JointType::prismatic;
    // Joint i moves the tool's offset in the frames of the joints before
    // it (summed this way round, every term is added, none subtracted).
    bound.linear += (revolute ? reach_from[i] : 1.0) * delta * speed_before;
    if (revolute) bound.angular += speed * turned;
    const double frame_turn = turned + (revolute ? delta : 0.0);
    bound.linear += speed * frame_turn * base_J_tool_ref.col(i).template head<3>().norm();
    if (revolute) turned += delta;
    speed_before += speed;
  }
  return bound;
}

}  // namespace duet
