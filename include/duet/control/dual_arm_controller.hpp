#pragma once
/// @file
/// The dual-arm controller: operator stream, dead-man, mapping, resolved-rate
/// step, penalties and the hard layer composed into one real-time tick.
///
/// The order of the stages, and why (one tick, both arms):
///  1. inputs: robot state and operator samples arrive between ticks
///     (`set_robot_state`, `set_operator`); samples are validated, feed the
///     FSM's heartbeat and enabling device, and go into a timestamp buffer.
///  2. FSM per arm (or one shared): IDLE / ACTIVE / SAFE-STOP. On entering
///     ACTIVE the arm is re-engaged from the measured state: limiter and
///     monitor reset to it, the clutch captured, so nothing stale survives.
///  3. target: the buffer read `operator_delay` in the past (interpolated,
///     never extrapolated), mapped to the tool target; its velocity over
///     `feed_forward_window` before that, the feed-forward.
///  4. kinematics and distances at the commanded positions (the limiter's):
///     the path the arm is sent along.
///  5. resolved-rate step per ACTIVE arm (joint-limit damper and singularity
///     damping inside it).
///  6. penalties, in the order named (soft: they shape q̇ of both arms).
///  7. tool speed cap (when on), `margin` below the cap.
///  8. limiter per arm: velocity, acceleration, jerk, braking before
///     position limits; arms not ACTIVE brake here (the controlled stop).
///     With the tool cap on, a command passes only if its twist and every
///     tick of the brake from the state it leaves keep the cap (a bound on
///     the whole stop, else the stop simulated with J along it): so every
///     later stop from an accepted state keeps it too. Else the limiter
///     tries half the target, then zero, else the arm brakes.
///  9. braking guard: the state the limiter leaves must still be able to stop
///     short of ds_min for every pair (see braking_guard.hpp); else that arm
///     brakes. This is what makes the collision guarantee hold for the command
///     actually sent, after the limiter's lag.
/// 10. output monitor: an independent re-check of the final command; a
///     violation starts SAFE-STOP and sends the brake instead. If the brake
///     too breaks a rule of where the state leads (position reserve,
///     distance, tool speed), it still goes out: it is the fastest stop the
///     robot can follow. If it breaks velocity, acceleration or jerk (a
///     fault inside duet), zero goes out and the arms restart from rest.
/// A stage that fails (NaN, a collision, a penalty asking to stop) starts
/// SAFE-STOP: the arms brake along the limiter, never jump to zero.

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <expected>
#include <limits>
#include <optional>
#include <span>
#include <tuple>
#include <utility>

#include <Eigen/Core>

#include <duet/collision/collision_data.hpp>
#include <duet/collision/distance.hpp>
#include <duet/control/braking_guard.hpp>
#include <duet/control/controller_config.hpp>
#include <duet/control/feedback.hpp>
#include <duet/control/operator_input.hpp>
#include <duet/control/output_monitor.hpp>
#include <duet/control/penalty.hpp>
#include <duet/control/stop_tool_speed.hpp>
#include <duet/control/teleop_mapping.hpp>
#include <duet/ik/resolved_rate.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/safety/command_validation.hpp>
#include <duet/safety/dead_man_fsm.hpp>
#include <duet/safety/enabling_device.hpp>
#include <duet/safety/rate_limiter.hpp>
#include <duet/safety/tool_speed_cap.hpp>
#include <duet/spatial/pose_error.hpp>
#include <duet/spatial/validation.hpp>
#include <duet/time/timestamp_buffer.hpp>

namespace duet {

enum class TickStatus : std::uint8_t {
  ok,            ///< commands computed (moving, holding or at rest)
  stopping,      ///< at least one arm is braking in a controlled stop
  monitor_stop,  ///< the output monitor refused the command: braking instead (SAFE-STOP)
  invalid_time,  ///< `now` is not finite or went backwards: both arms brake
};

constexpr std::string_view to_string(TickStatus s) noexcept {
  switch (s) {
    case TickStatus::ok: return "ok";
    case TickStatus::stopping: return "stopping";
    case TickStatus::monitor_stop: return "monitor stop";
    case TickStatus::invalid_time: return "invalid time";
  }
  return "unknown";
}

enum class InputStatus : std::uint8_t {
  accepted,
  rejected_size,        ///< a joint vector of the wrong size
  rejected_not_finite,  ///< NaN or ±inf in the joints, or a time that is not finite
  rejected_pose,        ///< a hand pose refused by validation (a jump, NaN, not a rotation): SAFE-STOP
  rejected_stamp,       ///< a stamp ahead of its arrival or too late: ignored, no heartbeat
};

/// The gripper command: `closing` in [0, 1] (0 open, 1 closed), held where
/// it was while the arm is not ACTIVE.
struct GripperCommand {
  double closing = 0.0;
  bool active = false;  ///< the arm is ACTIVE: the driver may move the gripper
};

/// Stages of the tick, for the per-stage computation time.
enum class Stage : std::uint8_t { inputs, kinematics, resolved_rate, penalties, limiter, guard, monitor, count };

template <int N>
struct ArmOutput {
  typename Chain<N>::JointVector qd;  ///< joint velocity command [rad/s] (dim N)
  ArmState state = ArmState::idle;
  NotEnabledReason why_not_enabled = NotEnabledReason::not_updated;
  /// The reason of this arm's last FSM transition, if it had one.
  std::optional<TransitionReason> last_transition;
  ArmFeedback feedback{};
  GripperCommand gripper{};
};

template <int N>
struct ControllerOutput {
  ArmOutput<N> left, right;
  TickStatus status = TickStatus::ok;
  MonitorReport monitor{};  ///< the monitor's last verdict (a violation: what and where)
  std::chrono::nanoseconds compute_time{};  ///< this tick's own computation time
  std::array<std::chrono::nanoseconds, static_cast<std::size_t>(Stage::count)> stage_time{};
  int guard_pair = -1;  ///< the pair that made the guard brake an arm this tick, if any
};

template <int N, Clock C = std::chrono::steady_clock, class... Penalties>
  requires(Penalty<Penalties, N> && ...)
class DualArmController {
 public:
  using time_point = typename C::time_point;
  using duration = typename C::duration;
  using JointVector = typename Chain<N>::JointVector;
  using Config = ControllerConfig<C>;
  static constexpr std::size_t buffer_capacity = 64;  ///< 0.7 s of a 90 Hz stream

