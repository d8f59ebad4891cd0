#pragma once
/// @file
/// Umbrella header: all of duet.

#include <duet/fwd.hpp>

#include <duet/core/contract.hpp>
#include <duet/core/input_error.hpp>

#include <duet/model/chain.hpp>
#include <duet/model/dual_arm.hpp>
#include <duet/model/joint.hpp>
#include <duet/model/model_error.hpp>
#include <duet/model/urdf.hpp>

#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/kinematics/manipulability.hpp>

#include <duet/spatial/pose_error.hpp>
#include <duet/spatial/so3.hpp>
#include <duet/spatial/validation.hpp>

#include <duet/ik/damping.hpp>
#include <duet/ik/ik_concepts.hpp>
#include <duet/ik/levenberg_marquardt.hpp>
#include <duet/ik/resolved_rate.hpp>

#include <duet/collision/collision_data.hpp>
#include <duet/collision/collision_model.hpp>
#include <duet/collision/distance.hpp>
#include <duet/penalties/self_collision.hpp>

#include <duet/time/clock.hpp>
#include <duet/time/interpolation.hpp>
#include <duet/time/spsc_queue.hpp>
#include <duet/time/timestamp_buffer.hpp>

#include <duet/safety/command_validation.hpp>
#include <duet/safety/dead_man_fsm.hpp>
#include <duet/safety/enabling_device.hpp>
#include <duet/safety/rate_limiter.hpp>
#include <duet/safety/stop_profile.hpp>
#include <duet/safety/tool_speed_cap.hpp>

#include <duet/collision/shape_distance.hpp>
#include <duet/penalties/collision_penalty.hpp>
#include <duet/penalties/joint_limit_penalty.hpp>
#include <duet/penalties/singularity_penalty.hpp>

#include <duet/control/braking_guard.hpp>
#include <duet/control/stop_tool_speed.hpp>
#include <duet/control/controller_config.hpp>
#include <duet/control/dual_arm_controller.hpp>
#include <duet/driver/robot_driver.hpp>
#include <duet/control/feedback.hpp>
#include <duet/control/operator_input.hpp>
#include <duet/control/output_monitor.hpp>
#include <duet/control/penalty.hpp>
#include <duet/control/teleop_mapping.hpp>

#include <duet/perception/cloud_merge.hpp>
#include <duet/perception/cloud_sync.hpp>
#include <duet/perception/colourise.hpp>
#include <duet/perception/equirectangular.hpp>
#include <duet/perception/image.hpp>
#include <duet/perception/pinhole.hpp>
#include <duet/perception/point_cloud.hpp>
#include <duet/perception/voxel_grid.hpp>
