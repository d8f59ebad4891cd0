// Self-collision: the collision model of the dual-arm robot, duet's exact
// distances against closed-form geometry and converged searches, and the
// velocity damper with its ds_min guarantee and joint-limit bounds, driven
// by a naive operator who steers the arms straight at each other and into
// the torso.

#include <array>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>

#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <duet/collision/distance.hpp>
#include <duet/ik/detail/joint_space.hpp>
#include <duet/ik/resolved_rate.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/penalties/self_collision.hpp>

#include "support/closed_form_distance.hpp"
#include "support/dual_arm_robot.hpp"
#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {
using Vector7 = Eigen::Matrix<double, 7, 1>;
using Vector14 = Eigen::Matrix<double, 14, 1>;

struct Robot : duet::test::DualArmRobot {
  duet::CollisionData data = *duet::CollisionData::create(model, 10.0);
  duet::KinematicsData<7> left{arms.left}, right{arms.right};

  /// One pass, culling at `influence` [m] (the data is rebuilt when it changes).
  bool pass(const Vector7& ql, const Vector7& qr, double influence) {
    if (data.influence_distance() != influence) data = *duet::CollisionData::create(model, influence);
    duet::forward_kinematics(arms.left, left, ql);
    duet::update_link_frames(arms.left, left);
    duet::forward_kinematics(arms.right, right, qr);
    duet::update_link_frames(arms.right, right);
    duet::place_geometries(model, data, arms, left, right);
    return duet::compute_distances(model, data);
  }
  /// The tool position [m] in the root frame at q.
  Eigen::Vector3d tool_in_root(bool is_left, const Vector7& q) const {
    duet::KinematicsData<7> kin(is_left ? arms.left : arms.right);
    duet::forward_kinematics(is_left ? arms.left : arms.right, kin, q);
    return (is_left ? arms.root_T_left_base : arms.root_T_right_base) * kin.base_T_tool.translation();
  }
  /// Capsule segment ends in the root frame.
  std::pair<Eigen::Vector3d, Eigen::Vector3d> segment(int g) const {
    const auto& T = data.root_T_shape[static_cast<std::size_t>(g)];
    const double half = model.geometries()[static_cast<std::size_t>(g)].shape.length / 2;
    return {T * Eigen::Vector3d(0, 0, -half), T * Eigen::Vector3d(0, 0, half)};
  }
};

Robot& robot() {
  static Robot r;
  return r;
}

/// Both arms reaching forward, tools in front of the torso: the start of
/// every drive towards each other.
void arms_forward(Vector7& ql, Vector7& qr) {
  ql << 0.6, 0.8, 0.0, 1.6, 0.0, 0.6, 0.0;
  qr << -0.6, 0.8, 0.0, 1.6, 0.0, 0.6, 0.0;
}

/// From arms forward, each tool's goal is the other tool's start.
struct HeadOn {
  Vector7 ql, qr;
  Eigen::Vector3d left_goal, right_goal;
};
HeadOn head_on(Robot& r) {
  HeadOn h;
  arms_forward(h.ql, h.qr);
  REQUIRE(r.pass(h.ql, h.qr, 10.0));  // the start is free of collisions
  h.left_goal = r.tool_in_root(false, h.qr);
  h.right_goal = r.tool_in_root(true, h.ql);
  return h;
}
}  // namespace

TEST_CASE("Collision model: primitives, pairs, allowed list, typed errors", "[collision]") {
  Robot& r = robot();
  const auto& geometries = r.model.geometries();
  CHECK(geometries.size() == 21);  // base, two torso boxes, nine per arm
  int capsules = 0;
  for (const auto& g : geometries) capsules += g.shape.type == duet::ShapeType::capsule;
  CHECK(capsules == 18);
  REQUIRE(r.allowed.size() > 10);
  for (const auto& pair : r.model.pairs()) {
    const auto& a = geometries[static_cast<std::size_t>(pair.a)];
    const auto& b = geometries[static_cast<std::size_t>(pair.b)];
    CAPTURE(r.model.describe(pair));
    CHECK_FALSE(r.allowed.allowed(a.link, b.link));
    if (a.carrier == b.carrier) CHECK(std::abs(a.joint - b.joint) >= 2);  // adjacent links are not pairs
    CHECK((a.joint >= 0 || b.joint >= 0));                                 // something moves
  }
  // Every arm–arm pair that the SRDF does not allow is checked.
  int cross = 0;
  for (const auto& pair : r.model.pairs())
    cross += geometries[static_cast<std::size_t>(pair.a)].carrier != geometries[static_cast<std::size_t>(pair.b)].carrier &&
             geometries[static_cast<std::size_t>(pair.a)].carrier != duet::Carrier::root;
  CHECK(cross > 60);

  // A mesh is refused, naming the link.
  const std::string mesh = R"(<robot name="m"><link name="a"/><link name="b"><collision><geometry>
      <mesh filename="b.stl"/></geometry></collision></link>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
      <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>)";
  const auto description = duet::UrdfDescription::from_string(mesh);
  REQUIRE(description);
  duet::DualArmModel<1> arms{*description->chain<1>("a", "b"), *description->chain<1>("a", "b"), "a",
                             Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity()};
  const auto refused = duet::CollisionModel::build(*description, arms);
  REQUIRE_FALSE(refused);
  CHECK(refused.error().code == duet::ModelErrorCode::unsupported_geometry);
  CHECK_THAT(refused.error().what(), Catch::Contains("link 'b' <collision>"));
  CHECK(duet::AllowedCollisions::from_srdf("/nonexistent.srdf").error().code == duet::ModelErrorCode::file_not_found);
}

