// The Kinova Gen3 over Kinova's Kortex C++ API: a duet RobotDriver for two
// arms, one KortexArm (one IP, one 1 kHz loop thread) per arm.
//
// A thin layer: it copies the SDK's messages into kortex_logic.hpp's structs
// and back, calls the SDK, and decides nothing itself. Units, joint order and
// signs, command framing, the watchdog, pacing, feedback parsing and fault
// decoding are kortex_logic.hpp's pure functions (tests/test_kortex_logic.cpp).
//
// Built only with the SDK (CMake option DUET_WITH_KORTEX, see README.md):
// this file cannot be compiled without Kinova's headers. It was written
// against Kinova's public examples and API documentation
// (Kinova-kortex2_Gen3_G3L: api_cpp/examples/108-Gen3_torque_control,
// 200-Actuator_low_level_control, 102-High_level_movement/04-send_joint_speeds;
// api_cpp/doc/markdown/summary_pages/BaseCyclic.md, ActuatorConfig.md) and
// ros2_kortex's hardware_interface.cpp; what could not be checked there is
// marked "unconfirmed".
//
// Threads: the controller calls send_velocities / send_gripper / read_state
// (one thread); each arm's loop thread exchanges frames with the arm. They
// meet only in LatestValue slots (wait-free triple buffers).
#pragma once

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <exception>
#include <expected>
#include <limits>
#include <memory>
#include <string>
#include <thread>
#include <utility>

#include <ActuatorConfigClientRpc.h>
#include <BaseClientRpc.h>
#include <BaseCyclicClientRpc.h>
#include <KDetailedException.h>
#include <RouterClient.h>
#include <SessionClientRpc.h>
#include <SessionManager.h>
#include <TransportClientTcp.h>
#include <TransportClientUdp.h>

#include <duet/driver/robot_driver.hpp>
#include <duet/time/spsc_queue.hpp>

#include "kinova/kortex_logic.hpp"

