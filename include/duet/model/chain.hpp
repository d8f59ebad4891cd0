#pragma once
/// @file
/// `Chain<N>`: the immutable description of a serial kinematic chain between
/// a base link and a tip link, with fixed joints folded away.

#include <atomic>
#include <cmath>
#include <cstdint>
#include <expected>
#include <iomanip>
#include <sstream>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/fwd.hpp>

#include <duet/model/joint.hpp>
#include <duet/model/model_error.hpp>

namespace duet {

/// One joint as a description gives it (URDF form): where the joint sits in
/// its parent link, how it moves, and the link it moves. The input from which
/// a `Chain` is built.
struct Segment {
  std::string joint_name;
  JointType type = JointType::fixed;
  /// Joint frame in the parent link frame at q = 0.
  Eigen::Isometry3d parent_T_joint = Eigen::Isometry3d::Identity();
  /// Axis in the joint frame; any non-zero length (normalised on build).
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
  JointLimits limits;  ///< ignored for fixed joints
  std::string child_link;
};

/// A link of the chain, placed relative to the frame of the moving joint
/// before it (Pinocchio's "frames"): base_T_link = base_T_joint[joint] · joint_T_link.
struct Body {
  std::string link;
  int joint = -1;  ///< index of the moving joint that carries it; -1: the base
  Eigen::Isometry3d joint_T_link = Eigen::Isometry3d::Identity();
};

namespace detail {

/// A rotation that maps z onto `axis` (unit). Exactly the identity for
/// z-axes, so URDFs whose joints turn about z lose no precision.
inline Eigen::Matrix3d rotation_z_to(const Eigen::Vector3d& axis) {
  if (axis.isApprox(Eigen::Vector3d::UnitZ(), 1e-15)) return Eigen::Matrix3d::Identity();
  if (axis.isApprox(-Eigen::Vector3d::UnitZ(), 1e-15))
    return Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();
  return Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis).toRotationMatrix();
}

/// Finite, no offset beyond 1e6 m (which would overflow kinematics), and
/// an orthonormal rotation with determinant +1.
inline bool is_rigid(const Eigen::Isometry3d& T, double tolerance = 1e-9) {
  if (!T.matrix().allFinite() || T.translation().cwiseAbs().maxCoeff() > 1e6) return false;
  const Eigen::Matrix3d R = T.linear();
  return (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < tolerance &&
         R.determinant() > 0.0;
}

inline std::string joint_element(const std::string& name) { return "joint '" + name + "'"; }

/// A fresh identity for every chain that `Chain::build` or `with_tool`
/// makes (never 0, which no chain has): a `KinematicsData` remembers the id
/// of the chain it was built for, so that using it with another is caught.
inline std::uint64_t next_chain_id() noexcept {
  static std::atomic<std::uint64_t> counter{0};
  return counter.fetch_add(1, std::memory_order_relaxed) + 1;
}

/// Shortest text that reads back as the same double ("2.24", not "2.240000").
inline std::string number_text(double value) {
  std::ostringstream out;
  out << std::setprecision(17) << value;
  std::string longest = out.str();
  for (int digits = 1; digits < 17; ++digits) {
    std::ostringstream shorter;
    shorter << std::setprecision(digits) << value;
    if (std::stod(shorter.str()) == value) return shorter.str();
  }
  return longest;
}

inline std::expected<void, ModelError> validate_limits(const Segment& s) {
  auto fail = [&](std::string message) {
    return std::unexpected(ModelError{ModelErrorCode::invalid_limits, {},
                                      joint_element(s.joint_name), std::move(message)});
  };
  const JointLimits& l = s.limits;
  if (s.type == JointType::revolute || s.type == JointType::prismatic) {
    if (!std::isfinite(l.lower) || !std::isfinite(l.upper))
      return std::unexpected(ModelError{ModelErrorCode::not_finite, {},
                                        joint_element(s.joint_name),
                                        "position limits must be finite for a " +
                                            std::string(to_string(s.type)) + " joint"});
    if (!(l.lower < l.upper))
      return fail("lower " + number_text(l.lower) + " must be below upper " +
                  number_text(l.upper));
  }
  if (!std::isfinite(l.velocity) || !std::isfinite(l.effort) ||
      (l.acceleration && !std::isfinite(*l.acceleration)))
    return std::unexpected(ModelError{ModelErrorCode::not_finite, {},
                                      joint_element(s.joint_name),
                                      "velocity, effort and acceleration limits must be finite"});
  for (const double v : {l.velocity, l.effort, l.acceleration.value_or(0.0),
                         std::isfinite(l.lower) ? l.lower : 0.0, std::isfinite(l.upper) ? l.upper : 0.0})
    if (std::abs(v) > 1e6)
      return std::unexpected(ModelError{ModelErrorCode::out_of_range, {}, joint_element(s.joint_name),
                                        "a limit exceeds 1e6 in magnitude"});
  if (!(l.velocity > 0.0))
    return fail("velocity limit " + number_text(l.velocity) + " must be positive");
  if (l.effort < 0.0) return fail("effort limit " + number_text(l.effort) + " is negative");
  if (l.acceleration && !(*l.acceleration > 0.0))
    return fail("acceleration limit " + number_text(*l.acceleration) + " must be positive");
  return {};
}

}  // namespace detail

/// A serial chain with `N` moving joints (`Eigen::Dynamic`: decided at run
/// time). Immutable once built; share it between threads and controllers.
///
/// Internally each moving joint gets an "aligned" frame whose z axis is the
/// joint axis, so that forward kinematics only ever turns about (or slides
/// along) z: base_T_joint[i] = base_T_joint[i-1] · prev_T_joint[i] · Rz(q_i).
template <int N>
class Chain {
  static_assert(N == Eigen::Dynamic || N >= 0, "Chain<N>: N is a joint count or Eigen::Dynamic");