  /// The controller for `robot` and `collision_model` (both must outlive
  /// it), with `config` and the penalties, applied in the order given. The
  /// error names the first bad field, prefixed by its part ("limiter.jerk").
  static std::expected<DualArmController, InputError> create(const DualArmModel<N>& robot,
                                                             const CollisionModel& collision_model,
                                                             const Config& config, Penalties... penalties) {
    const auto in = [](const char* part, std::expected<void, InputError> r) -> std::expected<void, InputError> {
      if (r) return {};
      InputError e = r.error();
      e.part = part;
      return std::unexpected(e);
    };
    const auto check = [&](const char* part, const auto& made) -> std::expected<void, InputError> {
      if (made) return {};
      return in(part, std::unexpected(made.error()));
    };
    if (robot.left.dofs() != robot.right.dofs() || (N != Eigen::Dynamic && robot.left.dofs() != N))
      return std::unexpected(InputError{InputErrorCode::wrong_size, "robot"});
    if (!(std::isfinite(config.period_s) && config.period_s >= 1e-6 && config.period_s <= 1.0))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "period_s"});
    if (!(config.operator_delay > duration::zero()) || !bounded_limit(config.operator_delay))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "operator_delay"});
    if (config.feed_forward_window != duration::zero() && !bounded_limit(config.feed_forward_window))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "feed_forward_window"});
    if (!(std::isfinite(config.max_tracking_error) && config.max_tracking_error > 0.0))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "max_tracking_error"});

    auto fsm = DeadManFsm<C>::create(config.fsm);
    if (auto ok = check("fsm", fsm); !ok) return std::unexpected(ok.error());
    auto device = EnablingDevice::create(config.enabling_device);
    if (auto ok = check("enabling_device", device); !ok) return std::unexpected(ok.error());
    auto validator = PoseCommandValidator<C>::create(config.validation);
    if (auto ok = check("validation", validator); !ok) return std::unexpected(ok.error());
    typename TimestampBuffer<OperatorSample, buffer_capacity, C>::Config buffer_config;
    buffer_config.max_gap = config.operator_max_gap;
    auto buffer = TimestampBuffer<OperatorSample, buffer_capacity, C>::create(buffer_config);
    if (auto ok = check("operator_max_gap", buffer); !ok) return std::unexpected(ok.error());
    auto left_mapping = TeleopMapping::create(config.left_mapping);
    if (auto ok = check("left_mapping", left_mapping); !ok) return std::unexpected(ok.error());
    auto right_mapping = TeleopMapping::create(config.right_mapping);
    if (auto ok = check("right_mapping", right_mapping); !ok) return std::unexpected(ok.error());
    auto left_rr = ResolvedRate<N>::create(robot.left, config.resolved_rate);
    if (auto ok = check("resolved_rate", left_rr); !ok) return std::unexpected(ok.error());
    auto right_rr = ResolvedRate<N>::create(robot.right, config.resolved_rate);
    if (auto ok = check("resolved_rate", right_rr); !ok) return std::unexpected(ok.error());
    auto left_limits = make_rate_limits(robot.left, config.limiter);
    if (auto ok = check("limiter", left_limits); !ok) return std::unexpected(ok.error());
    auto right_limits = make_rate_limits(robot.right, config.limiter);
    if (auto ok = check("limiter", right_limits); !ok) return std::unexpected(ok.error());
    auto left_limiter = RateLimiter<N>::create(*left_limits, config.period_s);
    if (auto ok = check("limiter", left_limiter); !ok) return std::unexpected(ok.error());
    auto right_limiter = RateLimiter<N>::create(*right_limits, config.period_s);
    if (auto ok = check("limiter", right_limiter); !ok) return std::unexpected(ok.error());
    const double cap_margin = config.tool_speed_cap.margin;
    if (!(std::isfinite(cap_margin) && cap_margin >= 0.0 && cap_margin < 1.0))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "tool_speed_cap.margin"});
    auto cap = ToolSpeedCap::create(config.tool_speed_cap.max_linear_speed * (1.0 - cap_margin),
                                    config.tool_speed_cap.max_angular_speed * (1.0 - cap_margin));
    if (auto ok = check("tool_speed_cap", cap); !ok) return std::unexpected(ok.error());
    const GripperConfig& g = config.gripper;
    if (!(std::isfinite(g.open_below) && std::isfinite(g.close_above) && g.open_below >= 0.0 &&
          g.open_below < g.close_above && g.close_above <= 1.0))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "gripper"});
    auto guard = BrakingGuard<N>::create(robot, collision_model, config.collision.minimum_distance);
    if (auto ok = check("collision", guard); !ok) return std::unexpected(ok.error());
    OutputMonitorConfig monitor_config;
    monitor_config.period_s = config.period_s;
    monitor_config.minimum_distance = config.collision.minimum_distance;
    monitor_config.tool_speed_cap = config.tool_speed_cap.enabled;
    monitor_config.max_linear_speed = config.tool_speed_cap.max_linear_speed;
    monitor_config.max_angular_speed = config.tool_speed_cap.max_angular_speed;
    monitor_config.relative_tolerance = config.monitor_relative_tolerance;
    monitor_config.absolute_tolerance = config.monitor_absolute_tolerance;
    auto monitor = OutputMonitor<N>::create(robot, collision_model, *left_limits, *right_limits, monitor_config);
    if (auto ok = check("monitor", monitor); !ok) return std::unexpected(ok.error());
    auto data = CollisionData::create(collision_model, config.collision.influence_distance);
    if (auto ok = check("collision", data); !ok) return std::unexpected(ok.error());

    return DualArmController(robot, collision_model, config, *fsm, *device, *validator, std::move(*buffer),
                             *left_mapping, *right_mapping, std::move(*left_rr), std::move(*right_rr),
                             std::move(*left_limiter), std::move(*right_limiter), *cap, std::move(*guard),
                             std::move(*monitor), std::move(*data), std::move(penalties)...);
  }

  /// An output with its vectors sized for this robot (allocates: call once).
  [[nodiscard]] ControllerOutput<N> make_output() const {
    ControllerOutput<N> out;
    out.left.qd = JointVector::Zero(dofs_);
    out.right.qd = JointVector::Zero(dofs_);
    return out;
  }

  /// The measured joint positions [rad] (dim N each), received at
  /// `received_at` (local clock). Refused, changing nothing, if a size is
  /// wrong or an entry is not finite; the FSM then sees no fresh state.
  template <class QL, class QR>
  InputStatus set_robot_state(time_point received_at, const Eigen::MatrixBase<QL>& q_left,
                              const Eigen::MatrixBase<QR>& q_right) noexcept {
    if (q_left.size() != dofs_ || q_right.size() != dofs_) return InputStatus::rejected_size;
    if (!finite_time(received_at) || !validate_joint_positions(q_left, dofs_, "q_left") ||
        !validate_joint_positions(q_right, dofs_, "q_right"))
      return InputStatus::rejected_not_finite;
    q_measured_[0] = q_left;
    q_measured_[1] = q_right;
    has_robot_state_ = true;
    for (auto& fsm : fsm_) fsm.robot_state_received(received_at);
    return InputStatus::accepted;
  }

  /// One operator sample stamped `stamp` (the sender's time mapped to the
  /// local clock) that arrived at `received_at`. Grips go to the enabling
  /// devices, the sample is a heartbeat, the poses are validated (a jump or a
  /// NaN pose faults the arm it drives: SAFE-STOP) and buffered.
  InputStatus set_operator(time_point stamp, time_point received_at, const OperatorSample& sample) noexcept {
    if (!finite_time(stamp) || !finite_time(received_at)) return InputStatus::rejected_not_finite;
    // The grips first: a release or panic counts even if the pose is bad. A
    // grip outside [0, 1] is no reading of the device: a fault, not a release.
    const auto grip = [](double g) { return g >= 0.0 && g <= 1.0 ? g : std::numeric_limits<double>::quiet_NaN(); };
    const EnablePosition left_grip = devices_[0].update(grip(sample.left.grip));
    const EnablePosition right_grip = devices_[1].update(grip(sample.right.grip));
    if (config_.dead_man == DeadManMode::shared) {
      fsm_[0].enable_device(combine(left_grip, right_grip));
    } else {
      fsm_[0].enable_device(left_grip);
      fsm_[1].enable_device(right_grip);
    }
    const HeartbeatStatus beat = fsm_[0].heartbeat(Heartbeat<C>{received_at, stamp});
    if (config_.dead_man == DeadManMode::per_arm) (void)fsm_[1].heartbeat(Heartbeat<C>{received_at, stamp});
    if (beat != HeartbeatStatus::accepted) return InputStatus::rejected_stamp;
    InputStatus status = InputStatus::accepted;
    bool reanchored = false;
    const HandInput* hands[2] = {&sample.left, &sample.right};
    for (int arm = 0; arm < 2; ++arm) {
      if (!hands[arm]->tracked) continue;
      auto event = validators_[arm].check(stamp, hands[arm]->vr_world_T_hand, received_at);
      if (!event) {
        // A pose that jumps or is not a pose never reaches the arm: stop it.
        if (event.error() != CommandFault::stamp_ahead && event.error() != CommandFault::stamp_not_finite) {
          fsm_for(arm).fault();
          operator_fault_[arm] = true;
        }
        status = InputStatus::rejected_pose;
      } else if (*event == CommandEvent::reanchored) {
        reanchored = true;
      }
    }
    if (status != InputStatus::accepted) return status;
    if (reanchored) {
      // The stream starts again here (after a gap, or after a sample stamped
      // in the future): nothing before this sample is judged against it, so
      // nothing before it may be read either. The arms wait for the read
      // time to reach it, then capture the clutch from there: no jump.
      buffer_.clear();
      reengage_[0] = reengage_[1] = true;
      // With a registered (absolute) mapping no clutch absorbs what moved
      // meanwhile, and the move was never checked: a following arm stops.
      for (int arm = 0; arm < 2; ++arm)
        if (engaged_[arm] && (arm == 0 ? config_.left_mapping : config_.right_mapping).mode == MappingMode::absolute) {
          fsm_for(arm).fault();
          operator_fault_[arm] = true;
        }
    }
    // What the buffer keeps: an untracked hand's pose is not used and a
    // non-finite trigger holds the last one, so neither may make the whole
    // sample (the other hand's too) invalid.
    buffered_ = sample;
    HandInput* buffered_hands[2] = {&buffered_.left, &buffered_.right};
    for (int arm = 0; arm < 2; ++arm) {
      HandInput& hand = *buffered_hands[arm];
      if (!hand.tracked) hand.vr_world_T_hand.setIdentity();
      if (std::isfinite(hand.trigger)) last_trigger_[arm] = hand.trigger;
      else hand.trigger = last_trigger_[arm];
    }
    if (!validate_bounded_pose(buffered_.vr_world_T_head, "vr_world_T_head")) buffered_.vr_world_T_head.setIdentity();
    switch (buffer_.insert(stamp, buffered_, received_at)) {
      case InsertStatus::appended:
      case InsertStatus::reordered:
      case InsertStatus::replaced: return InputStatus::accepted;
      case InsertStatus::rejected_invalid: return InputStatus::rejected_pose;
      default: return InputStatus::rejected_stamp;
    }
  }

  /// The transport reports the operator link gone: both arms stop.
  void link_lost() noexcept {
    for (auto& fsm : fsm_) fsm.link_lost();
  }
  /// Acknowledges a SAFE-STOP (needed when `fsm.reset_required_after_safe_stop`).
  void reset() noexcept {
    for (auto& fsm : fsm_) fsm.reset();
  }
  /// The user vouches that the cause of a latched fault (a monitor violation,
  /// a collision, a penalty's stop) is gone.
  void clear_fault() noexcept {
    for (auto& fsm : fsm_) fsm.clear_fault();
  }

  /// One control period at `now`: the commands for both arms into `out`
  /// (from `make_output`). noexcept, allocation-free, lock-free.
  [[nodiscard]] TickStatus tick(time_point now, ControllerOutput<N>& out) noexcept {
    using steady = std::chrono::steady_clock;
    const auto t_start = steady::now();
    auto t_stage = t_start;
    const auto lap = [&](Stage stage) {
      const auto t = steady::now();
      out.stage_time[static_cast<std::size_t>(stage)] = t - t_stage;
      t_stage = t;
    };
    out.guard_pair = -1;
    out.monitor = {};
    const bool time_ok = finite_time(now) && (!last_tick_ || *last_tick_ <= now);
    if (time_ok) last_tick_ = now;

    // 2. The FSMs, and re-engaging an arm that (re)enters ACTIVE.
    bool active[2] = {false, false};
    for (int arm = 0; arm < 2; ++arm) {
      ArmOutput<N>& o = arm_output(out, arm);
      const bool standstill = limiters_[arm].velocity().isZero(0.0) && limiters_[arm].acceleration().isZero(0.0);
      std::optional<Transition<C>> transition;
      if (time_ok && (arm == 0 || config_.dead_man == DeadManMode::per_arm))
        transition = fsm_[arm].update(now, standstill && standstill_of_other(arm));
      const DeadManFsm<C>& fsm = fsm_for(arm);
      if (config_.dead_man == DeadManMode::shared && arm == 1) transition = shared_transition_;
      if (arm == 0) shared_transition_ = transition;
      o.state = fsm.state();
      o.why_not_enabled = fsm.why_not_enabled();
      if (transition) o.last_transition = transition->reason;
      // An operator-input fault clears itself once the arm is at rest: the
      // FSM still needs a full release before it enables again.
      if (operator_fault_[arm] && fsm.state() != ArmState::active && standstill) {
        fsm_for(arm).clear_fault();
        operator_fault_[arm] = false;
      }
      active[arm] = time_ok && fsm.state() == ArmState::active && has_robot_state_;
      if (active[arm] && (!engaged_[arm] || reengage_[arm])) active[arm] = engage(arm, now);
      if (!active[arm]) engaged_[arm] = false;
      // At rest and not following, the commanded path is wherever the robot
      // is: distances and the monitor track the measured joints.
      if (!engaged_[arm] && standstill && has_robot_state_ && limiters_[arm].reset(q_measured_[arm]))
        monitor_.reset(arm, q_measured_[arm], zero_, zero_);
    }
    lap(Stage::inputs);

    // 3–4. Targets, kinematics and distances at the commanded positions.
    // The buffer does not change during a tick: each read time is looked up
    // once, for both arms and for the gripper.
    using Read = decltype(buffer_.lookup(now));
    std::optional<Read> read_now, read_before;
    const auto sample_now = [&]() -> const Read& {
      if (!read_now) read_now.emplace(buffer_.lookup(now - config_.operator_delay));
      return *read_now;
    };
    bool have_target[2] = {false, false};
    for (int arm = 0; arm < 2; ++arm) {
      const Chain<N>& chain = arm == 0 ? robot_->left : robot_->right;
      compute_tool_jacobian(chain, kin_[arm], limiters_[arm].position());
      update_link_frames(chain, kin_[arm]);
      if (!active[arm]) continue;
      const Read& sample = sample_now();
      const HandInput& hand = arm == 0 ? sample.value.left : sample.value.right;
      if (sample.found() && hand.tracked) {
        base_T_target_[arm] = base_T_target(arm, hand);
        have_target[arm] = true;
        target_twist_[arm].setZero();
        if (config_.feed_forward_window > duration::zero()) {
          if (!read_before)
            read_before.emplace(buffer_.lookup(now - config_.operator_delay - config_.feed_forward_window));
          const Read& before = *read_before;
          const HandInput& earlier = arm == 0 ? before.value.left : before.value.right;
          if (before.found() && earlier.tracked)
            target_twist_[arm] = pose_error(base_T_target(arm, earlier), base_T_target_[arm]) /
                                 std::chrono::duration<double>(config_.feed_forward_window).count();
        }
      }
    }
    place_geometries(*collision_model_, collision_data_, *robot_, kin_[0], kin_[1]);
    const bool collision_free = compute_distances(*collision_model_, collision_data_);
    lap(Stage::kinematics);

    // 5. The resolved-rate step per ACTIVE arm with a target.
    FeedbackCause cause[2] = {FeedbackCause::tracking, FeedbackCause::tracking};
    int cause_joint[2] = {-1, -1}, cause_pair[2] = {-1, -1};
    bool fault = !collision_free;
    qd_.setZero();
    for (int arm = 0; arm < 2; ++arm) {
      ArmOutput<N>& o = arm_output(out, arm);
      o.feedback.achieved_ratio = 1.0;
      if (!active[arm]) continue;
      if (!have_target[arm]) {
        cause[arm] = FeedbackCause::no_target;
        continue;
      }
      // kin_ holds the tool pose and Jacobian at the commanded positions.
      auto step = rr_[arm].step(kin_[arm], base_T_target_[arm], target_twist_[arm], rr_result_[arm]);
      if (!step) {
        fault = true;
        continue;
      }
      qd_.segment(arm * dofs_, dofs_) = rr_result_[arm].qd;
      o.feedback.achieved_ratio = rr_result_[arm].achieved_ratio;
      const StepLimit limited = rr_result_[arm].limited_by;
      if (has(limited, StepLimit::joint_limit)) cause[arm] = FeedbackCause::joint_limit;
      else if (has(limited, StepLimit::singularity)) cause[arm] = FeedbackCause::singularity;
      else if (has(limited, StepLimit::saturation)) cause[arm] = FeedbackCause::saturation;
      else if (has(limited, StepLimit::twist_cap) && rr_result_[arm].pose_error.template head<3>().norm() >
                                                          robot_arm(arm).reach())
        cause[arm] = FeedbackCause::out_of_reach;
      cause_joint[arm] = rr_result_[arm].limiting_joint;
    }
    asked_ = qd_;
    lap(Stage::resolved_rate);

    // 6. Penalties, in the order named; each one's effect is measured here.
    if (!fault) {
      const PenaltyInput<N> input{*robot_,          kin_[0],  kin_[1],  *collision_model_, collision_data_,
                                  config_.period_s, active[0], active[1]};
      std::apply([&](auto&... penalty) { ((fault = fault || run_penalty(penalty, input, active, cause, cause_joint, cause_pair)), ...); },
                 penalties_);
    }
    // 7. The tool speed cap, per arm, on what the penalties left.
    if (!fault && config_.tool_speed_cap.enabled)
      for (int arm = 0; arm < 2; ++arm) {
        if (!active[arm]) continue;
        auto segment = qd_.segment(arm * dofs_, dofs_);
        const double factor = tool_cap_.apply(kin_[arm].base_J_tool, segment);
        if (factor < 1.0 && cause[arm] == FeedbackCause::tracking) cause[arm] = FeedbackCause::saturation;
      }
    if (!qd_.allFinite()) fault = true;
    // 7b. The speed the braking guard will accept: arms that would move a
    // pair inside its stopping margin are slowed together, so that the
    // limiter approaches a speed the guard lets through instead of the
    // guard braking every other tick.
    if (!fault) slow_for_guard(active, cause, cause_pair);
    lap(Stage::penalties);

    // A fault stops both arms: SAFE-STOP from the next update, braking now.
    if (fault) {
      for (auto& fsm : fsm_) fsm.fault();
      active[0] = active[1] = false;
    }

    // 8. The limiter: following for ACTIVE arms, braking for the others.
    bool plain_brake[2] = {false, false};  // on the limiter's own brake path
    for (int arm = 0; arm < 2; ++arm) {
      saved_[arm] = limiters_[arm];  // same sizes: copies into kept storage
      auto qd_arm = arm_output(out, arm).qd.head(dofs_);
      if (active[arm]) {
        const RateLimitResult r = limiters_[arm].limit(qd_.segment(arm * dofs_, dofs_), qd_arm);
        if (r.first_limited_joint >= 0 && cause[arm] == FeedbackCause::tracking) {
          cause[arm] = has(r.limited_by, RateLimit::position) ? FeedbackCause::joint_limit : FeedbackCause::saturation;
          cause_joint[arm] = r.first_limited_joint;
        }
      } else {
        (void)limiters_[arm].brake(qd_arm);
        plain_brake[arm] = true;
        if (config_.tool_speed_cap.enabled && !within_tool_cap(arm, qd_arm)) {
          // Each joint brakes at its own rate, so the tool may speed up on
          // the way: slow down along the current motion instead, if that
          // keeps the cap (the guard below still brakes it if it must).
          for (const double scale : {0.5, 0.8}) {  // both below 1: it always slows
            limiters_[arm] = saved_[arm];
            (void)limiters_[arm].limit(scale * saved_[arm].velocity(), qd_arm);
            if (within_tool_cap(arm, qd_arm)) {
              plain_brake[arm] = false;
              break;
            }
          }
          if (plain_brake[arm]) {
            limiters_[arm] = saved_[arm];
            (void)limiters_[arm].brake(qd_arm);
          }
        }
      }
      if (active[arm] && config_.tool_speed_cap.enabled && !within_tool_cap(arm, qd_arm)) {
        // The limiter's lag carried the tool past the cap: approach a lower
        // target from the same state, else brake.
        cause[arm] = FeedbackCause::saturation;
        bool within = false;
        for (const double scale : {0.5, 0.0}) {
          limiters_[arm] = saved_[arm];
          (void)limiters_[arm].limit(scale * qd_.segment(arm * dofs_, dofs_), qd_arm);
          if ((within = within_tool_cap(arm, qd_arm))) break;
        }
        if (!within) {
          limiters_[arm] = saved_[arm];
          (void)limiters_[arm].brake(qd_arm);
          plain_brake[arm] = true;
          active[arm] = false;
        }
      }
    }
    lap(Stage::limiter);

    // 9. The braking guard, on the state each arm would reach.
    for (int attempt = 0; attempt < 3; ++attempt) {
      for (int arm = 0; arm < 2; ++arm) fill_travel(arm);
      const GuardVerdict verdict = guard_.check(collision_data_, travel_);
      if (verdict.safe) break;
      out.guard_pair = verdict.pair;
      // Brake the arms the unsafe pair involves that are not on the brake
      // path yet; on the last attempt (or if none is left), both.
      const auto& pair = collision_model_->pairs()[static_cast<std::size_t>(verdict.pair)];
      bool involved[2] = {false, false};
      for (const int g : {pair.a, pair.b}) {
        const Carrier c = collision_model_->geometries()[static_cast<std::size_t>(g)].carrier;
        if (c == Carrier::left) involved[0] = true;
        if (c == Carrier::right) involved[1] = true;
      }
      bool braked_one = false;
      for (int arm = 0; arm < 2; ++arm)
        if ((involved[arm] || attempt == 2) && !plain_brake[arm]) {
          limiters_[arm] = saved_[arm];
          auto qd_arm = arm_output(out, arm).qd.head(dofs_);
          (void)limiters_[arm].brake(qd_arm);
          active[arm] = false;  // braking this tick (still ACTIVE in the FSM)
          plain_brake[arm] = true;
          braked_one = true;
          const bool environment = collision_model_->is_environment_pair(pair);
          cause[arm] = environment ? FeedbackCause::environment : FeedbackCause::self_collision;
          cause_pair[arm] = verdict.pair;
        }
      if (!braked_one) break;  // both arms already braking: the stop path from a state that held
    }
    lap(Stage::guard);

    // 10. The output monitor: a violation never reaches the driver.
    out.monitor = monitor_.check(out.left.qd, out.right.qd);
    TickStatus status = time_ok ? TickStatus::ok : TickStatus::invalid_time;
    if (!out.monitor.ok()) {
      for (auto& fsm : fsm_) fsm.fault();
      for (int arm = 0; arm < 2; ++arm) {
        limiters_[arm] = saved_[arm];
        auto qd_arm = arm_output(out, arm).qd.head(dofs_);
        (void)limiters_[arm].brake(qd_arm);
      }
      const MonitorReport second = monitor_.check(out.left.qd, out.right.qd);
      if (!second.ok() && is_envelope_violation(second.violation)) {
        // The brake is the fastest stop within the limits: nothing the
        // robot can follow stops sooner, so it is what goes out.
        monitor_.record(out.left.qd, out.right.qd);
      } else if (!second.ok()) {
        // The brake itself breaks the limits (a fault inside duet): hold,
        // and restart the limiter and the monitor from rest where they are.
        for (int arm = 0; arm < 2; ++arm) {
          arm_output(out, arm).qd.setZero();
          (void)limiters_[arm].reset(saved_[arm].position());
          monitor_.reset(arm, saved_[arm].position(), zero_, zero_);
        }
      }
      status = TickStatus::monitor_stop;
    }
    // The robot must follow the commanded path; if it does not, stop.
    for (int arm = 0; arm < 2; ++arm)
      if (engaged_[arm] && has_robot_state_ && tracking_error(arm) > config_.max_tracking_error) fsm_for(arm).fault();
    lap(Stage::monitor);

    // Feedback and the gripper.
    for (int arm = 0; arm < 2; ++arm) {
      ArmOutput<N>& o = arm_output(out, arm);
      const bool is_active = fsm_for(arm).state() == ArmState::active;
      if (!is_active || fault) cause[arm] = FeedbackCause::stopped;
      o.feedback.cause = cause[arm];
      o.feedback.joint = cause_joint[arm];
      o.feedback.pair = cause_pair[arm];
      o.feedback.intensity = cause[arm] == FeedbackCause::stopped ? (is_active ? 1.0 : 0.0)
                                                                  : damping_intensity(arm, o.qd);
      if (is_active && status != TickStatus::monitor_stop) {
        const Read& sample = sample_now();
        if (sample.found()) update_gripper(arm, arm == 0 ? sample.value.left.trigger : sample.value.right.trigger);
      }
      o.gripper.closing = gripper_[arm];
      o.gripper.active = is_active;
      if (o.state != ArmState::active && status == TickStatus::ok && !(o.qd.isZero(0.0))) status = TickStatus::stopping;
    }
    out.status = status;
    out.compute_time = steady::now() - t_start;
    return status;
  }

  [[nodiscard]] const Config& config() const noexcept { return config_; }
  [[nodiscard]] const DeadManFsm<C>& fsm(int arm) const noexcept { return fsm_for(arm); }
  [[nodiscard]] const RateLimiter<N>& limiter(int arm) const noexcept { return limiters_[arm]; }
  [[nodiscard]] const CollisionData& collision_data() const noexcept { return collision_data_; }
  [[nodiscard]] const BrakingGuard<N>& guard() const noexcept { return guard_; }
  template <std::size_t I>
  [[nodiscard]] const auto& penalty() const noexcept { return std::get<I>(penalties_); }

 private:
  DualArmController(const DualArmModel<N>& robot, const CollisionModel& collision_model, const Config& config,
                    const DeadManFsm<C>& fsm, const EnablingDevice& device, const PoseCommandValidator<C>& validator,
                    TimestampBuffer<OperatorSample, buffer_capacity, C> buffer, const TeleopMapping& left_mapping,
                    const TeleopMapping& right_mapping, ResolvedRate<N> left_rr, ResolvedRate<N> right_rr,
                    RateLimiter<N> left_limiter, RateLimiter<N> right_limiter, const ToolSpeedCap& cap,
                    BrakingGuard<N> guard, OutputMonitor<N> monitor, CollisionData data, Penalties... penalties)
      : robot_(&robot),
        collision_model_(&collision_model),
        config_(config),
        dofs_(robot.left.dofs()),
        fsm_{fsm, fsm},
        devices_{device, device},
        validators_{validator, validator},
        buffer_(std::move(buffer)),
        mappings_{left_mapping, right_mapping},
        rr_{std::move(left_rr), std::move(right_rr)},
        limiters_{std::move(left_limiter), std::move(right_limiter)},
        saved_{limiters_[0], limiters_[1]},
        tool_cap_(cap),
        guard_(std::move(guard)),
        monitor_(std::move(monitor)),
        collision_data_(std::move(data)),
        kin_{KinematicsData<N>(robot.left), KinematicsData<N>(robot.right)},
        probe_kin_{KinematicsData<N>(robot.left), KinematicsData<N>(robot.right)},
        penalties_(std::move(penalties)...),
        probe_(limiters_[0]) {
    zero_ = JointVector::Zero(dofs_);
    settle_ = zero_;
    probe_q_ = zero_;
    for (int arm = 0; arm < 2; ++arm) {
      q_measured_[arm] = JointVector::Zero(dofs_);
      reach_from_[arm] = reach_from_joints(robot_arm(arm));
      rr_result_[arm].qd = JointVector::Zero(dofs_);
      base_T_target_[arm].setIdentity();
      target_twist_[arm].setZero();
    }
    qd_ = DualCommand<N>::Zero(2 * dofs_);
    asked_ = qd_;
    before_ = qd_;
    travel_ = qd_;
  }

  static EnablePosition combine(EnablePosition a, EnablePosition b) noexcept {
    if (a == EnablePosition::fault || b == EnablePosition::fault) return EnablePosition::fault;
    if (a == EnablePosition::panic || b == EnablePosition::panic) return EnablePosition::panic;
    if (a == EnablePosition::released || b == EnablePosition::released) return EnablePosition::released;
    return EnablePosition::middle;
  }

  DeadManFsm<C>& fsm_for(int arm) noexcept { return fsm_[config_.dead_man == DeadManMode::shared ? 0 : arm]; }
  const DeadManFsm<C>& fsm_for(int arm) const noexcept {
    return fsm_[config_.dead_man == DeadManMode::shared ? 0 : arm];
  }
  bool standstill_of_other(int arm) const noexcept {
    if (config_.dead_man == DeadManMode::per_arm) return true;
    const int other = 1 - arm;
    return limiters_[other].velocity().isZero(0.0) && limiters_[other].acceleration().isZero(0.0);
  }
  static ArmOutput<N>& arm_output(ControllerOutput<N>& out, int arm) noexcept { return arm == 0 ? out.left : out.right; }
  const Chain<N>& robot_arm(int arm) const noexcept { return arm == 0 ? robot_->left : robot_->right; }
  const Eigen::Isometry3d& root_T_base(int arm) const noexcept {
    return arm == 0 ? robot_->root_T_left_base : robot_->root_T_right_base;
  }

  /// Largest gap [rad] between the measured joints and the commanded path
  /// (continuous joints compared modulo 2π: drivers wrap them).
  double tracking_error(int arm) const noexcept {
    const Chain<N>& chain = robot_arm(arm);
    double worst = 0.0;
    for (int i = 0; i < dofs_; ++i) {
      double d = q_measured_[arm][i] - limiters_[arm].position()[i];
      if (!chain.joint(i).limits.has_position_limits()) d = std::remainder(d, 2.0 * M_PI);
      worst = std::max(worst, std::abs(d));
    }
    return worst;
  }

  /// Starts following: from rest, the limiter and the monitor reset to the
  /// measured joints; while still braking (re-enabled before the stop
  /// ended), from the limiter's own state. The clutch is captured from the
  /// hand now and the tool's pose on the commanded path. False (stay at
  /// rest) when there is no operator sample to capture.
  bool engage(int arm, time_point now) noexcept {
    const auto sample = buffer_.lookup(now - config_.operator_delay);
    const HandInput& hand = arm == 0 ? sample.value.left : sample.value.right;
    if (!sample.found() || !hand.tracked) return false;
    const Chain<N>& chain = robot_arm(arm);
    const bool moving = !limiters_[arm].velocity().isZero(0.0) || !limiters_[arm].acceleration().isZero(0.0);
    if (!engaged_[arm] && !moving) {
      // A fresh start: from the measured joints, every filter reset.
      if (!limiters_[arm].reset(q_measured_[arm])) return false;
      monitor_.reset(arm, q_measured_[arm], zero_, zero_);
    }
    // (A re-anchor while moving keeps the limiter's state: only the clutch moves.)
    forward_kinematics(chain, kin_[arm], limiters_[arm].position());
    mappings_[arm].engage(hand.vr_world_T_hand, root_T_base(arm) * kin_[arm].base_T_tool);
    engaged_[arm] = true;
    reengage_[arm] = false;
    return true;
  }

  template <class P>
  bool run_penalty(P& penalty, const PenaltyInput<N>& input, const bool* active, FeedbackCause* cause, int* cause_joint,
                   int* cause_pair) noexcept {
    before_ = qd_;
    const PenaltyOutcome outcome = penalty.apply(input, qd_);
    if (outcome.stop) return true;
    for (int arm = 0; arm < 2; ++arm) {
      auto after = qd_.segment(arm * dofs_, dofs_);
      if (!active[arm]) {
        after.setZero();  // a penalty may not move an arm that is not ACTIVE
        continue;
      }
      const double asked = weighted_norm(arm, before_.segment(arm * dofs_, dofs_));
      const double left_now = weighted_norm(arm, after);
      if (asked > 0.0 && left_now < asked * (1.0 - 1e-9)) {
        cause[arm] = arm == 0 ? outcome.left_cause : outcome.right_cause;
        const int index = arm == 0 ? outcome.left_index : outcome.right_index;
        (outcome.index_is_pair ? cause_pair[arm] : cause_joint[arm]) = index;
      }
    }
    return false;
  }

  template <class V>
  double weighted_norm(int arm, const V& qd) const noexcept {
    return qd.cwiseQuotient(robot_arm(arm).qd_max()).norm();
  }

  /// 1 − |sent| / |asked|, joint speeds weighted by their limits, in [0, 1].
  template <class V>
  double damping_intensity(int arm, const V& sent) const noexcept {
    const double asked = weighted_norm(arm, asked_.segment(arm * dofs_, dofs_));
    if (!(asked > 1e-9)) return 0.0;
    return std::clamp(1.0 - weighted_norm(arm, sent) / asked, 0.0, 1.0);
  }

  /// The joints' travel (into travel_) if the arms ran at steady speeds
  /// qd_ (the arms in `scaled` at scale·qd_): this tick's and the stop's,
  /// with `headroom` for the acceleration on the way there.
  void steady_travel(const bool* scaled, double scale) noexcept {
    constexpr double headroom = 1.25;
    for (int arm = 0; arm < 2; ++arm) {
      const auto& limits = limiters_[arm].limits();
      const double k = scaled[arm] ? scale : 1.0;
      for (int i = 0; i < dofs_; ++i) {
        const double v = k * qd_[arm * dofs_ + i];
        travel_[arm * dofs_ + i] =
            headroom * (config_.period_s * std::abs(v) +
                        stop_travel(v, 0.0, limits.acceleration_max[i], limits.jerk_max[i], config_.period_s));
      }
    }
  }

  /// Slows the ACTIVE arms that a pair the guard would refuse at their
  /// asked speeds involves, by the largest common scale (bisection) at which
  /// every pair passes; zero if none does.
  void slow_for_guard(const bool* active, FeedbackCause* cause, int* cause_pair) noexcept {
    bool scaled[2] = {false, false};
    steady_travel(scaled, 1.0);
    const GuardVerdict full = guard_.check(collision_data_, travel_);
    if (full.safe) return;
    const auto& pair = collision_model_->pairs()[static_cast<std::size_t>(full.pair)];
    for (const int g : {pair.a, pair.b}) {
      const Carrier c = collision_model_->geometries()[static_cast<std::size_t>(g)].carrier;
      if (c == Carrier::left) scaled[0] = active[0];
      if (c == Carrier::right) scaled[1] = active[1];
    }
    // Lowering a speed only lowers the travel, so the pairs that pass at the
    // asked speeds pass at every scale: only the failed ones are checked.
    const std::span<const int> failed = guard_.failed_pairs();
    steady_travel(scaled, 0.0);
    if (!guard_.check(collision_data_, travel_, failed).safe) {
      scaled[0] = active[0];  // another pair needs the other arm slowed too
      scaled[1] = active[1];
    }
    if (!scaled[0] && !scaled[1]) return;  // the arms it involves are braking already
    double lo = 0.0, hi = 1.0;
    for (int iteration = 0; iteration < 6; ++iteration) {  // to 1/64 of the asked speed
      const double mid = 0.5 * (lo + hi);
      steady_travel(scaled, mid);
      (guard_.check(collision_data_, travel_, failed).safe ? lo : hi) = mid;
    }
    const bool environment = collision_model_->is_environment_pair(pair);
    for (int arm = 0; arm < 2; ++arm) {
      if (!scaled[arm]) continue;
      qd_.segment(arm * dofs_, dofs_) *= lo;
      cause[arm] = environment ? FeedbackCause::environment : FeedbackCause::self_collision;
      cause_pair[arm] = full.pair;
    }
  }

  /// This tick's travel dt·|q̇| plus the stop's from the state the limiter
  /// now holds, per joint of the arm.
  void fill_travel(int arm) noexcept {
    const RateLimiter<N>& l = limiters_[arm];
    const auto& limits = l.limits();
    for (int i = 0; i < dofs_; ++i)
      travel_[arm * dofs_ + i] =
          config_.period_s * std::abs(l.velocity()[i]) +
          stop_travel(l.velocity()[i], l.acceleration()[i], limits.acceleration_max[i], limits.jerk_max[i],
                      config_.period_s);
  }

  /// Where the mapping puts the tool for this hand, in the arm's base frame.
  Eigen::Isometry3d base_T_target(int arm, const HandInput& hand) const noexcept {
    return root_T_base(arm).inverse() * mappings_[arm].root_T_target(hand.vr_world_T_hand);
  }

  /// The tool twist of qd on the commanded path (J at the tick's start, as
  /// the monitor takes it) keeps the configured caps, and so would every
  /// tick of the limiter's brake from the state it leaves: the joints brake
  /// at their own rates, so the tool may speed up while they do, and a stop
  /// (the guard's, a release, the monitor's) must keep the cap too. By
  /// induction the brake from any state a following tick accepted keeps it.
  template <class V>
  bool within_tool_cap(int arm, const V& qd) noexcept {
    const auto& J = kin_[arm].base_J_tool;
    // 1 % inside: room for the rounding of the bounds below.
    constexpr double inside = 0.99;
    const double linear_cap = inside * config_.tool_speed_cap.max_linear_speed;
    const double angular_cap = inside * config_.tool_speed_cap.max_angular_speed;
    const auto within = [&](const ToolSpeedBound& b) { return b.linear <= linear_cap && b.angular <= angular_cap; };
    if (!within(tool_speeds(J, qd))) return false;
    // Cheap first: a bound on the tool's speed over the whole stop.
    const Chain<N>& chain = robot_arm(arm);
    if (within(stop_tool_speed_bound(chain, reach_from_[arm], J, limiters_[arm], config_.period_s))) return true;
    // Else brake a copy tick by tick, each tick's twist bounded from the
    // last Jacobian taken along the stop (first the one at this tick's
    // start, a period before the copy's first tick), and J taken again where
    // that bound no longer shows the cap kept: held at the start, J misses a
    // fast wrist turning the tool while the arm stops (the fuzzer found
    // stops 8 % over the cap that a held J had passed). Once the whole-stop
    // bound holds from a state the copy reached, every later tick keeps the
    // cap too (the bound takes the brake's travel as the braking guard
    // does). A stop neither at rest nor bounded after a second is not one to
    // trust.
    probe_ = limiters_[arm];
    const KinematicsData<N>* last_J = &kin_[arm];
    KinematicsData<N>& along = probe_kin_[arm];
    for (int k = 0; k < 1000; ++k) {
      if (probe_.velocity().isZero(0.0) && probe_.acceleration().isZero(0.0)) return true;
      probe_q_ = probe_.position();  // the tick's start, where the monitor would take J
      (void)probe_.brake(settle_);
      if (!within(tool_speed_bound_near(chain, reach_from_[arm], last_J->base_J_tool, last_J->q, probe_q_, settle_))) {
        compute_tool_jacobian(chain, along, probe_q_);
        last_J = &along;
        if (!within(tool_speeds(along.base_J_tool, settle_))) return false;
      }
      if (within(stop_tool_speed_bound(chain, reach_from_[arm], last_J->base_J_tool, last_J->q, probe_q_, probe_,
                                       config_.period_s)))
        return true;
    }
    return false;
  }

  void update_gripper(int arm, double trigger) noexcept {
    if (!std::isfinite(trigger)) return;
    const double t = std::clamp(trigger, 0.0, 1.0);
    if (config_.gripper.mode == GripperMode::position) {
      gripper_[arm] = t;
      return;
    }
    if (t > config_.gripper.close_above) gripper_[arm] = 1.0;
    else if (t < config_.gripper.open_below) gripper_[arm] = 0.0;
  }

  const DualArmModel<N>* robot_;
  const CollisionModel* collision_model_;
  Config config_;
  int dofs_;
  DeadManFsm<C> fsm_[2];
  std::optional<Transition<C>> shared_transition_;
  EnablingDevice devices_[2];
  PoseCommandValidator<C> validators_[2];
  TimestampBuffer<OperatorSample, buffer_capacity, C> buffer_;
  TeleopMapping mappings_[2];
  ResolvedRate<N> rr_[2];
  ResolvedRateResult<N> rr_result_[2];
  RateLimiter<N> limiters_[2];
  RateLimiter<N> saved_[2];
  ToolSpeedCap tool_cap_;
  BrakingGuard<N> guard_;
  OutputMonitor<N> monitor_;
  CollisionData collision_data_;
  KinematicsData<N> kin_[2];
  KinematicsData<N> probe_kin_[2];  ///< scratch: the tool Jacobian along the probed stop (tool cap)
  JointVector reach_from_[2];  ///< per joint, a bound [m] on its origin's distance to the tool at any q
  std::tuple<Penalties...> penalties_;
  JointVector q_measured_[2];
  JointVector zero_;  ///< at dynamic size a temporary Zero() would allocate in the tick
  JointVector settle_;  ///< scratch: a velocity of the probe's brake (tool cap)
  JointVector probe_q_;  ///< scratch: the probe's position at a tick's start (tool cap)
  RateLimiter<N> probe_;  ///< scratch: the limiter braked ahead (tool cap)
  Eigen::Isometry3d base_T_target_[2];
  Vector6d target_twist_[2];  ///< the target's velocity, base frame [m/s; rad/s] (feed-forward)
  DualCommand<N> qd_, asked_, before_, travel_;
  OperatorSample buffered_;  ///< scratch: the sample as buffered
  double gripper_[2] = {0.0, 0.0};
  double last_trigger_[2] = {0.0, 0.0};
  bool engaged_[2] = {false, false};
  bool reengage_[2] = {false, false};
  bool operator_fault_[2] = {false, false};
  bool has_robot_state_ = false;
  std::optional<time_point> last_tick_;
};

}  // namespace duet
