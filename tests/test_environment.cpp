// Environment obstacles (a table, a wall, a pole) in the collision model:
// root-fixed geometries that the self-collision damper keeps each arm away
// from, exactly as it keeps them from the torso. The oracle is geometry
// written here, not duet's code: planes in closed form (n·p − offset − r,
// the lower of a capsule's two ends), points and segments in closed form and
// boxes by the converged searches of support/closed_form_distance.hpp.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/collision/distance.hpp>
#include <duet/ik/detail/joint_space.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/penalties/self_collision.hpp>

#include "support/closed_form_distance.hpp"
#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {
using Vector7 = Eigen::Matrix<double, 7, 1>;
using Vector14 = Eigen::Matrix<double, 14, 1>;
using duet::Obstacle;
using duet::ShapeType;

struct Arms {
  duet::UrdfDescription description = *duet::UrdfDescription::from_file(duet::test::robot_file("dual_arm.urdf"));
  duet::DualArmModel<7> arms = *duet::load_dual_arm<7>(description, "left_base_link", "left_tool_frame",
                                                       "right_base_link", "right_tool_frame");
  duet::AllowedCollisions allowed = *duet::AllowedCollisions::from_srdf(duet::test::robot_file("dual_arm.srdf"));
};

Arms& arms() {
  static Arms a;
  return a;
}

/// A collision model with obstacles, its data and both arms' kinematics.
struct World {
  duet::CollisionModel model;
  duet::CollisionData data;
  duet::KinematicsData<7> left{arms().arms.left}, right{arms().arms.right};

  explicit World(const std::vector<Obstacle>& obstacles, double influence = 10.0)
      : model(*duet::CollisionModel::build(arms().description, arms().arms, arms().allowed, obstacles)),
        data(*duet::CollisionData::create(model, influence)) {}

  bool pass(const Vector7& ql, const Vector7& qr) {
    duet::forward_kinematics(arms().arms.left, left, ql);
    duet::update_link_frames(arms().arms.left, left);
    duet::forward_kinematics(arms().arms.right, right, qr);
    duet::update_link_frames(arms().arms.right, right);
    duet::place_geometries(model, data, arms().arms, left, right);
    return duet::compute_distances(model, data);
  }
  /// The index of the geometry named `link` (the first, for links with two).
  [[nodiscard]] int geometry(const std::string& link) const {
    for (std::size_t g = 0; g < model.geometries().size(); ++g)
      if (model.geometries()[g].link == link) return static_cast<int>(g);
    return -1;
  }
  /// The model pair of geometries a and b, or −1.
  [[nodiscard]] int pair(int a, int b) const {
    for (std::size_t p = 0; p < model.pairs().size(); ++p)
      if ((model.pairs()[p].a == a && model.pairs()[p].b == b) || (model.pairs()[p].a == b && model.pairs()[p].b == a))
        return static_cast<int>(p);
    return -1;
  }
};

/// What the oracle knows of an obstacle: the pose and shape this test chose,
/// or for a plane its normal and offset (never the box Obstacle::plane makes).
struct Truth {
  Obstacle obstacle;
  bool is_plane = false;
  Eigen::Vector3d n = Eigen::Vector3d::UnitZ();  ///< unit normal of the plane, root frame
  double offset = 0.0;                           ///< n·x = offset on the plane [m]
  double thickness = 1.0;
};

Truth plane_truth(const std::string& name, const Eigen::Vector3d& normal, double offset) {
  Truth t;
  t.obstacle = Obstacle::plane(name, normal, offset);
  t.is_plane = true;
  t.n = normal / std::sqrt(normal.x() * normal.x() + normal.y() * normal.y() + normal.z() * normal.z());
  t.offset = offset;
  return t;
}

Truth box_truth(const std::string& name, const Eigen::Vector3d& centre, double yaw, const Eigen::Vector3d& size) {
  Truth t;
  t.obstacle.name = name;
  t.obstacle.root_T_shape.translation() = centre;
  t.obstacle.root_T_shape.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.obstacle.shape.type = ShapeType::box;
  t.obstacle.shape.box_size = size;
  return t;
}

