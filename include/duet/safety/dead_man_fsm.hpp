#pragma once
/// @file
/// The dead-man state machine IDLE / ACTIVE / SAFE-STOP that decides whether
/// an arm may follow the operator at all.
///
/// Enabling (IDLE → ACTIVE) needs, at that tick, all of:
///   - the enabling device in its middle position, and *armed*: seen
///     released since the last enabling and since the last de-arming event
///     (a panic position, a device fault, `fault()`, `link_lost()`, the
///     start of a SAFE-STOP, or an update at which any enabling condition
///     below did not hold or was lost since the previous update — link
///     down, heartbeat stale or a silence longer than the timeout between
///     two heartbeats, robot state stale or a gap longer than its age
///     between two — each while the device is not released). Enabling is
///     an operator action: after any loss of the conditions the operator
///     releases fully before the arm may enable again; conditions coming
///     back never enable on their own. So panic → middle never enables,
///     from any state, however the grip jumps;
///   - no latched fault: `fault()` holds until `clear_fault()`, in every state;
///   - the link up, and an accepted heartbeat *received* (on the local clock)
///     no longer than `heartbeat_timeout` ago;
///   - a robot state received no longer than `max_robot_state_age` ago.
/// When it is refused, `why_not_enabled()` says why (a typed reason).
///
/// While ACTIVE, at each update:
///   - a fault, a device fault, a lost link, a stale heartbeat, a stale robot
///     state or a panic (any of them seen since the last update, even if
///     gone again: a heartbeat or robot-state silence longer than its limit
///     between two arrivals counts, however late the update runs) → SAFE-STOP, a category-1 stop that runs to standstill
///     whatever happens meanwhile; then IDLE once the link is healthy (and,
///     if configured, after a reset() given after the stop began);
///   - otherwise a release (seen since the last update) → IDLE, with a
///     nominal controlled stop.
/// Every transition carries its reason and time; time comes from the caller
/// (`now`, on clock C), so tests drive it explicitly. Every time comparison
/// is overflow-safe (`within`), so extreme stamps read as stale, never fresh.
///
/// Every input and `update` are noexcept and allocation-free.

#include <chrono>
#include <cstdint>
#include <expected>
#include <optional>
#include <string_view>

#include <duet/core/input_error.hpp>
#include <duet/safety/enabling_device.hpp>
#include <duet/time/clock.hpp>

