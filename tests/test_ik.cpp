// Position IK (Levenberg–Marquardt): every converged solution checked by an
// independent FK (KDL) and against the limits, on the Gen3 and on seeded
// random chains; near-singular and unreachable targets; bad input.

#include <chrono>
#include <functional>
#include <limits>
#include <random>
#include <type_traits>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/duet.hpp>

#include "support/kdl_oracle.hpp"
#include "support/paths.hpp"
#include "support/random_chain.hpp"
#include "support/seed.hpp"

namespace {

using Gen3Vector = duet::Gen3Chain::JointVector;

/// Tests check behaviour, not speed: a deadline far away, so that a slow
/// (sanitizer) build converges as often as a release one.
duet::IkConfig untimed() {
  duet::IkConfig config;
  config.timeout = std::chrono::seconds(10);
  return config;
}

duet::Gen3Chain gen3() {
  auto chain = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  return *chain;
}

/// A reachable target (FK of a uniform sample) and an independent seed.
struct Problem {
  Eigen::Isometry3d base_T_target;
  Gen3Vector q_target;
  Gen3Vector q_seed;
};
Problem random_problem(const duet::Gen3Chain& chain, duet::Gen3Data& data, std::mt19937_64& rng) {
  Problem p;
  duet::detail::random_configuration(chain, rng, p.q_target);
  duet::detail::random_configuration(chain, rng, p.q_seed);
  duet::forward_kinematics(chain, data, p.q_target);
  p.base_T_target = data.base_T_tool;
  return p;
}

/// A converged result is within tolerance by KDL's FK and within limits.
template <int N>
void check_solution(const duet::Chain<N>& chain, KDL::ChainFkSolverPos_recursive& kdl_fk,
                    const Eigen::Isometry3d& target, const duet::IkResult<N>& result) {
  const Eigen::VectorXd q = result.q;
  KDL::Frame reached;
  REQUIRE(kdl_fk.JntToCart(duet::test::to_kdl(q), reached) >= 0);
  const Eigen::Isometry3d base_T_reached = duet::test::to_eigen(reached);
  CHECK((base_T_reached.translation() - target.translation()).norm() <= 1.01e-6);
  CHECK(Eigen::AngleAxisd(base_T_reached.linear().transpose() * target.linear()).angle() <= 1.01e-6);
  for (int i = 0; i < chain.dofs(); ++i) {
    CHECK(q[i] >= chain.q_min()[i]);
    CHECK(q[i] <= chain.q_max()[i]);
  }
}

template <class Damping>
void solve_random_gen3_targets(const char* name) {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  const KDL::Chain kdl = duet::test::kdl_chain_from_file(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  KDL::ChainFkSolverPos_recursive kdl_fk(kdl);
  auto ik = duet::LevenbergMarquardt<7, Damping>::create(chain, untimed()).value();
  duet::Gen3Data data(chain);
  int converged = 0;
  const int targets = 500;
  for (int t = 0; t < targets; ++t) {
    const Problem p = random_problem(chain, data, rng);
    CAPTURE(name, t, p.q_target.transpose(), p.q_seed.transpose());
    auto result = ik.solve(p.base_T_target, p.q_seed);
    REQUIRE(result);
    if (!result->converged()) continue;
    ++converged;
    check_solution(chain, kdl_fk, p.base_T_target, *result);
    // Continuous joints come back within half a turn of the seed.
    for (int i : {0, 2, 4, 6}) CHECK(std::abs(result->q[i] - p.q_seed[i]) <= M_PI + 1e-12);
  }
  INFO(name << ": " << converged << " of " << targets);
  CHECK(converged >= targets - 1);
}

}  // namespace

TEST_CASE("IK converges on random Gen3 targets with every damping policy", "[ik]") {
  solve_random_gen3_targets<duet::damping::Sugihara>("sugihara");
  solve_random_gen3_targets<duet::damping::Chan>("chan");
  solve_random_gen3_targets<duet::damping::Wampler>("wampler");
  solve_random_gen3_targets<duet::damping::Adaptive>("adaptive");
}

TEST_CASE("IK converges on seeded random chains with asymmetric limits", "[ik][random]") {
  std::mt19937_64 rng(duet::test::seed());
  int converged = 0;
  int attempts = 0;
  for (int c = 0; c < 60; ++c) {
    const auto random = duet::test::random_chain(rng);
    CAPTURE(c, random.urdf);
    auto chain = duet::UrdfDescription::from_string(random.urdf)->chain(random.base, random.tip);
    REQUIRE(chain);
    const KDL::Chain kdl = duet::test::kdl_chain_from_string(random.urdf, random.base, random.tip);
    KDL::ChainFkSolverPos_recursive kdl_fk(kdl);
    auto ik = duet::LevenbergMarquardt<Eigen::Dynamic>::create(*chain, untimed()).value();
    duet::DynamicData data(*chain);
    for (int t = 0; t < 10; ++t) {
      const Eigen::VectorXd q_target = duet::test::random_configuration(*chain, rng);
      const Eigen::VectorXd q_seed = duet::test::random_configuration(*chain, rng);
      duet::forward_kinematics(*chain, data, q_target);
      auto result = ik.solve(data.base_T_tool, q_seed);
      REQUIRE(result);
      ++attempts;
      if (!result->converged()) continue;
      ++converged;
      check_solution(*chain, kdl_fk, data.base_T_tool, *result);
    }
  }
  INFO(converged << " of " << attempts);
  CHECK(converged >= attempts * 99 / 100);
}

TEST_CASE("IK near singularities stays finite and converges", "[ik][singular]") {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  const KDL::Chain kdl = duet::test::kdl_chain_from_file(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  KDL::ChainFkSolverPos_recursive kdl_fk(kdl);
  auto ik = duet::LevenbergMarquardt<7>::create(chain, untimed()).value();
  duet::Gen3Data data(chain);
  std::uniform_real_distribution<double> small(-0.03, 0.03);
  int converged = 0;
  for (int t = 0; t < 200; ++t) {
    Gen3Vector q_target;
    duet::detail::random_configuration(chain, rng, q_target);
    // Elbow stretched (joint 4 ≈ 0) and/or wrist aligned (joint 6 ≈ 0).
    if (t % 3 != 1) q_target[3] = small(rng);
    if (t % 3 != 0) q_target[5] = small(rng);
    Gen3Vector q_seed;
    duet::detail::random_configuration(chain, rng, q_seed);
    duet::forward_kinematics(chain, data, q_target);
    CAPTURE(t, q_target.transpose());
    auto result = ik.solve(data.base_T_tool, q_seed);
    REQUIRE(result);
    CHECK(result->q.allFinite());
    if (!result->converged()) continue;
    ++converged;
    check_solution(chain, kdl_fk, data.base_T_tool, *result);
  }
  // Convergence at singular solutions is slow (the last digits come
  // linearly), so a few may run out of the 5 ms.
  CHECK(converged >= 196);
}

TEST_CASE("An unreachable target yields the nearest pose and says so", "[ik][unreachable]") {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  duet::IkConfig config = untimed();
  config.weights << 1, 1, 1, 0, 0, 0;  // position only: the nearest point has a simple oracle
  config.max_attempts = 20;
  auto ik = duet::LevenbergMarquardt<7>::create(chain, config).value();
  duet::Gen3Data data(chain);
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(1.5, 0.2, 0.4), Eigen::Vector3d(-0.3, 1.2, 1.5)}) {
    Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
    target.translation() = p;
    auto result = ik.solve(target, Gen3Vector::Zero());
    REQUIRE(result);
    CHECK_FALSE(result->converged());
    CHECK(result->status == duet::IkStatus::unreachable);
    CHECK(result->q.allFinite());
    // Brute force: the closest of 200 000 random configurations.
    double brute = std::numeric_limits<double>::infinity();
    for (int s = 0; s < 200000; ++s) {
      Gen3Vector q;
      duet::detail::random_configuration(chain, rng, q);
      duet::forward_kinematics(chain, data, q);
      brute = std::min(brute, (data.base_T_tool.translation() - p).norm());
    }
    duet::forward_kinematics(chain, data, result->q);
    const double reached = (data.base_T_tool.translation() - p).norm();
    CAPTURE(p.transpose(), reached, brute);
    CHECK(reached == Approx(result->position_error).margin(1e-12));
    CHECK(reached <= brute + 1e-6);
    CHECK(reached >= brute - 0.02);  // the samples are dense enough to be close
  }
}

