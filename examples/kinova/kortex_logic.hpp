// The Kinova Gen3 over Kinova's Kortex API, without the API: every decision
// the driver makes, as pure functions over plain structs that mirror the
// SDK's messages field for field. kortex_driver.hpp copies the SDK's
// messages into these structs and back and decides nothing itself; this
// header includes only std, Eigen and duet, so tests/test_kortex_logic.cpp
// checks all of it without the SDK (which is not in Debian).
//
//   feedback:  BaseCyclic::Feedback → RawFeedback → parse_feedback → JointFeedback
//              ([deg] in [0, 360) → duet's q [rad], qd [rad/s], a stamp, decoded faults)
//   command:   the controller's q̇ [rad/s] + its arrival time → frame_low_level →
//              LowLevelFrame (per-actuator command fields, frame id) → BaseCyclic::Command
//              (or frame_joint_speeds → Base::JointSpeeds, the ~40 Hz fallback)
//   watchdog:  command_fresh: a command older than the timeout is replaced by zero
//   pacing:    pace / fallback_step: when the next frame or JointSpeeds goes out
//
// Nothing is clamped: a command beyond the Gen3's actuator speed or not
// finite is refused as a whole (the frame becomes zero velocity) and the
// result names the joint. The 1 kHz functions are noexcept and allocate
// nothing; only `describe` (for logs) builds strings.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <limits>
#include <numbers>
#include <span>
#include <string>
#include <string_view>

#include <Eigen/Core>

#include <duet/core/input_error.hpp>
#include <duet/time/clock.hpp>

namespace duet::kortex {

/// The driver's clock: every stamp (command arrival, reply received) and
/// every "now" is steady_clock, the controller's clock.
using Clock = std::chrono::steady_clock;
inline constexpr int gen3_dofs = 7;
using JointVector = Eigen::Matrix<double, gen3_dofs, 1>;

// ---------------------------------------------------------------------------
// Units. Kortex speaks degrees ([deg], [deg/s]); duet radians. The same
// factor converts positions and velocities.

inline constexpr double rad_per_deg = std::numbers::pi / 180.0;

/// [deg] → [rad], or [deg/s] → [rad/s].
[[nodiscard]] constexpr double rad_from_deg(double deg) noexcept { return deg * rad_per_deg; }
/// [rad] → [deg], or [rad/s] → [deg/s]. A division by the same constant, so
/// that deg → rad → deg returns within an ulp or two.
[[nodiscard]] constexpr double deg_from_rad(double rad) noexcept { return rad / rad_per_deg; }

/// An angle [deg] as its member of (−180, 180]. Exact (fmod and the one
/// ±360 are exact in floating point); NaN and ±inf give NaN.
[[nodiscard]] inline double wrap_deg(double deg) noexcept {
  double r = std::fmod(deg, 360.0);  // in (−360, 360)
  if (r > 180.0) r -= 360.0;
  else if (r <= -180.0) r += 360.0;
  return r;
}

/// An angle [deg] in [0, 360) (Kortex's own range for actuator positions).
[[nodiscard]] inline double wrap_deg_360(double deg) noexcept {
  double r = std::fmod(deg, 360.0);
  if (r < 0.0) r += 360.0;  // a tiny negative r rounds to 360 here
  if (r >= 360.0) r -= 360.0;
  return r;
}

/// The position field of an actuator command [deg]: `deg` in [0, 360) as
/// the float the message holds (a value that rounds to 360.0f is 0).
[[nodiscard]] inline float actuator_position_field(double deg) noexcept {
  float f = static_cast<float>(wrap_deg_360(deg));
  if (f >= 360.0f) f = 0.0f;
  return f;
}

/// `measured` [deg] plus the whole turns that bring it nearest `reference`
/// [deg]: the result r ≡ measured (mod 360) with r − reference in
/// (−180, 180] (a tie goes to reference + 180). Without a finite reference,
/// the wrapped angle.
[[nodiscard]] inline double unwrap_deg(double measured, double reference) noexcept {
  if (!std::isfinite(reference)) return wrap_deg(measured);
  double r = measured + 360.0 * std::round((reference - measured) / 360.0);
  if (r - reference > 180.0) r -= 360.0;
  else if (r - reference <= -180.0) r += 360.0;
  return r;
}

// ---------------------------------------------------------------------------
// Joints and actuators.

/// Which Kortex actuator drives each duet joint, and in which sense:
/// q_j = sign_j · θ_actuator(j). The default is the identity with +1 signs:
/// duet's gen3.urdf follows Kinova's own Gen3 URDF (tests/reference/
/// kinova_gen3_7dof.urdf, compared by test_reference_gen3), whose joint_k is
/// the arm's k-th actuator (feedback index k − 1), turning the same way with
/// the same zero. A different map is for a differently built model.
class JointMap {
 public:
  constexpr JointMap() noexcept = default;

