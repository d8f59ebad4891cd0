#pragma once
/// @file
/// Loading chains from URDF through urdfdom, validated after parsing.
///
/// urdfdom fills in defaults silently (a missing `lower` becomes 0, a missing
/// `<limit>` of a continuous joint becomes velocity 0), so duet first checks
/// the XML itself: every number finite, every limit a moving joint needs
/// present, every name unique. Errors name the file, the element and its line.

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdlib>
#include <cmath>
#include <expected>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>
#include <urdf_parser/urdf_parser.h>

#include <duet/model/chain.hpp>
#include <duet/model/model_error.hpp>

namespace duet {

namespace detail {

/// No number in a robot description is larger than this (lengths [m],
/// limits, masses); anything beyond is a typo or an attack.
inline constexpr double max_plausible_magnitude = 1e6;

/// Attributes that hold numbers, and how many each holds.
inline int expected_number_count(std::string_view attribute) {
  static const std::map<std::string_view, int> counts = {
      {"xyz", 3},        {"rpy", 3},         {"size", 3},     {"scale", 3},
      {"rgba", 4},       {"lower", 1},       {"upper", 1},    {"effort", 1},
      {"velocity", 1},   {"acceleration", 1}, {"value", 1},   {"ixx", 1},
      {"ixy", 1},        {"ixz", 1},         {"iyy", 1},      {"iyz", 1},
      {"izz", 1},        {"radius", 1},      {"length", 1},   {"damping", 1},
      {"friction", 1},   {"soft_lower_limit", 1}, {"soft_upper_limit", 1},
      {"k_position", 1}, {"k_velocity", 1},  {"rising", 1},   {"falling", 1},
      {"multiplier", 1}, {"offset", 1}};
  const auto it = counts.find(attribute);
  return it == counts.end() ? 0 : it->second;
}

/// Offset of the first byte that breaks UTF-8 (or is NUL), or npos. TinyXML
/// trusts a lead byte's length and reads past the end of a text that stops
/// inside a multi-byte sequence (the fuzzer found it), so the loader checks
/// the encoding before TinyXML sees the text.
inline std::size_t first_invalid_utf8(std::string_view text) noexcept {
  std::size_t i = 0;
  while (i < text.size()) {
    const auto byte = static_cast<unsigned char>(text[i]);
    std::size_t length = 0;
    if (byte == 0x00) return i;
    if (byte < 0x80) length = 1;
    else if (byte >= 0xC2 && byte <= 0xDF) length = 2;
    else if (byte >= 0xE0 && byte <= 0xEF) length = 3;
    else if (byte >= 0xF0 && byte <= 0xF4) length = 4;
    else return i;
    if (i + length > text.size()) return i;
    for (std::size_t k = 1; k < length; ++k)
      if ((static_cast<unsigned char>(text[i + k]) & 0xC0) != 0x80) return i;
    i += length;
  }
  return std::string_view::npos;
}

inline std::string describe(const TiXmlElement* element) {
  // "joint 'joint_2' <limit> (line 58)": the named ancestor, then the element.
  std::string named;
  std::string inner;
  for (const TiXmlElement* e = element; e != nullptr; e = e->Parent() ? e->Parent()->ToElement() : nullptr) {
    const std::string tag = e->Value();
    if ((tag == "joint" || tag == "link") && e->Attribute("name")) {
      named = tag + " '" + e->Attribute("name") + "'";
      break;
    }
    if (tag == "robot") break;
    inner = "<" + tag + ">" + (inner.empty() ? "" : " ") + inner;
  }
  std::string out = named;
  if (!inner.empty()) out += (out.empty() ? "" : " ") + inner;
  if (out.empty()) out = std::string("<") + element->Value() + ">";
  return out + " (line " + std::to_string(element->Row()) + ")";
}

/// Parses the whitespace-separated numbers of one attribute.
inline std::expected<std::vector<double>, std::string> parse_numbers(std::string_view text) {
  std::vector<double> values;
  std::size_t i = 0;
  while (i < text.size()) {
    while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
    if (i == text.size()) break;
    std::size_t end = i;
    while (end < text.size() && !std::isspace(static_cast<unsigned char>(text[end]))) ++end;
    const std::string_view token = text.substr(i, end - i);
    double value = 0.0;
    const char* first = token.data();
    if (!token.empty() && token.front() == '+') ++first;  // from_chars rejects a leading '+'
    const auto [ptr, ec] = std::from_chars(first, token.data() + token.size(), value);
    if (ec != std::errc{} || ptr != token.data() + token.size() || !std::isfinite(value))
      return std::unexpected("'" + std::string(token) + "'");
    values.push_back(value);
    i = end;
  }
  return values;
}

inline std::expected<void, ModelError> check_numbers(const TiXmlElement* element,
                                                     const std::string& file) {
  for (const TiXmlAttribute* a = element->FirstAttribute(); a != nullptr; a = a->Next()) {
    const int count = expected_number_count(a->Name());
    if (count == 0) continue;
    const auto values = parse_numbers(a->Value());
    if (!values)
      return std::unexpected(ModelError{ModelErrorCode::not_finite, file, describe(element),
                                        std::string("attribute '") + a->Name() + "' holds " +
                                            values.error() + ", not a finite number"});
    // Finite is not enough: offsets of 1e300 m overflow forward kinematics.
    for (const double v : *values)
      if (std::abs(v) > max_plausible_magnitude)
        return std::unexpected(ModelError{ModelErrorCode::out_of_range, file, describe(element),
                                          std::string("attribute '") + a->Name() + "'=\"" + a->Value() +
                                              "\" exceeds 1e6 in magnitude"});
    if (static_cast<int>(values->size()) != count)
      return std::unexpected(ModelError{
          ModelErrorCode::not_finite, file, describe(element),
          std::string("attribute '") + a->Name() + "'=\"" + a->Value() + "\" needs " +
              std::to_string(count) + (count == 1 ? " number" : " numbers")});
  }
  for (const TiXmlElement* child = element->FirstChildElement(); child != nullptr;
       child = child->NextSiblingElement())
    if (auto ok = check_numbers(child, file); !ok) return ok;
  return {};
}

/// What the XML check learns beyond what urdfdom keeps.
struct UrdfExtras {
  std::map<std::string, double> acceleration_limit;  ///< by joint name
  std::map<std::string, int> joint_line;            ///< where each joint is declared
};

inline std::expected<UrdfExtras, ModelError> check_urdf_xml(const TiXmlElement* robot,
                                                            const std::string& file) {
  if (auto ok = check_numbers(robot, file); !ok) return std::unexpected(ok.error());
  UrdfExtras extras;
  std::set<std::string> links;
  std::set<std::string> joints;
  std::map<std::string, std::pair<std::string, const TiXmlElement*>> parent_of;  // child -> (parent, joint)
  auto missing = [&](const TiXmlElement* e, std::string what) {
    return std::unexpected(ModelError{ModelErrorCode::missing_attribute, file, describe(e), std::move(what)});
  };
  for (const TiXmlElement* e = robot->FirstChildElement(); e != nullptr; e = e->NextSiblingElement()) {
    const std::string tag = e->Value();
    if (tag != "link" && tag != "joint") continue;
    const char* name = e->Attribute("name");
    if (name == nullptr || *name == '\0') return missing(e, "a " + tag + " needs a name");
    auto& names = tag == "link" ? links : joints;
    if (!names.insert(name).second)
      return std::unexpected(ModelError{ModelErrorCode::duplicate_name, file, describe(e),
                                        "another " + tag + " is already called '" + name + "'"});
    if (tag == "link") continue;
    extras.joint_line[name] = e->Row();

    const char* type_attr = e->Attribute("type");
    if (type_attr == nullptr) return missing(e, "a joint needs a type");
    const std::string type = type_attr;
    static const std::set<std::string> known = {"revolute", "continuous", "prismatic",
                                                "fixed", "floating", "planar"};
    if (!known.contains(type))
      return std::unexpected(ModelError{ModelErrorCode::unsupported_joint, file, describe(e),
                                        "unknown joint type '" + type + "'"});
    for (const char* link : {"parent", "child"}) {
      const TiXmlElement* ref = e->FirstChildElement(link);
      if (ref == nullptr || ref->Attribute("link") == nullptr)
        return missing(e, std::string("a joint needs <") + link + " link=\"…\"/>");
    }
    const std::string parent = e->FirstChildElement("parent")->Attribute("link");
    const std::string child = e->FirstChildElement("child")->Attribute("link");
    if (!parent_of.emplace(child, std::pair{parent, e}).second)
      return std::unexpected(ModelError{ModelErrorCode::not_urdf, file, describe(e),
                                        "link '" + child + "' already has a parent joint"});
    if (type != "revolute" && type != "continuous" && type != "prismatic") continue;
    const TiXmlElement* limit = e->FirstChildElement("limit");
    const bool ranged = type != "continuous";
    const std::string needs = ranged ? "lower, upper, velocity and effort" : "velocity and effort";
    if (limit == nullptr)
      return missing(e, "a " + type + " joint needs <limit> with " + needs);
    for (const char* attribute : {"lower", "upper", "velocity", "effort"}) {
      if (!ranged && (std::string_view(attribute) == "lower" || std::string_view(attribute) == "upper"))
        continue;
      if (limit->Attribute(attribute) == nullptr)
        return missing(limit, std::string("<limit> of a ") + type + " joint needs '" + attribute +
                                  "' (urdfdom would silently use 0)");
    }
    if (const char* acceleration = limit->Attribute("acceleration"))
      extras.acceleration_limit[name] = std::strtod(acceleration, nullptr);
  }
  // The joints must form a tree before urdfdom sees them: it accepts a joint
  // from a link to itself (and a walk up from there never ends), and it leaks
  // the links of a cycle.
  for (const auto& [child, edge] : parent_of) {
    for (const std::string& link : {child, edge.first})
      if (!links.contains(link))
        return std::unexpected(ModelError{ModelErrorCode::unknown_link, file, describe(edge.second),
                                          "link '" + link + "' is not declared"});
    std::size_t steps = 0;
    for (auto up = parent_of.find(child); up != parent_of.end(); up = parent_of.find(up->second.first))
      if (++steps > parent_of.size())
        return std::unexpected(ModelError{ModelErrorCode::not_urdf, file, describe(edge.second),
                                          "the joints above link '" + child + "' form a cycle"});
  }
  return extras;
}

inline Eigen::Isometry3d to_isometry(const urdf::Pose& pose) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() << pose.position.x, pose.position.y, pose.position.z;
  T.linear() = Eigen::Quaterniond(pose.rotation.w, pose.rotation.x, pose.rotation.y, pose.rotation.z)
                   .normalized()
                   .toRotationMatrix();
  return T;
}

}  // namespace detail