TEST_CASE("A full-pose target beyond the reach is declared unreachable quickly", "[ik][unreachable]") {
  const auto chain = gen3();
  // Untimed: "quickly" is counted in restarts, never in a deadline that a
  // sanitized build on a loaded machine can miss.
  auto ik = duet::LevenbergMarquardt<7>::create(chain, untimed()).value();
  // The Gen3 with its gripper: about 1.03 m from joint 1 fully stretched up.
  duet::Gen3Data data(chain);
  duet::forward_kinematics(chain, data, Gen3Vector::Zero());
  const double stretched = (data.base_T_tool.translation() - chain.prev_T_joint(0).translation()).norm();
  CHECK(chain.reach() >= stretched);
  CHECK(chain.reach() < stretched + 0.05);  // the offsets are nearly collinear when stretched
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.translation() << 3.0, 0.0, 0.0;
  auto result = ik.solve(target, Gen3Vector::Zero());
  REQUIRE(result);
  CHECK(result->status == duet::IkStatus::unreachable);
  CHECK(result->restarts < 8);
  CHECK(result->q.allFinite());
  // No pose is closer than the reach allows.
  CHECK(result->position_error >= (target.translation() - chain.prev_T_joint(0).translation()).norm() - chain.reach());
}

TEST_CASE("IK collects several solutions and keeps the closest to the seed", "[ik]") {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  duet::IkConfig several = untimed();
  several.solutions_to_compare = 6;
  auto first_found = duet::LevenbergMarquardt<7>::create(chain, untimed()).value();
  auto closest = duet::LevenbergMarquardt<7>::create(chain, several).value();
  duet::Gen3Data data(chain);
  double total_first = 0, total_closest = 0;
  for (int t = 0; t < 100; ++t) {
    const Problem p = random_problem(chain, data, rng);
    auto a = first_found.solve(p.base_T_target, p.q_seed);
    auto b = closest.solve(p.base_T_target, p.q_seed);
    REQUIRE((a && b && a->converged() && b->converged()));
    // The same generator finds the same first solution, so the closest of
    // several is never farther.
    CHECK((b->q - p.q_seed).norm() <= (a->q - p.q_seed).norm() + 1e-9);
    total_first += (a->q - p.q_seed).norm();
    total_closest += (b->q - p.q_seed).norm();
  }
  CHECK(total_closest < total_first);
}