  /// `actuator[j]`: the actuator index (0-based, Kortex's feedback order) of
  /// duet joint j, a permutation of 0…6; `sign[j]`: +1 or −1. The error
  /// names the first bad entry: `joint_map.actuator[j]` (outside 0…6, or an
  /// actuator already taken by an earlier joint), `joint_map.sign[j]`.
  static std::expected<JointMap, InputError> create(const std::array<int, gen3_dofs>& actuator,
                                                    const std::array<int, gen3_dofs>& sign) noexcept {
    JointMap map;
    std::array<bool, gen3_dofs> taken{};
    for (int j = 0; j < gen3_dofs; ++j) {
      const int a = actuator[static_cast<std::size_t>(j)];
      if (a < 0 || a >= gen3_dofs || taken[static_cast<std::size_t>(a)])
        return std::unexpected(InputError{InputErrorCode::out_of_range, "actuator", j, "joint_map"});
      taken[static_cast<std::size_t>(a)] = true;
      map.actuator_[static_cast<std::size_t>(j)] = a;
    }
    for (int j = 0; j < gen3_dofs; ++j) {
      const int s = sign[static_cast<std::size_t>(j)];
      if (s != 1 && s != -1) return std::unexpected(InputError{InputErrorCode::out_of_range, "sign", j, "joint_map"});
      map.sign_[static_cast<std::size_t>(j)] = s;
    }
    return map;
  }

  /// The actuator index of duet joint `joint` (both 0…6).
  [[nodiscard]] constexpr int actuator(int joint) const noexcept { return actuator_[static_cast<std::size_t>(joint)]; }
  /// +1 or −1.
  [[nodiscard]] constexpr double sign(int joint) const noexcept { return sign_[static_cast<std::size_t>(joint)]; }

 private:
  std::array<int, gen3_dofs> actuator_{0, 1, 2, 3, 4, 5, 6};
  std::array<int, gen3_dofs> sign_{1, 1, 1, 1, 1, 1, 1};
};

/// A continuous joint may take any angle (unwrapped from sample to sample);
/// a bounded one is reported in (−180°, 180°] so that its limits apply.
enum class JointKind : std::uint8_t { continuous, bounded };

/// The Gen3 7-DoF by duet joint: joints 0, 2, 4, 6 continuous, 1, 3, 5
/// bounded (gen3.urdf: joint_2 ±2.24, joint_4 ±2.57, joint_6 ±2.09 rad).
inline constexpr std::array<JointKind, gen3_dofs> gen3_joint_kinds{
    JointKind::continuous, JointKind::bounded, JointKind::continuous, JointKind::bounded,
    JointKind::continuous, JointKind::bounded, JointKind::continuous};

/// The actuators' speed limits [rad/s] by actuator index, as gen3.urdf (and
/// Kinova's URDF) give them: 80°/s for the four large actuators, 70°/s for
/// the three small ones.
inline constexpr std::array<double, gen3_dofs> gen3_speed_max{1.3963, 1.3963, 1.3963, 1.3963, 1.2218, 1.2218, 1.2218};

/// How the low-level actuators are driven (ActuatorConfig::ControlMode).
enum class ActuatorMode : std::uint8_t {
  /// VELOCITY: the velocity field [deg/s] drives each actuator; the position
  /// field is the measured position, so the actuator's position loop (its
  /// following-error check) does not jump. Kinova reports that this loop
  /// sags under gravity at zero velocity (Kinova-kortex2_Gen3_G3L issues
  /// #42, #93): a zero-velocity stop need not hold the arm still.
  velocity,
  /// POSITION: the position field is the command, advanced by q̇·dt from the
  /// measured start each frame (Kinova's own low-level "velocity" example
  /// and its advice in those issues); the velocity field is left 0 as
  /// there. A zero-velocity stop holds the last commanded position.
  position,
};

struct KortexConfig {
  JointMap joint_map{};
  std::array<JointKind, gen3_dofs> kinds = gen3_joint_kinds;  ///< by duet joint
  /// The largest |q̇| accepted [rad/s] by duet joint, at most the limit of
  /// the actuator it drives (gen3_speed_max); beyond it a frame is refused.
  std::array<double, gen3_dofs> speed_max = gen3_speed_max;
  /// Position by default: a stop must hold the arm, and Kinova's velocity
  /// loop sags at zero velocity (see ActuatorMode).
  ActuatorMode mode = ActuatorMode::position;
  std::chrono::nanoseconds period{std::chrono::milliseconds(1)};  ///< the low-level cycle (1 kHz)
  /// A controller command older than this is late and replaced by zero
  /// velocity; feedback older than this zeroes the low-level frame too.
  /// Default: three 1 kHz periods.
  std::chrono::nanoseconds command_timeout{std::chrono::milliseconds(3)};
  /// The high-level fallback's SendJointSpeedsCommand period (~40 Hz).
  std::chrono::nanoseconds fallback_period{std::chrono::milliseconds(25)};
};

/// A validated KortexConfig (the Model of the Model/Data split: immutable
/// once created; KortexData holds what changes from frame to frame).
class KortexModel {
 public:
  /// Errors (part "kortex"): `speed_max[j]` not finite, not positive or
  /// above its actuator's limit; `period` not a positive bounded duration;
  /// `command_timeout` not one, or shorter than a period (every frame would
  /// be late); `fallback_period` not one.
  static std::expected<KortexModel, InputError> create(const KortexConfig& config) noexcept {
    for (int j = 0; j < gen3_dofs; ++j) {
      const double v = config.speed_max[static_cast<std::size_t>(j)];
      if (!std::isfinite(v)) return std::unexpected(InputError{InputErrorCode::not_finite, "speed_max", j, "kortex"});
      const double limit = gen3_speed_max[static_cast<std::size_t>(config.joint_map.actuator(j))];
      if (!(v > 0.0) || v > limit)
        return std::unexpected(InputError{InputErrorCode::out_of_range, "speed_max", j, "kortex"});
    }
    if (!bounded_limit(config.period)) return std::unexpected(InputError{InputErrorCode::out_of_range, "period", -1, "kortex"});
    if (!bounded_limit(config.command_timeout) || config.command_timeout < config.period)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "command_timeout", -1, "kortex"});
    if (!bounded_limit(config.fallback_period))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "fallback_period", -1, "kortex"});
    return KortexModel(config);
  }

  [[nodiscard]] const KortexConfig& config() const noexcept { return config_; }

 private:
  explicit KortexModel(const KortexConfig& config) : config_(config) {}
  KortexConfig config_;
};

