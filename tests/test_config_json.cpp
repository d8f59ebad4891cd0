// The lab's configuration file: the example file loads with the numbers
// written in it (and the robot it names loads), "{}" is exactly the structs'
// defaults, a randomised config written as JSON here (with nlohmann, the
// expected values and rotations written out independently of the parser)
// reads back field by field, and every kind of mistake is a typed error
// naming the JSON pointer of the key at fault. The parser never throws.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <expected>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <duet/collision/collision_data.hpp>
#include <duet/collision/collision_model.hpp>
#include <duet/collision/distance.hpp>
#include <duet/config/controller_json.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/dual_arm.hpp>

#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {

using Config = duet::ControllerConfig<std::chrono::steady_clock>;
using Json = nlohmann::json;
using ns = std::chrono::nanoseconds;
using duet::ConfigErrorCode;

std::filesystem::path example_file() { return std::string(DUET_ROBOTS_DIR) + "/../config/dual_arm_gen3.json"; }

/// URDF's rpy written out (fixed axes: R = Rz(y) Ry(p) Rx(r)), not through
/// Eigen's AngleAxis as the parser does.
Eigen::Matrix3d rpy_matrix(double r, double p, double y) {
  const double cr = std::cos(r), sr = std::sin(r), cp = std::cos(p), sp = std::sin(p), cy = std::cos(y),
               sy = std::sin(y);
  Eigen::Matrix3d R;
  R << cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,  //
      sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,   //
      -sp, cp * sr, cp * cr;
  return R;
}

double max_difference(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return (a.matrix() - b.matrix()).cwiseAbs().maxCoeff();
}

void check_mapping(const duet::TeleopMappingConfig& got, const duet::TeleopMappingConfig& want, double pose_tolerance) {
  CHECK(max_difference(got.root_T_vr_world, want.root_T_vr_world) <= pose_tolerance);
  CHECK(got.translation_scale == want.translation_scale);
  CHECK(got.mode == want.mode);
  CHECK(max_difference(got.hand_T_tool, want.hand_T_tool) <= pose_tolerance);
}

/// Every field of the controller config, exactly (poses to a tolerance:
/// the parser's rotation and the closed form round differently).
void check_same(const Config& got, const Config& want, double pose_tolerance = 0.0) {
  CHECK(got.period_s == want.period_s);
  CHECK(got.operator_delay == want.operator_delay);
  CHECK(got.operator_max_gap == want.operator_max_gap);
  CHECK(got.dead_man == want.dead_man);

  CHECK(got.fsm.heartbeat_timeout == want.fsm.heartbeat_timeout);
  CHECK(got.fsm.max_robot_state_age == want.fsm.max_robot_state_age);
  CHECK(got.fsm.max_stamp_ahead == want.fsm.max_stamp_ahead);
  CHECK(got.fsm.max_heartbeat_delay == want.fsm.max_heartbeat_delay);
  CHECK(got.fsm.reset_required_after_safe_stop == want.fsm.reset_required_after_safe_stop);

  CHECK(got.enabling_device.middle_engage == want.enabling_device.middle_engage);
  CHECK(got.enabling_device.middle_release == want.enabling_device.middle_release);
  CHECK(got.enabling_device.panic_engage == want.enabling_device.panic_engage);
  CHECK(got.enabling_device.panic_release == want.enabling_device.panic_release);

  CHECK(got.validation.max_linear_speed == want.validation.max_linear_speed);
  CHECK(got.validation.max_angular_speed == want.validation.max_angular_speed);
  CHECK(got.validation.max_gap == want.validation.max_gap);
  CHECK(got.validation.max_stamp_ahead == want.validation.max_stamp_ahead);
  CHECK(got.validation.max_stamp_delay == want.validation.max_stamp_delay);

  check_mapping(got.left_mapping, want.left_mapping, pose_tolerance);
  check_mapping(got.right_mapping, want.right_mapping, pose_tolerance);

  const duet::ResolvedRateConfig& r = got.resolved_rate;
  const duet::ResolvedRateConfig& w = want.resolved_rate;
  CHECK(r.linear_gain == w.linear_gain);
  CHECK(r.angular_gain == w.angular_gain);
  CHECK(r.max_linear_speed == w.max_linear_speed);
  CHECK(r.max_angular_speed == w.max_angular_speed);
  CHECK(r.damping == w.damping);
  CHECK(r.manipulability_threshold == w.manipulability_threshold);
  CHECK(r.max_singularity_damping == w.max_singularity_damping);
  CHECK(r.limit_influence_distance == w.limit_influence_distance);
  CHECK(r.limit_stop_distance == w.limit_stop_distance);
  CHECK(r.limit_damper_gain == w.limit_damper_gain);
  CHECK(r.velocity_scale == w.velocity_scale);
  CHECK(r.characteristic_length == w.characteristic_length);

  CHECK(got.collision.influence_distance == want.collision.influence_distance);
  CHECK(got.collision.stop_distance == want.collision.stop_distance);
  CHECK(got.collision.damper_gain == want.collision.damper_gain);
  CHECK(got.collision.minimum_distance == want.collision.minimum_distance);
  CHECK(got.collision.sweeps == want.collision.sweeps);

  CHECK(got.limiter.speed_cap == want.limiter.speed_cap);
  CHECK(got.limiter.default_acceleration == want.limiter.default_acceleration);
  CHECK(got.limiter.jerk == want.limiter.jerk);

  CHECK(got.tool_speed_cap.enabled == want.tool_speed_cap.enabled);
  CHECK(got.tool_speed_cap.max_linear_speed == want.tool_speed_cap.max_linear_speed);
  CHECK(got.tool_speed_cap.max_angular_speed == want.tool_speed_cap.max_angular_speed);

  CHECK(got.gripper.mode == want.gripper.mode);
  CHECK(got.gripper.close_above == want.gripper.close_above);
  CHECK(got.gripper.open_below == want.gripper.open_below);

  CHECK(got.max_tracking_error == want.max_tracking_error);
  CHECK(got.monitor_relative_tolerance == want.monitor_relative_tolerance);
  CHECK(got.monitor_absolute_tolerance == want.monitor_absolute_tolerance);
}

