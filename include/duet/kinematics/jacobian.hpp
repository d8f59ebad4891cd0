#pragma once
/// @file
/// Geometric Jacobians of the tool frame.

#include <Eigen/Core>

#include <duet/core/contract.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/chain.hpp>

namespace duet {

/// Runs forward kinematics at `q` and fills `data.base_J_tool`: the twist of
/// the tool origin, [v; ω] in the base frame, per unit joint velocity.
template <int N, class Derived>
void compute_tool_jacobian(const Chain<N>& chain, KinematicsData<N>& data,
                           const Eigen::MatrixBase<Derived>& q) noexcept {
  forward_kinematics(chain, data, q);
  const Eigen::Vector3d p_tool = data.base_T_tool.translation();
  for (int i = 0; i < chain.dofs(); ++i) {
    const Eigen::Isometry3d& base_T_joint = data.base_T_joint[static_cast<std::size_t>(i)];
    const Eigen::Vector3d z = base_T_joint.linear().col(2);
    if (chain.joint(i).type == JointType::prismatic) {
      data.base_J_tool.template block<3, 1>(0, i) = z;
      data.base_J_tool.template block<3, 1>(3, i).setZero();
    } else {
      data.base_J_tool.template block<3, 1>(0, i) = z.cross(p_tool - base_T_joint.translation());
      data.base_J_tool.template block<3, 1>(3, i) = z;
    }
  }
}

/// Fills `data.tool_J_tool` (the same twist expressed in the tool frame) from
/// the last `compute_tool_jacobian` call.
template <int N>
void tool_jacobian_in_tool_frame(KinematicsData<N>& data) noexcept {
  DUET_EXPECTS(data.tool_J_tool.cols() == data.base_J_tool.cols(), "data's Jacobians have one size");
  const Eigen::Matrix3d tool_R_base = data.base_T_tool.linear().transpose();
  // Coefficient-wise products: a blocked one would use the heap for long dynamic-size chains.
  data.tool_J_tool.template topRows<3>().noalias() = tool_R_base.lazyProduct(data.base_J_tool.template topRows<3>());
  data.tool_J_tool.template bottomRows<3>().noalias() =
      tool_R_base.lazyProduct(data.base_J_tool.template bottomRows<3>());
}

}  // namespace duet