// ---------------------------------------------------------------------------
// Faults. THE ONE PLACE the fault bits' meanings live. Transcribed from
// Kinova's published API documentation (Kinova-kortex2_Gen3_G3L,
// api_cpp/doc/markdown/enums/ActuatorConfig/SafetyIdentifierBankA.md and
// enums/Base/SafetyIdentifier.md) and ros_kortex's generated messages (which
// add actuator bits 27 and 28). To be checked against the installed SDK:
// kortex_driver.hpp compares every entry with the SDK's own enum names
// (ActuatorConfig::SafetyIdentifierBankA_Name, Base::SafetyIdentifier_Name)
// when it connects and refuses to run on a mismatch. Bank B has no
// published enum: its bits are reported by number.

struct FaultBit {
  std::uint32_t mask;     ///< one bit
  std::string_view name;  ///< the SDK's enumerator name
};

/// An actuator's fault bank A (ActuatorFeedback::fault_bank_a).
inline constexpr std::array<FaultBit, 29> actuator_fault_bits{{
    {1u << 0, "FOLLOWING_ERROR"},
    {1u << 1, "MAXIMUM_VELOCITY"},
    {1u << 2, "JOINT_LIMIT_HIGH"},
    {1u << 3, "JOINT_LIMIT_LOW"},
    {1u << 4, "STRAIN_GAUGE_MISMATCH"},
    {1u << 5, "MAXIMUM_TORQUE"},
    {1u << 6, "UNRELIABLE_ABSOLUTE_POSITION"},
    {1u << 7, "MAGNETIC_POSITION"},
    {1u << 8, "HALL_POSITION"},
    {1u << 9, "HALL_SEQUENCE"},
    {1u << 10, "INPUT_ENCODER_HALL_MISMATCH"},
    {1u << 11, "INPUT_ENCODER_INDEX_MISMATCH"},
    {1u << 12, "INPUT_ENCODER_MAGNETIC_MISMATCH"},
    {1u << 13, "MAXIMUM_MOTOR_CURRENT"},
    {1u << 14, "MOTOR_CURRENT_MISMATCH"},
    {1u << 15, "MAXIMUM_VOLTAGE"},
    {1u << 16, "MINIMUM_VOLTAGE"},
    {1u << 17, "MAXIMUM_MOTOR_TEMPERATURE"},
    {1u << 18, "MAXIMUM_CORE_TEMPERATURE"},
    {1u << 19, "NON_VOLATILE_MEMORY_CORRUPTED"},
    {1u << 20, "MOTOR_DRIVER_FAULT"},
    {1u << 21, "EMERGENCY_LINE_ASSERTED"},
    {1u << 22, "COMMUNICATION_TICK_LOST"},
    {1u << 23, "WATCHDOG_TRIGGERED"},
    {1u << 24, "UNRELIABLE_CAPACITIVE_SENSOR"},
    {1u << 25, "UNEXPECTED_GEAR_RATIO"},
    {1u << 26, "HALL_MAGNETIC_MISMATCH"},
    {1u << 27, "BRAKE_DRIVE_FAULT"},                  // ros_kortex only, newer SDKs
    {1u << 28, "BRAKE_RELEASE_MOTION_OUT_OF_RANGE"},  // ros_kortex only, newer SDKs
}};

