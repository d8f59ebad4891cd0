#pragma once
/// @file
/// The lab's configuration file: everything a lab tunes in the dual-arm
/// teleoperation controller (`ControllerConfig`: rates, timeouts, the
/// mapping, the resolved-rate step, penalties, limits), the obstacles around
/// the robot and the robot's description files, in one JSON file.
///
/// JSON, read with nlohmann/json (`nlohmann_json::nlohmann_json` in CMake;
/// Debian 12's nlohmann-json3-dev, 3.11): header-only like duet, already in
/// Debian, and JSON needs no schema compiler. Only this header needs it; the
/// rest of duet does not, so a consumer that includes it links
/// `nlohmann_json::nlohmann_json` itself.
///
/// The file (every key optional; see examples/config/dual_arm_gen3.json):
///
///     { "robot": {"urdf": "../robots/dual_arm.urdf", "srdf": "…", "left_base": "…",
///                 "left_tool": "…", "right_base": "…", "right_tool": "…"},
///       "period_s": 0.001, "operator_delay_ms": 25, "operator_max_gap_ms": 60,
///       "feed_forward_window_ms": 20,
///       "dead_man": "per_arm" | "shared",
///       "fsm": {"heartbeat_timeout_ms", "max_robot_state_age_ms", "max_stamp_ahead_ms",
///               "max_heartbeat_delay_ms", "reset_required_after_safe_stop", "engage_hold_ms"},
///       "enabling_device": {"middle_engage", "middle_release", "panic_engage", "panic_release"},
///       "validation": {"max_linear_speed", "max_angular_speed", "max_gap_ms",
///                      "max_stamp_ahead_ms", "max_stamp_delay_ms"},
///       "left_mapping", "right_mapping": {"root_T_vr_world": POSE, "translation_scale",
///                                         "mode": "relative" | "absolute", "hand_T_tool": POSE},
///       "resolved_rate": {every field of ResolvedRateConfig, by its name},
///       "collision": {"influence_distance", "stop_distance", "damper_gain",
///                     "minimum_distance", "sweeps"},
///       "limiter": {"speed_cap", "default_acceleration" (a number, or null for none), "jerk"},
///       "tool_speed_cap": {"enabled", "max_linear_speed", "max_angular_speed", "margin"},
///       "gripper": {"mode": "binary" | "position", "close_above", "open_below"},
///       "max_tracking_error", "monitor_relative_tolerance", "monitor_absolute_tolerance",
///       "obstacles": [OBSTACLE, …] }
///
///     POSE: {"xyz": [x, y, z], "rpy": [roll, pitch, yaw]}, either part optional
///           (zero); URDF's fixed-axis convention, R = Rz(yaw) Ry(pitch) Rx(roll).
///     OBSTACLE: {"name", "type": "box", "pose": POSE, "size": [x, y, z]}
///             | {"name", "type": "sphere", "pose": POSE, "radius"}
///             | {"name", "type": "capsule", "pose": POSE, "radius", "length"}  (along z)
///             | {"name", "type": "plane", "normal": [x, y, z], "offset",
///                "half_extent", "thickness"}  (the points with n̂·p = offset; see Obstacle::plane)
///       "type" and the sizes of its type are required; "name" defaults to the
///       obstacle's JSON pointer ("/obstacles/2"), "pose" to the identity,
///       "half_extent" and "thickness" to Obstacle::plane's defaults.
///
/// Units: lengths [m], angles [rad], speeds [m/s], [rad/s]; durations in
/// milliseconds, in keys ending in `_ms` (fractions allowed; rounded to the
/// clock's tick). A missing key keeps the struct's default.
///
/// Strict, because a typo in a safety parameter must never pass silently:
/// an unknown key, a key given twice in one object, a wrong JSON type, a bad
/// enum string, a pose that is not three numbers each, or a value that the
/// component it configures refuses (each part goes through that component's
/// own `create` / `validate`) is a `ConfigError` naming the key as a JSON
/// pointer ("/fsm/heartbeat_timeout_ms"); bad syntax names nlohmann's byte
/// position. Plain JSON: no comments, no trailing commas. Nothing throws out
/// of `parse_lab_config` or `load_lab_config`.

#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <expected>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include <duet/collision/collision_model.hpp>
#include <duet/control/controller_config.hpp>
#include <duet/core/input_error.hpp>
#include <duet/ik/resolved_rate.hpp>
#include <duet/penalties/self_collision.hpp>
#include <duet/safety/command_validation.hpp>
#include <duet/safety/dead_man_fsm.hpp>
#include <duet/safety/enabling_device.hpp>
#include <duet/safety/tool_speed_cap.hpp>
#include <duet/spatial/validation.hpp>
#include <duet/time/clock.hpp>

