#pragma once
// Seeded random serial chains written as URDF text: 6-9 moving joints of
// every type, random (unnormalised) axes and offsets, asymmetric limits and
// fixed joints mixed in, so that no test is tuned to one arm.

#include <cmath>
#include <random>
#include <sstream>
#include <string>

#include <Eigen/Core>

#include <duet/ik/detail/joint_space.hpp>

namespace duet::test {

struct RandomChain {
  std::string urdf;
  std::string base = "base";
  std::string tip;
  int dofs = 0;
};

inline RandomChain random_chain(std::mt19937_64& rng, int min_dofs = 6, int max_dofs = 9) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> offset(-0.3, 0.3);
  std::uniform_real_distribution<double> angle(-M_PI, M_PI);
  std::uniform_real_distribution<double> chance(0.0, 1.0);
  const int dofs = std::uniform_int_distribution<int>(min_dofs, max_dofs)(rng);

  RandomChain out;
  out.dofs = dofs;
  std::ostringstream xml;
  xml.precision(17);
  xml << "<robot name=\"random\">\n  <link name=\"base\"/>\n";
  std::string parent = "base";
  int link_index = 0;
  int moving = 0;
  auto add_joint = [&](const std::string& type) {
    const std::string child = "link" + std::to_string(++link_index);
    xml << "  <link name=\"" << child << "\"/>\n"
        << "  <joint name=\"j" << link_index << "\" type=\"" << type << "\">\n"
        << "    <parent link=\"" << parent << "\"/>\n    <child link=\"" << child << "\"/>\n"
        << "    <origin xyz=\"" << offset(rng) << " " << offset(rng) << " " << offset(rng)
        << "\" rpy=\"" << angle(rng) << " " << angle(rng) << " " << angle(rng) << "\"/>\n";
    if (type != "fixed") {
      Eigen::Vector3d axis(unit(rng), unit(rng), unit(rng));
      if (chance(rng) < 0.3) axis = Eigen::Vector3d::Unit(static_cast<int>(chance(rng) * 2.999)) * (chance(rng) < 0.5 ? -1.0 : 1.0);
      if (axis.norm() < 0.1) axis = Eigen::Vector3d::UnitZ();
      xml << "    <axis xyz=\"" << axis.x() << " " << axis.y() << " " << axis.z() << "\"/>\n";
      const double scale = type == "prismatic" ? 0.5 : 3.0;
      const double lower = -scale * (0.05 + 0.95 * chance(rng));
      const double upper = scale * (0.05 + 0.95 * chance(rng));
      xml << "    <limit ";
      if (type != "continuous") xml << "lower=\"" << lower << "\" upper=\"" << upper << "\" ";
      xml << "velocity=\"" << 0.5 + chance(rng) << "\" effort=\"10\"/>\n";
    }
    xml << "  </joint>\n";
    parent = child;
  };
  if (chance(rng) < 0.5) add_joint("fixed");
  while (moving < dofs) {
    const double r = chance(rng);
    if (r < 0.15) { add_joint("fixed"); continue; }
    add_joint(r < 0.55 ? "revolute" : r < 0.8 ? "continuous" : "prismatic");
    ++moving;
  }
  if (chance(rng) < 0.5) add_joint("fixed");
  xml << "</robot>\n";
  out.urdf = xml.str();
  out.tip = parent;
  return out;
}

/// A uniform sample inside the limits; continuous joints in [-pi, pi]
/// (the library's own sampler, as a fresh vector).
template <class ChainT>
Eigen::VectorXd random_configuration(const ChainT& chain, std::mt19937_64& rng) {
  Eigen::VectorXd q(chain.dofs());
  duet::detail::random_configuration(chain, rng, q);
  return q;
}

}  // namespace duet::test
