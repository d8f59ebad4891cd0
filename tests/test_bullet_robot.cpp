// The Bullet dual-arm model against duet's own model: link poses against
// duet's forward kinematics, the velocity motors against gravity, bitwise
// determinism, the grippers, and the contact classification (duet's closed
// form capsule distances pick a configuration where the arms overlap).

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <random>
#include <string>

#include <catch2/catch.hpp>

#include <duet/collision/distance.hpp>
#include <duet/kinematics/forward_kinematics.hpp>

#include <sim/bullet_robot.hpp>
#include <sim/sim_world.hpp>

#include "support/dual_arm_robot.hpp"
#include "support/seed.hpp"

namespace {

using Vec7 = Eigen::Matrix<double, 7, 1>;
using duet::Side;

const duet::test::DualArmRobot& robot_model() {
  static const duet::test::DualArmRobot robot;
  return robot;
}

/// Position and rotation-angle error between two poses [m], [rad].
std::pair<double, double> pose_errors(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  const double dp = (a.translation() - b.translation()).norm();
  const double dr = Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
  return {dp, dr};
}

Vec7 random_q(const duet::Chain<7>& chain, std::mt19937_64& rng) {
  Vec7 q;
  for (int i = 0; i < 7; ++i) {
    const double lo = std::isfinite(chain.q_min()[i]) ? chain.q_min()[i] : -M_PI;
    const double hi = std::isfinite(chain.q_max()[i]) ? chain.q_max()[i] : M_PI;
    q[i] = std::uniform_real_distribution<double>(lo, hi)(rng);
  }
  return q;
}

Eigen::Isometry3d to_eigen(const btTransform& t) {
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out(r, c) = static_cast<double>(t.getBasis()[r][c]);
    out(r, 3) = static_cast<double>(t.getOrigin()[r]);
  }
  return out;
}

/// duet's distances of every checked pair with both arms at (ql, qr).
duet::CollisionData duet_distances(const Vec7& ql, const Vec7& qr) {
  const auto& m = robot_model();
  duet::KinematicsData<7> kl(m.arms.left), kr(m.arms.right);
  duet::forward_kinematics(m.arms.left, kl, ql);
  duet::forward_kinematics(m.arms.right, kr, qr);
  duet::update_link_frames(m.arms.left, kl);
  duet::update_link_frames(m.arms.right, kr);
  auto data = *duet::CollisionData::create(m.model, 0.5);
  duet::place_geometries(m.model, data, m.arms, kl, kr);
  (void)duet::compute_distances(m.model, data);
  return data;
}

/// The smallest duet capsule distance between a left and a right moving
/// link, with both arms at (ql, qr).
double min_left_right_distance(const Vec7& ql, const Vec7& qr) {
  const auto& m = robot_model();
  const duet::CollisionData data = duet_distances(ql, qr);
  double best = 1e9;
  for (std::size_t p = 0; p < m.model.pairs().size(); ++p) {
    const auto& pair = m.model.pairs()[p];
    const auto& ga = m.model.geometries()[static_cast<std::size_t>(pair.a)];
    const auto& gb = m.model.geometries()[static_cast<std::size_t>(pair.b)];
    const bool left_right = (ga.carrier == duet::Carrier::left && gb.carrier == duet::Carrier::right) ||
                            (ga.carrier == duet::Carrier::right && gb.carrier == duet::Carrier::left);
    if (!left_right || ga.joint < 0 || gb.joint < 0) continue;
    if (data.pairs[p].status == duet::PairStatus::far) continue;
    best = std::min(best, data.pairs[p].distance);
  }
  return best;
}

/// The smallest duet distance over every checked pair (self and torso).
double min_distance(const Vec7& ql, const Vec7& qr) {
  const duet::CollisionData data = duet_distances(ql, qr);
  double best = 1e9;
  for (const auto& d : data.pairs)
    if (d.status != duet::PairStatus::far) best = std::min(best, d.distance);
  return best;
}

/// A bent, collision-free working pose (elbows down, tools in front).
Vec7 working_pose() {
  Vec7 q;
  q << 0.0, 0.6, 0.0, 1.8, 0.0, 0.8, 0.0;
  return q;
}

struct Sim {
  duet::sim::SimWorld world = *duet::sim::SimWorld::create();
  duet::sim::BulletRobot robot;
  Sim(const Vec7& ql, const Vec7& qr)
      : robot(*duet::sim::BulletRobot::create(world, robot_model().description, robot_model().arms, ql, qr,
                                              robot_model().allowed)) {}
};

}  // namespace