namespace duet {

enum class ConfigErrorCode : std::uint8_t {
  unreadable_file,  ///< missing, a directory, unreadable, or too large
  syntax,           ///< not JSON (`byte` says where)
  wrong_type,       ///< a JSON type other than the key's (a string for a number, …)
  unknown_key,      ///< a key this place does not have: a typo, or a setting that does not exist
  duplicate_key,    ///< a key given twice in one object
  missing_key,      ///< a key an obstacle of its type needs
  invalid_value,    ///< a value out of range, or an unknown enum string
};

constexpr std::string_view to_string(ConfigErrorCode code) noexcept {
  switch (code) {
    case ConfigErrorCode::unreadable_file: return "unreadable file";
    case ConfigErrorCode::syntax: return "syntax error";
    case ConfigErrorCode::wrong_type: return "wrong type";
    case ConfigErrorCode::unknown_key: return "unknown key";
    case ConfigErrorCode::duplicate_key: return "duplicate key";
    case ConfigErrorCode::missing_key: return "missing key";
    case ConfigErrorCode::invalid_value: return "invalid value";
  }
  return "unknown";
}

struct ConfigError {
  std::string key;      ///< a JSON pointer, e.g. "/limiter/jerk"; empty for the whole document
  std::string message;  ///< what is wrong, e.g. "out of range"
  std::string file;     ///< the file, when read by `load_lab_config`
  ConfigErrorCode code = ConfigErrorCode::invalid_value;
  std::size_t byte = 0;  ///< syntax errors: nlohmann's position (bytes read, the offending one included)

  /// "file: /limiter/jerk: must be a positive number" (the parts present).
  [[nodiscard]] std::string what() const {
    std::string out;
    if (!file.empty()) {
      out += file;
      out += ": ";
    }
    if (!key.empty()) {
      out += key;
      out += ": ";
    }
    out += message;
    return out;
  }
};

/// The robot's description: the URDF and SRDF files (a relative path in the
/// file is resolved against the config file's directory) and the link names
/// of both arms' chains, for `load_dual_arm`.
struct RobotFiles {
  std::string urdf, srdf, left_base, left_tool, right_base, right_tool;
};

struct LabConfig {
  ControllerConfig<std::chrono::steady_clock> controller;
  std::vector<Obstacle> obstacles;  ///< in the root frame
  RobotFiles robot;
};

/// Files larger than this are refused before parsing (a device or a pipe
/// that never ends is not read until memory runs out). [bytes]
inline constexpr std::size_t max_config_bytes = std::size_t{16} << 20;

namespace detail::config_json {

using Json = nlohmann::ordered_json;  // keeps the file's order: the first mistake in it is reported

/// A JSON pointer's reference token (RFC 6901: '~' is "~0", '/' is "~1").
inline std::string pointer_token(std::string_view key) {
  std::string out;
  out.reserve(key.size());
  for (const char ch : key) {
    if (ch == '~') out += "~0";
    else if (ch == '/') out += "~1";
    else out += ch;
  }
  return out;
}

inline std::string child(const std::string& path, std::string_view key) {
  std::string out = path;
  out += '/';
  out += pointer_token(key);
  return out;
}

/// nlohmann's SAX events into a DOM (an ordered_json), refusing a key given
/// twice in one object (the DOM parser keeps one silently) and keeping the
/// byte position of a syntax error. Iterative, so deep nesting costs memory,
/// not stack.
class DomBuilder final : public nlohmann::json_sax<Json> {
 public:
  Json root;
  std::optional<ConfigError> error;

  bool null() override { return add(Json(nullptr)); }
  bool boolean(bool value) override { return add(Json(value)); }
  bool number_integer(number_integer_t value) override { return add(Json(value)); }
  bool number_unsigned(number_unsigned_t value) override { return add(Json(value)); }
  bool number_float(number_float_t value, const string_t& /*text*/) override { return add(Json(value)); }
  bool string(string_t& value) override { return add(Json(std::move(value))); }
  bool binary(binary_t& value) override { return add(Json::binary(value)); }  // not in JSON text

  bool start_object(std::size_t /*elements*/) override { return open(Json::object()); }
  bool key(string_t& name) override {
    Frame& frame = frames_.back();
    if (!frame.keys.insert(name).second) {
      error = ConfigError{child(path(), name), "given twice in one object", {}, ConfigErrorCode::duplicate_key};
      return false;
    }
    frame.key = std::move(name);
    return true;
  }
  bool end_object() override { return close(); }
  bool start_array(std::size_t /*elements*/) override { return open(Json::array()); }
  bool end_array() override { return close(); }

  bool parse_error(std::size_t position, const std::string& /*last_token*/, const Json::exception& ex) override {
    std::string what = ex.what();  // "[json.exception.parse_error.101] parse error at line 1, …"
    if (what.starts_with("[json.exception.")) {
      const std::size_t end = what.find("] ");
      if (end != std::string::npos) what.erase(0, end + 2);
    }
    std::string message = "invalid JSON at byte ";
    message += std::to_string(position);
    message += ": ";
    message += what;
    error = ConfigError{"", std::move(message), {}, ConfigErrorCode::syntax, position};
    return false;
  }

 private:
  struct Frame {
    Json* value;                 // the object or array being filled
    std::set<std::string> keys;  // objects: the keys seen so far
    std::string key;             // objects: the key whose value comes next
    std::string token;           // how the parent names this value
  };