/// The ends of a sphere's or capsule's core segment, root frame, from its pose.
std::pair<Eigen::Vector3d, Eigen::Vector3d> ends(const duet::CollisionShape& s, const Eigen::Isometry3d& T) {
  const double half = s.type == ShapeType::capsule ? s.length / 2 : 0.0;
  return {T * Eigen::Vector3d(0, 0, -half), T * Eigen::Vector3d(0, 0, half)};
}

/// The exact surface distance from a round arm geometry (sphere or capsule
/// at T) to the obstacle, from geometry alone (≤ 0 when they touch). For a
/// plane, `below` receives how far the core's lowest end is under the plane.
double oracle_distance(const duet::CollisionShape& s, const Eigen::Isometry3d& T, const Truth& truth,
                       double* below = nullptr) {
  REQUIRE(s.type != ShapeType::box);  // the arms are capsules
  const auto [p0, p1] = ends(s, T);
  if (truth.is_plane) {
    const double h = std::min(truth.n.dot(p0), truth.n.dot(p1)) - truth.offset;
    if (below != nullptr) *below = -h;
    return h - s.radius;
  }
  const Obstacle& o = truth.obstacle;
  switch (o.shape.type) {
    case ShapeType::sphere:
      return duet::test::point_segment_distance(o.root_T_shape.translation(), p0, p1) - s.radius - o.shape.radius;
    case ShapeType::capsule: {
      const auto [q0, q1] = ends(o.shape, o.root_T_shape);
      return duet::test::segment_segment_distance(p0, p1, q0, q1) - s.radius - o.shape.radius;
    }
    case ShapeType::box:
      return duet::test::segment_box_distance(p0, p1, o.root_T_shape, o.shape.box_size / 2) - s.radius;
  }
  return 0.0;
}

bool moves(const duet::CollisionGeometry& g) { return g.carrier != duet::Carrier::root && g.joint >= 0; }

/// A table in front of the robot: top at z = 0.6 m, 0.8 × 1.4 m, 5 cm thick.
Truth table_box() { return box_truth("table", {0.65, 0.0, 0.575}, 0.0, {0.8, 1.4, 0.05}); }
}  // namespace