TEST_CASE("SimWorld validates its configuration", "[bullet]") {
  CHECK_FALSE(duet::sim::SimWorld::create({.time_step_s = 0.0}).has_value());
  CHECK_FALSE(duet::sim::SimWorld::create({.time_step_s = std::nan("")}).has_value());
  auto world = duet::sim::SimWorld::create({.time_step_s = 0.002});
  REQUIRE(world.has_value());
  world->step();
  world->step();
  CHECK(world->steps() == 2);
  CHECK(world->time_s() == Approx(0.004));
}

TEST_CASE("Bullet link poses match duet's forward kinematics", "[bullet]") {
  const auto& m = robot_model();
  std::mt19937_64 rng(duet::test::seed());
  Sim sim(Vec7::Zero(), Vec7::Zero());
  btMultiBody* mb = sim.robot.multibody();
  btAlignedObjectArray<btQuaternion> world_to_local;
  btAlignedObjectArray<btVector3> local_origin;
  duet::KinematicsData<7> kl(m.arms.left), kr(m.arms.right);
  double worst_p = 0.0, worst_r = 0.0;
  int compared = 0;
  for (int s = 0; s < 200; ++s) {
    const Vec7 ql = random_q(m.arms.left, rng);
    const Vec7 qr = random_q(m.arms.right, rng);
    sim.robot.set_positions(ql, qr);
    mb->forwardKinematics(world_to_local, local_origin);
    // q goes through btScalar (float unless BT_USE_DOUBLE_PRECISION): |q| ≤ π.
    const double q_tolerance = 4.0 * M_PI * static_cast<double>(std::numeric_limits<btScalar>::epsilon());
    CHECK((sim.robot.positions(Side::left) - ql).cwiseAbs().maxCoeff() < q_tolerance);
    CHECK((sim.robot.positions(Side::right) - qr).cwiseAbs().maxCoeff() < q_tolerance);
    duet::forward_kinematics(m.arms.left, kl, ql);
    duet::forward_kinematics(m.arms.right, kr, qr);
    duet::update_link_frames(m.arms.left, kl);
    duet::update_link_frames(m.arms.right, kr);
    for (const Side side : {Side::left, Side::right}) {
      const auto& chain = side == Side::left ? m.arms.left : m.arms.right;
      const auto& data = side == Side::left ? kl : kr;
      const Eigen::Isometry3d& root_T_base = side == Side::left ? m.arms.root_T_left_base : m.arms.root_T_right_base;
      for (std::size_t b = 0; b < chain.bodies().size(); ++b) {
        const std::string& name = chain.bodies()[b].link;
        CAPTURE(s, name);
        const Eigen::Isometry3d expected = root_T_base * data.base_T_link[b];
        // Through the public query (Bullet's link frames, walked up each call)...
        const auto [dp, dr] = pose_errors(sim.robot.link_world_pose(name), expected);
        CHECK(dp < 1e-6);
        CHECK(dr < 1e-6);
        // ...and through btMultiBody::forwardKinematics' cached frames.
        const auto frame = sim.robot.link_frame(name);
        REQUIRE(frame.has_value());
        const Eigen::Isometry3d world_T_body =
            frame->bullet_link < 0 ? to_eigen(mb->getBaseWorldTransform())
                                   : to_eigen(mb->getLink(frame->bullet_link).m_cachedWorldTransform);
        const auto [dp2, dr2] = pose_errors(world_T_body * frame->body_T_link, expected);
        CHECK(dp2 < 1e-6);
        CHECK(dr2 < 1e-6);
        worst_p = std::max({worst_p, dp, dp2});
        worst_r = std::max({worst_r, dr, dr2});
        ++compared;
      }
      const auto [dp, dr] = pose_errors(sim.robot.tool_world_pose(side), root_T_base * data.base_T_tool);
      CHECK(dp < 1e-6);
      CHECK(dr < 1e-6);
      // The gripper body (a fixed Bullet link of its own) rides on the end effector.
      const std::string prefix(duet::to_string(side));
      const Eigen::Isometry3d ee_T_gripper =
          *m.description.fixed_transform(prefix + "_end_effector_link", prefix + "_gripper_link");
      const auto [dpg, drg] = pose_errors(sim.robot.link_world_pose(prefix + "_gripper_link"),
                                          sim.robot.link_world_pose(prefix + "_end_effector_link") * ee_T_gripper);
      CHECK(dpg < 1e-6);
      CHECK(drg < 1e-6);
    }
  }
  std::printf("FK: %d link poses compared, worst %.3g m, %.3g rad\n", compared, worst_p, worst_r);
}

