#pragma once
// Clocks at the edges of what the Clock concept admits: a floating-point rep
// (a stamp can be NaN or infinite) and a coarse one whose tick is a second
// (millisecond defaults must round up, not down to zero).

#include <chrono>
#include <ratio>

namespace duet::test {

struct SecondsClock {
  using rep = double;
  using period = std::ratio<1>;
  using duration = std::chrono::duration<double>;
  using time_point = std::chrono::time_point<SecondsClock>;
  static constexpr bool is_steady = true;
  static time_point now() noexcept { return {}; }
};

struct CoarseClock {
  using rep = long long;
  using period = std::ratio<1>;
  using duration = std::chrono::seconds;
  using time_point = std::chrono::time_point<CoarseClock>;
  static constexpr bool is_steady = true;
  static time_point now() noexcept { return {}; }
};

}  // namespace duet::test