TEST_CASE("Exact distances: every shape pair agrees with a converged reference and is never above it",
          "[collision][exact]") {
  const auto seed = duet::test::seed();
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const auto random_shape = [&](duet::ShapeType type) {
    duet::CollisionShape shape;
    shape.type = type;
    shape.radius = 0.02 + 0.05 * std::abs(u(rng));
    shape.length = type == duet::ShapeType::capsule ? 0.3 * std::abs(u(rng)) : 0.0;
    shape.box_size = Eigen::Vector3d(0.02 + 0.4 * std::abs(u(rng)), 0.02 + 0.4 * std::abs(u(rng)),
                                     0.02 + 0.4 * std::abs(u(rng)));
    return shape;
  };
  const duet::ShapeType types[] = {duet::ShapeType::sphere, duet::ShapeType::capsule, duet::ShapeType::box};
  int compared[3][3] = {}, overlapping = 0;
  double worst_over = 0, worst_under = 0, worst_points = 0;
  for (int trial = 0; trial < 1800; ++trial) {
    const duet::ShapeType ta = types[trial % 3], tb = types[(trial / 3) % 3];
    if (ta == duet::ShapeType::box && tb == duet::ShapeType::box && trial % 4 != 0) continue;  // a slow oracle
    const duet::CollisionShape a = random_shape(ta), b = random_shape(tb);
    Eigen::Isometry3d Ta = Eigen::Isometry3d::Identity(), Tb = Eigen::Isometry3d::Identity();
    Tb.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    // A third of the trials aligned with the other shape's axes, side by
    // side: the near-parallel cases where FCL's GJK stops early.
    Ta.linear() = trial % 3 == 0 ? Eigen::Matrix3d(Tb.linear() * Eigen::AngleAxisd(1e-4 * u(rng), Eigen::Vector3d::UnitX()))
                                 : Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    Ta.translation() = 0.4 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    Tb.translation() = 0.4 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    const double expected = duet::test::shape_distance_closed_form(a, Ta, b, Tb);
    for (const bool swapped : {false, true}) {
      const duet::ShapeDistance d = swapped ? duet::shape_distance(b, Tb, a, Ta) : duet::shape_distance(a, Ta, b, Tb);
      CAPTURE(seed, trial, swapped, static_cast<int>(ta), static_cast<int>(tb), expected, d.distance);
      REQUIRE(std::isfinite(d.distance));
      if (expected < -1e-9) {
        CHECK(d.distance <= 0.0);  // overlaps are never reported apart
        ++overlapping;
        continue;
      }
      if (expected <= 1e-9) continue;
      worst_over = std::max(worst_over, d.distance - expected);
      worst_under = std::max(worst_under, expected - d.distance);
      // The points are as far apart as the distance, along the normal.
      worst_points = std::max({worst_points, std::abs((d.point_b - d.point_a).norm() - d.distance),
                               std::abs((d.point_b - d.point_a).dot(d.normal) - d.distance)});
      ++compared[static_cast<int>(ta)][static_cast<int>(tb)];
    }
  }
  INFO("seed " << seed << ": worst over-estimate " << worst_over << " m, under-estimate " << worst_under
               << " m, point error " << worst_points << " m, " << overlapping << " overlapping");
  for (int x = 0; x < 3; ++x)
    for (int y = 0; y < 3; ++y) {
      CAPTURE(x, y);
      CHECK(compared[x][y] > 40);
    }
  CHECK(overlapping > 40);
  CHECK(worst_over <= 1e-12);  // never above: the unsafe direction
  CHECK(worst_under <= 1e-9);  // and tight
  CHECK(worst_points <= 1e-9);
}

TEST_CASE("Dual-arm pass: closed-form capsule distances, continuity, symmetric normals", "[collision]") {
  Robot& r = robot();
  const auto seed = duet::test::seed() + 1;
  std::mt19937_64 rng(seed);
  Vector7 ql, qr;
  int compared = 0;
  for (int trial = 0; trial < 300; ++trial) {
    duet::detail::random_configuration(r.arms.left, rng, ql);
    duet::detail::random_configuration(r.arms.right, rng, qr);
    (void)r.pass(ql, qr, 10.0);  // every pair queried
    CHECK(r.data.near_pairs == static_cast<int>(r.model.pairs().size()));
    for (std::size_t p = 0; p < r.model.pairs().size(); ++p) {
      const auto& pair = r.model.pairs()[p];
      const auto& ga = r.model.geometries()[static_cast<std::size_t>(pair.a)];
      const auto& gb = r.model.geometries()[static_cast<std::size_t>(pair.b)];
      const auto& pd = r.data.pairs[p];
      if (pd.status == duet::PairStatus::near) {
        CHECK(std::abs(pd.normal.norm() - 1.0) < 1e-12);
        CHECK((pd.point_b - pd.point_a).dot(pd.normal) == Approx(pd.distance).margin(1e-6));
      }
      if (ga.shape.type != duet::ShapeType::capsule || gb.shape.type != duet::ShapeType::capsule) continue;
      const auto [a0, a1] = r.segment(pair.a);
      const auto [b0, b1] = r.segment(pair.b);
      const double expected = duet::test::segment_segment_distance(a0, a1, b0, b1) - ga.shape.radius - gb.shape.radius;
      CAPTURE(seed, trial, r.model.describe(pair), expected, pd.distance);
      if (expected > 1e-4) {
        CHECK(pd.status == duet::PairStatus::near);
        CHECK(std::abs(pd.distance - expected) < 1e-6);
        ++compared;
      } else if (expected < -1e-4) {
        CHECK(pd.collides());
      }
    }
  }
  CHECK(compared > 10000);

  // Along a smooth motion, distances change no faster than the links move:
  // |Δd| ≤ 2 · (largest lever arm) · |Δq|∞ per step, here 2 · 1.5 m.
  duet::detail::random_configuration(r.arms.left, rng, ql);
  duet::detail::random_configuration(r.arms.right, rng, qr);
  Vector7 dql = Vector7::Random() * 1e-3, dqr = Vector7::Random() * 1e-3;
  (void)r.pass(ql, qr, 10.0);
  std::vector<double> previous;
  for (const auto& pd : r.data.pairs) previous.push_back(pd.collides() ? std::nan("") : pd.distance);
  double worst_jump = 0;
  for (int k = 0; k < 1000; ++k) {
    ql += dql;
    qr += dqr;
    (void)r.pass(ql, qr, 10.0);
    for (std::size_t p = 0; p < previous.size(); ++p) {
      const double now = r.data.pairs[p].collides() ? std::nan("") : r.data.pairs[p].distance;
      if (std::isfinite(now) && std::isfinite(previous[p]))
        worst_jump = std::max(worst_jump, std::abs(now - previous[p]));
      previous[p] = now;
    }
  }
  CHECK(worst_jump <= 2 * 1.5 * 1e-3);
}

