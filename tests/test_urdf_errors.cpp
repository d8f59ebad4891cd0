// Bad robot descriptions, one test each: a typed error that names the file,
// the element and what is wrong, and nothing built.

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <string>

#include <catch2/catch.hpp>

#include <duet/duet.hpp>

#include "support/paths.hpp"
#include "support/seed.hpp"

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

// ---------------------------------------------------------------------------
// Hostile files (issue 9, item 10): the loader bounds what it hands to
// TinyXML and urdfdom, and every check it runs itself is linear.

namespace {

std::string nested(const std::string& tag, int depth) {
  std::string text;
  for (int i = 0; i < depth; ++i) text += "<" + tag + ">";
  for (int i = 0; i < depth; ++i) text += "</" + tag + ">";
  return text;
}

/// kValid with `inside` placed in the <robot> element, after the links.
std::string with_inside(const std::string& inside) {
  return replace(kValid, R"(<link name="lower"/>)", R"(<link name="lower"/>)" + inside);
}

/// A robot of `joints` revolute joints in one serial chain l0 → l1 → …;
/// with `close_cycle` the last joint leads back to l0.
std::string long_chain(int joints, bool close_cycle) {
  std::string text = "<robot name=\"long\">\n";
  for (int i = 0; i <= joints; ++i) text += "<link name=\"l" + std::to_string(i) + "\"/>\n";
  for (int i = 0; i < joints; ++i) {
    const int child = close_cycle && i == joints - 1 ? 0 : i + 1;
    text += "<joint name=\"j" + std::to_string(i) + "\" type=\"revolute\"><parent link=\"l" + std::to_string(i) +
            "\"/><child link=\"l" + std::to_string(child) +
            "\"/><origin xyz=\"0 0 0.01\"/><axis xyz=\"0 0 1\"/>"
            "<limit lower=\"-1\" upper=\"1\" velocity=\"1\" effort=\"1\"/></joint>\n";
  }
  return text + "</robot>\n";
}

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

TEST_CASE("Deeply nested elements are refused before TinyXML parses them", "[urdf][errors][hostile]") {
  // 100 000 nested elements (700 KB) overflowed TinyXML's recursive parser.
  const auto deep = duet::UrdfDescription::from_string(with_inside(nested("a", 100000)), "deep.urdf");
  REQUIRE_FALSE(deep);
  CHECK(deep.error().code == duet::ModelErrorCode::too_deep);
  CHECK(deep.error().file == "deep.urdf");
  CHECK_THAT(deep.error().what(), Catch::Contains("deep.urdf") && Catch::Contains("nest"));
  // The element that goes too deep is named by its line.
  CHECK_THAT(deep.error().element, Catch::Contains("line 4"));

  // Tricks that must not hide the nesting: markup inside comments, CDATA,
  // processing instructions and attribute values; closing tags inside a
  // comment or a declaration's value (which close nothing); an instruction
  // that TinyXML ends at its first '>' (so what follows is parsed as elements).
  for (const std::string& before :
       {std::string("<!-- <a> --><![CDATA[ <a> ]]><?pi <a> ?>"), std::string(R"(<b c="x>y" d='/>'>)"),
        std::string("<!-- ") + std::string(2000, '-') + " -->", std::string("<x><x><!-- </x></x></x> -->"),
        std::string(R"(<x><x><?xml version="</x></x>" encoding='</x>'?>)"), std::string("<?pi >")}) {
    CAPTURE(before);
    const auto hidden = duet::UrdfDescription::from_string(with_inside(before + nested("a", 2000)), "deep.urdf");
    REQUIRE_FALSE(hidden);
    CHECK(hidden.error().code == duet::ModelErrorCode::too_deep);
  }

  // Nesting that TinyXML never sees as elements is not counted: a valid
  // robot with 100 000 "<a>" in a comment or CDATA, or "<a" in an
  // instruction or a quoted attribute value, loads.
  std::string opens;
  for (int i = 0; i < 100000; ++i) opens += "<a>";
  std::string starts;
  for (int i = 0; i < 100000; ++i) starts += "<a ";
  CHECK(duet::UrdfDescription::from_string(with_inside("<!-- " + opens + " -->")).has_value());
  CHECK(duet::UrdfDescription::from_string(with_inside("<x><![CDATA[" + opens + "]]></x>")).has_value());
  CHECK(duet::UrdfDescription::from_string(with_inside("<?duet " + starts + "?>")).has_value());
  CHECK(duet::UrdfDescription::from_string(with_inside("<x note=\"" + starts + "\"/>")).has_value());
  // Moderate nesting, as in <gazebo> extension blocks, is fine.
  CHECK(duet::UrdfDescription::from_string(with_inside(nested("gazebo", 20))).has_value());

  // Exactly at the bound (<robot> is level 1), and one past it.
  const int inner = duet::max_urdf_element_depth - 1;
  CHECK(duet::UrdfDescription::from_string(with_inside(nested("g", inner))).has_value());
  const auto one_past = duet::UrdfDescription::from_string(with_inside(nested("g", inner + 1)));
  REQUIRE_FALSE(one_past);
  CHECK(one_past.error().code == duet::ModelErrorCode::too_deep);
  // Counted as TinyXML counts: "</x>" in a declaration's quoted value or in a
  // comment closes nothing, so <x> keeps its level…
  const auto fake_close = duet::UrdfDescription::from_string(
      with_inside(R"(<x><?xml version="</x>" encoding='</x>'?><!-- </x> -->)" + nested("g", inner) + "</x>"));
  REQUIRE_FALSE(fake_close);
  CHECK(fake_close.error().code == duet::ModelErrorCode::too_deep);
  // TinyXML reads "&#x</x>x1;" as one character (its entity parser jumps to
  // the ';'), so those "</x>" close nothing either: 70 levels of <x>.
  std::string entities;
  for (int k = 0; k < 70; ++k) entities += "<x>&#x</x>x1;";
  const auto entity_close = duet::UrdfDescription::from_string(with_inside(entities));
  REQUIRE_FALSE(entity_close);
  CHECK(entity_close.error().code == duet::ModelErrorCode::too_deep);
  // …and a "<g" inside an instruction opens nothing.
  CHECK(duet::UrdfDescription::from_string(with_inside("<?pi <g <g <g ?>" + nested("g", inner))).has_value());
}

namespace {

/// The deepest element TinyXML built (its tree is kept up to an error).
int tinyxml_depth(const TiXmlNode* node) {
  int deepest = 0;
  for (const TiXmlNode* child = node->FirstChild(); child != nullptr; child = child->NextSibling())
    if (child->ToElement() != nullptr) deepest = std::max(deepest, 1 + tinyxml_depth(child));
  return deepest;
}

}  // namespace

TEST_CASE("The nesting pre-scan never counts less than TinyXML parses", "[urdf][errors][hostile]") {
  // Differential, against TinyXML itself: random texts made of the pieces
  // that change how TinyXML reads what follows (comments, CDATA,
  // instructions, declarations, quotes, entities, empty and closing tags).
  // Where TinyXML builds elements d deep, the scan bounded at d - 1 refuses.
  // Where TinyXML parses without error, the scan bounded at d accepts
  // (nothing valid is refused for depth it does not have).
  std::mt19937_64 rng(duet::test::seed());
  const std::vector<std::string> pieces = {
      "<a>", "<a>", "<a>", "</a>", "<b c=\"", "<b c='", "\"", "'", ">", "/>", "<e/>", "<!--", "-->",
      "<![CDATA[", "]]>", "<?pi ", "?>", "<?xml version=\"", "<?xml encoding='", " ", "&#x", "x1;", "&#",
      "#9;", "&amp;", "=", "<!DOCTYPE ", "text", "</", "\n"};
  std::uniform_int_distribution<std::size_t> pick(0, pieces.size() - 1);
  std::uniform_int_distribution<int> length(1, 60);
  int deep_enough = 0;
  for (int sample = 0; sample < 20000; ++sample) {
    std::string text = "<r>";
    for (int k = length(rng); k > 0; --k) text += pieces[pick(rng)];
    TiXmlDocument document;
    document.Parse(text.c_str(), nullptr, TIXML_ENCODING_UTF8);
    const int depth = tinyxml_depth(&document);
    CAPTURE(text, depth, document.Error());
    if (depth >= 2) {
      ++deep_enough;
      const auto refused = duet::detail::check_xml_shape(text, "r", depth - 1);
      REQUIRE_FALSE(refused);
      REQUIRE(refused.error().code == duet::ModelErrorCode::too_deep);
    }
    if (!document.Error()) REQUIRE(duet::detail::check_xml_shape(text, "r", depth).has_value());
  }
  CHECK(deep_enough > 5000);
}

TEST_CASE("Texts and files larger than the loader's bound are refused without being parsed", "[urdf][errors][hostile]") {
  // 17 MiB of comment: well-formed, but no robot description is that large.
  const std::string huge = with_inside("<!--" + std::string(17u << 20, ' ') + "-->");
  const auto text = duet::UrdfDescription::from_string(huge, "huge.urdf");
  REQUIRE_FALSE(text);
  CHECK(text.error().code == duet::ModelErrorCode::too_large);
  CHECK_THAT(text.error().what(), Catch::Contains("huge.urdf") && Catch::Contains("MiB"));

  const auto path = std::filesystem::temp_directory_path() / "duet_test_huge.urdf";
  {
    std::ofstream out(path, std::ios::binary);
    out << huge;
  }
  const auto file = duet::UrdfDescription::from_file(path);
  std::filesystem::remove(path);
  REQUIRE_FALSE(file);
  CHECK(file.error().code == duet::ModelErrorCode::too_large);
  CHECK(file.error().file == path.string());

  // A "file" that never ends is read only up to the bound.
  const auto endless = duet::UrdfDescription::from_file("/dev/zero");
  REQUIRE_FALSE(endless);
  CHECK(endless.error().code == duet::ModelErrorCode::too_large);
}

TEST_CASE("Checks scale linearly: huge joint counts are refused at once and large ones load", "[urdf][errors][hostile]") {
  // Today's cycle check walked up from every link (8 000 joints took 5-7 s,
  // 32 000 did not finish in 120 s). The CTest timeout catches a relapse;
  // the times are printed, not asserted.
  auto start = std::chrono::steady_clock::now();
  const auto huge = duet::UrdfDescription::from_string(long_chain(32000, false), "huge.urdf");
  REQUIRE_FALSE(huge);
  CHECK(huge.error().code == duet::ModelErrorCode::too_large);
  CHECK_THAT(huge.error().message, Catch::Contains("10000 links"));
  std::cerr << "32 000-joint chain refused in " << seconds_since(start) << " s\n";

  // 8 000 joints, as in the issue: the chain loads, and the same chain
  // closed into a cycle is refused.
  const int joints = 8000;
  static_assert(joints < duet::max_urdf_joints);
  start = std::chrono::steady_clock::now();
  const auto chain_robot = duet::UrdfDescription::from_string(long_chain(joints, false), "long.urdf");
  REQUIRE(chain_robot);
  const auto chain = chain_robot->chain("l0", "l" + std::to_string(joints));
  REQUIRE(chain);
  CHECK(chain->dofs() == joints);
  std::cerr << joints << "-joint chain loaded and extracted in " << seconds_since(start) << " s\n";

  start = std::chrono::steady_clock::now();
  const auto cycle = duet::UrdfDescription::from_string(long_chain(joints, true), "cycle.urdf");
  REQUIRE_FALSE(cycle);
  CHECK(cycle.error().code == duet::ModelErrorCode::not_urdf);
  CHECK_THAT(cycle.error().message, Catch::Contains("cycle"));
  std::cerr << joints << "-joint cycle refused in " << seconds_since(start) << " s\n";
}

TEST_CASE("Mimic joints are refused in a chain and not treated as independent", "[urdf][errors]") {
  const std::string mimic =
      replace(kValid, R"(<limit velocity="2.0" effort="5"/>)",
              R"(<limit velocity="2.0" effort="5"/>
    <mimic joint="shoulder" multiplier="2" offset="0.1"/>)");
  const auto e = chain_error(mimic);
  CHECK(e.code == duet::ModelErrorCode::unsupported_mimic);
  CHECK(e.file == "bad.urdf");
  CHECK_THAT(e.element, Catch::Contains("joint 'elbow'") && Catch::Contains("line 12"));
  CHECK_THAT(e.message, Catch::Contains("'shoulder'"));
  // The rest of the description is still usable: the chain above the mimic joint.
  auto description = duet::UrdfDescription::from_string(mimic, "bad.urdf");
  REQUIRE(description);
  CHECK(description->chain("base", "upper").has_value());
}