namespace duet {

enum class ArmState { idle, active, safe_stop };

enum class TransitionReason {
  enabled,                ///< IDLE → ACTIVE: all conditions met
  released,               ///< ACTIVE → IDLE: the operator let go
  panic,                  ///< ACTIVE → SAFE-STOP: squeezed to panic
  heartbeat_timeout,      ///< ACTIVE → SAFE-STOP: no heartbeat received within the timeout
  link_lost,              ///< ACTIVE → SAFE-STOP: the transport says the link is gone
  fault,                  ///< ACTIVE → SAFE-STOP: a fault reported by the controller (NaN, FCL, …)
  enabling_device_fault,  ///< ACTIVE → SAFE-STOP: the grip reading is not finite
  robot_state_stale,      ///< ACTIVE → SAFE-STOP: no robot state within max_robot_state_age
  stopped,                ///< SAFE-STOP → IDLE: at standstill, link healthy (and reset if required)
};

/// Why the machine is not (or did not become) ACTIVE at the last update.
enum class NotEnabledReason {
  none,                   ///< ACTIVE; or IDLE right after a SAFE-STOP ended, with nothing
                          ///< blocking: it enables at the next update (one transition per update)
  not_updated,            ///< update() was never called
  stopping,               ///< SAFE-STOP: the stop has not reached standstill
  link_down,              ///< no link / heartbeat stale (also keeps SAFE-STOP from ending)
  reset_required,         ///< SAFE-STOP at standstill, waiting for reset()
  fault,                  ///< a fault is latched: clear_fault() first
  enabling_device_fault,  ///< the grip reading is not finite
  device_released,        ///< the device is released (or panic-pressed, below)
  device_panic,
  not_rearmed,            ///< middle, but no full release since the last enable / stop / panic / fault
  engaging,               ///< middle, but for less than engage_hold
  no_heartbeat,           ///< no accepted heartbeat yet
  heartbeat_stale,        ///< the last accepted heartbeat was received too long ago
  no_robot_state,         ///< no robot state yet (never start from zero angles)
  robot_state_stale,      ///< the last robot state was received too long ago
};

enum class HeartbeatStatus {
  accepted,              ///< counts as a sign of life received at `received_at`
  rejected_stamp_ahead,  ///< stamped further ahead of its arrival than max_stamp_ahead: ignored
  rejected_stamp_stale,  ///< stamped longer before its arrival than max_heartbeat_delay: ignored
  rejected_not_finite,   ///< the stamp or the receive time is NaN or ±inf (floating-point clocks): ignored
};

constexpr std::string_view to_string(ArmState s) noexcept {
  switch (s) {
    case ArmState::idle: return "IDLE";
    case ArmState::active: return "ACTIVE";
    case ArmState::safe_stop: return "SAFE-STOP";
  }
  return "?";
}

constexpr std::string_view to_string(TransitionReason r) noexcept {
  switch (r) {
    case TransitionReason::enabled: return "enabled";
    case TransitionReason::released: return "released";
    case TransitionReason::panic: return "panic";
    case TransitionReason::heartbeat_timeout: return "heartbeat timeout";
    case TransitionReason::link_lost: return "link lost";
    case TransitionReason::fault: return "fault";
    case TransitionReason::enabling_device_fault: return "enabling device fault";
    case TransitionReason::robot_state_stale: return "robot state stale";
    case TransitionReason::stopped: return "stopped";
  }
  return "?";
}

constexpr std::string_view to_string(NotEnabledReason r) noexcept {
  switch (r) {
    case NotEnabledReason::none: return "none";
    case NotEnabledReason::not_updated: return "not updated";
    case NotEnabledReason::stopping: return "stopping";
    case NotEnabledReason::link_down: return "link down";
    case NotEnabledReason::reset_required: return "reset required";
    case NotEnabledReason::fault: return "fault latched";
    case NotEnabledReason::enabling_device_fault: return "enabling device fault";
    case NotEnabledReason::device_released: return "device released";
    case NotEnabledReason::device_panic: return "device in panic";
    case NotEnabledReason::not_rearmed: return "device not re-armed by a full release";
    case NotEnabledReason::engaging: return "device held in the middle for less than engage_hold";
    case NotEnabledReason::no_heartbeat: return "no heartbeat";
    case NotEnabledReason::heartbeat_stale: return "heartbeat stale";
    case NotEnabledReason::no_robot_state: return "no robot state";
    case NotEnabledReason::robot_state_stale: return "robot state stale";
  }
  return "?";
}

template <Clock C>
struct Transition {
  ArmState from;
  ArmState to;
  TransitionReason reason;
  typename C::time_point at;
};

/// One heartbeat of the operator stream: when it arrived on the local clock,
/// and the stamp it carries (the operator's send time, mapped to the local
/// clock, e.g. by `ClockOffset`).
template <Clock C>
struct Heartbeat {
  typename C::time_point received_at;
  typename C::time_point stamp;
};

template <Clock C = std::chrono::steady_clock>
class DeadManFsm {
 public:
  using time_point = typename C::time_point;
  using duration = typename C::duration;

  struct Config {
    // Defaults are rounded up to whole ticks (at least one), so they stay
    // valid on a clock coarser than a millisecond.
    /// ACTIVE needs a heartbeat received no longer ago than this.
    duration heartbeat_timeout = default_limit<duration>(std::chrono::milliseconds(100));
    /// ACTIVE needs a robot state received no longer ago than this.
    duration max_robot_state_age = default_limit<duration>(std::chrono::milliseconds(50));
    /// A heartbeat stamped further than this after its arrival is rejected
    /// (a wrong clock, not a sign of life); it changes nothing.
    duration max_stamp_ahead = default_limit<duration>(std::chrono::milliseconds(10));
    /// A heartbeat stamped longer than this before its arrival is rejected:
    /// it proves only that the operator was alive back then. At most
    /// heartbeat_timeout: an older proof of life is no proof of a fresh one.
    duration max_heartbeat_delay = default_limit<duration>(std::chrono::milliseconds(100));
    /// Leaving SAFE-STOP also needs an explicit reset().
    bool reset_required_after_safe_stop = false;
    /// ACTIVE needs the device in the middle position without a break for
    /// this long, so a chattering contact or link does not re-enable the
    /// arm at every closure. Zero: at once.
    duration engage_hold = duration::zero();
  };