TEST_CASE("Dual-arm pass: culling never hides a near pair, NaN poses collide", "[collision]") {
  Robot& r = robot();
  std::mt19937_64 rng(duet::test::seed() + 2);
  Vector7 ql, qr;
  const double influence = 0.12;
  for (int trial = 0; trial < 300; ++trial) {
    duet::detail::random_configuration(r.arms.left, rng, ql);
    duet::detail::random_configuration(r.arms.right, rng, qr);
    (void)r.pass(ql, qr, 10.0);
    const auto all = r.data.pairs;
    (void)r.pass(ql, qr, influence);
    for (std::size_t p = 0; p < all.size(); ++p) {
      if (r.data.pairs[p].status != duet::PairStatus::far) continue;
      CHECK(all[p].distance > influence);                           // culled only when truly far
      CHECK(r.data.pairs[p].distance <= all[p].distance + 1e-9);   // a lower bound
    }
  }
  ql.setZero();
  qr.setZero();
  ql[2] = std::nan("");
  CHECK_FALSE(r.pass(ql, qr, influence));
  CHECK(r.data.colliding_pairs > 0);
}

TEST_CASE("Dual-arm pass: a non-finite pose or size counts as a collision, and the damper stops",
          "[collision]") {
  Robot& r = robot();
  Vector7 ql, qr;
  arms_forward(ql, qr);
  REQUIRE(r.pass(ql, qr, 10.0));  // every pair queried, none colliding
  const std::size_t p = static_cast<std::size_t>(r.data.closest_pair);
  const auto a = static_cast<std::size_t>(r.model.pairs()[p].a);
  auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7);
  for (const double bad : {std::nan(""), std::numeric_limits<double>::infinity()}) {
    r.data.root_T_shape[a].translation().x() = bad;
    CHECK_FALSE(duet::compute_distances(r.model, r.data));
    CHECK(r.data.pairs[p].status == duet::PairStatus::query_failed);
    CHECK(r.data.pairs[p].collides());
    // The damper turns it into a stop, whatever was asked.
    Vector14 qd = Vector14::Constant(0.3);
    const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, 1e-3);
    CHECK(result.status == duet::SelfCollisionStatus::collision);
    CHECK(result.stopped());
    CHECK(result.scale == 0.0);
    CHECK(qd.isZero(0.0));
    REQUIRE(r.pass(ql, qr, 10.0));  // nothing else was left broken
  }
  duet::CollisionShape sphere;
  sphere.radius = std::nan("");
  Eigen::Isometry3d apart = Eigen::Isometry3d::Identity();
  apart.translation().x() = 1.0;
  for (const Eigen::Isometry3d& T : {Eigen::Isometry3d(Eigen::Isometry3d::Identity()), apart})
    CHECK_FALSE(std::isfinite(duet::shape_distance(sphere, Eigen::Isometry3d::Identity(), sphere, T).distance));
}

namespace {
/// A naive operator: each tool is steered at `speed` [m/s] towards its
/// goal, joint velocities from damped least squares, no care for the other arm.
Vector14 naive_command(Robot& r, const Vector7& ql, const Vector7& qr, const Eigen::Vector3d& left_goal,
                       const Eigen::Vector3d* right_goal, double speed) {
  Vector14 qd = Vector14::Zero();
  for (const bool is_left : {true, false}) {
    const Eigen::Vector3d* goal = is_left ? &left_goal : right_goal;
    if (goal == nullptr) continue;
    const auto& chain = is_left ? r.arms.left : r.arms.right;
    duet::KinematicsData<7> kin(chain);
    duet::compute_tool_jacobian(chain, kin, is_left ? ql : qr);
    const Eigen::Isometry3d& root_T_base = is_left ? r.arms.root_T_left_base : r.arms.root_T_right_base;
    const Eigen::Vector3d tool = root_T_base * kin.base_T_tool.translation();
    const Eigen::Vector3d v_root = speed * (*goal - tool).normalized();
    const Eigen::Vector3d v_base = root_T_base.linear().transpose() * v_root;
    const Eigen::Matrix<double, 3, 7> J = kin.base_J_tool.topRows<3>();
    const Vector7 q_dot = J.transpose() * (J * J.transpose() + 1e-4 * Eigen::Matrix3d::Identity()).ldlt().solve(v_base);
    qd.segment<7>(is_left ? 0 : 7) = q_dot;
  }
  return qd;
}

struct DriveResult {
  double min_distance = 1e9;        // over all pairs and ticks [m]
  double worst_excess_rate = 0;     // approach speed above the damper's bound [m/s]
  int scaled_ticks = 0;
  double final_speed = 0;           // |q̇| at the end [rad/s]
  double final_distance = 0;
  int limiting_pair = -1;
};

DriveResult drive(Robot& r, Vector7 ql, Vector7 qr, const Eigen::Vector3d& left_goal, const Eigen::Vector3d* right_goal,
                  duet::DampedArms damped = duet::DampedArms::both, duet::SelfCollisionConfig config = {},
                  double speed = 0.25) {
  auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7, config);
  const double dt = 1e-3;
  DriveResult out;
  double previous_closest = -1;
  int previous_pair = -1;
  for (int k = 0; k < 4000; ++k) {
    REQUIRE(r.pass(ql, qr, config.influence_distance));
    const auto& closest = r.data.pairs[static_cast<std::size_t>(r.data.closest_pair)];
    out.min_distance = std::min(out.min_distance, closest.distance);
    if (previous_pair == r.data.closest_pair && closest.distance < config.influence_distance) {
      const double rate = (closest.distance - previous_closest) / dt;  // measured, not linearised
      const double bound = config.damper_gain * (previous_closest - config.stop_distance) /
                           (config.influence_distance - config.stop_distance);
      out.worst_excess_rate = std::max(out.worst_excess_rate, -rate - std::max(bound, 0.0));
    }
    previous_closest = closest.distance;
    previous_pair = r.data.closest_pair;
    Vector14 qd = naive_command(r, ql, qr, left_goal, right_goal, speed);
    const Vector14 asked = qd;
    const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, dt, damped);
    if (damped == duet::DampedArms::left) REQUIRE(qd.tail<7>() == asked.tail<7>());  // the other arm untouched
    if (damped == duet::DampedArms::right) REQUIRE(qd.head<7>() == asked.head<7>());
    REQUIRE_FALSE(result.stopped());
    out.scaled_ticks += result.scale < 1.0;
    if (result.scale < 1.0) {
      REQUIRE(result.limiting_pair >= 0);  // named, for haptics and logs
      out.limiting_pair = result.limiting_pair;
    }
    ql += qd.head<7>() * dt;
    qr += qd.tail<7>() * dt;
    out.final_speed = qd.norm();
  }
  out.final_distance = previous_closest;
  return out;
}
}  // namespace

