// The output monitor, the last check of the final command, against the
// physics of each rule and oracles of the tests' own: a smooth trajectory
// well inside every limit passes for seconds; each violation is caught with
// its kind, arm and joint or pair, on the tick it happens, and leaves the
// monitor's state as it was; the position reserve is exactly the fastest
// stop the acceleration limit allows (a stop that just fits passes, tick by
// tick, and ends on the limit); distances come from the closed forms and
// converged searches of tests/support, tool speeds from finite differences
// of the tool pose.

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/control/output_monitor.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/safety/rate_limiter.hpp>

#include "support/closed_form_distance.hpp"
#include "support/dual_arm_robot.hpp"
#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {
using Vector7 = Eigen::Matrix<double, 7, 1>;
using Monitor = duet::OutputMonitor<7>;
using duet::MonitorViolation;

constexpr double kDt = 0.001;  // the default period [s]
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

struct Robot : duet::test::DualArmRobot {
  duet::RateLimits<7> left_limits = *duet::make_rate_limits(arms.left, duet::RateLimiterConfig{});
  duet::RateLimits<7> right_limits = *duet::make_rate_limits(arms.right, duet::RateLimiterConfig{});

  [[nodiscard]] const duet::RateLimits<7>& limits(int arm) const { return arm == 0 ? left_limits : right_limits; }
  [[nodiscard]] const duet::Chain<7>& chain(int arm) const { return arm == 0 ? arms.left : arms.right; }
  [[nodiscard]] const Eigen::Isometry3d& root_T_base(int arm) const {
    return arm == 0 ? arms.root_T_left_base : arms.root_T_right_base;
  }
  [[nodiscard]] Monitor monitor(const duet::OutputMonitorConfig& config, const duet::RateLimits<7>& left,
                                const duet::RateLimits<7>& right) const {
    auto made = Monitor::create(arms, model, left, right, config);
    REQUIRE(made);
    return *made;
  }
  [[nodiscard]] Monitor monitor(const duet::OutputMonitorConfig& config = {}) const {
    return monitor(config, left_limits, right_limits);
  }
};

Robot& robot() {
  static Robot r;
  return r;
}

/// Both arms reaching forward, tools in front of the torso, well apart.
Vector7 forward(int arm) {
  Vector7 q;
  q << (arm == 0 ? 0.6 : -0.6), 0.8, 0.0, 1.6, 0.0, 0.6, 0.0;
  return q;
}

Monitor at_rest(const Monitor& fresh) {
  Monitor m = fresh;
  m.reset(0, forward(0), Vector7::Zero(), Vector7::Zero());
  m.reset(1, forward(1), Vector7::Zero(), Vector7::Zero());
  return m;
}

// ---------------------------------------------------------------------------
// Oracles.

/// The surface distance of two placed shapes from the tests' closed forms
/// and converged searches (not duet's shape_distance): spheres and capsules
/// as segments grown by their radius, boxes solid.
double oracle_shape_distance(const duet::CollisionShape& a, const Eigen::Isometry3d& Ta,
                             const duet::CollisionShape& b, const Eigen::Isometry3d& Tb) {
  using duet::ShapeType;
  if (a.type != ShapeType::box && b.type == ShapeType::box) return oracle_shape_distance(b, Tb, a, Ta);
  const auto end = [](const duet::CollisionShape& s, const Eigen::Isometry3d& T, double sign) {
    const double half = s.type == ShapeType::capsule ? s.length / 2 : 0.0;
    return Eigen::Vector3d(T * Eigen::Vector3d(0, 0, sign * half));
  };
  if (a.type == ShapeType::box) {
    if (b.type == ShapeType::box) return duet::test::box_box_distance(Ta, a.box_size / 2, Tb, b.box_size / 2);
    return duet::test::segment_box_distance(end(b, Tb, -1), end(b, Tb, 1), Ta, a.box_size / 2) - b.radius;
  }
  return duet::test::segment_segment_distance(end(a, Ta, -1), end(a, Ta, 1), end(b, Tb, -1), end(b, Tb, 1)) -
         a.radius - b.radius;
}

/// Every pair's oracle distance [m] at (ql, qr), in model.pairs() order.
std::vector<double> oracle_distances(const Vector7& ql, const Vector7& qr) {
  const Robot& r = robot();
  std::array<duet::KinematicsData<7>, 2> kin{duet::KinematicsData<7>(r.arms.left),
                                             duet::KinematicsData<7>(r.arms.right)};
  for (int arm = 0; arm < 2; ++arm) {
    duet::forward_kinematics(r.chain(arm), kin[static_cast<std::size_t>(arm)], arm == 0 ? ql : qr);
    duet::update_link_frames(r.chain(arm), kin[static_cast<std::size_t>(arm)]);
  }
  const auto placed = [&](const duet::CollisionGeometry& g) -> Eigen::Isometry3d {
    if (g.carrier == duet::Carrier::root) return g.link_T_shape;
    const int arm = g.carrier == duet::Carrier::left ? 0 : 1;
    return r.root_T_base(arm) * kin[static_cast<std::size_t>(arm)].base_T_link[static_cast<std::size_t>(g.body)] *
           g.link_T_shape;
  };
  std::vector<double> out;
  for (const duet::CollisionPair& pair : r.model.pairs()) {
    const auto& a = r.model.geometries()[static_cast<std::size_t>(pair.a)];
    const auto& b = r.model.geometries()[static_cast<std::size_t>(pair.b)];
    out.push_back(oracle_shape_distance(a.shape, placed(a), b.shape, placed(b)));
  }
  return out;
}

struct Nearest {
  double distance = kInf;
  int pair = -1;
};
Nearest oracle_nearest(const Vector7& ql, const Vector7& qr) {
  const std::vector<double> d = oracle_distances(ql, qr);
  Nearest out;
  for (std::size_t p = 0; p < d.size(); ++p)
    if (d[p] < out.distance) out = {d[p], static_cast<int>(p)};
  return out;
}