  [[nodiscard]] std::string path() const {
    std::string out;
    for (std::size_t i = 1; i < frames_.size(); ++i) {
      out += '/';
      out += pointer_token(frames_[i].token);
    }
    return out;
  }

  // Where a new value goes: the root, the end of the array, or the object's
  // current key. Pointers to the open containers stay valid: a container
  // only grows while it is the innermost open one.
  Json* place(Json value, std::string& token) {
    if (frames_.empty()) {
      root = std::move(value);
      return &root;
    }
    Frame& frame = frames_.back();
    if (frame.value->is_array()) {
      token = std::to_string(frame.value->size());
      frame.value->push_back(std::move(value));
      return &frame.value->back();
    }
    token = frame.key;
    // Appended without ordered_map's linear search for the key (quadratic
    // in a wide object): key() has already refused a repeated one.
    auto& members = frame.value->get_ref<Json::object_t&>();
    members.emplace_back(frame.key, std::move(value));
    return &members.back().second;
  }
  bool add(Json value) {
    std::string token;
    place(std::move(value), token);
    return true;
  }
  bool open(Json container) {
    std::string token;
    Json* at = place(std::move(container), token);
    frames_.push_back(Frame{at, {}, {}, std::move(token)});
    return true;
  }
  bool close() {
    frames_.pop_back();
    return true;
  }

  std::vector<Frame> frames_;
};

/// Reads typed values out of the DOM; the first error is kept and every
/// later read does nothing, so the reading code stays a flat list.
class Reader {
 public:
  std::optional<ConfigError> error;

  [[nodiscard]] bool failed() const noexcept { return error.has_value(); }

  void fail(ConfigErrorCode code, std::string key, std::string message) {
    if (!error) error = ConfigError{std::move(key), std::move(message), {}, code};
  }

  /// Checks that `value` (at `path`) is an object with keys from `known` only.
  bool object(const Json& value, const std::string& path, std::initializer_list<std::string_view> known,
              std::string_view where = "here") {
    if (failed()) return false;
    if (!value.is_object()) {
      fail(ConfigErrorCode::wrong_type, path, "must be an object");
      return false;
    }
    for (auto it = value.begin(); it != value.end(); ++it) {
      const std::string& name = it.key();
      bool found = false;
      for (const std::string_view k : known) found = found || k == name;
      if (found) continue;
      std::string message = "unknown key; known ";
      message += where;
      message += ':';
      for (const std::string_view k : known) {
        message += ' ';
        message += k;
      }
      fail(ConfigErrorCode::unknown_key, child(path, name), std::move(message));
      return false;
    }
    return true;
  }

  /// The section `key` of `parent` if present (checked as an object with
  /// keys from `known`), else nullptr.
  const Json* section(const Json& parent, const std::string& parent_path, std::string_view key,
                      std::initializer_list<std::string_view> known) {
    const Json* value = find(parent, key);
    if (value == nullptr || !object(*value, child(parent_path, key), known)) return nullptr;
    return value;
  }

  [[nodiscard]] static const Json* find(const Json& object, std::string_view key) {
    const auto it = object.find(std::string(key));
    return it == object.end() ? nullptr : &*it;
  }

  void number(const Json& object, const std::string& path, std::string_view key, double& out) {
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    if (!value->is_number()) return fail(ConfigErrorCode::wrong_type, child(path, key), "must be a number");
    out = value->get<double>();
  }

  void number_or_null(const Json& object, const std::string& path, std::string_view key, std::optional<double>& out) {
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    if (value->is_null()) {
      out.reset();
      return;
    }
    if (!value->is_number()) return fail(ConfigErrorCode::wrong_type, child(path, key), "must be a number or null");
    out = value->get<double>();
  }

  void integer(const Json& object, const std::string& path, std::string_view key, int& out) {
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    if (!value->is_number_integer()) return fail(ConfigErrorCode::wrong_type, child(path, key), "must be an integer");
    const bool fits = value->is_number_unsigned()
                          ? value->get<std::uint64_t>() <= static_cast<std::uint64_t>(std::numeric_limits<int>::max())
                          : value->get<std::int64_t>() >= std::numeric_limits<int>::min() &&
                                value->get<std::int64_t>() <= std::numeric_limits<int>::max();
    if (!fits) return fail(ConfigErrorCode::invalid_value, child(path, key), "out of range (not an int)");
    out = static_cast<int>(value->get<std::int64_t>());
  }

  void boolean(const Json& object, const std::string& path, std::string_view key, bool& out) {
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    if (!value->is_boolean()) return fail(ConfigErrorCode::wrong_type, child(path, key), "must be true or false");
    out = value->get<bool>();
  }

  void string(const Json& object, const std::string& path, std::string_view key, std::string& out) {
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    if (!value->is_string()) return fail(ConfigErrorCode::wrong_type, child(path, key), "must be a string");
    out = value->get<std::string>();
  }

