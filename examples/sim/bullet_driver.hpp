// The simulator as a duet driver: the Bullet world, the dual-arm robot, a
// task's scene and the grasps, behind the same RobotDriver concept as the
// emulated and the real Gen3. Besides the concept it steps the world and
// counts collisions the way the reference study's Table 4 does.
#pragma once

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <expected>
#include <memory>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include <duet/driver/robot_driver.hpp>

#include "sim/bullet_robot.hpp"
#include "sim/grasp.hpp"
#include "sim/sim_world.hpp"
#include "sim/task_scene.hpp"

namespace duet::sim {

/// One collision as the study counts them: a contact that begins. A pair
/// that touches again within `BulletDriver::same_collision_s` of its last
/// touch is the same collision (contacts flicker from step to step).
struct CollisionEvent {
  bool self = false;  ///< arm–arm or arm–torso; else an arm link against the table or an object
  Side side = Side::left;       ///< the arm (of the first arm part)
  std::string body_a, body_b;   ///< what touched
};

/// A grasp made or released this step.
struct GraspChange {
  Side side = Side::left;
  bool grasped = false;  ///< false: released
  std::string object;
};

class BulletDriver {
 public:
  using Vec7 = Eigen::Matrix<double, 7, 1>;

  static std::expected<BulletDriver, std::string> create(const UrdfDescription& description,
                                                         const DualArmModel<7>& robot_model,
                                                         const AllowedCollisions& allowed, const Vec7& q0_left,
                                                         const Vec7& q0_right, Task task, std::uint64_t seed,
                                                         double period_s) {
    SimWorldConfig world_config;
    world_config.time_step_s = period_s;
    auto world = SimWorld::create(world_config);
    if (!world) return std::unexpected("simulator: " + world.error().what());
    auto parts = std::make_unique<Parts>(std::move(*world));
    auto robot = BulletRobot::create(parts->world, description, robot_model, q0_left, q0_right, allowed);
    if (!robot) return std::unexpected("simulator: " + robot.error());
    parts->robot.emplace(std::move(*robot));
    parts->scene.emplace(TaskScene::create(parts->world.world(), task, seed));
    return BulletDriver(std::move(parts));
  }

  [[nodiscard]] DriverCapabilities capabilities() const {
    const double rate = 1.0 / p_->world.time_step_s();
    return {.joints_per_arm = 7, .state_rate_hz = rate, .command_rate_hz = rate, .has_gripper = true,
            .simulated = true};
  }
  bool read_state(DualJointState<7>& out) {
    const BulletRobot& robot = *p_->robot;
    out.stamp = std::chrono::steady_clock::time_point{} +
                std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                    std::chrono::duration<double>(p_->world.time_s()));
    out.q_left = robot.positions(Side::left);
    out.q_right = robot.positions(Side::right);
    out.qd_left = robot.velocities(Side::left);
    out.qd_right = robot.velocities(Side::right);
    out.gripper_left = robot.gripper_closing(Side::left);
    out.gripper_right = robot.gripper_closing(Side::right);
    return true;
  }
  void send_velocities(const Vec7& qd_left, const Vec7& qd_right) { p_->robot->command_velocities(qd_left, qd_right); }
  void send_gripper(Side side, const GripperCommand& command) {
    if (!command.active) return;  // the gripper holds outside ACTIVE
    p_->closing[index(side)] = command.closing;
    p_->robot->command_gripper(side, command.closing);
  }

  /// One fixed step of the world; then the grasps, the scene's records and
  /// the collisions that began in it (appended to `collisions`).
  void step(std::vector<CollisionEvent>& collisions, std::vector<GraspChange>& grasps) {
    Parts& p = *p_;
    p.world.step();
    update_grasps(grasps);
    p.scene->record_step();
    p.robot->contacts(p.world, p.contacts);
    const double now = p.world.time_s();
    for (const RobotContact& c : p.contacts) {
      const bool self = c.self;
      const bool environment = !self && (is_arm_link(c.part_a) != is_arm_link(c.part_b)) &&
                               !is_robot(c.part_a.part == BodyPart::none ? c.part_a : c.part_b) &&
                               !held_by_robot(c.part_a.part == BodyPart::none ? c.a : c.b);
      if (!self && !environment) continue;
      const auto key = std::minmax(static_cast<const void*>(c.a), static_cast<const void*>(c.b));
      const auto last = p.last_touch.find(key);
      const bool same = last != p.last_touch.end() && now - last->second <= same_collision_s;
      p.last_touch[key] = now;
      if (same) continue;
      const PartOf& arm = c.part_a.part != BodyPart::none ? c.part_a : c.part_b;
      collisions.push_back({self, arm.side, name_of(c.part_a, c.a), name_of(c.part_b, c.b)});
    }
  }