/// The tool's linear [m/s] and angular [rad/s] speed at q under qd, by
/// central differences of the tool pose along qd.
std::pair<double, double> oracle_tool_speed(int arm, const Vector7& q, const Vector7& qd) {
  const double h = 1e-6;
  duet::KinematicsData<7> plus(robot().chain(arm)), minus(robot().chain(arm));
  duet::forward_kinematics(robot().chain(arm), plus, Vector7(q + h * qd));
  duet::forward_kinematics(robot().chain(arm), minus, Vector7(q - h * qd));
  const double linear = (plus.base_T_tool.translation() - minus.base_T_tool.translation()).norm() / (2 * h);
  const Eigen::AngleAxisd turn(Eigen::Matrix3d(plus.base_T_tool.linear() * minus.base_T_tool.linear().transpose()));
  return {linear, std::abs(turn.angle()) / (2 * h)};
}

/// Fastest stop after this tick under the monitor's motion model (q += dt·qd
/// per tick): from speed v, each tick may lower the speed by at most A·dt,
/// so the speeds are v − k·A·dt for k = 1 … K, K = ⌊v / (A·dt)⌋, and the
/// distance still covered is dt·Σ (v − k·A·dt) = dt·(K·v − A·dt·K(K+1)/2).
double fastest_stop(double v, double A, double dt) {
  const double K = std::floor(v / (A * dt));
  return dt * (K * v - A * dt * K * (K + 1) / 2);
}

// ---------------------------------------------------------------------------
// State comparisons.

bool same_report(const duet::MonitorReport& a, const duet::MonitorReport& b) {
  const auto same = [](double x, double y) { return x == y || (std::isnan(x) && std::isnan(y)); };
  return a.violation == b.violation && a.arm == b.arm && a.index == b.index && same(a.value, b.value) &&
         same(a.limit, b.limit);
}

/// The two monitors hold the same state: equal positions, and every probe
/// command gets the same report and leaves the same positions on copies.
void require_same_state(const Monitor& a, const Monitor& b, const std::vector<std::pair<Vector7, Vector7>>& probes) {
  for (int arm = 0; arm < 2; ++arm) REQUIRE(a.position(arm) == b.position(arm));
  for (const auto& [ql, qr] : probes) {
    Monitor ca = a, cb = b;
    const duet::MonitorReport ra = ca.check(ql, qr), rb = cb.check(ql, qr);
    REQUIRE(same_report(ra, rb));
    for (int arm = 0; arm < 2; ++arm) REQUIRE(ca.position(arm) == cb.position(arm));
  }
}

/// Checks (ql, qr): expects `kind` on `arm` at `index`, then that the
/// violation changed nothing (against an untouched copy, with `probes`).
duet::MonitorReport expect_violation(Monitor& m, const Vector7& ql, const Vector7& qr, MonitorViolation kind, int arm,
                                     int index, std::vector<std::pair<Vector7, Vector7>> probes = {}) {
  const Monitor before = m;
  const duet::MonitorReport report = m.check(ql, qr);
  CAPTURE(duet::to_string(report.violation), report.arm, report.index, report.value, report.limit);
  CHECK_FALSE(report.ok());
  CHECK(report.violation == kind);
  CHECK(report.arm == arm);
  CHECK(report.index == index);
  probes.emplace_back(Vector7::Zero(), Vector7::Zero());
  require_same_state(m, before, probes);
  return report;
}

// ---------------------------------------------------------------------------
// A smooth command stream: q(t) = centre + amplitude·sin(ω t + φ) per joint,
// commanded as the velocity that reaches the next sample in one tick.

struct Sinusoid {
  std::array<Vector7, 2> centre, amplitude, omega, phase;

  [[nodiscard]] Vector7 q(int arm, double t) const {
    const auto a = static_cast<std::size_t>(arm);
    Vector7 out;
    for (int i = 0; i < 7; ++i) out[i] = centre[a][i] + amplitude[a][i] * std::sin(omega[a][i] * t + phase[a][i]);
    return out;
  }
  [[nodiscard]] Vector7 command(int arm, int tick) const {
    return (q(arm, (tick + 1) * kDt) - q(arm, tick * kDt)) / kDt;
  }
  /// The state before tick 0: position q(0), the command of tick −1 and the
  /// acceleration that led to it.
  void reset(Monitor& m) const {
    for (int arm = 0; arm < 2; ++arm)
      m.reset(arm, q(arm, 0.0), command(arm, -1), (command(arm, -1) - command(arm, -2)) / kDt);
  }
};

Sinusoid random_sinusoid(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> amplitude(0.01, 0.03), frequency(0.2, 0.5), phase(0.0, 2 * M_PI);
  Sinusoid s;
  for (std::size_t a = 0; a < 2; ++a) {
    s.centre[a] = forward(static_cast<int>(a));
    for (int i = 0; i < 7; ++i) {
      s.amplitude[a][i] = amplitude(rng);
      s.omega[a][i] = 2 * M_PI * frequency(rng);
      s.phase[a][i] = phase(rng);
    }
  }
  return s;
}

}  // namespace

