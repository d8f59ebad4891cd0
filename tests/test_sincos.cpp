// duet's vectorised sincos against libm: seeded angles over every range the
// reduction handles, the quadrant boundaries, and the libm fallback.

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/core/detail/sincos.hpp>

#include "support/seed.hpp"

namespace {

double worst_error(const std::vector<double>& x) {
  std::vector<double> s(x.size()), c(x.size());
  duet::detail::sincos_array(x.data(), s.data(), c.data(), static_cast<int>(x.size()));
  double worst = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i)
    worst = std::max({worst, std::abs(s[i] - std::sin(x[i])), std::abs(c[i] - std::cos(x[i]))});
  return worst;
}

}  // namespace

TEST_CASE("sincos matches libm to round-off", "[sincos]") {
  std::mt19937_64 rng(duet::test::seed());
  for (const double range : {1e-8, 1.0, M_PI, 10.0, 1e3, 9.9e4}) {
    CAPTURE(range);
    std::uniform_real_distribution<double> angle(-range, range);
    std::vector<double> x(100000);
    for (double& v : x) v = angle(rng);
    CHECK(worst_error(x) < 4e-16);
  }
}

TEST_CASE("sincos is exact where the quadrants meet", "[sincos]") {
  std::vector<double> x;
  for (int k = -64; k <= 64; ++k) {
    const double at = k * M_PI / 4;
    x.insert(x.end(), {at, std::nextafter(at, -1e9), std::nextafter(at, 1e9)});
  }
  x.insert(x.end(), {0.0, -0.0});
  CHECK(worst_error(x) < 4e-16);
}

TEST_CASE("sincos falls back to libm for huge angles and NaN", "[sincos]") {
  CHECK(worst_error({0.3, 1e5, -2.5e7, 1e300}) == 0.0);
  std::vector<double> x = {0.1, std::numeric_limits<double>::quiet_NaN()}, s(2), c(2);
  duet::detail::sincos_array(x.data(), s.data(), c.data(), 2);
  CHECK(std::isnan(s[1]));
  CHECK(std::isnan(c[1]));
  CHECK(s[0] == std::sin(0.1));
}