  static constexpr double same_collision_s = 0.25;
  /// What a grasp holds before the object slips [N]: a 2F-85's pads
  /// (up to 2 × 235 N with friction about 0.5, taken low). A stiffer joint
  /// would let a held object, pressed on another, stall the arm.
  static constexpr double grasp_holding_force_n = 60.0;

  static constexpr bool judges_task = true;  ///< the scene's success test means something here
  [[nodiscard]] const TaskScene& scene() const noexcept { return *p_->scene; }
  [[nodiscard]] double time_s() const noexcept { return p_->world.time_s(); }
  /// The world and the robot, for sensors that look at them (--cloud).
  [[nodiscard]] btMultiBodyDynamicsWorld& world() noexcept { return p_->world.world(); }
  [[nodiscard]] const BulletRobot& robot() const noexcept { return *p_->robot; }

 private:
  struct Parts {
    explicit Parts(SimWorld w) : world(std::move(w)) {}
    SimWorld world;
    std::optional<BulletRobot> robot;
    std::optional<TaskScene> scene;
    Grasper graspers[2];
    MultiBodyGraspJoint joints[2];
    double closing[2] = {0.0, 0.0};
    std::vector<RobotContact> contacts;
    std::map<std::pair<const void*, const void*>, double> last_touch;  ///< when each pair last touched [s]
  };
  explicit BulletDriver(std::unique_ptr<Parts> parts) : p_(std::move(parts)) {}

  static int index(Side side) noexcept { return side == Side::left ? 0 : 1; }
  static bool is_robot(const PartOf& part) noexcept { return part.part != BodyPart::none; }
  static bool is_arm_link(const PartOf& part) noexcept {
    return part.part == BodyPart::arm_link;  // not a finger, not the torso
  }
  bool held_by_robot(const btCollisionObject* object) const noexcept {
    return object != nullptr &&
           (p_->graspers[0].held() == object || p_->graspers[1].held() == object);
  }
  std::string name_of(const PartOf& part, const btCollisionObject* object) const {
    if (part.part != BodyPart::none) return std::string(part.link);
    return p_->scene->name_of(object);
  }

  void update_grasps(std::vector<GraspChange>& grasps) {
    Parts& p = *p_;
    btMultiBody& multibody = *p.robot->multibody();
    for (Side side : {Side::left, Side::right}) {
      const int i = index(side);
      const btCollisionObject* finger_a = multibody.getLink(p.robot->finger_link_index(side, 0)).m_collider;
      const btCollisionObject* finger_b = multibody.getLink(p.robot->finger_link_index(side, 1)).m_collider;
      const btRigidBody* before = p.graspers[i].held();
      const GraspEvent event = p.graspers[i].update(
          p.world.world(), p.closing[i] > 0.5, finger_a, finger_b,
          [&](const btCollisionObject* object) { return p.scene->is_graspable(object); },
          [&](btRigidBody& object) {
            p.joints[i].attach(p.world.world(), multibody, p.robot->gripper_body_link_index(side), object,
                               grasp_holding_force_n * p.world.time_step_s());
            p.scene->set_held(&object, true);
            return true;
          },
          [&](btRigidBody& object) {
            p.joints[i].detach(p.world.world());
            p.scene->set_held(&object, false);
          });
      if (event == GraspEvent::grasped) grasps.push_back({side, true, p.scene->name_of(p.graspers[i].held())});
      if (event == GraspEvent::released) grasps.push_back({side, false, p.scene->name_of(before)});
    }
  }

  std::unique_ptr<Parts> p_;  // the world's bodies point at each other: kept in place
};

static_assert(RobotDriver<BulletDriver>);

}  // namespace duet::sim
