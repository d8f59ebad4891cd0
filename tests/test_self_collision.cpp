// Self-collision: the collision model of the dual-arm robot, FCL's
// distances against closed-form geometry, and the velocity damper with its
// ds_min guarantee driven by a naive operator who steers the arms straight
// at each other and into the torso.

#include <cmath>
#include <memory>
#include <random>
#include <stdexcept>

#include <catch2/catch.hpp>
#include <fcl/narrowphase/distance.h>

#include <duet/collision/distance.hpp>
#include <duet/ik/detail/joint_space.hpp>
#include <duet/ik/resolved_rate.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/penalties/self_collision.hpp>

#include "support/closed_form_distance.hpp"
#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {
using Vector7 = Eigen::Matrix<double, 7, 1>;
using Vector14 = Eigen::Matrix<double, 14, 1>;

struct Robot {
  duet::UrdfDescription description = *duet::UrdfDescription::from_file(duet::test::robot_file("dual_arm.urdf"));
  duet::DualArmModel<7> arms = *duet::load_dual_arm<7>(description, "left_base_link", "left_tool_frame",
                                                       "right_base_link", "right_tool_frame");
  duet::AllowedCollisions allowed = *duet::AllowedCollisions::from_srdf(duet::test::robot_file("dual_arm.srdf"));
  duet::CollisionModel model = *duet::CollisionModel::build(description, arms, allowed);
  duet::CollisionData data{model};
  duet::KinematicsData<7> left{arms.left}, right{arms.right};