/// The base's fault bank A (BaseFeedback::fault_bank_a, Base::SafetyIdentifier).
inline constexpr std::array<FaultBit, 31> base_fault_bits{{
    {1u << 0, "FIRMWARE_UPDATE_FAILURE"},
    {1u << 1, "EXTERNAL_COMMUNICATION_ERROR"},
    {1u << 2, "MAXIMUM_AMBIENT_TEMPERATURE"},
    {1u << 3, "MAXIMUM_CORE_TEMPERATURE"},
    {1u << 4, "JOINT_FAULT"},
    {1u << 5, "CYCLIC_DATA_JITTER"},
    {1u << 6, "REACHED_MAXIMUM_EVENT_LOGS"},
    {1u << 7, "NO_KINEMATICS_SUPPORT"},
    {1u << 8, "BRAKE_REMOVAL_FAILURE"},
    {1u << 9, "NETWORK_ERROR"},
    {1u << 10, "UNABLE_TO_REACH_POSE"},
    {1u << 11, "JOINT_DETECTION_ERROR"},
    {1u << 12, "NETWORK_INITIALIZATION_ERROR"},
    {1u << 13, "MAXIMUM_CURRENT"},
    {1u << 14, "MAXIMUM_VOLTAGE"},
    {1u << 15, "MINIMUM_VOLTAGE"},
    {1u << 16, "MAXIMUM_END_EFFECTOR_TRANSLATION_VELOCITY"},
    {1u << 17, "MAXIMUM_END_EFFECTOR_ORIENTATION_VELOCITY"},
    {1u << 18, "MAXIMUM_END_EFFECTOR_TRANSLATION_ACCELERATION"},
    {1u << 19, "MAXIMUM_END_EFFECTOR_ORIENTATION_ACCELERATION"},
    {1u << 20, "MAXIMUM_END_EFFECTOR_TRANSLATION_FORCE"},
    {1u << 21, "MAXIMUM_END_EFFECTOR_ORIENTATION_FORCE"},
    {1u << 22, "MAXIMUM_END_EFFECTOR_PAYLOAD"},
    {1u << 23, "EMERGENCY_STOP_ACTIVATED"},
    {1u << 24, "EMERGENCY_LINE_ACTIVATED"},
    {1u << 25, "INRUSH_CURRENT_LIMITER_FAULT"},
    {1u << 26, "NVRAM_CORRUPTED"},
    {1u << 27, "INCOMPATIBLE_FIRMWARE_VERSION"},
    {1u << 28, "POWERON_SELF_TEST_FAILURE"},
    {1u << 29, "DISCRETE_INPUT_STUCK_ACTIVE"},
    {1u << 30, "ARM_INTO_ILLEGAL_POSITION"},
}};

/// The name of a single-bit `mask` in `table`; empty when the table does not
/// know it (or `mask` is not a single bit).
[[nodiscard]] constexpr std::string_view fault_name(std::span<const FaultBit> table, std::uint32_t mask) noexcept {
  for (const FaultBit& bit : table)
    if (bit.mask == mask) return bit.name;
  return {};
}

/// Calls `f(mask, name)` for each bit set in `bits`, lowest first; a bit the
/// table does not know comes with an empty name (reported, never dropped).
template <class F>
constexpr void for_each_fault(std::span<const FaultBit> table, std::uint32_t bits, F&& f) {
  while (bits != 0) {
    const std::uint32_t mask = bits & (~bits + 1u);  // the lowest set bit
    f(mask, fault_name(table, mask));
    bits &= ~mask;
  }
}

/// The base's state (BaseFeedback::active_state, Common::ArmState); any
/// other value a newer firmware sends is kept as its number.
enum class KortexArmState : std::uint32_t {
  unspecified = 0,
  base_initialization = 1,
  idle = 2,
  initialization = 3,
  in_fault = 4,
  maintenance = 5,
  servoing_low_level = 6,
  servoing_ready = 7,
  servoing_playing_sequence = 8,
  servoing_manually_controlled = 9,
  brake_releasing = 10,  ///< ros_kortex's newer messages only
  reserved = 255,
};

[[nodiscard]] constexpr std::string_view to_string(KortexArmState s) noexcept {
  switch (s) {
    case KortexArmState::unspecified: return "ARMSTATE_UNSPECIFIED";
    case KortexArmState::base_initialization: return "ARMSTATE_BASE_INITIALIZATION";
    case KortexArmState::idle: return "ARMSTATE_IDLE";
    case KortexArmState::initialization: return "ARMSTATE_INITIALIZATION";
    case KortexArmState::in_fault: return "ARMSTATE_IN_FAULT";
    case KortexArmState::maintenance: return "ARMSTATE_MAINTENANCE";
    case KortexArmState::servoing_low_level: return "ARMSTATE_SERVOING_LOW_LEVEL";
    case KortexArmState::servoing_ready: return "ARMSTATE_SERVOING_READY";
    case KortexArmState::servoing_playing_sequence: return "ARMSTATE_SERVOING_PLAYING_SEQUENCE";
    case KortexArmState::servoing_manually_controlled: return "ARMSTATE_SERVOING_MANUALLY_CONTROLLED";
    case KortexArmState::brake_releasing: return "ARMSTATE_BRAKE_RELEASING";
    case KortexArmState::reserved: return "ARMSTATE_RESERVED";
  }
  return "unknown";
}