void check_same(const duet::Obstacle& got, const duet::Obstacle& want, double pose_tolerance) {
  CHECK(got.name == want.name);
  CHECK(got.shape.type == want.shape.type);
  CHECK(got.shape.radius == want.shape.radius);
  CHECK(got.shape.length == want.shape.length);
  CHECK(got.shape.box_size == want.shape.box_size);
  CHECK(max_difference(got.root_T_shape, want.root_T_shape) <= pose_tolerance);
}

duet::ConfigError error_of(const std::string& text) {
  INFO(text);
  const auto parsed = duet::parse_lab_config(text);
  REQUIRE_FALSE(parsed.has_value());
  return parsed.error();
}

void check_error(const std::string& text, const std::string& key, ConfigErrorCode code) {
  INFO(text);
  const duet::ConfigError error = error_of(text);
  INFO(error.what());
  CHECK(error.key == key);
  CHECK(error.code == code);
  CHECK_FALSE(error.message.empty());
}

double ms_of(ns d) { return static_cast<double>(d.count()) / 1e6; }

/// A random valid config as JSON and as the values it must read back as.
/// Each field is written with probability 3/4, else left out (the default
/// stays); the ranges are chosen so that any mix with the defaults is valid.
std::pair<Json, duet::LabConfig> random_config(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const auto uniform = [&](double lo, double hi) { return lo + (hi - lo) * unit(rng); };
  const auto duration = [&](std::int64_t lo, std::int64_t hi) {
    return ns(std::uniform_int_distribution<std::int64_t>(lo, hi)(rng));
  };
  std::bernoulli_distribution coin(0.5), write(0.75);
  const auto maybe = [&] { return write(rng); };
  constexpr std::int64_t ms = 1'000'000;

  Json j = Json::object();
  duet::LabConfig want;
  Config& c = want.controller;

  if (maybe()) j["period_s"] = c.period_s = uniform(1e-4, 1e-2);
  if (maybe()) j["operator_delay_ms"] = ms_of(c.operator_delay = duration(ms, 100 * ms));
  if (maybe()) j["operator_max_gap_ms"] = ms_of(c.operator_max_gap = duration(ms, 1000 * ms));
  if (maybe()) {
    c.dead_man = coin(rng) ? duet::DeadManMode::shared : duet::DeadManMode::per_arm;
    j["dead_man"] = c.dead_man == duet::DeadManMode::shared ? "shared" : "per_arm";
  }

  // max_stamp_ahead and max_heartbeat_delay at most heartbeat_timeout (≥ 100 ms).
  if (maybe()) j["fsm"]["heartbeat_timeout_ms"] = ms_of(c.fsm.heartbeat_timeout = duration(100 * ms, 1000 * ms));
  if (maybe()) j["fsm"]["max_robot_state_age_ms"] = ms_of(c.fsm.max_robot_state_age = duration(1, 1000 * ms));
  if (maybe()) j["fsm"]["max_stamp_ahead_ms"] = ms_of(c.fsm.max_stamp_ahead = duration(0, 100 * ms));
  if (maybe()) j["fsm"]["max_heartbeat_delay_ms"] = ms_of(c.fsm.max_heartbeat_delay = duration(1, 100 * ms));
  if (maybe()) j["fsm"]["reset_required_after_safe_stop"] = c.fsm.reset_required_after_safe_stop = coin(rng);

  // In order, across the defaults 0.4 < 0.6 < 0.85 < 0.95 too.
  if (maybe()) j["enabling_device"]["middle_release"] = c.enabling_device.middle_release = uniform(0.01, 0.39);
  if (maybe()) j["enabling_device"]["middle_engage"] = c.enabling_device.middle_engage = uniform(0.41, 0.84);
  if (maybe()) j["enabling_device"]["panic_release"] = c.enabling_device.panic_release = uniform(0.851, 0.949);
  if (maybe()) j["enabling_device"]["panic_engage"] = c.enabling_device.panic_engage = uniform(0.951, 0.999);

  if (maybe()) j["validation"]["max_linear_speed"] = c.validation.max_linear_speed = uniform(0.1, 100.0);
  if (maybe()) j["validation"]["max_angular_speed"] = c.validation.max_angular_speed = uniform(0.1, 100.0);
  if (maybe()) j["validation"]["max_gap_ms"] = ms_of(c.validation.max_gap = duration(100 * ms, 1000 * ms));
  if (maybe()) j["validation"]["max_stamp_ahead_ms"] = ms_of(c.validation.max_stamp_ahead = duration(0, 100 * ms));
  if (maybe()) j["validation"]["max_stamp_delay_ms"] = ms_of(c.validation.max_stamp_delay = duration(1, 1000 * ms));

  const auto pose = [&](Json& out, Eigen::Isometry3d& T) {
    out = Json::object();
    if (maybe()) {
      const Eigen::Vector3d p(uniform(-3, 3), uniform(-3, 3), uniform(-3, 3));
      out["xyz"] = {p.x(), p.y(), p.z()};
      T.translation() = p;
    }
    if (maybe()) {
      const double pi = std::numbers::pi;
      const double r = uniform(-pi, pi), p = uniform(-pi / 2, pi / 2), y = uniform(-pi, pi);
      out["rpy"] = {r, p, y};
      T.linear() = rpy_matrix(r, p, y);
    }
  };
  for (const char* arm : {"left_mapping", "right_mapping"}) {
    duet::TeleopMappingConfig& m = std::string(arm) == "left_mapping" ? c.left_mapping : c.right_mapping;
    if (maybe()) pose(j[arm]["root_T_vr_world"], m.root_T_vr_world);
    if (maybe()) j[arm]["translation_scale"] = m.translation_scale = uniform(0.1, 10.0);
    if (maybe()) {
      m.mode = coin(rng) ? duet::MappingMode::absolute : duet::MappingMode::relative;
      j[arm]["mode"] = m.mode == duet::MappingMode::absolute ? "absolute" : "relative";
    }
    if (maybe()) pose(j[arm]["hand_T_tool"], m.hand_T_tool);
  }

  duet::ResolvedRateConfig& r = c.resolved_rate;
  Json& jr = j["resolved_rate"];
  jr = Json::object();
  if (maybe()) jr["linear_gain"] = r.linear_gain = uniform(0.0, 10.0);
  if (maybe()) jr["angular_gain"] = r.angular_gain = uniform(0.0, 10.0);
  if (maybe()) jr["max_linear_speed"] = r.max_linear_speed = uniform(0.01, 5.0);
  if (maybe()) jr["max_angular_speed"] = r.max_angular_speed = uniform(0.01, 5.0);
  if (maybe()) jr["damping"] = r.damping = uniform(1e-8, 1e-2);
  if (maybe()) jr["manipulability_threshold"] = r.manipulability_threshold = uniform(0.0, 0.1);
  if (maybe()) jr["max_singularity_damping"] = r.max_singularity_damping = uniform(0.0, 0.1);
  if (maybe()) jr["limit_influence_distance"] = r.limit_influence_distance = uniform(0.11, 1.0);  // > ps + 1e-9
  if (maybe()) jr["limit_stop_distance"] = r.limit_stop_distance = uniform(0.0, 0.1);
  if (maybe()) jr["limit_damper_gain"] = r.limit_damper_gain = uniform(0.0, 5.0);
  if (maybe()) jr["velocity_scale"] = r.velocity_scale = uniform(0.1, 1.0);
  if (maybe()) jr["characteristic_length"] = r.characteristic_length = uniform(0.01, 1.0);

  // 0 < minimum < stop < influence, across the defaults 0.015 < 0.03 < 0.12 too.
  if (maybe()) j["collision"]["minimum_distance"] = c.collision.minimum_distance = uniform(0.001, 0.0149);
  if (maybe()) j["collision"]["stop_distance"] = c.collision.stop_distance = uniform(0.016, 0.1);
  if (maybe()) j["collision"]["influence_distance"] = c.collision.influence_distance = uniform(0.121, 0.5);
  if (maybe()) j["collision"]["damper_gain"] = c.collision.damper_gain = uniform(0.0, 2.0);
  if (maybe()) j["collision"]["sweeps"] = c.collision.sweeps = std::uniform_int_distribution<int>(1, 100)(rng);

  if (maybe()) j["limiter"]["speed_cap"] = c.limiter.speed_cap = uniform(0.1, 5.0);
  if (maybe()) {
    if (coin(rng)) j["limiter"]["default_acceleration"] = *(c.limiter.default_acceleration = uniform(1.0, 20.0));
    else j["limiter"]["default_acceleration"] = nullptr;  // explicitly none
  }
  if (maybe()) j["limiter"]["jerk"] = c.limiter.jerk = uniform(10.0, 1000.0);

  if (maybe()) j["tool_speed_cap"]["enabled"] = c.tool_speed_cap.enabled = coin(rng);
  if (maybe()) j["tool_speed_cap"]["max_linear_speed"] = c.tool_speed_cap.max_linear_speed = uniform(0.0, 2.0);
  if (maybe()) j["tool_speed_cap"]["max_angular_speed"] = c.tool_speed_cap.max_angular_speed = uniform(0.0, 2.0);

  if (maybe()) {
    c.gripper.mode = coin(rng) ? duet::GripperMode::position : duet::GripperMode::binary;
    j["gripper"]["mode"] = c.gripper.mode == duet::GripperMode::position ? "position" : "binary";
  }
  if (maybe()) j["gripper"]["close_above"] = c.gripper.close_above = uniform(0.61, 0.95);
  if (maybe()) j["gripper"]["open_below"] = c.gripper.open_below = uniform(0.05, 0.39);

  if (maybe()) j["max_tracking_error"] = c.max_tracking_error = uniform(0.01, 1.0);
  if (maybe()) j["monitor_relative_tolerance"] = c.monitor_relative_tolerance = uniform(0.0, 1e-3);
  if (maybe()) j["monitor_absolute_tolerance"] = c.monitor_absolute_tolerance = uniform(0.0, 1e-6);

  if (maybe()) {
    j["obstacles"] = Json::array();
    const int count = std::uniform_int_distribution<int>(0, 5)(rng);
    for (int i = 0; i < count; ++i) {
      Json o = Json::object();
      duet::Obstacle want_o;
      want_o.name = "obstacle " + std::to_string(i);
      want_o.root_T_shape = Eigen::Isometry3d::Identity();
      o["name"] = want_o.name;
      switch (std::uniform_int_distribution<int>(0, 3)(rng)) {
        case 0:
          o["type"] = "box";
          want_o.shape.type = duet::ShapeType::box;
          want_o.shape.box_size = {uniform(0.01, 2), uniform(0.01, 2), uniform(0.01, 2)};
          o["size"] = {want_o.shape.box_size.x(), want_o.shape.box_size.y(), want_o.shape.box_size.z()};
          if (maybe()) pose(o["pose"], want_o.root_T_shape);
          break;
        case 1:
          o["type"] = "sphere";
          want_o.shape.type = duet::ShapeType::sphere;
          o["radius"] = want_o.shape.radius = uniform(0.01, 1);
          if (maybe()) pose(o["pose"], want_o.root_T_shape);
          break;
        case 2:
          o["type"] = "capsule";
          want_o.shape.type = duet::ShapeType::capsule;
          o["radius"] = want_o.shape.radius = uniform(0.01, 1);
          o["length"] = want_o.shape.length = uniform(0.01, 2);
          if (maybe()) pose(o["pose"], want_o.root_T_shape);
          break;
        default: {
          o["type"] = "plane";
          const Eigen::Vector3d n(uniform(-1, 1), uniform(-1, 1), uniform(0.1, 1));
          const double offset = uniform(-2, 2);
          o["normal"] = {n.x(), n.y(), n.z()};
          o["offset"] = offset;
          if (coin(rng)) {
            const double half = uniform(0.5, 20), thickness = uniform(0.01, 2);
            o["half_extent"] = half;
            o["thickness"] = thickness;
            want_o = duet::Obstacle::plane(want_o.name, n, offset, half, thickness);
          } else {
            want_o = duet::Obstacle::plane(want_o.name, n, offset);
          }
        }
      }
      j["obstacles"].push_back(o);
      want.obstacles.push_back(want_o);
    }
  }
  return {j, want};
}

}  // namespace

