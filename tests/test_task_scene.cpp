// The task scenes: each task's success test (false at the start, true in the
// goal state put there by hand, false for a near miss), an "ideal hand" run
// of the scripts with kinematic stand-in grippers, and every keyframe of
// every script reachable by duet's IK.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <tuple>

#include <catch2/catch.hpp>

#include <duet/ik/levenberg_marquardt.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/model/dual_arm.hpp>
#include <duet/model/urdf.hpp>

#include "sim/grasp.hpp"
#include "sim/task_scene.hpp"
#include "sim/task_scripts.hpp"
#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {

using duet::sim::Task;
using duet::sim::TaskScene;
using duet::sim::detail::bullet_pose;
using duet::sim::detail::eigen_pose;
constexpr double dt = 0.001;
constexpr double T = TaskScene::table_top_z;

struct World {
  btDefaultCollisionConfiguration config;
  btCollisionDispatcher dispatcher{&config};
  btDbvtBroadphase broadphase;
  btSequentialImpulseConstraintSolver solver;
  btDiscreteDynamicsWorld world{&dispatcher, &broadphase, &solver, &config};
  World() { world.setGravity(btVector3(0, 0, btScalar(-9.81))); }
  void step() { world.stepSimulation(btScalar(dt), 0, btScalar(dt)); }
};

void settle(World& w, TaskScene& scene, double seconds) {
  for (int i = 0; i < static_cast<int>(seconds / dt); ++i) {
    w.step();
    scene.record_step();
  }
}

void teleport(btRigidBody& body, const Eigen::Isometry3d& pose) {
  body.setWorldTransform(bullet_pose(pose));
  body.getMotionState()->setWorldTransform(bullet_pose(pose));
  body.setLinearVelocity(btVector3(0, 0, 0));
  body.setAngularVelocity(btVector3(0, 0, 0));
  body.activate(true);
}
Eigen::Isometry3d at(double x, double y, double z) {
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  p.translation() = Eigen::Vector3d(x, y, z);
  return p;
}

/// Minimum-jerk sample of a hand's keyframes at t (position and slerped
/// orientation on s(τ) = 10τ³ − 15τ⁴ + 6τ⁵); grip and trigger of the
/// latest keyframe reached.
struct HandSample {
  Eigen::Isometry3d pose;
  double grip, trigger;
};
HandSample sample(const std::vector<duet::teleop::HandKeyframe>& k, double t) {
  if (t <= k.front().t_s) return {k.front().world_T_tool, k.front().grip, k.front().trigger};
  for (std::size_t i = 1; i < k.size(); ++i) {
    if (t >= k[i].t_s) continue;
    const auto& a = k[i - 1];
    const auto& b = k[i];
    const double tau = (t - a.t_s) / (b.t_s - a.t_s);
    const double s = tau * tau * tau * (10 - 15 * tau + 6 * tau * tau);
    Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
    p.translation() = a.world_T_tool.translation() + s * (b.world_T_tool.translation() - a.world_T_tool.translation());
    p.linear() = Eigen::Quaterniond(a.world_T_tool.linear())
                     .slerp(s, Eigen::Quaterniond(b.world_T_tool.linear()))
                     .toRotationMatrix();
    return {p, a.grip, a.trigger};
  }
  return {k.back().world_T_tool, k.back().grip, k.back().trigger};
}

/// A kinematic gripper: a palm above the tool frame and two finger boxes
/// 0.055 m long along tool +z, closing along tool ±y at 0.1 m/s, 0 … 0.085 m.
class StandIn {
 public:
  explicit StandIn(btDiscreteDynamicsWorld& world) : world_(world) {
    palm_ = make(palm_shape_);
    fingers_[0] = make(finger_shape_);
    fingers_[1] = make(finger_shape_);
  }
  ~StandIn() {
    joint_.detach(world_);
    for (auto* b : {&palm_, &fingers_[0], &fingers_[1]}) world_.removeRigidBody(b->get());
  }
  void set(const Eigen::Isometry3d& tool, double trigger) {
    const bool closing = trigger > 0.5;
    if (!(closing && grasper_.held())) {
      const double target = closing ? 0.0 : 0.085;
      opening_ += std::clamp(target - opening_, -0.1 * dt, 0.1 * dt);
    }
    closing_ = closing;
    place(*palm_, tool * at(0, 0, -0.02));
    place(*fingers_[0], tool * at(0, 0.5 * opening_ + 0.005, 0.0275));
    place(*fingers_[1], tool * at(0, -0.5 * opening_ - 0.005, 0.0275));
  }
  void after_step(TaskScene& scene) {
    grasper_.update(
        world_, closing_, fingers_[0].get(), fingers_[1].get(),
        [&](const btCollisionObject* o) { return scene.is_graspable(o); },
        [&](btRigidBody& object) {
          joint_.attach(world_, *palm_, object);
          for (auto& f : fingers_) object.setIgnoreCollisionCheck(f.get(), true);
          scene.set_held(&object, true);
          held_ = &object;
          return true;
        },
        [&](btRigidBody& object) {
          joint_.detach(world_);
          for (auto& f : fingers_) object.setIgnoreCollisionCheck(f.get(), false);
          scene.set_held(&object, false);
          held_ = nullptr;
        });
  }
  [[nodiscard]] btRigidBody* held() const { return grasper_.held(); }
  int grasps = 0;