  /// A duration in milliseconds (a key ending in `_ms`), rounded to the tick.
  template <class Duration>
  void milliseconds(const Json& object, const std::string& path, std::string_view key, Duration& out) {
    double ms = 0.0;
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    number(object, path, key, ms);
    if (failed()) return;
    // Far beyond any timeout, and below the overflow of a nanosecond count.
    constexpr double max_ms = 1e12;
    if (!(std::abs(ms) <= max_ms))
      return fail(ConfigErrorCode::invalid_value, child(path, key), "out of range (|value| at most 1e12 ms)");
    const std::chrono::duration<double, std::milli> in(ms);
    if constexpr (std::is_floating_point_v<typename Duration::rep>) out = std::chrono::duration_cast<Duration>(in);
    else out = std::chrono::round<Duration>(in);
  }

  template <class Enum>
  void enumeration(const Json& object, const std::string& path, std::string_view key, Enum& out,
                   std::initializer_list<std::pair<std::string_view, Enum>> names) {
    std::string text;
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    string(object, path, key, text);
    if (failed()) return;
    for (const auto& [name, e] : names)
      if (name == text) {
        out = e;
        return;
      }
    std::string message = "must be one of";
    for (const auto& [name, e] : names) {
      message += " \"";
      message += name;
      message += '"';
    }
    fail(ConfigErrorCode::invalid_value, child(path, key), std::move(message));
  }

  /// Three numbers, at `path`.
  void vector3(const Json& value, const std::string& path, Eigen::Vector3d& out) {
    if (failed()) return;
    const bool ok = value.is_array() && value.size() == 3 && value[0].is_number() && value[1].is_number() &&
                    value[2].is_number();
    if (!ok) return fail(ConfigErrorCode::wrong_type, path, "must be an array of 3 numbers");
    out = {value[0].get<double>(), value[1].get<double>(), value[2].get<double>()};
  }

  void vector3(const Json& object, const std::string& path, std::string_view key, Eigen::Vector3d& out) {
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    vector3(*value, child(path, key), out);
  }

  /// {"xyz": [x, y, z], "rpy": [r, p, y]}: R = Rz(y) Ry(p) Rx(r) (URDF).
  void pose(const Json& object, const std::string& path, std::string_view key, Eigen::Isometry3d& out) {
    const Json* value = find(object, key);
    if (failed() || value == nullptr) return;
    const std::string at = child(path, key);
    if (!this->object(*value, at, {"xyz", "rpy"})) return;
    Eigen::Vector3d xyz = Eigen::Vector3d::Zero(), rpy = Eigen::Vector3d::Zero();
    vector3(*value, at, "xyz", xyz);
    vector3(*value, at, "rpy", rpy);
    if (failed()) return;
    out = Eigen::Isometry3d::Identity();
    out.linear() = (Eigen::AngleAxisd(rpy.z(), Eigen::Vector3d::UnitZ()) *
                    Eigen::AngleAxisd(rpy.y(), Eigen::Vector3d::UnitY()) *
                    Eigen::AngleAxisd(rpy.x(), Eigen::Vector3d::UnitX()))
                       .toRotationMatrix();
    out.translation() = xyz;
  }

  /// A component's verdict on its part of the config: its InputError's
  /// argument is the field, the key is `section`/field (with `_ms` for the
  /// fields in `duration_fields`), the message the component's words.
  template <class T>
  void component(const std::expected<T, InputError>& result, const std::string& section,
                 std::initializer_list<std::string_view> duration_fields = {}) {
    if (failed() || result.has_value()) return;
    const InputError& e = result.error();
    std::string field = e.argument != nullptr ? e.argument : "";
    for (const std::string_view d : duration_fields)
      if (field == d) {
        field += "_ms";
        break;
      }
    std::string message(to_string(e.code));
    if (e.index >= 0) {
      message += " (entry ";
      message += std::to_string(e.index);
      message += ')';
    }
    fail(ConfigErrorCode::invalid_value, child(section, field), std::move(message));
  }