TEST_CASE("Environment: distances from every arm geometry to a table, a plane, a pole and a ball are exact",
          "[collision][environment][exact]") {
  const auto seed = duet::test::seed() + 100;
  std::mt19937_64 rng(seed);
  std::vector<Truth> truths = {
      box_truth("table", {0.6, 0.1, 0.45}, 0.3, {0.9, 1.5, 0.04}),
      plane_truth("floor_tilted", {0.2, -0.1, 1.0}, 0.5),  // not unit length: normalised by Obstacle::plane
      plane_truth("wall", {-1.0, 0.0, 0.0}, -0.9),         // x ≤ 0.9 is free, the wall beyond
  };
  Truth pole;
  pole.obstacle.name = "pole";
  pole.obstacle.root_T_shape.translation() << 0.5, -0.5, 1.0;
  pole.obstacle.root_T_shape.linear() = Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix();
  pole.obstacle.shape.type = ShapeType::capsule;
  pole.obstacle.shape.radius = 0.04;
  pole.obstacle.shape.length = 0.8;
  truths.push_back(pole);
  Truth ball;
  ball.obstacle.name = "ball";
  ball.obstacle.root_T_shape.translation() << 0.45, 0.45, 1.2;
  ball.obstacle.shape.type = ShapeType::sphere;
  ball.obstacle.shape.radius = 0.1;
  truths.push_back(ball);
  std::vector<Obstacle> obstacles;
  for (const Truth& t : truths) obstacles.push_back(t.obstacle);
  World world(obstacles);
  World culled(obstacles, 0.12);
  const auto& geometries = world.model.geometries();

  // Placed where the test put them (a plane: its top face on the plane).
  Vector7 ql = Vector7::Zero(), qr = Vector7::Zero();
  (void)world.pass(ql, qr);
  for (const Truth& t : truths) {
    const int g = world.geometry(t.obstacle.name);
    REQUIRE(g >= 0);
    const Eigen::Isometry3d& T = world.data.root_T_shape[static_cast<std::size_t>(g)];
    if (!t.is_plane) {
      CHECK(T.matrix() == t.obstacle.root_T_shape.matrix());
      continue;
    }
    const auto& shape = geometries[static_cast<std::size_t>(g)].shape;
    REQUIRE(shape.type == ShapeType::box);
    // The top face's four corners lie on the plane, the bottom ones a thickness below it.
    for (const double sz : {1.0, -1.0})
      for (const double sx : {1.0, -1.0})
        for (const double sy : {1.0, -1.0}) {
          const Eigen::Vector3d corner = T * Eigen::Vector3d(sx * shape.box_size.x() / 2, sy * shape.box_size.y() / 2,
                                                             sz * shape.box_size.z() / 2);
          const double expected = sz > 0 ? 0.0 : -t.thickness;
          CHECK(t.n.dot(corner) - t.offset == Approx(expected).margin(1e-12));
        }
    CHECK(shape.box_size.x() == 20.0);
    CHECK(shape.box_size.y() == 20.0);
  }

  int compared = 0, colliding = 0, culled_far = 0;
  double worst = 0.0, deepest_below = -1e9;
  std::string worst_pair;
  for (int trial = 0; trial < 300; ++trial) {
    duet::detail::random_configuration(arms().arms.left, rng, ql);
    duet::detail::random_configuration(arms().arms.right, rng, qr);
    (void)world.pass(ql, qr);    // every pair queried
    (void)culled.pass(ql, qr);   // culled at 0.12 m
    for (std::size_t g = 0; g < geometries.size(); ++g) {
      if (!moves(geometries[g])) continue;
      const auto& shape = geometries[g].shape;
      const Eigen::Isometry3d& T = world.data.root_T_shape[g];
      for (const Truth& t : truths) {
        const int o = world.geometry(t.obstacle.name);
        const int p = world.pair(static_cast<int>(g), o);
        REQUIRE(p >= 0);  // every moving arm geometry against every obstacle
        double below = 0.0;
        const double expected = oracle_distance(shape, T, t, &below);
        if (t.is_plane) deepest_below = std::max(deepest_below, below);
        const auto& pd = world.data.pairs[static_cast<std::size_t>(p)];
        CAPTURE(seed, trial, world.model.describe(world.model.pairs()[static_cast<std::size_t>(p)]), expected,
                pd.distance);
        if (expected < -1e-9) {
          CHECK(pd.collides());
          ++colliding;
        } else if (expected > 1e-9) {
          REQUIRE(pd.status == duet::PairStatus::near);
          CHECK(std::abs(pd.distance - expected) <= 1e-9);
          CHECK(pd.distance <= expected + 1e-12);  // never above: the unsafe direction
          if (std::abs(pd.distance - expected) > worst) {
            worst = std::abs(pd.distance - expected);
            worst_pair = world.model.describe(world.model.pairs()[static_cast<std::size_t>(p)]);
          }
          ++compared;
          const auto& cd = culled.data.pairs[static_cast<std::size_t>(p)];
          if (cd.status == duet::PairStatus::far) {
            CHECK(expected > 0.12);                // culled only when truly far
            CHECK(cd.distance <= expected + 1e-9);  // with a lower bound
            ++culled_far;
          }
        }
      }
    }
  }
  INFO("seed " << seed << ": compared " << compared << " obstacle pairs (" << colliding << " colliding, " << culled_far
               << " culled), worst |error| " << worst << " m (" << worst_pair
               << "), deepest core end under a plane " << deepest_below << " m");
  // The plane's box stands for the half-space only down to its thickness.
  CHECK(deepest_below < 1.0);
  CHECK(compared > 10000);
  CHECK(colliding > 100);
  CHECK(culled_far > 1000);
  CHECK(worst <= 1e-9);
}

