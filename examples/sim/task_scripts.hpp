#pragma once
/// @file
/// The scripted operator's plan for each task: keyframes per hand, written
/// from the scene's actual (jittered) object poses.
///
/// Every hand starts at its tool's measured pose with grip 0, engages the
/// dead-man (grip 0.7) at 0.3 s and keeps it. Grasps point the tool down
/// (tool +z = world −z), approach from 8 cm above, close the trigger, wait
/// for the fingers, lift, move, place, open, retreat. Moves are timed so that
/// the minimum-jerk peak speed (1.875 d / T) stays ≤ `ScriptLimits::speed`.
///
/// Heights used (T = table top, fingers reach 0.055 m beyond the tool frame):
/// cubes, sponge, toy-less grasps put the finger tips 5 mm above the table
/// (tool at T + 0.06); the pencil and pen are taken with the tool `grasp_above_top` above their top, so
/// the pen's tip sits `pen_tip_offset` along tool +z below the tool frame.

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "sim/task_scene.hpp"
#include "teleop/task_script.hpp"

namespace duet::sim {

struct ScriptLimits {
  double speed = 0.12;           ///< peak tool speed [m/s] (≤ 0.15)
  double angular_speed = 0.8;    ///< peak tool rotation rate [rad/s]
  double min_move = 0.4;         ///< shortest move [s]
  double close_wait = 1.0;       ///< for the fingers to close or open [s]
};

/// Tool pointing down (tool +z = world −z), fingers closing along the world
/// direction (cos yaw, sin yaw, 0) rotated by 90°: yaw 0 closes along world y.
inline Eigen::Matrix3d tool_down(double yaw = 0.0) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()))
      .toRotationMatrix();
}

inline Eigen::Isometry3d make_pose(const Eigen::Matrix3d& R, const Eigen::Vector3d& p) {
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = R;
  out.translation() = p;
  return out;
}

/// One hand's keyframes, built in time order.
class HandPlan {
 public:
  HandPlan(const Eigen::Isometry3d& start, ScriptLimits limits) : limits_(limits) {
    frames_.push_back({0.0, start, 0.0, 0.0});
    frames_.push_back({0.3, start, 0.7, 0.0});
  }
  [[nodiscard]] double t() const noexcept { return frames_.back().t_s; }
  [[nodiscard]] const Eigen::Isometry3d& pose() const noexcept { return frames_.back().world_T_tool; }

  /// Moves to `target`, as fast as the limits allow but taking at least `min_s`.
  HandPlan& move(const Eigen::Isometry3d& target, double min_s = 0.0) {
    const double d = (target.translation() - pose().translation()).norm();
    const double a = Eigen::AngleAxisd(pose().linear().transpose() * target.linear()).angle();
    const double T = std::max({limits_.min_move, min_s, 1.875 * d / limits_.speed, 1.875 * a / limits_.angular_speed});
    frames_.push_back({t() + T, target, 0.7, frames_.back().trigger});
    return *this;
  }
  HandPlan& move(const Eigen::Vector3d& p, double min_s = 0.0) { return move(make_pose(pose().linear(), p), min_s); }
  HandPlan& wait(double s) {
    frames_.push_back({t() + s, pose(), 0.7, frames_.back().trigger});
    return *this;
  }
  HandPlan& wait_until(double t_s) { return t_s > t() ? wait(t_s - t()) : *this; }
  /// Sets the trigger (1 closed, 0 open) and waits for the fingers.
  HandPlan& trigger(double value) {
    frames_.push_back({t() + 0.05, pose(), 0.7, value});
    return wait(limits_.close_wait);
  }
  /// Approach from `approach` above, grasp at `grasp`, close, lift back to the approach height.
  HandPlan& pick(const Eigen::Isometry3d& grasp, double approach = 0.08) {
    const Eigen::Isometry3d above = make_pose(grasp.linear(), grasp.translation() + Eigen::Vector3d(0, 0, approach));
    move(above).move(grasp, 1.0).trigger(1.0);
    return move(above, 1.0);
  }
  /// Over `place` from `approach` above, down, open, back up by `retreat`.
  HandPlan& place(const Eigen::Isometry3d& place, double approach = 0.08, double retreat = 0.08) {
    const Eigen::Isometry3d above = make_pose(place.linear(), place.translation() + Eigen::Vector3d(0, 0, approach));
    move(above).move(place, 1.0).trigger(0.0);
    return move(make_pose(place.linear(), place.translation() + Eigen::Vector3d(0, 0, retreat)), 1.0);
  }
  [[nodiscard]] std::vector<teleop::HandKeyframe> frames() const { return frames_; }

 private:
  ScriptLimits limits_;
  std::vector<teleop::HandKeyframe> frames_;
};

