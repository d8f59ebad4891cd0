// The joint rate limiter, checked from outside: the test integrates the
// output itself (each command held for one period) and takes its own finite
// differences, so velocity, acceleration, jerk and position are judged by
// the test's arithmetic, not the limiter's. Streams are seeded and random;
// commands that keep the limits must come out bit for bit.

#include <cmath>
#include <numbers>
#include <random>

#include <catch2/catch.hpp>

#include <duet/ik/detail/joint_space.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/model/urdf.hpp>
#include <duet/safety/rate_limiter.hpp>
#include <duet/fwd.hpp>
#include <duet/safety/tool_speed_cap.hpp>

#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {
using Vector7 = Eigen::Matrix<double, 7, 1>;
using Limiter = duet::RateLimiter<7>;
using duet::RateLimit;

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
  if (u(rng) < 0.3) {  // a continuous joint
    limits.position_min[6] = -std::numeric_limits<double>::infinity();
    limits.position_max[6] = std::numeric_limits<double>::infinity();
  }
  return limits;
}

/// The test's own bookkeeping of a limited stream: position by holding each
/// command for one period, acceleration and jerk by finite differences.
struct Oracle {
  duet::RateLimits<7> limits;
  double dt;
  Vector7 q, v = Vector7::Zero(), a = Vector7::Zero();
  double worst_velocity = 0, worst_acceleration = 0, worst_jerk = 0;  // as shares of the limit
  double worst_overshoot = 0;        // [rad] beyond a position limit
  double worst_braking_speed = 0;    // speed towards a limit as a share of sqrt(2·A·d)

  void step(const Vector7& v_next) {
    const Vector7 a_next = (v_next - v) / dt;
    const Vector7 jerk = (a_next - a) / dt;
    for (int i = 0; i < 7; ++i) {
      worst_velocity = std::max(worst_velocity, std::abs(v_next[i]) / limits.velocity_max[i]);
      worst_acceleration = std::max(worst_acceleration, std::abs(a_next[i]) / limits.acceleration_max[i]);
      worst_jerk = std::max(worst_jerk, std::abs(jerk[i]) / limits.jerk_max[i]);
      // Without a jerk limit the fastest stop from v needs v²/(2A); with
      // one, more: so v ≤ sqrt(2·A·d), d from where this tick starts.
      const double d = v_next[i] > 0 ? limits.position_max[i] - q[i] : q[i] - limits.position_min[i];
      if (v_next[i] != 0 && std::isfinite(d))
        worst_braking_speed = std::max(worst_braking_speed, std::abs(v_next[i]) /
                                                                std::sqrt(2 * limits.acceleration_max[i] * std::max(d, 1e-300)));
    }
    q += v_next * dt;
    for (int i = 0; i < 7; ++i)
      worst_overshoot = std::max({worst_overshoot, q[i] - limits.position_max[i], limits.position_min[i] - q[i]});
    v = v_next;
    a = a_next;
  }
};

constexpr double kTolerance = 1e-9;  // shares of a limit: rounding only
}  // namespace

TEST_CASE("Rate limits from the Gen3's URDF: speed cap, default acceleration, typed errors", "[safety][rate]") {
  const auto chain = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  duet::RateLimiterConfig config;
  const auto limits = duet::make_rate_limits(*chain, config);
  REQUIRE(limits);
  for (int i = 0; i < 7; ++i) {
    CHECK(limits->velocity_max[i] == std::min(1.5, chain->qd_max()[i]));
    CHECK(limits->acceleration_max[i] == 8.6);
    CHECK(limits->jerk_max[i] == config.jerk);
    CHECK(limits->position_min[i] == chain->q_min()[i]);
  }
  config.speed_cap = 0.5;  // a reduced-speed mode: the cap wins over the robot's own limit
  CHECK(duet::make_rate_limits(*chain, config)->velocity_max.isApproxToConstant(0.5));

  // A joint without an acceleration limit needs the configured default.
  const std::string urdf = R"(<robot name="r"><link name="a"/><link name="b"/>
    <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="2"/></joint></robot>)";
  const auto description = duet::UrdfDescription::from_string(urdf);
  REQUIRE(description);
  const auto one = description->chain<Eigen::Dynamic>("a", "b");
  REQUIRE(one);
  const auto missing = duet::make_rate_limits(*one, duet::RateLimiterConfig{});
  REQUIRE_FALSE(missing);
  CHECK(missing.error().what() == "acceleration limit[0]: out of range");
  duet::RateLimiterConfig with_default;
  with_default.default_acceleration = 3.0;
  const auto filled = duet::make_rate_limits(*one, with_default);
  REQUIRE(filled);
  CHECK((*filled).acceleration_max[0] == 3.0);
  CHECK((*filled).velocity_max[0] == 1.5);
  with_default.jerk = -1;
  CHECK(duet::make_rate_limits(*one, with_default).error().what() == "jerk: out of range");
}

