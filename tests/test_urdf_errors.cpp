// Bad robot descriptions, one test each: a typed error that names the file,
// the element and what is wrong, and nothing built.

#include <string>

#include <catch2/catch.hpp>

#include <duet/duet.hpp>

#include "support/paths.hpp"

namespace {

// A valid two-joint robot; each test breaks one thing in it.
const std::string kValid = R"(<robot name="two">
  <link name="base"/>
  <link name="upper"/>
  <link name="lower"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" velocity="1.0" effort="10"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="upper"/>
    <child link="lower"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit velocity="2.0" effort="5"/>
  </joint>
</robot>)";

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  REQUIRE(at != std::string::npos);
  return text.replace(at, from.size(), to);
}

duet::ModelError chain_error(const std::string& urdf, const std::string& base = "base",
                             const std::string& tip = "lower") {
  auto description = duet::UrdfDescription::from_string(urdf, "bad.urdf");
  if (!description) return description.error();
  auto chain = description->chain(base, tip);
  REQUIRE_FALSE(chain);
  return chain.error();
}

}  // namespace

TEST_CASE("The valid base case loads", "[urdf]") {
  auto description = duet::UrdfDescription::from_string(kValid, "good.urdf");
  REQUIRE(description);
  auto chain = description->chain<2>("base", "lower");
  REQUIRE(chain);
  CHECK(chain->joint(0).limits.lower == -1.5);
  CHECK(chain->joint(1).type == duet::JointType::continuous);
  CHECK(std::isinf(chain->q_max()[1]));
}

TEST_CASE("Not XML", "[urdf][errors]") {
  const auto e = chain_error("<robot name=\"x\"><link name=\"a\">");
  CHECK(e.code == duet::ModelErrorCode::not_xml);
  CHECK(e.file == "bad.urdf");
  CHECK_THAT(e.what(), Catch::Contains("bad.urdf") && Catch::Contains("line"));
}

TEST_CASE("Text that is not UTF-8 (found by the fuzzer)", "[urdf][errors]") {
  // Ends inside a three-byte sequence: TinyXML would read past the end.
  const auto truncated = chain_error(kValid.substr(0, 200) + "\xE1");
  CHECK(truncated.code == duet::ModelErrorCode::not_xml);
  CHECK(truncated.element == "byte 200");
  CHECK(chain_error(kValid.substr(0, 50) + "\xFF" + kValid.substr(50)).code == duet::ModelErrorCode::not_xml);
  CHECK(chain_error(kValid.substr(0, 50) + std::string(1, '\0') + kValid.substr(50)).code == duet::ModelErrorCode::not_xml);
  // Well-formed multi-byte text passes the check.
  CHECK(duet::UrdfDescription::from_string(replace(kValid, R"(name="two")", "name=\"zwei-\xC3\xA4rme\"")).has_value());
}

TEST_CASE("XML that is not a robot", "[urdf][errors]") {
  CHECK(chain_error("<sdf version=\"1.6\"/>").code == duet::ModelErrorCode::not_urdf);
}

TEST_CASE("Missing limits", "[urdf][errors]") {
  const auto no_limit = chain_error(replace(kValid, R"(<limit lower="-1.5" upper="1.5" velocity="1.0" effort="10"/>)", ""));
  CHECK(no_limit.code == duet::ModelErrorCode::missing_attribute);
  CHECK_THAT(no_limit.element, Catch::Contains("joint 'shoulder'") && Catch::Contains("line 5"));

  // urdfdom would quietly read a missing lower as 0.
  const auto no_lower = chain_error(replace(kValid, R"(lower="-1.5" )", ""));
  CHECK(no_lower.code == duet::ModelErrorCode::missing_attribute);
  CHECK_THAT(no_lower.message, Catch::Contains("'lower'"));
  CHECK_THAT(no_lower.element, Catch::Contains("<limit>"));

  // A continuous joint without <limit> would get velocity 0.
  const auto no_velocity = chain_error(replace(kValid, R"(<limit velocity="2.0" effort="5"/>)", ""));
  CHECK(no_velocity.code == duet::ModelErrorCode::missing_attribute);
  CHECK_THAT(no_velocity.element, Catch::Contains("joint 'elbow'"));
}