TEST_CASE("Output monitor: a smooth command inside every limit passes for seconds", "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  duet::OutputMonitorConfig config;
  config.tool_speed_cap = true;
  const Monitor fresh = robot().monitor(config);
  constexpr int ticks = 5000;  // 5 s at 1 kHz
  for (int trial = 0; trial < 3; ++trial) {
    const Sinusoid s = random_sinusoid(rng);
    Monitor m = fresh;
    s.reset(m);
    int failures = 0;
    for (int k = 0; k < ticks; ++k) {
      if (k % 250 == 0) {  // the premise, from the oracles: arms apart, tools slow
        const Nearest nearest = oracle_nearest(s.q(0, k * kDt), s.q(1, k * kDt));
        REQUIRE(nearest.distance > config.minimum_distance + 0.05);
        for (int arm = 0; arm < 2; ++arm) {
          const auto [linear, angular] = oracle_tool_speed(arm, s.q(arm, k * kDt), s.command(arm, k));
          REQUIRE(linear < 0.8 * config.max_linear_speed);
          REQUIRE(angular < 0.8 * config.max_angular_speed);
        }
      }
      const duet::MonitorReport report = m.check(s.command(0, k), s.command(1, k));
      if (!report.ok() && failures++ < 3) {
        CAPTURE(trial, k, duet::to_string(report.violation), report.arm, report.index, report.value, report.limit);
        FAIL_CHECK("a valid command was refused");
      }
    }
    CHECK(failures == 0);
    // Its own integration followed the trajectory.
    for (int arm = 0; arm < 2; ++arm)
      CHECK((m.position(arm) - s.q(arm, ticks * kDt)).cwiseAbs().maxCoeff() < 1e-9);
  }
}

TEST_CASE("Output monitor: velocity, acceleration and jerk just above their limits are caught", "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  const Robot& r = robot();
  const Monitor fresh = robot().monitor();
  const double rel = duet::OutputMonitorConfig{}.relative_tolerance;
  std::uniform_int_distribution<int> arm_of(0, 1), joint_of(0, 6);
  std::uniform_real_distribution<double> speed(0.2, 0.5);
  for (int trial = 0; trial < 20; ++trial) {
    const int arm = arm_of(rng), j = joint_of(rng);
    const double sign = trial % 2 ? 1.0 : -1.0;
    CAPTURE(trial, arm, j, sign);
    const double v_max = r.limits(arm).velocity_max[j];
    const double A = r.limits(arm).acceleration_max[j];
    const double J = r.limits(arm).jerk_max[j];
    const auto pair_of = [&](const Vector7& qd) {
      return arm == 0 ? std::pair{qd, Vector7(Vector7::Zero())} : std::pair{Vector7(Vector7::Zero()), qd};
    };
    const auto moving = [&](const Vector7& qd, const Vector7& qdd) {
      Monitor m = at_rest(fresh);
      m.reset(arm, forward(arm), qd, qdd);
      return m;
    };

    {  // velocity
      // Already at the limit: holding it passes, and so does round-off
      // within the tolerance; above it is refused.
      Vector7 qd = Vector7::Zero();
      qd[j] = sign * v_max;
      Monitor m = moving(qd, Vector7::Zero());
      const auto hold = pair_of(qd);
      for (const double scale : {1.0, 1.0 + 0.5 * rel}) {
        Vector7 c = qd;
        c[j] *= scale;
        Monitor copy = m;
        CHECK(copy.check(pair_of(c).first, pair_of(c).second).ok());
      }
      for (const double scale : {1.0 + 2 * rel, 1.0 + 1e-4}) {
        Vector7 c = qd;
        c[j] *= scale;
        const auto report = expect_violation(m, pair_of(c).first, pair_of(c).second, MonitorViolation::velocity, arm,
                                             j, {hold});
        CHECK(report.value == Approx(v_max * scale).epsilon(1e-12));
        CHECK(report.limit == v_max);
      }
    }
    {  // acceleration
      const double v0 = sign * speed(rng);
      Vector7 qd = Vector7::Zero(), qdd = Vector7::Zero();
      qd[j] = v0;
      qdd[j] = A;  // accelerating at the limit: keeping it up passes (jerk 0)
      Monitor m = moving(qd, qdd);
      Vector7 c = qd;
      c[j] = v0 + A * kDt;
      {
        Monitor copy = m;
        CHECK(copy.check(pair_of(c).first, pair_of(c).second).ok());
      }
      c[j] = v0 + A * kDt * (1 + 1e-3);  // 0.1 % more: jerk 8.6 rad/s³, below its limit
      auto report = expect_violation(m, pair_of(c).first, pair_of(c).second, MonitorViolation::acceleration, arm, j,
                                     {pair_of(qd)});
      CHECK(report.value == Approx(A * (1 + 1e-3)).epsilon(1e-6));
      CHECK(report.limit == A);
      // A step from rest-acceleration to twice the limit.
      Monitor steady = moving(qd, Vector7::Zero());
      c[j] = v0 - 2 * A * kDt;
      report = expect_violation(steady, pair_of(c).first, pair_of(c).second, MonitorViolation::acceleration, arm, j,
                                {pair_of(qd)});
      CHECK(report.value == Approx(2 * A).epsilon(1e-6));
    }
    {  // jerk
      const double v0 = sign * speed(rng);
      Vector7 qd = Vector7::Zero();
      qd[j] = v0;
      Monitor m = moving(qd, Vector7::Zero());
      Vector7 c = qd;
      c[j] = v0 + sign * J * kDt * kDt * (1 - 1e-3);
      {
        Monitor copy = m;
        CHECK(copy.check(pair_of(c).first, pair_of(c).second).ok());
      }
      c[j] = v0 + sign * J * kDt * kDt * (1 + 1e-3);
      auto report =
          expect_violation(m, pair_of(c).first, pair_of(c).second, MonitorViolation::jerk, arm, j, {pair_of(qd)});
      CHECK(report.value == Approx(J * (1 + 1e-3)).epsilon(1e-6));
      CHECK(report.limit == J);
      // A jerk step while accelerating: from a = 4 to a = 4 + 1.2·J·dt.
      Vector7 qdd = Vector7::Zero();
      qdd[j] = 4.0;
      Monitor accelerating = moving(qd, qdd);
      c[j] = v0 + kDt * (4.0 + 1.2 * J * kDt);
      report = expect_violation(accelerating, pair_of(c).first, pair_of(c).second, MonitorViolation::jerk, arm, j,
                                {pair_of(qd)});
      CHECK(report.value == Approx(1.2 * J).epsilon(1e-6));
    }
  }
}

