#pragma once
/// @file
/// Loading chains from URDF through urdfdom, validated after parsing.
///
/// urdfdom fills in defaults silently (a missing `lower` becomes 0, a missing
/// `<limit>` of a continuous joint becomes velocity 0), so duet first checks
/// the XML itself: every number finite, every limit a moving joint needs
/// present, every name unique. Errors name the file, the element and its line.
///
/// Hostile files: TinyXML parses recursively and some of its steps grow
/// faster than the text, so before any parser sees the text the loader
/// bounds its size (`max_urdf_bytes`), the nesting of its elements
/// (`max_urdf_element_depth`), the attributes of one element
/// (`max_urdf_attributes`) and the number of links and joints in one
/// linear pass. Every check of its own is
/// linear in the size of the description (hash maps, one walk per link).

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
#include <string>
#include <string_view>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include <Eigen/Geometry>
#include <urdf_parser/urdf_parser.h>

#include <duet/model/chain.hpp>
#include <duet/model/model_error.hpp>

namespace duet {

/// The largest URDF text the loader reads [bytes]. Robot descriptions are
/// kilobytes (meshes live in their own files); Kinova's Gen3 is 9 KB.
inline constexpr std::size_t max_urdf_bytes = std::size_t{16} << 20;
/// The deepest element nesting the loader hands to TinyXML, whose parser
/// recurses once per level (a real URDF nests 5 or 6 deep: robot, link,
/// visual, geometry, mesh; <gazebo> blocks a few more).
inline constexpr int max_urdf_element_depth = 64;
/// The most attributes one element may have (TinyXML checks each new one
/// against all before it; a URDF element has at most 6).
inline constexpr int max_urdf_attributes = 64;
/// The most links, and the most joints, of one description. A humanoid with
/// hands has about a hundred; urdfdom's tree building and the chain builder
/// grow faster than linearly beyond tens of thousands (32 000 joints take
/// seconds there), so larger files are refused before any parser runs.
inline constexpr int max_urdf_links = 10000;
inline constexpr int max_urdf_joints = 10000;

namespace detail {

/// Bounds the shape of `text` as TinyXML 2.6 will see it, in one pass and
/// without recursion: the nesting depth of elements, the attribute count of
/// each and the number of links and joints (children of the root). The
/// lexical rules are TinyXML's own (TiXmlNode::Identify and the Parse
/// functions it dispatches to, GetEntity included), so the depth counted is the depth
/// TinyXML reaches for every prefix it parses: comments end at the first
/// "-->", CDATA at the first "]]>", "<!…" and "<?…" (other than "<?xml") at
/// the first '>' (so a processing instruction that holds a '>' does not hide
/// what follows it), "<?xml" declarations honour the quotes of their
/// version/encoding/standalone values, start tags honour quoted attribute
/// values and "</" closes one element. Where TinyXML stops with an error
/// nothing beyond matters: the scan may then count too much, never too little
/// of what TinyXML parsed.
inline std::expected<void, ModelError> check_xml_shape(std::string_view text, const std::string& source,
                                                       int max_depth = max_urdf_element_depth) {
  const std::size_t n = text.size();
  const auto at = [&](std::size_t i) { return i < n ? static_cast<unsigned char>(text[i]) : 0u; };
  const auto is_space = [](unsigned c) { return c != 0 && std::isspace(static_cast<int>(c)) != 0; };
  // TinyXML's IsAlpha: ASCII letters, and every byte from 127 up.
  const auto is_name_start = [](unsigned c) {
    return c >= 127 || c == '_' || (c != 0 && std::isalpha(static_cast<int>(c)) != 0);
  };
  const auto is_name_char = [&](unsigned c) {
    return is_name_start(c) || c == '-' || c == '.' || c == ':' || (c >= '0' && c <= '9');
  };
  const auto starts_with = [&](std::size_t i, std::string_view prefix, bool ignore_case) {
    if (n - i < prefix.size()) return false;
    for (std::size_t k = 0; k < prefix.size(); ++k) {
      const auto a = static_cast<unsigned char>(text[i + k]);
      const auto b = static_cast<unsigned char>(prefix[k]);
      if (ignore_case ? std::tolower(a) != std::tolower(b) : a != b) return false;
    }
    return true;
  };
  const auto past = [&](std::size_t from, std::string_view end) {  // just past the next `end`, or n
    const std::size_t found = text.find(end, from);
    return found == std::string_view::npos ? n : found + end.size();
  };
  const auto line_of = [&](std::size_t i) {
    return "line " + std::to_string(1 + std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(i), '\n'));
  };
  // TiXmlBase::GetEntity, for text and quoted values: "&#x…;" and "&#…;"
  // jump to the first ';' when every character between it and the last 'x'
  // (or '#') before it is a digit, and so jump over any '<', '>' or quote
  // in between ("&#x</a>x1;" is one character to TinyXML). Returns where
  // TinyXML reads on, or npos where it stops with an error.
  const auto past_ampersand = [&](std::size_t i) -> std::size_t {
    if (at(i + 1) != '#' || at(i + 2) == 0) return i + 1;  // a named entity or a lone '&'
    const bool hex = at(i + 2) == 'x';
    if (hex && at(i + 3) == 0) return std::string_view::npos;
    const std::size_t semicolon = text.find(';', i + (hex ? 3 : 2));
    if (semicolon == std::string_view::npos) return std::string_view::npos;
    for (std::size_t q = semicolon - 1; at(q) != (hex ? 'x' : '#'); --q)
      if (!(hex ? std::isxdigit(static_cast<int>(at(q))) : std::isdigit(static_cast<int>(at(q)))))
        return std::string_view::npos;
    return semicolon + 1;
  };
  // Character data up to the next '<' (ReadText with end "<"), or npos.
  const auto next_markup = [&](std::size_t i) -> std::size_t {
    while (i < n && at(i) != '<') {
      if (at(i) != '&') ++i;
      else if ((i = past_ampersand(i)) == std::string_view::npos) return i;
    }
    return i < n ? i : std::string_view::npos;
  };
  // A quoted value from just past its opening quote (ReadText with end
  // `quote`): just past the closing quote, n at the end, npos on an error.
  const auto past_quoted = [&](std::size_t i, unsigned quote) -> std::size_t {
    while (i < n && at(i) != quote) {
      if (at(i) != '&') ++i;
      else if ((i = past_ampersand(i)) == std::string_view::npos) return i;
    }
    return i < n ? i + 1 : n;
  };
  // TiXmlDeclaration::Parse: only these three names take (quoted) values.
  const auto past_declaration = [&](std::size_t i) -> std::size_t {
    while (i < n) {
      if (at(i) == '>') return i + 1;
      while (is_space(at(i))) ++i;
      if (starts_with(i, "version", true) || starts_with(i, "encoding", true) ||
          starts_with(i, "standalone", true)) {
        while (is_name_char(at(i))) ++i;
        while (is_space(at(i))) ++i;
        if (at(i) != '=') return n;  // TinyXML stops here
        ++i;
        while (is_space(at(i))) ++i;
        if (at(i) == '"' || at(i) == '\'') {
          if ((i = past_quoted(i + 1, at(i))) == std::string_view::npos) return i;
        } else {
          for (; i < n && !is_space(at(i)) && at(i) != '/' && at(i) != '>'; ++i)
            if (at(i) == '"' || at(i) == '\'') return n;  // TinyXML stops here
        }
      } else {
        while (i < n && at(i) != '>' && !is_space(at(i))) ++i;
      }
    }
    return n;
  };

