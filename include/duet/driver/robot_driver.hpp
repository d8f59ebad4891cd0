// The one driver concept: what the simulator, an emulated Gen3, the real
// Gen3 and the reference system's RoboComp components all are to the app.
// Timestamped joint states come in, joint velocities and gripper commands go
// out; the app never knows which driver it drives.
#pragma once

#include <chrono>
#include <concepts>
#include <cstdint>
#include <string_view>

#include <Eigen/Core>

#include <duet/control/dual_arm_controller.hpp>

namespace duet {

enum class Side : std::uint8_t { left, right };

constexpr std::string_view to_string(Side side) noexcept { return side == Side::left ? "left" : "right"; }

/// What a driver can do, read once before the loop starts.
struct DriverCapabilities {
  int joints_per_arm = 7;
  double state_rate_hz = 1000.0;    ///< how often fresh joint states arrive [Hz]
  double command_rate_hz = 1000.0;  ///< how often velocity commands are taken [Hz]
  bool has_gripper = true;
  bool simulated = false;           ///< time is the driver's own (a simulator steps it)
};

/// One measurement of both arms, stamped on the clock `C` the controller runs on.
template <int N = 7, class C = std::chrono::steady_clock>
struct DualJointState {
  typename C::time_point stamp{};
  Eigen::Matrix<double, N, 1> q_left = Eigen::Matrix<double, N, 1>::Zero();    ///< [rad]
  Eigen::Matrix<double, N, 1> q_right = Eigen::Matrix<double, N, 1>::Zero();   ///< [rad]
  Eigen::Matrix<double, N, 1> qd_left = Eigen::Matrix<double, N, 1>::Zero();   ///< [rad/s]
  Eigen::Matrix<double, N, 1> qd_right = Eigen::Matrix<double, N, 1>::Zero();  ///< [rad/s]
  double gripper_left = 0.0;   ///< measured closing, 0 open … 1 closed
  double gripper_right = 0.0;
};

/// A robot driver.
/// - `capabilities()`: what it offers (joint count, rates, gripper).
/// - `read_state(out)`: the newest measurement; false when none is fresh
///   (the controller then stops on its own state-age check).
/// - `send_velocities(left, right)`: joint velocity commands [rad/s] for the
///   next period; a driver that cannot honour them stops the arm itself.
/// - `send_gripper(side, command)`: the controller's gripper command; the
///   driver moves the gripper only while `command.active`.
template <class D, int N = 7, class C = std::chrono::steady_clock>
concept RobotDriver =
    requires(D& driver, const D& const_driver, DualJointState<N, C>& state,
             const Eigen::Matrix<double, N, 1>& qd, Side side, const GripperCommand& gripper) {
      { const_driver.capabilities() } -> std::convertible_to<DriverCapabilities>;
      { driver.read_state(state) } -> std::same_as<bool>;
      { driver.send_velocities(qd, qd) } -> std::same_as<void>;
      { driver.send_gripper(side, gripper) } -> std::same_as<void>;
    };

}  // namespace duet