namespace duet::kortex {

namespace k_api = Kinova::Api;

/// Where and how to reach one arm.
struct Connection {
  std::string ip = "192.168.1.10";  ///< the Gen3's factory address
  std::string username = "admin";
  std::string password = "admin";
  std::uint32_t port = 10000;            ///< TCP: configuration and the high-level API
  std::uint32_t port_real_time = 10001;  ///< UDP: BaseCyclic
  std::uint32_t session_inactivity_timeout_ms = 60000;
  std::uint32_t connection_inactivity_timeout_ms = 2000;
  /// A lost UDP reply stalls the 1 kHz loop at most this long (the SDK's
  /// default is 3000 ms).
  std::uint32_t refresh_timeout_ms = 3;
  /// SCHED_FIFO priority of the loop thread (needs rtprio limits or
  /// CAP_SYS_NICE); 0 leaves the thread as it is.
  int real_time_priority = 0;
};

/// How commands reach the arm.
enum class CommandPath : std::uint8_t {
  /// LOW_LEVEL_SERVOING: BaseCyclic::Refresh every period over UDP,
  /// the actuators in the model's ActuatorMode.
  low_level,
  /// SINGLE_LEVEL_SERVOING: Base::SendJointSpeedsCommand over TCP at the
  /// model's fallback_period (~40 Hz); feedback still by RefreshFeedback
  /// every period. The fallback when low-level servoing is unavailable.
  high_level,
};

/// What an arm's loop has counted.
struct ArmCounters {
  std::uint64_t frames = 0;        ///< frames (or JointSpeeds) sent
  std::uint64_t late = 0;          ///< of those, zero because the command was late
  std::uint64_t refused = 0;       ///< of those, zero for another refusal
  std::uint64_t sdk_errors = 0;    ///< SDK calls that threw (reply timeouts included)
  std::uint64_t bad_feedback = 0;  ///< replies parse_feedback refused
  std::uint64_t router_errors = 0; ///< the routers' error callbacks
};

namespace detail {

/// kortex_logic.hpp's fault table against the installed SDK's own enum
/// names. A bit the SDK names differently is an error; a bit the SDK does
/// not know (an older SDK) is skipped; bits only the SDK knows are decoded
/// by number (still a fault).
inline std::expected<void, std::string> check_fault_tables() {
  namespace ac = k_api::ActuatorConfig;
  namespace base = k_api::Base;
  namespace common = k_api::Common;
  const auto mismatch = [](const char* bank, const FaultBit& bit, const std::string& sdk_name) {
    return std::string("fault table out of date (kortex_logic.hpp): ") + bank + " bit " + std::to_string(bit.mask) +
           " is " + sdk_name + " in the SDK, " + std::string(bit.name) + " here";
  };
  for (const FaultBit& bit : actuator_fault_bits) {
    const int value = static_cast<int>(bit.mask);
    if (!ac::SafetyIdentifierBankA_IsValid(value)) continue;
    const std::string& sdk_name = ac::SafetyIdentifierBankA_Name(static_cast<ac::SafetyIdentifierBankA>(value));
    if (sdk_name != bit.name) return std::unexpected(mismatch("actuator bank A", bit, sdk_name));
  }
  for (const FaultBit& bit : base_fault_bits) {
    const int value = static_cast<int>(bit.mask);
    if (!base::SafetyIdentifier_IsValid(value)) continue;
    const std::string& sdk_name = base::SafetyIdentifier_Name(static_cast<base::SafetyIdentifier>(value));
    if (sdk_name != bit.name) return std::unexpected(mismatch("base", bit, sdk_name));
  }
  for (const int value : {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 255}) {
    if (!common::ArmState_IsValid(value)) continue;
    const std::string& sdk_name = common::ArmState_Name(static_cast<common::ArmState>(value));
    if (sdk_name != to_string(static_cast<KortexArmState>(value)))
      return std::unexpected("arm state table out of date (kortex_logic.hpp): " + std::to_string(value) + " is " + sdk_name +
                             " in the SDK");
  }
  return {};
}

/// BaseCyclic::Feedback → RawFeedback (field for field, by actuator index).
inline void read_feedback(const k_api::BaseCyclic::Feedback& reply, Clock::time_point received, RawFeedback& raw) noexcept {
  raw.actuator_count = reply.actuators_size();
  const int n = std::min(raw.actuator_count, gen3_dofs);
  for (int a = 0; a < n; ++a) {
    const auto& act = reply.actuators(a);
    RawActuatorFeedback& out = raw.actuators[static_cast<std::size_t>(a)];
    out.position_deg = act.position();
    out.velocity_deg_s = act.velocity();
    out.torque_nm = act.torque();
    out.fault_bank_a = act.fault_bank_a();
    out.fault_bank_b = act.fault_bank_b();
  }
  raw.arm_state = static_cast<std::uint32_t>(reply.base().active_state());
  raw.base_fault_bank_a = reply.base().fault_bank_a();
  raw.base_fault_bank_b = reply.base().fault_bank_b();
  const auto& gripper = reply.interconnect().gripper_feedback();
  raw.gripper_position_percent = gripper.motor_size() > 0 ? gripper.motor(0).position()
                                                          : std::numeric_limits<float>::quiet_NaN();
  raw.received = received;
}

/// LowLevelFrame → BaseCyclic::Command (setters on existing elements only:
/// no allocation once the command holds its seven actuators).
inline void write_frame(const LowLevelFrame& frame, k_api::BaseCyclic::Command& command) noexcept {
  command.set_frame_id(frame.frame_id);
  for (int a = 0; a < gen3_dofs; ++a) {
    const ActuatorCommandFields& fields = frame.actuators[static_cast<std::size_t>(a)];
    k_api::BaseCyclic::ActuatorCommand* act = command.mutable_actuators(a);
    act->set_command_id(fields.command_id);
    act->set_position(fields.position_deg);
    act->set_velocity(fields.velocity_deg_s);
  }
}

/// JointSpeedsFrame → Base::JointSpeeds (joint_identifier a holds entry a).
inline void write_speeds(const JointSpeedsFrame& frame, k_api::Base::JointSpeeds& speeds) noexcept {
  for (int a = 0; a < gen3_dofs; ++a) speeds.mutable_joint_speeds(a)->set_value(frame.speed_deg_s[static_cast<std::size_t>(a)]);
}

}  // namespace detail

/// One Gen3 arm: its sessions, its servoing mode, its loop thread.
class KortexArm {
 public:
  /// Checks the SDK against the fault table, connects, refuses an arm in
  /// fault (faults are never cleared here: that is the operator's call),
  /// enters the path's servoing mode from the measured position, and starts
  /// the loop. The error says what failed.
  static std::expected<std::unique_ptr<KortexArm>, std::string> connect(const Connection& connection,
                                                                        const KortexModel& model, CommandPath path) {
    if (auto tables = detail::check_fault_tables(); !tables) return std::unexpected(tables.error());
    std::unique_ptr<KortexArm> arm(new KortexArm(connection, model, path));
    if (auto opened = arm->open(); !opened) return std::unexpected(connection.ip + ": " + opened.error());
    try {
      arm->running_.store(true, std::memory_order_release);
      arm->loop_ = std::thread([p = arm.get()] { p->run(); });
    } catch (const std::exception& e) {
      arm->running_.store(false, std::memory_order_release);
      return std::unexpected(connection.ip + ": loop thread: " + e.what());
    }
    if (connection.real_time_priority > 0) {
      sched_param param{};
      param.sched_priority = connection.real_time_priority;
      arm->real_time_ = pthread_setschedparam(arm->loop_.native_handle(), SCHED_FIFO, &param) == 0;
    }
    return arm;
  }

