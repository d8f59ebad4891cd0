// A user of duet: loads the Gen3, runs FK, checks the arm's reach.
#include <iostream>

#include <duet/duet.hpp>

int main() {
  auto chain = duet::load_chain<7>(GEN3_URDF, "base_link", "end_effector_link");
  if (!chain) {
    std::cerr << chain.error().what() << "\n";
    return 1;
  }
  duet::Gen3Data data(*chain);
  duet::forward_kinematics(*chain, data, duet::Gen3Chain::JointVector::Zero());
  const double height = data.base_T_tool.translation().z();
  std::cout << "Gen3 stretched up: flange at " << height << " m\n";
  // Sum of the link lengths along z of Kinova's URDF.
  return std::abs(height - 1.1873847699190927) < 1e-12 ? 0 : 1;
}
