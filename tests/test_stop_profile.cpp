// The controlled stop (SAFE-STOP), checked from outside: the test integrates
// the output itself (each command held for one period) and takes its own
// finite differences, starting from the limiter's last velocity and
// acceleration, so the first tick's jerk counts. Its shortness is judged by a
// numerical search over every discrete jerk-limited profile, not by the
// stop's own formula.

#include <cmath>
#include <limits>
#include <random>

#include <catch2/catch.hpp>

#include <duet/model/urdf.hpp>
#include <duet/safety/rate_limiter.hpp>
#include <duet/safety/stop_profile.hpp>

#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {
using Vector7 = Eigen::Matrix<double, 7, 1>;
using Stop = duet::StopProfile<7>;
using Limiter = duet::RateLimiter<7>;

constexpr double kTolerance = 1e-9;           // shares of a limit: rounding only
constexpr double kReversalTolerance = 1e-6;   // [/s], as in test_rate_limiter.cpp

duet::RateLimits<7> random_limits(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  duet::RateLimits<7> limits;
  for (int i = 0; i < 7; ++i) {
    limits.position_min[i] = -0.5 - 2.5 * u(rng);
    limits.position_max[i] = 0.5 + 2.5 * u(rng);
    limits.velocity_max[i] = 0.3 + 1.2 * u(rng);
    limits.acceleration_max[i] = 1.0 + 10.0 * u(rng);
    limits.jerk_max[i] = 10.0 + 400.0 * u(rng);
  }
  if (u(rng) < 0.3) {
    limits.position_min[6] = -std::numeric_limits<double>::infinity();
    limits.position_max[6] = std::numeric_limits<double>::infinity();
  }
  return limits;
}

/// Runs a started stop to its end and judges it by finite differences from
/// (q, v, a), the state it started from.
struct StopRun {
  double worst_jerk = 0, worst_acceleration = 0, worst_velocity = 0, worst_reversal = 0;
  double worst_overshoot = -std::numeric_limits<double>::infinity();  // [rad] beyond a position limit
  int ticks = 0;
  Vector7 ticks_to_rest = Vector7::Constant(-1);
  bool finished = false;
  Vector7 out = Vector7::Zero();

  StopRun(Stop& stop, const duet::RateLimits<7>& limits, double h, Vector7 q, Vector7 v, Vector7 a, int max_ticks) {
    Eigen::Matrix<bool, 7, 1> may_reverse;
    for (int i = 0; i < 7; ++i) {
      // No reversal, except where physics forces it (braking too hard to land
      // on v = 0), or where a position limit ahead shapes the stop: braking
      // onto it, the ticked motion may turn back from the limit a little
      // (seen: 4.5e-3 rad/s at 90 Hz, 3e-4 at 1 kHz), away from it.
      const double s = std::copysign(1.0, v[i]), braking = std::max(-s * a[i], 0.0);
      const double A = limits.acceleration_max[i], J = limits.jerk_max[i];
      const double ahead = s > 0 ? limits.position_max[i] - q[i] : q[i] - limits.position_min[i];
      const double stop_within = 2 * (v[i] * v[i] / (2 * A) + std::abs(v[i]) * (A + std::abs(a[i])) / J) + 0.01;
      may_reverse[i] = v[i] == 0.0 || std::abs(v[i]) - braking * braking / (2 * J) - braking * h <= 0.0 ||
                       ahead < stop_within;
    }
    const Vector7 v0 = v;
    for (ticks = 0; ticks < max_ticks && !stop.finished(); ++ticks) {
      (void)stop.tick(out);
      const Vector7 a_next = (out - v) / h;
      for (int i = 0; i < 7; ++i) {
        worst_jerk = std::max(worst_jerk, std::abs(a_next[i] - a[i]) / (limits.jerk_max[i] * h));
        worst_acceleration = std::max(worst_acceleration, std::abs(a_next[i]) / limits.acceleration_max[i]);
        worst_velocity = std::max(worst_velocity, std::abs(out[i]) / limits.velocity_max[i]);
        if (!may_reverse[i]) worst_reversal = std::max(worst_reversal, -std::copysign(1.0, v0[i]) * out[i]);
        if (out[i] == 0.0 && ticks_to_rest[i] < 0) ticks_to_rest[i] = ticks + 1;
        if (out[i] != 0.0) ticks_to_rest[i] = -1;
      }
      q += out * h;
      for (int i = 0; i < 7; ++i)
        worst_overshoot = std::max({worst_overshoot, q[i] - limits.position_max[i], limits.position_min[i] - q[i]});
      v = out;
      a = a_next;
    }
    for (int i = 0; i < 7; ++i)
      if (ticks == 0) ticks_to_rest[i] = 0;  // at rest from the start
    finished = stop.finished() && out.isZero(0.0);
  }
};