  KortexArm(const KortexArm&) = delete;
  KortexArm& operator=(const KortexArm&) = delete;

  /// Stops the loop after a last zero frame, puts velocity-mode actuators
  /// back in position mode and the base back in single-level servoing (as
  /// Kinova's examples leave it), closes the sessions.
  ~KortexArm() { close(); }

  /// Controller thread: the newest joint velocities [rad/s] by duet joint,
  /// stamped on arrival (the watchdog's clock starts here).
  void command(const JointVector& qd) noexcept { commands_.publish(StampedCommand{qd, Clock::now()}); }
  /// Controller thread: the gripper moves only while `command.active`.
  void gripper(const GripperCommand& command) noexcept { gripper_.publish(command); }
  /// Controller thread: the newest measurement; true if new since the last call.
  bool read_feedback(JointFeedback& out) noexcept { return feedback_.read(out); }

  [[nodiscard]] bool has_gripper() const noexcept { return has_gripper_; }
  [[nodiscard]] bool real_time() const noexcept { return real_time_; }
  [[nodiscard]] const KortexModel& model() const noexcept { return model_; }
  [[nodiscard]] CommandPath path() const noexcept { return path_; }
  [[nodiscard]] ArmCounters counters() const noexcept {
    constexpr auto r = std::memory_order_relaxed;
    return {frames_.load(r), late_.load(r), refused_.load(r), sdk_errors_.load(r), bad_feedback_.load(r),
            router_errors_.load(r)};
  }

 private:
  KortexArm(const Connection& connection, const KortexModel& model, CommandPath path)
      : connection_(connection),
        model_(model),
        path_(path),
        router_(&transport_, [this](k_api::KError) { router_errors_.fetch_add(1, std::memory_order_relaxed); }),
        router_real_time_(&transport_real_time_,
                          [this](k_api::KError) { router_errors_.fetch_add(1, std::memory_order_relaxed); }),
        session_(&router_),
        session_real_time_(&router_real_time_),
        base_(&router_),
        base_cyclic_(&router_real_time_),
        actuator_config_(&router_) {
    cyclic_options_.timeout_ms = connection.refresh_timeout_ms;
  }