TEST_CASE("Rate limiter: bad limits, periods and measured states are typed errors", "[safety][rate]") {
  std::mt19937_64 rng(duet::test::seed());
  auto limits = random_limits(rng);
  CHECK(Limiter::create(limits, 0.0).error().what() == "period_s: out of range");
  CHECK(Limiter::create(limits, std::nan("")).error().what() == "period_s: out of range");
  auto bad = limits;
  bad.jerk_max[3] = 0.0;
  CHECK(Limiter::create(bad, 1e-3).error().what() == "jerk_max[3]: out of range");
  bad = limits;
  bad.position_min[2] = bad.position_max[2];
  CHECK(Limiter::create(bad, 1e-3).error().what() == "position_min/position_max[2]: out of range");

  auto limiter = Limiter::create(limits, 1e-3);
  REQUIRE(limiter);
  const Vector7 q = Vector7::Constant(0.1);
  REQUIRE(limiter->reset(q));
  Vector7 nan_q = q;
  nan_q[5] = std::nan("");
  const auto rejected = limiter->reset(nan_q);
  REQUIRE_FALSE(rejected);
  CHECK(rejected.error().what() == "q_measured[5]: not finite");
  CHECK(limiter->position() == q);  // nothing half-updated
}

TEST_CASE("Rate limiter: commands within the limits pass bit for bit", "[safety][rate]") {
  std::mt19937_64 rng(duet::test::seed() + 1);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int run = 0; run < 100; ++run) {
    const auto limits = random_limits(rng);
    const double dt = run % 2 ? 1e-3 : 1.0 / 90.0;
    auto limiter = Limiter::create(limits, dt);
    REQUIRE(limiter);
    const Vector7 q0 = (limits.position_min.cwiseMax(-10.0) + limits.position_max.cwiseMin(10.0)) / 2.0;
    REQUIRE(limiter->reset(q0));
    // v = V0 (cos ωt − cos 2ωt): starts at rest with zero acceleration,
    // averages zero, and keeps |v| ≤ 2·V0, |a| ≤ 3·V0·ω, |jerk| ≤ 5·V0·ω²
    // and the travel within 1.5·V0/ω of the start, all well inside the
    // limits (including the room to brake): nothing here should be touched.
    Vector7 V0, w;
    for (int i = 0; i < 7; ++i) {
      const double V = limits.velocity_max[i], A = limits.acceleration_max[i], J = limits.jerk_max[i];
      const double brake = V * V / A + V * A / J;  // more than any stop from V needs
      const double room = std::min(limits.position_max[i] - q0[i], 10.0) - brake;
      const double a_amp = std::min(0.5 * A, std::sqrt(0.4 * V * J));  // a²/(2J) ≤ 0.2·V
      w[i] = 0.5 + 5.5 * u(rng);
      V0[i] = u(rng) * std::min({0.35 * V, a_amp / (3 * w[i]), 0.5 * J / (5 * w[i] * w[i]),
                                 std::max(room, 0.0) * w[i] / 6.0});
    }    Vector7 out;
    for (int k = 1; k <= 2000; ++k) {
      const Vector7 command = (V0.array() * ((w.array() * (k * dt)).cos() - (2.0 * w.array() * (k * dt)).cos())).matrix();
      const auto result = limiter->limit(command, out);
      CAPTURE(run, k, dt, command.transpose(), out.transpose());
      REQUIRE(result.limited_by == RateLimit::none);
      REQUIRE(out == command);
    }
  }
}