 public:
  static constexpr int dofs_at_compile_time = N;
  /// A joint-space vector of this chain (dim N).
  using JointVector = Eigen::Matrix<double, N, 1>;

  /// Builds a chain from `base_link` through `segments` (ordered base to
  /// tip). Validates every number and limit; nothing is built on error.
  static std::expected<Chain, ModelError> build(std::string base_link,
                                                std::span<const Segment> segments) {
    Chain chain;
    chain.id_ = detail::next_chain_id();
    chain.base_link_ = std::move(base_link);
    chain.tip_link_ = segments.empty() ? chain.base_link_ : segments.back().child_link;
    chain.bodies_.push_back(Body{chain.base_link_, -1, Eigen::Isometry3d::Identity()});

    // Fixed transform from the last aligned joint frame (or the base) to the
    // link reached so far.
    Eigen::Isometry3d last_T_link = Eigen::Isometry3d::Identity();
    for (const Segment& s : segments) {
      if (!detail::is_rigid(s.parent_T_joint))
        return std::unexpected(ModelError{ModelErrorCode::invalid_transform, {},
                                          detail::joint_element(s.joint_name),
                                          "origin is not a finite rigid transform"});
      const Eigen::Isometry3d last_T_joint = last_T_link * s.parent_T_joint;
      if (s.type == JointType::fixed) {
        last_T_link = last_T_joint;
        chain.bodies_.push_back(
            Body{s.child_link, static_cast<int>(chain.joints_.size()) - 1, last_T_link});
        continue;
      }
      const double axis_norm = s.axis.norm();
      if (!std::isfinite(axis_norm))
        return std::unexpected(ModelError{ModelErrorCode::not_finite, {},
                                          detail::joint_element(s.joint_name),
                                          "axis is not finite"});
      if (axis_norm < 1e-9)
        return std::unexpected(ModelError{ModelErrorCode::zero_axis, {},
                                          detail::joint_element(s.joint_name),
                                          "a moving joint needs a non-zero axis"});
      if (auto ok = detail::validate_limits(s); !ok) return std::unexpected(ok.error());
      for (const Joint& other : chain.joints_)
        if (other.name == s.joint_name)
          return std::unexpected(ModelError{ModelErrorCode::duplicate_name, {},
                                            detail::joint_element(s.joint_name),
                                            "the chain holds two joints of this name"});

      const Eigen::Vector3d axis = s.axis / axis_norm;
      const Eigen::Matrix3d joint_R_aligned = detail::rotation_z_to(axis);
      Eigen::Isometry3d aligned = Eigen::Isometry3d::Identity();
      aligned.linear() = joint_R_aligned;

      Joint joint{s.joint_name, s.type, axis, s.limits, s.child_link};
      if (joint.type == JointType::continuous) {
        joint.limits.lower = -std::numeric_limits<double>::infinity();
        joint.limits.upper = std::numeric_limits<double>::infinity();
      }
      chain.joints_.push_back(std::move(joint));
      chain.prev_T_joint_.push_back(last_T_joint * aligned);
      last_T_link = aligned.inverse();
      chain.bodies_.push_back(
          Body{s.child_link, static_cast<int>(chain.joints_.size()) - 1, last_T_link});
    }
    if (N != Eigen::Dynamic && static_cast<int>(chain.joints_.size()) != N)
      return std::unexpected(ModelError{
          ModelErrorCode::dof_mismatch, {},
          "chain '" + chain.base_link_ + "' -> '" + chain.tip_link_ + "'",
          "has " + std::to_string(chain.joints_.size()) + " moving joints, Chain<" +
              std::to_string(N) + "> needs " + std::to_string(N)});

    chain.last_T_tip_ = last_T_link;
    chain.last_T_tool_ = last_T_link;
    chain.update_reach();
    const int n = static_cast<int>(chain.joints_.size());
    chain.q_min_.resize(n);
    chain.q_max_.resize(n);
    chain.qd_max_.resize(n);
    for (int i = 0; i < n; ++i) {
      const JointLimits& limits = chain.joints_[static_cast<std::size_t>(i)].limits;
      chain.q_min_[i] = limits.lower;
      chain.q_max_[i] = limits.upper;
      chain.qd_max_[i] = limits.velocity;
    }
    return chain;
  }