TEST_CASE("Environment: obstacle pairs are the moving arm geometries times the obstacles",
          "[collision][environment]") {
  const Arms& a = arms();
  const std::vector<Obstacle> obstacles = {table_box().obstacle, Obstacle::plane("wall", {-1, 0, 0}, -1.0)};
  const auto plain = *duet::CollisionModel::build(a.description, a.arms, a.allowed);
  const auto none = *duet::CollisionModel::build(a.description, a.arms, a.allowed, {});
  const auto model = *duet::CollisionModel::build(a.description, a.arms, a.allowed, obstacles);
  CHECK(plain.obstacle_count() == 0);
  CHECK(none.obstacle_count() == 0);
  CHECK(model.obstacle_count() == 2);

  // Without obstacles nothing changes; with them, the robot's geometries and
  // pairs come first, as they were.
  REQUIRE(none.geometries().size() == plain.geometries().size());
  REQUIRE(none.pairs().size() == plain.pairs().size());
  REQUIRE(model.geometries().size() == plain.geometries().size() + 2);
  for (std::size_t g = 0; g < plain.geometries().size(); ++g) {
    for (const auto* m : {&none, &model}) {
      const auto& x = m->geometries()[g];
      const auto& y = plain.geometries()[g];
      CHECK(x.link == y.link);
      CHECK(x.carrier == y.carrier);
      CHECK(x.joint == y.joint);
      CHECK(x.link_T_shape.matrix() == y.link_T_shape.matrix());
      CHECK_FALSE(x.obstacle);
    }
  }
  for (std::size_t p = 0; p < plain.pairs().size(); ++p)
    for (const auto* m : {&none, &model}) {
      CHECK(m->pairs()[p].a == plain.pairs()[p].a);
      CHECK(m->pairs()[p].b == plain.pairs()[p].b);
      CHECK_FALSE(m->is_environment_pair(m->pairs()[p]));
    }
  for (const auto& pair : plain.pairs()) CHECK_FALSE(plain.is_environment_pair(pair));

  // The obstacles: root geometry, named, where they were put.
  for (std::size_t k = 0; k < obstacles.size(); ++k) {
    const auto& g = model.geometries()[plain.geometries().size() + k];
    CHECK(g.obstacle);
    CHECK(g.link == obstacles[k].name);
    CHECK(g.carrier == duet::Carrier::root);
    CHECK(g.body == -1);
    CHECK(g.joint == -1);
    CHECK(g.link_T_shape.matrix() == obstacles[k].root_T_shape.matrix());
  }

  // Each moving arm geometry gets one pair with each obstacle; nothing that
  // does not move (torso, base, the arms' fixed bases, the other obstacle) does.
  const auto is_obstacle = [&](int g) {
    const std::string& link = model.geometries()[static_cast<std::size_t>(g)].link;
    return link == "table" || link == "wall";
  };
  int moving = 0;
  for (const auto& g : model.geometries()) moving += moves(g);
  CHECK(moving == 16);
  std::vector<int> pairs_of(model.geometries().size(), 0);
  int environment = 0;
  for (const auto& pair : model.pairs()) {
    const bool env = is_obstacle(pair.a) || is_obstacle(pair.b);
    CAPTURE(model.describe(pair));
    CHECK(model.is_environment_pair(pair) == env);
    if (!env) continue;
    ++environment;
    CHECK_FALSE((is_obstacle(pair.a) && is_obstacle(pair.b)));
    const int arm = is_obstacle(pair.a) ? pair.b : pair.a;
    CHECK(moves(model.geometries()[static_cast<std::size_t>(arm)]));
    ++pairs_of[static_cast<std::size_t>(arm)];
  }
  CHECK(environment == moving * 2);
  for (std::size_t g = 0; g < model.geometries().size(); ++g)
    if (moves(model.geometries()[g])) CHECK(pairs_of[g] == 2);
  CHECK(model.pairs().size() == plain.pairs().size() + static_cast<std::size_t>(2 * moving));

  // The allowed list applies by name: the left gripper may touch the table.
  duet::AllowedCollisions allowed = a.allowed;
  allowed.allow("table", "left_gripper_link");
  allowed.allow("base_link", "table");  // never a pair anyway
  const auto lab = *duet::CollisionModel::build(a.description, a.arms, allowed, obstacles);
  CHECK(lab.pairs().size() == model.pairs().size() - 1);
  for (const auto& pair : lab.pairs()) CHECK(lab.describe(pair) != "left_gripper_link <-> table");
  int gripper_pairs = 0;
  for (const auto& pair : model.pairs()) gripper_pairs += model.describe(pair) == "left_gripper_link <-> table";
  CHECK(gripper_pairs == 1);
}