 private:
  std::unique_ptr<btRigidBody> make(btBoxShape& shape) {
    shape.setMargin(btScalar(0.001));
    auto b = std::make_unique<btRigidBody>(btScalar(0), nullptr, &shape);
    b->setCollisionFlags(b->getCollisionFlags() | btCollisionObject::CF_KINEMATIC_OBJECT);
    b->setActivationState(DISABLE_DEACTIVATION);
    btTransform far;
    far.setIdentity();
    far.setOrigin(btVector3(0, 0, 3));
    b->setWorldTransform(far);
    world_.addRigidBody(b.get());
    return b;
  }
  static void place(btRigidBody& b, const Eigen::Isometry3d& pose) {
    // Kinematic bodies without a motion state: set the transform and the
    // velocity Bullet would have interpolated.
    const btTransform next = bullet_pose(pose);
    btVector3 v, w;
    btTransformUtil::calculateVelocity(b.getWorldTransform(), next, btScalar(dt), v, w);
    b.setInterpolationWorldTransform(b.getWorldTransform());
    b.setWorldTransform(next);
    b.setLinearVelocity(v);
    b.setAngularVelocity(w);
  }
  btDiscreteDynamicsWorld& world_;
  btBoxShape palm_shape_{btVector3(btScalar(0.03), btScalar(0.045), btScalar(0.02))};
  btBoxShape finger_shape_{btVector3(btScalar(0.01), btScalar(0.005), btScalar(0.0275))};
  std::unique_ptr<btRigidBody> palm_;
  std::unique_ptr<btRigidBody> fingers_[2];
  duet::sim::Grasper grasper_;
  duet::sim::RigidGraspJoint joint_;
  btRigidBody* held_ = nullptr;
  double opening_ = 0.085;
  bool closing_ = false;
};

/// The robot of the study: both arms, their tool frames and a start posture.
struct Arms {
  duet::UrdfDescription description = *duet::UrdfDescription::from_file(duet::test::robot_file("dual_arm.urdf"));
  duet::DualArmModel<7> model =
      *duet::load_dual_arm<7>(description, "left_base_link", "left_tool_frame", "right_base_link", "right_tool_frame");
  Eigen::Matrix<double, 7, 1> q0_left = (Eigen::Matrix<double, 7, 1>() << 0.6, 0.8, 0.0, 1.6, 0.0, 0.6, 0.0).finished();
  Eigen::Matrix<double, 7, 1> q0_right =
      (Eigen::Matrix<double, 7, 1>() << -0.6, 0.8, 0.0, 1.6, 0.0, 0.6, 0.0).finished();
  Eigen::Isometry3d tool0(bool left) const {
    const auto& chain = left ? model.left : model.right;
    duet::KinematicsData<7> data(chain);
    duet::forward_kinematics(chain, data, left ? q0_left : q0_right);
    return (left ? model.root_T_left_base : model.root_T_right_base) * data.base_T_tool;
  }
};
const Arms& arms() {
  static const Arms a;
  return a;
}

duet::teleop::TaskScript script_for(Task task, const TaskScene& scene) {
  return duet::sim::make_script(task, scene, arms().tool0(true), arms().tool0(false));
}