  /// Checks the config: heartbeat_timeout, max_robot_state_age and
  /// max_heartbeat_delay positive, max_stamp_ahead zero or positive, each
  /// below duration::max() / 4 (`bounded_limit`); max_heartbeat_delay ≤
  /// heartbeat_timeout; max_stamp_ahead ≤ heartbeat_timeout.
  [[nodiscard]] static std::expected<DeadManFsm, InputError> create(const Config& config) noexcept {
    const auto bad = [](const char* field) { return std::unexpected(InputError{InputErrorCode::out_of_range, field}); };
    if (!bounded_limit(config.heartbeat_timeout)) return bad("heartbeat_timeout");
    if (!bounded_limit(config.max_robot_state_age)) return bad("max_robot_state_age");
    if (!bounded_tolerance(config.max_stamp_ahead) || !(config.max_stamp_ahead <= config.heartbeat_timeout))
      return bad("max_stamp_ahead");
    if (!bounded_limit(config.max_heartbeat_delay) || !(config.max_heartbeat_delay <= config.heartbeat_timeout))
      return bad("max_heartbeat_delay");
    if (!bounded_tolerance(config.engage_hold)) return bad("engage_hold");
    return DeadManFsm(config);
  }

  /// The default config (valid by construction).
  DeadManFsm() noexcept = default;

  // Inputs: each may come at any time, in any order, any number per update.

  /// A robot state (joint measurement) arrived at `received_at` (local clock).
  /// A gap longer than max_robot_state_age since the previous one is a loss
  /// of the conditions even if the update comes only after it. A non-finite
  /// time (floating-point clocks) is ignored.
  void robot_state_received(time_point received_at) noexcept {
    if (!finite_time(received_at)) return;
    if (robot_state_at_ && !within(*robot_state_at_, received_at, config_.max_robot_state_age))
      robot_state_gap_seen_ = true;
    robot_state_at_ = received_at;
  }

  /// A heartbeat arrived. Freshness is judged by `received_at` alone; the
  /// stamp only decides whether the heartbeat is believed. A rejected one
  /// changes nothing (in particular it cannot lock out later good ones).
  HeartbeatStatus heartbeat(const Heartbeat<C>& beat) noexcept {
    if (!finite_time(beat.stamp) || !finite_time(beat.received_at)) return HeartbeatStatus::rejected_not_finite;
    if (beat.stamp > beat.received_at && !within(beat.received_at, beat.stamp, config_.max_stamp_ahead))
      return HeartbeatStatus::rejected_stamp_ahead;
    if (beat.stamp < beat.received_at && !within(beat.stamp, beat.received_at, config_.max_heartbeat_delay))
      return HeartbeatStatus::rejected_stamp_stale;
    // A silence longer than the timeout since the previous accepted one
    // (or a receive time that went back) is seen even if no update ran
    // during it (a stalled control loop).
    if (heartbeat_at_ && !within(*heartbeat_at_, beat.received_at, config_.heartbeat_timeout))
      heartbeat_gap_seen_ = true;
    // The latest call wins (not the latest time): one bogus receive time
    // from the future cannot hold freshness hostage.
    heartbeat_at_ = beat.received_at;
    link_up_ = true;
    return HeartbeatStatus::accepted;
  }
  /// A heartbeat without a stamp of its own: a sign of life at `received_at`.
  HeartbeatStatus heartbeat(time_point received_at) noexcept { return heartbeat({received_at, received_at}); }

  /// The transport reports the link gone: de-arms the device, and an ACTIVE
  /// arm stops at the next update even if a heartbeat came meanwhile.
  void link_lost() noexcept {
    link_up_ = false;
    link_lost_seen_ = true;
    armed_ = false;
  }

