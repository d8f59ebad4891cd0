// Command validation: each fault on its own; the speed bound that scales with
// the time between samples and the re-anchoring after a gap; stamps from the
// future and at the ends of the clock's range; config validation; and seeded
// random streams with injected faults against an independent classification
// (speeds from the poses' own geometry). A rejected sample never changes
// what the next one is compared with.

#include <chrono>
#include <cmath>
#include <limits>
#include <algorithm>
#include <optional>
#include <random>
#include <string_view>
#include <utility>

#include <catch2/catch.hpp>

#include <duet/safety/command_validation.hpp>
#include <duet/time/clock.hpp>

#include "support/seed.hpp"
#include "support/test_clocks.hpp"

namespace {
using namespace std::chrono_literals;
using Validator = duet::PoseCommandValidator<duet::TestClock>;
using duet::CommandEvent;
using duet::CommandFault;

Eigen::Isometry3d pose(double x, double angle = 0.0) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() << x, 0.2, 0.9;
  T.linear() = Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return T;
}
duet::TestClock::time_point ms(double v) {
  return duet::TestClock::time_point(std::chrono::duration_cast<duet::TestClock::duration>(std::chrono::duration<double, std::milli>(v)));
}
/// A sample that arrived when it was stamped.
auto check(Validator& v, double stamp_ms, const Eigen::Isometry3d& T) { return v.check(ms(stamp_ms), T, ms(stamp_ms)); }
}  // namespace

TEST_CASE("Each fault is named and leaves the reference unchanged", "[safety][validation]") {
  Validator v;  // 4.5 m/s, 45 rad/s: 0.0495 m and 0.495 rad in 11 ms
  REQUIRE(check(v, 0, pose(0.40)) == CommandEvent::anchored);
  Eigen::Isometry3d nan = pose(0.40);
  nan.translation().y() = std::nan("");
  CHECK(check(v, 11, nan).error() == CommandFault::not_finite);
  Eigen::Isometry3d sheared = pose(0.40);
  sheared.linear()(0, 1) += 1e-3;
  CHECK(check(v, 11, sheared).error() == CommandFault::not_a_rotation);
  Eigen::Isometry3d mirrored = pose(0.40);
  mirrored.linear().col(2) *= -1.0;
  CHECK(check(v, 11, mirrored).error() == CommandFault::not_a_rotation);
  CHECK(check(v, 0, pose(0.41)).error() == CommandFault::stamp_not_newer);   // dt = 0
  CHECK(check(v, -5, pose(0.41)).error() == CommandFault::stamp_not_newer);  // backwards
  CHECK(check(v, 11, pose(0.46)).error() == CommandFault::position_jump);    // 6 cm in 11 ms
  CHECK(check(v, 11, pose(0.40, 0.6)).error() == CommandFault::rotation_jump);
  CHECK(v.check(ms(40), pose(0.40), ms(11)).error() == CommandFault::stamp_ahead);  // 29 ms ahead of arrival
  // None of those moved the reference: a small step from the first sample passes.
  CHECK(check(v, 11, pose(0.44, 0.3)) == CommandEvent::accepted);
  v.reset();
  CHECK(check(v, 15, pose(1.5)) == CommandEvent::anchored);  // judged on its own after a reset
}

TEST_CASE("The bound is a speed: it scales with the time between samples, a long gap re-anchors", "[safety][validation]") {
  {  // the case: a 1 m/s hand at 90 Hz with dropouts of 89 ms (judged by speed:
     // 0.089 m, beyond the old 0.05 m jump bound) and 111 ms (re-anchors); nothing is rejected
    Validator v;
    int rejected = 0, reanchored = 0;
    for (int k = 0; k < 200; ++k) {
      if ((k >= 50 && k < 59) || (k >= 100 && k < 107)) continue;
      const double stamp = 1000.0 * k / 90.0;
      const auto r = check(v, stamp, pose(1.0 * stamp / 1000.0));
      rejected += !r.has_value();
      reanchored += r && *r == CommandEvent::reanchored;
    }
    CHECK(rejected == 0);
    CHECK(reanchored == 1);
  }
  {  // speed × dt, both ways: 4.5 m/s allows 0.045 m in 10 ms and 0.09 m in 20 ms
    Validator v;
    REQUIRE(check(v, 0, pose(0.0)));
    CHECK(check(v, 10, pose(0.046)).error() == CommandFault::position_jump);
    CHECK(check(v, 10, pose(0.044)) == CommandEvent::accepted);
    CHECK(check(v, 30, pose(0.044 + 0.089)) == CommandEvent::accepted);
    CHECK(check(v, 31, pose(0.044 + 0.089 + 0.0046)).error() == CommandFault::position_jump);
    CHECK(check(v, 31, pose(0.044 + 0.089 + 0.0044, 0.044)) == CommandEvent::accepted);
    CHECK(check(v, 32, pose(0.044 + 0.089 + 0.0044, 0.044 + 0.046)).error() == CommandFault::rotation_jump);
  }
  {  // a gap longer than max_gap (100 ms) re-anchors: any valid pose, with its own event
    Validator v;
    REQUIRE(check(v, 0, pose(0.0)));
    CHECK(check(v, 100, pose(0.44)) == CommandEvent::accepted);   // exactly max_gap: judged by speed
    CHECK(check(v, 201, pose(3.0, 2.0)) == CommandEvent::reanchored);
    CHECK(check(v, 211, pose(3.04, 2.0)) == CommandEvent::accepted);  // judged from the new anchor
  }
}