/// Runs the script with two stand-in grippers; the scene's verdict after it
/// and 1 s of settling.
bool ideal_hand_run(Task task, std::uint64_t seed, std::string& why, double& us_per_step, bool trace = false) {
  World w;
  auto scene = TaskScene::create(w.world, task, seed);
  const auto script = script_for(task, scene);
  StandIn left(w.world), right(w.world);
  const int steps = static_cast<int>((script.duration_s + 1.0) / dt);
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < steps; ++i) {
    const double t = i * dt;
    const auto l = sample(script.left, t), r = sample(script.right, t);
    left.set(l.pose, l.trigger);
    right.set(r.pose, r.trigger);
    w.step();
    scene.record_step();
    left.after_step(scene);
    right.after_step(scene);
    if (trace && i % 1000 == 0)
      std::printf("  t %4.1f s: left tab held %d at (%.3f %.3f %.3f), corner 0 at z %.3f, 2 s mean step\n", t,
                  int(left.held() != nullptr), scene.pose(TaskScene::cloth_tab_name(0)).translation().x(),
                  scene.pose(TaskScene::cloth_tab_name(0)).translation().y(),
                  scene.pose(TaskScene::cloth_tab_name(0)).translation().z(), scene.cloth_corner(0).z());
  }
  us_per_step = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / steps;
  why = scene.describe();
  return scene.success();
}

}  // namespace

TEST_CASE("task names round-trip", "[task_scene]") {
  for (const Task t : duet::sim::all_tasks) CHECK(duet::sim::task_from_string(duet::sim::to_string(t)) == t);
  CHECK_FALSE(duet::sim::task_from_string("juggle").has_value());
}

TEST_CASE("no task is done at the start, objects are on the table within reach", "[task_scene]") {
  const auto seed = duet::test::seed();
  for (const Task t : duet::sim::all_tasks) {
    World w;
    auto scene = TaskScene::create(w.world, t, seed);
    settle(w, scene, 0.5);
    INFO(duet::sim::to_string(t) << ": " << scene.describe());
    CHECK_FALSE(scene.success());
    for (btRigidBody* b : scene.bodies()) {
      if (b == scene.body("table")) continue;
      const Eigen::Vector3d p = eigen_pose(b->getWorldTransform()).translation();
      CHECK(p.x() >= 0.40);
      CHECK(p.x() <= 0.70);
      CHECK(std::abs(p.y()) <= 0.35);
      CHECK(p.z() >= T);
      CHECK(p.z() <= T + 0.1);
    }
  }
}

TEST_CASE("scenes are movable and clean up their bodies", "[task_scene]") {
  World w;
  {
    auto a = TaskScene::create(w.world, Task::cloth, 1);
    const int n = w.world.getNumCollisionObjects();
    const int rows = TaskScene::cloth_n, cols = TaskScene::cloth_cols;
    CHECK(n == 1 + rows * cols + 2);  // the table, the plates, two tabs
    // a hinge per shared edge, one per tab
    CHECK(w.world.getNumConstraints() == (rows - 1) * cols + rows * (cols - 1) + 2);
    TaskScene b = std::move(a);
    CHECK(w.world.getNumCollisionObjects() == n);
    b = TaskScene::create(w.world, Task::cubes, 2);
    CHECK(w.world.getNumCollisionObjects() == 4);
    CHECK(w.world.getNumConstraints() == 0);
  }
  CHECK(w.world.getNumCollisionObjects() == 0);
}

TEST_CASE("pencil: in cup 2 succeeds, next to it fails", "[task_scene]") {
  for (const bool inside : {true, false}) {
    World w;
    auto scene = TaskScene::create(w.world, Task::pencil, duet::test::seed());
    const Eigen::Vector3d c = scene.pose("cup2").translation();
    const double dy = inside ? 0.0 : 0.06;
    teleport(*scene.body("pencil"), at(c.x(), c.y() + dy, T + (inside ? TaskScene::cup_floor : 0.0) + 0.5 * TaskScene::pencil_length + 0.001));
    settle(w, scene, 1.0);
    INFO(scene.describe());
    CHECK(scene.success() == inside);
  }
}

TEST_CASE("cubes: a tower stands, a cube 3 cm off does not count", "[task_scene]") {
  for (const double offset : {0.0, 0.03}) {
    World w;
    auto scene = TaskScene::create(w.world, Task::cubes, duet::test::seed());
    const Eigen::Vector3d b = scene.pose("cube0").translation();
    teleport(*scene.body("cube1"), at(b.x(), b.y(), T + 1.5 * TaskScene::cube_size + 0.001));
    teleport(*scene.body("cube2"), at(b.x() + offset, b.y(), T + 2.5 * TaskScene::cube_size + 0.002));
    settle(w, scene, 1.0);
    INFO("offset " << offset << ": " << scene.describe());
    CHECK(scene.success() == (offset == 0.0));
  }
}