TEST_CASE("Self-collision damper: arms driven at each other stop smoothly before ds_min", "[collision][damper]") {
  Robot& r = robot();
  const HeadOn h = head_on(r);  // each tool steered at the other's
  const duet::SelfCollisionConfig config;
  const DriveResult both = drive(r, h.ql, h.qr, h.left_goal, &h.right_goal);
  INFO("min distance " << both.min_distance << " m, final " << both.final_distance << " m, excess approach rate "
                       << both.worst_excess_rate << " m/s, scaled ticks " << both.scaled_ticks);
  CHECK(both.min_distance >= config.minimum_distance);
  CHECK(both.final_distance < config.stop_distance + 0.01);  // it did get there, and stopped
  CHECK(both.worst_excess_rate < 0.01);                      // the approach slowed as the damper asks

  // One arm only, into the torso; the damper may only slow that arm.
  const Eigen::Vector3d torso(-0.10, 0.0, 0.9);
  const DriveResult into_torso = drive(r, h.ql, h.qr, torso, nullptr, duet::DampedArms::left);
  INFO("torso: min distance " << into_torso.min_distance << " m, final " << into_torso.final_distance);
  CHECK(into_torso.min_distance >= config.minimum_distance);
  CHECK(into_torso.worst_excess_rate < 0.01);
}

TEST_CASE("Self-collision guarantee: with a damper tuned far too loose, ds_min still holds", "[collision][damper]") {
  Robot& r = robot();
  const HeadOn h = head_on(r);
  duet::SelfCollisionConfig loose;
  loose.damper_gain = 1000.0;  // allows more than (d − ds)/dt: the damper alone would overshoot
  loose.stop_distance = loose.minimum_distance + 1e-4;
  const DriveResult result = drive(r, h.ql, h.qr, h.left_goal, &h.right_goal, duet::DampedArms::both, loose, 1.0);
  INFO("min distance " << result.min_distance << " m, scaled ticks " << result.scaled_ticks << ", last limiting pair "
                       << (result.limiting_pair >= 0 ? r.model.describe(r.model.pairs()[static_cast<std::size_t>(result.limiting_pair)]) : "none"));
  CHECK(result.scaled_ticks > 0);                                  // the guarantee did the work
  CHECK(result.min_distance >= loose.minimum_distance);  // a bound over the tick, not a linearisation
  CHECK(result.min_distance < loose.minimum_distance + 0.005);
}

TEST_CASE("Self-collision damper: motions that meet every row, such as moving apart, are not touched",
          "[collision][damper]") {
  Robot& r = robot();
  std::mt19937_64 rng(duet::test::seed() + 3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7);
  const double di = damper.config().influence_distance;
  int untouched = 0, changed = 0, considered = 0;
  Vector7 ql, qr;
  for (int trial = 0; trial < 3000 && untouched < 50; ++trial) {
    arms_forward(ql, qr);  // and around it, where the arms come near each other
    ql += 0.6 * Vector7::NullaryExpr([&] { return u(rng); });
    qr += 0.6 * Vector7::NullaryExpr([&] { return u(rng); });
    if (!r.pass(ql, qr, di)) continue;
    int near = 0;  // one or two near pairs: some random commands move them all apart
    for (const auto& pd : r.data.pairs) near += pd.status == duet::PairStatus::near && pd.distance < di;
    if (near == 0 || near > 2) continue;
    ++considered;
    const Vector14 random = Vector14::NullaryExpr([&] { return u(rng); });
    for (const double sign : {1.0, -1.0}) {
      const Vector14 command = sign * random;
      // Independent check, by finite differences of the distances: does this
      // command move every near pair apart?
      const double h = 1e-6;
      const auto before = r.data.pairs;
      (void)r.pass(ql + h * command.head<7>(), qr + h * command.tail<7>(), di);
      bool apart = true;
      for (std::size_t p = 0; p < before.size(); ++p)
        if (before[p].status == duet::PairStatus::near && before[p].distance < di)
          apart &= r.data.pairs[p].distance > before[p].distance + 1e-9 &&
                   before[p].distance >= damper.config().stop_distance;
      REQUIRE(r.pass(ql, qr, di));
      Vector14 qd = command;
      const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, 1e-3);
      if (apart) {
        CAPTURE(result.rows, result.scale, (qd - command).norm());
        CHECK(qd == command);
        CHECK(result.scale == 1.0);
        ++untouched;
      } else {
        changed += qd != command;
      }
    }
  }
  INFO("configurations with one or two near pairs: " << considered);
  CHECK(untouched >= 50);
  CHECK(changed > 0);
}

TEST_CASE("Self-collision damper composes with the resolved-rate step of both arms (14 joints)",
          "[collision][damper][ik]") {
  Robot& r = robot();
  Vector7 ql, qr;
  arms_forward(ql, qr);
  duet::ResolvedRate<7> left_rrmc(r.arms.left), right_rrmc(r.arms.right);
  auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7);
  const auto& config = damper.config();
  // Each arm's target: the other tool's pose at the start, in its own base frame.
  duet::KinematicsData<7> kin_left(r.arms.left), kin_right(r.arms.right);
  duet::forward_kinematics(r.arms.left, kin_left, ql);
  duet::forward_kinematics(r.arms.right, kin_right, qr);
  const Eigen::Isometry3d root_T_left_tool = r.arms.root_T_left_base * kin_left.base_T_tool;
  const Eigen::Isometry3d root_T_right_tool = r.arms.root_T_right_base * kin_right.base_T_tool;
  const Eigen::Isometry3d left_target = r.arms.root_T_left_base.inverse() * root_T_right_tool;
  const Eigen::Isometry3d right_target = r.arms.root_T_right_base.inverse() * root_T_left_tool;
  const double dt = 1e-3;
  double min_distance = 1e9;
  int damped_ticks = 0;
  for (int k = 0; k < 4000; ++k) {
    REQUIRE(r.pass(ql, qr, config.influence_distance));
    min_distance = std::min(min_distance, r.data.pairs[static_cast<std::size_t>(r.data.closest_pair)].distance);
    const auto step_left = left_rrmc.step(ql, left_target);
    const auto step_right = right_rrmc.step(qr, right_target);
    REQUIRE(step_left);
    REQUIRE(step_right);
    Vector14 qd;
    qd << step_left->qd, step_right->qd;
    const Vector14 asked = qd;
    const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, dt);
    REQUIRE_FALSE(result.stopped());
    damped_ticks += qd != asked;
    ql += qd.head<7>() * dt;
    qr += qd.tail<7>() * dt;
  }
  INFO("min distance " << min_distance << " m, damped ticks " << damped_ticks);
  CHECK(min_distance >= config.minimum_distance);
  CHECK(min_distance < config.stop_distance + 0.01);  // the targets pulled them together
  CHECK(damped_ticks > 100);
}