TEST_CASE("Rate limiter: random command streams never break a limit (finite-difference oracle)", "[safety][rate]") {
  const auto seed = duet::test::seed() + 2;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Oracle worst{};
  int position_limited = 0, infeasible = 0;
  for (int run = 0; run < 200; ++run) {
    const auto limits = random_limits(rng);
    const double dt = run % 3 == 0 ? 1.0 / 90.0 : 1e-3;
    auto limiter = Limiter::create(limits, dt);
    REQUIRE(limiter);
    // Start anywhere in range, some runs right at a limit.
    Vector7 q0;
    for (int i = 0; i < 7; ++i) {
      const double lo = std::max(limits.position_min[i], -3.0), hi = std::min(limits.position_max[i], 3.0);
      q0[i] = lo + (hi - lo) * u(rng);
      if (run % 5 == 0) q0[i] = u(rng) < 0.5 ? lo : hi;
    }
    REQUIRE(limiter->reset(q0));
    Oracle oracle{limits, dt, q0};
    // A naive operator: jumps between random velocities up to twice the
    // limit, often pushing at the limits for long stretches, sometimes NaN.
    Vector7 command = Vector7::Zero(), out;
    const int ticks = static_cast<int>(6.0 / dt);
    for (int k = 0; k < ticks; ++k) {
      if (u(rng) < 5 * dt) {
        for (int i = 0; i < 7; ++i) {
          const double r = u(rng);
          command[i] = r < 0.3 ? 2.0 * (u(rng) - 0.5) * 2.0 * limits.velocity_max[i]
                     : r < 0.6 ? std::copysign(2.0 * limits.velocity_max[i], u(rng) - 0.5)
                     : r < 0.8 ? command[i] : 0.0;
        }
      }
      Vector7 sent = command;
      if (u(rng) < 0.002) sent[static_cast<int>(u(rng) * 7)] = std::nan("");
      const auto result = limiter->limit(sent, out);
      if (has(result.limited_by, RateLimit::position)) ++position_limited;
      if (has(result.limited_by, RateLimit::position_infeasible)) ++infeasible;
      CAPTURE(seed, run, k);
      REQUIRE(out.allFinite());
      oracle.step(out);
    }
    CHECK((oracle.q - limiter->position()).norm() < 1e-9);
    worst.worst_velocity = std::max(worst.worst_velocity, oracle.worst_velocity);
    worst.worst_acceleration = std::max(worst.worst_acceleration, oracle.worst_acceleration);
    worst.worst_jerk = std::max(worst.worst_jerk, oracle.worst_jerk);
    worst.worst_overshoot = std::max(worst.worst_overshoot, oracle.worst_overshoot);
    worst.worst_braking_speed = std::max(worst.worst_braking_speed, oracle.worst_braking_speed);
  }
  INFO("seed " << seed << ": worst shares v " << worst.worst_velocity << ", a " << worst.worst_acceleration
               << ", j " << worst.worst_jerk << ", v/sqrt(2ad) " << worst.worst_braking_speed << "; overshoot "
               << worst.worst_overshoot << " rad");
  CHECK(worst.worst_velocity <= 1 + kTolerance);
  CHECK(worst.worst_acceleration <= 1 + kTolerance);
  CHECK(worst.worst_jerk <= 1 + kTolerance);
  CHECK(worst.worst_overshoot <= 0.0);
  CHECK(worst.worst_braking_speed <= 1.0);
  // The streams did exercise the limits, and the limits are not loose.
  CHECK(position_limited > 1000);
  CHECK(infeasible == 0);
  CHECK(worst.worst_velocity > 0.999);
  CHECK(worst.worst_acceleration > 0.999);
  CHECK(worst.worst_jerk > 0.999);
}

