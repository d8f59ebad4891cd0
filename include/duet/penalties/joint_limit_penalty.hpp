#pragma once
/// @file
/// Joint position limits as a `Penalty`: within the influence distance pi of
/// a limit, the velocity towards it is bounded by ξ·(d − ps)/(pi − ps)
/// (Robotics Toolbox's velocity damper), so a joint slows smoothly and stops
/// at ps from its limit whatever an earlier penalty asked. The limiter still
/// enforces the hard limit (braking in time) after it.

#include <algorithm>
#include <cmath>
#include <expected>

#include <duet/control/penalty.hpp>

namespace duet {

struct JointLimitPenaltyConfig {
  double influence_distance = 0.2;  ///< pi [rad]
  double stop_distance = 0.02;      ///< ps [rad], 0 ≤ ps < pi
  double gain = 1.0;                ///< ξ [rad/s]
};

template <int N>
class JointLimitPenalty {
 public:
  static std::expected<JointLimitPenalty, InputError> create(const JointLimitPenaltyConfig& config = {}) {
    const auto& c = config;
    if (!std::isfinite(c.influence_distance) || !std::isfinite(c.stop_distance) || !std::isfinite(c.gain))
      return std::unexpected(InputError{InputErrorCode::not_finite, "joint_limit"});
    if (!(c.stop_distance >= 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, "stop_distance"});
    if (!(c.influence_distance > c.stop_distance))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "influence_distance"});
    if (!(c.gain >= 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, "gain"});
    return JointLimitPenalty(config);
  }
  JointLimitPenalty() noexcept = default;

  PenaltyOutcome apply(const PenaltyInput<N>& in, DualCommand<N>& qd) noexcept {
    PenaltyOutcome outcome;
    outcome.left_cause = outcome.right_cause = FeedbackCause::joint_limit;
    const int n = in.robot.left.dofs();
    for (int arm = 0; arm < 2; ++arm) {
      if (!(arm == 0 ? in.left_active : in.right_active)) continue;
      const Chain<N>& chain = arm == 0 ? in.robot.left : in.robot.right;
      const auto& q = arm == 0 ? in.left.q : in.right.q;
      double tightest = 1.0;
      for (int i = 0; i < n; ++i) {
        if (!chain.joint(i).limits.has_position_limits()) continue;
        double& v = qd[arm * n + i];
        const double upper = bound(chain.q_max()[i] - q[i]), lower = -bound(q[i] - chain.q_min()[i]);
        const double before = v;
        v = std::clamp(v, std::min(lower, 0.0), std::max(upper, 0.0));
        if (v != before && std::abs(before) > 0.0 && std::abs(v / before) < tightest) {
          tightest = std::abs(v / before);
          (arm == 0 ? outcome.left_index : outcome.right_index) = i;
        }
      }
    }
    return outcome;
  }

 private:
  explicit JointLimitPenalty(const JointLimitPenaltyConfig& config) noexcept : config_(config) {}
  /// The largest speed towards a limit d [rad] away (negative inside ps: move back).
  [[nodiscard]] double bound(double d) const noexcept {
    if (d >= config_.influence_distance) return std::numeric_limits<double>::infinity();
    return config_.gain * (d - config_.stop_distance) / (config_.influence_distance - config_.stop_distance);
  }
  JointLimitPenaltyConfig config_{};
};

}  // namespace duet
