// The lab: everything the app builds once from the configuration file —
// the robot, its collision model with the configured obstacles, and a fresh
// controller per episode (every filter and limiter starts from rest).
#pragma once

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>

#include <Eigen/Geometry>

#include <duet/collision/collision_model.hpp>
#include <duet/config/controller_json.hpp>
#include <duet/control/dual_arm_controller.hpp>
#include <duet/driver/robot_driver.hpp>
#include <duet/ik/levenberg_marquardt.hpp>
#include <duet/model/dual_arm.hpp>
#include <duet/penalties/collision_penalty.hpp>
#include <duet/penalties/joint_limit_penalty.hpp>
#include <duet/penalties/singularity_penalty.hpp>

namespace duet::teleop {

using Vec7 = Eigen::Matrix<double, 7, 1>;
using Controller = DualArmController<7, std::chrono::steady_clock, JointLimitPenalty<7>, SingularityPenalty<7>,
                                     CollisionPenalty<7>>;

/// Where each tool waits over the table before a task: pointing down
/// (tool +z = world −z), 20 cm above the table top, 25 cm either side.
inline Eigen::Isometry3d ready_world_T_tool(Side side) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();
  pose.translation() << 0.50, side == Side::left ? 0.25 : -0.25, 0.95;
  return pose;
}

struct Lab {
  std::filesystem::path config_file;  ///< absolute
  LabConfig config;
  std::unique_ptr<UrdfDescription> description;  // the models point into it: kept in place
  std::unique_ptr<DualArmModel<7>> robot;
  std::unique_ptr<CollisionModel> collision;
  AllowedCollisions allowed;  ///< the SRDF's pairs, for the simulator too
  Vec7 q_ready_left = Vec7::Zero(), q_ready_right = Vec7::Zero();

  /// Loads `config_file` and what it names; the error says which file and what.
  static std::expected<Lab, std::string> load(const std::filesystem::path& config_file) {
    Lab lab;
    auto config = load_lab_config(config_file);
    if (!config) return std::unexpected(config.error().what());
    lab.config = std::move(*config);
    lab.config_file = std::filesystem::absolute(config_file).lexically_normal();
    const RobotFiles& files = lab.config.robot;
    auto description = UrdfDescription::from_file(files.urdf);
    if (!description) return std::unexpected(description.error().what());
    lab.description = std::make_unique<UrdfDescription>(std::move(*description));
    auto robot = load_dual_arm<7>(*lab.description, files.left_base, files.left_tool, files.right_base,
                                  files.right_tool);
    if (!robot) return std::unexpected(robot.error().what());
    lab.robot = std::make_unique<DualArmModel<7>>(std::move(*robot));
    auto allowed = AllowedCollisions::from_srdf(files.srdf);
    if (!allowed) return std::unexpected(allowed.error().what());
    lab.allowed = *allowed;
    auto collision = CollisionModel::build(*lab.description, *lab.robot, lab.allowed, lab.config.obstacles);
    if (!collision) return std::unexpected(collision.error().what());
    lab.collision = std::make_unique<CollisionModel>(std::move(*collision));
    auto ready = lab.solve_ready();
    if (!ready) return std::unexpected(ready.error());
    return lab;
  }

  /// A fresh controller with every penalty on, from the configuration.
  [[nodiscard]] std::expected<Controller, std::string> make_controller() const {
    auto limits = JointLimitPenalty<7>::create();
    auto singularity = SingularityPenalty<7>::create(*robot);
    auto collide = CollisionPenalty<7>::create(*collision, 7, config.controller.collision);
    if (!limits || !singularity || !collide) return std::unexpected(std::string("cannot create the penalties"));
    auto made = Controller::create(*robot, *collision, config.controller, *limits, *singularity, *collide);
    if (!made) return std::unexpected(std::string(made.error().what()));
    return std::move(*made);
  }

 private:
  // The ready pose by IK, from a bent elbow (the IK's seed; the solution
  // nearest to it keeps the elbows up and out).
  std::expected<void, std::string> solve_ready() {
    IkConfig ik_config;
    ik_config.joint_limit_null_space_gain = 0.1;
    // Set-up, not the control loop: no wall-clock deadline (the 5 ms default
    // fails on a loaded machine), the iteration budget bounds it.
    ik_config.timeout = std::chrono::nanoseconds::max();
    Vec7 seed;
    seed << 0.0, 0.6, 0.0, 1.9, 0.0, 0.9, 0.0;
    for (Side side : {Side::left, Side::right}) {
      const Chain<7>& chain = side == Side::left ? robot->left : robot->right;
      const Eigen::Isometry3d& root_T_base = side == Side::left ? robot->root_T_left_base : robot->root_T_right_base;
      auto ik = LevenbergMarquardt<7, damping::Adaptive>::create(chain, ik_config);
      if (!ik) return std::unexpected(std::string("ready pose: ") + ik.error().what());
      auto solved = ik->solve(root_T_base.inverse() * ready_world_T_tool(side), seed);
      if (!solved || !solved->converged())
        return std::unexpected(std::string("ready pose of the ") + std::string(to_string(side)) +
                               " arm: no IK solution");
      (side == Side::left ? q_ready_left : q_ready_right) = solved->q;
    }
    return {};
  }
};

}  // namespace duet::teleop