  int depth = 0;
  int links = 0;
  int joints = 0;
  std::size_t i = 0;
  // Text between markup is read as TinyXML reads it inside an element; at
  // the top level TinyXML stops at any text, and a plain search counts more.
  while ((i = depth > 0 ? next_markup(i) : text.find('<', i)) < n) {
    if (starts_with(i, "<?xml", true)) {
      i = past_declaration(i + 5);
    } else if (starts_with(i, "<!--", false)) {
      i = past(i + 4, "-->");
    } else if (starts_with(i, "<![CDATA[", false)) {
      i = past(i + 9, "]]>");
    } else if (depth > 0 && starts_with(i, "</", false)) {
      --depth;
      i = past(i + 2, ">");
    } else if (is_name_start(at(i + 1))) {
      // A start tag: up to the first '>' outside quotes; "/>" closes it.
      const std::size_t start = i;
      std::size_t name_end = i + 1;
      while (is_name_char(at(name_end))) ++name_end;
      const std::string_view name = text.substr(i + 1, name_end - i - 1);
      if (depth == 1 && ((name == "link" && ++links > max_urdf_links) ||
                         (name == "joint" && ++joints > max_urdf_joints)))
        return std::unexpected(ModelError{
            ModelErrorCode::too_large, source, line_of(start),
            "more than " + std::to_string(name == "link" ? max_urdf_links : max_urdf_joints) + " " +
                std::string(name) + "s"});
      // The element sits one level below the open ones, empty or not (and
      // TinyXML enters its Parse even when its start tag turns out broken).
      if (depth + 1 > max_depth)
        return std::unexpected(ModelError{ModelErrorCode::too_deep, source, line_of(start),
                                          "elements nest more than " + std::to_string(max_depth) + " deep"});
      int attributes = 0;
      for (++i; i < n && at(i) != '>'; ++i) {
        if (at(i) == '=') ++attributes;
        if (at(i) == '"' || at(i) == '\'') {
          i = past_quoted(i + 1, at(i));
          if (i == std::string_view::npos) return {};  // TinyXML stops in this value
          --i;  // the loop steps past the closing quote
        }
      }
      if (attributes > max_urdf_attributes)
        return std::unexpected(ModelError{ModelErrorCode::too_large, source, line_of(start),
                                          "an element with more than " + std::to_string(max_urdf_attributes) +
                                              " attributes"});
      // A '/' just before the '>' is outside quotes too (inside, the '>' would be).
      const bool empty_element = i < n && at(i - 1) == '/';
      if (i < n && !empty_element) ++depth;
      if (i < n) ++i;
    } else {
      i = past(i + 1, ">");  // TiXmlUnknown: "<!DOCTYPE …", "<?pi …", "< …"
    }
  }
  return {};
}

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
    if (ec != std::errc{} || ptr != token.data() + token.size() || !std::isfinite(value)) {
      // Appended piecewise: g++ 12 warns (-Wrestrict, a false positive) on "'" + std::string.
      std::string quoted(1, '\'');
      quoted.append(token).push_back('\'');
      return std::unexpected(std::move(quoted));
    }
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
  std::unordered_map<std::string, double> acceleration_limit;  ///< by joint name
  std::unordered_map<std::string, int> joint_line;            ///< where each joint is declared
};