/// A parsed and validated URDF from which chains are extracted. Immutable;
/// cheap to copy (the urdfdom model is shared).
class UrdfDescription {
 public:
  static std::expected<UrdfDescription, ModelError> from_file(const std::filesystem::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in)
      return std::unexpected(ModelError{ModelErrorCode::file_not_found, path.string(), {},
                                        "cannot open the file for reading"});
    std::ostringstream text;
    text << in.rdbuf();
    return from_string(text.str(), path.string());
  }

  /// `source` names the text in errors (a file name, or "<string>").
  static std::expected<UrdfDescription, ModelError> from_string(const std::string& xml,
                                                                std::string source = "<string>") {
    if (const std::size_t bad = detail::first_invalid_utf8(xml); bad != std::string_view::npos)
      return std::unexpected(ModelError{ModelErrorCode::not_xml, source, "byte " + std::to_string(bad),
                                        "not valid UTF-8 (or a NUL byte)"});
    TiXmlDocument document;
    document.Parse(xml.c_str(), nullptr, TIXML_ENCODING_UTF8);
    if (document.Error())
      return std::unexpected(ModelError{
          ModelErrorCode::not_xml, source, "line " + std::to_string(document.ErrorRow()),
          std::string(document.ErrorDesc() ? document.ErrorDesc() : "malformed XML")});
    const TiXmlElement* robot = document.RootElement();
    if (robot == nullptr || std::string_view(robot->Value()) != "robot")
      return std::unexpected(ModelError{ModelErrorCode::not_urdf, source, {},
                                        "the root element must be <robot>"});
    auto extras = detail::check_urdf_xml(robot, source);
    if (!extras) return std::unexpected(extras.error());

    urdf::ModelInterfaceSharedPtr model;
    try {
      model = urdf::parseURDF(xml);
    } catch (const std::exception& e) {
      return std::unexpected(ModelError{ModelErrorCode::not_urdf, source, {},
                                        std::string("urdfdom threw: ") + e.what()});
    }
    if (!model)
      return std::unexpected(ModelError{ModelErrorCode::not_urdf, source, {},
                                        "urdfdom rejected the robot (its log says why)"});
    UrdfDescription description;
    description.source_ = std::move(source);
    description.model_ = std::move(model);
    description.extras_ = std::move(*extras);
    return description;
  }

  /// The chain from `base_link` down to `tip_link`.
  template <int N = Eigen::Dynamic>
  [[nodiscard]] std::expected<Chain<N>, ModelError> chain(const std::string& base_link,
                                                          const std::string& tip_link) const {
    auto segments = path(base_link, tip_link);
    if (!segments) return std::unexpected(segments.error());
    auto chain = Chain<N>::build(base_link, *segments);
    if (!chain) {
      // The chain builder knows the joint, the file knows where it is.
      ModelError error = chain.error();
      error.file = source_;
      for (const Segment& s : *segments)
        if (error.element == detail::joint_element(s.joint_name))
          if (const auto line = extras_.joint_line.find(s.joint_name); line != extras_.joint_line.end())
            error.element += " (line " + std::to_string(line->second) + ")";
      return std::unexpected(std::move(error));
    }
    return chain;
  }

  /// The rigid transform from `from_link` to `to_link` (below it), for
  /// mounts such as torso → arm base. Every joint between must be fixed.
  [[nodiscard]] std::expected<Eigen::Isometry3d, ModelError> fixed_transform(
      const std::string& from_link, const std::string& to_link) const {
    auto segments = path(from_link, to_link);
    if (!segments) return std::unexpected(segments.error());
    Eigen::Isometry3d from_T_to = Eigen::Isometry3d::Identity();
    for (const Segment& s : *segments) {
      if (s.type != JointType::fixed)
        return std::unexpected(ModelError{ModelErrorCode::not_a_chain, source_,
                                          detail::joint_element(s.joint_name),
                                          "'" + to_link + "' is not rigidly attached to '" +
                                              from_link + "': this joint moves"});
      from_T_to = from_T_to * s.parent_T_joint;
    }
    return from_T_to;
  }

  [[nodiscard]] const std::string& source() const noexcept { return source_; }
  [[nodiscard]] std::string root_link() const { return model_->getRoot()->name; }
  [[nodiscard]] bool has_link(const std::string& name) const { return model_->getLink(name) != nullptr; }
  [[nodiscard]] std::vector<std::string> link_names() const {
    std::vector<std::string> names;
    for (const auto& [name, link] : model_->links_) names.push_back(name);
    return names;
  }
  /// The underlying urdfdom model, for geometry and anything duet does not wrap.
  [[nodiscard]] const urdf::ModelInterface& urdf() const noexcept { return *model_; }

 private:
  UrdfDescription() = default;

  /// The joints from `base_link` down to `tip_link`, base first.
  std::expected<std::vector<Segment>, ModelError> path(const std::string& base_link,
                                                       const std::string& tip_link) const {
    for (const std::string* name : {&base_link, &tip_link})
      if (!model_->getLink(*name))
        return std::unexpected(ModelError{ModelErrorCode::unknown_link, source_, "link '" + *name + "'",
                                          "the robot '" + model_->getName() + "' has no such link"});
    std::vector<Segment> segments;
    for (urdf::LinkConstSharedPtr link = model_->getLink(tip_link); link->name != base_link;
         link = link->getParent()) {
      const urdf::JointConstSharedPtr& joint = link->parent_joint;
      if (!joint || !link->getParent())
        return std::unexpected(ModelError{ModelErrorCode::not_a_chain, source_,
                                          "link '" + tip_link + "'",
                                          "is not below '" + base_link + "'"});
      auto segment = to_segment(*joint);
      if (!segment) return std::unexpected(segment.error());
      segments.push_back(std::move(*segment));
    }
    std::reverse(segments.begin(), segments.end());
    return segments;
  }

  std::expected<Segment, ModelError> to_segment(const urdf::Joint& joint) const {
    Segment s;
    s.joint_name = joint.name;
    s.child_link = joint.child_link_name;
    s.parent_T_joint = detail::to_isometry(joint.parent_to_joint_origin_transform);
    s.axis = Eigen::Vector3d(joint.axis.x, joint.axis.y, joint.axis.z);
    switch (joint.type) {
      case urdf::Joint::REVOLUTE: s.type = JointType::revolute; break;
      case urdf::Joint::CONTINUOUS: s.type = JointType::continuous; break;
      case urdf::Joint::PRISMATIC: s.type = JointType::prismatic; break;
      case urdf::Joint::FIXED: s.type = JointType::fixed; break;
      default:
        return std::unexpected(ModelError{ModelErrorCode::unsupported_joint, source_,
                                          detail::joint_element(joint.name),
                                          "floating and planar joints cannot be part of a serial chain"});
    }
    if (joint.limits) {
      s.limits.lower = joint.limits->lower;
      s.limits.upper = joint.limits->upper;
      s.limits.velocity = joint.limits->velocity;
      s.limits.effort = joint.limits->effort;
    }
    if (const auto it = extras_.acceleration_limit.find(joint.name); it != extras_.acceleration_limit.end())
      s.limits.acceleration = it->second;
    return s;
  }

  std::string source_;
  urdf::ModelInterfaceSharedPtr model_;
  detail::UrdfExtras extras_;
};

/// Loads the chain `base_link` → `tip_link` of a URDF file as a `Chain<N>`.
template <int N = Eigen::Dynamic>
std::expected<Chain<N>, ModelError> load_chain(const std::filesystem::path& urdf_file,
                                               const std::string& base_link,
                                               const std::string& tip_link) {
  auto description = UrdfDescription::from_file(urdf_file);
  if (!description) return std::unexpected(description.error());
  return description->template chain<N>(base_link, tip_link);
}

}  // namespace duet