  void enable_device(EnablePosition position) noexcept {
    device_ = position;
    switch (position) {
      case EnablePosition::released: armed_ = true; released_seen_ = true; break;
      case EnablePosition::middle: break;
      case EnablePosition::panic: armed_ = false; panic_seen_ = true; break;
      case EnablePosition::fault: armed_ = false; device_fault_seen_ = true; break;
    }
  }

  /// A fault (NaN command, FCL error, …): stops an ACTIVE arm and blocks
  /// enabling, in every state, until clear_fault(); also de-arms the device.
  void fault() noexcept {
    fault_latched_ = true;
    fault_seen_ = true;
    armed_ = false;
  }
  /// The caller vouches that the fault's cause is gone. A fault raised since
  /// the last update still stops an ACTIVE arm.
  void clear_fault() noexcept { fault_latched_ = false; }
  /// Acknowledges a SAFE-STOP (when the config requires it). Only a reset
  /// given after the stop began may end it.
  void reset() noexcept { reset_requested_ = true; }

  /// Advances the machine at time `now`. `at_standstill` tells whether the
  /// stop that SAFE-STOP runs has finished. Returns this tick's transition.
  std::optional<Transition<C>> update(time_point now, bool at_standstill) noexcept {
    // Any loss of the enabling conditions de-arms (unless released right
    // now), in every state: a condition coming back is no operator action.
    if (conditions_lost(now) && device_ != EnablePosition::released) armed_ = false;
    // Since when the device has been in the middle without a break: a
    // release (or panic, or fault) seen since the last update restarts it.
    if (device_ != EnablePosition::middle) middle_since_.reset();
    else if (!middle_since_ || released_seen_ || panic_seen_ || device_fault_seen_) middle_since_ = now;
    const std::optional<Transition<C>> out = step(now, at_standstill);
    if (state_ == ArmState::idle) why_not_ = idle_block(now);
    else if (state_ == ArmState::active) why_not_ = NotEnabledReason::none;
    released_seen_ = panic_seen_ = device_fault_seen_ = fault_seen_ = link_lost_seen_ = false;
    heartbeat_gap_seen_ = robot_state_gap_seen_ = false;
    return out;
  }

  [[nodiscard]] ArmState state() const noexcept { return state_; }
  [[nodiscard]] bool active() const noexcept { return state_ == ArmState::active; }
  /// Why the machine was not ACTIVE after the last update (none if it was).
  [[nodiscard]] NotEnabledReason why_not_enabled() const noexcept { return why_not_; }
  [[nodiscard]] bool fault_latched() const noexcept { return fault_latched_; }
  /// The last transition, if any.
  [[nodiscard]] const std::optional<Transition<C>>& last_transition() const noexcept { return last_; }
  [[nodiscard]] std::uint64_t transition_count() const noexcept { return transitions_; }
  [[nodiscard]] const Config& config() const noexcept { return config_; }

 private:
  explicit DeadManFsm(const Config& config) noexcept : config_(config) {}

  bool heartbeat_fresh(time_point now) const noexcept {
    return heartbeat_at_ && within(*heartbeat_at_, now, config_.heartbeat_timeout);
  }
  bool robot_state_fresh(time_point now) const noexcept {
    return robot_state_at_ && within(*robot_state_at_, now, config_.max_robot_state_age);
  }
  bool conditions_lost(time_point now) const noexcept {
    return !link_up_ || link_lost_seen_ || !heartbeat_fresh(now) || heartbeat_gap_seen_ || !robot_state_fresh(now) ||
           robot_state_gap_seen_;
  }

