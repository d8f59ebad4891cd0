#pragma once
/// @file
/// Validation of the operator's pose stream before anything moves: a
/// command that is not finite, not a rotation, beyond max_position_magnitude,
/// stamped with a non-finite time, from the future, too long before its
/// arrival, not newer than the last one, or that moved faster than a hand
/// can since the last accepted one is rejected with its reason, and the
/// validator's state stays as it was.
///
/// The speed bound holds in stamp time, and — because a stamp may lag its
/// arrival by at most max_stamp_delay and lead it by at most
/// max_stamp_ahead — in local (arrival) time too, up to those tolerances:
/// between two accepted samples with no (re-)anchor between them,
/// |Δp| ≤ max_linear_speed · (Δarrival + max_stamp_delay + max_stamp_ahead)
/// (the same for rotation). A burst of buffered samples therefore catches
/// up at most that much. After a gap longer than `max_gap` the next good sample
/// re-anchors the stream (a typed event, not a rejection): the caller
/// treats it like a fresh engage (e.g. recaptures its clutch offset).

#include <chrono>
#include <cmath>
#include <expected>
#include <optional>
#include <string_view>

#include <Eigen/Geometry>

#include <duet/core/input_error.hpp>
#include <duet/spatial/pose_error.hpp>
#include <duet/spatial/validation.hpp>
#include <duet/time/clock.hpp>

namespace duet {

enum class CommandFault {
  not_finite,          ///< NaN or infinite entries
  not_a_rotation,      ///< rotation not orthonormal, not unit, or a reflection
  out_of_range,        ///< a translation beyond max_position_magnitude: garbage, not a target
  stamp_not_finite,    ///< the stamp or the arrival time is NaN or ±inf (floating-point clocks)
  stamp_ahead,         ///< stamped further after its arrival than max_stamp_ahead: a wrong clock
  stamp_stale,         ///< stamped longer before its arrival than max_stamp_delay: too old to follow
  stamp_not_newer,     ///< dt ≤ 0: the stamp repeats or goes backwards
  position_jump,       ///< moved faster than max_linear_speed since the last accepted command
  rotation_jump,       ///< turned faster than max_angular_speed since the last accepted command
};

constexpr std::string_view to_string(CommandFault fault) noexcept {
  switch (fault) {
    case CommandFault::not_finite: return "not finite";
    case CommandFault::not_a_rotation: return "not a rotation";
    case CommandFault::out_of_range: return "translation out of range";
    case CommandFault::stamp_not_finite: return "stamp not finite";
    case CommandFault::stamp_ahead: return "stamp ahead of its arrival beyond the tolerance";
    case CommandFault::stamp_stale: return "stamp older than its arrival beyond the tolerance";
    case CommandFault::stamp_not_newer: return "stamp not newer than the last command";
    case CommandFault::position_jump: return "position moved faster than the speed bound";
    case CommandFault::rotation_jump: return "rotation turned faster than the speed bound";
  }
  return "unknown";
}

/// What an accepted sample did to the stream.
enum class CommandEvent {
  accepted,    ///< within the speed bounds of the last accepted sample
  anchored,    ///< the first sample (since construction or reset()): judged on its own
  reanchored,  ///< the first sample after a gap longer than max_gap, or after a sample whose stamp
               ///< proved to be from the future (later than this sample's arrival): judged on its own
};

/// Checks one pose stream (one VR controller → one arm). Not thread-safe:
/// one validator per stream, called from the thread that consumes it.
template <Clock C = std::chrono::steady_clock>
class PoseCommandValidator {
 public:
  using time_point = typename C::time_point;
  using duration = typename C::duration;

  struct Config {
    /// Largest speed between consecutive accepted samples [m/s], [rad/s]:
    /// the step allowed is speed × (stamp − last stamp). 4.5 m/s and
    /// 45 rad/s are 0.05 m and 0.5 rad at 90 Hz: faster than a hand moves
    /// on purpose.
    double max_linear_speed = 4.5;
    double max_angular_speed = 45.0;
    // Defaults are rounded up to whole ticks (at least one), so they stay
    // valid on a clock coarser than a millisecond.
    /// A sample stamped longer than this after the last accepted one
    /// re-anchors the stream instead of being judged by speed.
    duration max_gap = default_limit<duration>(std::chrono::milliseconds(100));
    /// A sample stamped further than this after its arrival is rejected.
    /// At most max_gap.
    duration max_stamp_ahead = default_limit<duration>(std::chrono::milliseconds(10));
    /// A sample stamped longer than this before its arrival is rejected: it
    /// tells where the hand was too long ago, and unbounded lag would let a
    /// delayed stream replay its motion faster than the hand moved.
    duration max_stamp_delay = default_limit<duration>(std::chrono::milliseconds(100));
  };