  std::expected<void, std::string> open() {
    try {
      (void)transport_.connect(connection_.ip, connection_.port);
      (void)transport_real_time_.connect(connection_.ip, connection_.port_real_time);
      k_api::Session::CreateSessionInfo info;
      info.set_username(connection_.username);
      info.set_password(connection_.password);
      info.set_session_inactivity_timeout(connection_.session_inactivity_timeout_ms);
      info.set_connection_inactivity_timeout(connection_.connection_inactivity_timeout_ms);
      session_.CreateSession(info);
      session_real_time_.CreateSession(info);
      sessions_open_ = true;

      const std::uint32_t count = base_.GetActuatorCount().count();
      if (count != static_cast<std::uint32_t>(gen3_dofs))
        return std::unexpected("the arm has " + std::to_string(count) + " actuators, the driver drives 7");

      k_api::Base::ServoingModeInformation servoing;
      servoing.set_servoing_mode(path_ == CommandPath::low_level ? k_api::Base::LOW_LEVEL_SERVOING
                                                                 : k_api::Base::SINGLE_LEVEL_SERVOING);
      base_.SetServoingMode(servoing);
      servoing_set_ = true;

      // The measured start: every first command holds it.
      detail::read_feedback(base_cyclic_.RefreshFeedback(), Clock::now(), raw_);
      if (auto parsed = parse_feedback(model_, raw_, last_, last_); !parsed)
        return std::unexpected("first feedback: " + parsed.error().what());
      if (last_.faults.in_fault()) return std::unexpected("the arm is in fault: " + describe(last_.faults));
      has_gripper_ = !std::isnan(raw_.gripper_position_percent);
      feedback_.publish(last_);

      if (path_ == CommandPath::low_level) {
        for (int a = 0; a < gen3_dofs; ++a) cyclic_command_.add_actuators();
        if (has_gripper_) {
          // As ros2_kortex: the gripper's motor command rides in the interconnect part.
          cyclic_command_.mutable_interconnect()->mutable_command_id()->set_identifier(0);
          gripper_motor_ = cyclic_command_.mutable_interconnect()->mutable_gripper_command()->add_motor_cmd();
          gripper_motor_->set_position(raw_.gripper_position_percent);
          gripper_motor_->set_velocity(100.0f);  // [%] of the gripper's speed
          gripper_motor_->set_force(100.0f);     // [%] of its force
        }
        // A first frame at the measured position with zero velocity (no command yet: late).
        data_ = {};
        const FrameResult first = frame_low_level(model_, StampedCommand{}, last_, Clock::now(), data_, frame_);
        if (!first.sendable()) return std::unexpected("first frame: " + describe(first));
        detail::write_frame(frame_, cyclic_command_);
        (void)base_cyclic_.Refresh(cyclic_command_, 0);
        if (model_.config().mode == ActuatorMode::velocity) {
          // Device ids 1…7 for actuators 0…6, as Kinova's torque example uses
          // (device id 1 = the first actuator; 0 is the base). Unconfirmed for
          // arms whose device list differs.
          k_api::ActuatorConfig::ControlModeInformation mode;
          mode.set_control_mode(k_api::ActuatorConfig::ControlMode::VELOCITY);
          for (int a = 0; a < gen3_dofs; ++a) actuator_config_.SetControlMode(mode, static_cast<std::uint32_t>(a + 1));
          velocity_mode_set_ = true;
        }
      } else {
        for (int a = 0; a < gen3_dofs; ++a) {
          k_api::Base::JointSpeed* speed = joint_speeds_.add_joint_speeds();
          speed->set_joint_identifier(static_cast<std::uint32_t>(a));
          speed->set_value(0.0f);
        }
        gripper_command_.set_mode(k_api::Base::GRIPPER_POSITION);
        gripper_finger_ = gripper_command_.mutable_gripper()->add_finger();
        gripper_finger_->set_finger_identifier(1);
      }
      return {};
    } catch (k_api::KDetailedException& e) {
      return std::unexpected(std::string("Kortex: ") + e.what());
    } catch (const std::exception& e) {
      return std::unexpected(std::string("Kortex: ") + e.what());
    } catch (...) {
      return std::unexpected(std::string("Kortex: unknown exception"));
    }
  }