/// The base executes BaseCyclic commands only in low-level servoing…
[[nodiscard]] constexpr bool accepts_low_level(KortexArmState s) noexcept { return s == KortexArmState::servoing_low_level; }
/// …and SendJointSpeedsCommand only when ready in single-level servoing.
[[nodiscard]] constexpr bool accepts_high_level(KortexArmState s) noexcept { return s == KortexArmState::servoing_ready; }

/// The faults of one feedback, actuator banks by duet joint.
struct FaultReport {
  KortexArmState arm_state = KortexArmState::unspecified;
  std::uint32_t base_bank_a = 0, base_bank_b = 0;
  std::array<std::uint32_t, gen3_dofs> joint_bank_a{}, joint_bank_b{};

  /// The arm is in fault, or any bank has a bit set.
  [[nodiscard]] constexpr bool in_fault() const noexcept {
    if (arm_state == KortexArmState::in_fault || base_bank_a != 0 || base_bank_b != 0) return true;
    return first_faulted_joint() >= 0;
  }
  /// The lowest duet joint with a fault bit, or −1.
  [[nodiscard]] constexpr int first_faulted_joint() const noexcept {
    for (int j = 0; j < gen3_dofs; ++j)
      if (joint_bank_a[static_cast<std::size_t>(j)] != 0 || joint_bank_b[static_cast<std::size_t>(j)] != 0) return j;
    return -1;
  }
};

namespace detail {
inline void append_hex(std::string& out, std::uint32_t v) {
  static constexpr char digits[] = "0123456789abcdef";
  out += "0x";
  bool started = false;
  for (int shift = 28; shift >= 0; shift -= 4) {
    const auto d = (v >> shift) & 0xFu;
    if (d != 0 || started || shift == 0) {
      out += digits[d];
      started = true;
    }
  }
}
inline void append_bank(std::string& out, std::span<const FaultBit> table, std::uint32_t bits) {
  bool first = true;
  for_each_fault(table, bits, [&](std::uint32_t mask, std::string_view name) {
    if (!first) out += ' ';
    first = false;
    if (name.empty()) append_hex(out, mask);
    else out += name;
  });
}
inline void append_joint(std::string& out, int j) {
  out += "qd[";
  out += std::to_string(j);
  out += "] (joint_";
  out += std::to_string(j + 1);
  out += ')';
}
}  // namespace detail

/// "ARMSTATE_IN_FAULT; base: JOINT_FAULT; qd[4] (joint_5): FOLLOWING_ERROR
/// MAXIMUM_TORQUE; qd[6] (joint_7): bank B 0x8" (allocates: for logs).
[[nodiscard]] inline std::string describe(const FaultReport& report) {
  std::string out{to_string(report.arm_state)};
  if (out == "unknown") {
    out = "arm state ";
    out += std::to_string(static_cast<std::uint32_t>(report.arm_state));
  }
  if (report.base_bank_a != 0) {
    out += "; base: ";
    detail::append_bank(out, base_fault_bits, report.base_bank_a);
  }
  if (report.base_bank_b != 0) {
    out += "; base: bank B ";
    detail::append_hex(out, report.base_bank_b);
  }
  for (int j = 0; j < gen3_dofs; ++j) {
    const auto a = report.joint_bank_a[static_cast<std::size_t>(j)], b = report.joint_bank_b[static_cast<std::size_t>(j)];
    if (a == 0 && b == 0) continue;
    out += "; ";
    detail::append_joint(out, j);
    out += ':';
    if (a != 0) {
      out += ' ';
      detail::append_bank(out, actuator_fault_bits, a);
    }
    if (b != 0) {
      out += " bank B ";
      detail::append_hex(out, b);
    }
  }
  return out;
}

// ---------------------------------------------------------------------------
// Feedback.

/// One actuator's part of a BaseCyclic::Feedback, as the SDK gives it.
struct RawActuatorFeedback {
  float position_deg = 0.0f;    ///< actuators(i).position() [deg], in [0, 360)
  float velocity_deg_s = 0.0f;  ///< actuators(i).velocity() [deg/s]
  float torque_nm = 0.0f;       ///< actuators(i).torque() [N·m]
  std::uint32_t fault_bank_a = 0, fault_bank_b = 0;
};

/// A BaseCyclic::Feedback, as the SDK gives it, by actuator index.
struct RawFeedback {
  int actuator_count = 0;  ///< actuators_size()
  std::array<RawActuatorFeedback, gen3_dofs> actuators{};
  std::uint32_t arm_state = 0;  ///< base().active_state()
  std::uint32_t base_fault_bank_a = 0, base_fault_bank_b = 0;
  /// interconnect().gripper_feedback().motor(0).position() [%], NaN without a gripper.
  float gripper_position_percent = std::numeric_limits<float>::quiet_NaN();
  Clock::time_point received{};  ///< when the reply arrived (steady clock)
};

