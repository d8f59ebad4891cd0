// 01 — forward kinematics, Jacobian and manipulability of a Kinova Gen3.
//
//   01_forward_kinematics gen3.urdf [q1 … q7]
//
// Loads the chain base_link → tool_frame, runs forward kinematics at the
// given joint angles [rad] (default: a bent, comfortable pose) and prints
// the tool pose, the Jacobian and Yoshikawa's manipulability.

#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <string>

#include <duet/duet.hpp>

int main(int argc, char** argv) {
  if (argc != 2 && argc != 9) {
    std::cerr << "usage: " << argv[0] << " gen3.urdf [q1 ... q7]\n";
    return 2;
  }
  auto chain = duet::load_chain<7>(argv[1], "base_link", "tool_frame");
  if (!chain) {
    std::cerr << "error: " << chain.error().what() << "\n";
    return 1;
  }

  duet::Gen3Chain::JointVector q;
  q << 0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57;  // Kinova's "home" posture
  for (int i = 0; i + 2 < argc; ++i) q[i] = std::strtod(argv[i + 2], nullptr);

  duet::Gen3Data data(*chain);  // every buffer, allocated once
  duet::compute_tool_jacobian(*chain, data, q);

  const Eigen::IOFormat row(6, 0, " ", "\n", "  ");
  std::cout << std::fixed << std::setprecision(6);
  std::cout << "q [rad]:\n" << q.transpose().format(row) << "\n";
  std::cout << "tool position in base [m]:\n" << data.base_T_tool.translation().transpose().format(row) << "\n";
  std::cout << "tool rotation in base:\n" << data.base_T_tool.linear().format(row) << "\n";
  std::cout << "Jacobian base_J_tool (rows vx vy vz wx wy wz):\n" << data.base_J_tool.format(row) << "\n";
  std::cout << "manipulability: " << duet::manipulability(data) << "\n";
  return 0;
}