namespace {
/// Both tools 0.4 m above the table top, pointing straight down (z of the
/// tool = −z of the root), at (0.5, ±0.3, 1.0) m: found once by a damped
/// least-squares IK from arms-forward, kept here as numbers.
void above_table(Vector7& ql, Vector7& qr) {
  ql << 0.96977363558538565, 1.5995930223032657, -1.0353162780828464, 1.0901199841943852, -0.65907337127590171,
      1.7128813029688359, -2.6723610275714891;
  qr << -1.0394540103992309, 1.6221339016729315, 1.0068585020751923, 1.1390804079737198, 0.61437130689819208,
      1.7400703680005485, 2.6328864174459845;
}

/// The naive operator: each tool straight down at `speed` [m/s], orientation
/// held, joint velocities from a (lightly damped) pseudo-inverse of the
/// tool Jacobian. No care for the table.
Vector14 straight_down(const Vector7& ql, const Vector7& qr, double speed) {
  const auto& r = arms().arms;
  Vector14 qd;
  for (const bool is_left : {true, false}) {
    const auto& chain = is_left ? r.left : r.right;
    duet::KinematicsData<7> kin(chain);
    duet::compute_tool_jacobian(chain, kin, is_left ? ql : qr);
    const Eigen::Isometry3d& root_T_base = is_left ? r.root_T_left_base : r.root_T_right_base;
    Eigen::Matrix<double, 6, 1> twist = Eigen::Matrix<double, 6, 1>::Zero();
    twist.head<3>() = root_T_base.linear().transpose() * Eigen::Vector3d(0, 0, -speed);
    const Eigen::Matrix<double, 6, 7> J = kin.base_J_tool;
    qd.segment<7>(is_left ? 0 : 7) =
        J.transpose() * (J * J.transpose() + 1e-6 * Eigen::Matrix<double, 6, 6>::Identity()).ldlt().solve(twist);
  }
  return qd;
}

Eigen::Vector3d tool_in_root(bool is_left, const Vector7& q) {
  const auto& r = arms().arms;
  duet::KinematicsData<7> kin(is_left ? r.left : r.right);
  duet::forward_kinematics(is_left ? r.left : r.right, kin, q);
  return (is_left ? r.root_T_left_base : r.root_T_right_base) * kin.base_T_tool.translation();
}

struct Descent {
  double min_distance = 1e9;  ///< oracle, over every arm geometry and tick [m]
  std::string min_link;
  int ticks_below = 0;          ///< ticks with an oracle distance below ds_min
  int first_contact = -1;       ///< the first tick with an oracle distance ≤ 0
  double final_distance[2] = {1e9, 1e9};  ///< per arm, at the end [m]
  double final_tool_gap[2] = {0, 0};      ///< the tool's height above the surface, less the gripper's radius [m]
  double final_approach[2] = {0, 0};      ///< the tool's speed towards the surface over the last tick [m/s]
  int damped_ticks = 0, scaled_ticks = 0;
};

/// 1 kHz kinematic plant q += dt·q̇ under the straight-down command, with the
/// damper (both arms) or without it; the oracle measures every tick.
Descent descend(const Truth& table, bool damped, int ticks) {
  World world({table.obstacle}, 0.12);
  auto damper = *duet::SelfCollisionDamper<7>::create(world.model, 7);
  world.data = damper.make_data(world.model);
  const double dt = 1e-3, ds_min = damper.config().minimum_distance;
  Vector7 ql, qr;
  above_table(ql, qr);
  const auto& geometries = world.model.geometries();
  const Eigen::Vector3d up = table.is_plane ? table.n : Eigen::Vector3d::UnitZ();
  const double top = table.is_plane ? table.offset : 0.6;
  const double gripper_radius = geometries[static_cast<std::size_t>(world.geometry("left_gripper_link"))].shape.radius;
  Descent out;
  Eigen::Vector3d tool_before[2];
  for (int k = 0; k < ticks; ++k) {
    const bool free = world.pass(ql, qr);
    double closest[2] = {1e9, 1e9};
    for (std::size_t g = 0; g < geometries.size(); ++g) {
      if (geometries[g].carrier == duet::Carrier::root) continue;
      const double d = oracle_distance(geometries[g].shape, world.data.root_T_shape[g], table);
      const int arm = geometries[g].carrier == duet::Carrier::left ? 0 : 1;
      closest[arm] = std::min(closest[arm], d);
      if (d < out.min_distance) {
        out.min_distance = d;
        out.min_link = geometries[g].link;
      }
    }
    out.ticks_below += std::min(closest[0], closest[1]) < ds_min;
    if (std::min(closest[0], closest[1]) <= 0.0) {
      out.first_contact = k;
      break;
    }
    for (int arm = 0; arm < 2; ++arm) out.final_distance[arm] = closest[arm];
    Vector14 qd = straight_down(ql, qr, 0.3);
    if (damped) {
      REQUIRE(free);
      const Vector14 asked = qd;
      const auto result = damper.apply(world.model, world.data, arms().arms, world.left, world.right, qd, dt,
                                       duet::DampedArms::both);
      REQUIRE_FALSE(result.stopped());
      CHECK(result.guarantee_met);
      out.damped_ticks += qd != asked;
      out.scaled_ticks += result.scale < 1.0;
    }
    for (int arm = 0; arm < 2; ++arm) tool_before[arm] = tool_in_root(arm == 0, arm == 0 ? ql : qr);
    ql += dt * qd.head<7>();
    qr += dt * qd.tail<7>();
    for (int arm = 0; arm < 2; ++arm) {
      const Eigen::Vector3d tool = tool_in_root(arm == 0, arm == 0 ? ql : qr);
      out.final_approach[arm] = -up.dot(tool - tool_before[arm]) / dt;
      out.final_tool_gap[arm] = up.dot(tool) - top - gripper_radius;
    }
  }
  return out;
}
}  // namespace