/// The fewest ticks in which any profile brings one joint from (v0, a0) to
/// rest: per-tick accelerations x_1 … x_K with |x_k − x_{k−1}| ≤ J·h,
/// |x_k| ≤ A, v0 + h·Σx = 0, and |x_K| ≤ J·h so that x_{K+1} = 0 (at rest
/// from then on). For a given K the reachable Σx form an interval whose ends
/// are the sums of the pointwise envelopes of those constraints (each
/// envelope is itself such a profile); feasibility grows with K, so the
/// least K is found by bisection. Reversal is allowed: a lower bound on any stop.
int fewest_ticks_to_rest(double v0, double a0, double A, double J, double h) {
  const auto feasible = [&](int K) {
    double lowest = 0.0, highest = 0.0;
    for (int k = 1; k <= K; ++k) {
      const double to_end = (K - k + 1) * J * h;
      lowest += std::max({a0 - k * J * h, -A, -to_end});
      highest += std::min({a0 + k * J * h, A, to_end});
    }
    const double needed = -v0 / h;
    return lowest <= needed * (1 + 1e-12) + 1e-12 && highest >= needed * (1 - 1e-12) - 1e-12;
  };
  if (feasible(0)) return 0;
  int lo = 0, hi = 1;
  while (!feasible(hi)) lo = hi, hi *= 2;
  while (hi - lo > 1) {
    const int mid = (lo + hi) / 2;
    (feasible(mid) ? hi : lo) = mid;
  }
  return hi;
}
}  // namespace

TEST_CASE("Stop profile: limits and inputs are checked, a default-constructed stop is at rest", "[safety][stop]") {
  duet::RateLimits<7> limits;
  limits.position_min.setConstant(-1.0);
  limits.position_max.setConstant(1.0);
  limits.velocity_max.setConstant(1.0);
  limits.acceleration_max.setConstant(8.6);
  limits.jerk_max.setConstant(200.0);
  auto bad = limits;
  bad.acceleration_max[2] = 0.0;  // would be an infinite stop
  CHECK(Stop::create(bad, 1e-3).error().what() == "acceleration_max[2]: out of range");
  bad = limits;
  bad.jerk_max[4] = -200.0;
  CHECK(Stop::create(bad, 1e-3).error().what() == "jerk_max[4]: out of range");
  bad = limits;
  bad.velocity_max[0] = std::nan("");
  CHECK(Stop::create(bad, 1e-3).error().what() == "velocity_max[0]: out of range");
  CHECK(Stop::create(limits, 0.0).error().what() == "period_s: out of range");

  Stop idle;  // default-constructed: nothing to stop, never garbage
  CHECK(idle.finished());
  Vector7 out = Vector7::Constant(1.0);
  (void)idle.tick(out);
  CHECK(out.isZero(0.0));
  CHECK_FALSE(idle.start(Vector7::Zero(), Vector7::Zero(), Vector7::Zero()));

  auto stop = Stop::create(limits, 1e-3);
  REQUIRE(stop);
  CHECK(stop->finished());
  Vector7 qd = Vector7::Constant(0.5);
  qd[3] = std::nan("");
  const auto refused = stop->start(Vector7::Zero(), qd, Vector7::Zero());
  REQUIRE_FALSE(refused);
  CHECK(refused.error().what() == "qd_measured[3]: not finite");
  CHECK(stop->finished());  // nothing half-started
  qd[3] = 0.5;
  Vector7 qdd = Vector7::Zero();
  qdd[1] = std::numeric_limits<double>::infinity();
  CHECK(stop->start(Vector7::Zero(), qd, qdd).error().what() == "qdd_measured[1]: not finite");
}

