// The independent checker of a duet-teleop run folder (duet-check-run).
//
// Written apart from the controller on purpose: nothing from duet's headers
// (not control, not safety, not even the run-folder writer) is included. It
// knows the folder only from examples/teleop/RUN_FOLDER.md: columns are
// found by their header names, and every rule is recomputed from the logged
// numbers (finite differences for acceleration and jerk, the FSM state
// columns for the stops). The limits and the fault reaction time are not
// taken from run.json (the app writes those from the controller's code):
// they are derived here from the lab's own files, the config JSON that
// run.json's config_path names and the URDF it names (read with TinyXML),
// by the rules of read_lab() and longest_stop_s(). run.json's limits, when
// present, must agree with them (else an error).
//
// Rules (the `rule` of a Violation):
//   velocity_limit      |qd| of a commanded joint velocity above its limit
//   acceleration_limit  |Δqd/Δt| above the acceleration limit
//   jerk_limit          |Δ²qd/Δt²| above the jerk limit
//   position_limit      a measured joint position outside its limits
//   self_collision      a contact event of class "self", or result.json counting any
//   env_collision       a contact event of class "environment", or result.json counting any
//   fault_safe_state    after a fault started, the arm never left ACTIVE within fault_reaction_s
//   fault_standstill    ... it left ACTIVE, but was not at standstill (all qd 0) in time
//   fault_restart       ... it stopped, then moved again before an engage after the fault's end
//                       (for pose_jump, before any engage after the stop)
// Tolerances: limits are exceeded when above limit·(1 + 1e-6) plus the
// rounding of the log's 12 decimals (5e-13 per value, through the finite
// differences); positions by more than position_tolerance_rad (1e-9);
// standstill is |qd| ≤ standstill_rad_s (1e-9). run.json's optional
// "checker" object overrides the three.
#pragma once

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <map>
#include <optional>
#include <ostream>
#include <sstream>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>
#include <tinyxml.h>

namespace duet::check {

inline constexpr int joints_per_arm = 7;
inline constexpr std::array<const char*, 2> arm_names{"left", "right"};
/// Detection and command latency after the heartbeat timeout: ten 1 ms ticks [s].
inline constexpr double latency_s = 0.01;

/// One arm's limits, per joint from its base.
struct ArmLimits {
  std::array<double, joints_per_arm> position_min{}, position_max{};  ///< [rad], ±inf: continuous
  std::array<double, joints_per_arm> velocity{};                      ///< [rad/s]
  std::array<double, joints_per_arm> acceleration{};                  ///< [rad/s²]
  std::array<double, joints_per_arm> jerk{};                          ///< [rad/s³]
};

/// The longest time [s] a jerk-limited stop (to v = a = 0, |a| ≤ amax,
/// |jerk| ≤ jmax) can need from any state the limits admit: |v| ≤ vmax
/// [rad/s], |a| ≤ amax [rad/s²], jmax [rad/s³].
///
/// Derivation. Upper bound: bring a to 0 at full jerk (|a|/jmax ≤
/// amax/jmax; v changes by a·|a|/(2 jmax), so |v| ≤ w = vmax + amax²/(2 jmax)
/// after it), then stop from (w, 0) time-optimally: jerk down to -amax,
/// hold, jerk back to 0, S(w) = w/amax + amax/jmax if w ≥ amax²/jmax, else
/// (amax not reached) the triangle S(w) = 2·sqrt(w/jmax); S grows with w.
/// So every admissible state stops within T = amax/jmax + S(w).
/// Attained: from v = vmax, a = +amax, any stop of duration T' has
/// a(t) ≥ max(amax − jmax·t, −amax, −jmax·(T' − t)), and ∫a = −vmax; the
/// integral of that envelope reaches −vmax first at T' = T (the envelope
/// is the profile above). Starting at +amax, the acceleration must first
/// ramp down while v still grows, so vmax/amax + amax/jmax (the stop from
/// vmax at a = 0) is not enough: with vmax ≥ amax²/(2 jmax) (Gen3: 1.3963 ≥
/// 0.1849) T = vmax/amax + 2.5·amax/jmax, 1.5·amax/jmax longer. (Such a
/// stop passes vmax by amax²/(2 jmax); none can avoid that from there.)
/// tests/teleop/test_check_run.cpp checks it against a tick-by-tick
/// simulation of the bang-bang stop over a grid of start states.
inline double longest_stop_s(double vmax, double amax, double jmax) {
  const double w = vmax + amax * amax / (2.0 * jmax);
  const double stop_from_w = w >= amax * amax / jmax ? w / amax + amax / jmax : 2.0 * std::sqrt(w / jmax);
  return amax / jmax + stop_from_w;
}

/// What the checker derives from the lab's files (read_lab).
struct Lab {
  std::filesystem::path config;  ///< the lab's config JSON
  std::filesystem::path urdf;    ///< robot.urdf, relative to the config's folder
  std::array<std::array<std::string, joints_per_arm>, 2> joint_names{};  ///< [arm][joint], from the base
  std::array<ArmLimits, 2> limits{};                                     ///< [0] left, [1] right
  double heartbeat_timeout_s = 0.0;  ///< fsm.heartbeat_timeout_ms / 1000 [s]
  double stop_s = 0.0;               ///< the longest stop of any joint (longest_stop_s) [s]
  std::string stop_joint;            ///< the joint that needs it, "left joint 5 (left_joint_6)"
  /// heartbeat_timeout_s + stop_s + latency_s: after a fault starts, the arm
  /// is at standstill in SAFE-STOP or IDLE within this [s].
  double fault_reaction_s = 0.0;
  std::vector<std::string> errors;  ///< empty: every value above is valid
};

struct Violation {
  std::string rule;
  std::string episode;
  double t_s = std::numeric_limits<double>::quiet_NaN();      ///< first tick (or the event's time)
  double until_s = std::numeric_limits<double>::quiet_NaN();  ///< last tick of a run of consecutive ticks
  std::size_t ticks = 1;                                      ///< how many consecutive ticks
  std::string arm;                                            ///< left, right, both or empty
  int joint = -1;                                             ///< -1: not a joint's
  double value = std::numeric_limits<double>::quiet_NaN();    ///< the worst value of the run
  double limit = std::numeric_limits<double>::quiet_NaN();
  std::string detail;
};

struct CheckReport {
  std::vector<Violation> violations;
  std::vector<std::string> errors;  ///< the folder could not be read or is malformed
  int episodes = 0;
  std::size_t ticks = 0;
  std::size_t faults = 0;
  std::filesystem::path config;  ///< the lab's config file
  /// The lab's bound (read_lab; NaN: the lab was not read) [s], and how it is made up.
  double fault_reaction_s = std::numeric_limits<double>::quiet_NaN();
  std::string fault_reaction_detail;
  std::optional<double> stated_fault_reaction_s;  ///< run.json's own, shown beside it only
  [[nodiscard]] bool ok() const { return violations.empty() && errors.empty(); }
};

/// 0: every rule holds; 1: violations; 2: the folder could not be checked.
inline int exit_code(const CheckReport& r) {
  if (!r.errors.empty()) return 2;
  return r.violations.empty() ? 0 : 1;
}

namespace detail {

struct RunSpec {
  std::array<ArmLimits, 2> limits{};  ///< the lab's
  double fault_reaction_s = 0.0;      ///< the lab's
  std::optional<std::string> config_path;                ///< run.json's
  std::optional<std::array<ArmLimits, 2>> stated_limits;  ///< run.json's, when present
  std::optional<double> stated_fault_reaction_s;          ///< run.json's, not used
  double relative_tolerance = 1e-6;
  double position_tolerance = 1e-9;  ///< [rad]
  double standstill = 1e-9;          ///< [rad/s]
  double log_rounding = 5e-13;       ///< half a unit of the log's 12th decimal
};

enum class State { idle, active, safe_stop };

struct Ticks {
  std::vector<double> t;
  std::array<std::vector<State>, 2> state;
  std::array<std::array<std::vector<double>, joints_per_arm>, 2> q, qd;
  [[nodiscard]] std::size_t size() const { return t.size(); }
};

struct Event {
  double t_s = 0.0;
  std::string arm, kind, detail;
  std::size_t line = 0;
};

/// Splits one CSV line (RFC 4180 quotes) into fields.
inline std::vector<std::string> split_csv(std::string_view line) {
  std::vector<std::string> out;
  std::string field;
  bool quoted = false;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') field += '"', ++i;
      else if (c == '"') quoted = false;
      else field += c;
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      out.push_back(std::move(field));
      field.clear();
    } else if (c != '\r') {
      field += c;
    }
  }
  out.push_back(std::move(field));
  return out;
}