/// Linear in the number of elements: names go into hash sets, and the
/// tree check walks up from each link only until it meets a link already
/// known to lead to a root, so every link is walked over once.
inline std::expected<UrdfExtras, ModelError> check_urdf_xml(const TiXmlElement* robot,
                                                            const std::string& file) {
  if (auto ok = check_numbers(robot, file); !ok) return std::unexpected(ok.error());
  UrdfExtras extras;
  std::unordered_set<std::string_view> links;
  std::unordered_set<std::string_view> joints;
  struct Edge {
    std::string_view parent;
    const TiXmlElement* joint;
  };
  std::unordered_map<std::string_view, Edge> parent_of;  // child link -> its parent joint
  std::vector<std::string_view> children;                // in document order
  auto missing = [&](const TiXmlElement* e, std::string what) {
    return std::unexpected(ModelError{ModelErrorCode::missing_attribute, file, describe(e), std::move(what)});
  };
  for (const TiXmlElement* e = robot->FirstChildElement(); e != nullptr; e = e->NextSiblingElement()) {
    const std::string_view tag = e->Value();
    if (tag != "link" && tag != "joint") continue;
    const char* name = e->Attribute("name");
    if (name == nullptr || *name == '\0') return missing(e, "a " + std::string(tag) + " needs a name");
    auto& names = tag == "link" ? links : joints;
    if (!names.insert(name).second)
      return std::unexpected(ModelError{ModelErrorCode::duplicate_name, file, describe(e),
                                        "another " + std::string(tag) + " is already called '" + name + "'"});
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
    const std::string_view parent = e->FirstChildElement("parent")->Attribute("link");
    const std::string_view child = e->FirstChildElement("child")->Attribute("link");
    if (!parent_of.emplace(child, Edge{parent, e}).second)
      return std::unexpected(ModelError{ModelErrorCode::not_urdf, file, describe(e),
                                        "link '" + std::string(child) + "' already has a parent joint"});
    children.push_back(child);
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
  for (const std::string_view child : children) {
    const Edge& edge = parent_of.at(child);
    for (const std::string_view link : {child, edge.parent})
      if (!links.contains(link))
        return std::unexpected(ModelError{ModelErrorCode::unknown_link, file, describe(edge.joint),
                                          "link '" + std::string(link) + "' is not declared"});
  }
  enum class Walk : unsigned char { on_this_walk, leads_to_root };
  std::unordered_map<std::string_view, Walk> seen;
  std::vector<std::string_view> walk;
  for (const std::string_view start : children) {
    walk.clear();
    for (std::string_view link = start;;) {
      const auto [it, fresh] = seen.emplace(link, Walk::on_this_walk);
      if (!fresh) {
        if (it->second == Walk::leads_to_root) break;
        // Back at a link of this walk: the joint that led up here closes a cycle.
        return std::unexpected(ModelError{ModelErrorCode::not_urdf, file,
                                          describe(parent_of.at(walk.back()).joint),
                                          "the joints above link '" + std::string(walk.back()) +
                                              "' form a cycle"});
      }
      walk.push_back(link);
      const auto up = parent_of.find(link);
      if (up == parent_of.end()) break;
      link = up->second.parent;
    }
    for (const std::string_view link : walk) seen[link] = Walk::leads_to_root;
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
  /// Reads at most `max_urdf_bytes` (a device or a pipe that never ends is
  /// refused, not read until memory runs out).
  static std::expected<UrdfDescription, ModelError> from_file(const std::filesystem::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in)
      return std::unexpected(ModelError{ModelErrorCode::file_not_found, path.string(), {},
                                        "cannot open the file for reading"});
    std::string text;
    std::vector<char> block(std::size_t{1} << 16);
    while (in && text.size() <= max_urdf_bytes) {
      in.read(block.data(), static_cast<std::streamsize>(block.size()));
      text.append(block.data(), static_cast<std::size_t>(in.gcount()));
    }
    if (in.bad())
      return std::unexpected(ModelError{ModelErrorCode::file_not_found, path.string(), {},
                                        "reading the file failed"});
    return from_string(text, path.string());
  }

  /// `source` names the text in errors (a file name, or "<string>").
  static std::expected<UrdfDescription, ModelError> from_string(const std::string& xml,
                                                                std::string source = "<string>") {
    if (xml.size() > max_urdf_bytes)
      return std::unexpected(ModelError{ModelErrorCode::too_large, source, {},
                                        "more than " + std::to_string(max_urdf_bytes >> 20) +
                                            " MiB; no robot description is that large"});
    if (const std::size_t bad = detail::first_invalid_utf8(xml); bad != std::string_view::npos)
      return std::unexpected(ModelError{ModelErrorCode::not_xml, source, "byte " + std::to_string(bad),
                                        "not valid UTF-8 (or a NUL byte)"});
    if (auto shape = detail::check_xml_shape(xml, source); !shape) return std::unexpected(shape.error());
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

  /// "joint 'elbow' (line 12)".
  std::string joint_where(const std::string& name) const {
    std::string where = detail::joint_element(name);
    if (const auto line = extras_.joint_line.find(name); line != extras_.joint_line.end())
      where += " (line " + std::to_string(line->second) + ")";
    return where;
  }

  std::expected<Segment, ModelError> to_segment(const urdf::Joint& joint) const {
    Segment s;
    s.joint_name = joint.name;
    s.child_link = joint.child_link_name;
    s.parent_T_joint = detail::to_isometry(joint.parent_to_joint_origin_transform);
    s.axis = Eigen::Vector3d(joint.axis.x, joint.axis.y, joint.axis.z);
    if (joint.mimic)
      // urdfdom would hand it over as an independent joint; a controller
      // that moved it freely would break the mechanism it couples to.
      return std::unexpected(ModelError{ModelErrorCode::unsupported_mimic, source_, joint_where(joint.name),
                                        "mimics joint '" + joint.mimic->joint_name +
                                            "'; duet does not support mimic joints in a chain"});
    switch (joint.type) {
      case urdf::Joint::REVOLUTE: s.type = JointType::revolute; break;
      case urdf::Joint::CONTINUOUS: s.type = JointType::continuous; break;
      case urdf::Joint::PRISMATIC: s.type = JointType::prismatic; break;
      case urdf::Joint::FIXED: s.type = JointType::fixed; break;
      default:
        return std::unexpected(ModelError{ModelErrorCode::unsupported_joint, source_,
                                          joint_where(joint.name),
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
