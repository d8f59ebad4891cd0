// The emulated Gen3: a kinematic robot that integrates the commanded joint
// velocities (q += q̇·dt, the command taking effect one period after it is
// sent, as on the real arm's 1 kHz loop). No physics, no contacts: for
// running the app without Bullet and for checking the driver concept.
#pragma once

#include <chrono>

#include <Eigen/Core>

#include <duet/driver/robot_driver.hpp>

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

}  // namespace duet::teleop