/// One measurement in duet's terms.
struct JointFeedback {
  Clock::time_point stamp{};  ///< when the reply arrived, on the controller's clock
  JointVector q = JointVector::Zero();    ///< [rad]: bounded joints in (−π, π], continuous ones unwrapped
  JointVector qd = JointVector::Zero();   ///< [rad/s]
  JointVector tau = JointVector::Zero();  ///< [N·m], as reported, times the joint's sign
  /// The measured positions as reported [deg], by actuator index: the low-level
  /// velocity-mode command's position field.
  std::array<float, gen3_dofs> actuator_position_deg{};
  FaultReport faults{};
  double gripper = std::numeric_limits<double>::quiet_NaN();  ///< measured closing 0 open … 1 closed; NaN without one
  bool valid = false;
};

/// Parses one reply. Bounded joints are wrapped to (−180°, 180°]; a
/// continuous joint takes the whole turn nearest `previous.q` (when
/// `previous.valid`; else it is wrapped too). `out` may be `previous`.
/// Errors (part "feedback"): `actuators` of the wrong size, a non-finite
/// `position`/`velocity`/`torque` (index: the actuator); `out.valid` is
/// then false.
[[nodiscard]] inline std::expected<void, InputError> parse_feedback(const KortexModel& model, const RawFeedback& raw,
                                                                    const JointFeedback& previous,
                                                                    JointFeedback& out) noexcept {
  const bool have_previous = previous.valid;  // before `out` (maybe `previous`) is touched
  out.valid = false;
  if (raw.actuator_count != gen3_dofs)
    return std::unexpected(InputError{InputErrorCode::wrong_size, "actuators", -1, "feedback"});
  for (int a = 0; a < gen3_dofs; ++a) {
    const RawActuatorFeedback& act = raw.actuators[static_cast<std::size_t>(a)];
    if (!std::isfinite(act.position_deg)) return std::unexpected(InputError{InputErrorCode::not_finite, "position", a, "feedback"});
    if (!std::isfinite(act.velocity_deg_s)) return std::unexpected(InputError{InputErrorCode::not_finite, "velocity", a, "feedback"});
    if (!std::isfinite(act.torque_nm)) return std::unexpected(InputError{InputErrorCode::not_finite, "torque", a, "feedback"});
  }
  const KortexConfig& config = model.config();
  for (int j = 0; j < gen3_dofs; ++j) {
    const auto a = static_cast<std::size_t>(config.joint_map.actuator(j));
    const double s = config.joint_map.sign(j);
    const RawActuatorFeedback& act = raw.actuators[a];
    const double deg = s * static_cast<double>(act.position_deg);
    const bool unwrap = config.kinds[static_cast<std::size_t>(j)] == JointKind::continuous && have_previous;
    const double q_deg = unwrap ? unwrap_deg(deg, deg_from_rad(previous.q[j])) : wrap_deg(deg);
    out.q[j] = rad_from_deg(q_deg);
    out.qd[j] = rad_from_deg(s * static_cast<double>(act.velocity_deg_s));
    out.tau[j] = s * static_cast<double>(act.torque_nm);
    out.faults.joint_bank_a[static_cast<std::size_t>(j)] = act.fault_bank_a;
    out.faults.joint_bank_b[static_cast<std::size_t>(j)] = act.fault_bank_b;
  }
  for (std::size_t a = 0; a < gen3_dofs; ++a) out.actuator_position_deg[a] = raw.actuators[a].position_deg;
  out.faults.arm_state = static_cast<KortexArmState>(raw.arm_state);
  out.faults.base_bank_a = raw.base_fault_bank_a;
  out.faults.base_bank_b = raw.base_fault_bank_b;
  out.gripper = static_cast<double>(raw.gripper_position_percent) / 100.0;  // NaN stays NaN
  out.stamp = raw.received;
  out.valid = true;
  return {};
}

// ---------------------------------------------------------------------------
// Commands.

/// The controller's newest command and when it reached the driver.
struct StampedCommand {
  JointVector qd = JointVector::Zero();                 ///< [rad/s] by duet joint
  Clock::time_point arrived = Clock::time_point::min();  ///< min: none yet (late from the start)
};

/// One actuator's part of a BaseCyclic::Command.
struct ActuatorCommandFields {
  std::uint32_t command_id = 0;  ///< = the frame id, as Kinova's examples set it
  float position_deg = 0.0f;     ///< [deg] in [0, 360)
  float velocity_deg_s = 0.0f;   ///< [deg/s]
};

/// A BaseCyclic::Command, by actuator index.
struct LowLevelFrame {
  std::uint32_t frame_id = 0;  ///< 0…65535
  std::array<ActuatorCommandFields, gen3_dofs> actuators{};
};