  std::optional<Transition<C>> step(time_point now, bool at_standstill) noexcept {
    switch (state_) {
      case ArmState::active: {
        // Every stop condition that held at any input since the last update.
        if (fault_latched_ || fault_seen_) return go(ArmState::safe_stop, TransitionReason::fault, now);
        if (device_ == EnablePosition::fault || device_fault_seen_)
          return go(ArmState::safe_stop, TransitionReason::enabling_device_fault, now);
        if (!link_up_ || link_lost_seen_) return go(ArmState::safe_stop, TransitionReason::link_lost, now);
        if (!heartbeat_fresh(now) || heartbeat_gap_seen_)
          return go(ArmState::safe_stop, TransitionReason::heartbeat_timeout, now);
        if (!robot_state_fresh(now) || robot_state_gap_seen_) return go(ArmState::safe_stop, TransitionReason::robot_state_stale, now);
        if (device_ == EnablePosition::panic || panic_seen_) return go(ArmState::safe_stop, TransitionReason::panic, now);
        if (device_ == EnablePosition::released || released_seen_)
          return go(ArmState::idle, TransitionReason::released, now);
        return std::nullopt;
      }
      case ArmState::safe_stop:
        // A category-1 stop runs to standstill; only then may the arm leave it.
        if (!at_standstill) return block(NotEnabledReason::stopping);
        if (!link_up_ || !heartbeat_fresh(now)) return block(NotEnabledReason::link_down);
        if (config_.reset_required_after_safe_stop && !reset_requested_) return block(NotEnabledReason::reset_required);
        reset_requested_ = false;
        return go(ArmState::idle, TransitionReason::stopped, now);
      case ArmState::idle:
        if (idle_block(now) == NotEnabledReason::none) {
          armed_ = false;  // each enable uses up its release
          return go(ArmState::active, TransitionReason::enabled, now);
        }
        return std::nullopt;
    }
    return std::nullopt;
  }

  NotEnabledReason idle_block(time_point now) const noexcept {
    if (fault_latched_) return NotEnabledReason::fault;
    switch (device_) {
      case EnablePosition::fault: return NotEnabledReason::enabling_device_fault;
      case EnablePosition::released: return NotEnabledReason::device_released;
      case EnablePosition::panic: return NotEnabledReason::device_panic;
      case EnablePosition::middle: break;
    }
    // The conditions first (a stale heartbeat is the better reason than the
    // de-arming it caused), the latch last.
    if (!link_up_) return NotEnabledReason::link_down;
    if (!heartbeat_at_) return NotEnabledReason::no_heartbeat;
    if (!heartbeat_fresh(now)) return NotEnabledReason::heartbeat_stale;
    if (!robot_state_at_) return NotEnabledReason::no_robot_state;
    if (!robot_state_fresh(now)) return NotEnabledReason::robot_state_stale;
    if (!armed_) return NotEnabledReason::not_rearmed;
    if (config_.engage_hold > duration::zero() &&
        !(middle_since_ && saturating_difference(now, *middle_since_) >= config_.engage_hold))
      return NotEnabledReason::engaging;
    return NotEnabledReason::none;
  }

  std::optional<Transition<C>> block(NotEnabledReason why) noexcept {
    why_not_ = why;
    return std::nullopt;
  }

  std::optional<Transition<C>> go(ArmState to, TransitionReason reason, time_point now) noexcept {
    const Transition<C> t{state_, to, reason, now};
    if (to == ArmState::safe_stop) {
      // Latch: a stop de-arms the device unless it is released right now.
      armed_ = device_ == EnablePosition::released;
      // Only a reset given after the stop began may end it.
      reset_requested_ = false;
      why_not_ = NotEnabledReason::stopping;
    }
    state_ = to;
    last_ = t;
    ++transitions_;
    return t;
  }

  Config config_{};
  ArmState state_ = ArmState::idle;
  EnablePosition device_ = EnablePosition::released;
  NotEnabledReason why_not_ = NotEnabledReason::not_updated;
  bool armed_ = false;  // the device must be seen released before the first enable, too
  std::optional<time_point> middle_since_;  // the device in the middle without a break since
  bool link_up_ = false;
  bool fault_latched_ = false;
  bool reset_requested_ = false;
  // Events since the last update: acted on even if their condition is gone again.
  bool released_seen_ = false;
  bool panic_seen_ = false;
  bool device_fault_seen_ = false;
  bool fault_seen_ = false;
  bool link_lost_seen_ = false;
  bool heartbeat_gap_seen_ = false;
  bool robot_state_gap_seen_ = false;
  std::optional<time_point> heartbeat_at_;
  std::optional<time_point> robot_state_at_;
  std::optional<Transition<C>> last_;
  std::uint64_t transitions_ = 0;
};

}  // namespace duet