TEST_CASE("Config file: the example loads with the numbers written in it, and names a loadable robot",
          "[config]") {
  const auto loaded = duet::load_lab_config(example_file());
  INFO((loaded ? std::string() : loaded.error().what()));
  REQUIRE(loaded.has_value());
  const duet::LabConfig& lab = *loaded;
  const Config& c = lab.controller;

  // A sample of the numbers as written in the file.
  CHECK(c.period_s == 0.001);
  CHECK(c.operator_delay == std::chrono::milliseconds(25));
  CHECK(c.fsm.heartbeat_timeout == std::chrono::milliseconds(100));
  CHECK(c.fsm.max_robot_state_age == std::chrono::milliseconds(50));
  CHECK(c.fsm.reset_required_after_safe_stop == false);
  CHECK(c.fsm.engage_hold == std::chrono::milliseconds(100));
  CHECK(c.dead_man == duet::DeadManMode::per_arm);
  CHECK(c.enabling_device.panic_engage == 0.95);
  CHECK(c.validation.max_linear_speed == 4.5);
  CHECK(c.left_mapping.mode == duet::MappingMode::relative);
  CHECK(c.resolved_rate.damping == 1e-5);
  CHECK(c.collision.stop_distance == 0.03);
  CHECK(c.collision.sweeps == 30);
  CHECK(c.limiter.jerk == 200.0);
  CHECK_FALSE(c.limiter.default_acceleration.has_value());
  CHECK(c.tool_speed_cap.max_linear_speed == 0.25);
  CHECK(c.gripper.mode == duet::GripperMode::binary);
  CHECK(c.max_tracking_error == 0.1);
  // The example is the defaults, every field of them.
  check_same(c, Config{});

  // The robot: paths resolved against the file's directory, link names that
  // make both arms' chains and the SRDF readable.
  const std::filesystem::path robots = DUET_ROBOTS_DIR;
  CHECK(std::filesystem::equivalent(lab.robot.urdf, robots / "dual_arm.urdf"));
  CHECK(std::filesystem::equivalent(lab.robot.srdf, robots / "dual_arm.srdf"));
  CHECK(lab.robot.left_base == "left_base_link");
  CHECK(lab.robot.left_tool == "left_tool_frame");
  CHECK(lab.robot.right_base == "right_base_link");
  CHECK(lab.robot.right_tool == "right_tool_frame");
  const auto description = duet::UrdfDescription::from_file(lab.robot.urdf);
  REQUIRE(description.has_value());
  const auto robot = duet::load_dual_arm<7>(*description, lab.robot.left_base, lab.robot.left_tool,
                                            lab.robot.right_base, lab.robot.right_tool);
  INFO((robot ? std::string() : robot.error().what()));
  REQUIRE(robot.has_value());
  const auto allowed = duet::AllowedCollisions::from_srdf(lab.robot.srdf);
  REQUIRE(allowed.has_value());

  // The table: a 0.8 × 1.2 × 0.05 m box, axis-aligned, its top at z = 0.75 m
  // and its near edge at x = 0.35 m; the floor: the plane z = 0.
  REQUIRE(lab.obstacles.size() == 2);
  const duet::Obstacle& table = lab.obstacles[0];
  CHECK(table.name == "table");
  CHECK(table.shape.type == duet::ShapeType::box);
  CHECK(table.shape.box_size.isApprox(Eigen::Vector3d(0.8, 1.2, 0.05)));
  CHECK(table.root_T_shape.linear().isApprox(Eigen::Matrix3d::Identity()));
  CHECK(table.root_T_shape.translation().z() + table.shape.box_size.z() / 2 == Approx(0.75));
  CHECK(table.root_T_shape.translation().x() - table.shape.box_size.x() / 2 == Approx(0.35));
  CHECK(table.root_T_shape.translation().y() == 0.0);
  check_same(lab.obstacles[1], duet::Obstacle::plane("floor", Eigen::Vector3d::UnitZ(), 0.0), 0.0);
  // The arms' bases are above the table top.
  CHECK(robot->root_T_left_base.translation().z() > 0.75);
  CHECK(robot->root_T_right_base.translation().z() > 0.75);

  // The collision model takes the obstacles as they are, and at the zero
  // configuration no part of either arm touches the table or the floor.
  const auto model = duet::CollisionModel::build(*description, *robot, *allowed, lab.obstacles);
  INFO((model ? std::string() : model.error().what()));
  REQUIRE(model.has_value());
  CHECK(model->obstacle_count() == 2);
  auto data = duet::CollisionData::create(*model, 10.0);
  REQUIRE(data.has_value());
  duet::KinematicsData<7> left(robot->left), right(robot->right);
  duet::forward_kinematics(robot->left, left, Eigen::Matrix<double, 7, 1>::Zero());
  duet::update_link_frames(robot->left, left);
  duet::forward_kinematics(robot->right, right, Eigen::Matrix<double, 7, 1>::Zero());
  duet::update_link_frames(robot->right, right);
  duet::place_geometries(*model, *data, *robot, left, right);
  static_cast<void>(duet::compute_distances(*model, *data));  // the pairs say what is near
  double closest = std::numeric_limits<double>::infinity();
  int environment_pairs = 0;
  for (std::size_t p = 0; p < model->pairs().size(); ++p) {
    if (!model->is_environment_pair(model->pairs()[p])) continue;
    ++environment_pairs;
    INFO(model->describe(model->pairs()[p]));
    CHECK_FALSE(data->pairs[p].collides());
    closest = std::min(closest, data->pairs[p].distance);
  }
  CHECK(environment_pairs > 0);
  WARN("closest arm-to-environment distance at q = 0: " << closest << " m");
}