/// A Base::JointSpeeds for SendJointSpeedsCommand: `speed_deg_s[i]` is the
/// value [deg/s] of joint_identifier i (the actuator index, as in Kinova's
/// example); duration is left 0 (documented "not implemented yet").
struct JointSpeedsFrame {
  std::array<float, gen3_dofs> speed_deg_s{};
  [[nodiscard]] bool moving() const noexcept {
    return std::any_of(speed_deg_s.begin(), speed_deg_s.end(), [](float v) { return v != 0.0f; });
  }
};

/// Why a frame carries zero velocity instead of the controller's command.
enum class Refusal : std::uint8_t {
  none,            ///< the frame carries the command
  no_feedback,     ///< no measurement yet: no position field to send, no frame
  late_command,    ///< the command is older than the timeout (or never came)
  stale_feedback,  ///< the measurement is older than the timeout (low level)
  not_finite,      ///< a NaN or infinite joint velocity (`joint`)
  over_speed,      ///< |q̇| beyond the joint's speed_max (`joint`)
};

[[nodiscard]] constexpr std::string_view to_string(Refusal r) noexcept {
  switch (r) {
    case Refusal::none: return "none";
    case Refusal::no_feedback: return "no feedback yet";
    case Refusal::late_command: return "late command";
    case Refusal::stale_feedback: return "stale feedback";
    case Refusal::not_finite: return "not finite";
    case Refusal::over_speed: return "over speed";
  }
  return "unknown";
}

struct FrameResult {
  Refusal refusal = Refusal::none;
  int joint = -1;  ///< the duet joint to blame (not_finite, over_speed), else −1
  /// False only without any feedback: the frame must not be sent.
  [[nodiscard]] constexpr bool sendable() const noexcept { return refusal != Refusal::no_feedback; }
};

/// "qd[5] (joint_6): over speed", "late command" (allocates: for logs).
[[nodiscard]] inline std::string describe(const FrameResult& result) {
  std::string out;
  if (result.joint >= 0) {
    detail::append_joint(out, result.joint);
    out += ": ";
  }
  out += to_string(result.refusal);
  return out;
}

/// What changes from frame to frame (the Data of the Model/Data split).
/// Reset it (`= {}`) whenever low-level servoing starts again.
struct KortexData {
  std::uint32_t frame_id = 0;  ///< the last frame's id
  /// Position mode: the commanded position per actuator [deg, in [0, 360)],
  /// seeded from the measurement on the first frame.
  std::array<double, gen3_dofs> hold_deg{};
  bool hold_valid = false;
  Clock::time_point last_frame{};  ///< position mode: when the last frame was built
};

/// Kortex's frame_id: +1, and 65535 is followed by 0 (16 bits).
[[nodiscard]] constexpr std::uint32_t next_frame_id(std::uint32_t id) noexcept { return (id + 1u) & 0xFFFFu; }

/// The watchdog: the command that arrived at `arrived` may still be sent at
/// `now` — `now − arrived` ≤ `timeout` exactly. A command from the future
/// (the caller must read `now` after the command) or one never received
/// (`time_point::min()`) is late; no overflow at the ends of the range.
[[nodiscard]] constexpr bool command_fresh(Clock::time_point arrived, Clock::time_point now,
                                           std::chrono::nanoseconds timeout) noexcept {
  return within(arrived, now, timeout);
}

namespace detail {
/// The checks both framings share, in order: late, then each joint from 0
/// (not finite, then over speed); the first failing one is reported.
[[nodiscard]] inline FrameResult check_command(const KortexConfig& config, const StampedCommand& command,
                                               Clock::time_point now) noexcept {
  if (!command_fresh(command.arrived, now, config.command_timeout)) return {Refusal::late_command, -1};
  for (int j = 0; j < gen3_dofs; ++j) {
    const double v = command.qd[j];
    if (!std::isfinite(v)) return {Refusal::not_finite, j};
    if (std::abs(v) > config.speed_max[static_cast<std::size_t>(j)]) return {Refusal::over_speed, j};
  }
  return {};
}
}  // namespace detail