TEST_CASE("Output monitor: the position reserve is the fastest stop the acceleration limit allows",
          "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  const Robot& r = robot();
  const duet::OutputMonitorConfig config;
  const Monitor fresh = r.monitor(config);
  // Jerk unbounded, so that the fastest stop can be driven tick by tick.
  duet::RateLimits<7> left = r.left_limits, right = r.right_limits;
  left.jerk_max.setConstant(1e12);
  right.jerk_max.setConstant(1e12);
  const Monitor jerk_free = r.monitor(config, left, right);
  std::uniform_int_distribution<int> arm_of(0, 1), revolute_of(0, 2);
  std::uniform_real_distribution<double> speed(0.3, 1.2);
  int tested = 0;
  for (int attempt = 0; attempt < 200 && tested < 8; ++attempt) {
    const int arm = arm_of(rng), j = 1 + 2 * revolute_of(rng);  // joints 2, 4, 6 have limits
    const double sign = attempt % 2 ? 1.0 : -1.0;
    const double v = speed(rng);
    const double A = r.limits(arm).acceleration_max[j];
    const double limit = sign > 0 ? r.limits(arm).position_max[j] : r.limits(arm).position_min[j];
    // The joint at its limit must be free of collisions (the distance check
    // would speak first otherwise), a premise checked with the oracle.
    Vector7 at_limit = forward(arm);
    at_limit[j] = limit + sign * 0.01;
    const Vector7 other = forward(1 - arm);
    const Nearest nearest = arm == 0 ? oracle_nearest(at_limit, other) : oracle_nearest(other, at_limit);
    if (nearest.distance < config.minimum_distance + 0.01) continue;
    ++tested;
    CAPTURE(arm, j, sign, v);
    const double stop = fastest_stop(v, A, kDt);
    Vector7 qd = Vector7::Zero();
    qd[j] = sign * v;
    const auto command = [&](const Vector7& c) {
      return arm == 0 ? std::pair{c, Vector7(Vector7::Zero())} : std::pair{Vector7(Vector7::Zero()), c};
    };
    const auto start = [&](const Monitor& base, double q_j, const Vector7& velocity) {
      Monitor m = at_rest(base);
      Vector7 q = forward(arm);
      q[j] = q_j;
      m.reset(arm, q, velocity, Vector7::Zero());
      return m;
    };

    // Where the stop just fits (it ends on the limit), and 10 µrad beyond.
    const double q_fit = limit - sign * (kDt * v + stop);
    {
      Monitor m = start(fresh, q_fit + sign * 1e-5, qd);
      const auto report = expect_violation(m, command(qd).first, command(qd).second,
                                           MonitorViolation::position_reserve, arm, j);
      CHECK(report.limit == limit);
      CHECK(report.value == Approx(limit + sign * 1e-5).margin(2e-7));
    }
    {
      Monitor m = start(fresh, q_fit - sign * 1e-5, qd);
      CHECK(m.check(command(qd).first, command(qd).second).ok());
    }
    // The stop that just fits, driven through the monitor: every tick passes
    // and the joint comes to rest on the limit. The continuous bound v²/(2A)
    // would have refused its first tick: it is not a lower bound in discrete
    // time (dt·(K + f²)·A·dt/2 more, about v·dt/2).
    CHECK(sign * (q_fit + kDt * v * sign + sign * v * v / (2 * A) - limit) > 1e-4);
    Monitor m = start(jerk_free, q_fit, qd);
    int refused = 0;
    for (double speed_k = v; speed_k > 0.0; speed_k -= A * kDt) {
      Vector7 c = Vector7::Zero();
      c[j] = sign * speed_k;
      const auto report = m.check(command(c).first, command(c).second);
      if (!report.ok() && refused++ == 0) {
        CAPTURE(speed_k, duet::to_string(report.violation), report.value, report.limit);
        FAIL_CHECK("the fastest stop was refused");
      }
    }
    CHECK(refused == 0);
    CHECK(m.check(Vector7::Zero(), Vector7::Zero()).ok());
    CHECK(m.position(arm)[j] == Approx(limit).margin(1e-9));
  }
  CHECK(tested == 8);
}

TEST_CASE("Output monitor: outside a limit a joint may only move back in, continuous joints have none",
          "[control][monitor]") {
  const Robot& r = robot();
  const duet::OutputMonitorConfig config;
  const Monitor fresh = r.monitor(config);
  int tested = 0;
  for (int arm = 0; arm < 2; ++arm)
    for (const int j : {1, 3, 5})
      for (const double sign : {-1.0, 1.0}) {
        const double limit = sign > 0 ? r.limits(arm).position_max[j] : r.limits(arm).position_min[j];
        Vector7 q = forward(arm);
        q[j] = limit + sign * 0.01;  // 10 mrad outside
        const Vector7 other = forward(1 - arm);
        if ((arm == 0 ? oracle_nearest(q, other) : oracle_nearest(other, q)).distance < config.minimum_distance + 0.01)
          continue;
        ++tested;
        CAPTURE(arm, j, sign);
        Monitor m = at_rest(fresh);
        m.reset(arm, q, Vector7::Zero(), Vector7::Zero());
        const auto command = [&](double qd_j) {
          Vector7 c = Vector7::Zero();
          c[j] = qd_j;
          return arm == 0 ? std::pair{c, Vector7(Vector7::Zero())} : std::pair{Vector7(Vector7::Zero()), c};
        };
        for (const double inward : {0.0, -sign * 1e-6}) {
          Monitor copy = m;
          CHECK(copy.check(command(inward).first, command(inward).second).ok());
        }
        const auto report = expect_violation(m, command(sign * 1e-6).first, command(sign * 1e-6).second,
                                             MonitorViolation::position_reserve, arm, j);
        CHECK(report.limit == limit);
      }
  CHECK(tested >= 6);
  // Continuous joints (1, 3, 5, 7 of the Gen3) at 16 turns, at full speed:
  // no reserve to keep.
  for (int arm = 0; arm < 2; ++arm) {
    Vector7 q = forward(arm), qd = Vector7::Zero();
    for (const int j : {0, 6}) {
      q[j] += 32 * M_PI;
      qd[j] = r.limits(arm).velocity_max[j];
    }
    Monitor m = at_rest(fresh);
    m.reset(arm, q, qd, Vector7::Zero());
    CHECK(m.check(arm == 0 ? qd : Vector7(Vector7::Zero()), arm == 0 ? Vector7(Vector7::Zero()) : qd).ok());
  }
}