/// "1.5", "-0.25", "inf", "-inf", "nan" → the double; nullopt if not a number.
inline std::optional<double> parse_number(std::string_view s) {
  if (s.empty()) return std::nullopt;
  double x = 0.0;
  const char* first = s.data();
  if (*first == '+') ++first;
  const auto r = std::from_chars(first, s.data() + s.size(), x);
  if (r.ec != std::errc{} || r.ptr != s.data() + s.size()) return std::nullopt;
  return x;
}

inline std::optional<State> parse_state(std::string_view s) {
  if (s == "IDLE") return State::idle;
  if (s == "ACTIVE") return State::active;
  if (s == "SAFE-STOP") return State::safe_stop;
  return std::nullopt;
}

inline std::optional<std::string> read_text(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Lines of a file, the trailing empty line dropped.
inline std::vector<std::string_view> lines_of(std::string_view text) {
  std::vector<std::string_view> out;
  std::size_t start = 0;
  while (start < text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    out.push_back(text.substr(start, end - start));
    start = end + 1;
  }
  return out;
}

/// A time or value for messages: "1", "0.15", "1.0049" (not std::to_string's "1.000000").
inline std::string num(double x) {
  std::ostringstream out;
  out << std::setprecision(10) << x;
  return out.str();
}

inline std::string where(const std::filesystem::path& p, std::size_t line) {
  return p.string() + ":" + std::to_string(line);
}

/// Shortest round-trip form of a value, for comparisons in messages: "1.3963", "9.5", "inf".
inline std::string exact(double x) {
  std::array<char, 32> buf{};
  const auto r = std::to_chars(buf.data(), buf.data() + buf.size(), x);
  return std::string(buf.data(), r.ptr);
}

/// run.json: config_path, the optional checker overrides, and what the app
/// states (limits, fault_reaction_s), kept for the comparison.
inline bool read_run_json(const std::filesystem::path& run, RunSpec& spec, std::vector<std::string>& errors) {
  const std::filesystem::path path = run / "run.json";
  const std::optional<std::string> text = read_text(path);
  if (!text) {
    errors.push_back(path.string() + ": cannot read");
    return false;
  }
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(*text);
  } catch (const nlohmann::json::exception& e) {
    errors.push_back(path.string() + ": not JSON (" + e.what() + ")");
    return false;
  }
  if (!j.is_object()) {
    errors.push_back(path.string() + ": not a JSON object");
    return false;
  }
  const std::size_t errors_before = errors.size();
  // Without a usable config_path, the lab must be named otherwise (--config).
  if (j.contains("config_path") && j["config_path"].is_string() && !j["config_path"].get<std::string>().empty())
    spec.config_path = j["config_path"].get<std::string>();
  if (j.contains("fault_reaction_s") && j["fault_reaction_s"].is_number())
    spec.stated_fault_reaction_s = j["fault_reaction_s"].get<double>();
  if (j.contains("limits")) {
    std::array<ArmLimits, 2> stated{};
    const double inf = std::numeric_limits<double>::infinity();
    for (std::size_t arm = 0; arm < 2; ++arm) {
      const std::string at = std::string("/limits/") + arm_names[arm];
      const nlohmann::json::json_pointer ptr(at);
      if (!j.contains(ptr) || !j[ptr].is_object()) {
        errors.push_back(path.string() + ": " + at + " missing");
        continue;
      }
      const nlohmann::json& l = j[ptr];
      const auto read = [&](const char* key, std::array<double, joints_per_arm>& out, double null_value) {
        if (!l.contains(key) || !l[key].is_array() || l[key].size() != joints_per_arm) {
          errors.push_back(path.string() + ": " + at + "/" + key + " is not an array of " +
                           std::to_string(joints_per_arm));
          return;
        }
        for (std::size_t k = 0; k < joints_per_arm; ++k) {
          const nlohmann::json& v = l[key][k];
          if (v.is_null() && std::isinf(null_value)) out[k] = null_value;
          else if (v.is_number()) out[k] = v.get<double>();
          else errors.push_back(path.string() + ": " + at + "/" + key + "/" + std::to_string(k) + " is not a number");
        }
      };
      ArmLimits& a = stated[arm];
      read("position_min", a.position_min, -inf);
      read("position_max", a.position_max, inf);
      read("velocity", a.velocity, 0.0);
      read("acceleration", a.acceleration, 0.0);
      read("jerk", a.jerk, 0.0);
    }
    spec.stated_limits = stated;
  }
  if (j.contains("checker") && j["checker"].is_object()) {
    const nlohmann::json& c = j["checker"];
    if (c.contains("position_tolerance_rad") && c["position_tolerance_rad"].is_number())
      spec.position_tolerance = c["position_tolerance_rad"].get<double>();
    if (c.contains("standstill_rad_s") && c["standstill_rad_s"].is_number())
      spec.standstill = c["standstill_rad_s"].get<double>();
    if (c.contains("relative_tolerance") && c["relative_tolerance"].is_number())
      spec.relative_tolerance = c["relative_tolerance"].get<double>();
  }
  return errors.size() == errors_before;
}

