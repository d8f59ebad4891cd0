// tool_speed_bound_near and stop_tool_speed_bound with the Jacobian taken at
// another configuration q_ref, against what they bound, measured apart from
// them: the tool twist J(q)·q̇ with J(q) from KDL (built straight from the
// URDF), and the tool's motion tick to tick over the limiter's own brake
// (forward kinematics at consecutive positions: the chord is never longer
// than the arc), on the Gen3 arms and on seeded random chains with
// revolute, continuous and prismatic joints.

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/control/stop_tool_speed.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/model/urdf.hpp>
#include <duet/safety/rate_limiter.hpp>

#include "support/dual_arm_robot.hpp"
#include "support/kdl_oracle.hpp"
#include "support/paths.hpp"
#include "support/random_chain.hpp"
#include "support/seed.hpp"

namespace {

/// The true tool twist's linear and angular speeds |J(q)·q̇| with J from KDL.
struct KdlTwist {
  explicit KdlTwist(const KDL::Chain& chain) : solver(chain), J(chain.getNrOfJoints()) {}
  std::array<double, 2> operator()(const Eigen::VectorXd& q, const Eigen::VectorXd& qd) {
    REQUIRE(solver.JntToJac(duet::test::to_kdl(q), J) >= 0);
    const Eigen::Matrix<double, 6, 1> twist = J.data * qd;
    return {twist.head<3>().norm(), twist.tail<3>().norm()};
  }
  KDL::ChainJntToJacSolver solver;
  KDL::Jacobian J;
};

template <int N>
bool prismatic(const duet::Chain<N>& chain, int i) {
  return chain.joint(i).type == duet::JointType::prismatic;
}

struct NearStats {
  long samples = 0;
  long at_ref = 0;
  std::vector<double> near_ratio_linear, near_ratio_angular;  // bound / true for |δ| ≤ 1e-3
  double worst_below_linear = 0.0, worst_below_angular = 0.0;  // largest true / bound, any δ
};

/// `samples` (q_ref, q, q̇) of `chain` against KDL's J(q).
template <int N>
void check_near(const duet::Chain<N>& chain, const KDL::Chain& kdl, std::mt19937_64& rng, int samples,
                NearStats& stats) {
  using JointVector = typename duet::Chain<N>::JointVector;
  REQUIRE(static_cast<int>(kdl.getNrOfJoints()) == chain.dofs());
  const int n = chain.dofs();
  const JointVector reach_from = duet::reach_from_joints(chain);
  duet::KinematicsData<N> ref(chain);
  KdlTwist twist(kdl);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const auto sym = [&] { return 2.0 * u(rng) - 1.0; };
  for (int s = 0; s < samples; ++s) {
    const JointVector q_ref = duet::test::random_configuration(chain, rng);
    duet::compute_tool_jacobian(chain, ref, q_ref);
    // Joint speeds of mixed magnitudes, some zero, sometimes one joint only.
    JointVector qd = JointVector::Zero(n);
    for (int i = 0; i < n; ++i) qd[i] = u(rng) < 0.15 ? 0.0 : sym() * std::pow(10.0, -3.0 + 4.0 * u(rng));
    if (u(rng) < 0.1) {
      const int only = std::uniform_int_distribution<int>(0, n - 1)(rng);
      const double keep = qd[only] == 0.0 ? 1.0 : qd[only];
      qd.setZero();
      qd[only] = keep;
    }
    // δ from 1e-6 to far beyond the joint range; on all joints or some.
    const int mode = s % 4;
    const double scale = mode == 0   ? std::pow(10.0, -6.0 + 3.0 * u(rng))   // 1e-6 … 1e-3
                         : mode == 1 ? std::pow(10.0, -3.0 + 3.0 * u(rng))   // 1e-3 … 1
                         : mode == 2 ? 1.0                                  // the whole range
                                     : 3.0 * M_PI;                          // revolute: anywhere
    const bool sparse = u(rng) < 0.3;
    JointVector q = q_ref;
    if (mode == 2) {
      q = duet::test::random_configuration(chain, rng);
    } else {
      for (int i = 0; i < n; ++i) {
        if (sparse && u(rng) < 0.5) continue;
        const bool limited = chain.joint(i).limits.has_position_limits();
        const double range = limited ? chain.q_max()[i] - chain.q_min()[i] : 2.0 * M_PI;
        q[i] += (mode == 3 && !prismatic(chain, i) ? scale : scale * range) * sym();
      }
    }
    for (int i = 0; i < n; ++i)  // prismatic positions within their limits (as reach_from assumes)
      if (prismatic(chain, i)) q[i] = std::clamp(q[i], chain.q_min()[i], chain.q_max()[i]);
    const JointVector delta = q - q_ref;
    const double largest_delta = delta.cwiseAbs().maxCoeff();

    const duet::ToolSpeedBound bound = duet::tool_speed_bound_near(chain, reach_from, ref.base_J_tool, q_ref, q, qd);
    const std::array<double, 2> truth = twist(q, qd);
    const double slack = 1e-12 * (1.0 + qd.cwiseAbs().sum());  // KDL against duet's J: 1e-12 per entry
    CAPTURE(s, mode, sparse, largest_delta, q_ref.transpose(), q.transpose(), qd.transpose(), bound.linear,
            bound.angular, truth[0], truth[1]);
    REQUIRE(std::isfinite(bound.linear));
    REQUIRE(std::isfinite(bound.angular));
    REQUIRE(truth[0] <= bound.linear * (1.0 + 1e-9) + slack);
    REQUIRE(truth[1] <= bound.angular * (1.0 + 1e-9) + slack);
    ++stats.samples;
    if (truth[0] > 1e-9) stats.worst_below_linear = std::max(stats.worst_below_linear, truth[0] / bound.linear);
    if (truth[1] > 1e-9) stats.worst_below_angular = std::max(stats.worst_below_angular, truth[1] / bound.angular);
    if (largest_delta <= 1e-3) {
      if (truth[0] > 1e-6) stats.near_ratio_linear.push_back(bound.linear / truth[0]);
      if (truth[1] > 1e-6) stats.near_ratio_angular.push_back(bound.angular / truth[1]);
    }

    // Exact at q = q_ref (a copy, not the same object): |J(q_ref)·q̇| up to rounding.
    const JointVector q_same = q_ref;
    const duet::ToolSpeedBound at_ref = duet::tool_speed_bound_near(chain, reach_from, ref.base_J_tool, q_ref, q_same, qd);
    const double exact_linear = (ref.base_J_tool.template topRows<3>() * qd).norm();
    const double exact_angular = (ref.base_J_tool.template bottomRows<3>() * qd).norm();
    double scale_linear = 0.0, scale_angular = 0.0;  // Σ|J_i||q̇_i|: the size of the rounding
    for (int i = 0; i < n; ++i) {
      scale_linear += ref.base_J_tool.col(i).template head<3>().norm() * std::abs(qd[i]);
      scale_angular += ref.base_J_tool.col(i).template tail<3>().norm() * std::abs(qd[i]);
    }
    CAPTURE(at_ref.linear, at_ref.angular, exact_linear, exact_angular);
    REQUIRE(std::abs(at_ref.linear - exact_linear) <= 1e-12 * exact_linear + 1e-15 * scale_linear);
    REQUIRE(std::abs(at_ref.angular - exact_angular) <= 1e-12 * exact_angular + 1e-15 * scale_angular);
    ++stats.at_ref;
  }
}

double quantile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
}