TEST_CASE("Output monitor: the tool speed cap, against finite differences of the tool pose", "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  const Robot& r = robot();
  duet::OutputMonitorConfig config;
  config.tool_speed_cap = true;
  const Monitor capped = r.monitor(config);
  config.tool_speed_cap = false;
  const Monitor uncapped = r.monitor(config);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (int trial = 0; trial < 10; ++trial) {
    const int arm = trial % 2;
    CAPTURE(trial, arm);
    const auto command = [&](const Vector7& c) {
      return arm == 0 ? std::pair{c, Vector7(Vector7::Zero())} : std::pair{Vector7(Vector7::Zero()), c};
    };
    const auto moving = [&](const Monitor& base, const Vector7& qd) {
      Monitor m = at_rest(base);
      m.reset(arm, forward(arm), qd, Vector7::Zero());  // already at that speed: no acceleration
      return m;
    };
    // Linear: a random joint direction scaled to 1 % above and below the
    // cap, drawn again until the angular speed stays below its own cap.
    Vector7 u;
    double linear_per_unit = 0.0;
    do {
      for (int i = 0; i < 7; ++i) u[i] = normal(rng);
      u.normalize();
      const auto [linear, angular] = oracle_tool_speed(arm, forward(arm), u);
      linear_per_unit = linear;
      if (angular * 1.01 * config.max_linear_speed / linear < 0.9 * config.max_angular_speed) break;
    } while (true);
    for (const double scale : {0.99, 1.01}) {
      const Vector7 qd = scale * config.max_linear_speed / linear_per_unit * u;
      REQUIRE(oracle_tool_speed(arm, forward(arm), qd).second < 0.9 * config.max_angular_speed);
      Monitor off = moving(uncapped, qd);
      CHECK(off.check(command(qd).first, command(qd).second).ok());
      Monitor m = moving(capped, qd);
      if (scale < 1) {
        CHECK(m.check(command(qd).first, command(qd).second).ok());
      } else {
        const auto report = expect_violation(m, command(qd).first, command(qd).second, MonitorViolation::tool_speed,
                                             arm, 0, {command(qd)});
        CHECK(report.value == Approx(scale * config.max_linear_speed).epsilon(1e-6));
        CHECK(report.limit == config.max_linear_speed);
      }
    }
    // Angular: the last joint turns the tool about its own axis.
    for (const double w : {0.95, 1.1}) {
      Vector7 qd = Vector7::Zero();
      qd[6] = (trial % 4 < 2 ? 1 : -1) * w;
      REQUIRE(oracle_tool_speed(arm, forward(arm), qd).first < 0.9 * config.max_linear_speed);
      REQUIRE(oracle_tool_speed(arm, forward(arm), qd).second == Approx(w).epsilon(1e-6));
      Monitor m = moving(capped, qd);
      if (w < 1) {
        CHECK(m.check(command(qd).first, command(qd).second).ok());
      } else {
        const auto report = expect_violation(m, command(qd).first, command(qd).second, MonitorViolation::tool_speed,
                                             arm, 1, {command(qd)});
        CHECK(report.value == Approx(w).epsilon(1e-6));
        CHECK(report.limit == config.max_angular_speed);
      }
    }
  }
}