TEST_CASE("handover: in the drop zone at rest succeeds, held or outside fails", "[task_scene]") {
  for (const int variant : {0, 1, 2}) {
    World w;
    auto scene = TaskScene::create(w.world, Task::handover, duet::test::seed());
    const Eigen::Vector2d z = scene.drop_zone_center();
    const double y = variant == 1 ? z.y() + 0.10 : z.y();
    teleport(*scene.body("toy"), at(z.x(), y, T + 0.051));
    if (variant == 2) scene.set_held(scene.body("toy"), true);
    settle(w, scene, 1.0);
    INFO("variant " << variant << ": " << scene.describe());
    CHECK(scene.success() == (variant == 0));
  }
}

/// The cloth's corner point `corner` (0 near +y, 1 near −y, 2 far +y, 3 far
/// −y): the outer vertex of its corner plate at mid-thickness, from the
/// plate's pose and the plate size alone.
Eigen::Vector3d cloth_corner_of(const TaskScene& scene, int corner) {
  const double a = 0.5 * TaskScene::cloth_plate, b = 0.5 * TaskScene::cloth_plate_y;
  return scene.pose(scene.corner_name(corner)) * Eigen::Vector3d(corner < 2 ? -a : a, corner % 2 == 0 ? b : -b, 0.0);
}

TEST_CASE("cloth: folded by hand succeeds, half folded fails", "[task_scene][cloth]") {
  // By hand: the near rows [0, rows) turned 180° about the line between row
  // rows−1 and row rows (parallel to y, at mid-thickness), each tab carried
  // along upright (as a hand holds it) so it stays at its corner. Full fold:
  // the near half onto the far half; half fold: row 0 alone, onto row 1.
  const int n = TaskScene::cloth_n, cols = TaskScene::cloth_cols;
  for (const bool full : {true, false}) {
    World w;
    auto scene = TaskScene::create(w.world, Task::cloth, duet::test::seed());
    settle(w, scene, 0.3);
    CHECK_FALSE(scene.success());
    const int rows = full ? n / 2 : 1;
    const double fold_x = 0.5 * (scene.pose(TaskScene::cloth_name(rows - 1, 0)).translation().x() +
                                 scene.pose(TaskScene::cloth_name(rows, 0)).translation().x());
    const double fold_z = scene.pose(TaskScene::cloth_name(0, 0)).translation().z();
    const Eigen::Isometry3d flip = Eigen::Translation3d(fold_x, 0, fold_z) *
                                   Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()) *
                                   Eigen::Translation3d(-fold_x, 0, -fold_z);
    for (int k = 0; k < 2; ++k) {
      const Eigen::Vector3d corner = cloth_corner_of(scene, k);
      Eigen::Isometry3d tab = scene.pose(TaskScene::cloth_tab_name(k));
      tab.translation() += flip * corner - corner;
      teleport(*scene.body(TaskScene::cloth_tab_name(k)), tab);
    }
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        btRigidBody& plate = *scene.body(TaskScene::cloth_name(r, c));
        teleport(plate, flip * eigen_pose(plate.getWorldTransform()));
      }
    settle(w, scene, 1.0);
    const double d0 = (cloth_corner_of(scene, 0) - cloth_corner_of(scene, 2)).norm();
    const double d1 = (cloth_corner_of(scene, 1) - cloth_corner_of(scene, 3)).norm();
    std::printf("cloth by hand, %s fold: corners %.2f and %.2f cm from the far corners\n", full ? "full" : "half",
                d0 * 100, d1 * 100);
    INFO((full ? "full: " : "half: ") << scene.describe());
    CHECK(scene.success() == full);
    if (full) {
      CHECK(d0 <= TaskScene::cloth_tolerance);
      CHECK(d1 <= TaskScene::cloth_tolerance);
    } else {
      CHECK(d0 > 0.1);
      CHECK(d1 > 0.1);
    }
    // Held, it is not laid down: no success.
    scene.set_held(scene.body(TaskScene::cloth_tab_name(0)), true);
    CHECK_FALSE(scene.success());
  }
}