double fraction_below(const std::vector<double>& v, double x) {
  if (v.empty()) return 1.0;
  return static_cast<double>(std::count_if(v.begin(), v.end(), [&](double r) { return r < x; })) /
         static_cast<double>(v.size());
}

void report_near(const char* what, const NearStats& stats) {
  WARN(what << ": " << stats.samples << " samples (" << stats.at_ref << " at q_ref); largest true / bound: linear "
            << stats.worst_below_linear << ", angular " << stats.worst_below_angular << "; |δ| <= 1e-3, bound / true: "
            << stats.near_ratio_linear.size() << " linear samples, median " << quantile(stats.near_ratio_linear, 0.5)
            << ", 90% " << quantile(stats.near_ratio_linear, 0.9) << ", worst " << quantile(stats.near_ratio_linear, 1.0)
            << ", under 1.05: " << fraction_below(stats.near_ratio_linear, 1.05) << "; "
            << stats.near_ratio_angular.size() << " angular samples, median " << quantile(stats.near_ratio_angular, 0.5)
            << ", 90% " << quantile(stats.near_ratio_angular, 0.9) << ", worst "
            << quantile(stats.near_ratio_angular, 1.0) << ", under 1.05: " << fraction_below(stats.near_ratio_angular, 1.05));
  // Not vacuous: close to q_ref the bound is within a few percent of the truth on most samples.
  CHECK(fraction_below(stats.near_ratio_linear, 1.05) > 0.95);
  CHECK(fraction_below(stats.near_ratio_angular, 1.05) > 0.95);
}

struct StopStats {
  long trials = 0;
  long ticks = 0;
  double worst_linear = 0.0, worst_angular = 0.0;  // measured / bound, the largest
};

