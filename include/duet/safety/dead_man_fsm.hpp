#pragma once
/// @file
/// The dead-man state machine IDLE / ACTIVE / SAFE-STOP that decides whether
/// an arm may follow the operator at all.
///
/// - ACTIVE only with the enabling device in its middle position, a fresh
///   heartbeat, a robot state received, and (after any stop) a full release
///   of the device first: panic → middle never re-enables, nor does a link
///   that comes back while the operator still holds the grip.
/// - Release while ACTIVE: IDLE, with a nominal controlled stop.
/// - Panic, a stale heartbeat or a lost link while ACTIVE: SAFE-STOP, a
///   category-1 stop that runs to standstill whatever happens meanwhile;
///   then IDLE once the link is healthy (and, if configured, after reset()).
/// Every transition carries its reason and time; time comes from the caller
/// (`now`, on clock C), so tests drive it explicitly.

#include <chrono>
#include <cstdint>
#include <optional>
#include <string_view>

#include <duet/safety/enabling_device.hpp>
#include <duet/time/clock.hpp>

namespace duet {

enum class ArmState { idle, active, safe_stop };

enum class TransitionReason {
  enabled,            ///< IDLE → ACTIVE: all conditions met
  released,           ///< ACTIVE → IDLE: the operator let go
  panic,              ///< ACTIVE → SAFE-STOP: squeezed to panic
  heartbeat_timeout,  ///< ACTIVE → SAFE-STOP: no heartbeat within the timeout
  link_lost,          ///< ACTIVE → SAFE-STOP: the transport says the link is gone
  fault,              ///< ACTIVE → SAFE-STOP: a fault reported by the controller (NaN, FCL, …)
  stopped,            ///< SAFE-STOP → IDLE: at standstill, link healthy (and reset if required)
};

constexpr std::string_view to_string(ArmState s) noexcept {
  switch (s) {
    case ArmState::idle: return "IDLE";
    case ArmState::active: return "ACTIVE";
    case ArmState::safe_stop: return "SAFE-STOP";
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

template <Clock C = std::chrono::steady_clock>
class DeadManFsm {
 public:
  using time_point = typename C::time_point;
  using duration = typename C::duration;

  struct Config {
    duration heartbeat_timeout = std::chrono::duration_cast<duration>(std::chrono::milliseconds(100));
    /// Leaving SAFE-STOP also needs an explicit reset().
    bool reset_required_after_safe_stop = false;
  };

  DeadManFsm() noexcept = default;
  explicit DeadManFsm(Config config) noexcept : config_(config) {}

  // Inputs: each may come at any time, in any order.
  void robot_state_received() noexcept { have_robot_state_ = true; }
  void heartbeat(time_point at) noexcept {
    if (!last_heartbeat_ || at > *last_heartbeat_) last_heartbeat_ = at;
    link_up_ = true;
  }
  void link_lost() noexcept { link_up_ = false; }
  void enable_device(EnablePosition position) noexcept {
    device_ = position;
    if (position == EnablePosition::released) released_since_stop_ = true;
  }
  void fault() noexcept { fault_ = true; }
  void reset() noexcept { reset_requested_ = true; }

  /// Advances the machine at time `now`. `at_standstill` tells whether the
  /// stop that SAFE-STOP runs has finished. Returns this tick's transition.
  std::optional<Transition<C>> update(time_point now, bool at_standstill) noexcept {
    switch (state_) {
      case ArmState::active:
        if (fault_) return go(ArmState::safe_stop, TransitionReason::fault, now);
        if (!link_up_) return go(ArmState::safe_stop, TransitionReason::link_lost, now);
        if (!heartbeat_fresh(now)) return go(ArmState::safe_stop, TransitionReason::heartbeat_timeout, now);
        if (device_ == EnablePosition::panic) return go(ArmState::safe_stop, TransitionReason::panic, now);
        if (device_ == EnablePosition::released) return go(ArmState::idle, TransitionReason::released, now);
        return std::nullopt;
      case ArmState::safe_stop:
        // A category-1 stop runs to standstill; only then may the arm leave it.
        if (!at_standstill || !link_up_ || !heartbeat_fresh(now)) return std::nullopt;
        if (config_.reset_required_after_safe_stop && !reset_requested_) return std::nullopt;
        reset_requested_ = false;
        fault_ = false;
        return go(ArmState::idle, TransitionReason::stopped, now);
      case ArmState::idle:
        fault_ = false;
        if (device_ == EnablePosition::middle && released_since_stop_ && have_robot_state_ && link_up_ &&
            heartbeat_fresh(now))
          return go(ArmState::active, TransitionReason::enabled, now);
        return std::nullopt;
    }
    return std::nullopt;
  }

  [[nodiscard]] ArmState state() const noexcept { return state_; }
  [[nodiscard]] bool active() const noexcept { return state_ == ArmState::active; }
  /// The last transition, if any.
  [[nodiscard]] const std::optional<Transition<C>>& last_transition() const noexcept { return last_; }
  [[nodiscard]] std::uint64_t transition_count() const noexcept { return transitions_; }

 private:
  bool heartbeat_fresh(time_point now) const noexcept {
    return last_heartbeat_ && now - *last_heartbeat_ <= config_.heartbeat_timeout && now >= *last_heartbeat_;
  }

  std::optional<Transition<C>> go(ArmState to, TransitionReason reason, time_point now) noexcept {
    const Transition<C> t{state_, to, reason, now};
    // Latch: after leaving ACTIVE, only a full release re-arms the device.
    if (state_ == ArmState::active) released_since_stop_ = device_ == EnablePosition::released;
    // Only a reset given after the stop began may end it.
    if (to == ArmState::safe_stop) reset_requested_ = false;
    state_ = to;
    last_ = t;
    ++transitions_;
    return t;
  }

  Config config_{};
  ArmState state_ = ArmState::idle;
  EnablePosition device_ = EnablePosition::released;
  bool released_since_stop_ = false;  // the device must be seen released before the first enable, too
  bool have_robot_state_ = false;
  bool link_up_ = false;
  bool fault_ = false;
  bool reset_requested_ = false;
  std::optional<time_point> last_heartbeat_;
  std::optional<Transition<C>> last_;
  std::uint64_t transitions_ = 0;
};

}  // namespace duet