TEST_CASE("The joint-limit null-space term moves solutions towards mid-range", "[ik]") {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  duet::IkConfig centred = untimed();
  centred.joint_limit_null_space_gain = 2.0;
  auto plain = duet::LevenbergMarquardt<7>::create(chain, untimed()).value();
  auto with_term = duet::LevenbergMarquardt<7>::create(chain, centred).value();
  duet::Gen3Data data(chain);
  auto limit_cost = [&](const Gen3Vector& q) {
    double h = 0;
    for (int i : {1, 3, 5}) h += std::pow(q[i] / chain.q_max()[i], 2);
    return h;
  };
  double h_plain = 0, h_centred = 0;
  int both = 0;
  for (int t = 0; t < 200; ++t) {
    const Problem p = random_problem(chain, data, rng);
    auto a = plain.solve(p.base_T_target, p.q_seed);
    auto b = with_term.solve(p.base_T_target, p.q_seed);
    REQUIRE((a && b));
    CHECK(b->converged());
    if (!a->converged() || !b->converged()) continue;
    ++both;
    h_plain += limit_cost(a->q);
    h_centred += limit_cost(b->q);
  }
  INFO("mean limit cost plain " << h_plain / both << ", with the null-space term " << h_centred / both);
  CHECK(h_centred < 0.9 * h_plain);
}

