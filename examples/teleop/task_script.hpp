// A scripted operator's plan: keyframes per hand, as tool targets in the
// world frame (the robot's root). The operator sources turn a script into a
// 90 Hz stream of hand poses; the task scenes write the scripts.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Geometry>

namespace duet::teleop {

/// Where one hand wants the tool to be at time `t_s`, and what the hand does.
struct HandKeyframe {
  double t_s = 0.0;                                             ///< since the task started [s]
  Eigen::Isometry3d world_T_tool = Eigen::Isometry3d::Identity();  ///< the tool target
  double grip = 0.0;     ///< enabling device, 0 open … 1 squeezed (0.7: engaged, 1: panic)
  double trigger = 0.0;  ///< gripper, 0 open … 1 closed
};

/// Both hands' keyframes, each list sorted by time. Between keyframes the
/// hand moves with a minimum-jerk profile; grip and trigger switch at the
/// later keyframe.
struct TaskScript {
  std::string name;
  std::vector<HandKeyframe> left;
  std::vector<HandKeyframe> right;
  double duration_s = 0.0;  ///< the operator stops streaming after this
};

}  // namespace duet::teleop
