#pragma once
/// @file
/// From a tracked hand to a tool target: the VR world frame placed in the
/// robot's root (torso) frame, motion scaling, and a clutch.
///
/// Relative mode (the default, a clutch): on every engage the hand's and the
/// tool's poses are captured, so the first target is the tool's own pose and
/// the tool never jumps to the hand. From then on the tool moves by the
/// hand's displacement since the engage (scaled) and turns by the hand's
/// rotation since the engage, both expressed in the root frame:
///   p_target = p_tool0 + s · (p_hand − p_hand0)
///   R_target = (R_hand · R_hand0ᵀ) · R_tool0
/// Absolute mode (a registered setup): the target is the hand itself, with a
/// fixed hand-to-tool offset; engaging captures nothing.

#include <cmath>
#include <cstdint>
#include <expected>

#include <Eigen/Geometry>

#include <duet/core/input_error.hpp>
#include <duet/spatial/validation.hpp>

namespace duet {

enum class MappingMode : std::uint8_t { relative, absolute };

struct TeleopMappingConfig {
  /// The VR world (tracking) frame in the robot's root frame.
  Eigen::Isometry3d root_T_vr_world = Eigen::Isometry3d::Identity();
  /// Tool displacement per hand displacement (relative mode), > 0.
  double translation_scale = 1.0;
  MappingMode mode = MappingMode::relative;
  /// Absolute mode: the tool frame in the hand's frame.
  Eigen::Isometry3d hand_T_tool = Eigen::Isometry3d::Identity();
};

class TeleopMapping {
 public:
  /// Checks the frames (finite, proper rotations) and the scale (finite, in (0, 100]).
  [[nodiscard]] static std::expected<TeleopMapping, InputError> create(const TeleopMappingConfig& config) {
    if (auto ok = validate_bounded_pose(config.root_T_vr_world, "root_T_vr_world"); !ok) return std::unexpected(ok.error());
    if (auto ok = validate_pose(config.hand_T_tool, "hand_T_tool"); !ok) return std::unexpected(ok.error());
    if (!std::isfinite(config.translation_scale) || config.translation_scale <= 0.0 ||
        config.translation_scale > 100.0)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "translation_scale"});
    if (config.mode != MappingMode::relative && config.mode != MappingMode::absolute)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "mode"});
    return TeleopMapping(config);
  }

  /// Captures the clutch offset: `vr_world_T_hand` now, and the tool's
  /// measured pose `root_T_tool` (from the robot state, never a stale target).
  void engage(const Eigen::Isometry3d& vr_world_T_hand, const Eigen::Isometry3d& root_T_tool) noexcept {
    const Eigen::Isometry3d root_T_hand = config_.root_T_vr_world * vr_world_T_hand;
    p_hand0_ = root_T_hand.translation();
    R_hand0_ = root_T_hand.linear();
    p_tool0_ = root_T_tool.translation();
    R_tool0_ = root_T_tool.linear();
    engaged_ = true;
  }
  void disengage() noexcept { engaged_ = false; }
  [[nodiscard]] bool engaged() const noexcept { return engaged_; }

  /// The tool target in the root frame for the hand pose `vr_world_T_hand`.
  /// In relative mode, only while engaged (otherwise the captured tool pose).
  [[nodiscard]] Eigen::Isometry3d root_T_target(const Eigen::Isometry3d& vr_world_T_hand) const noexcept {
    const Eigen::Isometry3d root_T_hand = config_.root_T_vr_world * vr_world_T_hand;
    if (config_.mode == MappingMode::absolute) return root_T_hand * config_.hand_T_tool;
    Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
    if (!engaged_) {
      target.translation() = p_tool0_;
      target.linear() = R_tool0_;
      return target;
    }
    target.translation() = p_tool0_ + config_.translation_scale * (root_T_hand.translation() - p_hand0_);
    // Re-orthonormalise: products of rotations drift by rounding.
    const Eigen::Matrix3d R = root_T_hand.linear() * R_hand0_.transpose() * R_tool0_;
    target.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
    return target;
  }

  [[nodiscard]] const TeleopMappingConfig& config() const noexcept { return config_; }

 private:
  explicit TeleopMapping(const TeleopMappingConfig& config) noexcept : config_(config) {}

  TeleopMappingConfig config_;
  bool engaged_ = false;
  Eigen::Vector3d p_hand0_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d R_hand0_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d p_tool0_ = Eigen::Vector3d::Zero();
  Eigen::Matrix3d R_tool0_ = Eigen::Matrix3d::Identity();
};

}  // namespace duet