TEST_CASE("IK stops at its deadline and says so", "[ik]") {
  const auto chain = gen3();
  duet::IkConfig config;
  config.timeout = std::chrono::nanoseconds(0);
  auto ik = duet::LevenbergMarquardt<7>::create(chain, config).value();
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.translation() << 0.4, 0.1, 0.5;
  auto result = ik.solve(target, Gen3Vector::Constant(0.3));
  REQUIRE(result);
  CHECK(result->status == duet::IkStatus::deadline);
  CHECK(result->iterations == 0);
  CHECK(result->q.allFinite());
}

TEST_CASE("IK rejects bad input with a typed error and does not solve", "[ik][errors]") {
  const auto chain = gen3();
  duet::LevenbergMarquardt<7> ik(chain);
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.translation() << 0.4, 0.1, 0.5;

  Eigen::Isometry3d nan_target = target;
  nan_target.translation().x() = std::numeric_limits<double>::quiet_NaN();
  auto nan = ik.solve(nan_target, Gen3Vector::Zero());
  REQUIRE_FALSE(nan);
  CHECK(nan.error().code == duet::InputErrorCode::not_finite);
  CHECK(std::string(nan.error().argument) == "base_T_target");

  Eigen::Isometry3d inf_target = target;
  inf_target.linear()(1, 1) = std::numeric_limits<double>::infinity();
  CHECK(ik.solve(inf_target, Gen3Vector::Zero()).error().code == duet::InputErrorCode::not_finite);

  Eigen::Isometry3d sheared = target;
  sheared.linear()(0, 1) = 0.2;
  CHECK(ik.solve(sheared, Gen3Vector::Zero()).error().code == duet::InputErrorCode::not_a_rotation);
  Eigen::Isometry3d mirrored = target;
  mirrored.linear() = -Eigen::Matrix3d::Identity();
  CHECK(ik.solve(mirrored, Gen3Vector::Zero()).error().code == duet::InputErrorCode::not_a_rotation);
  Eigen::Isometry3d scaled = target;
  scaled.linear() *= 1.01;
  CHECK(ik.solve(scaled, Gen3Vector::Zero()).error().code == duet::InputErrorCode::not_a_rotation);

  Gen3Vector nan_seed = Gen3Vector::Zero();
  nan_seed[4] = std::numeric_limits<double>::quiet_NaN();
  auto bad_seed = ik.solve(target, nan_seed);
  REQUIRE_FALSE(bad_seed);
  CHECK(bad_seed.error().what() == "q_seed[4]: not finite");

  auto dynamic = duet::load_chain(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(dynamic);
  duet::LevenbergMarquardt<Eigen::Dynamic> dynamic_ik(*dynamic);
  auto wrong_size = dynamic_ik.solve(target, Eigen::VectorXd::Zero(6));
  REQUIRE_FALSE(wrong_size);
  CHECK(wrong_size.error().code == duet::InputErrorCode::wrong_size);
}

TEST_CASE("A kept IK result is refilled from scratch on every solve, and kept as it was on error", "[ik][dynamic]") {
  std::mt19937_64 rng(duet::test::seed() + 7);
  const auto chain = gen3();
  auto dynamic = duet::load_chain(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(dynamic);
  auto fixed_ik = duet::LevenbergMarquardt<7>::create(chain, untimed()).value();               // the fixed-size code as the oracle
  auto fresh_ik = duet::LevenbergMarquardt<Eigen::Dynamic>::create(*dynamic, untimed()).value();  // the value-returning form
  auto kept_ik = duet::LevenbergMarquardt<Eigen::Dynamic>::create(*dynamic, untimed()).value();
  duet::Gen3Data data(chain);
  duet::IkResult<Eigen::Dynamic> kept;
  Eigen::Isometry3d unreachable = Eigen::Isometry3d::Identity();
  unreachable.translation() << 2.0, 0.0, 0.5;
  for (int k = 0; k < 40; ++k) {
    // Unreachable targets in between leave restarts and errors that the next solve must not inherit.
    const Problem problem = random_problem(chain, data, rng);
    const Eigen::Isometry3d& target = k % 4 == 3 ? unreachable : problem.base_T_target;
    const Eigen::VectorXd seed = problem.q_seed;
    const auto expected = fixed_ik.solve(target, problem.q_seed);
    const auto fresh = fresh_ik.solve(target, seed);
    REQUIRE(expected);
    REQUIRE(fresh);
    REQUIRE(kept_ik.solve(target, seed, kept));
    CAPTURE(k);
    CHECK(kept.status == fresh->status);
    CHECK(kept.iterations == fresh->iterations);
    CHECK(kept.restarts == fresh->restarts);
    CHECK(kept.q == fresh->q);
    CHECK(kept.position_error == fresh->position_error);
    CHECK(kept.rotation_error == fresh->rotation_error);
    CHECK(kept.status == expected->status);
    if (expected->converged()) CHECK((kept.q - expected->q).norm() < 1e-6);
  }
  const duet::IkResult<Eigen::Dynamic> before = kept;
  Eigen::VectorXd nan_seed = Eigen::VectorXd::Zero(7);
  nan_seed[1] = std::numeric_limits<double>::quiet_NaN();
  const auto rejected = kept_ik.solve(Eigen::Isometry3d::Identity(), nan_seed, kept);
  REQUIRE_FALSE(rejected);
  CHECK(rejected.error().what() == "q_seed[1]: not finite");
  CHECK(kept.q == before.q);
  CHECK(kept.status == before.status);
  CHECK(kept.iterations == before.iterations);
}

// --- issue 9, item 9 and 12: no success on garbage, validated config, no temporaries ---

// The solver keeps a pointer to its chain: a temporary chain is refused at
// compile time, and a config can only come in through create().
static_assert(!std::is_constructible_v<duet::LevenbergMarquardt<7>, duet::Chain<7>&&>);
static_assert(!std::is_constructible_v<duet::LevenbergMarquardt<7>, duet::Chain<7>>);
static_assert(std::is_constructible_v<duet::LevenbergMarquardt<7>, const duet::Chain<7>&>);
static_assert(!std::is_constructible_v<duet::LevenbergMarquardt<7>, const duet::Chain<7>&, duet::IkConfig>);
template <class C>
concept ik_creatable_from = requires(C&& chain) { duet::LevenbergMarquardt<7>::create(std::forward<C>(chain)); };
static_assert(!ik_creatable_from<duet::Chain<7>>);
static_assert(!ik_creatable_from<const duet::Chain<7>>);
static_assert(ik_creatable_from<const duet::Chain<7>&>);

TEST_CASE("IK never reports success for a seed of many turns: converged means KDL's FK of q meets the target",
          "[ik][seed]") {
  std::mt19937_64 rng(duet::test::seed());
  const auto chain = gen3();
  const KDL::Chain kdl = duet::test::kdl_chain_from_file(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  KDL::ChainFkSolverPos_recursive kdl_fk(kdl);
  auto ik = duet::LevenbergMarquardt<7>::create(chain, untimed()).value();
  duet::Gen3Data data(chain);
  int converged = 0, refused = 0;
  for (const double turns : {1e3, 1e5 + 0.3, 9.9e5, -9.9e5, 1.5e6, 1e12, 1e15, -1e15, 1e300}) {
    for (int t = 0; t < 5; ++t) {
      Problem p = random_problem(chain, data, rng);
      for (int i : {0, 2, 4, 6}) p.q_seed[i] += turns;  // continuous joints, many turns away
      CAPTURE(turns, t, p.q_seed.transpose());
      auto result = ik.solve(p.base_T_target, p.q_seed);
      if (std::abs(p.q_seed[0]) > duet::max_joint_magnitude) {
        // Beyond 1e6 rad a double cannot hold a micro-radian: refused, typed.
        REQUIRE_FALSE(result);
        CHECK(result.error().code == duet::InputErrorCode::out_of_range);
        CHECK(result.error().what() == "q_seed[0]: out of range");
        ++refused;
        continue;
      }
      REQUIRE(result);
      CHECK(result->converged());
      if (!result->converged()) continue;
      ++converged;
      check_solution(chain, kdl_fk, p.base_T_target, *result);  // the independent FK, at the returned q
      for (int i : {0, 2, 4, 6}) CHECK(std::abs(result->q[i] - p.q_seed[i]) <= M_PI + 1e-6);
    }
  }
  CHECK(converged == 20);
  CHECK(refused == 25);
}

TEST_CASE("An IK timeout of nanoseconds::max() is no deadline, and a deadline never overflows", "[ik][deadline]") {
  const auto chain = gen3();
  duet::Gen3Data data(chain);
  Gen3Vector q_target;
  q_target << 0.3, 0.5, -0.2, 1.2, 0.4, -0.7, 0.9;
  duet::forward_kinematics(chain, data, q_target);
  duet::IkConfig forever;
  forever.timeout = std::chrono::nanoseconds::max();
  auto ik = duet::LevenbergMarquardt<7>::create(chain, forever).value();
  auto result = ik.solve(data.base_T_tool, Gen3Vector::Zero());
  REQUIRE(result);
  CHECK(result->status == duet::IkStatus::converged);
  CHECK(result->iterations > 0);

  // A clock near the end of its range: now + 5 ms overflows unless it saturates.
  using Clock = duet::TestClock;
  Clock::set(Clock::time_point::max() - std::chrono::milliseconds(1));
  auto late = duet::LevenbergMarquardt<7, duet::damping::Sugihara, Clock>::create(chain).value();
  auto late_result = late.solve(data.base_T_tool, Gen3Vector::Zero());
  Clock::set(Clock::time_point{});
  REQUIRE(late_result);
  CHECK(late_result->status == duet::IkStatus::converged);

  using duet::detail::saturating_deadline;
  const auto max = Clock::time_point::max(), min = Clock::time_point::min();
  CHECK(saturating_deadline<Clock>(max - std::chrono::milliseconds(1), std::chrono::milliseconds(5)) == max);
  CHECK(saturating_deadline<Clock>(max, std::chrono::nanoseconds(1)) == max);
  CHECK(saturating_deadline<Clock>(min, std::chrono::nanoseconds::max()) == min + std::chrono::nanoseconds::max());
  CHECK(saturating_deadline<Clock>(Clock::time_point{}, std::chrono::hours::max()) == max);  // coarser unit
  CHECK(saturating_deadline<Clock>(Clock::time_point{}, std::chrono::milliseconds(-3)) == Clock::time_point{});
  CHECK(saturating_deadline<Clock>(Clock::time_point{}, std::chrono::milliseconds(3)) ==
        Clock::time_point{} + std::chrono::milliseconds(3));
}

TEST_CASE("IK targets beyond 1e6 m are refused, not solved", "[ik][errors]") {
  const auto chain = gen3();
  auto ik = duet::LevenbergMarquardt<7>::create(chain, untimed()).value();  // no deadline to miss when slow
  for (const double x : {9e307, 1.0000001e6, -1e12}) {
    Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
    target.translation() << 0.1, x, 0.2;
    auto result = ik.solve(target, Gen3Vector::Zero());
    REQUIRE_FALSE(result);
    CHECK(result.error().what() == "base_T_target: out of range");
  }
  Eigen::Isometry3d far = Eigen::Isometry3d::Identity();
  far.translation() << 1e6, 0.0, 0.0;  // far, but a number: the nearest pose, and "unreachable"
  auto result = ik.solve(far, Gen3Vector::Zero());
  REQUIRE(result);
  CHECK(result->status == duet::IkStatus::unreachable);
  CHECK(result->q.allFinite());
}

TEST_CASE("LevenbergMarquardt::create refuses a bad config or damping, naming the field", "[ik][config]") {
  const auto chain = gen3();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  struct Case {
    std::function<void(duet::IkConfig&)> change;
    const char* what;
  };
  const std::vector<Case> cases = {
      {[&](duet::IkConfig& c) { c.position_tolerance = nan; }, "position_tolerance: not finite"},
      {[](duet::IkConfig& c) { c.position_tolerance = 0.0; }, "position_tolerance: out of range"},
      {[](duet::IkConfig& c) { c.rotation_tolerance = -1e-6; }, "rotation_tolerance: out of range"},
      {[](duet::IkConfig& c) { c.rotation_tolerance = std::numeric_limits<double>::infinity(); },
       "rotation_tolerance: not finite"},
      {[&](duet::IkConfig& c) { c.weights[3] = nan; }, "weights[3]: not finite"},
      {[](duet::IkConfig& c) { c.weights[1] = -1.0; }, "weights[1]: out of range"},
      {[](duet::IkConfig& c) { c.weights.setZero(); }, "weights: out of range"},
      {[](duet::IkConfig& c) { c.max_iterations_per_attempt = 0; }, "max_iterations_per_attempt: out of range"},
      {[](duet::IkConfig& c) { c.max_attempts = -3; }, "max_attempts: out of range"},
      {[](duet::IkConfig& c) { c.max_attempts = 1'000'000; c.max_iterations_per_attempt = 1000; },
       "max_attempts: out of range"},  // 1e9 iterations: the counters would overflow
      {[](duet::IkConfig& c) { c.attempts_when_out_of_reach = 0; }, "attempts_when_out_of_reach: out of range"},
      {[](duet::IkConfig& c) { c.timeout = std::chrono::milliseconds(-1); }, "timeout: out of range"},
      {[](duet::IkConfig& c) { c.solutions_to_compare = 0; }, "solutions_to_compare: out of range"},
      {[](duet::IkConfig& c) { c.solutions_to_compare = c.max_attempts + 1; }, "solutions_to_compare: out of range"},
      {[&](duet::IkConfig& c) { c.joint_limit_null_space_gain = nan; }, "joint_limit_null_space_gain: not finite"},
      {[](duet::IkConfig& c) { c.joint_limit_null_space_gain = -0.5; }, "joint_limit_null_space_gain: out of range"},
  };
  for (const Case& c : cases) {
    duet::IkConfig config;
    c.change(config);
    auto ik = duet::LevenbergMarquardt<7>::create(chain, config);
    CAPTURE(c.what);
    REQUIRE_FALSE(ik);
    CHECK(ik.error().what() == c.what);
  }
  CHECK(duet::LevenbergMarquardt<7, duet::damping::Sugihara>::create(chain, {}, {nan}).error().what() ==
        "damping: not finite");
  CHECK(duet::LevenbergMarquardt<7, duet::damping::Wampler>::create(chain, {}, {-1e-5}).error().what() ==
        "damping: out of range");
  CHECK(duet::LevenbergMarquardt<7, duet::damping::Chan>::create(chain, {}, {nan}).error().code ==
        duet::InputErrorCode::not_finite);
  duet::damping::Adaptive bad_tau;
  bad_tau.tau = nan;
  CHECK(duet::LevenbergMarquardt<7, duet::damping::Adaptive>::create(chain, {}, bad_tau).error().what() ==
        "damping: not finite");
  // The defaults, the edges that are still meaningful, and every built-in policy pass.
  duet::IkConfig edges;
  edges.timeout = std::chrono::nanoseconds::zero();
  edges.weights << 1, 1, 1, 0, 0, 0;
  edges.solutions_to_compare = edges.max_attempts;
  CHECK(duet::LevenbergMarquardt<7>::create(chain, edges));
  CHECK(duet::LevenbergMarquardt<7, duet::damping::Wampler>::create(chain));
  CHECK(duet::LevenbergMarquardt<7, duet::damping::Chan>::create(chain));
  CHECK(duet::LevenbergMarquardt<7, duet::damping::Adaptive>::create(chain));
}