  /// The same chain with a tool frame `tip_T_tool` after the tip link (for
  /// example a gripper's TCP). Replaces any previous tool.
  [[nodiscard]] std::expected<Chain, ModelError> with_tool(const Eigen::Isometry3d& tip_T_tool) const {
    if (!detail::is_rigid(tip_T_tool))
      return std::unexpected(ModelError{ModelErrorCode::invalid_transform, {}, "tool of '" + tip_link_ + "'",
                                        "tip_T_tool is not a finite rigid transform"});
    Chain copy = *this;
    copy.id_ = detail::next_chain_id();  // another tool frame: another chain
    copy.tip_T_tool_ = tip_T_tool;
    copy.last_T_tool_ = last_T_tip_ * tip_T_tool;
    copy.update_reach();
    return copy;
  }

  /// The identity of this chain: unique per `build` and `with_tool`, shared
  /// by copies (which are equal, being immutable). See `KinematicsData::built_for`.
  [[nodiscard]] std::uint64_t id() const noexcept { return id_; }

  /// Number of moving joints.
  [[nodiscard]] constexpr int dofs() const noexcept {
    if constexpr (N == Eigen::Dynamic) return static_cast<int>(joints_.size());
    else return N;
  }
  [[nodiscard]] std::span<const Joint> joints() const noexcept { return joints_; }
  [[nodiscard]] const Joint& joint(int i) const noexcept { return joints_[static_cast<std::size_t>(i)]; }
  /// Every link of the chain, base first, including links on fixed joints.
  [[nodiscard]] std::span<const Body> bodies() const noexcept { return bodies_; }
  [[nodiscard]] const std::string& base_link() const noexcept { return base_link_; }
  [[nodiscard]] const std::string& tip_link() const noexcept { return tip_link_; }
  [[nodiscard]] const Eigen::Isometry3d& tip_T_tool() const noexcept { return tip_T_tool_; }

  /// Lower and upper position limits [rad or m]; ±inf for continuous joints (dim N).
  [[nodiscard]] const JointVector& q_min() const noexcept { return q_min_; }
  [[nodiscard]] const JointVector& q_max() const noexcept { return q_max_; }
  /// Velocity limits [rad/s or m/s] (dim N).
  [[nodiscard]] const JointVector& qd_max() const noexcept { return qd_max_; }

  /// An upper bound [m] on the distance from the first joint's origin to
  /// the tool, at any q: turning about an axis through a point keeps the
  /// distance to it, so the offsets after it (and the prismatic strokes) add
  /// up to at most this. A target beyond it is out of reach.
  [[nodiscard]] double reach() const noexcept { return reach_; }

  /// Aligned frame of joint i at q_i = 0, in the aligned frame of joint i-1
  /// (the base for i = 0). Used by the kinematics algorithms.
  [[nodiscard]] const Eigen::Isometry3d& prev_T_joint(int i) const noexcept {
    return prev_T_joint_[static_cast<std::size_t>(i)];
  }
  /// Tool frame in the aligned frame of the last joint (the base if none).
  [[nodiscard]] const Eigen::Isometry3d& last_T_tool() const noexcept { return last_T_tool_; }

 private:
  Chain() = default;

  void update_reach() noexcept {
    reach_ = last_T_tool_.translation().norm();
    for (std::size_t i = 0; i < joints_.size(); ++i) {
      if (i > 0) reach_ += prev_T_joint_[i].translation().norm();
      if (joints_[i].type == JointType::prismatic)
        reach_ += std::max(std::abs(joints_[i].limits.lower), std::abs(joints_[i].limits.upper));
    }
  }

  std::uint64_t id_ = 0;
  std::string base_link_;
  std::string tip_link_;
  std::vector<Joint> joints_;
  std::vector<Eigen::Isometry3d> prev_T_joint_;
  std::vector<Body> bodies_;
  Eigen::Isometry3d last_T_tip_ = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d tip_T_tool_ = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d last_T_tool_ = Eigen::Isometry3d::Identity();
  JointVector q_min_;
  JointVector q_max_;
  JointVector qd_max_;
  double reach_ = 0.0;
};

}  // namespace duet