TEST_CASE("the velocity motors follow their targets against gravity", "[bullet]") {
  const Vec7 q0 = working_pose();
  REQUIRE(min_distance(q0, q0) > 0.01);  // nothing touches at the start
  for (const Side side : {Side::left, Side::right})
    for (int j = 0; j < 7; ++j) {
      CAPTURE(duet::to_string(side), j);
      Sim sim(q0, q0);
      Vec7 qd_l = Vec7::Zero(), qd_r = Vec7::Zero();
      (side == Side::left ? qd_l : qd_r)[j] = 0.3;
      for (int k = 0; k < 500; ++k) {
        sim.robot.command_velocities(qd_l, qd_r);
        sim.world.step();
      }
      const Vec7 moved = sim.robot.positions(side) - q0;
      const Vec7 other = sim.robot.positions(side == Side::left ? Side::right : Side::left) - q0;
      CHECK(moved[j] == Approx(0.15).epsilon(0.05));
      for (int i = 0; i < 7; ++i)
        if (i != j) CHECK(std::abs(moved[i]) < 1e-3);
      CHECK(other.cwiseAbs().maxCoeff() < 1e-3);
    }
}

TEST_CASE("two worlds fed the same commands stay bit-identical", "[bullet]") {
  std::mt19937_64 rng(duet::test::seed() + 1);
  const auto& m = robot_model();
  Sim a(working_pose(), working_pose());
  Sim b(working_pose(), working_pose());
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  Vec7 qd_l = Vec7::Zero(), qd_r = Vec7::Zero();
  double grip = 0.0;
  for (int k = 0; k < 2000; ++k) {
    if (k % 20 == 0) {
      for (int i = 0; i < 7; ++i) {
        qd_l[i] = 0.5 * m.arms.left.qd_max()[i] * unit(rng);
        qd_r[i] = 0.5 * m.arms.right.qd_max()[i] * unit(rng);
      }
      grip = 0.5 + 0.5 * unit(rng);
    }
    for (Sim* s : {&a, &b}) {
      s->robot.command_velocities(qd_l, qd_r);
      s->robot.command_gripper(Side::left, grip);
      s->robot.command_gripper(Side::right, 1.0 - grip);
      s->world.step();
    }
  }
  for (const Side side : {Side::left, Side::right}) {
    const Vec7 qa = a.robot.positions(side), qb = b.robot.positions(side);
    const Vec7 va = a.robot.velocities(side), vb = b.robot.velocities(side);
    for (int i = 0; i < 7; ++i) {
      CHECK(qa[i] == qb[i]);  // bitwise: no tolerance
      CHECK(va[i] == vb[i]);
    }
    CHECK(a.robot.gripper_opening(side) == b.robot.gripper_opening(side));
    // and the arms did move
    CHECK((qa - working_pose()).cwiseAbs().maxCoeff() > 0.05);
  }
}

TEST_CASE("the grippers open to 0.085 m and close to nothing within a second", "[bullet]") {
  Sim sim(working_pose(), working_pose());
  for (const Side side : {Side::left, Side::right}) sim.robot.command_gripper(side, 0.0);
  for (int k = 0; k < 500; ++k) sim.world.step();
  for (const Side side : {Side::left, Side::right}) {
    CHECK(sim.robot.gripper_opening(side) == Approx(0.085).margin(1e-3));
    sim.robot.command_gripper(side, 1.0);
  }
  for (int k = 0; k < 1000; ++k) sim.world.step();
  for (const Side side : {Side::left, Side::right}) CHECK(sim.robot.gripper_opening(side) < 2e-3);
  // Half-way: half the opening.
  for (const Side side : {Side::left, Side::right}) sim.robot.command_gripper(side, 0.5);
  for (int k = 0; k < 1000; ++k) sim.world.step();
  for (const Side side : {Side::left, Side::right})
    CHECK(sim.robot.gripper_opening(side) == Approx(0.0425).margin(2e-3));
}