/// `trials` reachable limiter states of `chain`, J taken at q_ref (k ticks
/// earlier, or anywhere), braked to rest tick by tick.
template <int N>
void check_stop(const duet::Chain<N>& chain, const KDL::Chain& kdl, std::mt19937_64& rng, int trials,
                std::optional<double> default_acceleration, StopStats& stats) {
  using JointVector = typename duet::Chain<N>::JointVector;
  const int n = chain.dofs();
  const JointVector reach_from = duet::reach_from_joints(chain);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  duet::KinematicsData<N> ref(chain), before(chain), after(chain);
  KdlTwist twist(kdl);
  std::vector<JointVector> history;
  for (int trial = 0; trial < trials; ++trial) {
    duet::RateLimiterConfig config;
    config.speed_cap = std::array{1.5, 1.0, 0.6}[static_cast<std::size_t>(trial % 3)];
    config.jerk = std::array{200.0, 100.0, 400.0}[static_cast<std::size_t>(trial / 3 % 3)];
    config.default_acceleration = default_acceleration;
    const double dt = std::array{0.001, 0.002, 1.0 / 90.0}[static_cast<std::size_t>(trial / 9 % 3)];
    auto limits = duet::make_rate_limits(chain, config);
    REQUIRE(limits);
    auto limiter = *duet::RateLimiter<N>::create(*limits, dt);
    const JointVector q0 = duet::test::random_configuration(chain, rng);
    REQUIRE(limiter.reset(q0));
    // A reachable state: a random command stream through the limiter, slow
    // on some joints and fast on others (contributions that cancel).
    history.assign(1, limiter.position());
    JointVector cmd = JointVector::Zero(n), out = JointVector::Zero(n);
    const int steps = std::uniform_int_distribution<int>(1, 300)(rng);
    const double scale = 0.05 + 1.5 * u(rng) * u(rng);
    for (int k = 0; k < steps; ++k) {
      if (k % 37 == 0)
        for (int i = 0; i < n; ++i) cmd[i] = scale * (2.0 * u(rng) - 1.0);
      (void)limiter.limit(cmd, out);
      history.push_back(limiter.position());
    }
    const int last = static_cast<int>(history.size()) - 1;
    const JointVector q_start = history[static_cast<std::size_t>(last - 1)];  // one period before
    // q_ref: where the limiter was k ticks ago (k = 1: q_start), or anywhere.
    const bool far = trial % 5 == 4;
    const int k = std::uniform_int_distribution<int>(1, 50)(rng);
    const JointVector q_ref =
        far ? JointVector(duet::test::random_configuration(chain, rng)) : history[static_cast<std::size_t>(std::max(last - k, 0))];
    duet::compute_tool_jacobian(chain, ref, q_ref);
    const duet::ToolSpeedBound bound =
        duet::stop_tool_speed_bound(chain, reach_from, ref.base_J_tool, q_ref, q_start, limiter, dt);
    CAPTURE(trial, steps, scale, dt, config.speed_cap, config.jerk, far, k, q_ref.transpose(), q_start.transpose(),
            limiter.position().transpose(), limiter.velocity().transpose(), limiter.acceleration().transpose(),
            bound.linear, bound.angular);
    REQUIRE(std::isfinite(bound.linear));
    REQUIRE(std::isfinite(bound.angular));
    // The oracle: brake to rest, tick by tick.
    duet::forward_kinematics(chain, before, limiter.position());
    int ticks = 0;
    double fastest = 0.0, fastest_turn = 0.0;  // chords / dt
    double fastest_twist = 0.0, fastest_twist_turn = 0.0;  // |J(q)·q̇| at each tick's ends (KDL)
    while (!(limiter.velocity().isZero(0.0) && limiter.acceleration().isZero(0.0)) && ticks < 100000) {
      const Eigen::VectorXd q_before = limiter.position();
      (void)limiter.brake(out);
      duet::forward_kinematics(chain, after, limiter.position());
      fastest = std::max(fastest, (after.base_T_tool.translation() - before.base_T_tool.translation()).norm() / dt);
      const Eigen::AngleAxisd turn(before.base_T_tool.linear().transpose() * after.base_T_tool.linear());
      fastest_turn = std::max(fastest_turn, std::abs(turn.angle()) / dt);
      const Eigen::VectorXd qd = out;
      for (const Eigen::VectorXd& q : {q_before, Eigen::VectorXd(limiter.position())}) {
        const std::array<double, 2> t = twist(q, qd);
        fastest_twist = std::max(fastest_twist, t[0]);
        fastest_twist_turn = std::max(fastest_twist_turn, t[1]);
      }
      std::swap(before, after);
      ++ticks;
    }
    CAPTURE(ticks, fastest, fastest_turn, fastest_twist, fastest_twist_turn);
    REQUIRE(ticks < 100000);
    REQUIRE(fastest <= bound.linear * (1.0 + 1e-9) + 1e-12);
    REQUIRE(fastest_turn <= bound.angular * (1.0 + 1e-9) + 1e-9);
    const double slack = 1e-12 * (1.0 + static_cast<double>(n) * 2.0);
    REQUIRE(fastest_twist <= bound.linear * (1.0 + 1e-9) + slack);
    REQUIRE(fastest_twist_turn <= bound.angular * (1.0 + 1e-9) + slack);
    ++stats.trials;
    stats.ticks += ticks;
    if (fastest_twist > 1e-3) stats.worst_linear = std::max(stats.worst_linear, fastest_twist / bound.linear);
    if (fastest_twist_turn > 1e-3) stats.worst_angular = std::max(stats.worst_angular, fastest_twist_turn / bound.angular);
  }
}