TEST_CASE("Output monitor: a command that brings a pair below ds_min on the next tick is caught",
          "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  const Robot& r = robot();
  const duet::OutputMonitorConfig config;
  const double ds_min = config.minimum_distance;
  const Monitor fresh = r.monitor(config);
  std::uniform_real_distribution<double> offset(-1.5, 1.5);
  std::uniform_int_distribution<int> which(0, 2);  // move the left arm, the right, or both
  const std::array<Vector7, 2> S{forward(0), forward(1)};
  REQUIRE(oracle_nearest(S[0], S[1]).distance > ds_min + 0.05);
  // Crossings wanted: an arm against the root (torso, base) or the other
  // arm's fixed base, one arm's moving links against the other's, an arm
  // against itself.
  std::array<int, 3> wanted{2, 1, 1};
  std::vector<std::string> kinds;
  int attempt = 0;
  for (; attempt < 2000 && wanted != std::array<int, 3>{0, 0, 0}; ++attempt) {
    // A random goal E within the limits (0.3 rad inside them); the straight
    // joint-space path from S to E.
    std::array<Vector7, 2> E = S;
    const int moving = which(rng);
    for (int arm = 0; arm < 2; ++arm) {
      if (moving != 2 && moving != arm) continue;
      for (int i = 0; i < 7; ++i) {
        const double lo = std::max(r.limits(arm).position_min[i] + 0.3, -M_PI);
        const double hi = std::min(r.limits(arm).position_max[i] - 0.3, M_PI);
        E[static_cast<std::size_t>(arm)][i] = std::clamp(S[static_cast<std::size_t>(arm)][i] + offset(rng), lo, hi);
      }
    }
    const auto path = [&](int arm, double s) {
      const auto a = static_cast<std::size_t>(arm);
      return Vector7(S[a] + s * (E[a] - S[a]));
    };
    const auto f = [&](double s) { return oracle_nearest(path(0, s), path(1, s)).distance; };
    if (!(f(1.0) < ds_min - 0.005)) continue;
    // Bisection to where the nearest pair reaches ds_min.
    double lo = 0.0, hi = 1.0;
    for (int it = 0; it < 40; ++it) {
      const double mid = (lo + hi) / 2;
      if (f(mid) >= ds_min) lo = mid;
      else hi = mid;
    }
    // One tick of 0.8 mrad on the fastest joint across the crossing.
    const double step_inf = std::max((E[0] - S[0]).cwiseAbs().maxCoeff(), (E[1] - S[1]).cwiseAbs().maxCoeff());
    const double eta = 0.4e-3 / step_inf;
    const double before = f(lo - eta), after = f(lo + eta);
    if (!(before > ds_min + 1e-5 && after < ds_min - 1e-5)) continue;
    std::array<Vector7, 2> qd, q_start;
    for (int arm = 0; arm < 2; ++arm) {
      const auto a = static_cast<std::size_t>(arm);
      qd[a] = (path(arm, lo + eta) - path(arm, lo - eta)) / kDt;
      q_start[a] = path(arm, lo - eta) - kDt * qd[a];  // one tick before
    }
    // The expected pair: the smallest oracle distance at the next position.
    const std::vector<double> d_after = oracle_distances(path(0, lo + eta), path(1, lo + eta));
    const auto nearest = static_cast<int>(std::min_element(d_after.begin(), d_after.end()) - d_after.begin());
    const duet::CollisionPair& pair = r.model.pairs()[static_cast<std::size_t>(nearest)];
    // The arm that moves each side: none for the root and for an arm's fixed base.
    const auto arm_of = [&](int g) {
      const duet::CollisionGeometry& geometry = r.model.geometries()[static_cast<std::size_t>(g)];
      if (geometry.carrier == duet::Carrier::root || geometry.joint < 0) return -1;
      return geometry.carrier == duet::Carrier::left ? 0 : 1;
    };
    const int a_arm = arm_of(pair.a), b_arm = arm_of(pair.b);
    const int expected_arm = a_arm == b_arm ? a_arm : a_arm < 0 ? b_arm : b_arm < 0 ? a_arm : -1;
    const std::size_t kind = a_arm < 0 || b_arm < 0 ? 0 : a_arm != b_arm ? 1 : 2;
    if (wanted[kind] == 0) continue;
    --wanted[kind];
    kinds.push_back(r.model.describe(pair));
    CAPTURE(attempt, r.model.describe(pair), before, after, d_after[static_cast<std::size_t>(nearest)]);

    Monitor m = fresh;
    for (int arm = 0; arm < 2; ++arm)
      m.reset(arm, q_start[static_cast<std::size_t>(arm)], qd[static_cast<std::size_t>(arm)], Vector7::Zero());
    // The tick to just before the crossing passes; the one across is refused.
    REQUIRE(m.check(qd[0], qd[1]).ok());
    const auto report = expect_violation(m, qd[0], qd[1], MonitorViolation::distance, expected_arm, nearest);
    CHECK(report.value == Approx(d_after[static_cast<std::size_t>(nearest)]).margin(1e-7));
    CHECK(report.limit == ds_min);
  }
  CHECK(wanted == std::array<int, 3>{0, 0, 0});
  WARN(attempt << " random paths searched");
  for (const std::string& k : kinds) WARN("distance violation found at " << k);
}

TEST_CASE("Output monitor: of several pairs below ds_min, the smallest is reported", "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  const Robot& r = robot();
  // A large ds_min, so that many pairs are below it while all are apart
  // (positive distances: no ties between overlaps).
  duet::OutputMonitorConfig config;
  config.minimum_distance = 0.25;
  const Monitor fresh = r.monitor(config);
  std::uniform_real_distribution<double> offset(-0.5, 0.5);
  int tested = 0;
  for (int attempt = 0; attempt < 200 && tested < 5; ++attempt) {
    std::array<Vector7, 2> q{forward(0), forward(1)};
    for (Vector7& v : q) v += Vector7::NullaryExpr([&] { return offset(rng); });
    const std::vector<double> d = oracle_distances(q[0], q[1]);
    std::vector<int> offending;
    for (std::size_t p = 0; p < d.size(); ++p)
      if (d[p] < config.minimum_distance) offending.push_back(static_cast<int>(p));
    if (offending.size() < 3 || *std::min_element(d.begin(), d.end()) < 1e-3) continue;
    const auto nearest = static_cast<int>(std::min_element(d.begin(), d.end()) - d.begin());
    std::vector<double> sorted = d;
    std::sort(sorted.begin(), sorted.end());
    if (nearest == offending.front() || sorted[1] - sorted[0] < 1e-5) continue;  // not first, and unique
    ++tested;
    CAPTURE(attempt, offending.size(), r.model.describe(r.model.pairs()[static_cast<std::size_t>(nearest)]));
    Monitor m = fresh;
    m.reset(0, q[0], Vector7::Zero(), Vector7::Zero());
    m.reset(1, q[1], Vector7::Zero(), Vector7::Zero());
    const Monitor before = m;
    const auto report = m.check(Vector7::Zero(), Vector7::Zero());
    CHECK(report.violation == MonitorViolation::distance);
    CHECK(report.index == nearest);
    CHECK(report.value == Approx(d[static_cast<std::size_t>(nearest)]).margin(1e-7));
    require_same_state(m, before, {});
  }
  CHECK(tested == 5);
}

TEST_CASE("Output monitor: NaN and infinite commands, and a monitor never reset, are refused", "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  const Monitor fresh = robot().monitor();
  std::uniform_int_distribution<int> arm_of(0, 1), joint_of(0, 6);
  for (const double bad : {kNaN, kInf, -kInf}) {
    for (int trial = 0; trial < 5; ++trial) {
      const int arm = arm_of(rng), j = joint_of(rng);
      CAPTURE(bad, arm, j);
      Monitor m = at_rest(fresh);
      Vector7 ql = Vector7::Zero(), qr = Vector7::Zero();
      (arm == 0 ? ql : qr)[j] = bad;
      expect_violation(m, ql, qr, MonitorViolation::not_finite, arm, j);
    }
  }
  // Never reset: nothing to start from, so nothing passes.
  Monitor never = fresh;
  CHECK(never.check(Vector7::Zero(), Vector7::Zero()).violation == MonitorViolation::not_finite);
}

