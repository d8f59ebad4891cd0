#pragma once
/// @file
/// Singularities as a `Penalty`: below a manipulability w_slow, motion that
/// lowers the manipulability further is slowed, linearly to a halt at
/// w_halt (as MoveIt Servo slows and halts by condition number); motion that
/// raises it is never slowed, so an arm can always leave a singularity.
/// Whether the motion lowers it is measured, not guessed: the manipulability
/// one look-ahead step along the command (its own Jacobian, its own buffers).

#include <algorithm>
#include <cmath>
#include <expected>

#include <duet/control/penalty.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/kinematics/manipulability.hpp>

namespace duet {

struct SingularityPenaltyConfig {
  double slow_below = 0.02;   ///< w_slow: motion towards lower w is slowed below this
  double halt_at = 0.004;     ///< w_halt (< w_slow): and halted here
  double look_ahead_s = 0.05; ///< the step along the command that measures dw [s]
};

template <int N>
class SingularityPenalty {
 public:
  static std::expected<SingularityPenalty, InputError> create(const DualArmModel<N>& robot,
                                                              const SingularityPenaltyConfig& config = {}) {
    const auto& c = config;
    if (!std::isfinite(c.slow_below) || !std::isfinite(c.halt_at) || !std::isfinite(c.look_ahead_s))
      return std::unexpected(InputError{InputErrorCode::not_finite, "singularity"});
    if (!(c.halt_at >= 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, "halt_at"});
    if (!(c.slow_below > c.halt_at)) return std::unexpected(InputError{InputErrorCode::out_of_range, "slow_below"});
    if (!(c.look_ahead_s > 0.0 && c.look_ahead_s <= 1.0))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "look_ahead_s"});
    return SingularityPenalty(robot, config);
  }

  PenaltyOutcome apply(const PenaltyInput<N>& in, DualCommand<N>& qd) noexcept {
    PenaltyOutcome outcome;
    outcome.left_cause = outcome.right_cause = FeedbackCause::singularity;
    const int n = in.robot.left.dofs();
    for (int arm = 0; arm < 2; ++arm) {
      if (!(arm == 0 ? in.left_active : in.right_active)) continue;
      const Chain<N>& chain = arm == 0 ? in.robot.left : in.robot.right;
      KinematicsData<N>& now = now_[arm];
      now.base_J_tool = (arm == 0 ? in.left : in.right).base_J_tool;
      const double w = manipulability(now);
      if (!(w < config_.slow_below)) continue;
      auto segment = qd.segment(arm * n, n);
      q_ahead_ = (arm == 0 ? in.left.q : in.right.q) + config_.look_ahead_s * segment;
      compute_tool_jacobian(chain, ahead_[arm], q_ahead_);
      const double w_ahead = manipulability(ahead_[arm]);
      if (!(w_ahead < w)) continue;  // leaving the singularity: never slowed
      const double s = std::clamp((w - config_.halt_at) / (config_.slow_below - config_.halt_at), 0.0, 1.0);
      segment *= s;
    }
    return outcome;
  }

 private:
  SingularityPenalty(const DualArmModel<N>& robot, const SingularityPenaltyConfig& config)
      : config_(config),
        now_{KinematicsData<N>(robot.left), KinematicsData<N>(robot.right)},
        ahead_{KinematicsData<N>(robot.left), KinematicsData<N>(robot.right)},
        q_ahead_(Chain<N>::JointVector::Zero(robot.left.dofs())) {}

  SingularityPenaltyConfig config_;
  KinematicsData<N> now_[2];
  KinematicsData<N> ahead_[2];
  typename Chain<N>::JointVector q_ahead_;
};

}  // namespace duet