namespace {
/// The exact distance of model pair p at the placed geometries, from the
/// oracle in support/closed_form_distance.hpp (surface to surface, ≤ 0 when
/// the shapes touch or overlap).
double exact_distance(const Robot& r, std::size_t p) {
  const auto& pair = r.model.pairs()[p];
  const auto& ga = r.model.geometries()[static_cast<std::size_t>(pair.a)];
  const auto& gb = r.model.geometries()[static_cast<std::size_t>(pair.b)];
  const auto& Ta = r.data.root_T_shape[static_cast<std::size_t>(pair.a)];
  const auto& Tb = r.data.root_T_shape[static_cast<std::size_t>(pair.b)];
  return duet::test::shape_distance_closed_form(ga.shape, Ta, gb.shape, Tb);
}
}  // namespace

TEST_CASE("Dual-arm pass: every pair's distance is exact and never above the exact distance",
          "[collision][exact]") {
  Robot& r = robot();
  const auto seed = duet::test::seed() + 10;
  std::mt19937_64 rng(seed);
  Vector7 ql, qr;
  int compared_box = 0, compared_capsule = 0;
  double worst_over = 0, worst_under = 0;
  std::string worst_pair;
  for (int trial = 0; trial < 200; ++trial) {
    duet::detail::random_configuration(r.arms.left, rng, ql);
    duet::detail::random_configuration(r.arms.right, rng, qr);
    (void)r.pass(ql, qr, 10.0);  // every pair queried
    for (std::size_t p = 0; p < r.model.pairs().size(); ++p) {
      const auto& pair = r.model.pairs()[p];
      const double expected = exact_distance(r, p);
      const auto& pd = r.data.pairs[p];
      CAPTURE(seed, trial, r.model.describe(pair), expected, pd.distance);
      if (expected <= 1e-9) {
        CHECK(pd.collides());
        continue;
      }
      if (expected < 1e-4) continue;  // touching within rounding: either answer is safe enough
      const bool box = r.model.geometries()[static_cast<std::size_t>(pair.a)].shape.type == duet::ShapeType::box ||
                       r.model.geometries()[static_cast<std::size_t>(pair.b)].shape.type == duet::ShapeType::box;
      (box ? compared_box : compared_capsule) += 1;
      REQUIRE(pd.status == duet::PairStatus::near);
      if (pd.distance - expected > worst_over) {
        worst_over = pd.distance - expected;
        worst_pair = r.model.describe(pair);
      }
      worst_under = std::max(worst_under, expected - pd.distance);
    }
  }
  INFO("seed " << seed << ": worst over-estimate " << worst_over << " m (" << worst_pair << "), worst under-estimate "
               << worst_under << " m; compared " << compared_capsule << " capsule-capsule and " << compared_box
               << " capsule-box pairs");
  CHECK(compared_box > 1000);
  CHECK(compared_capsule > 10000);
  CHECK(worst_over <= 1e-12);   // never over-estimated: the unsafe direction
  CHECK(worst_under <= 1e-9);   // and tight
}

namespace {
/// The smallest exact distance over every pair that the pass did not cull
/// (a culled pair is farther than the influence distance, see the culling test).
double exact_min_distance(const Robot& r, std::string* which = nullptr) {
  double out = 1e9;
  for (std::size_t p = 0; p < r.model.pairs().size(); ++p) {
    if (r.data.pairs[p].status == duet::PairStatus::far) continue;
    const double d = exact_distance(r, p);
    if (d < out) {
      out = d;
      if (which != nullptr) *which = r.model.describe(r.model.pairs()[p]);
    }
  }
  return out;
}

/// Loose damper runs: the command is whatever the naive operator asks,
/// measured by the exact oracle every tick.
struct ExactDrive {
  double min_exact = 1e9;
  std::string min_pair;
  int ticks_below = 0;
  int scaled_ticks = 0;
};
ExactDrive drive_exact(Robot& r, Vector7 ql, Vector7 qr, const Eigen::Vector3d* left_goal,
                       const Eigen::Vector3d* right_goal, duet::DampedArms damped, duet::SelfCollisionConfig config,
                       double speed, int ticks) {
  auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7, config);
  const double dt = 1e-3;
  ExactDrive out;
  for (int k = 0; k < ticks; ++k) {
    REQUIRE(r.pass(ql, qr, config.influence_distance));
    std::string which;
    const double exact = exact_min_distance(r, &which);
    if (exact < out.min_exact) {
      out.min_exact = exact;
      out.min_pair = which;
    }
    out.ticks_below += exact < config.minimum_distance;
    const Eigen::Vector3d none = Eigen::Vector3d::Zero();
    Vector14 qd = naive_command(r, ql, qr, left_goal ? *left_goal : none, right_goal, speed);
    if (left_goal == nullptr) qd.head<7>().setZero();
    const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, dt, damped);
    REQUIRE_FALSE(result.stopped());
    out.scaled_ticks += result.scale < 1.0;
    ql += qd.head<7>() * dt;
    qr += qd.tail<7>() * dt;
  }
  return out;
}
}  // namespace