TEST_CASE("Stop profile: from any state the limiter allows, at rest inside every limit, jerk-limited from the "
          "current acceleration",
          "[safety][stop]") {
  const auto seed = duet::test::seed() + 20;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  double worst_jerk = 0, worst_acceleration = 0, worst_velocity = 0, worst_reversal = 0, worst_overshoot = -1;
  int moving_starts = 0, accelerating_starts = 0;
  for (int run = 0; run < 300; ++run) {
    const auto limits = random_limits(rng);
    const double dt = run % 3 == 0 ? 1.0 / 90.0 : 1e-3;
    auto limiter = Limiter::create(limits, dt);
    REQUIRE(limiter);
    Vector7 q0;
    for (int i = 0; i < 7; ++i) {
      const double lo = std::max(limits.position_min[i], -3.0), hi = std::min(limits.position_max[i], 3.0);
      q0[i] = lo + (hi - lo) * u(rng);
    }
    REQUIRE(limiter->reset(q0));
    // A naive operator drives the arm into its limits for a while; SAFE-STOP
    // comes at a random tick, whatever the arm is doing.
    Vector7 command = Vector7::Zero(), out;
    const int until = 1 + static_cast<int>(u(rng) * 3.0 / dt);
    for (int k = 0; k < until; ++k) {
      if (u(rng) < 8 * dt)
        for (int i = 0; i < 7; ++i)
          command[i] = u(rng) < 0.5 ? std::copysign(2.0 * limits.velocity_max[i], u(rng) - 0.5)
                                    : 2.0 * (u(rng) - 0.5) * limits.velocity_max[i];
      (void)limiter->limit(command, out);
    }
    moving_starts += limiter->velocity().cwiseAbs().maxCoeff() > 0.1;
    accelerating_starts += limiter->acceleration().cwiseAbs().maxCoeff() > 1.0;
    Stop stop;
    stop.start(*limiter);
    StopRun result(stop, limits, dt, limiter->position(), limiter->velocity(), limiter->acceleration(),
                   static_cast<int>(10.0 / dt));
    CAPTURE(seed, run, dt, limiter->velocity().transpose(), limiter->acceleration().transpose(), result.ticks);
    CHECK(result.finished);  // at rest, and it stays there
    worst_jerk = std::max(worst_jerk, result.worst_jerk);
    worst_acceleration = std::max(worst_acceleration, result.worst_acceleration);
    worst_velocity = std::max(worst_velocity, result.worst_velocity);
    worst_reversal = std::max(worst_reversal, result.worst_reversal);
    worst_overshoot = std::max(worst_overshoot, result.worst_overshoot);
  }
  INFO("seed " << seed << ": worst shares j " << worst_jerk << ", a " << worst_acceleration << ", v " << worst_velocity
               << "; reversal " << worst_reversal << " /s; overshoot " << worst_overshoot << " rad");
  CHECK(worst_jerk <= 1 + kTolerance);  // the first tick included: it starts from the current acceleration
  CHECK(worst_acceleration <= 1 + kTolerance);
  CHECK(worst_velocity <= 1 + kTolerance);
  CHECK(worst_reversal <= kReversalTolerance);
  CHECK(worst_overshoot <= 0.0);  // inside every position limit, the braking reserve was enough
  CHECK(moving_starts > 200);
  CHECK(accelerating_starts > 100);
}

