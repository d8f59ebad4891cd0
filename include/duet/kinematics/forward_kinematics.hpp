#pragma once
/// @file
/// Forward kinematics of a chain into its `KinematicsData`.

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/core/contract.hpp>
#include <duet/core/detail/sincos.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/chain.hpp>

namespace duet {

/// Fills `data.base_T_joint` and `data.base_T_tool` for joint positions `q`
/// [rad or m] (dim N). Allocation-free; `q` is trusted to be finite (the
/// safety layer validates commands before they get here). Aborts (DUET_EXPECTS)
/// if `q` has the wrong size or `data` was not built for `chain`.
template <int N, class Derived>
void forward_kinematics(const Chain<N>& chain, KinematicsData<N>& data,
                        const Eigen::MatrixBase<Derived>& q) noexcept {
  const int n = chain.dofs();
  DUET_EXPECTS(q.size() == n, "q has one entry per joint of the chain");
  DUET_EXPECTS(data.built_for(chain), "data was built for this chain");
  // All sines and cosines first, in one vectorised pass.
  data.q = q;
  detail::sincos_array(data.q.data(), data.sin_q.data(), data.cos_q.data(), n);

  // base_T_joint[i] = base_T_joint[i-1] · prev_T_joint[i] · Rz(q_i), in
  // plain scalars: 3 × 3 is too small for Eigen's vector paths, and mixing
  // its packet loads with scalar stores stalls on store forwarding.
  double R[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};  // R[row][col]
  double p[3] = {0, 0, 0};
  for (int i = 0; i < n; ++i) {
    const Eigen::Isometry3d& prev_T_joint = chain.prev_T_joint(i);
    const auto F = prev_T_joint.linear();
    const auto f = prev_T_joint.translation();
    const bool prismatic = chain.joint(i).type == JointType::prismatic;
    const double c = prismatic ? 1.0 : data.cos_q[i];
    const double s = prismatic ? 0.0 : data.sin_q[i];
    // M = F · Rz(q): only the first two columns of F mix.
    double M[3][3];
    for (int r = 0; r < 3; ++r) {
      M[r][0] = c * F(r, 0) + s * F(r, 1);
      M[r][1] = c * F(r, 1) - s * F(r, 0);
      M[r][2] = F(r, 2);
    }
    double R_next[3][3];
    for (int r = 0; r < 3; ++r) {
      p[r] += R[r][0] * f[0] + R[r][1] * f[1] + R[r][2] * f[2];
      for (int col = 0; col < 3; ++col)
        R_next[r][col] = R[r][0] * M[0][col] + R[r][1] * M[1][col] + R[r][2] * M[2][col];
    }
    Eigen::Matrix4d& base_T_joint = data.base_T_joint[static_cast<std::size_t>(i)].matrix();
    for (int r = 0; r < 3; ++r) {
      for (int col = 0; col < 3; ++col) R[r][col] = R_next[r][col];
      if (prismatic) p[r] += data.q[i] * R[r][2];
      for (int col = 0; col < 3; ++col) base_T_joint(r, col) = R[r][col];
      base_T_joint(r, 3) = p[r];
    }
  }
  const Eigen::Isometry3d& last_T_tool = chain.last_T_tool();
  Eigen::Matrix4d& base_T_tool = data.base_T_tool.matrix();
  for (int r = 0; r < 3; ++r) {
    for (int col = 0; col < 4; ++col)
      base_T_tool(r, col) = R[r][0] * last_T_tool(0, col) + R[r][1] * last_T_tool(1, col) +
                            R[r][2] * last_T_tool(2, col);
    base_T_tool(r, 3) += p[r];
  }
}

/// Fills `data.base_T_link` (one frame per `chain.bodies()`) from the joint
/// frames of the last `forward_kinematics` call. Aborts (DUET_EXPECTS) if
/// `data` was not built for `chain`.
template <int N>
void update_link_frames(const Chain<N>& chain, KinematicsData<N>& data) noexcept {
  DUET_EXPECTS(data.built_for(chain), "data was built for this chain");
  const auto bodies = chain.bodies();
  for (std::size_t b = 0; b < bodies.size(); ++b) {
    const Body& body = bodies[b];
    data.base_T_link[b] =
        body.joint < 0 ? body.joint_T_link
                       : data.base_T_joint[static_cast<std::size_t>(body.joint)] * body.joint_T_link;
  }
}

}  // namespace duet
