#pragma once
/// @file
/// Clocks: the concept every timed component is templated on, a test clock
/// that tests drive by hand, and the offset of a PTP-synchronised remote clock.

#include <atomic>
#include <chrono>
#include <concepts>
#include <cstdint>
#include <limits>
#include <ratio>
#include <type_traits>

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

/// `later − earlier` without overflow: the exact difference where it fits,
/// else `Duration::max()` / `Duration::min()`. Plain subtraction of time
/// points ~292 years apart (or of `time_point::min()`) wraps around, and a
/// wrapped difference reads as "fresh" or "no gap" — the unsafe direction.
template <class C, class Duration>
[[nodiscard]] constexpr Duration saturating_difference(std::chrono::time_point<C, Duration> later,
                                                       std::chrono::time_point<C, Duration> earlier) noexcept {
  using Rep = typename Duration::rep;
  const Rep a = later.time_since_epoch().count(), b = earlier.time_since_epoch().count();
  if constexpr (std::is_integral_v<Rep>) {
    Rep out{};
    if (__builtin_sub_overflow(a, b, &out)) return b > Rep{0} ? Duration::min() : Duration::max();
    return Duration(out);
  } else {
    return Duration(a - b);  // floating point: saturates to ±inf by itself
  }
}

/// True when `earlier ≤ later` and they are at most `limit` apart, for any
/// pair of time points (no overflow), exactly: a difference too large for
/// the duration type is beyond every limit, even `Duration::max()` (a
/// saturated difference would read as "within" it). A `later` before
/// `earlier` (a clock that went backwards, a stamp from the future) and a
/// NaN are never "within".
template <class C, class Duration, class Limit>
[[nodiscard]] constexpr bool within(std::chrono::time_point<C, Duration> earlier,
                                    std::chrono::time_point<C, Duration> later, Limit limit) noexcept {
  if (!(earlier <= later)) return false;
  using Rep = typename Duration::rep;
  if constexpr (std::is_integral_v<Rep>) {
    Rep out{};
    if (__builtin_sub_overflow(later.time_since_epoch().count(), earlier.time_since_epoch().count(), &out))
      return false;
    return Duration(out) <= limit;
  } else {
    return saturating_difference(later, earlier) <= limit;
  }
}

/// A time point that is a real time: always for integral reps; finite (not
/// NaN, not ±inf) for floating-point reps. A non-finite stamp compares false
/// with everything, so every component refuses it up front.
template <class C, class Duration>
[[nodiscard]] constexpr bool finite_time(std::chrono::time_point<C, Duration> t) noexcept {
  if constexpr (std::is_floating_point_v<typename Duration::rep>) {
    const auto v = t.time_since_epoch().count();
    return v == v && v - v == 0;  // NaN fails the first, ±inf the second
  } else {
    return true;
  }
}

/// A duration limit (a timeout, a gap, a tolerance) that a config may hold:
/// positive and below `max() / 4`, so that no sum or saturated difference
/// the components form can come near the end of the range and make extreme
/// time points look close.
template <class Rep, class Period>
[[nodiscard]] constexpr bool bounded_limit(std::chrono::duration<Rep, Period> d) noexcept;

/// `default_ms` milliseconds as a `Duration`, rounded up and at least one
/// tick: a default stays valid on a clock coarser than it (a 1 s tick gives
/// 1 s, never 0).
template <class Duration>
[[nodiscard]] constexpr Duration default_limit(std::chrono::milliseconds default_ms) noexcept {
  if constexpr (std::is_floating_point_v<typename Duration::rep>) {
    return std::chrono::duration_cast<Duration>(default_ms);
  } else {
    const Duration d = std::chrono::ceil<Duration>(default_ms);
    return d < Duration(1) ? Duration(1) : d;
  }
}

/// A duration that is strictly positive (and finite, for floating-point reps).
template <class Rep, class Period>
[[nodiscard]] constexpr bool positive_duration(std::chrono::duration<Rep, Period> d) noexcept {
  if constexpr (std::is_floating_point_v<Rep>) return d.count() > Rep{0} && d.count() < std::chrono::duration<Rep, Period>::max().count();
  else return d.count() > Rep{0};
}

/// A duration that is zero or positive (and finite, for floating-point reps).
template <class Rep, class Period>
[[nodiscard]] constexpr bool non_negative_duration(std::chrono::duration<Rep, Period> d) noexcept {
  return d.count() == Rep{0} || positive_duration(d);
}