TEST_CASE("A stamp from the future is rejected and locks nothing out, no overflow at the clock's ends", "[safety][validation]") {
  using TP = duet::TestClock::time_point;
  Validator v;
  REQUIRE(check(v, 1000, pose(0.4)));
  CHECK(v.check(ms(61'000), pose(0.4), ms(1011)).error() == CommandFault::stamp_ahead);  // 60 s ahead
  CHECK(check(v, 1022, pose(0.41)) == CommandEvent::accepted);                          // honest ones pass
  CHECK(v.check(ms(1040), pose(0.41), ms(1033)) == CommandEvent::accepted);              // 7 ms ahead: tolerated
  CHECK(v.check(TP::max(), pose(0.41), TP::min()).error() == CommandFault::stamp_ahead);
  // Stamps ~292 years apart: a gap (re-anchor), never a tiny or negative dt.
  Validator w;
  REQUIRE(w.check(TP::min(), pose(0.0), TP::min()));
  CHECK(w.check(TP::max(), pose(5.0, 3.0), TP::max()) == CommandEvent::reanchored);
  CHECK(w.check(TP::min(), pose(0.0), TP::max()).error() == CommandFault::stamp_stale);  // ~292 years before its arrival
}

TEST_CASE("PoseCommandValidator::create refuses non-finite and non-positive bounds", "[safety][validation][config]") {
  CHECK(Validator::create(Validator::Config{}).has_value());
  const auto refused = [](Validator::Config c, const char* field) {
    const auto v = Validator::create(c);
    REQUIRE_FALSE(v.has_value());
    CHECK(std::string_view(v.error().argument) == field);
  };
  Validator::Config c;
  c.max_linear_speed = std::nan("");
  refused(c, "max_linear_speed");
  c = {};
  c.max_linear_speed = 0.0;
  refused(c, "max_linear_speed");
  c = {};
  c.max_angular_speed = std::numeric_limits<double>::infinity();
  refused(c, "max_angular_speed");
  c = {};
  c.max_angular_speed = -1.0;
  refused(c, "max_angular_speed");
  c = {};
  c.max_gap = 0ms;
  refused(c, "max_gap");
  c = {};
  c.max_stamp_ahead = -1ms;
  refused(c, "max_stamp_ahead");
}

TEST_CASE("Random streams with injected faults match an independent classification", "[safety][validation]") {
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Validator::Config config;  // 4.5 m/s, 45 rad/s, gap 100 ms, 10 ms ahead
  for (int stream = 0; stream < 50; ++stream) {
    auto created = Validator::create(config);
    REQUIRE(created);
    Validator v = *created;
    double x = 0.4, angle = 0.0, t = 0.0;  // the last accepted command (the oracle's state) [m], [rad], [ms]
    bool have_reference = false;
    for (int k = 0; k < 500; ++k) {
      // A plausible next sample (jittered 90 Hz, hand up to 80 % of the bounds), then maybe a fault.
      const double dt = 11.1 * (0.5 + u(rng)) + (u(rng) < 0.03 ? 150.0 * u(rng) : 0.0);  // with dropouts
      double stamp = t + dt;
      double nx = x + 0.8 * 4.5e-3 * dt * (2 * u(rng) - 1), nangle = angle + 0.8 * 45e-3 * dt * (2 * u(rng) - 1);
      double received = stamp + 2.0 * u(rng);
      Eigen::Isometry3d sample = pose(nx, nangle);
      std::optional<CommandFault> expected;
      const double r = u(rng);
      const bool gap = stamp - t > 100.0;
      if (r < 0.05) { sample.translation().x() = std::numeric_limits<double>::infinity(); expected = CommandFault::not_finite; }
      else if (r < 0.10) { sample.linear() *= 1.001; expected = CommandFault::not_a_rotation; }
      else if (r < 0.13) { received = stamp - 10.5 - 1000 * u(rng); expected = CommandFault::stamp_ahead; }
      else if (r < 0.16 && have_reference) { stamp = t - 10 * u(rng); received = stamp + 1; expected = CommandFault::stamp_not_newer; }
      else if (r < 0.20 && have_reference && !gap) {
        nx = x + (1.01 + u(rng)) * 4.5e-3 * (stamp - t) * (u(rng) < 0.5 ? -1 : 1);
        sample = pose(nx, angle);
        expected = CommandFault::position_jump;
      } else if (r < 0.24 && have_reference && !gap && 45e-3 * (stamp - t) < 2.8) {  // 1.11 × bound < π: no wrap-around
        nangle = angle + (1.01 + 0.1 * u(rng)) * 45e-3 * (stamp - t);  // still below π in total
        sample = pose(x, nangle);
        expected = CommandFault::rotation_jump;
      } else if (r < 0.26 && have_reference && !gap) {  // a fast move that stays just within both bounds
        nx = x + 0.99 * 4.5e-3 * (stamp - t);
        nangle = angle - std::min(0.99 * 45e-3 * (stamp - t), 3.0);
        sample = pose(nx, nangle);
      }
      const auto result = v.check(ms(stamp), sample, ms(received));
      CAPTURE(stream, k, r, stamp, t);
      if (expected) {
        REQUIRE_FALSE(result);
        CHECK(result.error() == *expected);
      } else {
        REQUIRE(result);
        CHECK(*result == (!have_reference ? CommandEvent::anchored : gap ? CommandEvent::reanchored : CommandEvent::accepted));
        x = nx;
        angle = nangle;
        t = stamp;
        have_reference = true;
      }
    }
  }
}

// ---------------------------------------------------------------------------
// Regressions from the hostile review (review_fsm.md D1, D3, D5, D7, D9, D11).
// ---------------------------------------------------------------------------

TEST_CASE("Stamps that lag their arrival are bounded: accepted motion is bounded in arrival time too",
          "[safety][validation]") {
  // Requirement: the pose may not move faster than the speed bound in *local*
  // time, up to the configured tolerances: between two accepted samples with no
  // re-anchor between them, |Δp| ≤ v · (Δarrival + max_stamp_delay + max_stamp_ahead).
  const Validator::Config config;
  const auto arrival_bound_s = [&](double arrival_dt_s) {
    return arrival_dt_s + std::chrono::duration<double>(config.max_stamp_delay).count() +
           std::chrono::duration<double>(config.max_stamp_ahead).count();
  };
  {  // a stream stamped 10 s behind its arrival, delivered at 1 kHz with stamps 99 ms apart
    Validator v;
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    const auto arrive0 = duet::TestClock::time_point(100s);
    auto stamp = arrive0 - 10s, arrive = arrive0;
    double x = 0, x_anchor = 0;
    auto anchor_arrival = arrive0;
    bool have = false;
    double worst_ratio = 0;
    for (int i = 0; i < 100; ++i, arrive += 1ms, stamp += 99ms) {
      T.translation().x() = x;
      const auto r = v.check(stamp, T, arrive);
      if (r && *r != CommandEvent::accepted) { have = true; x_anchor = x; anchor_arrival = arrive; }
      if (r && *r == CommandEvent::accepted && have) {
        const double dt = std::chrono::duration<double>(arrive - anchor_arrival).count();
        worst_ratio = std::max(worst_ratio, std::abs(x - x_anchor) / (config.max_linear_speed * arrival_bound_s(dt)));
      }
      x += 4.5 * 0.099 * 0.999;
    }
    INFO("worst |dp| / (v * (darrival + delay + ahead)) = " << worst_ratio);
    CHECK(worst_ratio <= 1.0);
    Validator w;  // a single sample 10 s behind its arrival is refused, typed
    CHECK(w.check(arrive0 - 10s, Eigen::Isometry3d::Identity(), arrive0).error() == CommandFault::stamp_stale);
    CHECK_FALSE(w.has_reference());
    CHECK(w.check(arrive0 - 100ms, Eigen::Isometry3d::Identity(), arrive0) == CommandEvent::anchored);  // exactly the bound
  }
  {  // seeded random lags, jitter and bursts, moving at the stamp-time bound
    std::mt19937_64 rng(duet::test::seed());
    std::uniform_real_distribution<double> u(0.0, 1.0);
    double worst_ratio = 0;
    for (int stream = 0; stream < 200; ++stream) {
      Validator v;
      double arrive_ms = 1000, stamp_ms = 1000 - 300 * u(rng), x = 0;
      std::optional<std::pair<double, double>> anchor;  // (x, arrival ms)
      for (int k = 0; k < 300; ++k) {
        arrive_ms += u(rng) < 0.2 ? 0.05 : 11.0 * u(rng);  // bursts: many samples at once
        stamp_ms += 1.0 + 20.0 * u(rng);
        if (u(rng) < 0.05) stamp_ms = arrive_ms - 200 * u(rng);  // a new lag
        const double step = 4.5e-3 * 0.999 * (1.0 + 20.0 * u(rng));
        const double nx = x + step;
        Eigen::Isometry3d T = pose(nx);
        const auto r = v.check(ms(stamp_ms), T, ms(arrive_ms));
        if (!r) continue;
        x = nx;
        if (*r != CommandEvent::accepted) { anchor = {x, arrive_ms}; continue; }
        REQUIRE(anchor);
        worst_ratio = std::max(worst_ratio, std::abs(x - anchor->first) /
                                                (config.max_linear_speed * arrival_bound_s((arrive_ms - anchor->second) / 1000)));
      }
    }
    INFO("worst ratio " << worst_ratio);
    CHECK(worst_ratio <= 1.0 + 1e-9);
  }
}

namespace {
using duet::test::SecondsClock;
using duet::test::CoarseClock;
}  // namespace

TEST_CASE("A non-finite stamp is rejected and locks nothing out", "[safety][validation]") {
  using TP = SecondsClock::time_point;
  using D = SecondsClock::duration;
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()}) {
    CAPTURE(bad);
    duet::PoseCommandValidator<SecondsClock> v;
    const Eigen::Isometry3d I = Eigen::Isometry3d::Identity();
    CHECK(v.check(TP(D(bad)), I, TP(D(1.0))).error() == CommandFault::stamp_not_finite);
    CHECK(v.check(TP(D(1.0)), I, TP(D(bad))).error() == CommandFault::stamp_not_finite);
    CHECK_FALSE(v.has_reference());
    int rejected = 0;
    for (int i = 1; i <= 1000; ++i) {
      const TP t(D(1.0 + i * 0.01));
      rejected += !v.check(t, I, t).has_value();
    }
    CHECK(rejected == 0);
  }
}

TEST_CASE("A sample stamped ahead within the tolerance does not lock out the honest ones after it",
          "[safety][validation]") {
  Validator v;  // default: 10 ms ahead tolerated
  const Eigen::Isometry3d I = pose(0.4);
  const auto r = duet::TestClock::time_point(100s);
  REQUIRE(v.check(r + 10ms, I, r).has_value());
  int refused = 0, reanchored = 0;
  for (auto x = r + 1ms; x <= r + 12ms; x += 1ms) {
    const auto result = v.check(x, I, x);
    refused += !result.has_value();
    reanchored += result && *result == CommandEvent::reanchored;
  }
  CHECK(refused == 0);
  CHECK(reanchored == 1);  // the first honest one: the stamp before it proved to be from the future
  // A sample older than the last one that arrived before the last one's stamp stays refused.
  Validator w;
  REQUIRE(w.check(r + 5ms, I, r + 5ms));
  CHECK(w.check(r + 4ms, I, r + 6ms).error() == CommandFault::stamp_not_newer);
}

TEST_CASE("PoseCommandValidator::create checks relations and refuses saturating limits", "[safety][validation][config]") {
  Validator::Config c;
  c.max_stamp_ahead = 1h;  // beyond max_gap
  REQUIRE_FALSE(Validator::create(c).has_value());
  CHECK(std::string_view(Validator::create(c).error().argument) == "max_stamp_ahead");
  c = {};
  c.max_stamp_delay = 0ms;
  CHECK_FALSE(Validator::create(c).has_value());
  for (auto big : {Validator::duration::max(), Validator::duration::max() / 4}) {
    c = {};
    c.max_gap = big;
    CHECK_FALSE(Validator::create(c).has_value());
  }
  duet::PoseCommandValidator<CoarseClock> coarse;
  CHECK(coarse.config().max_gap > CoarseClock::duration::zero());
  CHECK(duet::PoseCommandValidator<CoarseClock>::create(coarse.config()).has_value());
}

TEST_CASE("A target translation beyond max_position_magnitude is refused, also as the first sample", "[safety][validation]") {
  Validator v;
  Eigen::Isometry3d far = pose(0.4);
  far.translation().x() = 1e300;
  CHECK(check(v, 0, far).error() == CommandFault::out_of_range);
  CHECK_FALSE(v.has_reference());
  far.translation().x() = 2e6;
  CHECK(check(v, 1, far).error() == CommandFault::out_of_range);
  CHECK(check(v, 2, pose(0.4)) == CommandEvent::anchored);
}