TEST_CASE("Config file: an empty object is exactly the structs' defaults", "[config]") {
  const auto parsed = duet::parse_lab_config("{}");
  REQUIRE(parsed.has_value());
  check_same(parsed->controller, Config{});
  CHECK(parsed->obstacles.empty());
  CHECK(parsed->robot.urdf.empty());
  CHECK(parsed->robot.srdf.empty());
  CHECK(parsed->robot.left_base.empty());
  CHECK(parsed->robot.left_tool.empty());
  CHECK(parsed->robot.right_base.empty());
  CHECK(parsed->robot.right_tool.empty());
  // Empty sections, an empty pose and an empty obstacle list too.
  const auto sections = duet::parse_lab_config(
      R"({"fsm": {}, "enabling_device": {}, "validation": {}, "left_mapping": {"root_T_vr_world": {}},
          "right_mapping": {}, "resolved_rate": {}, "collision": {}, "limiter": {}, "tool_speed_cap": {},
          "gripper": {}, "robot": {}, "obstacles": []})");
  REQUIRE(sections.has_value());
  check_same(sections->controller, Config{});
}

TEST_CASE("Config file: a random config round-trips field by field", "[config]") {
  std::mt19937_64 rng(duet::test::seed());
  for (int trial = 0; trial < 300; ++trial) {
    auto [json, want] = random_config(rng);
    const std::string text = trial % 2 == 0 ? json.dump() : json.dump(2);
    INFO("trial " << trial << ": " << text);
    const auto parsed = duet::parse_lab_config(text);
    INFO((parsed ? std::string() : parsed.error().what()));
    REQUIRE(parsed.has_value());
    check_same(parsed->controller, want.controller, 1e-12);
    REQUIRE(parsed->obstacles.size() == want.obstacles.size());
    for (std::size_t i = 0; i < want.obstacles.size(); ++i) check_same(parsed->obstacles[i], want.obstacles[i], 1e-12);
  }
}

