// The episode loop's drivers over the reference system's middleware:
// - SimOverIceDriver (`--driver sim-ice`): duet's Bullet simulator served as
//   two KinovaArm components, and the controller driving them through
//   KinovaArmLink over loopback TCP — the whole middleware path in one
//   process (two communicators: Ice's collocation shortcut never applies).
//   The task is judged as with `--driver sim`.
// - RemoteArmsDriver (`--driver ice`): the arms of somebody else's KinovaArm
//   components (the reference system's Kinova components, or another
//   duet-teleop with --serve-arms). The task's scene is in a world of its
//   own that the arms never touch, as with the emulated Gen3: not judged.
// Both are real-time: their stamps are the wall clock's.
#pragma once

#include <chrono>
#include <cstdint>
#include <expected>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <duet/driver/robot_driver.hpp>

#include "ice/ice_link.hpp"
#include "sim/bullet_driver.hpp"
#include "sim/sim_world.hpp"
#include "sim/task_scene.hpp"

namespace duet::ice {

/// The proxy string of an arm served at `endpoints` ("identity:endpoints").
inline std::string proxy_of(const RoboCompConfig& config, const std::string& endpoints) {
  return config.arm_identity + ":" + endpoints;
}

/// What a driver over KinovaArmLink offers: real time, stamps on the wall clock.
inline DriverCapabilities linked_capabilities(double period_s) {
  return {.joints_per_arm = 7, .state_rate_hz = 1.0 / period_s, .command_rate_hz = 1.0 / period_s,
          .has_gripper = true, .simulated = false};
}

class SimOverIceDriver {
 public:
  static std::expected<SimOverIceDriver, std::string> create(sim::BulletDriver simulator, const RoboCompConfig& config,
                                                             const Vec7& max_speed_left, const Vec7& max_speed_right,
                                                             double period_s) {
    auto parts = std::make_unique<Parts>(std::move(simulator));
    auto servers = KinovaArmServers::serve(config, max_speed_left, max_speed_right);
    if (!servers) return std::unexpected(servers.error());
    parts->servers = std::move(*servers);
    DualJointState<7> state;
    (void)parts->sim.read_state(state);
    parts->servers->publish(state);  // the first getJointsState answers with the start pose
    auto link = KinovaArmLink::open(config, proxy_of(config, config.left_arm_endpoints),
                                    proxy_of(config, config.right_arm_endpoints));
    if (!link) return std::unexpected(link.error());
    parts->link = std::move(*link);
    parts->period_s = period_s;
    return SimOverIceDriver(std::move(parts));
  }

  [[nodiscard]] DriverCapabilities capabilities() const { return linked_capabilities(p_->period_s); }
  bool read_state(DualJointState<7>& out) { return p_->link->read(out); }
  void send_velocities(const Vec7& qd_left, const Vec7& qd_right) { p_->link->send(qd_left, qd_right); }
  void send_gripper(Side side, const GripperCommand& command) {
    if (command.active) p_->link->send_gripper(side, command.closing);  // the gripper holds outside ACTIVE
  }

  /// One period of the simulator: the speeds the servers took (zero when
  /// none came lately), the grippers, the world's step, the state served next.
  void step(std::vector<sim::CollisionEvent>& collisions, std::vector<sim::GraspChange>& grasps) {
    Parts& p = *p_;
    Vec7 qd_left, qd_right;
    p.servers->commands(clock::now(), qd_left, qd_right);
    p.sim.send_velocities(qd_left, qd_right);
    for (Side side : {Side::left, Side::right})
      p.sim.send_gripper(side, GripperCommand{.closing = p.servers->gripper(side), .active = true});
    p.sim.step(collisions, grasps);
    DualJointState<7> state;
    (void)p.sim.read_state(state);
    p.servers->publish(state);
  }
  void take_notes(std::vector<std::string>& notes) {
    p_->link->take_notes(notes);
    p_->servers->take_notes(notes);
  }

  static constexpr bool judges_task = true;
  [[nodiscard]] const sim::TaskScene& scene() const noexcept { return p_->sim.scene(); }
  [[nodiscard]] double time_s() const noexcept { return p_->sim.time_s(); }
  [[nodiscard]] const KinovaArmServers& servers() const noexcept { return *p_->servers; }

 private:
  struct Parts {
    explicit Parts(sim::BulletDriver s) : sim(std::move(s)) {}
    sim::BulletDriver sim;
    std::unique_ptr<KinovaArmServers> servers;
    std::unique_ptr<KinovaArmLink> link;  // closes first: its zero speeds reach the servers
    double period_s = 0.001;
  };
  explicit SimOverIceDriver(std::unique_ptr<Parts> parts) : p_(std::move(parts)) {}
  std::unique_ptr<Parts> p_;
};

static_assert(RobotDriver<SimOverIceDriver>);

class RemoteArmsDriver {
 public:
  static std::expected<RemoteArmsDriver, std::string> create(const RoboCompConfig& config, sim::Task task,
                                                             std::uint64_t seed, double period_s) {
    sim::SimWorldConfig world_config;
    world_config.time_step_s = period_s;
    auto world = sim::SimWorld::create(world_config);
    if (!world) return std::unexpected("the task's scene: " + world.error().what());
    auto parts = std::make_unique<Parts>(std::move(*world));
    parts->scene.emplace(sim::TaskScene::create(parts->world.world(), task, seed));
    auto link = KinovaArmLink::open(config, config.left_arm_proxy, config.right_arm_proxy);
    if (!link) return std::unexpected(link.error());
    parts->link = std::move(*link);
    parts->period_s = period_s;
    return RemoteArmsDriver(std::move(parts));
  }

  [[nodiscard]] DriverCapabilities capabilities() const { return linked_capabilities(p_->period_s); }
  bool read_state(DualJointState<7>& out) { return p_->link->read(out); }
  void send_velocities(const Vec7& qd_left, const Vec7& qd_right) { p_->link->send(qd_left, qd_right); }
  void send_gripper(Side side, const GripperCommand& command) {
    if (command.active) p_->link->send_gripper(side, command.closing);
  }
  void step(std::vector<sim::CollisionEvent>&, std::vector<sim::GraspChange>&) {
    p_->world.step();
    p_->scene->record_step();
  }
  void take_notes(std::vector<std::string>& notes) { p_->link->take_notes(notes); }

  static constexpr bool judges_task = false;
  [[nodiscard]] const sim::TaskScene& scene() const noexcept { return *p_->scene; }
  [[nodiscard]] double time_s() const noexcept { return p_->world.time_s(); }

 private:
  struct Parts {
    explicit Parts(sim::SimWorld w) : world(std::move(w)) {}
    sim::SimWorld world;
    std::optional<sim::TaskScene> scene;  // destroyed before the world
    std::unique_ptr<KinovaArmLink> link;
    double period_s = 0.001;
  };
  explicit RemoteArmsDriver(std::unique_ptr<Parts> parts) : p_(std::move(parts)) {}
  std::unique_ptr<Parts> p_;
};

static_assert(RobotDriver<RemoteArmsDriver>);

}  // namespace duet::ice