TEST_CASE("cloth: cost per step at rest and while folded by ideal hands (printed)", "[task_scene][cloth][timing]") {
  World w;
  auto scene = TaskScene::create(w.world, Task::cloth, duet::test::seed());
  const auto time = [&](int steps) {
    const auto t0 = std::chrono::steady_clock::now();
    settle(w, scene, steps * dt);
    return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / steps;
  };
  const double settling = time(500), resting = time(3000);
  std::printf("cloth: %.1f us per step settling (first 0.5 s), %.1f us at rest (next 3 s)\n", settling, resting);
}

namespace {
/// Drives the pen (write) or the sponge (erase) by hand along `strokes`, down
/// on the table while drawing, lifted 2 cm between strokes.
void draw_by_hand(World& w, TaskScene& scene, btRigidBody& body, const std::vector<duet::sim::Segment2>& strokes,
                  double down_z, double lane_offset = 0.0) {
  auto go = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    const int n = std::max(1, static_cast<int>((b - a).norm() / 0.05 / dt));  // 5 cm/s
    for (int i = 1; i <= n; ++i) {
      const Eigen::Vector3d p = a + (b - a) * (double(i) / n);
      teleport(body, at(p.x(), p.y(), p.z()));
      w.step();
      scene.record_step();
    }
  };
  Eigen::Vector3d here = eigen_pose(body.getWorldTransform()).translation();
  for (const auto& s : strokes) {
    const Eigen::Vector3d a(s.a.x() + lane_offset, s.a.y(), down_z), b(s.b.x() + lane_offset, s.b.y(), down_z);
    go(here, a + Eigen::Vector3d(0, 0, 0.02));
    go(a + Eigen::Vector3d(0, 0, 0.02), a);
    go(a, b);
    go(b, b + Eigen::Vector3d(0, 0, 0.02));
    here = b + Eigen::Vector3d(0, 0, 0.02);
  }
}
}  // namespace

TEST_CASE("write: a trace of HI succeeds, HL fails", "[task_scene]") {
  for (const char* text : {"HI", "HL"}) {
    World w;
    auto scene = TaskScene::create(w.world, Task::write, duet::test::seed());
    const double down = T + 0.002 + 0.5 * TaskScene::pen_length;
    draw_by_hand(w, scene, *scene.body("pen"), TaskScene::letters_of(text), down);
    INFO(text << ": " << scene.describe());
    CHECK(scene.success() == (std::string(text) == "HI"));
    CHECK(scene.trace().size() > 100);
  }
}

TEST_CASE("erase: sweeping over HI succeeds, missing the I fails", "[task_scene]") {
  for (const bool whole : {true, false}) {
    World w;
    auto scene = TaskScene::create(w.world, Task::erase, duet::test::seed());
    const double y_end = whole ? -0.175 : -0.09;
    const std::vector<duet::sim::Segment2> lanes{{{0.535, 0.015}, {0.535, y_end}}, {{0.565, y_end}, {0.565, 0.015}}};
    draw_by_hand(w, scene, *scene.body("sponge"), lanes, T + 0.5 * TaskScene::sponge_z + 0.001);
    INFO("whole " << whole << ": " << scene.describe());
    CHECK(scene.success() == whole);
  }
}

TEST_CASE("grasper: both fingers must touch, opening releases", "[task_scene][grasp]") {
  World w;
  auto scene = TaskScene::create(w.world, Task::cubes, duet::test::seed());
  settle(w, scene, 0.2);
  StandIn hand(w.world);
  const Eigen::Vector3d c = scene.pose("cube1").translation();
  const Eigen::Isometry3d tool = duet::sim::make_pose(duet::sim::tool_down(), {c.x(), c.y(), T + 0.06});
  for (int i = 0; i < 100; ++i) {  // open around the cube: no grasp
    hand.set(tool, 0.0);
    w.step();
    hand.after_step(scene);
  }
  CHECK(hand.held() == nullptr);
  for (int i = 0; i < 600; ++i) {
    hand.set(tool, 1.0);
    w.step();
    hand.after_step(scene);
  }
  REQUIRE(hand.held() == scene.body("cube1"));
  CHECK(scene.held("cube1"));
  for (int i = 0; i < 1000; ++i) {  // lift 10 cm: the cube follows
    hand.set(duet::sim::make_pose(tool.linear(), tool.translation() + Eigen::Vector3d(0, 0, 0.1 * i / 1000.0)), 1.0);
    w.step();
    hand.after_step(scene);
  }
  CHECK(scene.pose("cube1").translation().z() == Approx(T + 0.0225 + 0.1).margin(0.005));
  for (int i = 0; i < 500; ++i) {  // open: it falls back
    hand.set(duet::sim::make_pose(tool.linear(), tool.translation() + Eigen::Vector3d(0, 0, 0.1)), 0.0);
    w.step();
    hand.after_step(scene);
  }
  CHECK(hand.held() == nullptr);
  CHECK_FALSE(scene.held("cube1"));
  CHECK(scene.pose("cube1").translation().z() == Approx(T + 0.0225).margin(0.003));
}