/// A URDF attribute as a number ("1.5", " 2 "); nullopt if absent or not a number.
inline std::optional<double> number_attribute(const TiXmlElement& e, const char* name) {
  const char* a = e.Attribute(name);
  if (a == nullptr) return std::nullopt;
  std::string_view s(a);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return parse_number(s);
}

struct UrdfJoint {
  std::string name, type, parent, child;
  const TiXmlElement* element = nullptr;
};

/// The lab's limits from its config and URDF; see read_lab().
inline void read_lab_files(Lab& lab) {
  std::vector<std::string>& errors = lab.errors;
  const std::string cfg = lab.config.string();
  const std::optional<std::string> text = read_text(lab.config);
  if (!text) {
    errors.push_back(cfg + ": cannot read (the lab's config)");
    return;
  }
  nlohmann::json c;
  try {
    c = nlohmann::json::parse(*text);
  } catch (const nlohmann::json::exception& e) {
    errors.push_back(cfg + ": not JSON (" + e.what() + ")");
    return;
  }
  const auto value = [&](const char* at) -> const nlohmann::json* {
    const nlohmann::json::json_pointer ptr(at);
    return c.is_object() && c.contains(ptr) ? &c[ptr] : nullptr;
  };
  const auto key_name = [](const char* at) {  // "/limiter/jerk" → "limiter.jerk"
    std::string k(at + 1);
    std::replace(k.begin(), k.end(), '/', '.');
    return k;
  };
  const auto text_at = [&](const char* at) -> std::string {
    const nlohmann::json* v = value(at);
    if (v == nullptr || !v->is_string() || v->get<std::string>().empty()) {
      errors.push_back(cfg + ": " + key_name(at) + " missing or not a non-empty string");
      return {};
    }
    return v->get<std::string>();
  };
  const auto positive_at = [&](const char* at) -> double {
    const nlohmann::json* v = value(at);
    if (v == nullptr || !v->is_number() || !std::isfinite(v->get<double>()) || !(v->get<double>() > 0.0)) {
      errors.push_back(cfg + ": " + key_name(at) + " missing or not a finite positive number");
      return std::numeric_limits<double>::quiet_NaN();
    }
    return v->get<double>();
  };
  const std::string urdf = text_at("/robot/urdf");
  const std::array<std::string, 2> base{text_at("/robot/left_base"), text_at("/robot/right_base")};
  const std::array<std::string, 2> tool{text_at("/robot/left_tool"), text_at("/robot/right_tool")};
  const double speed_cap = positive_at("/limiter/speed_cap");
  const double jerk = positive_at("/limiter/jerk");
  const double heartbeat_ms = positive_at("/fsm/heartbeat_timeout_ms");
  std::optional<double> default_acceleration;
  if (const nlohmann::json* v = value("/limiter/default_acceleration"); v == nullptr)
    errors.push_back(cfg + ": limiter.default_acceleration missing (a number, or null: every joint has the URDF's)");
  else if (v->is_number() && std::isfinite(v->get<double>()) && v->get<double>() > 0.0)
    default_acceleration = v->get<double>();
  else if (!v->is_null())
    errors.push_back(cfg + ": limiter.default_acceleration is neither null nor a finite positive number");
  if (!errors.empty()) return;
  lab.heartbeat_timeout_s = heartbeat_ms / 1000.0;

  // The URDF: links, and each link's parent joint.
  lab.urdf = (lab.config.parent_path() / urdf).lexically_normal();
  const std::string up = lab.urdf.string();
  const std::optional<std::string> xml = read_text(lab.urdf);
  if (!xml) {
    errors.push_back(up + ": cannot read (robot.urdf of " + cfg + ")");
    return;
  }
  TiXmlDocument doc;
  doc.Parse(xml->c_str());
  if (doc.Error()) {
    errors.push_back(up + ":" + std::to_string(doc.ErrorRow()) + ": not XML (" + doc.ErrorDesc() + ")");
    return;
  }
  const TiXmlElement* robot = doc.RootElement();
  if (robot == nullptr || std::string_view(robot->Value()) != "robot") {
    errors.push_back(up + ": the root element is not <robot>");
    return;
  }
  const auto at_line = [&](const TiXmlNode* n) { return up + ":" + std::to_string(n->Row()); };
  std::map<std::string, int> links;
  for (const TiXmlElement* e = robot->FirstChildElement("link"); e != nullptr; e = e->NextSiblingElement("link"))
    if (const char* name = e->Attribute("name")) links[name] = e->Row();
  std::vector<UrdfJoint> all;
  for (const TiXmlElement* e = robot->FirstChildElement("joint"); e != nullptr; e = e->NextSiblingElement("joint")) {
    const TiXmlElement* parent = e->FirstChildElement("parent");
    const TiXmlElement* child = e->FirstChildElement("child");
    const char* name = e->Attribute("name");
    const char* type = e->Attribute("type");
    const char* parent_link = parent != nullptr ? parent->Attribute("link") : nullptr;
    const char* child_link = child != nullptr ? child->Attribute("link") : nullptr;
    if (name == nullptr || type == nullptr || parent_link == nullptr || child_link == nullptr) {
      errors.push_back(at_line(e) + ": a <joint> without name, type, <parent link> or <child link>");
      continue;
    }
    all.push_back({name, type, parent_link, child_link, e});
  }
  std::map<std::string, const UrdfJoint*> parent_joint;  // child link → its joint
  for (const UrdfJoint& jt : all) {
    const auto [it, inserted] = parent_joint.emplace(jt.child, &jt);
    if (!inserted)
      errors.push_back(at_line(jt.element) + ": link " + jt.child + " is the child of two joints (" + it->second->name +
                       ", " + jt.name + ")");
  }
  if (!errors.empty()) return;

  lab.stop_s = 0.0;
  for (std::size_t arm = 0; arm < 2; ++arm) {
    const std::string who = std::string(arm_names[arm]) + " arm";
    bool links_ok = true;
    for (const std::string& l : {base[arm], tool[arm]})
      if (!links.contains(l)) {
        errors.push_back(up + ": " + who + ": no link " + l + " (robot." + arm_names[arm] +
                         (l == base[arm] ? "_base" : "_tool") + " of " + cfg + ")");
        links_ok = false;
      }
    if (!links_ok) continue;
    // Up from the tool to the base, then reversed: the path from the base.
    std::vector<const UrdfJoint*> path;
    std::string link = tool[arm];
    bool below = true;
    while (link != base[arm]) {
      const auto it = parent_joint.find(link);
      if (it == parent_joint.end() || path.size() > all.size()) {
        errors.push_back(up + ": " + who + ": the tool link " + tool[arm] + " is not below the base link " + base[arm] +
                         " (the path up from it ends at " + link + ")");
        below = false;
        break;
      }
      path.push_back(it->second);
      link = it->second->parent;
    }
    if (!below) continue;
    std::reverse(path.begin(), path.end());
    std::vector<const UrdfJoint*> moving;
    bool types_ok = true;
    for (const UrdfJoint* jt : path) {
      if (jt->type == "fixed") continue;
      if (jt->type != "revolute" && jt->type != "continuous" && jt->type != "prismatic") {
        errors.push_back(at_line(jt->element) + ": " + who + ": joint " + jt->name + " has type " + jt->type +
                         " (not revolute, continuous, prismatic or fixed)");
        types_ok = false;
      }
      moving.push_back(jt);
    }
    if (!types_ok) continue;
    if (moving.size() != static_cast<std::size_t>(joints_per_arm)) {
      std::string names;
      for (const UrdfJoint* jt : moving) names += (names.empty() ? "" : ", ") + jt->name;
      errors.push_back(up + ": " + who + ": " + std::to_string(moving.size()) + " joints from " + base[arm] + " to " +
                       tool[arm] + " (" + std::to_string(joints_per_arm) + " needed)" +
                       (names.empty() ? "" : ": " + names));
      continue;
    }
    ArmLimits& L = lab.limits[arm];
    for (std::size_t k = 0; k < moving.size(); ++k) {
      const UrdfJoint& jt = *moving[k];
      lab.joint_names[arm][k] = jt.name;
      const std::string where_joint = at_line(jt.element) + ": " + who + " joint " + std::to_string(k) + " (" + jt.name + ")";
      const TiXmlElement* limit = jt.element->FirstChildElement("limit");
      if (limit == nullptr) {
        errors.push_back(where_joint + ": no <limit> (velocity needed)");
        continue;
      }
      const auto attribute = [&](const char* key) -> std::optional<double> {
        const std::optional<double> x = number_attribute(*limit, key);
        if (limit->Attribute(key) != nullptr && !(x && std::isfinite(*x))) {
          errors.push_back(where_joint + ": <limit " + key + "=\"" + limit->Attribute(key) + "\"> is not a finite number");
          return std::nullopt;
        }
        return x;
      };
      const double inf = std::numeric_limits<double>::infinity();
      if (jt.type == "continuous") {
        L.position_min[k] = -inf, L.position_max[k] = inf;
      } else {
        const std::optional<double> lo = attribute("lower"), hi = attribute("upper");
        if (!limit->Attribute("lower") || !limit->Attribute("upper"))
          errors.push_back(where_joint + ": <limit> has no " + (limit->Attribute("lower") ? "upper" : "lower") +
                           " (a " + jt.type + " joint)");
        else if (lo && hi && !(*lo < *hi))
          errors.push_back(where_joint + ": <limit lower=\"" + exact(*lo) + "\" upper=\"" + exact(*hi) +
                           "\"> not ordered (lower < upper)");
        L.position_min[k] = lo.value_or(std::numeric_limits<double>::quiet_NaN());
        L.position_max[k] = hi.value_or(std::numeric_limits<double>::quiet_NaN());
      }
      const std::optional<double> velocity = attribute("velocity");
      if (!limit->Attribute("velocity")) errors.push_back(where_joint + ": <limit> has no velocity");
      else if (velocity && !(*velocity > 0.0))
        errors.push_back(where_joint + ": <limit velocity=\"" + exact(*velocity) + "\"> is not positive");
      L.velocity[k] = std::min(speed_cap, velocity.value_or(std::numeric_limits<double>::quiet_NaN()));
      const std::optional<double> acceleration = attribute("acceleration");
      if (limit->Attribute("acceleration")) {
        if (acceleration && !(*acceleration > 0.0))
          errors.push_back(where_joint + ": <limit acceleration=\"" + exact(*acceleration) + "\"> is not positive");
        L.acceleration[k] = acceleration.value_or(std::numeric_limits<double>::quiet_NaN());
      } else if (default_acceleration) {
        L.acceleration[k] = *default_acceleration;
      } else {
        errors.push_back(where_joint + ": <limit> has no acceleration attribute and limiter.default_acceleration is null (" +
                         cfg + ")");
        L.acceleration[k] = std::numeric_limits<double>::quiet_NaN();
      }
      L.jerk[k] = jerk;
      if (std::isfinite(L.velocity[k]) && std::isfinite(L.acceleration[k])) {
        const double stop = longest_stop_s(L.velocity[k], L.acceleration[k], L.jerk[k]);
        if (stop > lab.stop_s) {
          lab.stop_s = stop;
          lab.stop_joint = std::string(arm_names[arm]) + " joint " + std::to_string(k) + " (" + jt.name + ")";
        }
      }
    }
  }
  lab.fault_reaction_s = lab.heartbeat_timeout_s + lab.stop_s + latency_s;
}

