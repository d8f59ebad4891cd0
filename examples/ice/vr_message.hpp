// The reference system's VR front-end messages (RoboCompVRControllerPub,
// examples/ice/slice/VRControllerPub.ice) to duet's operator sample: units,
// frame, validation and which grab enables which arm. Pure functions on plain
// structs with the Slice's fields, so they are tested without Ice; the Ice
// servant copies the generated structs into these field by field.
//
// What arrives: positions in millimetres (Unreal's centimetres × 10), a
// quaternion (qrx, qry, qrz, qrw) in Unreal's left-handed frame (x forward,
// y right, z up), rx, ry, rz in radians (the same rotation as Euler angles:
// checked for being finite, not used). What duet's controller takes: metres
// and a rotation in a right-handed frame. Mirroring y turns one into the
// other: p = (x, −y, z) / 1000 and q = (qrw, −qrx, qry, −qrz), which is
// M·R·M for M = diag(1, −1, 1), a proper rotation again.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <expected>
#include <limits>
#include <string>

#include <Eigen/Geometry>

#include <duet/control/operator_input.hpp>

namespace duet::ice {

/// RoboCompVRControllerPub::Pose, field for field.
struct VrPose {
  float x = 0, y = 0, z = 0;           ///< [mm], Unreal's frame
  float rx = 0, ry = 0, rz = 0;        ///< [rad], unused
  float qrx = 0, qry = 0, qrz = 0, qrw = 1;  ///< unit quaternion, Unreal's frame
};

/// RoboCompVRControllerPub::Controller, field for field.
struct VrController {
  float trigger = 0, grab = 0;  ///< 0 … 1
  float x = 0, y = 0;           ///< thumbstick, −1 … 1
  float thumbstick_cap_touch = 0;
  bool a_button = false;
  float a_button_cap_touch = 0;
  bool b_button = false;
  float b_button_cap_touch = 0;
};

/// Which hand's grab is an arm's enabling device.
enum class EnablingHand : std::uint8_t { own, left, right };

struct VrMapping {
  EnablingHand left_arm_enable = EnablingHand::own;
  EnablingHand right_arm_enable = EnablingHand::own;
  double max_position_m = 10.0;           ///< farther from the VR origin is no tracked hand [m]
  double quaternion_norm_tolerance = 1e-3;  ///< | |q| − 1 | above this: not a rotation
  double analog_tolerance = 1e-3;         ///< trigger and grab may stray this far out of [0, 1]
};

/// Why a message is refused: which message, which field, what is wrong.
struct MessageError {
  const char* message;  ///< "head", "left pose", "left controller", …
  const char* field;    ///< "qrw", "quaternion", "x", "grab", …
  const char* what;     ///< "not finite", "not a unit quaternion", "out of range"