  void run() noexcept {
    const KortexConfig& config = model_.config();
    StampedCommand command{};  // none yet: late
    GripperCommand grip{};
    Clock::time_point due = Clock::now();
    Clock::time_point fallback_due = Clock::time_point::min();
    bool last_sent_moving = false;
    double last_sent_closing = std::numeric_limits<double>::quiet_NaN();
    while (running_.load(std::memory_order_acquire)) {
      std::this_thread::sleep_until(due);
      const PaceStep tick = pace(due, Clock::now(), config.period);  // no catching up after a stall
      due = tick.next_due;
      if (!tick.send) continue;
      (void)commands_.read(command);  // the newest, else the last one again (it ages)
      (void)gripper_.read(grip);
      const Clock::time_point now = Clock::now();  // after the read: no command from the future
      if (path_ == CommandPath::low_level) {
        low_level_tick(command, grip, now);
      } else {
        high_level_tick(command, grip, now, fallback_due, last_sent_moving, last_sent_closing);
      }
    }
  }

  void low_level_tick(const StampedCommand& command, const GripperCommand& grip, Clock::time_point now) noexcept {
    const FrameResult result = frame_low_level(model_, command, last_, now, data_, frame_);
    if (!result.sendable()) return;  // cannot happen after open(): it needs a valid first feedback
    count(result);
    detail::write_frame(frame_, cyclic_command_);
    if (gripper_motor_ != nullptr && grip.active)
      if (const auto percent = gripper_percent(grip.closing)) gripper_motor_->set_position(*percent);
    exchange([&] { return base_cyclic_.Refresh(cyclic_command_, 0, cyclic_options_); });
  }

  void high_level_tick(const StampedCommand& command, const GripperCommand& grip, Clock::time_point now,
                       Clock::time_point& due, bool& last_sent_moving, double& last_sent_closing) noexcept {
    const KortexConfig& config = model_.config();
    exchange([&] { return base_cyclic_.RefreshFeedback(0, cyclic_options_); });
    const bool fresh = command_fresh(command.arrived, now, config.command_timeout);
    const PaceStep step = fallback_step(due, now, config.fallback_period, fresh, last_sent_moving);
    due = step.next_due;
    if (!step.send) return;
    const FrameResult result = frame_joint_speeds(model_, command, now, speeds_frame_);
    count(result);
    detail::write_speeds(speeds_frame_, joint_speeds_);
    try {
      base_.SendJointSpeedsCommand(joint_speeds_);
      last_sent_moving = speeds_frame_.moving();
    } catch (...) {
      sdk_errors_.fetch_add(1, std::memory_order_relaxed);
      last_sent_moving = true;  // unknown what the base runs: a late command retries the stop at once
    }
    if (has_gripper_ && grip.active && grip.closing != last_sent_closing && gripper_percent(grip.closing)) {
      gripper_finger_->set_value(static_cast<float>(grip.closing));  // the high-level finger value is 0…1
      try {
        base_.SendGripperCommand(gripper_command_);
        last_sent_closing = grip.closing;
      } catch (...) {
        sdk_errors_.fetch_add(1, std::memory_order_relaxed);
      }
    }
  }

