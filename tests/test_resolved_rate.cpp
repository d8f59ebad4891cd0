// The resolved-rate step: monotone convergence on reachable targets,
// velocity limits on every step, the joint-limit damper, singularities,
// direction-keeping saturation, feedback on unreachable targets, bad input.

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <type_traits>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/duet.hpp>

#include <Eigen/SVD>
#include <kdl/chainiksolverpos_lma.hpp>

#include "support/kdl_oracle.hpp"
#include "support/paths.hpp"
#include "support/random_chain.hpp"
#include "support/seed.hpp"

namespace {

using Gen3Vector = duet::Gen3Chain::JointVector;
constexpr double dt = 1e-3;  // a 1 kHz control tick [s]

duet::Gen3Chain gen3() {
  auto chain = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  return *chain;
}

/// A target a few centimetres and degrees from the pose at q.
Eigen::Isometry3d nearby_target(const duet::Gen3Chain& chain, const Gen3Vector& q, std::mt19937_64& rng) {
  duet::Gen3Data data(chain);
  duet::forward_kinematics(chain, data, q);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Isometry3d target = data.base_T_tool;
  target.translation() += 0.08 * Eigen::Vector3d(u(rng), u(rng), u(rng));
  target.linear() = Eigen::AngleAxisd(0.3 * u(rng), Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized()) *
                    target.linear();
  return target;
}

double weighted_error(const duet::Vector6d& e) { return e.squaredNorm(); }


/// Is there a q within the joint limits whose tool pose is `target` (within
/// 1e-5)? Answered by KDL's own Levenberg–Marquardt IK (no code shared with
/// duet) from many seeded random starts; a found q is checked by KDL's FK.
bool kdl_finds_solution(const duet::Gen3Chain& chain, const Eigen::Isometry3d& target, std::mt19937_64& rng) {
  static const KDL::Chain kdl =
      duet::test::kdl_chain_from_file(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  KDL::ChainIkSolverPos_LMA solver(kdl, 1e-10, 200);
  KDL::ChainFkSolverPos_recursive fk(kdl);
  KDL::Frame goal;
  for (int r = 0; r < 3; ++r) {
    goal.p[r] = target.translation()[r];
    for (int c = 0; c < 3; ++c) goal.M(r, c) = target.linear()(r, c);
  }
  for (int start = 0; start < 100; ++start) {
    Gen3Vector seed;
    duet::detail::random_configuration(chain, rng, seed);
    KDL::JntArray q_out(7);
    if (solver.CartToJnt(duet::test::to_kdl(Eigen::VectorXd(seed)), goal, q_out) < 0) continue;
    bool inside = true;
    for (int i = 0; i < 7; ++i) inside &= q_out(i) >= chain.q_min()[i] && q_out(i) <= chain.q_max()[i];
    KDL::Frame reached;
    fk.JntToCart(q_out, reached);
    if (inside && duet::test::pose_distance(duet::test::to_eigen(reached), target) < 1e-5) return true;
  }
  return false;
}

/// |Jᵀ e| / (σ_max(J) |e|) at q, by KDL's FK and Jacobian (e = [Δp; log ΔR]
/// in the base frame): 0 where the pose error has no first-order descent.
double kdl_stationarity(const Gen3Vector& q, const Eigen::Isometry3d& target) {
  static const KDL::Chain kdl =
      duet::test::kdl_chain_from_file(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  KDL::ChainFkSolverPos_recursive fk(kdl);
  KDL::ChainJntToJacSolver jac(kdl);
  const KDL::JntArray q_kdl = duet::test::to_kdl(Eigen::VectorXd(q));
  KDL::Frame reached;
  fk.JntToCart(q_kdl, reached);
  KDL::Jacobian J(7);
  jac.JntToJac(q_kdl, J);
  const Eigen::Isometry3d base_T_reached = duet::test::to_eigen(reached);
  const Eigen::AngleAxisd dR(target.linear() * base_T_reached.linear().transpose());
  duet::Vector6d e;
  e << target.translation() - base_T_reached.translation(), dR.angle() * dR.axis();
  const double sigma_max = Eigen::JacobiSVD<Eigen::MatrixXd>(J.data).singularValues()[0];
  return (J.data.transpose() * e).norm() / (sigma_max * e.norm());
}

}  // namespace

TEST_CASE("RRMC closes the error monotonically within the velocity limits", "[rrmc]") {
  std::mt19937_64 rng(duet::test::seed());
  std::mt19937_64 oracle_rng(duet::test::seed() + 11);
  const auto chain = gen3();
  duet::ResolvedRate<7> rrmc(chain);
  int converged = 0, infeasible = 0, stationary_reachable = 0;
  for (int t = 0; t < 40; ++t) {
    Gen3Vector q;
    duet::detail::random_configuration(chain, rng, q);
    q[1] *= 0.7;  // keep clear of the limits, so that the damper is not what stops it
    q[3] *= 0.7;
    q[5] *= 0.7;
    const Eigen::Isometry3d target = nearby_target(chain, q, rng);
    CAPTURE(t, q.transpose());
    double previous = std::numeric_limits<double>::infinity();
    duet::StepLimit last = duet::StepLimit::none;
    double last_ratio = 1.0;
    for (int k = 0; k < 4000; ++k) {
      auto step = rrmc.step(q, target);
      REQUIRE(step);
      last = step->limited_by;
      last_ratio = step->achieved_ratio;
      const double error = weighted_error(step->pose_error);
      CHECK(error <= previous + 1e-12);
      previous = error;
      for (int i = 0; i < 7; ++i) CHECK(std::abs(step->qd[i]) <= chain.qd_max()[i] * (1 + 1e-12));
      q += step->qd * dt;
    }
    if (previous < 1e-6) {
      ++converged;
      continue;
    }
    // RRMC is a local descent of the pose error, so the requirement for a
    // case that does not converge is physics, not a count: it may only stop
    // where no joint velocity reduces the error to first order — a
    // stationary point, Jᵀe ≈ 0 — and it must say so (the singularity flag
    // and an achieved ratio that shows the twist is not delivered). The 8 cm
    // / 0.3 rad nudge puts some targets past the workspace boundary (the
    // elbow stretched), or behind a singular pose from a start at one; KDL
    // judges both: its Jacobian for stationarity, its IK for reachability.
    const double stationarity = kdl_stationarity(q, target);
    const bool reachable = kdl_finds_solution(chain, target, oracle_rng);
    INFO("not converged: error " << previous << " limited by " << int(last) << " ratio " << last_ratio
                                 << " |J^T e| / (|J| |e|) " << stationarity << " reachable " << reachable
                                 << " q " << q.transpose());
    CHECK(stationarity < 2e-2);
    CHECK(duet::has(last, duet::StepLimit::singularity));
    CHECK(last_ratio < 0.2);
    ++(reachable ? stationary_reachable : infeasible);
  }
  INFO(converged << " converged, " << infeasible << " beyond the workspace, " << stationary_reachable
                 << " stopped at a stationary point of a reachable target");
  CHECK(converged + infeasible + stationary_reachable == 40);
  CHECK(converged >= 24);  // the generator is not mostly producing infeasible cases
}

TEST_CASE("RRMC stops a joint before its limit", "[rrmc][limits]") {
  const auto chain = gen3();
  duet::ResolvedRateConfig config;
  auto rrmc = duet::ResolvedRate<7>::create(chain, config).value();
  duet::Gen3Data data(chain);
  // Ask for a pose whose solution lies beyond joint 4's upper limit: the
  // target of joint 4 = 2.8 rad (limit 2.57), the rest unchanged.
  Gen3Vector q;
  q << 0.3, 0.5, 0.2, 2.3, 0.1, 0.6, 0.0;
  Gen3Vector q_beyond = q;
  q_beyond[3] = 2.8;
  duet::forward_kinematics(chain, data, q_beyond);
  const Eigen::Isometry3d target = data.base_T_tool;
  bool damper_seen = false;
  for (int k = 0; k < 5000; ++k) {
    auto step = rrmc.step(q, target);
    REQUIRE(step);
    damper_seen |= duet::has(step->limited_by, duet::StepLimit::joint_limit);
    q += step->qd * dt;
    for (int i : {1, 3, 5}) {
      CHECK(q[i] <= chain.q_max()[i] - config.limit_stop_distance + 1e-9);
      CHECK(q[i] >= chain.q_min()[i] + config.limit_stop_distance - 1e-9);
    }
  }
  CHECK(damper_seen);
  CHECK(q[3] > chain.q_max()[3] - config.limit_influence_distance);  // it did get close
}

TEST_CASE("RRMC stays bounded at and near singularities", "[rrmc][singular]") {
  const auto chain = gen3();
  duet::ResolvedRate<7> rrmc(chain);
  duet::Gen3Data data(chain);
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> tiny(-1e-3, 1e-3);
  for (int t = 0; t < 50; ++t) {
    Gen3Vector q = Gen3Vector::Zero();  // stretched straight up: singular
    for (int i = 0; i < 7; ++i) q[i] += tiny(rng);
    duet::forward_kinematics(chain, data, q);
    Eigen::Isometry3d target = data.base_T_tool;
    target.translation() += Eigen::Vector3d(0.0, 0.0, 0.3);  // further up: out of reach
    if (t % 2) target.translation() += Eigen::Vector3d(0.2, 0.0, -0.3);  // sideways at full stretch
    for (int k = 0; k < 500; ++k) {
      auto step = rrmc.step(q, target);
      REQUIRE(step);
      REQUIRE(step->qd.allFinite());
      for (int i = 0; i < 7; ++i) CHECK(std::abs(step->qd[i]) <= chain.qd_max()[i] * (1 + 1e-12));
      if (k == 0) CHECK(duet::has(step->limited_by, duet::StepLimit::singularity));
      q += step->qd * dt;
    }
  }
}

TEST_CASE("Saturation scales all joints alike, keeping the direction", "[rrmc]") {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  duet::ResolvedRateConfig fast;
  fast.velocity_scale = 1e6;          // no velocity limit in effect
  fast.limit_influence_distance = 1e-9;  // nor the damper (stop distance below it)
  fast.limit_stop_distance = 0.0;
  duet::ResolvedRateConfig slow = fast;
  slow.velocity_scale = 0.05;
  auto unlimited = duet::ResolvedRate<7>::create(chain, fast).value();
  auto limited = duet::ResolvedRate<7>::create(chain, slow).value();
  int saturated = 0;
  for (int t = 0; t < 100; ++t) {
    Gen3Vector q;
    duet::detail::random_configuration(chain, rng, q);
    const Eigen::Isometry3d target = nearby_target(chain, q, rng);
    auto a = unlimited.step(q, target);
    auto b = limited.step(q, target);
    REQUIRE((a && b));
    if (!duet::has(b->limited_by, duet::StepLimit::saturation)) continue;
    ++saturated;
    const double factor = b->qd.norm() / a->qd.norm();
    CHECK((b->qd - factor * a->qd).norm() < 1e-12 * a->qd.norm());
    CHECK(factor < 1.0);
    REQUIRE(b->limiting_joint >= 0);
    CHECK(std::abs(b->qd[b->limiting_joint]) == Approx(0.05 * chain.qd_max()[b->limiting_joint]));
    // The ratio (its documented definition, unclamped) scales with q̇; the
    // step reports it clamped to [0, 1], which the unlimited one may exceed.
    const double L2 = fast.characteristic_length * fast.characteristic_length;
    auto dot = [L2](const duet::Vector6d& x, const duet::Vector6d& y) {
      return x.head<3>().dot(y.head<3>()) + L2 * x.tail<3>().dot(y.tail<3>());
    };
    const double unclamped = dot(a->twist_commanded, a->twist_achieved) / dot(a->twist_commanded, a->twist_commanded);
    CHECK(b->achieved_ratio == Approx(std::clamp(factor * unclamped, 0.0, 1.0)).epsilon(1e-6));
  }
  CHECK(saturated > 50);
}

TEST_CASE("An unreachable target shows in the achieved ratio", "[rrmc][feedback]") {
  const auto chain = gen3();
  duet::ResolvedRate<7> rrmc(chain);
  Gen3Vector q;
  q << 0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57;
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.translation() << 2.0, 0.0, 0.5;  // 2 m away, the arm reaches about 1.1 m
  double first_ratio = 0, last_ratio = 1;
  for (int k = 0; k < 4000; ++k) {
    auto step = rrmc.step(q, target);
    REQUIRE(step);
    if (k == 0) first_ratio = step->achieved_ratio;
    last_ratio = step->achieved_ratio;
    q += step->qd * dt;
  }
  CHECK(first_ratio > 0.3);
  CHECK(last_ratio < 0.2);
}

TEST_CASE("RRMC rejects bad input with a typed error", "[rrmc][errors]") {
  const auto chain = gen3();
  duet::ResolvedRate<7> rrmc(chain);
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  Gen3Vector q = Gen3Vector::Constant(0.1);
  q[2] = std::numeric_limits<double>::infinity();
  auto bad_q = rrmc.step(q, target);
  REQUIRE_FALSE(bad_q);
  CHECK(bad_q.error().what() == "q[2]: not finite");
  target.linear()(2, 2) = std::numeric_limits<double>::quiet_NaN();
  auto bad_target = rrmc.step(Gen3Vector::Zero(), target);
  REQUIRE_FALSE(bad_target);
  CHECK(bad_target.error().code == duet::InputErrorCode::not_finite);
  target.linear() = Eigen::Matrix3d::Identity() * 2.0;
  CHECK(rrmc.step(Gen3Vector::Zero(), target).error().code == duet::InputErrorCode::not_a_rotation);
}

TEST_CASE("A kept RRMC result is refilled on every step, and kept as it was on error", "[rrmc][dynamic]") {
  std::mt19937_64 rng(duet::test::seed() + 3);
  const auto chain = gen3();
  auto dynamic = duet::load_chain(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(dynamic);
  duet::ResolvedRate<7> fixed_rrmc(chain);  // the fixed-size code as the oracle
  duet::ResolvedRate<Eigen::Dynamic> kept_rrmc(*dynamic);
  duet::ResolvedRateResult<Eigen::Dynamic> kept;
  int limited = 0;
  for (int k = 0; k < 200; ++k) {
    Gen3Vector q;
    duet::detail::random_configuration(chain, rng, q);
    if (k % 3 == 0) q[3] = chain.q_max()[3] - 1e-3;  // at a limit now and then: limited_by and limiting_joint set
    // Far targets saturate, near ones do not: nothing of one step may stay in the next.
    Eigen::Isometry3d target = nearby_target(chain, q, rng);
    if (k % 2 == 0) target.translation() += Eigen::Vector3d(0.3, -0.2, 0.1);
    const auto expected = fixed_rrmc.step(q, target);
    REQUIRE(expected);
    const Eigen::VectorXd q_dynamic = q;
    REQUIRE(kept_rrmc.step(q_dynamic, target, kept));
    CAPTURE(k);
    CHECK((kept.qd - expected->qd).norm() < 1e-9);
    CHECK(kept.limited_by == expected->limited_by);
    CHECK(kept.limiting_joint == expected->limiting_joint);
    CHECK(kept.achieved_ratio == Approx(expected->achieved_ratio).margin(1e-9));
    CHECK(kept.manipulability == Approx(expected->manipulability).margin(1e-12));
    CHECK((kept.pose_error - expected->pose_error).norm() < 1e-12);
    CHECK((kept.twist_achieved - expected->twist_achieved).norm() < 1e-9);
    limited += kept.limited_by != duet::StepLimit::none;
  }
  CHECK(limited > 50);
  CHECK(limited < 200);
  const duet::ResolvedRateResult<Eigen::Dynamic> before = kept;
  Eigen::VectorXd q_nan = Eigen::VectorXd::Zero(7);
  q_nan[5] = std::numeric_limits<double>::quiet_NaN();
  const auto rejected = kept_rrmc.step(q_nan, Eigen::Isometry3d::Identity(), kept);
  REQUIRE_FALSE(rejected);
  CHECK(rejected.error().what() == "q[5]: not finite");
  CHECK(kept.qd == before.qd);
  CHECK(kept.limited_by == before.limited_by);
  CHECK(kept.pose_error == before.pose_error);
}

// --- issue 9, items 9 and 12: no NaN reported as success, validated config, no temporaries ---

static_assert(!std::is_constructible_v<duet::ResolvedRate<7>, duet::Chain<7>&&>);
static_assert(!std::is_constructible_v<duet::ResolvedRate<7>, duet::Chain<7>>);
static_assert(std::is_constructible_v<duet::ResolvedRate<7>, const duet::Chain<7>&>);
static_assert(!std::is_constructible_v<duet::ResolvedRate<7>, const duet::Chain<7>&, duet::ResolvedRateConfig>);
template <class C>
concept rrmc_creatable_from =
    requires(C&& chain) { duet::ResolvedRate<7>::create(std::forward<C>(chain), duet::ResolvedRateConfig{}); };
static_assert(!rrmc_creatable_from<duet::Chain<7>>);
static_assert(!rrmc_creatable_from<const duet::Chain<7>>);
static_assert(rrmc_creatable_from<const duet::Chain<7>&>);

TEST_CASE("ResolvedRate::create refuses a bad config, naming the field", "[rrmc][config]") {
  const auto chain = gen3();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  struct Case {
    std::function<void(duet::ResolvedRateConfig&)> change;
    const char* what;
  };
  const std::vector<Case> cases = {
      {[&](auto& c) { c.linear_gain = nan; }, "linear_gain: not finite"},
      {[&](auto& c) { c.angular_gain = nan; }, "angular_gain: not finite"},
      {[](auto& c) { c.linear_gain = -1.0; }, "linear_gain: out of range"},
      {[](auto& c) { c.angular_gain = 1e300; }, "angular_gain: out of range"},
      {[](auto& c) { c.max_linear_speed = 0.0; }, "max_linear_speed: out of range"},
      {[&](auto& c) { c.max_angular_speed = inf; }, "max_angular_speed: not finite"},
      {[](auto& c) { c.damping = 0.0; }, "damping: out of range"},
      {[&](auto& c) { c.damping = nan; }, "damping: not finite"},
      {[](auto& c) { c.manipulability_threshold = -1e-3; }, "manipulability_threshold: out of range"},
      {[&](auto& c) { c.max_singularity_damping = nan; }, "max_singularity_damping: not finite"},
      // pi = ps: the damper's (d − ps) / (pi − ps) divides by zero.
      {[](auto& c) { c.limit_stop_distance = c.limit_influence_distance; }, "limit_influence_distance: out of range"},
      {[](auto& c) { c.limit_influence_distance = 0.01; }, "limit_influence_distance: out of range"},  // below ps
      {[](auto& c) { c.limit_stop_distance = -0.01; }, "limit_stop_distance: out of range"},
      {[&](auto& c) { c.limit_influence_distance = nan; }, "limit_influence_distance: not finite"},
      {[&](auto& c) { c.limit_damper_gain = nan; }, "limit_damper_gain: not finite"},
      {[](auto& c) { c.limit_damper_gain = -1.0; }, "limit_damper_gain: out of range"},
      {[](auto& c) { c.velocity_scale = 0.0; }, "velocity_scale: out of range"},
      {[&](auto& c) { c.velocity_scale = nan; }, "velocity_scale: not finite"},
      {[](auto& c) { c.characteristic_length = 0.0; }, "characteristic_length: out of range"},
  };
  for (const Case& c : cases) {
    duet::ResolvedRateConfig config;
    c.change(config);
    CAPTURE(c.what);
    auto rrmc = duet::ResolvedRate<7>::create(chain, config);
    REQUIRE_FALSE(rrmc);
    CHECK(rrmc.error().what() == c.what);
  }
  CHECK(duet::ResolvedRate<7>::create(chain, duet::ResolvedRateConfig{}));
  duet::ResolvedRateConfig edges;  // meaningful edges: no gain, no damper zone to speak of
  edges.linear_gain = edges.angular_gain = 0.0;
  edges.limit_stop_distance = 0.0;
  edges.limit_influence_distance = 1e-9;
  edges.manipulability_threshold = 0.0;
  CHECK(duet::ResolvedRate<7>::create(chain, edges));
}

TEST_CASE("RRMC never returns a non-finite velocity as a success, for any target size", "[rrmc][errors]") {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  duet::ResolvedRate<7> rrmc(chain);
  std::uniform_real_distribution<double> exponent(-3.0, 308.0), unit(-1.0, 1.0);
  int stepped = 0, refused = 0;
  for (int t = 0; t < 4000; ++t) {
    Gen3Vector q;
    duet::detail::random_configuration(chain, rng, q);
    Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
    target.linear() = Eigen::AngleAxisd(M_PI * unit(rng), Eigen::Vector3d(unit(rng), unit(rng), unit(rng)).normalized())
                          .toRotationMatrix();
    target.translation() = Eigen::Vector3d(unit(rng), unit(rng), unit(rng)) * std::pow(10.0, exponent(rng));
    if (t == 0) target.translation() << 9e307, 0.0, 0.0;  // the case
    CAPTURE(t, target.translation().transpose());
    auto step = rrmc.step(q, target);
    if (!step) {
      // Beyond 1e6 m is garbage, not a goal: a typed refusal.
      CHECK(step.error().what() == "base_T_target: out of range");
      CHECK(target.translation().cwiseAbs().maxCoeff() > duet::max_position_magnitude);
      ++refused;
      continue;
    }
    ++stepped;
    REQUIRE(step->qd.allFinite());
    for (int i = 0; i < 7; ++i) CHECK(std::abs(step->qd[i]) <= chain.qd_max()[i] * (1 + 1e-12));
    CHECK(step->twist_commanded.head<3>().norm() <= rrmc.config().max_linear_speed * (1 + 1e-12));
    CHECK(std::isfinite(step->achieved_ratio));
  }
  CHECK(stepped > 50);
  CHECK(refused > 3000);
  // Joint positions beyond 1e6 rad (many turns of a continuous joint) likewise.
  Gen3Vector q = Gen3Vector::Zero();
  q[2] = 3e6;
  auto step = rrmc.step(q, Eigen::Isometry3d::Identity());
  REQUIRE_FALSE(step);
  CHECK(step.error().what() == "q[2]: out of range");
}