TEST_CASE("Self-collision guarantee: a far too loose damper keeps the exact distance above ds_min",
          "[collision][damper][exact]") {
  Robot& r = robot();
  const HeadOn h = head_on(r);
  duet::SelfCollisionConfig loose;
  loose.damper_gain = 1000.0;  // allows more than (d − ds)/dt: the damper alone would overshoot
  loose.stop_distance = loose.minimum_distance + 1e-4;
  const Eigen::Vector3d torso(-0.10, 0.0, 0.9);
  // Seeded searches found these two: a gripper pressed into the torso slides
  // along it at ds_min, where FCL's distance was above the exact one.
  struct Start {
    Vector7 ql, qr;
    Eigen::Vector3d goal;
  };
  Start left_slide, right_slide;
  left_slide.ql << 0.2657131126, 1.073425856, -0.1219748007, 1.798628086, -0.4412911166, 0.3839849322, 0.3941163249;
  left_slide.qr << -0.429611256, 0.8300857468, 0.37192715, 1.37164855, -0.4013947879, 0.9848950029, -0.1056515474;
  left_slide.goal << -0.1250669859, -0.05521950541, 0.7544638031;
  right_slide.ql << 0.1627186289, 0.868926942, 0.3713519871, 1.781614318, 0.208151858, 0.9062670404, 0.2728323761;
  right_slide.qr << -0.5530384599, 0.6087017235, 0.004832451503, 1.675328108, -0.2342064933, 0.1176253901,
      -0.4408990453;
  right_slide.goal << -0.01578891971, 0.1158322225, 0.6801037419;
  struct Case {
    const char* name;
    const Vector7 *ql, *qr;
    const Eigen::Vector3d* left_goal;
    const Eigen::Vector3d* right_goal;
    duet::DampedArms damped;
  };
  for (const Case& c :
       {Case{"head-on, both damped", &h.ql, &h.qr, &h.left_goal, &h.right_goal, duet::DampedArms::both},
        Case{"left arm into the torso", &h.ql, &h.qr, &torso, nullptr, duet::DampedArms::left},
        Case{"right arm into the torso", &h.ql, &h.qr, nullptr, &torso, duet::DampedArms::right},
        Case{"left gripper sliding on the torso", &left_slide.ql, &left_slide.qr, &left_slide.goal, nullptr,
             duet::DampedArms::left},
        Case{"right gripper sliding on the torso", &right_slide.ql, &right_slide.qr, nullptr, &right_slide.goal,
             duet::DampedArms::right}}) {
    const ExactDrive result = drive_exact(r, *c.ql, *c.qr, c.left_goal, c.right_goal, c.damped, loose, 1.0, 1500);
    INFO(c.name << ": exact min distance " << result.min_exact << " m (" << result.min_pair << "), "
                << result.ticks_below << " ticks below ds_min, " << result.scaled_ticks << " scaled ticks");
    CHECK(result.scaled_ticks > 0);  // the guarantee did the work
    CHECK(result.min_exact >= loose.minimum_distance);  // exact, after every 1 ms tick of q += dt·q̇
    CHECK(result.ticks_below == 0);
    CHECK(result.min_exact < loose.minimum_distance + 0.005);
  }
}

TEST_CASE("Self-collision damper: the projection keeps every joint inside its position limits",
          "[collision][damper][limits]") {
  Robot& r = robot();
  const auto seed = duet::test::seed() + 11;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double dt = 1e-3;
  double worst_past = 0;
  int runs = 0, damped_ticks = 0, limited_ticks = 0;
  for (int trial = 0; trial < 400 && runs < 30; ++trial) {
    // Around arms-forward, the operator steering the tools at each other or
    // into the torso, with the limited joints started near their limits.
    Vector7 ql, qr;
    arms_forward(ql, qr);
    ql += 0.15 * Vector7::NullaryExpr([&] { return u(rng); });
    qr += 0.15 * Vector7::NullaryExpr([&] { return u(rng); });
    for (Vector7* q : {&ql, &qr}) {
      const auto& chain = q == &ql ? r.arms.left : r.arms.right;
      for (int i = 0; i < 7; ++i) {
        if (!chain.joint(i).limits.has_position_limits()) continue;
        if (u(rng) > -0.4) (*q)[i] = u(rng) > 0 ? chain.q_max()[i] - 0.01 * std::abs(u(rng))
                                                 : chain.q_min()[i] + 0.01 * std::abs(u(rng));
        (*q)[i] = std::clamp((*q)[i], chain.q_min()[i], chain.q_max()[i]);
      }
    }
    if (!r.pass(ql, qr, 10.0)) continue;
    ++runs;
    const Eigen::Vector3d left_goal = r.tool_in_root(false, qr), right_goal = r.tool_in_root(true, ql);
    const Eigen::Vector3d torso(-0.10, 0.0, 0.9);
    const bool into_torso = trial % 3 == 1;
    // The third kind: the left arm (not damped) steered through the right
    // tool, which holds still; only the damper moves the right arm, away.
    const bool pushed = trial % 3 == 2;
    const Eigen::Vector3d through = left_goal + 0.3 * (left_goal - right_goal).normalized();
    duet::SelfCollisionConfig config;
    if (trial % 4 >= 2) {
      config.damper_gain = 1000.0;
      config.stop_distance = config.minimum_distance + 1e-4;
    }
    auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7, config);
    for (int k = 0; k < 1500; ++k) {
      if (!r.pass(ql, qr, config.influence_distance)) break;
      Vector14 qd = pushed ? naive_command(r, ql, qr, through, nullptr, 1.0)
                           : naive_command(r, ql, qr, into_torso ? torso : left_goal,
                                           into_torso ? &torso : &right_goal, 1.0);
      // The operator's command itself keeps the limits for this tick, so any
      // joint past a limit afterwards was put there by the damper.
      for (int i = 0; i < 14; ++i) {
        const auto& chain = i < 7 ? r.arms.left : r.arms.right;
        const double q = i < 7 ? ql[i] : qr[i - 7];
        qd[i] = std::clamp(qd[i], std::min(0.0, (chain.q_min()[i % 7] - q) / dt),
                           std::max(0.0, (chain.q_max()[i % 7] - q) / dt));
      }
      const Vector14 asked = qd;
      const auto result =
          damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, dt, pushed ? duet::DampedArms::right
                                                                                 : duet::DampedArms::both);
      if (result.stopped()) break;
      damped_ticks += qd != asked;
      limited_ticks += result.limited_joints > 0;
      ql += qd.head<7>() * dt;
      qr += qd.tail<7>() * dt;
      for (int i = 0; i < 14; ++i) {
        const auto& chain = i < 7 ? r.arms.left : r.arms.right;
        const double q = i < 7 ? ql[i] : qr[i - 7];
        worst_past = std::max({worst_past, q - chain.q_max()[i % 7], chain.q_min()[i % 7] - q});
      }
    }
  }
  INFO("seed " << seed << ": " << runs << " runs, " << damped_ticks << " damped ticks, " << limited_ticks
               << " ticks with a joint held at its limit, worst joint past its limit " << worst_past << " rad");
  CHECK(runs > 20);
  CHECK(damped_ticks > 1000);
  CHECK(limited_ticks > 0);  // the bounds were at work
  CHECK(worst_past <= 1e-12);
}