  /// One SDK exchange that returns a BaseCyclic::Feedback: stamped when the
  /// reply is back, parsed, published. `last_` stays the newest good one.
  template <class Call>
  void exchange(Call&& call) noexcept {
    try {
      const k_api::BaseCyclic::Feedback reply = call();
      const Clock::time_point received = Clock::now();
      detail::read_feedback(reply, received, raw_);
      if (parse_feedback(model_, raw_, last_, parsed_)) {
        last_ = parsed_;
        feedback_.publish(last_);
      } else {
        bad_feedback_.fetch_add(1, std::memory_order_relaxed);
      }
    } catch (...) {
      sdk_errors_.fetch_add(1, std::memory_order_relaxed);
    }
  }

  void count(const FrameResult& result) noexcept {
    frames_.fetch_add(1, std::memory_order_relaxed);
    if (result.refusal == Refusal::late_command) late_.fetch_add(1, std::memory_order_relaxed);
    else if (result.refusal != Refusal::none) refused_.fetch_add(1, std::memory_order_relaxed);
  }

  void close() noexcept {
    running_.store(false, std::memory_order_release);
    if (loop_.joinable()) loop_.join();
    try {
      if (path_ == CommandPath::low_level && servoing_set_ && last_.valid && cyclic_command_.actuators_size() == gen3_dofs) {
        // A last zero frame: a command never received is late by construction.
        const FrameResult result = frame_low_level(model_, StampedCommand{}, last_, Clock::now(), data_, frame_);
        if (result.sendable()) {
          detail::write_frame(frame_, cyclic_command_);
          (void)base_cyclic_.Refresh(cyclic_command_, 0, cyclic_options_);
        }
      }
      if (velocity_mode_set_) {
        k_api::ActuatorConfig::ControlModeInformation mode;
        mode.set_control_mode(k_api::ActuatorConfig::ControlMode::POSITION);
        for (int a = 0; a < gen3_dofs; ++a) actuator_config_.SetControlMode(mode, static_cast<std::uint32_t>(a + 1));
      }
      if (path_ == CommandPath::high_level && servoing_set_) base_.Stop();
      if (servoing_set_) {
        k_api::Base::ServoingModeInformation servoing;
        servoing.set_servoing_mode(k_api::Base::SINGLE_LEVEL_SERVOING);
        base_.SetServoingMode(servoing);
      }
    } catch (...) {
    }
    try {
      if (sessions_open_) {
        session_.CloseSession();
        session_real_time_.CloseSession();
      }
    } catch (...) {
    }
    try {
      router_.SetActivationStatus(false);
      transport_.disconnect();
      router_real_time_.SetActivationStatus(false);
      transport_real_time_.disconnect();
    } catch (...) {
    }
  }

  Connection connection_;
  KortexModel model_;
  CommandPath path_;
  std::atomic<std::uint64_t> router_errors_{0};  // before the routers: their callbacks count here

  // The SDK's objects, in construction order (destroyed in reverse).
  k_api::TransportClientTcp transport_;
  k_api::RouterClient router_;
  k_api::TransportClientUdp transport_real_time_;
  k_api::RouterClient router_real_time_;
  k_api::SessionManager session_;
  k_api::SessionManager session_real_time_;
  k_api::Base::BaseClient base_;
  k_api::BaseCyclic::BaseCyclicClient base_cyclic_;
  k_api::ActuatorConfig::ActuatorConfigClient actuator_config_;
  k_api::RouterClientSendOptions cyclic_options_{};
  bool sessions_open_ = false, servoing_set_ = false, velocity_mode_set_ = false;
  bool has_gripper_ = false, real_time_ = false;

  // The loop's own (touched by open(), then only by the loop thread, then by close()).
  KortexData data_{};
  RawFeedback raw_{};
  JointFeedback last_{}, parsed_{};
  LowLevelFrame frame_{};
  JointSpeedsFrame speeds_frame_{};
  k_api::BaseCyclic::Command cyclic_command_;
  k_api::GripperCyclic::MotorCommand* gripper_motor_ = nullptr;  // owned by cyclic_command_
  k_api::Base::JointSpeeds joint_speeds_;
  k_api::Base::GripperCommand gripper_command_;
  k_api::Base::Finger* gripper_finger_ = nullptr;  // owned by gripper_command_