TEST_CASE("Config file: robot paths are resolved against the file's directory, link names are not", "[config]") {
  const std::string text = R"({"robot": {"urdf": "../robots/a.urdf", "srdf": "/abs/b.srdf",
      "left_base": "lb", "left_tool": "lt", "right_base": "rb", "right_tool": "rt"}})";
  const auto resolved = duet::parse_lab_config(text, "/lab/config");
  REQUIRE(resolved.has_value());
  CHECK(resolved->robot.urdf == "/lab/robots/a.urdf");
  CHECK(resolved->robot.srdf == "/abs/b.srdf");
  CHECK(resolved->robot.left_base == "lb");
  CHECK(resolved->robot.left_tool == "lt");
  CHECK(resolved->robot.right_base == "rb");
  CHECK(resolved->robot.right_tool == "rt");
  const auto as_written = duet::parse_lab_config(text);  // no base directory: as written
  REQUIRE(as_written.has_value());
  CHECK(as_written->robot.urdf == "../robots/a.urdf");
}

TEST_CASE("Config file: unknown and duplicate keys are errors naming them", "[config][errors]") {
  check_error(R"({"period": 0.001})", "/period", ConfigErrorCode::unknown_key);
  check_error(R"({"fsm": {"heartbeat_timeout": 100}})", "/fsm/heartbeat_timeout", ConfigErrorCode::unknown_key);
  check_error(R"({"limiter": {"jerk": 200, "jerk_max": 300}})", "/limiter/jerk_max", ConfigErrorCode::unknown_key);
  check_error(R"({"left_mapping": {"root_T_vr_world": {"xyz": [0, 0, 0], "quat": [1, 0, 0, 0]}}})",
              "/left_mapping/root_T_vr_world/quat", ConfigErrorCode::unknown_key);
  check_error(R"({"obstacles": [{"type": "sphere", "radius": 0.1}, {"type": "box", "size": [1, 1, 1], "radius": 1}]})",
              "/obstacles/1/radius", ConfigErrorCode::unknown_key);
  check_error(R"({"robot": {"urdf_file": "a.urdf"}})", "/robot/urdf_file", ConfigErrorCode::unknown_key);
  // JSON pointer escapes: '~' is ~0, '/' is ~1.
  check_error(R"({"a/b~c": 1})", "/a~1b~0c", ConfigErrorCode::unknown_key);
  // The first of several unknown keys in the file's order.
  check_error(R"({"period_s": 0.001, "zeta": 1, "alpha": 2})", "/zeta", ConfigErrorCode::unknown_key);
  // A key given twice: which one counts is not the lab's intent to guess.
  check_error(R"({"fsm": {"heartbeat_timeout_ms": 100, "heartbeat_timeout_ms": 5000}})",
              "/fsm/heartbeat_timeout_ms", ConfigErrorCode::duplicate_key);
  check_error(R"({"obstacles": [{"type": "sphere", "radius": 0.1}, {"type": "sphere", "radius": 0.1, "radius": 2}]})",
              "/obstacles/1/radius", ConfigErrorCode::duplicate_key);
  check_error(R"({"period_s": 0.001, "period_s": 0.002})", "/period_s", ConfigErrorCode::duplicate_key);
  // The same key in two different objects is fine.
  CHECK(duet::parse_lab_config(R"({"left_mapping": {"mode": "relative"}, "right_mapping": {"mode": "relative"}})"));
}