TEST_CASE("Rate limiter: full speed into a position limit stops just before it", "[safety][rate]") {
  std::mt19937_64 rng(duet::test::seed() + 3);
  for (int run = 0; run < 50; ++run) {
    auto limits = random_limits(rng);
    limits.position_min[6] = -1.0;  // no continuous joint here
    limits.position_max[6] = 1.0;
    const double dt = run % 2 ? 1e-3 : 1.0 / 90.0;
    auto limiter = Limiter::create(limits, dt);
    REQUIRE(limiter);
    REQUIRE(limiter->reset(Vector7::Zero()));
    Oracle oracle{limits, dt, Vector7::Zero()};
    const Vector7 command = (run % 4 < 2 ? 1.0 : -1.0) * limits.velocity_max * 1.5;
    Vector7 out;
    for (int k = 0; k < static_cast<int>(14.0 / dt); ++k) {
      (void)limiter->limit(command, out);
      oracle.step(out);
    }
    CAPTURE(run, dt, oracle.q.transpose());
    CHECK(oracle.worst_overshoot <= 0.0);
    CHECK(oracle.worst_jerk <= 1 + kTolerance);
    CHECK(out.cwiseAbs().maxCoeff() < 1e-6);  // at rest against the limit
    // Close to the limit: the guarantee does not cost much range.
    const Vector7 target = run % 4 < 2 ? limits.position_max : limits.position_min;
    CHECK((oracle.q - target).cwiseAbs().maxCoeff() < 0.02);
  }
}

TEST_CASE("Rate limiter: reset forgets the last command; NaN commands brake to rest", "[safety][rate]") {
  std::mt19937_64 rng(duet::test::seed() + 4);
  auto limits = random_limits(rng);
  limits.position_min.setConstant(-10.0);  // far: this test is not about them
  limits.position_max.setConstant(10.0);
  const double dt = 1e-3;
  auto limiter = Limiter::create(limits, dt);
  REQUIRE(limiter);
  REQUIRE(limiter->reset(Vector7::Zero()));
  Vector7 out;
  const Vector7 fast = 0.9 * limits.velocity_max;
  for (int k = 0; k < 2000; ++k) (void)limiter->limit(fast, out);
  REQUIRE(out.cwiseAbs().minCoeff() > 0.1);

  // NaN: every joint slows to rest within the limits, and stays there.
  Oracle oracle{limits, dt, limiter->position(), out, limiter->acceleration()};
  Vector7 bad = fast;
  bad[2] = std::numeric_limits<double>::infinity();
  int ticks = 0;
  while (!out.isZero() && ticks < 5000) {
    const Vector7 before = out;
    const auto result = limiter->limit(bad, out);
    CHECK(has(result.limited_by, RateLimit::invalid_command));
    CAPTURE(ticks, before.transpose(), out.transpose(), limiter->acceleration().transpose());
    CHECK((out.cwiseAbs().array() <= before.cwiseAbs().array() + 1e-12).all());  // never faster
    oracle.step(out);
    ++ticks;
  }
  CHECK(out.isZero());
  CHECK(oracle.worst_jerk <= 1 + kTolerance);

  // After a pause, control restarts from the measured state: the stale
  // command does not come back; the output starts from rest.
  const Vector7 measured = limiter->position() + Vector7::Constant(0.01);
  REQUIRE(limiter->reset(measured));
  CHECK(limiter->velocity().isZero());
  (void)limiter->limit(fast, out);
  CHECK((out.cwiseAbs().array() <= limits.jerk_max.array() * dt * dt * (1 + 1e-12)).all());
  CHECK(limiter->position().isApprox(measured + out * dt));
}

