#pragma once
/// @file
/// `KinematicsData<N>`: every buffer the kinematics algorithms write, built
/// once from a chain so that forward kinematics and Jacobians allocate nothing.

#include <algorithm>
#include <array>
#include <cstdint>
#include <type_traits>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/fwd.hpp>

#include <duet/model/chain.hpp>

namespace duet {

namespace detail {
/// std::array when the size is known at compile time, std::vector otherwise.
template <class T, int N>
using JointArray = std::conditional_t<N == Eigen::Dynamic, std::vector<T>,
                                      std::array<T, static_cast<std::size_t>(N < 0 ? 0 : N)>>;
}  // namespace detail

template <int N>
struct KinematicsData {
  /// Geometric Jacobian: rows 0-2 linear [m/s], rows 3-5 angular [rad/s] (6 × N).
  using Jacobian = Eigen::Matrix<double, 6, N>;

  explicit KinematicsData(const Chain<N>& chain)
      : chain_id_(chain.id()),
        q(chain.dofs()),
        sin_q(chain.dofs()),
        cos_q(chain.dofs()),
        base_J_tool(6, chain.dofs()),
        tool_J_tool(6, chain.dofs()),
        manipulability_work(std::max(6, chain.dofs()), std::min(6, chain.dofs())) {
    if constexpr (N == Eigen::Dynamic) base_T_joint.resize(static_cast<std::size_t>(chain.dofs()));
    std::fill(base_T_joint.begin(), base_T_joint.end(), Eigen::Isometry3d::Identity());
    base_T_link.assign(chain.bodies().size(), Eigen::Isometry3d::Identity());
    q.setZero();
    sin_q.setZero();
    cos_q.setConstant(1.0);
    base_J_tool.setZero();
    tool_J_tool.setZero();
    manipulability_work.setZero();
  }

  /// True if this Data was built for `chain` (or a copy of it) and its
  /// buffers still have that chain's sizes: Pinocchio's `model.check(data)`.
  /// Every algorithm checks it (DUET_EXPECTS) before it writes.
  [[nodiscard]] bool built_for(const Chain<N>& chain) const noexcept {
    const auto n = static_cast<Eigen::Index>(chain.dofs());
    return chain_id_ == chain.id() && q.size() == n && sin_q.size() == n && cos_q.size() == n &&
           static_cast<Eigen::Index>(base_T_joint.size()) == n && base_J_tool.cols() == n &&
           tool_J_tool.cols() == n && base_T_link.size() == chain.bodies().size();
  }

 private:
  std::uint64_t chain_id_;  ///< `Chain::id()` of the chain this Data was built for

 public:

  /// The joint positions of the last forward kinematics, and their sines
  /// and cosines (dim N).
  Eigen::Matrix<double, N, 1> q;
  Eigen::Matrix<double, N, 1> sin_q;
  Eigen::Matrix<double, N, 1> cos_q;
  /// Aligned frame of each joint after its motion (its z axis is the joint axis).
  detail::JointArray<Eigen::Isometry3d, N> base_T_joint;
  /// Tool frame (the tip link with the chain's tool offset).
  Eigen::Isometry3d base_T_tool = Eigen::Isometry3d::Identity();
  /// One frame per `chain.bodies()` entry, filled by `update_link_frames`.
  std::vector<Eigen::Isometry3d> base_T_link;
  /// Jacobian of the tool twist (at the tool origin) expressed in the base frame.
  Jacobian base_J_tool;
  /// The same twist expressed in the tool frame.
  Jacobian tool_J_tool;
  /// Jᵀ (N × 6), or J for chains of fewer than 6 joints: the tall one, whose
  /// QR gives the manipulability without squaring (see manipulability.hpp);
  /// the QR overwrites it.
  using TallJacobian =
      std::conditional_t<N == Eigen::Dynamic, Eigen::MatrixXd,
                         std::conditional_t<(N >= 6), Eigen::Matrix<double, N, 6>, Eigen::Matrix<double, 6, N>>>;
  TallJacobian manipulability_work;
};

}  // namespace duet