TEST_CASE("Config file: wrong JSON types are errors naming the key", "[config][errors]") {
  check_error(R"({"limiter": {"jerk": "200"}})", "/limiter/jerk", ConfigErrorCode::wrong_type);
  check_error(R"({"fsm": []})", "/fsm", ConfigErrorCode::wrong_type);
  check_error(R"({"fsm": {"reset_required_after_safe_stop": 1}})", "/fsm/reset_required_after_safe_stop",
              ConfigErrorCode::wrong_type);
  check_error(R"({"tool_speed_cap": {"enabled": "true"}})", "/tool_speed_cap/enabled", ConfigErrorCode::wrong_type);
  check_error(R"({"collision": {"sweeps": 2.5}})", "/collision/sweeps", ConfigErrorCode::wrong_type);
  check_error(R"({"period_s": true})", "/period_s", ConfigErrorCode::wrong_type);
  check_error(R"({"period_s": null})", "/period_s", ConfigErrorCode::wrong_type);
  check_error(R"({"fsm": {"heartbeat_timeout_ms": "100ms"}})", "/fsm/heartbeat_timeout_ms", ConfigErrorCode::wrong_type);
  check_error(R"({"gripper": {"mode": 1}})", "/gripper/mode", ConfigErrorCode::wrong_type);
  check_error(R"({"robot": {"urdf": 3}})", "/robot/urdf", ConfigErrorCode::wrong_type);
  check_error(R"({"obstacles": {"type": "box"}})", "/obstacles", ConfigErrorCode::wrong_type);
  check_error(R"({"obstacles": [3]})", "/obstacles/0", ConfigErrorCode::wrong_type);
  check_error(R"({"limiter": {"default_acceleration": "10"}})", "/limiter/default_acceleration",
              ConfigErrorCode::wrong_type);
  check_error(R"([])", "", ConfigErrorCode::wrong_type);
  check_error(R"(42)", "", ConfigErrorCode::wrong_type);
}