TEST_CASE("NaN and infinite values", "[urdf][errors]") {
  const auto nan_origin = chain_error(replace(kValid, R"(xyz="0.3 0 0")", R"(xyz="0.3 nan 0")"));
  CHECK(nan_origin.code == duet::ModelErrorCode::not_finite);
  CHECK_THAT(nan_origin.element, Catch::Contains("joint 'elbow' <origin>"));
  CHECK_THAT(nan_origin.message, Catch::Contains("'nan'") && Catch::Contains("xyz"));

  const auto inf_limit = chain_error(replace(kValid, R"(upper="1.5")", R"(upper="inf")"));
  CHECK(inf_limit.code == duet::ModelErrorCode::not_finite);
  CHECK_THAT(inf_limit.message, Catch::Contains("'upper'"));

  const auto huge = chain_error(replace(kValid, R"(velocity="1.0")", R"(velocity="1e999")"));
  CHECK(huge.code == duet::ModelErrorCode::not_finite);

  // Finite but absurd (found by the fuzzer: it overflowed forward kinematics).
  const auto absurd = chain_error(replace(kValid, R"(xyz="0.3 0 0")", R"(xyz="0.3 -0.1e308 0")"));
  CHECK(absurd.code == duet::ModelErrorCode::out_of_range);
  CHECK_THAT(absurd.element, Catch::Contains("joint 'elbow' <origin>"));

  const auto word = chain_error(replace(kValid, R"(rpy="0 0 0")", R"(rpy="0 zero 0")"));
  CHECK(word.code == duet::ModelErrorCode::not_finite);

  const auto short_vector = chain_error(replace(kValid, R"(<axis xyz="0 1 0"/>)", R"(<axis xyz="0 1"/>)"));
  CHECK(short_vector.code == duet::ModelErrorCode::not_finite);
  CHECK_THAT(short_vector.message, Catch::Contains("needs 3 numbers"));
}

TEST_CASE("Lower limit above the upper", "[urdf][errors]") {
  const auto e = chain_error(replace(kValid, R"(lower="-1.5" upper="1.5")", R"(lower="1.5" upper="-1.5")"));
  CHECK(e.code == duet::ModelErrorCode::invalid_limits);
  CHECK(e.element == "joint 'shoulder' (line 5)");
  CHECK(e.file == "bad.urdf");
  CHECK(e.what() == "bad.urdf: joint 'shoulder' (line 5): invalid limits: lower 1.5 must be below upper -1.5");
}

TEST_CASE("Zero or negative velocity limit", "[urdf][errors]") {
  CHECK(chain_error(replace(kValid, R"(velocity="2.0")", R"(velocity="0")")).code == duet::ModelErrorCode::invalid_limits);
  CHECK(chain_error(replace(kValid, R"(velocity="1.0")", R"(velocity="-1")")).code == duet::ModelErrorCode::invalid_limits);
  CHECK(chain_error(replace(kValid, R"(velocity="2.0")", R"(velocity="2.0" acceleration="-3")")).code ==
        duet::ModelErrorCode::invalid_limits);
}

TEST_CASE("Zero axis", "[urdf][errors]") {
  const auto e = chain_error(replace(kValid, R"(<axis xyz="0 1 0"/>)", R"(<axis xyz="0 0 0"/>)"));
  CHECK(e.code == duet::ModelErrorCode::zero_axis);
  CHECK_THAT(e.element, Catch::Contains("joint 'elbow'"));
}

TEST_CASE("A non-unit axis is normalised", "[urdf]") {
  auto chain = duet::UrdfDescription::from_string(replace(kValid, R"(<axis xyz="0 1 0"/>)", R"(<axis xyz="0 3 4"/>)"))
                   ->chain("base", "lower");
  REQUIRE(chain);
  CHECK(chain->joint(1).axis.isApprox(Eigen::Vector3d(0, 0.6, 0.8), 1e-15));
}

TEST_CASE("Unknown base or tip", "[urdf][errors]") {
  const auto base = chain_error(kValid, "nowhere", "lower");
  CHECK(base.code == duet::ModelErrorCode::unknown_link);
  CHECK_THAT(base.element, Catch::Contains("'nowhere'"));
  const auto tip = chain_error(kValid, "base", "hand");
  CHECK(tip.code == duet::ModelErrorCode::unknown_link);
  CHECK_THAT(tip.element, Catch::Contains("'hand'"));
}

TEST_CASE("Tip not below base", "[urdf][errors]") {
  const auto e = chain_error(kValid, "lower", "base");
  CHECK(e.code == duet::ModelErrorCode::not_a_chain);
  CHECK_THAT(e.message, Catch::Contains("not below 'lower'"));
}

TEST_CASE("Wrong joint count for Chain<7>", "[urdf][errors]") {
  auto e = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "forearm_link");
  REQUIRE_FALSE(e);
  CHECK(e.error().code == duet::ModelErrorCode::dof_mismatch);
  CHECK_THAT(e.error().message, Catch::Contains("has 4 moving joints") && Catch::Contains("Chain<7>"));
  CHECK_THAT(e.error().file, Catch::Contains("gen3.urdf"));
}

TEST_CASE("A file that does not exist", "[urdf][errors]") {
  auto e = duet::load_chain<7>("/nonexistent/robot.urdf", "base_link", "tool_frame");
  REQUIRE_FALSE(e);
  CHECK(e.error().code == duet::ModelErrorCode::file_not_found);
  CHECK(e.error().file == "/nonexistent/robot.urdf");
}

