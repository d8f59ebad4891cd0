#pragma once
/// @file
/// The typed error of everything that builds a model (URDF parsing, chain
/// extraction, validation).

#include <string>
#include <string_view>

namespace duet {

enum class ModelErrorCode {
  file_not_found,     ///< the file cannot be opened
  not_xml,            ///< the text is not well-formed XML
  not_urdf,           ///< well-formed XML, but not a URDF robot, or urdfdom rejected it
  missing_attribute,  ///< a required element or attribute is absent
  not_finite,         ///< a number is NaN, infinite or not a number at all
  out_of_range,       ///< a finite number too large for any robot (|x| > 1e6)
  invalid_limits,     ///< lower ≥ upper, velocity ≤ 0, negative effort or acceleration
  zero_axis,          ///< a moving joint's axis has (near) zero length
  duplicate_name,     ///< two links or two joints share a name
  unknown_link,       ///< a base or tip link that the description does not have
  not_a_chain,        ///< the tip is not below the base, or a mount is not rigid
  unsupported_joint,  ///< floating or planar joints inside a chain
  dof_mismatch,       ///< Chain<N> with N different from the number of moving joints
  invalid_transform,  ///< a transform that is not finite or not a rigid motion
  unsupported_geometry,  ///< a collision mesh: only spheres, cylinders (capsules) and boxes
  invalid_geometry,   ///< a collision primitive with a size that is not positive
  too_large,          ///< a text or file beyond the loader's size bound, or an element with too many attributes
  too_deep,           ///< elements nested deeper than the loader's bound
  unsupported_mimic,  ///< a chain through a mimic joint (duet treats no joint as dependent)
};

constexpr std::string_view to_string(ModelErrorCode code) noexcept {
  switch (code) {
    case ModelErrorCode::file_not_found: return "file not found";
    case ModelErrorCode::not_xml: return "not XML";
    case ModelErrorCode::not_urdf: return "not a URDF robot";
    case ModelErrorCode::missing_attribute: return "missing attribute";
    case ModelErrorCode::not_finite: return "not a finite number";
    case ModelErrorCode::out_of_range: return "out of range";
    case ModelErrorCode::invalid_limits: return "invalid limits";
    case ModelErrorCode::zero_axis: return "zero axis";
    case ModelErrorCode::duplicate_name: return "duplicate name";
    case ModelErrorCode::unknown_link: return "unknown link";
    case ModelErrorCode::not_a_chain: return "not a chain";
    case ModelErrorCode::unsupported_joint: return "unsupported joint";
    case ModelErrorCode::dof_mismatch: return "wrong number of joints";
    case ModelErrorCode::invalid_transform: return "invalid transform";
    case ModelErrorCode::unsupported_geometry: return "unsupported geometry";
    case ModelErrorCode::invalid_geometry: return "invalid geometry";
    case ModelErrorCode::too_large: return "too large";
    case ModelErrorCode::too_deep: return "nested too deeply";
    case ModelErrorCode::unsupported_mimic: return "unsupported mimic joint";
  }
  return "unknown error";
}

/// What went wrong while building a model, and where.
struct ModelError {
  ModelErrorCode code;
  std::string file;     ///< the URDF file (or "<string>"); empty for programmatic chains
  std::string element;  ///< e.g. "joint 'joint_2' <limit> (line 57)"
  std::string message;  ///< what is wrong, with the offending value

  /// One line for logs and users: "gen3.urdf: joint 'joint_2' <limit> (line 57): invalid limits: lower 2.2 >= upper -2.2".
  [[nodiscard]] std::string what() const {
    std::string out;
    if (!file.empty()) out += file + ": ";
    if (!element.empty()) out += element + ": ";
    out += to_string(code);
    if (!message.empty()) out += ": " + message;
    return out;
  }
};

}  // namespace duet
