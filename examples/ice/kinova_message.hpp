// The reference system's KinovaArm messages (RoboCompKinovaArm,
// examples/ice/slice/KinovaArm.ice) to and from duet's units. Pure functions
// on plain values, tested without Ice.
//
// Units on the wire differ between RoboComp's Kinova components, so they are
// configuration (`WireUnits`): every component reports TJoint.angle in
// degrees as Kortex's actuator feedback gives them, in [0, 360); the 2024 C++
// component (kinova_controller over Kortex) takes moveJointsWithSpeed in
// rad/s and converts, the older Python component passes deg/s to Kortex's
// SendJointSpeedsCommand unchanged. TJoints.timestamp is milliseconds since
// the Unix epoch (0 where a component leaves it unset). duet works in
// radians; a reading is unwrapped to the turn nearest the last one (the
// first to (−180°, 180°]), so a bounded joint at −20° (reported as 340°) is
// −20° and not 340°. Joints are in the arm's order, ids 0 … 6 (or all 0: the
// Python component leaves them unset).
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <string>

#include <Eigen/Core>

#include "kinova/kortex_logic.hpp"  // Kinova's units: degrees, and unwrapping them

namespace duet::ice {

inline constexpr int arm_joints = 7;
using kortex::rad_per_deg;

/// The units of a KinovaArm component's angles and speeds.
enum class AngleUnit : std::uint8_t { deg, rad };
struct WireUnits {
  AngleUnit angles = AngleUnit::deg;  ///< TJoint.angle, TJoint.velocity (per second)
  AngleUnit speeds = AngleUnit::rad;  ///< TJointSpeeds (per second): the 2024 C++ component's
};
constexpr double to_rad(AngleUnit unit) noexcept { return unit == AngleUnit::deg ? rad_per_deg : 1.0; }


/// Why a KinovaArm message is refused.
struct ArmMessageError {
  const char* field;  ///< "joints", "jointSpeeds", "angle", "velocity", "id"
  int index;          ///< the joint at fault, −1 for the whole message
  const char* what;   ///< "wrong length", "not finite", "out of range", "out of order"

  [[nodiscard]] std::string text() const {
    return std::string(field) + (index >= 0 ? "[" + std::to_string(index) + "]" : std::string()) + ": " + what;
  }
};

/// One joint of TJoint: what duet reads of it.
struct WireJoint {
  int id = 0;
  float angle_deg = 0;
  float velocity_deg_s = 0;
};

/// A joint state in duet's units.
struct ArmReading {
  Eigen::Matrix<double, arm_joints, 1> q_rad = Eigen::Matrix<double, arm_joints, 1>::Zero();
  Eigen::Matrix<double, arm_joints, 1> qd_rad_s = Eigen::Matrix<double, arm_joints, 1>::Zero();
};

/// TJoints.joints (in `count` entries) to radians, or why not: exactly
/// seven joints, ids 0 … 6 in order (or all 0: unset), every value finite.
/// Angles are in `unit`; each is unwrapped to the turn nearest `previous_rad`
/// (null: the first reading, to (−π, π]).
inline std::expected<ArmReading, ArmMessageError> to_arm_reading(
    const WireJoint* joints, std::size_t count, AngleUnit unit = AngleUnit::deg,
    const Eigen::Matrix<double, arm_joints, 1>* previous_rad = nullptr) {
  if (count != static_cast<std::size_t>(arm_joints)) return std::unexpected(ArmMessageError{"joints", -1, "wrong length"});
  bool ids_unset = true;
  for (int j = 0; j < arm_joints; ++j) ids_unset = ids_unset && joints[j].id == 0;
  ArmReading out;
  for (int j = 0; j < arm_joints; ++j) {
    const WireJoint& w = joints[j];
    if (w.id != j && !ids_unset) return std::unexpected(ArmMessageError{"id", j, "out of order"});
    if (!std::isfinite(w.angle_deg)) return std::unexpected(ArmMessageError{"angle", j, "not finite"});
    if (!std::isfinite(w.velocity_deg_s)) return std::unexpected(ArmMessageError{"velocity", j, "not finite"});
    const double reported_deg = static_cast<double>(w.angle_deg) * (to_rad(unit) / rad_per_deg);
    const double reference_deg = previous_rad ? kortex::deg_from_rad((*previous_rad)[j]) : 0.0;
    out.q_rad[j] = kortex::rad_from_deg(kortex::unwrap_deg(reported_deg, reference_deg));
    out.qd_rad_s[j] = to_rad(unit) * static_cast<double>(w.velocity_deg_s);
  }
  return out;
}

/// duet's joint velocities [rad/s] as TJointSpeeds values (in `unit` per second).
inline void to_wire_speeds(const Eigen::Matrix<double, arm_joints, 1>& qd_rad_s, float* speeds,
                           AngleUnit unit = AngleUnit::deg) noexcept {
  for (int j = 0; j < arm_joints; ++j) speeds[j] = static_cast<float>(qd_rad_s[j] / to_rad(unit));
}

/// A received TJointSpeeds (`count` values, in `unit` per second) as joint velocities
/// [rad/s], or why it must not be applied: exactly seven values, finite,
/// none above `max_rad_s` of its joint (by more than the float rounding of
/// a command sent at the limit).
inline std::expected<Eigen::Matrix<double, arm_joints, 1>, ArmMessageError> from_wire_speeds(
    const float* speeds_deg_s, std::size_t count, const Eigen::Matrix<double, arm_joints, 1>& max_rad_s,
    AngleUnit unit = AngleUnit::deg) {
  if (count != static_cast<std::size_t>(arm_joints))
    return std::unexpected(ArmMessageError{"jointSpeeds", -1, "wrong length"});
  Eigen::Matrix<double, arm_joints, 1> qd;
  for (int j = 0; j < arm_joints; ++j) {
    if (!std::isfinite(speeds_deg_s[j])) return std::unexpected(ArmMessageError{"jointSpeeds", j, "not finite"});
    qd[j] = to_rad(unit) * static_cast<double>(speeds_deg_s[j]);
    if (!(std::abs(qd[j]) <= max_rad_s[j] * (1.0 + 1e-6))) return std::unexpected(ArmMessageError{"jointSpeeds", j, "out of range"});
  }
  return qd;
}

}  // namespace duet::ice
