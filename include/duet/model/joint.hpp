#pragma once
/// @file
/// Joint types and limits of a kinematic chain.

#include <limits>
#include <optional>
#include <string>
#include <string_view>

#include <Eigen/Core>

namespace duet {

/// The joint types of URDF that a serial chain can hold. Fixed joints are
/// folded into the neighbouring transforms when a `Chain` is built.
enum class JointType { revolute, continuous, prismatic, fixed };

constexpr std::string_view to_string(JointType type) noexcept {
  switch (type) {
    case JointType::revolute: return "revolute";
    case JointType::continuous: return "continuous";
    case JointType::prismatic: return "prismatic";
    case JointType::fixed: return "fixed";
  }
  return "unknown";
}

/// Limits of one joint. Positions are [rad] or [m], velocities [rad/s] or
/// [m/s], accelerations [rad/s²] or [m/s²], efforts [N·m] or [N].
struct JointLimits {
  /// Continuous joints have no position limits: ±infinity.
  double lower = -std::numeric_limits<double>::infinity();
  double upper = std::numeric_limits<double>::infinity();
  double velocity = 0.0;
  double effort = 0.0;
  /// URDF has no acceleration limit; duet reads the optional, non-standard
  /// `<limit acceleration="…">` attribute (other URDF tools ignore it).
  std::optional<double> acceleration;

  [[nodiscard]] bool has_position_limits() const noexcept {
    return lower > -std::numeric_limits<double>::infinity() &&
           upper < std::numeric_limits<double>::infinity();
  }
};

/// A moving joint of a chain.
struct Joint {
  std::string name;
  JointType type = JointType::revolute;  ///< never `fixed` inside a Chain
  /// Unit axis in the joint's own URDF frame (already normalised).
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
  JointLimits limits;
  /// The link this joint moves (its URDF child).
  std::string child_link;
};

}  // namespace duet