TEST_CASE("Config file: values the components refuse are errors naming the key", "[config][errors]") {
  const auto out_of_range = [](const std::string& text, const std::string& key) {
    check_error(text, key, ConfigErrorCode::invalid_value);
  };
  // DeadManFsm::create (durations keep their _ms suffix in the key).
  out_of_range(R"({"fsm": {"heartbeat_timeout_ms": 0}})", "/fsm/heartbeat_timeout_ms");
  out_of_range(R"({"fsm": {"max_robot_state_age_ms": -5}})", "/fsm/max_robot_state_age_ms");
  out_of_range(R"({"fsm": {"max_heartbeat_delay_ms": 200}})", "/fsm/max_heartbeat_delay_ms");  // > timeout 100
  out_of_range(R"({"fsm": {"max_stamp_ahead_ms": -1}})", "/fsm/max_stamp_ahead_ms");
  out_of_range(R"({"fsm": {"heartbeat_timeout_ms": 1e300}})", "/fsm/heartbeat_timeout_ms");  // no overflow
  // EnablingDevice::create
  out_of_range(R"({"enabling_device": {"middle_engage": 0.3}})", "/enabling_device/middle_engage");
  out_of_range(R"({"enabling_device": {"panic_engage": 1.0}})", "/enabling_device/panic_engage");
  // PoseCommandValidator::create
  out_of_range(R"({"validation": {"max_gap_ms": 5}})", "/validation/max_stamp_ahead_ms");  // ahead 10 > gap 5
  out_of_range(R"({"validation": {"max_linear_speed": 0}})", "/validation/max_linear_speed");
  // TeleopMapping::create
  out_of_range(R"({"left_mapping": {"translation_scale": 0}})", "/left_mapping/translation_scale");
  out_of_range(R"({"right_mapping": {"translation_scale": 101}})", "/right_mapping/translation_scale");
  out_of_range(R"({"right_mapping": {"root_T_vr_world": {"xyz": [2e6, 0, 0]}}})", "/right_mapping/root_T_vr_world");
  // validate(ResolvedRateConfig)
  out_of_range(R"({"resolved_rate": {"damping": 0}})", "/resolved_rate/damping");
  out_of_range(R"({"resolved_rate": {"limit_stop_distance": 0.3}})", "/resolved_rate/limit_influence_distance");
  // SelfCollisionDamper::create's rules: 0 < minimum < stop < influence.
  out_of_range(R"({"collision": {"stop_distance": 0.2}})", "/collision/influence_distance");
  out_of_range(R"({"collision": {"minimum_distance": 0}})", "/collision/minimum_distance");
  out_of_range(R"({"collision": {"sweeps": 0}})", "/collision/sweeps");
  out_of_range(R"({"collision": {"sweeps": 10000000000}})", "/collision/sweeps");
  out_of_range(R"({"collision": {"damper_gain": -0.1}})", "/collision/damper_gain");
  // The limiter, the tool cap, the gripper, the loop.
  out_of_range(R"({"limiter": {"jerk": -1}})", "/limiter/jerk");
  out_of_range(R"({"limiter": {"speed_cap": 0}})", "/limiter/speed_cap");
  out_of_range(R"({"limiter": {"default_acceleration": 0}})", "/limiter/default_acceleration");
  out_of_range(R"({"tool_speed_cap": {"max_linear_speed": -1}})", "/tool_speed_cap/max_linear_speed");
  out_of_range(R"({"gripper": {"open_below": 0.7}})", "/gripper/open_below");  // above close_above 0.6
  out_of_range(R"({"gripper": {"close_above": 1.5}})", "/gripper/close_above");
  out_of_range(R"({"period_s": 2})", "/period_s");
  out_of_range(R"({"period_s": 1e-7})", "/period_s");
  out_of_range(R"({"operator_delay_ms": 0})", "/operator_delay_ms");
  out_of_range(R"({"operator_max_gap_ms": -1})", "/operator_max_gap_ms");
  out_of_range(R"({"max_tracking_error": 0})", "/max_tracking_error");
  out_of_range(R"({"monitor_absolute_tolerance": -1e-9})", "/monitor_absolute_tolerance");

  // The component's own words, after the key.
  const duet::ConfigError error = error_of(R"({"fsm": {"heartbeat_timeout_ms": 0}})");
  CHECK(error.what() == "/fsm/heartbeat_timeout_ms: out of range");
}

TEST_CASE("Config file: bad enum strings, poses and obstacles are errors naming the key", "[config][errors]") {
  const auto bad = [](const std::string& text, const std::string& key) {
    check_error(text, key, ConfigErrorCode::invalid_value);
  };
  bad(R"({"dead_man": "both"})", "/dead_man");
  bad(R"({"left_mapping": {"mode": "Relative"}})", "/left_mapping/mode");
  bad(R"({"gripper": {"mode": "analog"}})", "/gripper/mode");
  CHECK(error_of(R"({"dead_man": "both"})").message.find("per_arm") != std::string::npos);

  // A pose needs exactly three numbers in each of xyz and rpy.
  check_error(R"({"left_mapping": {"root_T_vr_world": {"xyz": [1, 2]}}})", "/left_mapping/root_T_vr_world/xyz",
              ConfigErrorCode::wrong_type);
  check_error(R"({"left_mapping": {"hand_T_tool": {"rpy": [0, 0, 0, 1]}}})", "/left_mapping/hand_T_tool/rpy",
              ConfigErrorCode::wrong_type);
  check_error(R"({"right_mapping": {"hand_T_tool": {"xyz": [0, "1", 0]}}})", "/right_mapping/hand_T_tool/xyz",
              ConfigErrorCode::wrong_type);
  check_error(R"({"right_mapping": {"hand_T_tool": [0, 0, 0]}})", "/right_mapping/hand_T_tool",
              ConfigErrorCode::wrong_type);

  // Obstacles: sizes positive, the keys of their type present.
  bad(R"({"obstacles": [{"name": "t", "type": "box", "size": [0.8, -1.2, 0.05]}]})", "/obstacles/0/size");
  bad(R"({"obstacles": [{"type": "box", "size": [0.8, 1.2, 0]}]})", "/obstacles/0/size");
  bad(R"({"obstacles": [{"type": "sphere", "radius": 0.1}, {"type": "sphere", "radius": -0.1}]})",
      "/obstacles/1/radius");
  bad(R"({"obstacles": [{"type": "capsule", "radius": 0.1, "length": -1}]})", "/obstacles/0/length");
  bad(R"({"obstacles": [{"type": "capsule", "radius": 0.1, "length": 0}]})", "/obstacles/0/length");
  bad(R"({"obstacles": [{"type": "plane", "normal": [0, 0, 0], "offset": 0}]})", "/obstacles/0/normal");
  // Names as CollisionModel::build wants them: non-empty and unique.
  bad(R"({"obstacles": [{"name": "", "type": "sphere", "radius": 0.1}]})", "/obstacles/0/name");
  bad(R"({"obstacles": [{"name": "a", "type": "sphere", "radius": 0.1}, {"name": "a", "type": "sphere", "radius": 0.2}]})",
      "/obstacles/1/name");
  bad(R"({"obstacles": [{"type": "plane", "normal": [0, 0, 1], "offset": 0, "thickness": 0}]})",
      "/obstacles/0/thickness");
  bad(R"({"obstacles": [{"type": "cylinder", "radius": 0.1}]})", "/obstacles/0/type");
  bad(R"({"obstacles": [{"type": "box", "size": [1, 1, 1], "pose": {"xyz": [0, 0, 1e7]}}]})", "/obstacles/0/pose");
  check_error(R"({"obstacles": [{"type": "box", "size": [1, 1]}]})", "/obstacles/0/size", ConfigErrorCode::wrong_type);
  check_error(R"({"obstacles": [{"name": "t", "size": [1, 1, 1]}]})", "/obstacles/0/type",
              ConfigErrorCode::missing_key);
  check_error(R"({"obstacles": [{"type": "box"}]})", "/obstacles/0/size", ConfigErrorCode::missing_key);
  check_error(R"({"obstacles": [{"type": "capsule", "radius": 0.1}]})", "/obstacles/0/length",
              ConfigErrorCode::missing_key);
  check_error(R"({"obstacles": [{"type": "plane", "normal": [0, 0, 1]}]})", "/obstacles/0/offset",
              ConfigErrorCode::missing_key);
  check_error(R"({"obstacles": [{"type": "plane", "normal": [0, 0, 1], "offset": 0, "pose": {}}]})",
              "/obstacles/0/pose", ConfigErrorCode::unknown_key);
}