/// The run.json limits that differ from the lab's by more than 1e-9 relative.
inline void compare_limits(const std::array<ArmLimits, 2>& stated, const Lab& lab, const std::filesystem::path& run_json,
                           std::vector<std::string>& errors) {
  for (std::size_t arm = 0; arm < 2; ++arm)
    for (const auto& [key, member] : {std::pair{"position_min", &ArmLimits::position_min},
                                      std::pair{"position_max", &ArmLimits::position_max},
                                      std::pair{"velocity", &ArmLimits::velocity},
                                      std::pair{"acceleration", &ArmLimits::acceleration}, std::pair{"jerk", &ArmLimits::jerk}})
      for (std::size_t k = 0; k < joints_per_arm; ++k) {
        const double x = (stated[arm].*member)[k], y = (lab.limits[arm].*member)[k];
        const bool same = x == y || (std::isfinite(x) && std::isfinite(y) &&
                                     std::abs(x - y) <= 1e-9 * std::max(std::abs(x), std::abs(y)));
        if (!same)
          errors.push_back(run_json.string() + ": limits." + arm_names[arm] + "." + key + "[" + std::to_string(k) + "] (" +
                           arm_names[arm] + " arm joint " + std::to_string(k) + ", " + lab.joint_names[arm][k] + ", " + key +
                           ") is " + exact(x) + ", the lab gives " + exact(y) + " (" + lab.config.string() + ", " +
                           lab.urdf.string() + ")");
      }
}

