#pragma once
/// @file
/// Clocks: the concept every timed component is templated on, a test clock
/// that tests drive by hand, and the offset of a PTP-synchronised remote clock.

#include <atomic>
#include <chrono>
#include <concepts>
#include <cstdint>

namespace duet {

/// A clock in the sense of std::chrono (steady_clock, system_clock, …).
///   - `now()` is static and noexcept-callable: components read it from the
///     control tick, where nothing may throw.
///   - `duration` and `time_point` are std::chrono types, so arithmetic and
///     comparisons are the standard ones.
template <class C>
concept Clock = requires {
  typename C::duration;
  typename C::time_point;
  { C::now() } -> std::same_as<typename C::time_point>;
  { C::is_steady } -> std::convertible_to<bool>;
};

/// A clock that moves only when a test says so. Its time is global to the
/// process (like any std clock), so tests that use it must not run in parallel
/// threads against each other.
struct TestClock {
  using rep = std::int64_t;
  using period = std::nano;
  using duration = std::chrono::duration<rep, period>;
  using time_point = std::chrono::time_point<TestClock>;
  static constexpr bool is_steady = true;

  static time_point now() noexcept { return time_point(duration(ticks_.load(std::memory_order_acquire))); }
  static void set(time_point t) noexcept { ticks_.store(t.time_since_epoch().count(), std::memory_order_release); }
  static void advance(duration d) noexcept { ticks_.fetch_add(d.count(), std::memory_order_acq_rel); }

 private:
  inline static std::atomic<rep> ticks_{0};
};

static_assert(Clock<std::chrono::steady_clock> && Clock<std::chrono::system_clock> && Clock<TestClock>);

/// The offset between a remote clock (a PTP-synchronised sensor or robot
/// controller stamping in its own epoch) and a local clock:
/// local = remote − remote_minus_local.
template <Clock Local, class RemoteDuration = std::chrono::nanoseconds>
struct ClockOffset {
  std::chrono::nanoseconds remote_minus_local{0};

  /// The local time point of a remote stamp given as a duration since the
  /// remote epoch.
  [[nodiscard]] typename Local::time_point to_local(RemoteDuration remote_stamp) const noexcept {
    return typename Local::time_point(
        std::chrono::duration_cast<typename Local::duration>(remote_stamp - remote_minus_local));
  }

  /// Measures the offset from one simultaneous reading of both clocks.
  static ClockOffset measure(RemoteDuration remote_now, typename Local::time_point local_now) noexcept {
    return ClockOffset{std::chrono::duration_cast<std::chrono::nanoseconds>(remote_now) -
                       std::chrono::duration_cast<std::chrono::nanoseconds>(local_now.time_since_epoch())};
  }
};

}  // namespace duet