TEST_CASE("Output monitor: a faulty stage injected into a valid stream is caught on that tick", "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  const Monitor fresh = robot().monitor();
  std::uniform_int_distribution<int> tick_of(1000, 3000), arm_of(0, 1), joint_of(0, 6);
  constexpr int ticks = 4000;
  for (int trial = 0; trial < 4; ++trial) {
    const Sinusoid s = random_sinusoid(rng);
    const int fault = tick_of(rng);
    const bool nan = trial % 2 == 0;
    CAPTURE(trial, fault, nan);
    Monitor m = fresh;
    s.reset(m);
    int refused = 0;
    for (int k = 0; k < ticks; ++k) {
      Vector7 ql = s.command(0, k), qr = s.command(1, k);
      if (k == fault) {
        if (nan) {
          // (a) one stage outputs NaN for one joint.
          const int arm = arm_of(rng), j = joint_of(rng);
          (arm == 0 ? ql : qr)[j] = kNaN;
          expect_violation(m, ql, qr, MonitorViolation::not_finite, arm, j, {{s.command(0, k), s.command(1, k)}});
        } else {
          // (b) one stage doubles the command in mid-motion: a velocity step
          // of |qd|, caught as an acceleration on the first joint whose
          // velocity exceeds A·dt.
          int arm = -1, j = -1;
          for (int a = 0; a < 2 && arm < 0; ++a)
            for (int i = 0; i < 7 && arm < 0; ++i)
              if (std::abs(s.command(a, k)[i]) / kDt > robot().limits(a).acceleration_max[i] * (1 + 1e-6)) {
                arm = a;
                j = i;
              }
          REQUIRE(arm >= 0);
          expect_violation(m, 2 * ql, 2 * qr, MonitorViolation::acceleration, arm, j,
                           {{s.command(0, k), s.command(1, k)}});
        }
        // The state is unchanged: the stage recovers and the stream goes on
        // from the same tick.
      }
      if (!m.check(ql, qr).ok() && !(k == fault && nan)) ++refused;
      if (k == fault && nan) REQUIRE(m.check(s.command(0, k), s.command(1, k)).ok());
    }
    CHECK(refused == 0);
    for (int arm = 0; arm < 2; ++arm)
      CHECK((m.position(arm) - s.q(arm, ticks * kDt)).cwiseAbs().maxCoeff() < 1e-9);
  }
}

TEST_CASE("Output monitor: bad configurations and limits are typed errors naming the field", "[control][monitor]") {
  const Robot& r = robot();
  const auto error_of = [&](const duet::OutputMonitorConfig& config, const duet::RateLimits<7>& left,
                            const duet::RateLimits<7>& right) -> std::string {
    const auto made = Monitor::create(r.arms, r.model, left, right, config);
    return made ? std::string("created") : made.error().what();
  };
  CHECK(error_of({}, r.left_limits, r.right_limits) == "created");

  const std::vector<std::pair<std::function<void(duet::OutputMonitorConfig&)>, std::string>> configs{
      {[](auto& c) { c.period_s = 0.0; }, "config.period_s: out of range"},
      {[](auto& c) { c.period_s = -0.001; }, "config.period_s: out of range"},
      {[](auto& c) { c.period_s = kNaN; }, "config.period_s: not finite"},
      {[](auto& c) { c.period_s = kInf; }, "config.period_s: not finite"},
      {[](auto& c) { c.minimum_distance = 0.0; }, "config.minimum_distance: out of range"},
      {[](auto& c) { c.minimum_distance = kNaN; }, "config.minimum_distance: not finite"},
      {[](auto& c) { c.max_linear_speed = 0.0; }, "config.max_linear_speed: out of range"},
      {[](auto& c) { c.max_linear_speed = kInf; }, "config.max_linear_speed: not finite"},
      {[](auto& c) { c.max_angular_speed = -1.0; }, "config.max_angular_speed: out of range"},
      {[](auto& c) { c.relative_tolerance = -1e-9; }, "config.relative_tolerance: out of range"},
      {[](auto& c) { c.relative_tolerance = kNaN; }, "config.relative_tolerance: not finite"},
      {[](auto& c) { c.absolute_tolerance = -1e-12; }, "config.absolute_tolerance: out of range"},
      {[](auto& c) { c.absolute_tolerance = kInf; }, "config.absolute_tolerance: not finite"},
  };
  for (const auto& [change, expected] : configs) {
    duet::OutputMonitorConfig config;
    change(config);
    CHECK(error_of(config, r.left_limits, r.right_limits) == expected);
  }
  // Tolerances of zero are fine.
  duet::OutputMonitorConfig exact;
  exact.relative_tolerance = exact.absolute_tolerance = 0.0;
  CHECK(error_of(exact, r.left_limits, r.right_limits) == "created");

  const std::vector<std::tuple<bool, std::function<void(duet::RateLimits<7>&)>, std::string>> limits{
      {true, [](auto& l) { l.velocity_max[2] = 0.0; }, "left_limits.velocity_max[2]: out of range"},
      {false, [](auto& l) { l.velocity_max[0] = kInf; }, "right_limits.velocity_max[0]: not finite"},
      {false, [](auto& l) { l.acceleration_max[4] = kNaN; }, "right_limits.acceleration_max[4]: not finite"},
      {true, [](auto& l) { l.acceleration_max[6] = -8.6; }, "left_limits.acceleration_max[6]: out of range"},
      {true, [](auto& l) { l.jerk_max[0] = -5.0; }, "left_limits.jerk_max[0]: out of range"},
      {false, [](auto& l) { l.jerk_max[3] = kInf; }, "right_limits.jerk_max[3]: not finite"},
      {true, [](auto& l) { l.position_min[1] = l.position_max[1]; }, "left_limits.position_min[1]: out of range"},
      {true, [](auto& l) { l.position_min[1] = kInf; }, "left_limits.position_min[1]: out of range"},
      {false, [](auto& l) { l.position_max[3] = kNaN; }, "right_limits.position_max[3]: not finite"},
      {false, [](auto& l) { l.position_max[5] = -kInf; }, "right_limits.position_max[5]: out of range"},
  };
  for (const auto& [left, change, expected] : limits) {
    duet::RateLimits<7> l = r.left_limits, rr = r.right_limits;
    change(left ? l : rr);
    CHECK(error_of({}, l, rr) == expected);
  }
  // One-sided and continuous position limits are fine.
  duet::RateLimits<7> one_sided = r.left_limits;
  one_sided.position_min[1] = -kInf;
  CHECK(error_of({}, one_sided, r.right_limits) == "created");

  // Dynamic size: a limit vector of the wrong length.
  const auto arms = *duet::load_dual_arm<Eigen::Dynamic>(r.description, "left_base_link", "left_tool_frame",
                                                         "right_base_link", "right_tool_frame");
  const auto model = *duet::CollisionModel::build(r.description, arms, r.allowed);
  auto left = *duet::make_rate_limits(arms.left, duet::RateLimiterConfig{});
  const auto right = *duet::make_rate_limits(arms.right, duet::RateLimiterConfig{});
  REQUIRE(duet::OutputMonitor<Eigen::Dynamic>::create(arms, model, left, right, {}));
  left.jerk_max.resize(6);
  const auto wrong = duet::OutputMonitor<Eigen::Dynamic>::create(arms, model, left, right, {});
  REQUIRE_FALSE(wrong);
  CHECK(wrong.error().what() == "left_limits.jerk_max: wrong size");

  CHECK(duet::to_string(MonitorViolation::none) == "none");
  CHECK(duet::to_string(MonitorViolation::position_reserve) == "position reserve");
  CHECK(duet::to_string(MonitorViolation::tool_speed) == "tool speed");
}

