#pragma once
// The dual-arm robot the tests load: its description, both arms and the
// collision model of its own links (no obstacles). Tests derive their
// fixtures from it.

#include <duet/collision/collision_model.hpp>
#include <duet/model/dual_arm.hpp>
#include <duet/model/urdf.hpp>

#include "paths.hpp"

namespace duet::test {

struct DualArmRobot {
  UrdfDescription description = *UrdfDescription::from_file(robot_file("dual_arm.urdf"));
  DualArmModel<7> arms =
      *load_dual_arm<7>(description, "left_base_link", "left_tool_frame", "right_base_link", "right_tool_frame");
  AllowedCollisions allowed = *AllowedCollisions::from_srdf(robot_file("dual_arm.srdf"));
  CollisionModel model = *CollisionModel::build(description, arms, allowed);
};

}  // namespace duet::test
