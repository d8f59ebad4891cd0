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
/// [/s] A joint braked onto a position limit lands on v = 0 as exactly as the
/// limiter's position search resolves it (seen: 1.1e-7 at 90 Hz).
constexpr double kReversalTolerance = 1e-6;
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

TEST_CASE("Rate limiter: reset forgets the last command, NaN commands brake to rest", "[safety][rate]") {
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
  const auto created = duet::ToolSpeedCap::create(0.25, 1.0);  // reduced-speed mode [m/s], [rad/s]
  REQUIRE(created);
  const duet::ToolSpeedCap cap = *created;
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
    CHECK(linear <= cap.max_linear_speed() * (1 + 1e-6));
    CHECK(angular <= cap.max_angular_speed() * (1 + 1e-6));
    CHECK((out - factor * qd).norm() <= 1e-15 * qd.norm());  // one factor for all joints
    if (linear_in <= 0.999 * cap.max_linear_speed() && angular_in <= 0.999 * cap.max_angular_speed()) {
      CHECK(factor == 1.0);
      CHECK(out == qd);
      ++untouched;
    } else if (factor < 1.0) {
      // Capped to exactly the binding cap, not below it.
      CHECK(std::max(linear / cap.max_linear_speed(), angular / cap.max_angular_speed()) == Approx(1.0).epsilon(1e-6));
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

TEST_CASE("Tool speed cap: NaN or negative speeds are typed errors, zero and infinity are caps",
          "[safety][rate][tool-speed]") {
  CHECK(duet::ToolSpeedCap::create(std::nan(""), 1.0).error().what() == "max_linear_speed: out of range");
  CHECK(duet::ToolSpeedCap::create(-0.25, 1.0).error().what() == "max_linear_speed: out of range");
  CHECK(duet::ToolSpeedCap::create(0.25, std::nan("")).error().what() == "max_angular_speed: out of range");
  CHECK(duet::ToolSpeedCap::create(0.25, -1.0).error().what() == "max_angular_speed: out of range");
  const Eigen::Matrix<double, 6, 7> J = Eigen::Matrix<double, 6, 7>::Identity();
  Vector7 qd = Vector7::Constant(0.5);
  CHECK(duet::ToolSpeedCap::create(0.0, 0.0)->apply(J, qd) == 0.0);  // zero: no tool motion
  CHECK(qd.isZero());
  qd = Vector7::Constant(0.5);
  const auto none = duet::ToolSpeedCap::create(std::numeric_limits<double>::infinity(),
                                               std::numeric_limits<double>::infinity());
  REQUIRE(none);
  CHECK(none->apply(J, qd) == 1.0);
  CHECK(duet::ToolSpeedCap{}.apply(J, qd) == 1.0);  // default: no cap
}

// ---------------------------------------------------------------------------
// Issue 9, item 5: the limits hold from every state the limiter can be put in
// (a reset above the speed limit, limits changed on a live limiter, random
// states near and past the position limits with non-zero accelerations).
// The oracles below know only the physics: finite differences of the output,
// and a numerical search over all discrete jerk-limited profiles.

namespace {

/// The physics of one joint under limits A [/s²] and J [/s³] at period h [s],
/// found by search over every per-tick acceleration sequence x_1, x_2, …
/// with |x_k − x_{k−1}| ≤ J·h and |x_k| ≤ A (or, while |x| is above A after a
/// change of limits, falling by J·h a tick). For every k the smallest x_k any
/// such sequence can have is the pointwise envelope of those constraints, so
/// the envelope sequence minimises every later velocity and position at once.
struct JointPhysics {
  double A, J, h;

  [[nodiscard]] double lowest_acceleration(double a0, int k) const {
    return std::max(a0 - k * J * h, -std::max(A, std::abs(a0) - k * J * h));
  }
  /// The least forward excursion [rad] beyond the current position (held
  /// commands: q_k = q_{k−1} + v_k·h) of any profile from (v0, a0): a lower
  /// bound on how far the joint must still travel in the + direction.
  [[nodiscard]] double least_forward_travel(double v0, double a0) const {
    double v = v0, q = 0.0, furthest = 0.0;
    for (int k = 1; k < 1000000; ++k) {
      const double x = lowest_acceleration(a0, k);
      v += x * h;
      if (v <= 0.0 && x <= 0.0) break;  // moving back, and nothing pushes it forward again
      q += v * h;
      furthest = std::max(furthest, q);
    }
    return furthest;
  }
  /// The largest speed [/s] either way that no profile from (v0, a0) can
  /// avoid reaching: the acceleration needs |a0|/J to return to zero.
  [[nodiscard]] double unavoidable_peak(double v0, double a0) const {
    const double carried = std::copysign(a0 * a0 / (2.0 * J) + std::abs(a0) * h, a0);
    return std::max(std::abs(v0), std::abs(v0 + carried));
  }
};

/// Checks a stream of one joint's outputs by finite differences, tick by
/// tick, against the limits in force and the state at the last change of
/// limits (or reset): the "event".
struct StreamOracle {
  duet::RateLimits<7> limits;
  double h;
  Vector7 q, v, a;
  Vector7 velocity_allowed = Vector7::Zero(), settled_by_tick = Vector7::Zero();
  Vector7 position_max_allowed = Vector7::Zero(), position_min_allowed = Vector7::Zero();
  Eigen::Matrix<bool, 7, 1> settled = Eigen::Matrix<bool, 7, 1>::Constant(false);
  int tick = 0;
  bool started = false;
  // Worst findings over the stream (shares of a limit; radians).
  double worst_jerk = 0, worst_acceleration = 0, worst_velocity = 0, worst_overshoot = 0, worst_reversal = 0;
  int late_recoveries = 0;

  /// A reset to (q, v, a) or a change of limits: what may happen from here.
  void event(const duet::RateLimits<7>& now_limits) {
    limits = now_limits;
    for (int i = 0; i < 7; ++i) {
      const double V = limits.velocity_max[i], A = limits.acceleration_max[i], J = limits.jerk_max[i];
      const JointPhysics joint{A, J, h};
      const double peak = joint.unavoidable_peak(v[i], a[i]);
      velocity_allowed[i] = std::max(V, peak);
      settled[i] = peak <= V;
      // Time-optimal return below V: ramp a to −A, hold, ramp back to 0.
      const double push = std::max(std::copysign(1.0, v[i]) * a[i], 0.0);
      const double t_recover = (push + A) / J + std::max(peak - V, 0.0) / A + A / J;
      settled_by_tick[i] = tick + std::ceil(t_recover / h) + 8;  // each of the three phases may round up a few ticks
      // A joint that can clearly stop before a limit must never pass it;
      // otherwise it may pass it by no more than a little over the least travel.
      const double slack = 2 * std::abs(v[i]) * h + 2 * A * h * h + 1e-9;
      const double up = 1.25 * joint.least_forward_travel(v[i], a[i]) + slack;
      const double down = 1.25 * joint.least_forward_travel(-v[i], -a[i]) + slack;
      // An allowance once given stands (a later change of limits cannot undo an overshoot).
      const double max_before = started ? position_max_allowed[i] : -std::numeric_limits<double>::infinity();
      const double min_before = started ? position_min_allowed[i] : std::numeric_limits<double>::infinity();
      position_max_allowed[i] = std::max({limits.position_max[i], q[i] + up, max_before});
      position_min_allowed[i] = std::min({limits.position_min[i], q[i] - down, min_before});
    }
    started = true;
  }

  void step(const Vector7& command, const Vector7& v_next) {
    ++tick;
    const Vector7 a_next = (v_next - v) / h;
    for (int i = 0; i < 7; ++i) {
      const double V = limits.velocity_max[i], A = limits.acceleration_max[i], J = limits.jerk_max[i];
      worst_jerk = std::max(worst_jerk, std::abs(a_next[i] - a[i]) / (J * h));
      worst_acceleration = std::max(worst_acceleration, std::abs(a_next[i]) / std::max(A, std::abs(a[i]) - J * h));
      worst_velocity = std::max(worst_velocity, std::abs(v_next[i]) / (settled[i] ? V : velocity_allowed[i]));
      // No reversal against the command where physics allows none.
      if (command[i] * v[i] > 0.0) {
        const double s = std::copysign(1.0, v[i]);
        const double braking = std::max(-s * a[i], 0.0);
        if (std::abs(v[i]) - braking * braking / (2 * J) - braking * h > 1e-12)
          worst_reversal = std::max(worst_reversal, -s * v_next[i]);
      }
      const double peak = JointPhysics{A, J, h}.unavoidable_peak(v_next[i], a_next[i]);
      if (!settled[i] && peak <= V * (1 + 1e-9)) settled[i] = true;
      if (!settled[i] && tick > settled_by_tick[i]) {
        ++late_recoveries;
        settled_by_tick[i] = 1e18;  // count each joint once
      }
    }
    q += v_next * h;
    for (int i = 0; i < 7; ++i)
      worst_overshoot = std::max({worst_overshoot, q[i] - position_max_allowed[i], position_min_allowed[i] - q[i]});
    v = v_next;
    a = a_next;
  }
};

duet::RateLimits<7> gen3_like(double V = 1.3963, double A = 8.6, double J = 200.0) {
  duet::RateLimits<7> limits;
  limits.position_min.setConstant(-std::numeric_limits<double>::infinity());
  limits.position_max.setConstant(std::numeric_limits<double>::infinity());
  limits.velocity_max.setConstant(V);
  limits.acceleration_max.setConstant(A);
  limits.jerk_max.setConstant(J);
  return limits;
}

}  // namespace

TEST_CASE("Rate limiter: a reset above the speed limit comes back inside it at A and J, says over-speed",
          "[safety][rate][over-speed]") {
  const double V = 1.3963, A = 8.6, J = 200.0, dt = 1e-3;
  const auto limits = gen3_like(V, A, J);
  for (const double qd0 : {1.815, 2 * V, 20 * V, -1.815, -2 * V, -20 * V}) {
    for (const double share : {1.0, 0.5, 0.0}) {  // command: at the limit, half of it, stop
      auto limiter = Limiter::create(limits, dt);
      REQUIRE(limiter);
      REQUIRE(limiter->reset(Vector7::Zero(), Vector7::Constant(qd0)));
      StreamOracle oracle{limits, dt, Vector7::Zero(), Vector7::Constant(qd0), Vector7::Zero()};
      oracle.event(limits);
      const Vector7 command = Vector7::Constant(std::copysign(share * V, qd0));
      Vector7 out;
      int said_jerk_while_over = 0, said_over_speed = 0, over_ticks = 0;
      for (int k = 0; k < static_cast<int>(5.0 / dt); ++k) {
        const bool over = std::abs(oracle.v[0]) > V;
        const auto result = limiter->limit(command, out);
        if (over) {
          ++over_ticks;
          said_over_speed += has(result.limited_by, RateLimit::over_speed);
          said_jerk_while_over += has(result.limited_by, RateLimit::jerk);
        }
        oracle.step(command, out);
      }
      CAPTURE(qd0, share, oracle.worst_acceleration, oracle.worst_jerk, oracle.worst_velocity,
              oracle.worst_reversal, oracle.late_recoveries, out[0]);
      CHECK(oracle.worst_acceleration <= 1 + kTolerance);
      CHECK(oracle.worst_jerk <= 1 + kTolerance);
      CHECK(oracle.worst_velocity <= 1 + kTolerance);  // never faster than at the start, then within V
      CHECK(oracle.worst_reversal <= kReversalTolerance);
      CHECK(oracle.late_recoveries == 0);              // back inside V in the time A and J need
      CHECK(said_over_speed == over_ticks);
      CHECK(said_jerk_while_over == 0);
      CHECK(out == command);                           // and then it follows the command again
    }
  }
}

TEST_CASE("Rate limiter: limits changed on a live limiter (entering a reduced-speed mode)",
          "[safety][rate][over-speed][set-limits]") {
  const double dt = 1e-3;
  const auto full = gen3_like(1.0, 8.6, 200.0);
  auto limiter = Limiter::create(full, dt);
  REQUIRE(limiter);
  REQUIRE(limiter->reset(Vector7::Zero()));
  Vector7 out;
  const Vector7 command = Vector7::Constant(0.5);
  for (int k = 0; k < 1000; ++k) (void)limiter->limit(command, out);
  REQUIRE(out == command);

  SECTION("lowering the cap from 1.0 to 0.25 rad/s while +0.5 is commanded") {
    const auto reduced = gen3_like(0.25, 8.6, 200.0);
    REQUIRE(limiter->set_limits(reduced));
    CHECK(limiter->limits().velocity_max == reduced.velocity_max);
    StreamOracle oracle{full, dt, limiter->position(), limiter->velocity(), limiter->acceleration()};
    oracle.event(reduced);
    int over_ticks = 0, said_over_speed = 0, said_jerk = 0;
    for (int k = 0; k < 2000; ++k) {
      const bool over = oracle.v[0] > 0.25;
      const auto result = limiter->limit(command, out);
      if (over) {
        ++over_ticks;
        said_over_speed += has(result.limited_by, RateLimit::over_speed);
        said_jerk += has(result.limited_by, RateLimit::jerk);
      }
      oracle.step(command, out);
    }
    CAPTURE(oracle.worst_acceleration, oracle.worst_jerk, oracle.worst_velocity, oracle.worst_reversal);
    CHECK(oracle.worst_acceleration <= 1 + kTolerance);
    CHECK(oracle.worst_jerk <= 1 + kTolerance);
    CHECK(oracle.worst_velocity <= 1 + kTolerance);
    CHECK(oracle.worst_reversal <= kReversalTolerance);
    CHECK(oracle.late_recoveries == 0);
    CHECK(over_ticks > 10);
    CHECK(said_over_speed == over_ticks);
    CHECK(said_jerk == 0);
    CHECK(out.isApproxToConstant(0.25, 1e-12));
    // Raising the cap again: the command passes once more.
    REQUIRE(limiter->set_limits(full));
    for (int k = 0; k < 1000; ++k) (void)limiter->limit(command, out);
    CHECK(out == command);
  }

  SECTION("lowering the cap while accelerating hard: the unavoidable overshoot only") {
    const Vector7 fast = Vector7::Constant(0.95);
    while (limiter->acceleration()[0] < 8.6 - 1e-9) (void)limiter->limit(fast, out);
    const auto reduced = gen3_like(0.25, 8.6, 200.0);
    StreamOracle oracle{full, dt, limiter->position(), limiter->velocity(), limiter->acceleration()};
    REQUIRE(limiter->set_limits(reduced));
    oracle.event(reduced);
    for (int k = 0; k < 2000; ++k) {
      (void)limiter->limit(fast, out);
      oracle.step(fast, out);
    }
    CAPTURE(oracle.worst_acceleration, oracle.worst_jerk, oracle.worst_velocity, oracle.worst_reversal);
    CHECK(oracle.worst_acceleration <= 1 + kTolerance);
    CHECK(oracle.worst_jerk <= 1 + kTolerance);
    CHECK(oracle.worst_velocity <= 1 + kTolerance);
    CHECK(oracle.worst_reversal <= kReversalTolerance);
    CHECK(oracle.late_recoveries == 0);
    CHECK(out.isApproxToConstant(0.25, 1e-12));
  }

  SECTION("lowering the acceleration and jerk limits while braking hard") {
    const Vector7 back = Vector7::Constant(-0.9);
    for (int k = 0; k < 60; ++k) (void)limiter->limit(back, out);
    REQUIRE(limiter->acceleration()[0] < -8.0);
    const auto gentle = gen3_like(1.0, 2.0, 50.0);
    StreamOracle oracle{full, dt, limiter->position(), limiter->velocity(), limiter->acceleration()};
    REQUIRE(limiter->set_limits(gentle));
    oracle.event(gentle);
    int said_over_acceleration = 0;
    for (int k = 0; k < 3000; ++k) {
      const bool over = std::abs(oracle.a[0]) > 2.0 + 1e-9;
      const auto result = limiter->limit(back, out);
      said_over_acceleration += over && has(result.limited_by, RateLimit::over_acceleration);
      oracle.step(back, out);
    }
    CAPTURE(oracle.worst_acceleration, oracle.worst_jerk, oracle.worst_velocity);
    CHECK(oracle.worst_acceleration <= 1 + kTolerance);
    CHECK(oracle.worst_jerk <= 1 + kTolerance);
    CHECK(oracle.worst_velocity <= 1 + kTolerance);
    CHECK(said_over_acceleration > 0);
    CHECK(out == back);
  }

  SECTION("bad limits are typed errors and change nothing") {
    auto bad = full;
    bad.velocity_max[4] = std::nan("");
    const auto refused = limiter->set_limits(bad);
    REQUIRE_FALSE(refused);
    CHECK(refused.error().what() == "velocity_max[4]: out of range");
    bad = full;
    bad.jerk_max[1] = -1.0;
    CHECK(limiter->set_limits(bad).error().what() == "jerk_max[1]: out of range");
    bad = full;
    bad.acceleration_max[0] = 0.0;
    CHECK(limiter->set_limits(bad).error().what() == "acceleration_max[0]: out of range");
    CHECK(limiter->limits().velocity_max == full.velocity_max);
  }
}

TEST_CASE("Rate limiter: below q_min and moving up, a joint still brakes for q_max", "[safety][rate][position]") {
  const double dt = 1e-3;
  auto limits = gen3_like();
  limits.position_min.setConstant(-0.01);  // a range much shorter than the stop distance
  limits.position_max.setConstant(0.01);
  auto limiter = Limiter::create(limits, dt);
  REQUIRE(limiter);
  const Vector7 q0 = Vector7::Constant(-0.4), v0 = limits.velocity_max;  // below q_min, moving up at full speed
  REQUIRE(limiter->reset(q0, v0));
  StreamOracle oracle{limits, dt, q0, v0, Vector7::Zero()};
  oracle.event(limits);
  REQUIRE(oracle.position_max_allowed[0] == limits.position_max[0]);  // it can stop in time: it must
  Vector7 out;
  for (int k = 0; k < 3000; ++k) {
    (void)limiter->limit(limits.velocity_max, out);
    oracle.step(limits.velocity_max, out);
  }
  CAPTURE(oracle.q[0], oracle.worst_overshoot);
  CHECK(oracle.worst_overshoot <= 0.0);
  CHECK(oracle.worst_jerk <= 1 + kTolerance);
  CHECK(out.isZero());  // at rest inside the range
  CHECK((oracle.q.array() >= limits.position_min.array()).all());
}

TEST_CASE("Rate limiter: streams from random states, limits changed mid-stream (finite-difference oracle)",
          "[safety][rate][random-state]") {
  const auto seed = duet::test::seed() + 7;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  StreamOracle worst{};
  int over_speed_seen = 0, changes = 0, position_limited = 0;
  for (int run = 0; run < 200; ++run) {
    auto limits = random_limits(rng);
    const double dt = run % 4 == 0 ? 1.0 / 90.0 : 1e-3;
    auto limiter = Limiter::create(limits, dt);
    REQUIRE(limiter);
    // A random state: near or past a position limit, up to twice the
    // speed limit either way, and a non-zero acceleration.
    Vector7 q0, v0, a0;
    for (int i = 0; i < 7; ++i) {
      const double lo = std::max(limits.position_min[i], -3.0), hi = std::min(limits.position_max[i], 3.0);
      const double r = u(rng);
      q0[i] = r < 0.3 ? hi - 0.2 * u(rng) * u(rng) : r < 0.6 ? lo + 0.2 * u(rng) * u(rng)
            : r < 0.7 ? (u(rng) < 0.5 ? hi + 0.05 * u(rng) : lo - 0.05 * u(rng)) : lo + (hi - lo) * u(rng);
      v0[i] = 2.0 * limits.velocity_max[i] * (2.0 * u(rng) - 1.0);
      a0[i] = u(rng) < 0.2 ? 0.0 : limits.acceleration_max[i] * (2.0 * u(rng) - 1.0);
    }
    REQUIRE(limiter->reset(q0, v0, a0));
    StreamOracle oracle{limits, dt, q0, v0, a0};
    oracle.event(limits);
    Vector7 command = Vector7::Zero(), out;
    const int ticks = static_cast<int>(6.5 / dt), stop_from = ticks - static_cast<int>(3.5 / dt);
    for (int k = 0; k < ticks; ++k) {
      if (k < stop_from && u(rng) < 3 * dt) {  // the limits change: reduced-speed mode on or off, other dynamics
        auto changed = limits;
        for (int i = 0; i < 7; ++i) {
          changed.velocity_max[i] = limits.velocity_max[i] * (0.15 + 1.35 * u(rng));
          if (u(rng) < 0.3) changed.acceleration_max[i] = limits.acceleration_max[i] * (0.7 + 0.8 * u(rng));
          if (u(rng) < 0.3) changed.jerk_max[i] = limits.jerk_max[i] * (0.5 + u(rng));
        }
        REQUIRE(limiter->set_limits(changed));
        oracle.event(changed);
        ++changes;
      }
      if (u(rng) < 5 * dt) {
        for (int i = 0; i < 7; ++i) {
          const double r = u(rng), V = oracle.limits.velocity_max[i];
          command[i] = r < 0.3 ? 2.0 * (u(rng) - 0.5) * 2.0 * V
                     : r < 0.6 ? std::copysign(2.0 * V, u(rng) - 0.5) : r < 0.8 ? command[i] : 0.0;
        }
      }
      if (k >= stop_from) command.setZero();  // and finally a stop
      const auto result = limiter->limit(command, out);
      if (has(result.limited_by, RateLimit::over_speed)) ++over_speed_seen;
      if (has(result.limited_by, RateLimit::position)) ++position_limited;
      REQUIRE(out.allFinite());
      oracle.step(command, out);
    }
    CAPTURE(seed, run, dt, oracle.q.transpose(), out.transpose());
    CHECK(out.isZero());  // the stop at the end came to rest
    CHECK((oracle.q - limiter->position()).norm() < 1e-9);
    worst.worst_jerk = std::max(worst.worst_jerk, oracle.worst_jerk);
    worst.worst_acceleration = std::max(worst.worst_acceleration, oracle.worst_acceleration);
    worst.worst_velocity = std::max(worst.worst_velocity, oracle.worst_velocity);
    worst.worst_overshoot = std::max(worst.worst_overshoot, oracle.worst_overshoot);
    worst.worst_reversal = std::max(worst.worst_reversal, oracle.worst_reversal);
    worst.late_recoveries += oracle.late_recoveries;
  }
  INFO("seed " << seed << ": worst shares j " << worst.worst_jerk << ", a " << worst.worst_acceleration << ", v "
               << worst.worst_velocity << "; overshoot " << worst.worst_overshoot << " rad, reversal "
               << worst.worst_reversal << " /s, late recoveries " << worst.late_recoveries << "; " << changes
               << " limit changes");
  CHECK(worst.worst_jerk <= 1 + kTolerance);
  CHECK(worst.worst_acceleration <= 1 + kTolerance);
  CHECK(worst.worst_velocity <= 1 + kTolerance);
  CHECK(worst.worst_overshoot <= 0.0);
  CHECK(worst.worst_reversal <= kReversalTolerance);
  CHECK(worst.late_recoveries == 0);
  // The streams did exercise the new states.
  CHECK(over_speed_seen > 1000);
  CHECK(changes > 500);
  CHECK(position_limited > 1000);
}

TEST_CASE("Rate limiter: limits beyond a physical joint's are typed errors, never NaN output",
          "[safety][rate][review]") {
  // A subnormal jerk limit once passed the check and made J·dt² underflow
  // to 0, so brake() returned 0/0; a huge acceleration limit froze the joint
  // behind an A·dt² braking margin wider than its range.
  using Limiter = duet::RateLimiter<1>;
  duet::RateLimits<1> limits;
  limits.position_min.setConstant(-1.0);
  limits.position_max.setConstant(1.0);
  limits.velocity_max.setConstant(1.3963);
  limits.acceleration_max.setConstant(8.6);
  limits.jerk_max.setConstant(200.0);
  REQUIRE(Limiter::create(limits, 1e-3));
  const auto refused = [&](duet::RateLimits<1> bad, double period, const char* field) {
    auto limiter = Limiter::create(bad, period);
    REQUIRE(!limiter);
    CHECK(std::string(limiter.error().argument) == field);
  };
  auto bad = limits;
  bad.jerk_max.setConstant(1e-320);
  refused(bad, 1e-3, "jerk_max");
  bad = limits;
  bad.acceleration_max.setConstant(1e8);
  refused(bad, 1e-3, "acceleration_max");
  bad = limits;
  bad.velocity_max.setConstant(5e-324);
  refused(bad, 1e-3, "velocity_max");
  refused(limits, 0.0, "period_s");
  refused(limits, 2.0, "period_s");
  refused(limits, 1e-12, "period_s");
  // At the edges of the accepted ranges the output stays finite.
  for (double J : {Limiter::min_limit, Limiter::max_jerk})
    for (double A : {Limiter::min_limit, Limiter::max_acceleration})
      for (double period : {Limiter::min_period_s, Limiter::max_period_s}) {
        auto edge = limits;
        edge.jerk_max.setConstant(J);
        edge.acceleration_max.setConstant(A);
        auto limiter = Limiter::create(edge, period);
        REQUIRE(limiter);
        Eigen::Matrix<double, 1, 1> out, command;
        command.setConstant(0.5);
        for (int k = 0; k < 50; ++k) {
          (void)limiter->limit(command, out);
          CAPTURE(J, A, period, k);
          REQUIRE(std::isfinite(out[0]));
        }
        (void)limiter->brake(out);
        REQUIRE(std::isfinite(out[0]));
      }
}

TEST_CASE("Tool speed cap: the commanded twist never exceeds the cap, not even by an ulp", "[safety][rate][review]") {
  std::mt19937_64 rng(duet::test::seed());
  std::normal_distribution<double> n(0.0, 1.0);
  const auto cap = duet::ToolSpeedCap::create(0.25, 1.0);
  REQUIRE(cap);
  int capped = 0;
  for (int trial = 0; trial < 200000; ++trial) {
    Eigen::Matrix<double, 6, 7> J;
    Eigen::Matrix<double, 7, 1> qd;
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < 7; ++c) J(r, c) = n(rng);
    for (int c = 0; c < 7; ++c) qd[c] = 3.0 * n(rng);
    capped += cap->apply(J, qd) < 1.0;
    const Eigen::Matrix<double, 6, 1> twist = J * qd;
    CAPTURE(trial);
    REQUIRE(twist.head<3>().norm() <= 0.25);
    REQUIRE(twist.tail<3>().norm() <= 1.0);
  }
  CHECK(capped > 100000);
}
