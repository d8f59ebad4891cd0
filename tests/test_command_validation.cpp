// Command validation: each fault on its own, and seeded random streams with
// injected faults against an independent classification; a rejected sample
// never changes what the next one is compared with.

#include <chrono>
#include <random>

#include <catch2/catch.hpp>

#include <duet/safety/command_validation.hpp>
#include <duet/time/clock.hpp>

#include "support/seed.hpp"

namespace {
using namespace std::chrono_literals;
using Validator = duet::PoseCommandValidator<duet::TestClock>;
using duet::CommandFault;

Eigen::Isometry3d pose(double x, double angle = 0.0) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() << x, 0.2, 0.9;
  T.linear() = Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return T;
}
duet::TestClock::time_point ms(int v) { return duet::TestClock::time_point(std::chrono::milliseconds(v)); }
}  // namespace

TEST_CASE("Each fault is named and leaves the reference unchanged", "[safety][validation]") {
  Validator v;
  REQUIRE(v.check(ms(0), pose(0.40)));
  Eigen::Isometry3d nan = pose(0.40);
  nan.translation().y() = std::nan("");
  CHECK(v.check(ms(11), nan).error() == CommandFault::not_finite);
  Eigen::Isometry3d sheared = pose(0.40);
  sheared.linear()(0, 1) += 1e-3;
  CHECK(v.check(ms(11), sheared).error() == CommandFault::not_a_rotation);
  Eigen::Isometry3d mirrored = pose(0.40);
  mirrored.linear().col(2) *= -1.0;
  CHECK(v.check(ms(11), mirrored).error() == CommandFault::not_a_rotation);
  CHECK(v.check(ms(0), pose(0.41)).error() == CommandFault::stamp_not_newer);   // dt = 0
  CHECK(v.check(ms(-5), pose(0.41)).error() == CommandFault::stamp_not_newer);  // backwards
  CHECK(v.check(ms(11), pose(0.46)).error() == CommandFault::position_jump);    // 6 cm
  CHECK(v.check(ms(11), pose(0.40, 0.6)).error() == CommandFault::rotation_jump);
  // None of those moved the reference: a small step from the first sample passes.
  CHECK(v.check(ms(11), pose(0.44, 0.3)).has_value());
  v.reset();
  CHECK(v.check(ms(5), pose(1.5)).has_value());  // judged on its own after a reset
}

TEST_CASE("Random streams with injected faults match an independent classification", "[safety][validation]") {
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int stream = 0; stream < 50; ++stream) {
    Validator v;
    double x = 0.4, angle = 0.0;  // the last accepted command (the oracle's state)
    int t = 0;
    bool have_reference = false;
    for (int k = 0; k < 500; ++k) {
      // A plausible next sample, then maybe a fault.
      int stamp = t + 11;
      double nx = x + 0.03 * (2 * u(rng) - 1), nangle = angle + 0.3 * (2 * u(rng) - 1);
      Eigen::Isometry3d sample = pose(nx, nangle);
      std::optional<CommandFault> expected;
      const double r = u(rng);
      if (r < 0.05) { sample.translation().x() = std::numeric_limits<double>::infinity(); expected = CommandFault::not_finite; }
      else if (r < 0.10) { sample.linear() *= 1.001; expected = CommandFault::not_a_rotation; }
      else if (r < 0.15 && have_reference) { stamp = t - static_cast<int>(10 * u(rng)); expected = CommandFault::stamp_not_newer; }
      else if (r < 0.20 && have_reference) { nx = x + 0.051 + 0.5 * u(rng); sample = pose(nx, angle); expected = CommandFault::position_jump; }
      else if (r < 0.25 && have_reference) { nangle = angle + 0.51 + u(rng); sample = pose(x, nangle); expected = CommandFault::rotation_jump; }
      const auto result = v.check(ms(stamp), sample);
      CAPTURE(stream, k, r);
      if (expected) {
        REQUIRE_FALSE(result);
        CHECK(result.error() == *expected);
      } else {
        REQUIRE(result);
        x = nx;
        angle = nangle;
        t = stamp;
        have_reference = true;
      }
    }
  }
}
