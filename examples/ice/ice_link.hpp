// duet's side of the reference system's middleware (ZeroC Ice 3.7 and
// IceStorm), behind interfaces free of Ice: the app includes this header
// only; ice_link.cpp holds the generated code and every Ice call.
//
// - IceOperatorSource: subscribes to the front-end's VRControllerPub topic
//   and hands its samples to the episode loop (stamped on receipt: the wire
//   carries no time), and publishes the controller's haptics back with
//   sendHaptics.
// - KinovaArmLink: the I/O of the two arms' KinovaArm components, on a
//   thread of its own so that no call ever blocks the control loop: the
//   newest command goes out every period (moveJointsWithSpeed), the joint
//   states come back (getJointsState). A late or failed call is a link fault:
//   no state is handed out (the controller stops on the state's age) and
//   the arm is tried again only after `retry_after_ms` — never a retry storm.
//   A command that comes late zeroes the arms until the controller commands
//   zero itself. Zero speeds go to both arms when the link closes.
// - KinovaArmServers: duet's simulated arms served as two KinovaArm
//   components, so the reference system's tools (or any Ice client) can
//   drive them; a refused command stops the arm and is noted.
#pragma once

#include <chrono>
#include <cstdint>
#include <expected>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include <duet/driver/robot_driver.hpp>

#include "ice/robocomp_config.hpp"
#include "teleop/operator_source.hpp"

namespace duet::ice {

using Vec7 = Eigen::Matrix<double, 7, 1>;
using clock = std::chrono::steady_clock;

/// The front-end's stream as an operator source. Samples before `start` are
/// dropped; `t_s` counts from `start`.
class IceOperatorSource final : public teleop::OperatorSource {
 public:
  /// Connects to the TopicManager, subscribes to the topic (creating it if
  /// the front-end has not yet); the error says which step failed.
  static std::expected<std::unique_ptr<IceOperatorSource>, std::string> subscribe(const RoboCompConfig& config);
  ~IceOperatorSource() override;  // unsubscribes
  IceOperatorSource(const IceOperatorSource&) = delete;
  IceOperatorSource& operator=(const IceOperatorSource&) = delete;

  void start(clock::time_point episode_start) override;
  void poll(double t_s, std::vector<teleop::TimedSample>& arrived) override;
  /// Publishes sendHaptics (at most `haptic_rate_hz`, and at once when an
  /// intensity changes from or to zero).
  void feedback(double t_s, const teleop::OperatorFeedback& fb) override;
  [[nodiscard]] bool finished(double) const override { return false; }  // a live stream ends when the episode does
  void take_notes(std::vector<std::string>& notes) override;

  struct Impl;

 private:
  explicit IceOperatorSource(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// The two arms' KinovaArm components, as seen from the control loop.
class KinovaArmLink {
 public:
  /// Proxies from the strings (`identity:endpoints`), each call bounded by
  /// `call_timeout_ms`; connecting does not wait for the arms.
  static std::expected<std::unique_ptr<KinovaArmLink>, std::string> open(const RoboCompConfig& config,
                                                                       const std::string& left_proxy,
                                                                       const std::string& right_proxy);
  ~KinovaArmLink();  // zero speeds to both arms, then the thread ends
  KinovaArmLink(const KinovaArmLink&) = delete;
  KinovaArmLink& operator=(const KinovaArmLink&) = delete;

  /// The controller's newest command [rad/s]; wait-free.
  void send(const Vec7& qd_left, const Vec7& qd_right) noexcept;
  /// The gripper command: closeGripper when `closing` passes 0.5, openGripper when back.
  void send_gripper(Side side, double closing) noexcept;
  /// The newest reading of both arms not handed out before (stamped when
  /// its requests were sent: the measurement is no older); false if none.
  bool read(DualJointState<7>& out) noexcept;
  /// Faults and recoveries since the last call, for the episode's log.
  void take_notes(std::vector<std::string>& notes);

  struct Impl;

 private:
  explicit KinovaArmLink(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// The front-end's side of the topic, in C++: what examples/ice/fake_frontend.py
/// does, for benchmarks and tools. Publishes oneway, as the front-end does.
class FrontEndPublisher {
 public:
  static std::expected<std::unique_ptr<FrontEndPublisher>, std::string> connect(const RoboCompConfig& config);
  ~FrontEndPublisher();
  FrontEndPublisher(const FrontEndPublisher&) = delete;
  FrontEndPublisher& operator=(const FrontEndPublisher&) = delete;

  void send_controllers(const VrController& left, const VrController& right);
  void send_poses(const VrPose& head, const VrPose& left, const VrPose& right);
  /// Waits until the topic has at least `subscribers` subscribers (false on timeout).
  bool wait_for_subscribers(std::size_t subscribers, std::chrono::milliseconds timeout);

  struct Impl;

 private:
  explicit FrontEndPublisher(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// Two served KinovaArm components in front of a simulated robot. The
/// servants run on Ice's threads; the simulator calls `publish` and
/// `commands` once per step from its own.
class KinovaArmServers {
 public:
  /// Serves the arms at the configured endpoints (identity `arm_identity`);
  /// a speed above `max_speed_*` [rad/s] is refused.
  static std::expected<std::unique_ptr<KinovaArmServers>, std::string> serve(const RoboCompConfig& config,
                                                                           const Vec7& max_speed_left,
                                                                           const Vec7& max_speed_right);
  ~KinovaArmServers();
  KinovaArmServers(const KinovaArmServers&) = delete;
  KinovaArmServers& operator=(const KinovaArmServers&) = delete;

  /// The state getJointsState returns from now on.
  void publish(const DualJointState<7>& state);
  /// The speeds to apply now [rad/s]: the last accepted command, or zero when
  /// none came for `served_command_timeout_ms` or the last was refused.
  void commands(clock::time_point now, Vec7& qd_left, Vec7& qd_right);
  /// The last accepted moveJointsWithSpeed of an arm [rad/s] and when that
  /// value first arrived (the link repeats a command every period); false
  /// before any.
  bool last_command(Side side, Vec7& qd, clock::time_point& first_received_at) const;
  /// The grippers' last commands (0 open, 1 closed).
  [[nodiscard]] double gripper(Side side) const;
  void take_notes(std::vector<std::string>& notes);
  /// moveJointsWithSpeed calls served, and refused, so far.
  [[nodiscard]] std::uint64_t commands_served() const noexcept;
  [[nodiscard]] std::uint64_t commands_refused() const noexcept;

  struct Impl;

 private:
  explicit KinovaArmServers(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace duet::ice