  // Between the controller and the loop.
  LatestValue<StampedCommand> commands_;
  LatestValue<GripperCommand> gripper_;
  LatestValue<JointFeedback> feedback_;
  std::atomic<std::uint64_t> frames_{0}, late_{0}, refused_{0}, sdk_errors_{0}, bad_feedback_{0};
  std::atomic<bool> running_{false};
  std::thread loop_;
};

/// Both Gen3 arms as one duet RobotDriver.
class KortexDualDriver {
 public:
  static std::expected<KortexDualDriver, std::string> connect(const Connection& left, const KortexModel& left_model,
                                                              const Connection& right, const KortexModel& right_model,
                                                              CommandPath path) {
    auto l = KortexArm::connect(left, left_model, path);
    if (!l) return std::unexpected("left arm: " + l.error());
    auto r = KortexArm::connect(right, right_model, path);
    if (!r) return std::unexpected("right arm: " + r.error());  // the left one closes itself
    return KortexDualDriver(std::move(*l), std::move(*r));
  }

  [[nodiscard]] DriverCapabilities capabilities() const {
    const KortexConfig& c = left_->model().config();
    const double period_s = std::chrono::duration<double>(c.period).count();
    const double command_s = left_->path() == CommandPath::low_level
                                 ? period_s
                                 : std::chrono::duration<double>(c.fallback_period).count();
    return {.joints_per_arm = gen3_dofs, .state_rate_hz = 1.0 / period_s, .command_rate_hz = 1.0 / command_s,
            .has_gripper = left_->has_gripper() && right_->has_gripper(), .simulated = false};
  }

  /// Both arms' newest feedback; true when both have one and either is new.
  /// The stamp is the older of the two, so the controller's state-age check
  /// sees the staler arm.
  bool read_state(DualJointState<gen3_dofs>& out) {
    const bool new_left = left_->read_feedback(left_feedback_);
    const bool new_right = right_->read_feedback(right_feedback_);
    if (!left_feedback_.valid || !right_feedback_.valid || !(new_left || new_right)) return false;
    out.stamp = std::min(left_feedback_.stamp, right_feedback_.stamp);
    out.q_left = left_feedback_.q;
    out.qd_left = left_feedback_.qd;
    out.q_right = right_feedback_.q;
    out.qd_right = right_feedback_.qd;
    out.gripper_left = std::isnan(left_feedback_.gripper) ? 0.0 : left_feedback_.gripper;
    out.gripper_right = std::isnan(right_feedback_.gripper) ? 0.0 : right_feedback_.gripper;
    return true;
  }

  void send_velocities(const JointVector& qd_left, const JointVector& qd_right) {
    left_->command(qd_left);
    right_->command(qd_right);
  }

  void send_gripper(Side side, const GripperCommand& command) { arm(side).gripper(command); }

  /// The last feedback read_state took (faults included: the RobotDriver
  /// concept carries none, so the app asks here).
  [[nodiscard]] const JointFeedback& last_feedback(Side side) const noexcept {
    return side == Side::left ? left_feedback_ : right_feedback_;
  }
  [[nodiscard]] ArmCounters counters(Side side) const noexcept {
    return (side == Side::left ? *left_ : *right_).counters();
  }

 private:
  KortexDualDriver(std::unique_ptr<KortexArm> left, std::unique_ptr<KortexArm> right)
      : left_(std::move(left)), right_(std::move(right)) {}
  KortexArm& arm(Side side) noexcept { return side == Side::left ? *left_ : *right_; }

  std::unique_ptr<KortexArm> left_, right_;
  JointFeedback left_feedback_{}, right_feedback_{};
};

static_assert(RobotDriver<KortexDualDriver>);

}  // namespace duet::kortex