  bool pass(const Vector7& ql, const Vector7& qr, double influence) {
    duet::forward_kinematics(arms.left, left, ql);
    duet::update_link_frames(arms.left, left);
    duet::forward_kinematics(arms.right, right, qr);
    duet::update_link_frames(arms.right, right);
    duet::place_geometries(model, data, arms, left, right);
    return duet::compute_distances(model, data, influence);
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

TEST_CASE("FCL capsule-capsule and capsule-sphere distances agree with closed form", "[collision][fcl]") {
  const auto seed = duet::test::seed();
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  fcl::DistanceRequestd request(true, false, 0.0, 0.0, 1e-6, fcl::GST_INDEP);  // as CollisionData sets it
  double worst = 0, worst_points = 0;
  int separated = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    const double ra = 0.02 + 0.05 * std::abs(u(rng)), rb = 0.02 + 0.05 * std::abs(u(rng));
    const double la = 0.3 * std::abs(u(rng)), lb = 0.3 * std::abs(u(rng));
    Eigen::Isometry3d Ta = Eigen::Isometry3d::Identity(), Tb = Eigen::Isometry3d::Identity();
    Ta.linear() = Eigen::Quaterniond::UnitRandom().toRotationMatrix();
    Tb.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    Ta.translation() = 0.3 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    Tb.translation() = 0.3 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    const Eigen::Vector3d a0 = Ta * Eigen::Vector3d(0, 0, -la / 2), a1 = Ta * Eigen::Vector3d(0, 0, la / 2);
    const Eigen::Vector3d b0 = Tb * Eigen::Vector3d(0, 0, -lb / 2), b1 = Tb * Eigen::Vector3d(0, 0, lb / 2);
    const bool sphere = trial % 3 == 0;
    const double expected = sphere ? duet::test::point_segment_distance(Tb.translation(), a0, a1) - ra - rb
                                   : duet::test::segment_segment_distance(a0, a1, b0, b1) - ra - rb;
    if (expected <= 1e-4) continue;  // overlaps: only "in collision" matters there
    fcl::Capsuled A(ra, la), B(rb, lb);
    fcl::Sphered S(rb);
    for (const bool swapped : {false, true}) {
      fcl::DistanceResultd result;
      const fcl::CollisionGeometryd* ga = &A;
      const fcl::CollisionGeometryd* gb = sphere ? static_cast<const fcl::CollisionGeometryd*>(&S) : &B;
      const double d = swapped ? fcl::distance(gb, Tb, ga, Ta, request, result)
                               : fcl::distance(ga, Ta, gb, Tb, request, result);
      CAPTURE(seed, trial, swapped, sphere, expected, d);
      worst = std::max(worst, std::abs(d - expected));
      // Nearest points: world frame, on each surface, as far apart as d.
      const Eigen::Vector3d pa = result.nearest_points[swapped ? 1 : 0], pb = result.nearest_points[swapped ? 0 : 1];
      const double on_a = duet::test::point_segment_distance(pa, a0, a1) - ra;
      const double on_b = sphere ? (pb - Tb.translation()).norm() - rb : duet::test::point_segment_distance(pb, b0, b1) - rb;
      worst_points = std::max({worst_points, std::abs(on_a), std::abs(on_b), std::abs((pb - pa).norm() - d)});
    }
    ++separated;
  }
  INFO("seed " << seed << ": worst distance error " << worst << " m, worst point error " << worst_points << " m");
  CHECK(separated > 1500);
  CHECK(worst < 1e-6);
  CHECK(worst_points < 1e-5);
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
    (void)r.pass(ql, qr, 10.0);  // every pair through FCL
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

TEST_CASE("Dual-arm pass: culling never hides a near pair; NaN poses collide", "[collision]") {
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

namespace {
/// Stand-ins for FCL going wrong: a geometry whose query throws, and one FCL
/// has no distance function for (it then returns DBL_MAX with no points).
struct ThrowingGeometry final : fcl::CollisionGeometryd {
  void computeLocalAABB() override {}
  fcl::NODE_TYPE getNodeType() const override { throw std::runtime_error("injected FCL failure"); }
};
struct UnsupportedGeometry final : fcl::CollisionGeometryd {
  void computeLocalAABB() override {}
  fcl::NODE_TYPE getNodeType() const override { return fcl::BV_UNKNOWN; }
};
}  // namespace

TEST_CASE("Dual-arm pass: an FCL query that throws or returns nonsense counts as a collision", "[collision][fcl]") {
  Robot& r = robot();
  Vector7 ql, qr;
  arms_forward(ql, qr);
  REQUIRE(r.pass(ql, qr, 10.0));  // every pair queried, none colliding
  const std::size_t p = static_cast<std::size_t>(r.data.closest_pair);
  const auto a = static_cast<std::size_t>(r.model.pairs()[p].a);
  const auto original = r.data.shapes[a];
  for (const auto& broken : {std::shared_ptr<fcl::CollisionGeometryd>(std::make_shared<ThrowingGeometry>()),
                             std::shared_ptr<fcl::CollisionGeometryd>(std::make_shared<UnsupportedGeometry>())}) {
    r.data.shapes[a] = broken;
    CHECK_FALSE(r.pass(ql, qr, 10.0));
    CHECK(r.data.pairs[p].status == duet::PairStatus::query_failed);
    CHECK(r.data.pairs[p].collides());
    // The damper turns it into a stop, whatever was asked.
    duet::SelfCollisionDamper<7> damper(r.model, 7);
    Vector14 qd = Vector14::Constant(0.3);
    const auto result = damper.apply(r.model, r.data, r.arms, r.left, r.right, qd, 1e-3);
    CHECK(result.collision);
    CHECK(result.scale == 0.0);
    CHECK(qd.isZero(0.0));
  }
  r.data.shapes[a] = original;
  CHECK(r.pass(ql, qr, 10.0));  // nothing else was left broken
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
  duet::SelfCollisionDamper<7> damper(r.model, 7, config);
  const double dt = 1e-3;
  DriveResult out;
  double previous_closest = -1;
  int previous_pair = -1;
  for (int k = 0; k < 4000; ++k) {
    REQUIRE(r.pass(ql, qr, config.influence_distance));
    const auto& closest = r.data.pairs[static_cast<std::size_t>(r.data.closest_pair)];
    out.min_distance = std::min(out.min_distance, closest.distance);
    if (previous_pair == r.data.closest_pair && closest.distance < config.influence_distance) {
      const double rate = (closest.distance - previous_closest) / dt;  // measured by FCL, not linearised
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
    REQUIRE_FALSE(result.collision);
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
  loose.stop_distance = loose.minimum_distance;
  const DriveResult result = drive(r, h.ql, h.qr, h.left_goal, &h.right_goal, duet::DampedArms::both, loose, 1.0);
  INFO("min distance " << result.min_distance << " m, scaled ticks " << result.scaled_ticks << ", last limiting pair "
                       << (result.limiting_pair >= 0 ? r.model.describe(r.model.pairs()[static_cast<std::size_t>(result.limiting_pair)]) : "none"));
  CHECK(result.scaled_ticks > 0);                                  // the guarantee did the work
  CHECK(result.min_distance >= loose.minimum_distance - 1e-4);     // linearised over one tick
  CHECK(result.min_distance < loose.minimum_distance + 0.005);
}

TEST_CASE("Self-collision damper: motions that meet every row, such as moving apart, are not touched",
          "[collision][damper]") {
  Robot& r = robot();
  std::mt19937_64 rng(duet::test::seed() + 3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  duet::SelfCollisionDamper<7> damper(r.model, 7);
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
      // Independent check, by finite differences of FCL distances: does this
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
  duet::SelfCollisionDamper<7> damper(r.model, 7);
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
    REQUIRE_FALSE(result.collision);
    damped_ticks += qd != asked;
    ql += qd.head<7>() * dt;
    qr += qd.tail<7>() * dt;
  }
  INFO("min distance " << min_distance << " m, damped ticks " << damped_ticks);
  CHECK(min_distance >= config.minimum_distance);
  CHECK(min_distance < config.stop_distance + 0.01);  // the targets pulled them together
  CHECK(damped_ticks > 100);
}