/// The tool frame stays this far above a long object's top when it is
/// taken (the palm clear of it, tracking lag and tremor included) [m].
inline constexpr double grasp_above_top = 0.015;
/// Tool-frame to pen-tip distance along tool +z [m].
inline constexpr double pen_tip_offset = TaskScene::pen_length + grasp_above_top;
/// Tool-frame height above the table for grasps with the finger tips 5 mm above it [m].
inline constexpr double low_grasp_height = 0.06;

/// The plan of `task` in `scene`, each hand starting at its given tool pose.
inline teleop::TaskScript make_script(Task task, const TaskScene& scene, const Eigen::Isometry3d& world_T_tool0_left,
                                      const Eigen::Isometry3d& world_T_tool0_right, ScriptLimits limits = {}) {
  const double T = TaskScene::table_top_z;
  HandPlan left(world_T_tool0_left, limits);
  HandPlan right(world_T_tool0_right, limits);
  auto xy = [&](std::string_view name) -> Eigen::Vector2d { return scene.pose(name).translation().head<2>(); };
  auto at = [](const Eigen::Vector2d& p, double z, double yaw = 0.0) {
    return make_pose(tool_down(yaw), Eigen::Vector3d(p.x(), p.y(), z));
  };
  // Hands that are not busy rest here, above the table, out of the way.
  const Eigen::Isometry3d left_rest = at({0.45, 0.30}, T + 0.15);
  const Eigen::Isometry3d right_rest = at({0.45, -0.30}, T + 0.15);

  switch (task) {
    case Task::pencil: {
      // Left: from cup 1 to cup 2 (the tool `grasp_above_top` above its top).
      const double top = scene.pose("pencil").translation().z() + 0.5 * TaskScene::pencil_length;
      const double grasp_z = top + grasp_above_top;
      const double base_below_tool = grasp_z - (top - TaskScene::pencil_length);
      left.pick(at(xy("pencil"), grasp_z));
      left.move(at(xy("pencil"), T + TaskScene::cup_height + 0.02 + base_below_tool));
      left.move(at(xy("cup2"), T + TaskScene::cup_height + 0.02 + base_below_tool));
      left.place(at(xy("cup2"), T + TaskScene::cup_floor + 0.015 + base_below_tool), 0.0, 0.05);
      left.move(at(xy("cup2"), T + TaskScene::cup_height + 0.02 + base_below_tool)).move(left_rest);
      right.move(right_rest).wait_until(left.t());
      break;
    }
    case Task::cubes: {
      const Eigen::Vector2d base = xy("cube0");
      const double s = TaskScene::cube_size;
      left.pick(at(xy("cube1"), T + low_grasp_height));
      left.move(at(base, T + 2 * s + low_grasp_height + 0.04));
      left.place(at(base, T + s + 0.003 + low_grasp_height), 0.04);
      left.move(left_rest);
      right.move(right_rest).wait_until(left.t() - 5.0);
      right.pick(at(xy("cube2"), T + low_grasp_height));
      right.wait_until(left.t());
      right.move(at(base, T + 3 * s + low_grasp_height + 0.04));
      right.place(at(base, T + 2 * s + 0.003 + low_grasp_height), 0.04);
      right.move(right_rest);
      left.wait_until(right.t());
      break;
    }
    case Task::handover: {
      // The toy lies along y. Left takes its +y end from the top (tool down,
      // fingers along world x), lifts it to the middle; right takes its −y
      // end the same way, so the two gripper bodies stand side by side 6 cm
      // apart (the damper stops at 3 cm); left lets go and leaves, right lays
      // the toy in the drop zone.
      const double h = TaskScene::toy_height;
      const double end = 0.5 * TaskScene::toy_length - 0.025;  // grip centre from the toy's centre, along y
      const double grasp_z = T + h + grasp_above_top;
      const double lift = 0.10;  // toy bottom above the table at the handover
      const Eigen::Vector2d meet(0.55, 0.0), dy(0.0, end);
      left.pick(at(xy("toy") + dy, grasp_z, M_PI / 2));
      left.move(at(meet + dy, grasp_z + lift, M_PI / 2));
      right.move(at(meet - dy, grasp_z + lift + 0.08, -M_PI / 2));
      right.wait_until(left.t() + 0.5);
      right.move(at(meet - dy, grasp_z + lift, -M_PI / 2), 1.5).trigger(1.0);
      left.wait_until(right.t()).trigger(0.0);
      left.move(left.pose().translation() + Eigen::Vector3d(0, 0, 0.06), 1.0).move(left_rest);
      right.wait_until(left.t());
      // The toy's centre 2 cm inside the zone's +y half keeps the right hand nearer.
      const Eigen::Vector2d drop = scene.drop_zone_center() + Eigen::Vector2d(0.0, 0.02) - dy;
      right.move(at(drop, grasp_z + 0.01 + 0.08, -M_PI / 2));  // same yaw: the toy stays along y
      right.move(at(drop, grasp_z + 0.01, -M_PI / 2), 1.0).trigger(0.0);  // toy bottom 1 cm above the table
      right.move(at(drop, grasp_z + 0.01 + 0.08, -M_PI / 2), 1.0).move(right_rest);
      left.wait_until(right.t());
      break;
    }
    case Task::cloth: {
      // Each hand pinches the top of a near corner's tab (see grasp_z below)
      // and carries the corner point along a half circle about
      // the fold line (the middle of the cloth, radius 85 % of the half
      // length: the cloth is never pulled taut), lays it on the far corner
      // point, lets go and rises. The hand keeps pointing down, so the tab
      // keeps its offset from the corner point all the way.
      // Finger tips 3 cm above the table, 2 cm below the tab's top: the
      // gripper body (ending at the tool frame) stays clear of the table
      // even with the arm lagging the hand by 1–2 cm near the table.
      const double grasp_z = T + 0.03 + 0.055;  // tool frame: finger tips 0.055 below
      for (int k = 0; k < 2; ++k) {
        HandPlan& hand = k == 0 ? left : right;
        const Eigen::Vector3d near = scene.cloth_corner(k), far = scene.cloth_corner(k + 2);
        const Eigen::Vector2d tab = xy(TaskScene::cloth_tab_name(k));
        const Eigen::Vector2d offset = tab - near.head<2>();  // tab from the corner point, in the hand's grip
        const Eigen::Vector2d fold = 0.5 * (near.head<2>() + far.head<2>());
        const Eigen::Vector2d out = (near.head<2>() - fold).normalized();  // from the fold line to the near corner
        const double radius = 0.85 * (near.head<2>() - fold).norm();
        hand.move(at(tab, grasp_z + 0.06)).move(at(tab, grasp_z), 1.0).trigger(1.0);
        for (const double deg : {45.0, 90.0, 135.0}) {
          const double th = deg * M_PI / 180.0;
          const Eigen::Vector2d p = fold + std::cos(th) * radius * out + offset;
          hand.move(at(p, grasp_z + std::sin(th) * radius), 1.2);
        }
        const Eigen::Vector2d end = far.head<2>() + offset;
        hand.move(at(end, grasp_z + 0.02), 1.0).move(at(end, grasp_z + 0.002), 0.6).trigger(0.0);
        hand.move(at(end - Eigen::Vector2d(0.06, 0.0), grasp_z + 0.028), 1.0);  // up and back: 6 cm straight up is out of reach
      }
      left.move(left_rest);
      right.move(right_rest);
      const double end = std::max(left.t(), right.t());
      left.wait_until(end);
      right.wait_until(end);
      break;
    }
    case Task::write: {
      // Right: take the pen, write H then I (tip 2 mm above the table while
      // drawing, 2 cm between strokes), lift it.
      const double top = scene.pose("pen").translation().z() + 0.5 * TaskScene::pen_length;
      right.pick(at(xy("pen"), top + grasp_above_top));
      right.move(at(xy("pen"), T + TaskScene::holder_height + 0.03 + pen_tip_offset));
      const double down = T + 0.002 + pen_tip_offset, up = T + 0.02 + pen_tip_offset;
      for (const Segment2& s : TaskScene::letters()) {
        right.move(at(s.a, up)).move(at(s.a, down), 0.6);
        right.move(at(s.b, down), 0.8);
        right.move(at(s.b, up), 0.6);
      }
      right.move(right_rest);
      left.move(left_rest).wait_until(right.t());
      break;
    }
    case Task::erase: {
      // Right: take the sponge, sweep two overlapping lanes over the letters.
      const double grasp_z = T + low_grasp_height;
      right.pick(at(xy("sponge"), grasp_z));
      const double bottom_below_tool = grasp_z - (scene.pose("sponge").translation().z() - 0.5 * TaskScene::sponge_z);
      const double down = T + 0.002 + bottom_below_tool, up = T + 0.03 + bottom_below_tool;
      right.move(at({0.535, 0.015}, up)).move(at({0.535, 0.015}, down), 0.6);
      right.move(at({0.535, -0.175}, down), 1.5);
      right.move(at({0.565, -0.175}, down), 0.6);
      right.move(at({0.565, 0.015}, down), 1.5);
      right.move(at({0.565, 0.015}, up), 0.6);
      right.move(right_rest);
      left.move(left_rest).wait_until(right.t());
      break;
    }
  }
  teleop::TaskScript script;
  script.name = std::string(to_string(task));
  script.left = left.frames();
  script.right = right.frames();
  script.duration_s = std::max(left.t(), right.t()) + 0.5;
  return script;
}

}  // namespace duet::sim