TEST_CASE("Duplicate names", "[urdf][errors]") {
  const auto link = chain_error(replace(kValid, R"(<link name="lower"/>)", R"(<link name="upper"/>)"));
  CHECK(link.code == duet::ModelErrorCode::duplicate_name);
  CHECK_THAT(link.message, Catch::Contains("'upper'"));
  const auto joint = chain_error(replace(kValid, R"(name="elbow")", R"(name="shoulder")"));
  CHECK(joint.code == duet::ModelErrorCode::duplicate_name);
}

TEST_CASE("Joints that do not form a tree (found by the fuzzer)", "[urdf][errors]") {
  // A joint from a link to itself: urdfdom accepts it.
  const auto self = chain_error(replace(kValid, R"(<parent link="upper"/>)", R"(<parent link="lower"/>)"));
  CHECK(self.code == duet::ModelErrorCode::not_urdf);
  CHECK_THAT(self.element, Catch::Contains("joint 'elbow'"));
  CHECK_THAT(self.message, Catch::Contains("cycle"));
  // A cycle through two joints: urdfdom leaks its links.
  const auto cycle = chain_error(replace(kValid, R"(<parent link="base"/>)", R"(<parent link="lower"/>)"));
  CHECK(cycle.code == duet::ModelErrorCode::not_urdf);
  CHECK_THAT(cycle.message, Catch::Contains("cycle"));
  // A link with two parents.
  const auto two = chain_error(replace(kValid, R"(<child link="lower"/>)", R"(<child link="upper"/>)"));
  CHECK(two.code == duet::ModelErrorCode::not_urdf);
  CHECK_THAT(two.message, Catch::Contains("'upper' already has a parent"));
  // A joint that names a link nobody declared.
  const auto ghost = chain_error(replace(kValid, R"(<child link="lower"/>)", R"(<child link="ghost"/>)"));
  CHECK(ghost.code == duet::ModelErrorCode::unknown_link);
  CHECK_THAT(ghost.message, Catch::Contains("'ghost' is not declared"));
}

TEST_CASE("Floating joints cannot be in a chain", "[urdf][errors]") {
  const auto e = chain_error(replace(kValid, R"(type="continuous")", R"(type="floating")"));
  CHECK(e.code == duet::ModelErrorCode::unsupported_joint);
  CHECK_THAT(e.element, Catch::Contains("joint 'elbow'"));
  CHECK(chain_error(replace(kValid, R"(type="continuous")", R"(type="hinge")")).code ==
        duet::ModelErrorCode::unsupported_joint);
}

TEST_CASE("A mount must be rigid", "[urdf][errors]") {
  auto description = duet::UrdfDescription::from_string(kValid, "bad.urdf");
  REQUIRE(description);
  const auto e = description->fixed_transform("base", "upper");
  REQUIRE_FALSE(e);
  CHECK(e.error().code == duet::ModelErrorCode::not_a_chain);
  CHECK_THAT(e.error().element, Catch::Contains("joint 'shoulder'"));
}

TEST_CASE("The dual-arm robot loads as two chains that share the torso", "[urdf][dual-arm]") {
  auto robot = duet::load_dual_arm<7>(duet::test::robot_file("dual_arm.urdf"), "left_base_link", "left_tool_frame",
                                      "right_base_link", "right_tool_frame");
  REQUIRE(robot);
  CHECK(robot->root_link == "base_link");
  // DESIGN.md: bases about 1.03 m up, ±0.053 m either side, rotated ∓2.007 rad
  // about x so that each arm points outward and 25° below horizontal.
  const Eigen::Vector3d left_z = robot->root_T_left_base.linear().col(2);
  const Eigen::Vector3d right_z = robot->root_T_right_base.linear().col(2);
  CHECK(robot->root_T_left_base.translation().isApprox(Eigen::Vector3d(0, 0.053, 1.03), 1e-12));
  CHECK(robot->root_T_right_base.translation().isApprox(Eigen::Vector3d(0, -0.053, 1.03), 1e-12));
  CHECK(left_z.y() > 0.9);
  CHECK(right_z.y() < -0.9);
  CHECK(std::asin(-left_z.z()) * 180 / M_PI == Approx(25.0).margin(0.1));
  CHECK(std::asin(-right_z.z()) * 180 / M_PI == Approx(25.0).margin(0.1));
  CHECK(robot->left.joint(0).name == "left_joint_1");
  CHECK(robot->right.tip_link() == "right_tool_frame");

  auto swapped = duet::load_dual_arm<7>(duet::test::robot_file("dual_arm.urdf"), "left_base_link", "right_tool_frame",
                                        "right_base_link", "right_tool_frame");
  REQUIRE_FALSE(swapped);
  CHECK(swapped.error().code == duet::ModelErrorCode::not_a_chain);
}
