#pragma once
/// @file
/// Everything a lab tunes in the dual-arm controller, in one value: rates,
/// timeouts, the mapping from the operator to the robot, the resolved-rate
/// step, the penalties' parameters and the hard limits. Each part is the
/// config of the component that uses it; `DualArmController::create`
/// validates all of them and names the first bad field ("limiter.jerk").
/// `duet/config/controller_json.hpp` reads it from a JSON file.

#include <chrono>
#include <cstdint>
#include <string_view>

#include <duet/collision/collision_data.hpp>
#include <duet/control/teleop_mapping.hpp>
#include <duet/ik/resolved_rate.hpp>
#include <duet/penalties/self_collision.hpp>
#include <duet/safety/command_validation.hpp>
#include <duet/safety/dead_man_fsm.hpp>
#include <duet/safety/enabling_device.hpp>
#include <duet/safety/rate_limiter.hpp>

namespace duet {

/// One dead-man per arm (each hand's grip enables its own arm), or one for
/// both (both grips held in the middle enable both arms; releasing either,
/// a panic squeeze or a fault on either stops both).
enum class DeadManMode : std::uint8_t { per_arm, shared };

constexpr std::string_view to_string(DeadManMode mode) noexcept {
  return mode == DeadManMode::shared ? "shared" : "per_arm";
}

/// The trigger (0 released … 1 pulled) to the gripper command.
enum class GripperMode : std::uint8_t {
  binary,    ///< open or closed, with hysteresis
  position,  ///< the trigger's value is the closing fraction
};

struct GripperConfig {
  GripperMode mode = GripperMode::binary;
  double close_above = 0.6;  ///< binary: closes when the trigger is above this
  double open_below = 0.4;   ///< binary: opens when the trigger is below this (< close_above)
};

/// The tool speed cap on the final command (ISO 10218-1's reduced speed is
/// 0.25 m/s), when enabled.
struct ToolSpeedCapConfig {
  bool enabled = false;
  double max_linear_speed = 0.25;   ///< [m/s]
  double max_angular_speed = 1.0;   ///< [rad/s]
  /// The command is capped this fraction below the caps, in [0, 1): the
  /// limiter's lag may carry the tool a little past what it was asked.
  double margin = 0.05;
};

template <Clock C = std::chrono::steady_clock>
struct ControllerConfig {
  using duration = typename C::duration;

  /// The tick's period [s]: 1 kHz, as the Gen3's low-level loop.
  double period_s = 0.001;
  /// The operator stream is read this long in the past, so that a sample
  /// after the read time has normally arrived and the controller
  /// interpolates between two real samples instead of extrapolating.
  /// About two periods of the 90 Hz stream.
  duration operator_delay = std::chrono::duration_cast<duration>(std::chrono::milliseconds(25));
  /// The operator stream's buffer: no interpolation across a wider gap.
  duration operator_max_gap = std::chrono::duration_cast<duration>(std::chrono::milliseconds(60));

  /// The target's velocity, fed forward into the resolved-rate step, is
  /// the mapped hand's motion over this window before the read time
  /// (zero: no feed-forward; the tool then lags v / gain behind a hand
  /// moving at v). About two samples of the 90 Hz stream, which smooths the
  /// tracker's jitter.
  duration feed_forward_window = std::chrono::duration_cast<duration>(std::chrono::milliseconds(20));

  DeadManMode dead_man = DeadManMode::per_arm;
  typename DeadManFsm<C>::Config fsm{};
  EnablingDevice::Config enabling_device{};
  typename PoseCommandValidator<C>::Config validation{};

  /// Per arm: the VR world in the root frame, scaling, relative or absolute.
  TeleopMappingConfig left_mapping{};
  TeleopMappingConfig right_mapping{};

  ResolvedRateConfig resolved_rate{};
  SelfCollisionConfig collision{};
  RateLimiterConfig limiter{};
  ToolSpeedCapConfig tool_speed_cap{};
  GripperConfig gripper{};

  /// The measured joints may lag the commanded path by at most this [rad]
  /// (the robot does not follow: blocked, a driver fault): else SAFE-STOP.
  double max_tracking_error = 0.1;
  /// The output monitor's relative tolerance on the rate limits, and its
  /// absolute tolerance on distances [m] and positions [rad] (round-off).
  double monitor_relative_tolerance = 1e-6;
  double monitor_absolute_tolerance = 1e-9;
};

}  // namespace duet