// Kinematic stand-in hands (two unbounded fixed joints, no tracking lag)
// are a faithful model for the one-hand tasks that need no regrasp; the
// cubes (a stack's contacts), the hand-over (two rigid joints on one toy),
// the cloth (its pinch tabs) and the pen (its holder) make them blow up or
// slip, so those scripts are tested with the robot in the loop instead:
// CTest's teleop_tasks runs every task in duet-teleop and checks success,
// collisions and limits from the logs.
TEST_CASE("ideal hands follow the pencil and erase scripts and the task succeeds", "[task_scene][ideal]") {
  const auto seed = duet::test::seed();
  for (const Task t : {Task::pencil, Task::erase}) {
    std::string why;
    double us = 0.0;
    const bool ok = ideal_hand_run(t, seed, why, us);
    std::printf("ideal hands, %-8s: %s (%s), %.1f us/step with two stand-ins\n", std::string(duet::sim::to_string(t)).c_str(),
                ok ? "success" : "FAIL", why.c_str(), us);
    INFO(duet::sim::to_string(t) << ": " << why);
    CHECK(ok);
  }
}

TEST_CASE("every keyframe of every script is reachable by both arms", "[task_scene][ik]") {
  const auto& a = arms();
  duet::IkConfig config;
  config.timeout = std::chrono::seconds(2);
  config.position_tolerance = 1e-5;
  config.rotation_tolerance = 1e-4;
  auto ik_left = duet::LevenbergMarquardt<7>::create(a.model.left, config).value();
  auto ik_right = duet::LevenbergMarquardt<7>::create(a.model.right, config).value();
  double worst_position = 0.0, worst_rotation = 0.0;
  for (const Task t : duet::sim::all_tasks) {
    World w;
    auto scene = TaskScene::create(w.world, t, duet::test::seed());
    const auto script = script_for(t, scene);
    CHECK(script.duration_s >= 10.0);
    CHECK(script.duration_s <= 40.0);
    for (const bool left : {true, false}) {
      auto& ik = left ? ik_left : ik_right;
      const Eigen::Isometry3d base = left ? a.model.root_T_left_base : a.model.root_T_right_base;
      Eigen::Matrix<double, 7, 1> q = left ? a.q0_left : a.q0_right;
      const auto& frames = left ? script.left : script.right;
      for (std::size_t k = 0; k < frames.size(); ++k) {
        const auto r = ik.solve(base.inverse() * frames[k].world_T_tool, q);
        REQUIRE(r);
        INFO(duet::sim::to_string(t) << (left ? " left" : " right") << " keyframe " << k << " at t "
                                     << frames[k].t_s << " p " << frames[k].world_T_tool.translation().transpose());
        CHECK(r->converged());
        worst_position = std::max(worst_position, r->position_error);
        worst_rotation = std::max(worst_rotation, r->rotation_error);
        if (r->converged()) q = r->q;
        // speed bound between keyframes (min-jerk peak 1.875 d / T)
        if (k > 0) {
          const double d = (frames[k].world_T_tool.translation() - frames[k - 1].world_T_tool.translation()).norm();
          CHECK(1.875 * d / (frames[k].t_s - frames[k - 1].t_s) <= 0.15 + 1e-9);
        }
      }
    }
  }
  std::printf("keyframe IK: worst residual %.3g m, %.3g rad\n", worst_position, worst_rotation);
}

TEST_CASE("timing of each scene (printed)", "[task_scene][timing]") {
  for (const Task t : duet::sim::all_tasks) {
    World w;
    auto scene = TaskScene::create(w.world, t, duet::test::seed());
    settle(w, scene, 0.2);
    const int steps = 2000;
    const auto t0 = std::chrono::steady_clock::now();
    settle(w, scene, steps * dt);
    const double us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / steps;
    std::printf("scene %-8s: %.1f us per step\n", std::string(duet::sim::to_string(t)).c_str(), us);
  }
}