void report_stop(const char* what, const StopStats& stats) {
  WARN(what << ": " << stats.trials << " stops, " << stats.ticks << " ticks; largest measured / bound: linear "
            << stats.worst_linear << ", angular " << stats.worst_angular);
}

/// `count` seeded random chains (revolute, continuous and prismatic joints),
/// each given to f with its KDL twin.
template <class F>
void for_random_chains(std::mt19937_64& rng, int count, const F& f) {
  for (int c = 0; c < count; ++c) {
    const auto random = duet::test::random_chain(rng, 2, 9);
    CAPTURE(c, random.urdf);
    auto description = duet::UrdfDescription::from_string(random.urdf);
    REQUIRE(description);
    auto chain = description->chain(random.base, random.tip);
    REQUIRE(chain);
    f(*chain, duet::test::kdl_chain_from_string(random.urdf, random.base, random.tip));
  }
}

}  // namespace

TEST_CASE("tool_speed_bound_near never falls below the true tool speed on the Gen3 arms, KDL's J(q)",
          "[tool-cap][near]") {
  static const duet::test::DualArmRobot robot;
  std::mt19937_64 rng(duet::test::seed());
  const std::string file = duet::test::robot_file("dual_arm.urdf");
  NearStats stats;
  check_near(robot.arms.left, duet::test::kdl_chain_from_file(file, "left_base_link", "left_tool_frame"), rng, 5000,
             stats);
  check_near(robot.arms.right, duet::test::kdl_chain_from_file(file, "right_base_link", "right_tool_frame"), rng, 5000,
             stats);
  report_near("Gen3 arms", stats);
}

TEST_CASE("tool_speed_bound_near never falls below the true tool speed on seeded random chains with prismatic joints",
          "[tool-cap][near][random]") {
  std::mt19937_64 rng(duet::test::seed() + 1);
  NearStats stats;
  int with_prismatic = 0;
  for_random_chains(rng, 300, [&](const auto& chain, const KDL::Chain& kdl) {
    bool has_prismatic = false;
    for (int i = 0; i < chain.dofs(); ++i) has_prismatic = has_prismatic || prismatic(chain, i);
    with_prismatic += has_prismatic ? 1 : 0;
    check_near(chain, kdl, rng, 40, stats);
  });
  WARN("random chains with a prismatic joint: " << with_prismatic << " of 300");
  CHECK(with_prismatic > 100);
  report_near("random chains", stats);
}

TEST_CASE("stop_tool_speed_bound with J at q_ref bounds every tick of the brake on the Gen3, FK chords and KDL twists",
          "[tool-cap][stop][near]") {
  static const duet::test::DualArmRobot robot;
  std::mt19937_64 rng(duet::test::seed() + 2);
  const std::string file = duet::test::robot_file("dual_arm.urdf");
  StopStats stats;
  check_stop(robot.arms.left, duet::test::kdl_chain_from_file(file, "left_base_link", "left_tool_frame"), rng, 2000,
             std::nullopt, stats);
  report_stop("Gen3 left arm", stats);
}

TEST_CASE("stop_tool_speed_bound with J at q_ref bounds every tick of the brake on seeded random chains, "
          "FK chords and KDL twists",
          "[tool-cap][stop][near][random]") {
  std::mt19937_64 rng(duet::test::seed() + 3);
  StopStats stats;
  for_random_chains(rng, 100,
                    [&](const auto& chain, const KDL::Chain& kdl) { check_stop(chain, kdl, rng, 20, 5.0, stats); });
  report_stop("random chains", stats);
}
