#pragma once
/// @file
/// What the operator sends, about 90 times a second: per hand a tracked
/// pose, the analog grip (the enabling device), the trigger (the gripper)
/// and buttons; and the head pose. The same shape whatever the source (a
/// scripted operator, a replay file, a VR front-end over the network).

#include <cmath>
#include <cstdint>

#include <Eigen/Geometry>

#include <duet/spatial/validation.hpp>
#include <duet/time/interpolation.hpp>

namespace duet {

/// Button bits of a hand controller.
enum class HandButton : std::uint32_t {
  none = 0,
  a = 1u << 0,       ///< lower face button
  b = 1u << 1,       ///< upper face button
  stick = 1u << 2,   ///< thumbstick pressed
  reset = 1u << 3,   ///< acknowledge a SAFE-STOP (where the config requires it)
};

struct HandInput {
  Eigen::Isometry3d vr_world_T_hand = Eigen::Isometry3d::Identity();  ///< tracked pose [m]
  double grip = 0.0;     ///< enabling device, 0 open … 1 squeezed hard
  double trigger = 0.0;  ///< gripper command, 0 open … 1 closed
  std::uint32_t buttons = 0;  ///< HandButton bits
  bool tracked = true;   ///< false: the tracker lost this hand (its pose is not to be used)

  [[nodiscard]] bool pressed(HandButton button) const noexcept {
    return (buttons & static_cast<std::uint32_t>(button)) != 0;
  }
};

struct OperatorSample {
  HandInput left;
  HandInput right;
  Eigen::Isometry3d vr_world_T_head = Eigen::Isometry3d::Identity();
};

/// Operator samples in a TimestampBuffer: poses interpolate (linear and
/// slerp), the trigger interpolates linearly, and the discrete fields
/// (grip, buttons, tracking) hold the earlier sample's value — a dead-man
/// release is never blended away (the FSM is fed the raw samples anyway).
template <>
struct Interpolation<OperatorSample> {
  static bool valid(const OperatorSample& x) noexcept {
    const auto hand_ok = [](const HandInput& h) {
      return validate_bounded_pose(h.vr_world_T_hand, "vr_world_T_hand").has_value() && std::isfinite(h.grip) &&
             std::isfinite(h.trigger);
    };
    return hand_ok(x.left) && hand_ok(x.right) &&
           validate_bounded_pose(x.vr_world_T_head, "vr_world_T_head").has_value();
  }
  static OperatorSample interpolate(const OperatorSample& a, const OperatorSample& b, double s) noexcept {
    const auto hand = [s](const HandInput& ha, const HandInput& hb) {
      HandInput out = ha;
      out.vr_world_T_hand = Interpolation<Eigen::Isometry3d>::interpolate(ha.vr_world_T_hand, hb.vr_world_T_hand, s);
      out.trigger = ha.trigger + s * (hb.trigger - ha.trigger);
      out.tracked = ha.tracked && hb.tracked;
      return out;
    };
    OperatorSample out;
    out.left = hand(a.left, b.left);
    out.right = hand(a.right, b.right);
    out.vr_world_T_head = Interpolation<Eigen::Isometry3d>::interpolate(a.vr_world_T_head, b.vr_world_T_head, s);
    return out;
  }
};

static_assert(Interpolable<OperatorSample>);

}  // namespace duet
