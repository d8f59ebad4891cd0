// Where the reference system's components are and how duet talks to them:
// the "robocomp" object of duet-teleop's configuration file (every key
// optional; the defaults are the reference system's own endpoints), read
// strictly: an unknown key or a wrong type is an error that names it.
#pragma once

#include <cmath>
#include <expected>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "json_section.hpp"

#include "ice/kinova_message.hpp"
#include "ice/vr_message.hpp"

namespace duet::ice {

struct RoboCompConfig {
  // The VR front-end (IceStorm).
  std::string topic_manager = "IceStorm/TopicManager:default -p 9999";  ///< the front-end's TopicManager
  std::string vr_topic = "VRControllerPub";
  std::string subscriber_endpoints = "tcp -h 127.0.0.1";  ///< where duet's subscriber listens
  VrMapping mapping;
  /// Samples are stamped on receipt, at least this far apart (frames the
  /// network delivers together keep a plausible speed); a sender faster than
  /// 1 / this runs its stamps ahead of their arrival, and past the FSM's
  /// max_stamp_ahead they are no heartbeat: the arms stop. [ms]
  double min_stamp_spacing_ms = 5.5;
  /// The latest sendControllers older than this (the front-end stopped sending
  /// them, poses still coming) is no reading of the grips: both arms stop. [ms]
  double controller_timeout_ms = 100.0;
  double haptic_rate_hz = 90.0;    ///< sendHaptics at most this often (the front-end's frame rate) [Hz]
  double haptic_frequency = 0.5;   ///< Haptic.frequency sent while an arm buzzes (Unreal's 0 … 1 scale)
  // The arms (one KinovaArm component each).
  std::string left_arm_proxy = "kinovaarm:tcp -h localhost -p 10006";
  std::string right_arm_proxy = "kinovaarm:tcp -h localhost -p 10005";
  /// Angles in degrees, speeds in rad/s: RoboComp's 2024 C++ Kinova component
  /// (its older Python component takes deg/s). Served arms use the same.
  WireUnits units;
  /// A TJoints.timestamp that does not advance for this long is a frozen
  /// state: a link fault (a timestamp left 0 cannot be checked). [ms]
  double state_frozen_ms = 50.0;
  double call_timeout_ms = 20.0;   ///< a call that takes longer is a link fault
  double retry_after_ms = 500.0;   ///< after a fault, the next attempt no sooner than this
  double link_period_ms = 1.0;     ///< the link's send/poll period [ms]
  double command_stale_ms = 20.0;  ///< a controller command older than this is replaced by zero speeds
  // duet-teleop serving its simulated arms as KinovaArm components.
  std::string left_arm_endpoints = "tcp -h 127.0.0.1 -p 10006";
  std::string right_arm_endpoints = "tcp -h 127.0.0.1 -p 10005";
  std::string arm_identity = "kinovaarm";
  double served_command_timeout_ms = 100.0;  ///< a served arm stops when no command came for this long
};

/// The "robocomp" object (or an empty one) as a RoboCompConfig; the error
/// names the key ("robocomp.call_timeout_ms: not a positive number").
inline std::expected<RoboCompConfig, std::string> parse_robocomp_config(const nlohmann::json& object) {
  RoboCompConfig c;
  if (object.is_null()) return c;
  if (!object.is_object()) return std::unexpected(std::string("robocomp: not an object"));
  const auto text = [&](const char* key, std::string& out) -> std::string {
    if (!object.contains(key)) return {};
    if (!object[key].is_string() || object[key].get<std::string>().empty())
      return std::string("robocomp.") + key + ": not a non-empty string";
    out = object[key].get<std::string>();
    return {};
  };
  // Every time and rate is positive and at most a million (ms or Hz): past
  // that no setting makes sense, and conversions to ints must not overflow.
  const auto positive = [&](const char* key, double& out) -> std::string {
    if (!object.contains(key)) return {};
    if (!object[key].is_number() || !(object[key].get<double>() > 0.0) || !(object[key].get<double>() <= 1e6))
      return std::string("robocomp.") + key + ": not a positive number up to 1e6";
    out = object[key].get<double>();
    return {};
  };
  const auto unit = [&](const char* key, const char* deg, const char* rad, AngleUnit& out) -> std::string {
    if (!object.contains(key)) return {};
    if (object[key] == deg) out = AngleUnit::deg;
    else if (object[key] == rad) out = AngleUnit::rad;
    else return std::string("robocomp.") + key + ": not \"" + deg + "\" or \"" + rad + "\"";
    return {};
  };
  const auto hand = [&](const char* key, EnablingHand& out) -> std::string {
    if (!object.contains(key)) return {};
    const nlohmann::json& v = object[key];
    if (v == "own") out = EnablingHand::own;
    else if (v == "left") out = EnablingHand::left;
    else if (v == "right") out = EnablingHand::right;
    else return std::string("robocomp.") + key + ": not one of \"own\", \"left\", \"right\"";
    return {};
  };
  static constexpr const char* known[] = {
      "topic_manager", "vr_topic", "subscriber_endpoints", "left_arm_enable", "right_arm_enable",
      "max_position_m", "quaternion_norm_tolerance", "min_stamp_spacing_ms", "controller_timeout_ms", "haptic_rate_hz", "haptic_frequency", "left_arm_proxy",
      "right_arm_proxy", "arm_angle_unit", "arm_speed_unit", "state_frozen_ms", "call_timeout_ms", "retry_after_ms", "link_period_ms", "command_stale_ms",
      "left_arm_endpoints", "right_arm_endpoints", "arm_identity", "served_command_timeout_ms"};
  for (const auto& [key, value] : object.items()) {
    bool ok = false;
    for (const char* k : known) ok = ok || key == k;
    if (!ok) return std::unexpected("robocomp." + key + ": unknown key");
  }
  for (const std::string& why :
       {text("topic_manager", c.topic_manager), text("vr_topic", c.vr_topic),
        text("subscriber_endpoints", c.subscriber_endpoints), hand("left_arm_enable", c.mapping.left_arm_enable),
        hand("right_arm_enable", c.mapping.right_arm_enable), positive("max_position_m", c.mapping.max_position_m),
        positive("quaternion_norm_tolerance", c.mapping.quaternion_norm_tolerance),
        positive("min_stamp_spacing_ms", c.min_stamp_spacing_ms),
        positive("controller_timeout_ms", c.controller_timeout_ms), positive("haptic_rate_hz", c.haptic_rate_hz), positive("haptic_frequency", c.haptic_frequency),
        text("left_arm_proxy", c.left_arm_proxy), text("right_arm_proxy", c.right_arm_proxy),
        unit("arm_angle_unit", "deg", "rad", c.units.angles), unit("arm_speed_unit", "deg/s", "rad/s", c.units.speeds),
        positive("state_frozen_ms", c.state_frozen_ms),
        positive("call_timeout_ms", c.call_timeout_ms), positive("retry_after_ms", c.retry_after_ms),
        positive("link_period_ms", c.link_period_ms), positive("command_stale_ms", c.command_stale_ms),
        text("left_arm_endpoints", c.left_arm_endpoints), text("right_arm_endpoints", c.right_arm_endpoints),
        text("arm_identity", c.arm_identity), positive("served_command_timeout_ms", c.served_command_timeout_ms)})
    if (!why.empty()) return std::unexpected(why);
  if (c.command_stale_ms < c.link_period_ms)
    return std::unexpected(std::string("robocomp.command_stale_ms: shorter than link_period_ms"));
  return c;
}

/// A file holding {"robocomp": {…}} (examples/config/robocomp.json).
inline std::expected<RoboCompConfig, std::string> load_robocomp_config(const std::filesystem::path& file) {
  auto section = read_json_section(file, "robocomp");
  if (!section) return std::unexpected(section.error());
  auto config = parse_robocomp_config(*section);
  if (!config) return std::unexpected(file.string() + ": " + config.error());
  return config;
}

}  // namespace duet::ice