  /// Checks of the fields no component's `create` covers.
  void require(bool ok, const std::string& key, const char* message) {
    if (!ok) fail(ConfigErrorCode::invalid_value, key, message);
  }
};

[[nodiscard]] inline bool positive_finite(double x) noexcept { return std::isfinite(x) && x > 0.0; }

template <Clock C>
void read_controller(Reader& r, const Json& root, ControllerConfig<C>& c) {
  r.number(root, "", "period_s", c.period_s);
  r.milliseconds(root, "", "operator_delay_ms", c.operator_delay);
  r.milliseconds(root, "", "operator_max_gap_ms", c.operator_max_gap);
  r.milliseconds(root, "", "feed_forward_window_ms", c.feed_forward_window);
  r.enumeration(root, "", "dead_man", c.dead_man, {{"per_arm", DeadManMode::per_arm}, {"shared", DeadManMode::shared}});

  if (const Json* s = r.section(root, "", "fsm",
                                {"heartbeat_timeout_ms", "max_robot_state_age_ms", "max_stamp_ahead_ms",
                                 "max_heartbeat_delay_ms", "reset_required_after_safe_stop", "engage_hold_ms"})) {
    r.milliseconds(*s, "/fsm", "heartbeat_timeout_ms", c.fsm.heartbeat_timeout);
    r.milliseconds(*s, "/fsm", "max_robot_state_age_ms", c.fsm.max_robot_state_age);
    r.milliseconds(*s, "/fsm", "max_stamp_ahead_ms", c.fsm.max_stamp_ahead);
    r.milliseconds(*s, "/fsm", "max_heartbeat_delay_ms", c.fsm.max_heartbeat_delay);
    r.boolean(*s, "/fsm", "reset_required_after_safe_stop", c.fsm.reset_required_after_safe_stop);
    r.milliseconds(*s, "/fsm", "engage_hold_ms", c.fsm.engage_hold);
  }
  if (const Json* s = r.section(root, "", "enabling_device",
                                {"middle_engage", "middle_release", "panic_engage", "panic_release"})) {
    r.number(*s, "/enabling_device", "middle_engage", c.enabling_device.middle_engage);
    r.number(*s, "/enabling_device", "middle_release", c.enabling_device.middle_release);
    r.number(*s, "/enabling_device", "panic_engage", c.enabling_device.panic_engage);
    r.number(*s, "/enabling_device", "panic_release", c.enabling_device.panic_release);
  }
  if (const Json* s = r.section(root, "", "validation",
                                {"max_linear_speed", "max_angular_speed", "max_gap_ms", "max_stamp_ahead_ms",
                                 "max_stamp_delay_ms"})) {
    r.number(*s, "/validation", "max_linear_speed", c.validation.max_linear_speed);
    r.number(*s, "/validation", "max_angular_speed", c.validation.max_angular_speed);
    r.milliseconds(*s, "/validation", "max_gap_ms", c.validation.max_gap);
    r.milliseconds(*s, "/validation", "max_stamp_ahead_ms", c.validation.max_stamp_ahead);
    r.milliseconds(*s, "/validation", "max_stamp_delay_ms", c.validation.max_stamp_delay);
  }
  for (const auto& [key, mapping] : {std::pair<const char*, TeleopMappingConfig*>{"left_mapping", &c.left_mapping},
                                     std::pair<const char*, TeleopMappingConfig*>{"right_mapping", &c.right_mapping}}) {
    const std::string path = child("", key);
    if (const Json* s = r.section(root, "", key, {"root_T_vr_world", "translation_scale", "mode", "hand_T_tool"})) {
      r.pose(*s, path, "root_T_vr_world", mapping->root_T_vr_world);
      r.number(*s, path, "translation_scale", mapping->translation_scale);
      r.enumeration(*s, path, "mode", mapping->mode,
                    {{"relative", MappingMode::relative}, {"absolute", MappingMode::absolute}});
      r.pose(*s, path, "hand_T_tool", mapping->hand_T_tool);
    }
  }
  if (const Json* s = r.section(root, "", "resolved_rate",
                                {"linear_gain", "angular_gain", "max_linear_speed", "max_angular_speed", "damping",
                                 "manipulability_threshold", "max_singularity_damping", "limit_influence_distance",
                                 "limit_stop_distance", "limit_damper_gain", "velocity_scale",
                                 "characteristic_length"})) {
    ResolvedRateConfig& rr = c.resolved_rate;
    const std::string path = "/resolved_rate";
    r.number(*s, path, "linear_gain", rr.linear_gain);
    r.number(*s, path, "angular_gain", rr.angular_gain);
    r.number(*s, path, "max_linear_speed", rr.max_linear_speed);
    r.number(*s, path, "max_angular_speed", rr.max_angular_speed);
    r.number(*s, path, "damping", rr.damping);
    r.number(*s, path, "manipulability_threshold", rr.manipulability_threshold);
    r.number(*s, path, "max_singularity_damping", rr.max_singularity_damping);
    r.number(*s, path, "limit_influence_distance", rr.limit_influence_distance);
    r.number(*s, path, "limit_stop_distance", rr.limit_stop_distance);
    r.number(*s, path, "limit_damper_gain", rr.limit_damper_gain);
    r.number(*s, path, "velocity_scale", rr.velocity_scale);
    r.number(*s, path, "characteristic_length", rr.characteristic_length);
  }
  if (const Json* s = r.section(root, "", "collision",
                                {"influence_distance", "stop_distance", "damper_gain", "minimum_distance", "sweeps"})) {
    r.number(*s, "/collision", "influence_distance", c.collision.influence_distance);
    r.number(*s, "/collision", "stop_distance", c.collision.stop_distance);
    r.number(*s, "/collision", "damper_gain", c.collision.damper_gain);
    r.number(*s, "/collision", "minimum_distance", c.collision.minimum_distance);
    r.integer(*s, "/collision", "sweeps", c.collision.sweeps);
  }
  if (const Json* s = r.section(root, "", "limiter", {"speed_cap", "default_acceleration", "jerk"})) {
    r.number(*s, "/limiter", "speed_cap", c.limiter.speed_cap);
    r.number_or_null(*s, "/limiter", "default_acceleration", c.limiter.default_acceleration);
    r.number(*s, "/limiter", "jerk", c.limiter.jerk);
  }
  if (const Json* s = r.section(root, "", "tool_speed_cap",
                                {"enabled", "max_linear_speed", "max_angular_speed", "margin"})) {
    r.boolean(*s, "/tool_speed_cap", "enabled", c.tool_speed_cap.enabled);
    r.number(*s, "/tool_speed_cap", "max_linear_speed", c.tool_speed_cap.max_linear_speed);
    r.number(*s, "/tool_speed_cap", "max_angular_speed", c.tool_speed_cap.max_angular_speed);
    r.number(*s, "/tool_speed_cap", "margin", c.tool_speed_cap.margin);
  }
  if (const Json* s = r.section(root, "", "gripper", {"mode", "close_above", "open_below"})) {
    r.enumeration(*s, "/gripper", "mode", c.gripper.mode,
                  {{"binary", GripperMode::binary}, {"position", GripperMode::position}});
    r.number(*s, "/gripper", "close_above", c.gripper.close_above);
    r.number(*s, "/gripper", "open_below", c.gripper.open_below);
  }
  r.number(root, "", "max_tracking_error", c.max_tracking_error);
  r.number(root, "", "monitor_relative_tolerance", c.monitor_relative_tolerance);
  r.number(root, "", "monitor_absolute_tolerance", c.monitor_absolute_tolerance);
}

/// Each part through its component's own check, in the struct's order.
template <Clock C>
void validate_controller(Reader& r, const ControllerConfig<C>& c) {
  r.require(std::isfinite(c.period_s) && c.period_s >= 1e-6 && c.period_s <= 1.0, "/period_s",
            "out of range (1e-6 to 1 s)");
  r.require(bounded_limit(c.operator_delay), "/operator_delay_ms", "out of range (must be positive)");
  r.require(bounded_limit(c.operator_max_gap), "/operator_max_gap_ms", "out of range (must be positive)");
  r.require(c.feed_forward_window == decltype(c.feed_forward_window)::zero() || bounded_limit(c.feed_forward_window),
            "/feed_forward_window_ms", "out of range (0 for none, or positive)");
  r.component(DeadManFsm<C>::create(c.fsm), "/fsm",
              {"heartbeat_timeout", "max_robot_state_age", "max_stamp_ahead", "max_heartbeat_delay", "engage_hold"});
  r.component(EnablingDevice::create(c.enabling_device), "/enabling_device");
  r.component(PoseCommandValidator<C>::create(c.validation), "/validation",
              {"max_gap", "max_stamp_ahead", "max_stamp_delay"});
  r.component(TeleopMapping::create(c.left_mapping), "/left_mapping");
  r.component(TeleopMapping::create(c.right_mapping), "/right_mapping");
  r.component(validate(c.resolved_rate), "/resolved_rate");
  // SelfCollisionDamper::create checks the config before it looks at the
  // model: an empty model and one joint per arm cost nothing.
  if (!r.failed())
    r.component(SelfCollisionDamper<Eigen::Dynamic>::create(CollisionModel{}, 1, c.collision), "/collision");
  // make_rate_limits' checks, which need a chain to run.
  r.require(positive_finite(c.limiter.speed_cap), "/limiter/speed_cap", "out of range (must be positive)");
  r.require(!c.limiter.default_acceleration || positive_finite(*c.limiter.default_acceleration),
            "/limiter/default_acceleration", "out of range (must be positive, or null)");
  r.require(positive_finite(c.limiter.jerk), "/limiter/jerk", "out of range (must be positive)");
  r.component(ToolSpeedCap::create(c.tool_speed_cap.max_linear_speed, c.tool_speed_cap.max_angular_speed),
              "/tool_speed_cap");
  r.require(std::isfinite(c.tool_speed_cap.margin) && c.tool_speed_cap.margin >= 0.0 && c.tool_speed_cap.margin < 1.0,
            "/tool_speed_cap/margin", "out of range (0 or more, below 1)");
  // DualArmController::create's rule: 0 ≤ open_below < close_above ≤ 1.
  r.require(std::isfinite(c.gripper.close_above) && c.gripper.close_above > 0.0 && c.gripper.close_above <= 1.0,
            "/gripper/close_above", "out of range (above 0, at most 1)");
  r.require(std::isfinite(c.gripper.open_below) && c.gripper.open_below >= 0.0 &&
                c.gripper.open_below < c.gripper.close_above,
            "/gripper/open_below", "out of range (0 or more, below close_above)");
  r.require(positive_finite(c.max_tracking_error), "/max_tracking_error", "out of range (must be positive)");
  r.require(std::isfinite(c.monitor_relative_tolerance) && c.monitor_relative_tolerance >= 0.0,
            "/monitor_relative_tolerance", "out of range (must be zero or positive)");
  r.require(std::isfinite(c.monitor_absolute_tolerance) && c.monitor_absolute_tolerance >= 0.0,
            "/monitor_absolute_tolerance", "out of range (must be zero or positive)");
}

/// One obstacle, as CollisionModel::build would accept it: a name of its
/// own (non-empty, unique among the obstacles; build also refuses URDF link
/// names, which the file does not know), a pose from xyz/rpy, positive sizes.
inline void read_obstacle(Reader& r, const Json& value, const std::string& path, std::vector<Obstacle>& out) {
  if (r.failed()) return;
  if (!value.is_object()) return r.fail(ConfigErrorCode::wrong_type, path, "must be an object");
  const Json* type_value = Reader::find(value, "type");
  if (type_value == nullptr) return r.fail(ConfigErrorCode::missing_key, child(path, "type"), "required");
  if (!type_value->is_string()) return r.fail(ConfigErrorCode::wrong_type, child(path, "type"), "must be a string");
  const std::string type = type_value->get<std::string>();
  bool known_keys = false;
  if (type == "box") known_keys = r.object(value, path, {"name", "type", "pose", "size"}, "for a box");
  else if (type == "sphere") known_keys = r.object(value, path, {"name", "type", "pose", "radius"}, "for a sphere");
  else if (type == "capsule")
    known_keys = r.object(value, path, {"name", "type", "pose", "radius", "length"}, "for a capsule");
  else if (type == "plane")
    known_keys = r.object(value, path, {"name", "type", "normal", "offset", "half_extent", "thickness"}, "for a plane");
  else
    return r.fail(ConfigErrorCode::invalid_value, child(path, "type"),
                  "must be one of \"box\" \"sphere\" \"capsule\" \"plane\"");
  if (!known_keys) return;

  std::string name = path;  // by default, where it is in the file
  r.string(value, path, "name", name);
  if (r.failed()) return;
  r.require(!name.empty(), child(path, "name"), "must not be empty");
  for (const Obstacle& before : out)
    r.require(before.name != name, child(path, "name"), "not unique: an obstacle before it has this name");

  const auto positive_size = [&](double x, std::string_view key) {
    r.require(std::isfinite(x) && x > 0.0 && x <= max_position_magnitude, child(path, key),
              "out of range (positive, at most 1e6 m)");
  };
  std::vector<std::string_view> required;
  if (type == "box") required = {"size"};
  else if (type == "sphere") required = {"radius"};
  else if (type == "capsule") required = {"radius", "length"};
  else required = {"normal", "offset"};
  for (const std::string_view key : required)
    if (!r.failed() && Reader::find(value, key) == nullptr) {
      std::string message = "required for a ";
      message += type;
      r.fail(ConfigErrorCode::missing_key, child(path, key), std::move(message));
    }
  if (r.failed()) return;

  if (type == "plane") {
    Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
    double offset = 0.0;
    r.vector3(value, path, "normal", normal);
    if (!r.failed())
      r.require(normal.allFinite() && normal.norm() >= 1e-6 && normal.cwiseAbs().maxCoeff() <= max_position_magnitude,
                child(path, "normal"), "must be a nonzero vector");
    r.number(value, path, "offset", offset);
    if (!r.failed())
      r.require(std::abs(offset) <= max_position_magnitude, child(path, "offset"), "out of range (at most 1e6 m)");
    std::optional<double> half_extent, thickness;
    for (const auto& [key, slot] : {std::pair{"half_extent", &half_extent}, std::pair{"thickness", &thickness}}) {
      if (r.failed() || Reader::find(value, key) == nullptr) continue;
      double x = 0.0;
      r.number(value, path, key, x);
      if (!r.failed()) positive_size(x, key);
      *slot = x;
    }
    if (r.failed()) return;
    // Obstacle::plane's own defaults where the file gives none (its box is
    // 2·half_extent × 2·half_extent × thickness).
    const Obstacle defaults = Obstacle::plane(name, normal, offset);
    out.push_back(Obstacle::plane(std::move(name), normal, offset,
                                  half_extent.value_or(defaults.shape.box_size.x() / 2.0),
                                  thickness.value_or(defaults.shape.box_size.z())));
    return;
  }

  Obstacle o;
  o.name = std::move(name);
  o.root_T_shape = Eigen::Isometry3d::Identity();
  if (type == "box") {
    o.shape.type = ShapeType::box;
    r.vector3(value, path, "size", o.shape.box_size);
    if (!r.failed()) {
      const Eigen::Vector3d& s = o.shape.box_size;
      r.require(s.allFinite() && (s.array() > 0.0).all() && s.maxCoeff() <= max_position_magnitude,
                child(path, "size"), "out of range (each edge positive, at most 1e6 m)");
    }
  } else {
    o.shape.type = type == "capsule" ? ShapeType::capsule : ShapeType::sphere;
    r.number(value, path, "radius", o.shape.radius);
    if (!r.failed()) positive_size(o.shape.radius, "radius");
    if (type == "capsule") {
      r.number(value, path, "length", o.shape.length);
      if (!r.failed()) positive_size(o.shape.length, "length");
    }
  }
  r.pose(value, path, "pose", o.root_T_shape);
  if (!r.failed()) r.component(validate_bounded_pose(o.root_T_shape, "pose"), path);
  if (!r.failed()) out.push_back(std::move(o));
}

inline void read_obstacles(Reader& r, const Json& root, std::vector<Obstacle>& out) {
  const Json* list = Reader::find(root, "obstacles");
  if (r.failed() || list == nullptr) return;
  if (!list->is_array()) return r.fail(ConfigErrorCode::wrong_type, "/obstacles", "must be an array of obstacles");
  for (std::size_t i = 0; i < list->size() && !r.failed(); ++i)
    read_obstacle(r, (*list)[i], child("/obstacles", std::to_string(i)), out);
}

inline void read_robot(Reader& r, const Json& root, const std::filesystem::path& base_dir, RobotFiles& out) {
  const Json* s = r.section(root, "", "robot", {"urdf", "srdf", "left_base", "left_tool", "right_base", "right_tool"});
  if (s == nullptr) return;
  r.string(*s, "/robot", "urdf", out.urdf);
  r.string(*s, "/robot", "srdf", out.srdf);
  r.string(*s, "/robot", "left_base", out.left_base);
  r.string(*s, "/robot", "left_tool", out.left_tool);
  r.string(*s, "/robot", "right_base", out.right_base);
  r.string(*s, "/robot", "right_tool", out.right_tool);
  for (std::string* file : {&out.urdf, &out.srdf})
    if (!file->empty() && !base_dir.empty() && std::filesystem::path(*file).is_relative())
      *file = (base_dir / *file).lexically_normal().string();
}

}  // namespace detail::config_json

/// Parses a lab config from JSON text; relative robot file paths are
/// resolved against `base_dir` (left as written when it is empty). The
/// values are checked as each component checks them; the first mistake is
/// the error. Never throws.
[[nodiscard]] inline std::expected<LabConfig, ConfigError> parse_lab_config(std::string_view json_text,
                                                                           const std::filesystem::path& base_dir = {}) {
  namespace cj = detail::config_json;
  try {
    cj::DomBuilder dom;
    const bool parsed = cj::Json::sax_parse(json_text, &dom, nlohmann::json::input_format_t::json, /*strict=*/true,
                                            /*ignore_comments=*/false);
    if (dom.error) return std::unexpected(std::move(*dom.error));
    if (!parsed) return std::unexpected(ConfigError{"", "invalid JSON", {}, ConfigErrorCode::syntax});
    const cj::Json& root = dom.root;

    cj::Reader r;
    LabConfig lab;
    if (r.object(root, "", {"robot", "period_s", "operator_delay_ms", "operator_max_gap_ms", "feed_forward_window_ms", "dead_man", "fsm",
                            "enabling_device", "validation", "left_mapping", "right_mapping", "resolved_rate",
                            "collision", "limiter", "tool_speed_cap", "gripper", "max_tracking_error",
                            "monitor_relative_tolerance", "monitor_absolute_tolerance", "obstacles"},
                 "at the top level")) {
      cj::read_robot(r, root, base_dir, lab.robot);
      cj::read_controller(r, root, lab.controller);
      cj::read_obstacles(r, root, lab.obstacles);
      cj::validate_controller(r, lab.controller);
    }
    if (r.error) return std::unexpected(std::move(*r.error));
    return lab;
  } catch (const std::exception& e) {  // allocation failure: nlohmann reports syntax through the SAX handler
    return std::unexpected(ConfigError{"", std::string("could not parse: ") + e.what(), {}, ConfigErrorCode::syntax});
  }
}

/// Reads and parses a lab config file (at most `max_config_bytes`); relative
/// robot paths in it are resolved against the file's directory. Every
/// error names the file. Never throws.
[[nodiscard]] inline std::expected<LabConfig, ConfigError> load_lab_config(const std::filesystem::path& file) {
  try {
    const auto fail = [&](std::string message) {
      return std::unexpected(ConfigError{"", std::move(message), file.string(), ConfigErrorCode::unreadable_file});
    };
    std::error_code ec;
    if (!std::filesystem::exists(file, ec)) return fail("no such file");
    if (std::filesystem::is_directory(file, ec)) return fail("is a directory, not a file");
    std::ifstream in(file, std::ios::binary);
    if (!in) return fail("cannot open the file for reading");
    std::string text;
    std::vector<char> block(std::size_t{1} << 16);
    while (in && text.size() <= max_config_bytes) {
      in.read(block.data(), static_cast<std::streamsize>(block.size()));
      text.append(block.data(), static_cast<std::size_t>(in.gcount()));
    }
    if (in.bad()) return fail("reading the file failed");
    if (text.size() > max_config_bytes) return fail("larger than 16 MiB: not a config file");
    auto lab = parse_lab_config(text, file.parent_path());
    if (!lab) {
      ConfigError error = std::move(lab.error());
      error.file = file.string();
      return std::unexpected(std::move(error));
    }
    return lab;
  } catch (const std::exception& e) {
    return std::unexpected(ConfigError{"", std::string("could not read: ") + e.what(), file.string(),
                                       ConfigErrorCode::unreadable_file});
  }
}

}  // namespace duet