TEST_CASE("Environment: tools driven straight down into a table stop at the damper's stop distance",
          "[collision][environment][damper]") {
  const duet::SelfCollisionConfig config;  // the damper's defaults
  for (const Truth& table : {table_box(), plane_truth("table_top", {0.1, 0.0, 1.0}, (0.1 * 0.5 + 1.0 * 0.6) / std::sqrt(1.01))}) {
    CAPTURE(table.obstacle.name);
    // The start: both tools 0.4 m above the surface, pointing down, and
    // nothing of either arm nearer to it than the tools' grippers.
    Vector7 ql, qr;
    above_table(ql, qr);
    const Eigen::Vector3d up = table.is_plane ? table.n : Eigen::Vector3d::UnitZ();
    const double top = table.is_plane ? table.offset : 0.6;
    for (const bool is_left : {true, false}) {
      const double height = up.dot(tool_in_root(is_left, is_left ? ql : qr)) - top;
      CAPTURE(is_left, height);
      CHECK(height > 0.3);
      CHECK(height < 0.5);
    }
    // Within reach: without the damper, the same command goes into the table.
    const Descent undamped = descend(table, false, 3000);
    INFO("undamped: first contact at tick " << undamped.first_contact << " (" << undamped.min_link << ")");
    REQUIRE(undamped.first_contact > 0);

    const Descent d = descend(table, true, 4000);
    INFO("damped: smallest distance to " << table.obstacle.name << " " << d.min_distance << " m (" << d.min_link
                                         << "), final " << d.final_distance[0] << " / " << d.final_distance[1]
                                         << " m, tool gaps " << d.final_tool_gap[0] << " / " << d.final_tool_gap[1]
                                         << " m, approach " << d.final_approach[0] << " / " << d.final_approach[1]
                                         << " m/s, damped ticks " << d.damped_ticks << ", scaled " << d.scaled_ticks);
    std::printf("environment descent onto %s: smallest distance %.6f m (%s), ds_min %.3f, ds %.3f, final %.6f / %.6f m\n",
                table.obstacle.name.c_str(), d.min_distance, d.min_link.c_str(), config.minimum_distance,
                config.stop_distance, d.final_distance[0], d.final_distance[1]);
    CHECK(d.first_contact == -1);
    CHECK(d.ticks_below == 0);
    CHECK(d.min_distance >= config.minimum_distance);
    CHECK(d.damped_ticks > 1000);
    for (int arm = 0; arm < 2; ++arm) {
      CAPTURE(arm);
      // Stopped at ds, by the tool: motion towards the table has died out.
      CHECK(d.final_distance[arm] >= config.minimum_distance);
      CHECK(std::abs(d.final_distance[arm] - config.stop_distance) < 0.002);
      CHECK(d.final_tool_gap[arm] == Approx(d.final_distance[arm]).margin(1e-3));
      CHECK(std::abs(d.final_approach[arm]) < 1e-3);
    }
  }
}

