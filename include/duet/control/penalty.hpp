#pragma once
/// @file
/// The `Penalty` concept: one soft stage of the dual-arm tick, which shapes
/// the joint velocity command of both arms (14 joints, left then right)
/// between the resolved-rate step and the hard layer (limiter, braking
/// guard, output monitor). A user adds their own by writing a type that
/// satisfies it and naming it in `DualArmController<N, Clock, Penalties...>`;
/// nothing in duet needs editing (see examples/03_custom_penalty.cpp).
///
/// A penalty can only make things safer or slower in intent, but it is not
/// trusted: whatever it returns goes through the limiter, the braking guard
/// and the output monitor, so a penalty that returns NaN or doubles the
/// speed ends in a controlled stop, never in motion.

#include <concepts>
#include <type_traits>
#include <cstdint>

#include <Eigen/Core>

#include <duet/collision/collision_data.hpp>
#include <duet/collision/collision_model.hpp>
#include <duet/control/feedback.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/dual_arm.hpp>

namespace duet {

/// Both arms' joint velocities, left then right (dim 2N).
template <int N>
using DualCommand = Eigen::Matrix<double, (N == Eigen::Dynamic ? Eigen::Dynamic : 2 * N), 1>;

/// What every penalty sees, computed once per tick by the controller. All
/// references stay valid for the call only.
template <int N>
struct PenaltyInput {
  const DualArmModel<N>& robot;
  /// Forward kinematics and tool Jacobians at the positions the command
  /// starts from (each arm's base frame; `robot.root_T_*_base` maps to root).
  const KinematicsData<N>& left;
  const KinematicsData<N>& right;
  /// Distances of every pair at those positions (self-collision and
  /// configured obstacles), from `compute_distances`.
  const CollisionModel& collision_model;
  const CollisionData& collision_data;
  double dt;  ///< the control period [s]
  /// Which arms are ACTIVE this tick: a penalty must not move an arm that is
  /// not (its entries of qd are zero and must stay so).
  bool left_active;
  bool right_active;
};

/// What a penalty reports. The controller measures how much each stage
/// slowed each arm itself; the penalty only names the cause.
struct PenaltyOutcome {
  /// Stop both arms now (a collision, a failed query, invalid input): the
  /// controller starts SAFE-STOP with the penalty's cause.
  bool stop = false;
  FeedbackCause left_cause = FeedbackCause::penalty;
  FeedbackCause right_cause = FeedbackCause::penalty;
  int left_index = -1;   ///< the joint or pair behind it, for feedback (−1: none)
  int right_index = -1;
  bool index_is_pair = false;  ///< the indices name collision pairs, not joints
};

/// A penalty for arms of N joints. The user builds it (allocating is
/// allowed there) and hands it to `DualArmController::create`, which keeps it.
/// - `apply(input, qd)` shapes qd in place. It is `noexcept` because the
///   tick may not throw; it must not allocate or lock either (the tick's
///   test proves that for duet's own penalties).
/// - The controller moves it into place, so a move must not throw.
template <class P, int N>
concept Penalty = std::is_nothrow_move_constructible_v<P> &&
    requires(P& penalty, const PenaltyInput<N>& input, DualCommand<N>& qd) {
      { penalty.apply(input, qd) } noexcept -> std::same_as<PenaltyOutcome>;
    };

}  // namespace duet
