#pragma once
/// @file
/// A dual-arm robot: two chains that share a torso, and where each is mounted.

#include <expected>
#include <filesystem>
#include <string>

#include <Eigen/Geometry>

#include <duet/fwd.hpp>

#include <duet/model/chain.hpp>
#include <duet/model/urdf.hpp>

namespace duet {

template <int N>
struct DualArmModel {
  Chain<N> left;
  Chain<N> right;
  std::string root_link;                     ///< the shared root (the torso or mobile base)
  Eigen::Isometry3d root_T_left_base;        ///< left arm base in the root frame
  Eigen::Isometry3d root_T_right_base;       ///< right arm base in the root frame
};

/// Both arm chains of one URDF, each from its base link to its tool link,
/// with the fixed mounts of their bases below the URDF's root link.
template <int N = 7>
std::expected<DualArmModel<N>, ModelError> load_dual_arm(const UrdfDescription& description,
                                                         const std::string& left_base,
                                                         const std::string& left_tip,
                                                         const std::string& right_base,
                                                         const std::string& right_tip) {
  auto left = description.template chain<N>(left_base, left_tip);
  if (!left) return std::unexpected(left.error());
  auto right = description.template chain<N>(right_base, right_tip);
  if (!right) return std::unexpected(right.error());
  const std::string root = description.root_link();
  auto root_T_left = description.fixed_transform(root, left_base);
  if (!root_T_left) return std::unexpected(root_T_left.error());
  auto root_T_right = description.fixed_transform(root, right_base);
  if (!root_T_right) return std::unexpected(root_T_right.error());
  return DualArmModel<N>{std::move(*left), std::move(*right), root, *root_T_left, *root_T_right};
}

template <int N = 7>
std::expected<DualArmModel<N>, ModelError> load_dual_arm(const std::filesystem::path& urdf_file,
                                                         const std::string& left_base,
                                                         const std::string& left_tip,
                                                         const std::string& right_base,
                                                         const std::string& right_tip) {
  auto description = UrdfDescription::from_file(urdf_file);
  if (!description) return std::unexpected(description.error());
  return load_dual_arm<N>(*description, left_base, left_tip, right_base, right_tip);
}

}  // namespace duet