  [[nodiscard]] std::string text() const {
    return std::string(message) + "." + field + ": " + what;
  }
};

/// A pose of the front-end in duet's units and a right-handed frame, or why not.
inline std::expected<Eigen::Isometry3d, MessageError> to_vr_world_T(const VrPose& p, const char* which,
                                                                     const VrMapping& mapping) {
  const float fields[] = {p.x, p.y, p.z, p.rx, p.ry, p.rz, p.qrx, p.qry, p.qrz, p.qrw};
  static constexpr const char* names[] = {"x", "y", "z", "rx", "ry", "rz", "qrx", "qry", "qrz", "qrw"};
  for (int i = 0; i < 10; ++i)
    if (!std::isfinite(fields[i])) return std::unexpected(MessageError{which, names[i], "not finite"});
  const Eigen::Quaterniond q(static_cast<double>(p.qrw), -static_cast<double>(p.qrx), static_cast<double>(p.qry),
                             -static_cast<double>(p.qrz));
  if (!(std::abs(q.norm() - 1.0) <= mapping.quaternion_norm_tolerance))
    return std::unexpected(MessageError{which, "quaternion", "not a unit quaternion"});
  const Eigen::Vector3d position_m(1e-3 * static_cast<double>(p.x), -1e-3 * static_cast<double>(p.y),
                                   1e-3 * static_cast<double>(p.z));
  if (!(position_m.norm() <= mapping.max_position_m))
    return std::unexpected(MessageError{which, "x, y, z", "out of range"});
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = q.normalized().toRotationMatrix();
  pose.translation() = position_m;
  return pose;
}

/// A controller's analog value in [0, 1] (a float's slop clamped), or why not.
inline std::expected<double, MessageError> to_unit_analog(float value, const char* which, const char* field,
                                                          const VrMapping& mapping) {
  if (!std::isfinite(value)) return std::unexpected(MessageError{which, field, "not finite"});
  const double v = static_cast<double>(value);
  if (v < -mapping.analog_tolerance || v > 1.0 + mapping.analog_tolerance)
    return std::unexpected(MessageError{which, field, "out of range"});
  return v < 0.0 ? 0.0 : v > 1.0 ? 1.0 : v;
}

/// The front-end's three poses and the latest controllers as one operator
/// sample, or the first thing wrong with them. The face buttons map to
/// `HandButton::a` and `HandButton::b`; b also sets `HandButton::reset`, the
/// bit an app reads to acknowledge a SAFE-STOP where its lab requires one
/// (duet-teleop's lab does not).
inline std::expected<OperatorSample, MessageError> to_operator_sample(const VrPose& head, const VrPose& left,
                                                                      const VrPose& right,
                                                                      const VrController& left_controller,
                                                                      const VrController& right_controller,
                                                                      const VrMapping& mapping) {
  OperatorSample sample;
  auto head_pose = to_vr_world_T(head, "head", mapping);
  if (!head_pose) return std::unexpected(head_pose.error());
  sample.vr_world_T_head = *head_pose;
  const VrPose* poses[2] = {&left, &right};
  const VrController* controllers[2] = {&left_controller, &right_controller};
  static constexpr const char* pose_names[2] = {"left pose", "right pose"};
  static constexpr const char* controller_names[2] = {"left controller", "right controller"};
  double grab[2] = {0.0, 0.0};
  for (int h = 0; h < 2; ++h) {
    HandInput& hand = h == 0 ? sample.left : sample.right;
    auto pose = to_vr_world_T(*poses[h], pose_names[h], mapping);
    if (!pose) return std::unexpected(pose.error());
    hand.vr_world_T_hand = *pose;
    const VrController& c = *controllers[h];
    auto trigger = to_unit_analog(c.trigger, controller_names[h], "trigger", mapping);
    if (!trigger) return std::unexpected(trigger.error());
    auto grip = to_unit_analog(c.grab, controller_names[h], "grab", mapping);
    if (!grip) return std::unexpected(grip.error());
    hand.trigger = *trigger;
    grab[h] = *grip;
    hand.buttons = (c.a_button ? static_cast<std::uint32_t>(HandButton::a) : 0u) |
                   (c.b_button ? static_cast<std::uint32_t>(HandButton::b) | static_cast<std::uint32_t>(HandButton::reset)
                               : 0u);
    hand.tracked = true;
  }
  const auto enabling = [&](EnablingHand which, int own) {
    return which == EnablingHand::own ? grab[own] : which == EnablingHand::left ? grab[0] : grab[1];
  };
  sample.left.grip = enabling(mapping.left_arm_enable, 0);
  sample.right.grip = enabling(mapping.right_arm_enable, 1);
  return sample;
}

/// What a refused message becomes for the controller: a sample it cannot
/// apply (NaN poses and grips), so both arms stop at once on their own
/// checks — a fault, never a release that re-arms, never motion.
inline OperatorSample refused_sample() {
  OperatorSample sample;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (HandInput* hand : {&sample.left, &sample.right}) {
    hand->vr_world_T_hand.matrix().setConstant(nan);
    hand->grip = nan;
    hand->trigger = nan;
    hand->tracked = true;
  }
  return sample;
}

/// duet's haptic intensity (0 … 1) as the front-end's Haptic, at a frequency
/// from the configuration; anything not finite is silence.
struct VrHaptic {
  float intensity = 0, frequency = 0;
};
inline VrHaptic to_vr_haptic(double intensity, double frequency) {
  const double i = std::isfinite(intensity) ? (intensity < 0.0 ? 0.0 : intensity > 1.0 ? 1.0 : intensity) : 0.0;
  return {static_cast<float>(i), i > 0.0 ? static_cast<float>(frequency) : 0.0f};
}

}  // namespace duet::ice