TEST_CASE("Environment: invalid obstacles are typed errors that name the obstacle", "[collision][environment]") {
  const Arms& a = arms();
  const auto refused = [&](const std::vector<Obstacle>& obstacles) {
    return duet::CollisionModel::build(a.description, a.arms, a.allowed, obstacles);
  };
  const auto sphere = [](std::string name, double radius) {
    Obstacle o;
    o.name = std::move(name);
    o.root_T_shape.translation() << 0.5, 0, 0.5;
    o.shape.type = ShapeType::sphere;
    o.shape.radius = radius;
    return o;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  struct Bad {
    const char* what;
    std::vector<Obstacle> obstacles;
    std::string named;
  };
  std::vector<Bad> bad;
  bad.push_back({"empty name", {sphere("", 0.1)}, ""});
  bad.push_back({"duplicate name", {sphere("ball", 0.1), sphere("box", 0.1), sphere("ball", 0.2)}, "ball"});
  bad.push_back({"a URDF link with collisions", {sphere("torso_link", 0.1)}, "torso_link"});
  bad.push_back({"a URDF link without collisions", {sphere("left_tool_frame", 0.1)}, "left_tool_frame"});
  const auto posed = [&](const char* what, auto change) {
    Obstacle o = sphere("ball", 0.1);
    change(o.root_T_shape);
    bad.push_back({what, {o}, "ball"});
  };
  posed("NaN translation", [&](Eigen::Isometry3d& T) { T.translation().y() = nan; });
  posed("infinite translation", [&](Eigen::Isometry3d& T) { T.translation().z() = -inf; });
  posed("NaN rotation", [&](Eigen::Isometry3d& T) { T.linear()(1, 2) = nan; });
  posed("scaled", [](Eigen::Isometry3d& T) { T.linear() *= 2.0; });
  posed("sheared", [](Eigen::Isometry3d& T) { T.linear()(0, 1) = 0.1; });
  posed("reflected", [](Eigen::Isometry3d& T) { T.linear() = Eigen::Vector3d(1, 1, -1).asDiagonal(); });
  posed("off a rotation by 1e-8", [](Eigen::Isometry3d& T) { T.linear()(2, 0) = 1e-8; });
  posed("zero", [](Eigen::Isometry3d& T) { T.linear().setZero(); });
  posed("not homogeneous", [](Eigen::Isometry3d& T) { T.matrix()(3, 0) = 0.5; });
  const auto shaped = [&](const char* what, ShapeType type, auto change) {
    Obstacle o = sphere("thing", 0.1);
    o.shape.type = type;
    o.shape.length = 0.3;
    o.shape.box_size << 0.1, 0.2, 0.3;
    change(o.shape);
    bad.push_back({what, {sphere("fine", 0.1), o}, "thing"});
  };
  for (const double v : {0.0, -0.1, nan, inf}) {
    shaped("sphere radius", ShapeType::sphere, [&](duet::CollisionShape& s) { s.radius = v; });
    shaped("capsule radius", ShapeType::capsule, [&](duet::CollisionShape& s) { s.radius = v; });
    shaped("capsule length", ShapeType::capsule, [&](duet::CollisionShape& s) { s.length = v; });
    for (int axis = 0; axis < 3; ++axis)
      shaped("box size", ShapeType::box, [&](duet::CollisionShape& s) { s.box_size[axis] = v; });
  }
  shaped("not a shape type", static_cast<ShapeType>(7), [](duet::CollisionShape&) {});
  // Planes that cannot be made: the obstacle comes out invalid, and build says so.
  const auto planed = [&](const char* what, const Eigen::Vector3d& n, double offset, double half_extent,
                          double thickness) {
    bad.push_back({what, {Obstacle::plane("floor", n, offset, half_extent, thickness)}, "floor"});
  };
  const Eigen::Vector3d z = Eigen::Vector3d::UnitZ();
  planed("zero normal", Eigen::Vector3d::Zero(), 0.0, 10.0, 1.0);
  planed("NaN normal", Eigen::Vector3d(0, nan, 1), 0.0, 10.0, 1.0);
  planed("infinite normal", Eigen::Vector3d(0, 0, inf), 0.0, 10.0, 1.0);
  planed("NaN offset", z, nan, 10.0, 1.0);
  planed("infinite offset", z, inf, 10.0, 1.0);
  for (const double v : {0.0, -1.0, nan, inf}) {
    planed("half extent", z, 0.0, v, 1.0);
    planed("thickness", z, 0.0, 10.0, v);
  }

  for (const Bad& b : bad) {
    CAPTURE(b.what, b.named);
    const auto model = refused(b.obstacles);
    CHECK_FALSE(model);
    if (model) continue;
    CAPTURE(model.error().what());
    CHECK(model.error().code == duet::ModelErrorCode::invalid_geometry);
    CHECK(model.error().element == "obstacle '" + b.named + "'");
    CHECK_FALSE(model.error().message.empty());
  }

  // And what is fine stays fine: a rotation off by rounding, tiny and huge
  // normals, every shape type, a plane facing down (a ceiling).
  Obstacle rounded = sphere("rounded", 0.1);
  rounded.root_T_shape.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  rounded.root_T_shape.linear()(0, 0) += 1e-13;
  Obstacle pole = sphere("pole", 0.05);
  pole.shape.type = ShapeType::capsule;
  pole.shape.length = 1.0;
  Obstacle crate = sphere("crate", 0.0);
  crate.shape.type = ShapeType::box;
  crate.shape.box_size << 0.3, 0.3, 0.3;
  const auto fine = refused({rounded, pole, crate, Obstacle::plane("ceiling", {0, 0, -1e-200}, -2.5),
                             Obstacle::plane("wall", {1e200, 1e200, 0}, -1.0, 3.0, 0.2)});
  REQUIRE(fine);
  CHECK(fine->obstacle_count() == 5);
  // The ceiling: a box whose bottom face is the plane z = 2.5 (n = −z, offset −2.5).
  const auto& ceiling = fine->geometries()[fine->geometries().size() - 2];
  CHECK(ceiling.link == "ceiling");
  const Eigen::Vector3d face = ceiling.link_T_shape * Eigen::Vector3d(0, 0, ceiling.shape.box_size.z() / 2);
  CHECK(face.isApprox(Eigen::Vector3d(0, 0, 2.5), 1e-12));
  const auto& wall = fine->geometries().back();
  CHECK(wall.shape.box_size.isApprox(Eigen::Vector3d(6.0, 6.0, 0.2)));
  const Eigen::Vector3d wall_face = wall.link_T_shape * Eigen::Vector3d(0, 0, wall.shape.box_size.z() / 2);
  CHECK(wall_face.isApprox(Eigen::Vector3d(-1.0, -1.0, 0.0) / std::sqrt(2.0), 1e-12));  // the foot of the origin
}