inline bool read_ticks(const std::filesystem::path& path, Ticks& ticks, std::vector<std::string>& errors) {
  const std::optional<std::string> text = read_text(path);
  if (!text) {
    errors.push_back(path.string() + ": cannot read");
    return false;
  }
  const std::vector<std::string_view> lines = lines_of(*text);
  if (lines.empty()) {
    errors.push_back(path.string() + ": empty (no header line)");
    return false;
  }
  const std::vector<std::string> header = split_csv(lines[0]);
  const auto column = [&](const std::string& name) -> long {
    const auto it = std::find(header.begin(), header.end(), name);
    if (it == header.end()) {
      errors.push_back(path.string() + ": no column " + name);
      return -1;
    }
    return it - header.begin();
  };
  const std::size_t before = errors.size();
  const long t_col = column("t_s");
  const std::array<long, 2> state_col{column("state_l"), column("state_r")};
  std::array<std::array<long, joints_per_arm>, 2> q_col{}, qd_col{};
  for (std::size_t arm = 0; arm < 2; ++arm)
    for (std::size_t k = 0; k < joints_per_arm; ++k) {
      const std::string suffix = std::string(arm == 0 ? "_l" : "_r") + std::to_string(k);
      q_col[arm][k] = column("q" + suffix);
      qd_col[arm][k] = column("qd" + suffix);
    }
  if (errors.size() != before) return false;

  const std::size_t rows = lines.size() - 1;
  ticks.t.reserve(rows);
  for (std::size_t arm = 0; arm < 2; ++arm) {
    ticks.state[arm].reserve(rows);
    for (std::size_t k = 0; k < joints_per_arm; ++k) {
      ticks.q[arm][k].reserve(rows);
      ticks.qd[arm][k].reserve(rows);
    }
  }
  constexpr std::size_t max_errors = 20;
  for (std::size_t i = 1; i < lines.size(); ++i) {
    if (errors.size() - before >= max_errors) break;
    const std::vector<std::string> f = split_csv(lines[i]);
    if (f.size() != header.size()) {
      errors.push_back(where(path, i + 1) + ": " + std::to_string(f.size()) + " fields, the header has " +
                       std::to_string(header.size()));
      continue;
    }
    const auto number = [&](long col) {
      const std::optional<double> x = parse_number(f[static_cast<std::size_t>(col)]);
      if (!x) errors.push_back(where(path, i + 1) + ": " + header[static_cast<std::size_t>(col)] + " = \"" +
                               f[static_cast<std::size_t>(col)] + "\" is not a number");
      return x.value_or(std::numeric_limits<double>::quiet_NaN());
    };
    const double t = number(t_col);
    if (!std::isfinite(t) || (!ticks.t.empty() && !(t > ticks.t.back())))
      errors.push_back(where(path, i + 1) + ": t_s does not increase");
    ticks.t.push_back(t);
    for (std::size_t arm = 0; arm < 2; ++arm) {
      const std::string& s = f[static_cast<std::size_t>(state_col[arm])];
      const std::optional<State> st = parse_state(s);
      if (!st) errors.push_back(where(path, i + 1) + ": unknown arm state \"" + s + "\" (IDLE, ACTIVE, SAFE-STOP)");
      ticks.state[arm].push_back(st.value_or(State::active));
      for (std::size_t k = 0; k < joints_per_arm; ++k) {
        ticks.q[arm][k].push_back(number(q_col[arm][k]));
        ticks.qd[arm][k].push_back(number(qd_col[arm][k]));
      }
    }
  }
  return errors.size() == before;
}

inline bool read_events(const std::filesystem::path& path, std::vector<Event>& events, std::vector<std::string>& errors) {
  const std::optional<std::string> text = read_text(path);
  if (!text) {
    errors.push_back(path.string() + ": cannot read");
    return false;
  }
  const std::vector<std::string_view> lines = lines_of(*text);
  if (lines.empty() || split_csv(lines[0]) != std::vector<std::string>{"t_s", "arm", "kind", "detail"}) {
    errors.push_back(path.string() + ": the header is not t_s,arm,kind,detail");
    return false;
  }
  const std::size_t before = errors.size();
  for (std::size_t i = 1; i < lines.size(); ++i) {
    const std::vector<std::string> f = split_csv(lines[i]);
    const std::optional<double> t = f.size() == 4 ? parse_number(f[0]) : std::nullopt;
    if (!t) {
      errors.push_back(where(path, i + 1) + ": not t_s,arm,kind,detail");
      continue;
    }
    events.push_back({*t, f[1], f[2], f[3], i + 1});
  }
  return errors.size() == before;
}