TEST_CASE("contacts between the arms are classified as self-collisions", "[bullet]") {
  const auto& m = robot_model();
  std::mt19937_64 rng(duet::test::seed() + 2);
  // Duet's capsules (an oracle apart from Bullet) find both arms overlapping deeply.
  Vec7 ql, qr;
  int tries = 0;
  do {
    ql = random_q(m.arms.left, rng);
    qr = random_q(m.arms.right, rng);
    REQUIRE(++tries < 100000);
  } while (min_left_right_distance(ql, qr) > -0.05);
  CAPTURE(tries, ql.transpose(), qr.transpose());
  Sim sim(ql, qr);
  sim.world.world().performDiscreteCollisionDetection();
  std::vector<duet::sim::RobotContact> contacts;
  sim.robot.contacts(sim.world, contacts);
  bool left_right = false;
  for (const auto& c : contacts) {
    CAPTURE(c.part_a.link, c.part_b.link);
    const bool arms = c.part_a.part != duet::sim::BodyPart::none && c.part_b.part != duet::sim::BodyPart::none &&
                      c.part_a.part != duet::sim::BodyPart::torso && c.part_b.part != duet::sim::BodyPart::torso &&
                      c.part_a.side != c.part_b.side;
    if (arms) {
      if (!left_right) std::printf("arms overlap: %s <-> %s, %.3f m deep\n", std::string(c.part_a.link).c_str(),
                                   std::string(c.part_b.link).c_str(), c.depth_m);
      left_right = true;
      CHECK(c.self);
    }
  }
  CHECK(left_right);

  // The torso, a finger, and something that is not the robot.
  btMultiBody* mb = sim.robot.multibody();
  CHECK(sim.robot.classify(mb->getBaseCollider()).part == duet::sim::BodyPart::torso);
  const auto finger = sim.robot.classify(mb->getLink(sim.robot.finger_link_index(Side::right, 1)).m_collider);
  CHECK(finger.part == duet::sim::BodyPart::finger);
  CHECK(finger.side == Side::right);
  const auto gripper = sim.robot.classify(mb->getLink(sim.robot.gripper_body_link_index(Side::left)).m_collider);
  CHECK(gripper.part == duet::sim::BodyPart::arm_link);
  CHECK(gripper.link == "left_gripper_link");
  const auto stranger = std::make_unique<btCollisionObject>();  // on the heap: g++ 12 warns (-Warray-bounds) on a stack one
  CHECK(sim.robot.classify(stranger.get()).part == duet::sim::BodyPart::none);
  CHECK(sim.robot.classify(nullptr).part == duet::sim::BodyPart::none);
  // Same-gripper finger pairs are not self-collisions; arm against torso is.
  using duet::sim::BodyPart;
  using duet::sim::PartOf;
  CHECK_FALSE(duet::sim::is_self_collision(PartOf{BodyPart::finger, Side::left, "a"},
                                           PartOf{BodyPart::finger, Side::left, "b"}));
  CHECK(duet::sim::is_self_collision(PartOf{BodyPart::arm_link, Side::left, "a"},
                                     PartOf{BodyPart::torso, Side::left, "torso_link"}));
  CHECK_FALSE(duet::sim::is_self_collision(PartOf{BodyPart::arm_link, Side::left, "a"},
                                           PartOf{BodyPart::none, Side::left, ""}));
}

TEST_CASE("a working pose at rest has no self-contact", "[bullet]") {
  Sim sim(working_pose(), working_pose());
  for (int k = 0; k < 200; ++k) sim.world.step();
  std::vector<duet::sim::RobotContact> contacts;
  sim.robot.contacts(sim.world, contacts);
  for (const auto& c : contacts) {
    CAPTURE(c.part_a.link, c.part_b.link);
    CHECK_FALSE(c.self);
  }
}

TEST_CASE("timing of one 1 ms step (printed, not asserted)", "[bullet][timing]") {
  Sim sim(working_pose(), working_pose());
  std::mt19937_64 rng(duet::test::seed() + 3);
  std::uniform_real_distribution<double> unit(-0.3, 0.3);
  Vec7 qd_l, qd_r;
  const int steps = 3000;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < steps; ++k) {
    if (k % 50 == 0)
      for (int i = 0; i < 7; ++i) {
        qd_l[i] = unit(rng);
        qd_r[i] = unit(rng);
      }
    sim.robot.command_velocities(qd_l, qd_r);
    sim.world.step();
  }
  const double us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / steps;
  std::printf("Bullet: %.1f us of wall time per 1 ms step (%.1fx real time); density %.0f kg/m3, arm %.2f kg, "
              "gripper body %.3f kg\n",
              us, 1000.0 / us, sim.robot.density_kg_m3(), sim.robot.arm_mass_kg(), sim.robot.gripper_mass_kg());
}