TEST_CASE("FCL's over-estimate, pinned: right forearm against the torso", "[collision][exact]") {
  // A seeded search over 200 000 random configurations found FCL 0.7's GJK
  // 1.04 mm above the exact distance here (11.194 mm against 10.153 mm).
  Robot& r = robot();
  Vector7 ql, qr;
  ql << 1.62213, 0.344307, 1.08867, 1.88863, 1.26164, -1.49304, -3.12433;
  qr << 1.39693, 1.39963, -0.122773, 2.25887, -2.23547, -1.57846, 1.76881;
  (void)r.pass(ql, qr, 10.0);  // other pairs overlap here; this one does not
  double nearest = 1e9;  // the torso link has two boxes: the nearer one
  for (std::size_t p = 0; p < r.model.pairs().size(); ++p) {
    if (r.model.describe(r.model.pairs()[p]) != "right_forearm_link <-> torso_link") continue;
    const double exact = exact_distance(r, p);
    CAPTURE(exact, r.data.pairs[p].distance);
    CHECK(r.data.pairs[p].distance <= exact + 1e-12);
    CHECK(r.data.pairs[p].distance >= exact - 1e-9);
    nearest = std::min(nearest, exact);
  }
  CHECK(nearest == Approx(0.0101525).margin(1e-6));
}

TEST_CASE("Self-collision damper: invalid configs are typed errors, invalid run-time inputs stop",
          "[collision][damper][config]") {
  Robot& r = robot();
  using Config = duet::SelfCollisionConfig;
  const double nan = std::nan("");
  struct Bad {
    Config config;
    const char* field;
  };
  const auto with = [](auto change) {
    Config c;
    change(c);
    return c;
  };
  for (const Bad& bad : {
           Bad{with([](Config& c) { c.influence_distance = c.stop_distance; }), "influence_distance"},   // di ≤ ds
           Bad{with([](Config& c) { c.influence_distance = 0.01; }), "influence_distance"},
           Bad{with([&](Config& c) { c.influence_distance = nan; }), "influence_distance"},
           Bad{with([](Config& c) { c.stop_distance = c.minimum_distance; }), "stop_distance"},          // ds ≤ ds_min
           Bad{with([&](Config& c) { c.stop_distance = nan; }), "stop_distance"},
           Bad{with([](Config& c) { c.minimum_distance = 0.0; }), "minimum_distance"},                   // ds_min ≤ 0
           Bad{with([](Config& c) { c.minimum_distance = -0.01; }), "minimum_distance"},
           Bad{with([&](Config& c) { c.minimum_distance = nan; }), "minimum_distance"},
           Bad{with([&](Config& c) { c.damper_gain = nan; }), "damper_gain"},
           Bad{with([](Config& c) { c.damper_gain = std::numeric_limits<double>::infinity(); }), "damper_gain"},
           Bad{with([](Config& c) { c.damper_gain = -1.0; }), "damper_gain"},
           Bad{with([](Config& c) { c.sweeps = 0; }), "sweeps"},
       }) {
    const auto damper = duet::SelfCollisionDamper<7>::create(r.model, 7, bad.config);
    CAPTURE(bad.field);
    REQUIRE_FALSE(damper);
    CHECK(std::string(damper.error().argument) == bad.field);
  }
  CHECK(duet::SelfCollisionDamper<7>::create(r.model, 6).error().code == duet::InputErrorCode::wrong_size);
  CHECK(duet::CollisionData::create(r.model, nan).error().code == duet::InputErrorCode::not_finite);
  CHECK(duet::CollisionData::create(r.model, -0.1).error().code == duet::InputErrorCode::out_of_range);

  // At run time: a bad dt, a NaN command or a NaN joint position is a stop
  // with its reason, never NaN velocities reported as free.
  auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7);
  Vector7 ql, qr;
  arms_forward(ql, qr);
  REQUIRE(r.pass(ql, qr, 10.0));
  for (const double dt : {0.0, -1e-3, nan, std::numeric_limits<double>::infinity()}) {
    Vector14 qd = Vector14::Constant(0.3);
    const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, dt);
    CAPTURE(dt);
    CHECK(result.status == duet::SelfCollisionStatus::invalid_input);
    CHECK(qd.isZero(0.0));
  }
  Vector14 qd = Vector14::Constant(0.3);
  qd[4] = nan;
  CHECK(damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, 1e-3).status ==
        duet::SelfCollisionStatus::invalid_input);
  CHECK(qd.isZero(0.0));
  qd.setConstant(0.3);
  const double q_before = r.left.q[2];
  r.left.q[2] = nan;
  CHECK(damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, 1e-3).status ==
        duet::SelfCollisionStatus::invalid_input);
  r.left.q[2] = q_before;
  qd.setConstant(0.3);
  const auto fine = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, 1e-3);
  CHECK(fine.status == duet::SelfCollisionStatus::ok);
  CHECK(qd.allFinite());
}

TEST_CASE("Collision data: one influence distance, from the damper, data for another model is refused",
          "[collision][damper][config]") {
  Robot& r = robot();
  duet::SelfCollisionConfig config;
  config.influence_distance = 0.2;
  const auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7, config);
  const duet::CollisionData data = damper.make_data(r.model);
  CHECK(data.influence_distance() == config.influence_distance);
  CHECK(data.built_for(r.model));
  const duet::CollisionModel rebuilt = *duet::CollisionModel::build(r.description, r.arms, r.allowed);
  CHECK_FALSE(data.built_for(rebuilt));  // same shape, another model: Pinocchio's model.check(data)
  // Data that culls closer than the damper's di would drop rows silently:
  // apply refuses it (a contract violation stops the process).
  const pid_t child = fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    std::signal(SIGABRT, SIG_DFL);  // not Catch's handler: die as the contract says
    (void)std::freopen("/dev/null", "w", stderr);
    (void)std::freopen("/dev/null", "w", stdout);
    auto closer = *duet::CollisionData::create(r.model, 0.1);
    auto copy = damper;
    Vector14 qd = Vector14::Zero();
    (void)copy.apply(r.model, closer, r.arms, r.left, r.right, qd, 1e-3);
    std::_Exit(0);
  }
  int status = 0;
  REQUIRE(waitpid(child, &status, 0) == child);
  CHECK(WIFSIGNALED(status));
}