TEST_CASE("Config file: bad syntax, an unreadable file and a missing file are typed errors", "[config][errors]") {
  // nlohmann's byte position: the count of bytes read, the offending one included.
  const std::string text = "{\"period_s\": 0.001,}";
  const duet::ConfigError syntax = error_of(text);
  CHECK(syntax.code == ConfigErrorCode::syntax);
  CHECK(syntax.key.empty());
  CHECK(syntax.byte == text.find('}') + 1);
  CHECK(syntax.message.find("byte " + std::to_string(text.find('}') + 1)) != std::string::npos);
  CHECK(error_of("").code == ConfigErrorCode::syntax);
  CHECK(error_of("{\"period_s\": 0.001} trailing").code == ConfigErrorCode::syntax);
  CHECK(error_of("{\"period_s\": 0.001 // comment\n}").code == ConfigErrorCode::syntax);  // plain JSON

  // From a file: the error names it.
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "duet_test_config_json";
  std::filesystem::create_directories(dir);
  const std::filesystem::path bad_file = dir / "bad.json";
  {
    std::ofstream out(bad_file);
    out << R"({"fsm": {"heartbeat_timeout_ms": 0}})";
  }
  const auto bad = duet::load_lab_config(bad_file);
  REQUIRE_FALSE(bad.has_value());
  CHECK(bad.error().file == bad_file.string());
  CHECK(bad.error().what() == bad_file.string() + ": /fsm/heartbeat_timeout_ms: out of range");
  {
    std::ofstream out(bad_file);
    out << "{\n  \"period_s\": 0.001\n  \"dead_man\": \"shared\"\n}";
  }
  const auto broken = duet::load_lab_config(bad_file);
  REQUIRE_FALSE(broken.has_value());
  CHECK(broken.error().code == ConfigErrorCode::syntax);
  CHECK(broken.error().file == bad_file.string());
  CHECK(broken.error().byte > 0);
  CHECK(broken.error().what().starts_with(bad_file.string() + ": "));

  const std::filesystem::path missing = dir / "does_not_exist.json";
  const auto none = duet::load_lab_config(missing);
  REQUIRE_FALSE(none.has_value());
  CHECK(none.error().code == ConfigErrorCode::unreadable_file);
  CHECK(none.error().file == missing.string());
  CHECK(none.error().key.empty());
  const auto directory = duet::load_lab_config(dir);
  REQUIRE_FALSE(directory.has_value());
  CHECK(directory.error().code == ConfigErrorCode::unreadable_file);
  std::filesystem::remove_all(dir);
}

TEST_CASE("Config file: mangled files never throw, and each error names a key or a position", "[config][errors]") {
  std::ifstream in(example_file());
  REQUIRE(in);
  const std::string original((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::mt19937_64 rng(duet::test::seed());
  const std::string alphabet = "{}[]\":,0123456789.-eE truefalsnul_abcxyz";
  int errors = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    std::string text = original;
    const int edits = std::uniform_int_distribution<int>(1, 4)(rng);
    for (int e = 0; e < edits; ++e) {
      const std::size_t at = std::uniform_int_distribution<std::size_t>(0, text.size() - 1)(rng);
      const char c = alphabet[std::uniform_int_distribution<std::size_t>(0, alphabet.size() - 1)(rng)];
      switch (std::uniform_int_distribution<int>(0, 2)(rng)) {
        case 0: text[at] = c; break;
        case 1: text.insert(at, 1, c); break;
        default: text.erase(at, 1);
      }
    }
    INFO(text);
    std::optional<std::expected<duet::LabConfig, duet::ConfigError>> parsed;
    REQUIRE_NOTHROW(parsed.emplace(duet::parse_lab_config(text)));
    if (!*parsed) {
      ++errors;
      const duet::ConfigError& error = parsed->error();
      CHECK_FALSE(error.message.empty());
      CHECK((!error.key.empty() || error.code == ConfigErrorCode::syntax || error.code == ConfigErrorCode::wrong_type));
    }
  }
  CHECK(errors > 1000);  // most mangling breaks something
  // Many keys in one object: read in linear time (a quadratic insert took
  // minutes here), and the first of them is the error.
  std::string wide = "{";
  for (int i = 0; i < 200000; ++i) wide += (i ? ",\"k" : "\"k") + std::to_string(i) + "\": 0";
  wide += "}";
  const auto start = std::chrono::steady_clock::now();
  CHECK(error_of(wide).key == "/k0");
  WARN("200 000 keys in one object: "
       << std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() << " s");
  // Deep nesting under a key: refused by type, not by recursion.
  const std::string deep = "{\"fsm\": " + std::string(100000, '[') + std::string(100000, ']') + "}";
  CHECK(error_of(deep).key == "/fsm");
}