TEST_CASE("Rate limiter: a joint found past its limit may only stop or move back", "[safety][rate]") {
  std::mt19937_64 rng(duet::test::seed() + 5);
  auto limits = random_limits(rng);
  limits.position_min[6] = -1.0;
  limits.position_max[6] = 1.0;
  auto limiter = Limiter::create(limits, 1e-3);
  REQUIRE(limiter);
  const Vector7 beyond = limits.position_max + Vector7::Constant(0.05);
  REQUIRE(limiter->reset(beyond, 0.2 * limits.velocity_max));  // and still moving out
  Vector7 out;
  const Vector7 outward = limits.velocity_max;
  for (int k = 0; k < 3000; ++k) {
    const auto result = limiter->limit(outward, out);
    if (k == 0) CHECK(has(result.limited_by, RateLimit::position_infeasible));
  }
  CHECK(out.isZero());
  const Vector7 stopped_at = limiter->position();
  CHECK(((stopped_at - beyond).array() < 0.2 * 0.2).all());  // braked, did not run on
  // Commanded inwards, it moves back into range.
  for (int k = 0; k < 5000; ++k) (void)limiter->limit(-outward, out);
  CHECK((limiter->position().array() < limits.position_max.array()).all());
}

TEST_CASE("Tool speed cap: the tool keeps its direction and the cap, judged by finite differences of FK",
          "[safety][rate][tool-speed]") {
  const auto chain = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  duet::Gen3Data data(*chain);
  std::mt19937_64 rng(duet::test::seed() + 6);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  duet::ToolSpeedCap cap;
  cap.max_linear_speed = 0.25;   // reduced-speed mode [m/s]
  cap.max_angular_speed = 1.0;   // [rad/s]
  // The oracle: the tool's speed from FK alone, by central differences along qd.
  const auto speeds = [&](const Vector7& q, const Vector7& qd) {
    const double h = 1e-6;
    duet::forward_kinematics(*chain, data, q + h * qd);
    const Eigen::Isometry3d ahead = data.base_T_tool;
    duet::forward_kinematics(*chain, data, q - h * qd);
    const Eigen::Isometry3d behind = data.base_T_tool;
    const double linear = (ahead.translation() - behind.translation()).norm() / (2 * h);
    const double angular = Eigen::AngleAxisd(ahead.linear() * behind.linear().transpose()).angle() / (2 * h);
    return std::pair{linear, angular};
  };
  int capped = 0, untouched = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    Vector7 q;
    duet::detail::random_configuration(*chain, rng, q);
    Vector7 qd;
    for (int i = 0; i < 7; ++i) qd[i] = chain->qd_max()[i] * u(rng) * (trial % 2 ? 1.0 : 0.1);
    duet::compute_tool_jacobian(*chain, data, q);
    const Eigen::Matrix<double, 6, 7> J = data.base_J_tool;
    Vector7 out = qd;
    const double factor = cap.apply(J, out);
    const auto [linear, angular] = speeds(q, out);
    const auto [linear_in, angular_in] = speeds(q, qd);
    CAPTURE(trial, factor, linear, angular, linear_in, angular_in);
    CHECK(linear <= cap.max_linear_speed * (1 + 1e-6));
    CHECK(angular <= cap.max_angular_speed * (1 + 1e-6));
    CHECK((out - factor * qd).norm() <= 1e-15 * qd.norm());  // one factor for all joints
    if (linear_in <= 0.999 * cap.max_linear_speed && angular_in <= 0.999 * cap.max_angular_speed) {
      CHECK(factor == 1.0);
      CHECK(out == qd);
      ++untouched;
    } else if (factor < 1.0) {
      // Capped to exactly the binding cap, not below it.
      CHECK(std::max(linear / cap.max_linear_speed, angular / cap.max_angular_speed) == Approx(1.0).epsilon(1e-6));
      ++capped;
    }
  }
  CHECK(capped > 200);
  CHECK(untouched > 200);

  // A Jacobian that is not finite stops the joints.
  Eigen::Matrix<double, 6, 7> broken = Eigen::Matrix<double, 6, 7>::Ones();
  broken(2, 3) = std::nan("");
  Vector7 qd = Vector7::Ones();
  CHECK(cap.apply(broken, qd) == 0.0);
  CHECK(qd.isZero());
}