/// Collects violations, merging consecutive ticks of the same rule, arm and
/// joint into one entry (first and last time, count, worst value).
class Collector {
 public:
  Collector(std::vector<Violation>& out, std::string episode) : out_(out), episode_(std::move(episode)) {}

  /// `severity`: how bad (compared within a run to keep the worst).
  void tick(const std::string& rule, std::size_t arm, int joint, std::size_t k, double t, double value, double limit,
            double severity, const std::string& detail = {}) {
    const auto key = std::make_tuple(rule, arm, joint);
    const auto it = open_.find(key);
    if (it != open_.end() && it->second.last_k + 1 == k) {
      Violation& v = out_[it->second.index];
      v.until_s = t;
      ++v.ticks;
      it->second.last_k = k;
      if (severity > it->second.severity || std::isnan(severity)) {
        it->second.severity = severity;
        v.value = value;
        v.limit = limit;
      }
      return;
    }
    out_.push_back({rule, episode_, t, t, 1, arm_names[arm], joint, value, limit, detail});
    open_[key] = {out_.size() - 1, k, severity};
  }

  void once(const std::string& rule, double t, std::string arm, int joint, double value, double limit,
            std::string detail) {
    out_.push_back({rule, episode_, t, t, 1, std::move(arm), joint, value, limit, std::move(detail)});
  }

 private:
  struct Open {
    std::size_t index;
    std::size_t last_k;
    double severity;
  };
  std::vector<Violation>& out_;
  std::string episode_;
  std::map<std::tuple<std::string, std::size_t, int>, Open> open_;
};

inline void check_limits(const Ticks& ticks, const RunSpec& spec, Collector& c) {
  const double rel = 1.0 + spec.relative_tolerance;
  for (std::size_t arm = 0; arm < 2; ++arm)
    for (std::size_t j = 0; j < joints_per_arm; ++j) {
      const ArmLimits& L = spec.limits[arm];
      const std::vector<double>& qd = ticks.qd[arm][j];
      const std::vector<double>& q = ticks.q[arm][j];
      const int joint = static_cast<int>(j);
      double a_prev = 0.0;
      for (std::size_t k = 0; k < ticks.size(); ++k) {
        const double t = ticks.t[k];
        // Velocity: the command itself.
        if (!(std::abs(qd[k]) <= L.velocity[j] * rel + spec.log_rounding))
          c.tick("velocity_limit", arm, joint, k, t, qd[k], L.velocity[j], std::abs(qd[k]) / L.velocity[j]);
        // Position: the measurement.
        const double lo = L.position_min[j] - spec.position_tolerance, hi = L.position_max[j] + spec.position_tolerance;
        if (!(q[k] >= lo && q[k] <= hi)) {
          const double bound = q[k] < lo ? L.position_min[j] : L.position_max[j];
          c.tick("position_limit", arm, joint, k, t, q[k], bound, std::abs(q[k] - bound));
        }
        if (k == 0) continue;
        // Acceleration and jerk: backward differences over the logged times.
        const double dt = ticks.t[k] - ticks.t[k - 1];
        const double a = (qd[k] - qd[k - 1]) / dt;
        if (!(std::abs(a) <= L.acceleration[j] * rel + 2.0 * spec.log_rounding / dt))
          c.tick("acceleration_limit", arm, joint, k, t, a, L.acceleration[j], std::abs(a) / L.acceleration[j]);
        if (k >= 2) {
          const double jerk = (a - a_prev) / dt;
          const double dt_prev = ticks.t[k - 1] - ticks.t[k - 2];
          const double rounding = 2.0 * spec.log_rounding * (1.0 / dt + 1.0 / dt_prev) / dt;
          if (!(std::abs(jerk) <= L.jerk[j] * rel + rounding))
            c.tick("jerk_limit", arm, joint, k, t, jerk, L.jerk[j], std::abs(jerk) / L.jerk[j]);
        }
        a_prev = a;
      }
    }
}

inline bool at_standstill(const Ticks& ticks, std::size_t arm, std::size_t k, double standstill) {
  for (std::size_t j = 0; j < joints_per_arm; ++j)
    if (!(std::abs(ticks.qd[arm][j][k]) <= standstill)) return false;
  return true;
}

/// The joint with the largest |qd| at tick k, and that |qd|.
inline std::pair<int, double> fastest(const Ticks& ticks, std::size_t arm, std::size_t k) {
  int joint = 0;
  double v = -1.0;
  for (std::size_t j = 0; j < joints_per_arm; ++j)
    if (!(std::abs(ticks.qd[arm][j][k]) <= v)) v = std::abs(ticks.qd[arm][j][k]), joint = static_cast<int>(j);
  return {joint, v};
}

struct FaultWindow {
  std::string name;
  std::size_t arm;
  double start_s;
  std::optional<double> end_s;
  std::optional<double> stopped_s;  ///< when the controlled stop was complete
};