TEST_CASE("Stop profile: with the Gen3's limits a slow joint near its limit stays inside it", "[safety][stop]") {
  const auto chain = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  const auto limits = duet::make_rate_limits(*chain, duet::RateLimiterConfig{});
  REQUIRE(limits);
  const double dt = 1e-3;
  auto limiter = Limiter::create(*limits, dt);
  REQUIRE(limiter);
  Vector7 q0 = Vector7::Zero();
  q0[5] = limits->position_max[5] - 0.09;  // joint 6 (±2.09 rad) 90 mrad from its limit
  REQUIRE(limiter->reset(q0));
  Vector7 command = Vector7::Zero(), out;
  command[0] = limits->velocity_max[0];  // a fast joint: the old synchronised stop was long
  command[5] = 0.3;                      // the slow one pushes into its limit
  for (int k = 0; k < 400; ++k) (void)limiter->limit(command, out);
  REQUIRE(out[0] == limits->velocity_max[0]);
  REQUIRE(out[5] > 0.0);  // still braking onto the limit
  Stop stop;
  stop.start(*limiter);
  StopRun result(stop, *limits, dt, limiter->position(), limiter->velocity(), limiter->acceleration(), 5000);
  CAPTURE(limits->position_max[5] - limiter->position()[5], result.worst_overshoot, result.worst_jerk);
  CHECK(result.finished);
  CHECK(result.worst_overshoot <= 0.0);
  CHECK(result.worst_jerk <= 1 + kTolerance);
  CHECK(result.worst_acceleration <= 1 + kTolerance);
}

TEST_CASE("Stop profile: each joint is at rest as soon as any jerk-limited profile allows (numerical search)",
          "[safety][stop][optimal]") {
  const auto seed = duet::test::seed() + 21;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int exact = 0, one_late = 0, compared = 0;
  for (int run = 0; run < 200; ++run) {
    auto limits = random_limits(rng);
    limits.position_min.setConstant(-std::numeric_limits<double>::infinity());  // the stop's time alone
    limits.position_max.setConstant(std::numeric_limits<double>::infinity());
    const double dt = run % 2 ? 1e-3 : 1.0 / 90.0;
    auto limiter = Limiter::create(limits, dt);
    REQUIRE(limiter);
    // States the limiter allows: within V and A, and able to keep V.
    Vector7 v0, a0;
    for (int i = 0; i < 7; ++i) {
      const double V = limits.velocity_max[i], A = limits.acceleration_max[i], J = limits.jerk_max[i];
      a0[i] = run % 5 == 0 ? 0.0 : A * (2 * u(rng) - 1);
      const double room = a0[i] * std::abs(a0[i]) / (2 * J);  // what the acceleration still adds
      v0[i] = std::clamp(V * (2 * u(rng) - 1), -V - std::min(room, 0.0), V - std::max(room, 0.0));
    }
    REQUIRE(limiter->reset(Vector7::Zero(), v0, a0));
    Stop stop;
    stop.start(*limiter);
    StopRun result(stop, limits, dt, Vector7::Zero(), v0, a0, static_cast<int>(20.0 / dt));
    REQUIRE(result.finished);
    for (int i = 0; i < 7; ++i) {
      const int best = fewest_ticks_to_rest(v0[i], a0[i], limits.acceleration_max[i], limits.jerk_max[i], dt);
      const int took = static_cast<int>(result.ticks_to_rest[i]);
      CAPTURE(seed, run, i, dt, v0[i], a0[i], limits.acceleration_max[i], limits.jerk_max[i], best, took);
      CHECK(took >= best);      // the search is a true lower bound
      CHECK(took <= best + 1);  // and the stop is within one period of it
      exact += took == best;
      one_late += took == best + 1;
      ++compared;
    }
  }
  INFO(exact << " of " << compared << " joint stops as short as the search's, " << one_late << " one period longer");
  CHECK(exact + one_late == compared);
  CHECK(exact > compared / 10);  // the bound is attained, not only approached
}
