#pragma once
/// @file
/// now + timeout without overflow: a timeout too long for the clock's
/// time_point saturates at time_point::max() (never ends early).

#include <chrono>

namespace duet::detail {

template <class Clock, class Rep, class Period>
[[nodiscard]] typename Clock::time_point saturating_deadline(typename Clock::time_point now,
                                                             std::chrono::duration<Rep, Period> timeout) noexcept {
  using TimePoint = typename Clock::time_point;
  using Duration = typename TimePoint::duration;
  if (timeout <= std::chrono::duration<Rep, Period>::zero()) return now;
  // Compared in long double ticks of the clock (64 mantissa bits hold any
  // int64 exactly), so neither the unit conversion nor the sum can overflow.
  const long double headroom = static_cast<long double>(TimePoint::max().time_since_epoch().count()) -
                               static_cast<long double>(now.time_since_epoch().count());
  const long double wanted =
      std::chrono::duration<long double, typename Duration::period>(timeout).count();
  if (wanted >= headroom) return TimePoint::max();
  return now + std::chrono::duration_cast<Duration>(timeout);
}

}  // namespace duet::detail