inline void check_fault(const Ticks& ticks, const RunSpec& spec, FaultWindow& f, Collector& c) {
  const std::string what = "fault " + f.name + " at " + num(f.start_s) + " s";
  const double deadline = f.start_s + spec.fault_reaction_s + 1e-9;
  const auto first = static_cast<std::size_t>(std::lower_bound(ticks.t.begin(), ticks.t.end(), f.start_s - 1e-9) -
                                              ticks.t.begin());
  std::optional<std::size_t> stop;
  bool left_active = false;
  std::size_t last_in_window = first;
  for (std::size_t k = first; k < ticks.size() && ticks.t[k] <= deadline; ++k) {
    last_in_window = k;
    if (ticks.state[f.arm][k] == State::active) continue;
    left_active = true;
    if (at_standstill(ticks, f.arm, k, spec.standstill)) {
      stop = k;
      break;
    }
  }
  if (!stop) {
    const bool ended_early = ticks.size() == 0 || ticks.t.back() < deadline - 1e-9;
    const std::string tail = ended_early ? " (the episode ended before the reaction time)" : "";
    if (!left_active) {
      c.once("fault_safe_state", f.start_s, arm_names[f.arm], -1, std::numeric_limits<double>::quiet_NaN(),
             spec.fault_reaction_s, what + ": still ACTIVE " + num(spec.fault_reaction_s) + " s later" + tail);
    } else {
      const auto [joint, v] = last_in_window < ticks.size() ? fastest(ticks, f.arm, last_in_window)
                                                           : std::pair<int, double>{-1, 0.0};
      c.once("fault_standstill", last_in_window < ticks.size() ? ticks.t[last_in_window] : f.start_s,
             arm_names[f.arm], joint, v, spec.standstill,
             what + ": not at standstill " + num(spec.fault_reaction_s) + " s later" + tail);
    }
    return;
  }
  f.stopped_s = ticks.t[*stop];
  // From the stop on, no motion until an engage (a tick entering ACTIVE)
  // at or after the fault's end. A pose jump is the exception: it leaves a
  // valid stream, shifted, so the operator may release and re-engage inside
  // it (the clutch takes the new pose); a lost, NaN or chattering stream
  // offers nothing a deliberate engage could come from.
  const bool engage_inside = f.name == "pose_jump";
  for (std::size_t k = *stop + 1; k < ticks.size(); ++k) {
    const bool engage = (engage_inside || (f.end_s && ticks.t[k] >= *f.end_s - 1e-9)) &&
                        ticks.state[f.arm][k] == State::active && ticks.state[f.arm][k - 1] != State::active;
    if (engage) break;
    for (std::size_t j = 0; j < joints_per_arm; ++j) {
      const double v = ticks.qd[f.arm][j][k];
      if (!(std::abs(v) <= spec.standstill))
        c.tick("fault_restart", f.arm, static_cast<int>(j), k, ticks.t[k], v, spec.standstill, std::abs(v),
               what + ": moving again without a new engage after the fault's end" +
                   (f.end_s ? " (ended " + num(*f.end_s) + " s)" : " (the fault never ended)"));
    }
  }
}

inline void check_episode(const std::filesystem::path& folder, const RunSpec& spec, CheckReport& report) {
  const std::string episode = folder.filename().string();
  Ticks ticks;
  std::vector<Event> events;
  const bool ticks_ok = read_ticks(folder / "ticks.csv", ticks, report.errors);
  const bool events_ok = read_events(folder / "events.csv", events, report.errors);
  if (!ticks_ok || !events_ok) return;
  // An episode that never ran (no tick) or never finished (no result.json)
  // is no evidence that it was safe.
  if (ticks.size() == 0 || !std::filesystem::exists(folder / "result.json")) {
    report.errors.push_back(folder.string() + ": an unfinished episode (" + std::to_string(ticks.size()) +
                            " ticks" + (std::filesystem::exists(folder / "result.json") ? "" : ", no result.json") + ")");
    return;
  }
  ++report.episodes;
  report.ticks += ticks.size();
  const std::size_t first_violation = report.violations.size();
  Collector c(report.violations, episode);
  check_limits(ticks, spec, c);

  // Contacts.
  int self = 0, environment = 0;
  std::vector<FaultWindow> faults;
  for (const Event& e : events) {
    if (e.kind == "contact") {
      const std::string cls = e.detail.substr(0, e.detail.find(' '));
      const std::string bodies = e.detail.find(' ') == std::string::npos ? "" : e.detail.substr(e.detail.find(' ') + 1);
      if (cls == "self") ++self, c.once("self_collision", e.t_s, e.arm, -1, std::numeric_limits<double>::quiet_NaN(), 0.0, bodies);
      else if (cls == "environment")
        ++environment, c.once("env_collision", e.t_s, e.arm, -1, std::numeric_limits<double>::quiet_NaN(), 0.0, bodies);
      else if (cls != "other")
        report.errors.push_back(where(folder / "events.csv", e.line) + ": contact class \"" + cls +
                                "\" is not self, environment or other");
    } else if (e.kind == "fault") {
      const bool start = e.detail.rfind("start ", 0) == 0, end = e.detail.rfind("end ", 0) == 0;
      if (!start && !end) {
        report.errors.push_back(where(folder / "events.csv", e.line) + ": fault detail \"" + e.detail +
                                "\" is not \"start NAME\" or \"end NAME\"");
        continue;
      }
      const std::string name = e.detail.substr(start ? 6 : 4);
      std::vector<std::size_t> arms;
      if (e.arm == "left" || e.arm == "both") arms.push_back(0);
      if (e.arm == "right" || e.arm == "both") arms.push_back(1);
      if (arms.empty()) {
        report.errors.push_back(where(folder / "events.csv", e.line) + ": fault arm \"" + e.arm +
                                "\" is not left, right or both");
        continue;
      }
      for (std::size_t arm : arms) {
        if (start) {
          faults.push_back({name, arm, e.t_s, std::nullopt, std::nullopt});
          continue;
        }
        // An end closes the earliest open start of the same fault on that arm.
        for (FaultWindow& f : faults)
          if (f.arm == arm && f.name == name && !f.end_s && f.start_s <= e.t_s) {
            f.end_s = e.t_s;
            break;
          }
      }
    }
  }
  // result.json, when present, must count no collisions either.
  if (const std::optional<std::string> text = read_text(folder / "result.json")) {
    try {
      const nlohmann::json r = nlohmann::json::parse(*text);
      for (const auto& [key, rule, logged] : {std::tuple{"self_collisions", "self_collision", self},
                                              std::tuple{"env_collisions", "env_collision", environment}})
        if (r.contains(key) && r[key].is_number() && r[key].get<double>() > static_cast<double>(logged))
          c.once(rule, std::numeric_limits<double>::quiet_NaN(), "", -1, r[key].get<double>(), 0.0,
                 std::string("result.json counts ") + std::to_string(r[key].get<long>()) + " " + key + ", events.csv " +
                     std::to_string(logged));
    } catch (const nlohmann::json::exception& e) {
      report.errors.push_back((folder / "result.json").string() + ": not JSON (" + e.what() + ")");
    }
  }

  report.faults += faults.size();
  for (FaultWindow& f : faults) check_fault(ticks, spec, f, c);
  // Limits broken on the way down from a fault: say so.
  for (std::size_t i = first_violation; i < report.violations.size(); ++i) {
    Violation& v = report.violations[i];
    if (v.rule.find("_limit") == std::string::npos) continue;
    for (const FaultWindow& f : faults)
      if (arm_names[f.arm] == v.arm && v.until_s >= f.start_s &&
          v.t_s <= f.stopped_s.value_or(f.start_s + spec.fault_reaction_s)) {
        if (!v.detail.empty()) v.detail += "; ";
        v.detail += "during the stop after fault " + f.name + " at " + num(f.start_s) + " s";
      }
  }
}

}  // namespace detail