template <class Rep, class Period>
[[nodiscard]] constexpr bool bounded_limit(std::chrono::duration<Rep, Period> d) noexcept {
  using D = std::chrono::duration<Rep, Period>;
  return positive_duration(d) && d < D::max() / 4;
}

/// A `bounded_limit`, or zero.
template <class Rep, class Period>
[[nodiscard]] constexpr bool bounded_tolerance(std::chrono::duration<Rep, Period> d) noexcept {
  return d.count() == Rep{0} || bounded_limit(d);
}

namespace detail {
__extension__ typedef __int128 time_i128;
inline constexpr time_i128 time_i128_cap = time_i128(1) << 100;  // far beyond any int64 count, far below overflow

/// A duration in nanoseconds as an exact 128-bit integer, clamped to ±2^100
/// (a NaN gives the lower end: an unknown time reads as long ago, i.e. stale).
template <class Rep, class Period>
constexpr time_i128 to_ns_i128(std::chrono::duration<Rep, Period> d) noexcept {
  using R = std::ratio_divide<Period, std::nano>;
  if constexpr (std::is_floating_point_v<Rep>) {
    const long double v = static_cast<long double>(d.count()) * static_cast<long double>(R::num) / static_cast<long double>(R::den);
    if (!(v > -static_cast<long double>(time_i128_cap))) return -time_i128_cap;  // also NaN
    if (!(v < static_cast<long double>(time_i128_cap))) return time_i128_cap;
    return static_cast<time_i128>(v);
  } else {
    static_assert(R::num < (std::intmax_t(1) << 36), "period too coarse for exact conversion");
    const time_i128 v = time_i128(d.count()) * R::num;  // |count| < 2^64, num < 2^36: no overflow
    return v / R::den;
  }
}

/// A nanosecond count (128-bit) as a `Duration`, saturated to its range.
template <class Duration>
constexpr Duration from_ns_i128(time_i128 ns) noexcept {
  using Rep = typename Duration::rep;
  using R = std::ratio_divide<std::nano, typename Duration::period>;
  if constexpr (std::is_floating_point_v<Rep>) {
    return Duration(static_cast<Rep>(static_cast<long double>(ns) * static_cast<long double>(R::num) / static_cast<long double>(R::den)));
  } else {
    static_assert(R::num < (std::intmax_t(1) << 20), "tick too fine for exact conversion");
    ns = ns < -time_i128_cap ? -time_i128_cap : ns > time_i128_cap ? time_i128_cap : ns;
    const time_i128 v = ns * R::num / R::den;
    const time_i128 lo = std::numeric_limits<Rep>::min(), hi = std::numeric_limits<Rep>::max();
    return Duration(static_cast<Rep>(v < lo ? lo : v > hi ? hi : v));
  }
}
}  // namespace detail

/// The offset between a remote clock (a PTP-synchronised sensor or robot
/// controller stamping in its own epoch) and a local clock:
/// local = remote − remote_minus_local.
///
/// The arithmetic is exact and saturating: a result beyond the local
/// clock's range is its `time_point::min()` / `max()` (a stamp that far
/// away reads as stale or as from the future, never as "now"); a NaN remote
/// stamp maps to `min()` (stale) on an integral clock, NaN on a
/// floating-point one (which every component refuses as non-finite).
template <Clock Local, class RemoteDuration = std::chrono::nanoseconds>
struct ClockOffset {
  std::chrono::nanoseconds remote_minus_local{0};

  /// The local time point of a remote stamp given as a duration since the
  /// remote epoch.
  [[nodiscard]] typename Local::time_point to_local(RemoteDuration remote_stamp) const noexcept {
    using LocalDuration = typename Local::duration;
    if constexpr (std::is_floating_point_v<typename RemoteDuration::rep> &&
                  std::is_floating_point_v<typename LocalDuration::rep>) {
      if (remote_stamp.count() != remote_stamp.count())
        return typename Local::time_point(LocalDuration(remote_stamp.count()));  // NaN stays NaN
    }
    const detail::time_i128 ns = detail::to_ns_i128(remote_stamp) - detail::time_i128(remote_minus_local.count());
    return typename Local::time_point(detail::from_ns_i128<LocalDuration>(ns));
  }

  /// Measures the offset from one simultaneous reading of both clocks
  /// (saturated to the range of nanoseconds).
  static ClockOffset measure(RemoteDuration remote_now, typename Local::time_point local_now) noexcept {
    const detail::time_i128 ns = detail::to_ns_i128(remote_now) - detail::to_ns_i128(local_now.time_since_epoch());
    return ClockOffset{detail::from_ns_i128<std::chrono::nanoseconds>(ns)};
  }
};

}  // namespace duet
