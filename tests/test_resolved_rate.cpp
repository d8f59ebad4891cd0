// The resolved-rate step: monotone convergence on reachable targets,
// velocity limits on every step, the joint-limit damper, singularities,
// direction-keeping saturation, feedback on unreachable targets, bad input.

#include <random>

#include <catch2/catch.hpp>

#include <duet/duet.hpp>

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

}  // namespace

TEST_CASE("RRMC closes the error monotonically within the velocity limits", "[rrmc]") {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  duet::ResolvedRate<7> rrmc(chain);
  int converged = 0;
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
    for (int k = 0; k < 4000; ++k) {
      auto step = rrmc.step(q, target);
      REQUIRE(step);
      last = step->limited_by;
      const double error = weighted_error(step->pose_error);
      CHECK(error <= previous + 1e-12);
      previous = error;
      for (int i = 0; i < 7; ++i) CHECK(std::abs(step->qd[i]) <= chain.qd_max()[i] * (1 + 1e-12));
      q += step->qd * dt;
    }
    if (previous < 1e-6) ++converged;
    else WARN("not converged: t " << t << " error " << previous << " limited by " << int(last) << " q " << q.transpose());
  }
  // Paths that run into a singularity slow down there (the damping trades
  // tracking for bounded speed), so not every one closes within 4 s.
  CHECK(converged >= 32);
}

TEST_CASE("RRMC stops a joint before its limit", "[rrmc][limits]") {
  const auto chain = gen3();
  duet::ResolvedRateConfig config;
  duet::ResolvedRate<7> rrmc(chain, config);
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
  duet::ResolvedRate<7> unlimited(chain, fast);
  duet::ResolvedRate<7> limited(chain, slow);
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
    // The ratio is clamped at 1, which the unlimited step may just exceed.
    CHECK(b->achieved_ratio == Approx(factor * a->achieved_ratio).epsilon(1e-3));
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