TEST_CASE("Self-collision damper: rows the damped arm cannot affect are reported, not dropped",
          "[collision][damper]") {
  Robot& r = robot();
  const HeadOn h = head_on(r);
  const Eigen::Vector3d torso(-0.10, 0.0, 0.9);
  auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7);
  const double dt = 1e-3;
  // Only the left arm is damped; the right arm is driven into the torso on
  // its own. Its rows against the torso have no left-arm columns.
  Vector7 ql = h.ql, qr = h.qr;
  int unaffected_ticks = 0, unmet_ticks = 0;
  bool named = true;
  for (int k = 0; k < 3000; ++k) {
    if (!r.pass(ql, qr, 0.12)) break;
    Vector14 qd = naive_command(r, ql, qr, Eigen::Vector3d::Zero(), &torso, 0.5);
    qd.head<7>().setZero();
    const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, dt, duet::DampedArms::left);
    REQUIRE_FALSE(result.stopped());
    unaffected_ticks += result.unaffected_rows > 0;
    if (!result.guarantee_met) {
      ++unmet_ticks;
      named &= result.unmet_pair >= 0 &&
               r.model.describe(r.model.pairs()[static_cast<std::size_t>(result.unmet_pair)]).find("right") !=
                   std::string::npos;
    }
    ql += qd.head<7>() * dt;
    qr += qd.tail<7>() * dt;
  }
  INFO("ticks with unaffected rows " << unaffected_ticks << ", ticks the guarantee could not be met " << unmet_ticks);
  CHECK(unaffected_ticks > 100);
  CHECK(unmet_ticks > 0);  // the right arm reached ds_min and nobody could stop it: said so
  CHECK(named);
}

namespace {
/// One tick of `damper` from (ql, qr) with the command qd over dt, then the
/// exact distance (closed-form oracle) of every model pair at q + dt·q̇.
/// Returns the smallest one and the pair; false in `met` if the damper said
/// the guarantee could not be kept.
struct Jump {
  double min_after = 1e9;
  std::string pair;
  bool met = true, stopped = false;
  double scale = 1.0;
};
Jump jump(Robot& r, duet::SelfCollisionDamper<7>& damper, const Vector7& ql, const Vector7& qr, Vector14 qd,
          double dt, duet::DampedArms damped) {
  REQUIRE(r.pass(ql, qr, damper.config().influence_distance));
  const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, dt, damped);
  Jump out;
  out.met = result.guarantee_met;
  out.stopped = result.stopped();
  out.scale = result.scale;
  (void)r.pass(ql + dt * qd.head<7>(), qr + dt * qd.tail<7>(), 10.0);
  for (std::size_t p = 0; p < r.model.pairs().size(); ++p) {
    const double d = exact_distance(r, p);
    if (d < out.min_after) {
      out.min_after = d;
      out.pair = r.model.describe(r.model.pairs()[p]);
    }
  }
  return out;
}
}  // namespace

TEST_CASE("Self-collision guarantee: pairs beyond di cannot jump below ds_min in one tick",
          "[collision][damper][exact]") {
  Robot& r = robot();
  auto damper = *duet::SelfCollisionDamper<7>::create(r.model, 7);
  const double ds_min = damper.config().minimum_distance, di = damper.config().influence_distance;
  SECTION("the reviewer's case: every pair beyond di, 14 rad/s for 10 ms") {
    Vector14 q0, qd;
    q0 << 1.3827028093946314, 1.6220408167123241, -1.4316181813131825, 0.15226892884261289, 1.0489754749208156,
        -0.2119059965442176, -0.6850278127773215, -0.14416418206715065, 0.49159183835200748, 1.2850488935724074,
        1.8232877801495539, -1.5145788497150907, 0.57446871550560141, -1.5878789614202611;
    qd << 13.860950202352695, 7.1442409636849113, 7.2212899242634077, -13.598651081440025, 3.2050596894994898,
        -0.71195831237266805, 3.2151235508081077, 12.941693774246884, -13.913954792775462, 12.319258080542038,
        11.779348638404063, 9.8872384293479776, -7.6268796105654291, -11.624014081298672;
    const Jump j = jump(r, damper, q0.head<7>(), q0.tail<7>(), qd, 0.01, duet::DampedArms::both);
    INFO("exact distance after the tick " << j.min_after << " m (" << j.pair << "), scale " << j.scale
                                          << ", guarantee_met " << j.met);
    REQUIRE_FALSE(j.stopped);
    CHECK(j.met);  // both arms damped: the guarantee is always theirs to keep
    CHECK(j.min_after >= ds_min);
  }
  SECTION("seeded search: random starts with every pair beyond di, large commands and ticks") {
    const auto seed = duet::test::seed() + 40;
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    int trials = 0, scaled = 0, unmet = 0, broken = 0;
    double worst = 1e9;
    std::string worst_pair;
    Vector7 ql, qr;
    while (trials < 1000) {
      duet::detail::random_configuration(r.arms.left, rng, ql);
      duet::detail::random_configuration(r.arms.right, rng, qr);
      if (!r.pass(ql, qr, di)) continue;
      bool all_beyond = true;
      for (const auto& pd : r.data.pairs) all_beyond &= pd.status == duet::PairStatus::far || pd.distance >= di;
      if (!all_beyond) continue;
      ++trials;
      // A joint-space step that lands in a collision (the first along a
      // random direction, up to 1 rad), made in one tick of 1 to 20 ms: up
      // to 1000 rad/s, far beyond any arm, so the pairs jump di at once.
      Vector14 direction;
      for (int i = 0; i < 14; ++i) direction[i] = unit(rng);
      direction.normalize();
      double step = std::abs(unit(rng));
      for (double s = 0.05; s <= 1.0; s += 0.05)
        if (!r.pass(ql + s * direction.head<7>(), qr + s * direction.tail<7>(), 0.0)) {
          step = s;
          break;
        }
      const double dt = 0.001 + 0.019 * std::abs(unit(rng));
      const Vector14 qd = step / dt * direction;
      const auto damped = std::array{duet::DampedArms::both, duet::DampedArms::left,
                                     duet::DampedArms::right}[static_cast<std::size_t>(trials % 3)];
      const Jump j = jump(r, damper, ql, qr, qd, dt, damped);
      REQUIRE_FALSE(j.stopped);
      scaled += j.scale < 1.0;
      if (!j.met) {
        ++unmet;
        CHECK(damped != duet::DampedArms::both);  // only the undamped arm can break it
        continue;
      }
      if (j.min_after < ds_min) ++broken;
      if (j.min_after < worst) {
        worst = j.min_after;
        worst_pair = j.pair;
      }
    }
    INFO("seed " << seed << ": " << trials << " trials, " << scaled << " scaled, " << unmet
                 << " reported unmet; below ds_min after one tick: " << broken << ", worst met " << worst << " m ("
                 << worst_pair << ")");
    CHECK(scaled > 30);
    CHECK(broken == 0);
    CHECK(worst >= ds_min);
  }
}
