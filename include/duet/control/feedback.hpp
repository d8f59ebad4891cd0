#pragma once
/// @file
/// What the controller says about each arm on every tick, besides the
/// command: why the motion is not what the operator asked for, and how much
/// (the haptic intensity a VR front-end plays back to the hand).

#include <cstdint>
#include <string_view>

namespace duet {

/// The main reason an arm's motion differs from the operator's, strongest
/// first when several act at once (the stage that removed the most speed).
enum class FeedbackCause : std::uint8_t {
  tracking,        ///< the command follows the operator
  joint_limit,     ///< a joint near its position limit
  singularity,     ///< the arm near a singular configuration
  self_collision,  ///< a pair of the robot's own links (arm–arm, arm–torso, arm–self)
  environment,     ///< an arm link near a configured obstacle (table, wall, …)
  saturation,      ///< the joint speed, acceleration or jerk limits, or the tool speed cap
  out_of_reach,    ///< the target is beyond the workspace: the arm stretches towards it
  no_target,       ///< no operator sample for this tick (not yet, a gap, or not tracked): braking
  stopped,         ///< the arm is not ACTIVE (IDLE or SAFE-STOP)
  penalty,         ///< a user penalty
};

constexpr std::string_view to_string(FeedbackCause cause) noexcept {
  switch (cause) {
    case FeedbackCause::tracking: return "tracking";
    case FeedbackCause::joint_limit: return "joint limit";
    case FeedbackCause::singularity: return "singularity";
    case FeedbackCause::self_collision: return "self-collision";
    case FeedbackCause::environment: return "environment";
    case FeedbackCause::saturation: return "saturation";
    case FeedbackCause::out_of_reach: return "out of reach";
    case FeedbackCause::no_target: return "no target";
    case FeedbackCause::stopped: return "stopped";
    case FeedbackCause::penalty: return "user penalty";
  }
  return "unknown";
}

struct ArmFeedback {
  FeedbackCause cause = FeedbackCause::stopped;
  /// In [0, 1]: 0 when the arm moves as the operator asks, rising to 1 as the
  /// command is damped away (1 − |sent| / |asked|, joint speeds weighted by
  /// their limits), 1 when stopped by a safety stage.
  double intensity = 0.0;
  int joint = -1;  ///< the joint (of this arm) that limited it, where one did
  int pair = -1;   ///< the collision model's pair that limited it, where one did
  /// Share of the commanded tool twist the resolved-rate step achieved [0, 1].
  double achieved_ratio = 1.0;
};

}  // namespace duet