/// The low-level frame for `now` from the controller's command and the last
/// measurement. Refused (zero velocity, the result says why): a late
/// command, feedback older than the timeout, a non-finite or over-speed
/// joint. Without valid feedback nothing is built (`!sendable()`, no frame
/// id spent). Every sent frame takes the next frame id, also for its
/// actuators' command_id.
///
/// Velocity mode: velocity = sign·q̇ [deg/s] to the joint's actuator,
/// position = its measured position. Position mode: the commanded position
/// advances by that velocity times the time since the last frame, at most
/// two periods (after a stall the arm lags, it never jumps); the first
/// frame starts from the measurement; a refused frame holds the position.
[[nodiscard]] inline FrameResult frame_low_level(const KortexModel& model, const StampedCommand& command,
                                                 const JointFeedback& feedback, Clock::time_point now,
                                                 KortexData& data, LowLevelFrame& out) noexcept {
  const KortexConfig& config = model.config();
  if (!feedback.valid) return {Refusal::no_feedback, -1};
  FrameResult result = detail::check_command(config, command, now);
  if (result.refusal != Refusal::late_command && !within(feedback.stamp, now, config.command_timeout))
    result = {Refusal::stale_feedback, -1};
  const bool move = result.refusal == Refusal::none;

  data.frame_id = next_frame_id(data.frame_id);
  out.frame_id = data.frame_id;
  double dt_s = 0.0;
  if (config.mode == ActuatorMode::position) {
    if (!data.hold_valid) {
      for (std::size_t a = 0; a < gen3_dofs; ++a) data.hold_deg[a] = wrap_deg_360(feedback.actuator_position_deg[a]);
      data.hold_valid = true;
      data.last_frame = now;
    }
    const auto elapsed = std::clamp<std::chrono::nanoseconds>(saturating_difference(now, data.last_frame),
                                                              std::chrono::nanoseconds(0), 2 * config.period);
    dt_s = std::chrono::duration<double>(elapsed).count();
    data.last_frame = std::max(data.last_frame, now);
  }
  for (int j = 0; j < gen3_dofs; ++j) {
    const auto a = static_cast<std::size_t>(config.joint_map.actuator(j));
    const double v_deg_s = move ? deg_from_rad(config.joint_map.sign(j) * command.qd[j]) : 0.0;
    ActuatorCommandFields& fields = out.actuators[a];
    fields.command_id = data.frame_id;
    if (config.mode == ActuatorMode::velocity) {
      fields.velocity_deg_s = static_cast<float>(v_deg_s);
      fields.position_deg = feedback.actuator_position_deg[a];
    } else {
      data.hold_deg[a] = wrap_deg_360(data.hold_deg[a] + v_deg_s * dt_s);
      fields.velocity_deg_s = 0.0f;
      fields.position_deg = actuator_position_field(data.hold_deg[a]);
    }
  }
  return result;
}

/// The high-level fallback's JointSpeeds for `now`: sign·q̇ [deg/s] by
/// actuator index, or all zero when refused (late, not finite, over speed).
[[nodiscard]] inline FrameResult frame_joint_speeds(const KortexModel& model, const StampedCommand& command,
                                                    Clock::time_point now, JointSpeedsFrame& out) noexcept {
  const KortexConfig& config = model.config();
  const FrameResult result = detail::check_command(config, command, now);
  const bool move = result.refusal == Refusal::none;
  for (int j = 0; j < gen3_dofs; ++j) {
    const auto a = static_cast<std::size_t>(config.joint_map.actuator(j));
    out.speed_deg_s[a] = move ? static_cast<float>(deg_from_rad(config.joint_map.sign(j) * command.qd[j])) : 0.0f;
  }
  return result;
}

// ---------------------------------------------------------------------------
// Pacing.

struct PaceStep {
  bool send = false;
  Clock::time_point next_due{};
};

/// A fixed-rate schedule that never bursts: send when `now` has reached
/// `next_due`; the next one is due a period after the slot just taken, or a
/// period after `now` when the caller fell a whole period behind (missed
/// slots are dropped, not caught up). `next_due = time_point::min()` sends
/// at once. The driver's 1 kHz loop and the ~40 Hz fallback both use it.
[[nodiscard]] constexpr PaceStep pace(Clock::time_point next_due, Clock::time_point now,
                                      std::chrono::nanoseconds period) noexcept {
  if (now < next_due) return {false, next_due};
  Clock::time_point next = next_due + period;
  if (next <= now) next = now + period;
  return {true, next};
}

/// The high-level fallback's step: its ~40 Hz slots (`pace`), and at once
/// when the controller's command has gone late while the arm was last sent
/// a moving JointSpeeds (the base keeps executing the last one, so the stop
/// must not wait up to a period for the next slot).
[[nodiscard]] constexpr PaceStep fallback_step(Clock::time_point next_due, Clock::time_point now,
                                               std::chrono::nanoseconds period, bool fresh,
                                               bool last_sent_moving) noexcept {
  if (!fresh && last_sent_moving) return {true, now + period};
  return pace(next_due, now, period);
}

// ---------------------------------------------------------------------------
// Gripper.

/// duet's gripper closing (0 open … 1 closed) as Kortex's percent: the
/// low-level MotorCommand position [%]; the high-level Finger value is the
/// closing itself. Error (part "gripper"): `closing` not finite or outside [0, 1].
[[nodiscard]] inline std::expected<float, InputError> gripper_percent(double closing) noexcept {
  if (!std::isfinite(closing)) return std::unexpected(InputError{InputErrorCode::not_finite, "closing", -1, "gripper"});
  if (closing < 0.0 || closing > 1.0) return std::unexpected(InputError{InputErrorCode::out_of_range, "closing", -1, "gripper"});
  return static_cast<float>(100.0 * closing);
}

}  // namespace duet::kortex