  /// Checks the config: speeds finite and positive; max_gap and
  /// max_stamp_delay positive, max_stamp_ahead zero or positive, each below
  /// duration::max() / 4 (`bounded_limit`); max_stamp_ahead ≤ max_gap.
  [[nodiscard]] static std::expected<PoseCommandValidator, InputError> create(const Config& config) noexcept {
    const auto bad = [](InputErrorCode code, const char* field) { return std::unexpected(InputError{code, field}); };
    if (!std::isfinite(config.max_linear_speed)) return bad(InputErrorCode::not_finite, "max_linear_speed");
    if (!(config.max_linear_speed > 0.0)) return bad(InputErrorCode::out_of_range, "max_linear_speed");
    if (!std::isfinite(config.max_angular_speed)) return bad(InputErrorCode::not_finite, "max_angular_speed");
    if (!(config.max_angular_speed > 0.0)) return bad(InputErrorCode::out_of_range, "max_angular_speed");
    if (!bounded_limit(config.max_gap)) return bad(InputErrorCode::out_of_range, "max_gap");
    if (!bounded_tolerance(config.max_stamp_ahead) || !(config.max_stamp_ahead <= config.max_gap))
      return bad(InputErrorCode::out_of_range, "max_stamp_ahead");
    if (!bounded_limit(config.max_stamp_delay)) return bad(InputErrorCode::out_of_range, "max_stamp_delay");
    return PoseCommandValidator(config);
  }

  /// The default config (valid by construction).
  PoseCommandValidator() noexcept = default;

  /// Accepts (and remembers) the sample stamped `stamp` that arrived at
  /// `received_at` (local clock), or rejects it and changes nothing. Time
  /// arithmetic is overflow-safe. noexcept, allocation-free.
  std::expected<CommandEvent, CommandFault> check(time_point stamp, const Eigen::Isometry3d& base_T_target,
                                                  time_point received_at) noexcept {
    if (auto ok = validate_bounded_pose(base_T_target, "base_T_target"); !ok) {
      switch (ok.error().code) {
        case InputErrorCode::not_finite: return std::unexpected(CommandFault::not_finite);
        case InputErrorCode::out_of_range: return std::unexpected(CommandFault::out_of_range);
        default: return std::unexpected(CommandFault::not_a_rotation);
      }
    }
    if (!finite_time(stamp) || !finite_time(received_at)) return std::unexpected(CommandFault::stamp_not_finite);
    if (stamp > received_at && !within(received_at, stamp, config_.max_stamp_ahead))
      return std::unexpected(CommandFault::stamp_ahead);
    if (stamp < received_at && !within(stamp, received_at, config_.max_stamp_delay))
      return std::unexpected(CommandFault::stamp_stale);
    CommandEvent event = CommandEvent::anchored;
    if (last_) {
      // The last stamp is later than this arrival, which came after the
      // last one's: it was from the future (within the tolerance, but
      // wrong). Judging by it would lock out the honest samples after it,
      // so this one re-anchors instead.
      const bool last_from_future = last_->stamp > received_at && !(received_at < last_->received_at);
      if (!(stamp > last_->stamp)) {
        if (!last_from_future) return std::unexpected(CommandFault::stamp_not_newer);
        event = CommandEvent::reanchored;
      } else if (within(last_->stamp, stamp, config_.max_gap)) {
        const double dt_s = std::chrono::duration<double>(saturating_difference(stamp, last_->stamp)).count();
        const Vector6d step = pose_error(last_->pose, base_T_target);
        if (step.head<3>().norm() > config_.max_linear_speed * dt_s)
          return std::unexpected(CommandFault::position_jump);
        if (step.tail<3>().norm() > config_.max_angular_speed * dt_s)
          return std::unexpected(CommandFault::rotation_jump);
        event = CommandEvent::accepted;
      } else {
        event = CommandEvent::reanchored;
      }
    }
    last_ = Accepted{stamp, received_at, base_T_target};
    return event;
  }

  /// Forget the last accepted sample: the next one is judged on its own.
  /// Call when the stream (re)starts, e.g. on every entry to ACTIVE.
  void reset() noexcept { last_.reset(); }

  [[nodiscard]] bool has_reference() const noexcept { return last_.has_value(); }
  [[nodiscard]] const Config& config() const noexcept { return config_; }

 private:
  explicit PoseCommandValidator(const Config& config) noexcept : config_(config) {}

  struct Accepted {
    time_point stamp;
    time_point received_at;
    Eigen::Isometry3d pose;
  };
  Config config_{};
  std::optional<Accepted> last_;
};

}  // namespace duet
