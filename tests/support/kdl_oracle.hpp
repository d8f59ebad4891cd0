#pragma once
// The independent oracle: KDL chains built straight from urdfdom's model
// (the way kdl_parser does it), sharing no code with duet's chain builder.

#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <kdl/chain.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainjnttojacsolver.hpp>
#include <kdl/frames.hpp>
#include <kdl/jacobian.hpp>
#include <kdl/jntarray.hpp>
#include <urdf_parser/urdf_parser.h>

namespace duet::test {

inline KDL::Frame to_kdl(const urdf::Pose& pose) {
  return KDL::Frame(KDL::Rotation::Quaternion(pose.rotation.x, pose.rotation.y, pose.rotation.z,
                                              pose.rotation.w),
                    KDL::Vector(pose.position.x, pose.position.y, pose.position.z));
}

/// The KDL chain from `base` down to `tip`: one segment per URDF joint.
inline KDL::Chain kdl_chain(const urdf::ModelInterface& model, const std::string& base,
                            const std::string& tip) {
  std::vector<urdf::JointConstSharedPtr> joints;
  for (auto link = model.getLink(tip); link && link->name != base; link = link->getParent()) {
    if (!link->parent_joint) throw std::runtime_error("tip not below base");
    joints.insert(joints.begin(), link->parent_joint);
  }
  KDL::Chain chain;
  for (const auto& j : joints) {
    const KDL::Frame origin = to_kdl(j->parent_to_joint_origin_transform);
    const KDL::Vector axis = origin.M * KDL::Vector(j->axis.x, j->axis.y, j->axis.z);
    KDL::Joint joint(j->name, KDL::Joint::None);
    if (j->type == urdf::Joint::REVOLUTE || j->type == urdf::Joint::CONTINUOUS)
      joint = KDL::Joint(j->name, origin.p, axis / axis.Norm(), KDL::Joint::RotAxis);
    else if (j->type == urdf::Joint::PRISMATIC)
      joint = KDL::Joint(j->name, origin.p, axis / axis.Norm(), KDL::Joint::TransAxis);
    chain.addSegment(KDL::Segment(j->child_link_name, joint, origin));
  }
  return chain;
}

inline KDL::Chain kdl_chain_from_string(const std::string& xml, const std::string& base,
                                        const std::string& tip) {
  const auto model = urdf::parseURDF(xml);
  if (!model) throw std::runtime_error("urdfdom rejected the oracle's input");
  return kdl_chain(*model, base, tip);
}

inline KDL::Chain kdl_chain_from_file(const std::string& file, const std::string& base,
                                      const std::string& tip) {
  const auto model = urdf::parseURDFFile(file);
  if (!model) throw std::runtime_error("urdfdom rejected " + file);
  return kdl_chain(*model, base, tip);
}

inline Eigen::Isometry3d to_eigen(const KDL::Frame& f) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = f.M(r, c);
    T.translation()[r] = f.p[r];
  }
  return T;
}

inline KDL::JntArray to_kdl(const Eigen::VectorXd& q) {
  KDL::JntArray out(static_cast<unsigned>(q.size()));
  out.data = q;
  return out;
}

/// Largest difference between two poses: max(|Δp| [m], |log(Ra^T Rb)| [rad]).
inline double pose_distance(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  const double dp = (a.translation() - b.translation()).norm();
  const double dr = Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
  return std::max(dp, dr);
}

}  // namespace duet::test