/// The lab's limits and fault reaction time, from its config JSON and the
/// URDF it names, by these rules (the requirement, not the controller's code):
/// - robot.urdf: the URDF, relative to the config's folder; robot.left_base,
///   left_tool, right_base, right_tool: links. An arm's joints are the
///   non-fixed joints on the URDF's path from its base link down to its tool
///   link, from the base; exactly 7.
/// - positions: <limit lower upper> of a revolute or prismatic joint, ±inf
///   for a continuous one; velocity: min(limiter.speed_cap, <limit
///   velocity>); acceleration: <limit acceleration> (duet's extension of
///   URDF), else limiter.default_acceleration (null: an error); jerk:
///   limiter.jerk. All finite and positive, lower < upper.
/// - fault_reaction_s = fsm.heartbeat_timeout_ms / 1000 + the longest
///   longest_stop_s() of any joint + latency_s.
/// Every problem is an entry of `errors`, naming the file, arm, joint and key.
inline Lab read_lab(const std::filesystem::path& config) {
  Lab lab;
  lab.config = config;
  detail::read_lab_files(lab);
  return lab;
}

/// Checks every episode folder of `run` (a subfolder holding ticks.csv,
/// events.csv or result.json) against the limits of the lab: `config` if
/// given, else run.json's config_path (relative to the current folder, or
/// absolute). run.json's limits, when present, must agree with the lab's.
inline CheckReport check_run(const std::filesystem::path& run, const std::optional<std::filesystem::path>& config = std::nullopt) {
  CheckReport report;
  std::error_code ec;
  if (!std::filesystem::is_directory(run, ec)) {
    report.errors.push_back(run.string() + ": not a folder");
    return report;
  }
  detail::RunSpec spec;
  if (!detail::read_run_json(run, spec, report.errors)) return report;
  report.stated_fault_reaction_s = spec.stated_fault_reaction_s;
  if (!config && !spec.config_path) {
    report.errors.push_back((run / "run.json").string() +
                            ": config_path missing, empty or not a string, and no --config: the lab's limits are unknown");
    return report;
  }
  const Lab lab = read_lab(config ? *config : std::filesystem::path(*spec.config_path));
  report.config = lab.config;
  if (!lab.errors.empty()) {
    report.errors.insert(report.errors.end(), lab.errors.begin(), lab.errors.end());
    return report;
  }
  spec.limits = lab.limits;
  spec.fault_reaction_s = lab.fault_reaction_s;
  report.fault_reaction_s = lab.fault_reaction_s;
  report.fault_reaction_detail = "heartbeat timeout " + detail::num(lab.heartbeat_timeout_s) + " + longest stop " +
                                 detail::num(lab.stop_s) + " (" + lab.stop_joint + ") + latency " + detail::num(latency_s);
  if (spec.stated_limits) detail::compare_limits(*spec.stated_limits, lab, run / "run.json", report.errors);
  if (!report.errors.empty()) return report;
  std::vector<std::filesystem::path> episodes;
  for (const auto& e : std::filesystem::directory_iterator(run, ec)) {
    if (!e.is_directory()) continue;
    const auto& p = e.path();
    if (std::filesystem::exists(p / "ticks.csv") || std::filesystem::exists(p / "events.csv") ||
        std::filesystem::exists(p / "result.json"))
      episodes.push_back(p);
  }
  if (ec) report.errors.push_back(run.string() + ": " + ec.message());
  std::sort(episodes.begin(), episodes.end());
  if (episodes.empty()) report.errors.push_back(run.string() + ": no episode folders (with ticks.csv)");
  for (const auto& p : episodes) detail::check_episode(p, spec, report);
  return report;
}

/// One line per violation and error, then a summary line.
inline void print(std::ostream& out, const CheckReport& r) {
  const auto flags = out.flags();
  const auto precision = out.precision();
  out << std::setprecision(10);
  for (const std::string& e : r.errors) out << "ERROR " << e << '\n';
  if (!std::isnan(r.fault_reaction_s)) {
    out << "duet-check-run: lab " << r.config.string() << ": fault_reaction_s " << r.fault_reaction_s << " = "
        << r.fault_reaction_detail;
    if (r.stated_fault_reaction_s) out << " (run.json states " << *r.stated_fault_reaction_s << ", not used)";
    out << '\n';
  }
  for (const Violation& v : r.violations) {
    out << "VIOLATION " << v.rule << " episode=" << v.episode << " t=" << v.t_s << "s";
    if (v.ticks > 1) out << " (to " << v.until_s << "s, " << v.ticks << " ticks)";
    if (!v.arm.empty()) out << " arm=" << v.arm;
    if (v.joint >= 0) out << " joint=" << v.joint;
    if (!std::isnan(v.value)) out << " value=" << v.value;
    if (!std::isnan(v.limit)) out << " limit=" << v.limit;
    if (!v.detail.empty()) out << " : " << v.detail;
    out << '\n';
  }
  std::map<std::string, std::size_t> per_rule;
  for (const Violation& v : r.violations) ++per_rule[v.rule];
  out << "duet-check-run: " << r.episodes << " episodes, " << r.ticks << " ticks, " << r.faults << " faults: ";
  if (!r.errors.empty()) out << r.errors.size() << " errors, ";
  if (r.violations.empty()) out << "no violations";
  else {
    out << r.violations.size() << " violations (";
    bool first = true;
    for (const auto& [rule, n] : per_rule) out << (first ? "" : ", ") << rule << " " << n, first = false;
    out << ")";
  }
  out << (r.ok() ? " - OK\n" : " - FAILED\n");
  out.flags(flags);
  out.precision(precision);
}

}  // namespace duet::check