TEST_CASE("Output monitor: the dynamic-size monitor reports what the fixed-size one does", "[control][monitor]") {
  std::mt19937_64 rng(duet::test::seed());
  const Robot& r = robot();
  using Dynamic = duet::OutputMonitor<Eigen::Dynamic>;
  const auto arms = *duet::load_dual_arm<Eigen::Dynamic>(r.description, "left_base_link", "left_tool_frame",
                                                         "right_base_link", "right_tool_frame");
  const auto model = *duet::CollisionModel::build(r.description, arms, r.allowed);
  duet::OutputMonitorConfig config;
  config.tool_speed_cap = true;
  auto made = Dynamic::create(arms, model, *duet::make_rate_limits(arms.left, duet::RateLimiterConfig{}),
                              *duet::make_rate_limits(arms.right, duet::RateLimiterConfig{}), config);
  REQUIRE(made);
  Dynamic dynamic = *made;
  Monitor fixed = r.monitor(config);
  const Sinusoid s = random_sinusoid(rng);
  s.reset(fixed);
  for (int arm = 0; arm < 2; ++arm)
    dynamic.reset(arm, Eigen::VectorXd(s.q(arm, 0.0)), Eigen::VectorXd(s.command(arm, -1)),
                  Eigen::VectorXd((s.command(arm, -1) - s.command(arm, -2)) / kDt));
  for (int k = 0; k < 500; ++k) {
    // Every 100th tick first a velocity spike on one joint (refused by
    // both), then the tick's own command.
    for (const bool spike : {true, false}) {
      if (spike && k % 100 != 50) continue;
      Vector7 ql = s.command(0, k), qr = s.command(1, k);
      if (spike) ql[k % 7] = 2.0;
      const auto a = fixed.check(ql, qr);
      const auto b = dynamic.check(Eigen::VectorXd(ql), Eigen::VectorXd(qr));
      CAPTURE(k, spike, duet::to_string(a.violation), a.arm, a.index, a.value, a.limit);
      REQUIRE(a.violation == b.violation);
      REQUIRE(a.arm == b.arm);
      REQUIRE(a.index == b.index);
      REQUIRE(a.value == Approx(b.value).epsilon(1e-12));
      REQUIRE(a.ok() == !spike);
    }
  }
  for (int arm = 0; arm < 2; ++arm)
    CHECK((fixed.position(arm) - Vector7(dynamic.position(arm))).cwiseAbs().maxCoeff() < 1e-12);
}

TEST_CASE("Output monitor: a command recorded after a refusal is where the next check measures from",
          "[control][monitor]") {
  // The controller sends its brake even when only an envelope rule refuses
  // it; the monitor must then judge the next command against that one (its
  // acceleration from the brake's velocity, positions advanced by it).
  const Robot& r = robot();
  const Monitor fresh = robot().monitor();
  Monitor m = at_rest(fresh);
  const double dt = duet::OutputMonitorConfig{}.period_s;
  const double A = r.limits(0).acceleration_max[0];
  const double J = r.limits(0).jerk_max[0];
  // A first command one jerk-tick of acceleration up on joint 0.
  Vector7 first = Vector7::Zero();
  first[0] = 0.5 * J * dt * dt * dt;
  m.record(first, Vector7::Zero());
  CHECK(m.position(0)[0] == Approx(forward(0)[0] + dt * first[0]).epsilon(1e-15));
  // From it, keeping the velocity is an acceleration of zero (a jerk of
  // J/2) and passes; 2A above it is refused as an acceleration of 2A,
  // measured from `first`, not from rest.
  Vector7 same = first;
  Monitor m2 = m;
  CHECK(m2.check(same, Vector7::Zero()).ok());
  Vector7 jump = first;
  jump[0] = first[0] + 2.0 * A * dt;
  const duet::MonitorReport report = m.check(jump, Vector7::Zero());
  CHECK(report.violation == MonitorViolation::acceleration);
  CHECK(report.value == Approx(2.0 * A).epsilon(1e-9));
}
