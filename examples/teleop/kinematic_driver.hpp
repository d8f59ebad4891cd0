// The emulated Gen3: a kinematic robot that integrates the commanded joint
// velocities (q += q̇·dt, the command taking effect one period after it is
// sent, as on the real arm's 1 kHz loop). No physics, no contacts: the
// app's `--driver kinematic`, the stand-in for the real arm.
#pragma once

#include <chrono>
#include <cstdint>
#include <expected>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include <duet/driver/robot_driver.hpp>

#include "sim/bullet_driver.hpp"
#include "sim/sim_world.hpp"
#include "sim/task_scene.hpp"

namespace duet::teleop {

class KinematicDriver {
 public:
  using Vec7 = Eigen::Matrix<double, 7, 1>;
  using time_point = std::chrono::steady_clock::time_point;

  KinematicDriver(const Vec7& q0_left, const Vec7& q0_right, double period_s) : period_s_(period_s) {
    state_.q_left = q0_left;
    state_.q_right = q0_right;
  }

  [[nodiscard]] DriverCapabilities capabilities() const {
    return {.joints_per_arm = 7, .state_rate_hz = 1.0 / period_s_, .command_rate_hz = 1.0 / period_s_,
            .has_gripper = true, .simulated = true};
  }
  bool read_state(DualJointState<7>& out) {
    out = state_;
    return true;
  }
  void send_velocities(const Vec7& qd_left, const Vec7& qd_right) {
    pending_left_ = qd_left;
    pending_right_ = qd_right;
  }
  void send_gripper(Side side, const GripperCommand& command) {
    if (!command.active) return;  // the gripper holds outside ACTIVE
    (side == Side::left ? state_.gripper_left : state_.gripper_right) = command.closing;
  }
  /// One period: the last command moves the joints.
  void step(time_point now) {
    state_.qd_left = pending_left_;
    state_.qd_right = pending_right_;
    state_.q_left += period_s_ * state_.qd_left;
    state_.q_right += period_s_ * state_.qd_right;
    state_.stamp = now;
  }

 private:
  double period_s_;
  DualJointState<7> state_{};
  Vec7 pending_left_ = Vec7::Zero(), pending_right_ = Vec7::Zero();
};

static_assert(RobotDriver<KinematicDriver>);

/// The emulated Gen3 at a task: the kinematic arms, and the task's scene in
/// a world of its own that the arms never touch (the operator's script is
/// made from where the objects lie). Nothing is grasped and no contact is
/// seen, so the task is never judged: the episode checks the controller's
/// limits and stops, not the task.
class KinematicTaskDriver {
 public:
  using Vec7 = KinematicDriver::Vec7;

  static std::expected<KinematicTaskDriver, std::string> create(const Vec7& q0_left, const Vec7& q0_right,
                                                                sim::Task task, std::uint64_t seed,
                                                                double period_s) {
    sim::SimWorldConfig world_config;
    world_config.time_step_s = period_s;
    auto world = sim::SimWorld::create(world_config);
    if (!world) return std::unexpected("emulated Gen3: " + world.error().what());
    auto parts = std::make_unique<Parts>(std::move(*world), KinematicDriver(q0_left, q0_right, period_s));
    parts->scene.emplace(sim::TaskScene::create(parts->world.world(), task, seed));
    return KinematicTaskDriver(std::move(parts));
  }

  [[nodiscard]] DriverCapabilities capabilities() const { return p_->arms.capabilities(); }
  bool read_state(DualJointState<7>& out) { return p_->arms.read_state(out); }
  void send_velocities(const Vec7& qd_left, const Vec7& qd_right) { p_->arms.send_velocities(qd_left, qd_right); }
  void send_gripper(Side side, const GripperCommand& command) { p_->arms.send_gripper(side, command); }

  /// One period: the arms move, the scene's world steps; no contact, no grasp.
  void step(std::vector<sim::CollisionEvent>&, std::vector<sim::GraspChange>&) {
    p_->world.step();
    p_->arms.step(std::chrono::steady_clock::time_point{} +
                  std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                      std::chrono::duration<double>(p_->world.time_s())));
    p_->scene->record_step();
  }

  static constexpr bool judges_task = false;
  [[nodiscard]] const sim::TaskScene& scene() const noexcept { return *p_->scene; }
  [[nodiscard]] double time_s() const noexcept { return p_->world.time_s(); }

 private:
  struct Parts {
    Parts(sim::SimWorld w, KinematicDriver a) : world(std::move(w)), arms(std::move(a)) {}
    sim::SimWorld world;
    KinematicDriver arms;
    std::optional<sim::TaskScene> scene;  // destroyed before the world
  };
  explicit KinematicTaskDriver(std::unique_ptr<Parts> parts) : p_(std::move(parts)) {}

  std::unique_ptr<Parts> p_;
};

static_assert(RobotDriver<KinematicTaskDriver>);

}  // namespace duet::teleop
