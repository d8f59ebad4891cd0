// duet-inspect — check a robot description and ask it questions.
//
//   duet-inspect check URDF                      validate; print chains, joints, limits
//   duet-inspect fk URDF BASE TIP q1 … qn        tool pose as JSON
//
// Exit status: 0 on success, 1 when the description or the question is
// wrong (the typed error goes to stderr), 2 on bad usage.

#include <charconv>
#include <cmath>
#include <iomanip>
#include <iostream>
#include <string>
#include <string_view>
#include <vector>

#include <duet/duet.hpp>

namespace {

int usage() {
  std::cerr << "usage:\n"
               "  duet-inspect check URDF\n"
               "  duet-inspect fk URDF BASE TIP q1 ... qn\n";
  return 2;
}

int fail(const duet::ModelError& error) {
  std::cerr << "error: " << error.what() << "\n";
  return 1;
}

std::string limit_text(double value) {
  if (std::isinf(value)) return value < 0 ? "-inf" : "inf";
  std::ostringstream out;
  out << value;
  return out.str();
}

/// Every path from the root down to a leaf link is a chain a user may want.
void collect_leaves(const urdf::Link& link, std::vector<std::string>& leaves) {
  if (link.child_links.empty()) leaves.push_back(link.name);
  for (const auto& child : link.child_links) collect_leaves(*child, leaves);
}

int check(const std::string& file) {
  auto description = duet::UrdfDescription::from_file(file);
  if (!description) return fail(description.error());
  const std::string root = description->root_link();
  std::vector<std::string> leaves;
  collect_leaves(*description->urdf().getRoot(), leaves);
  std::cout << file << ": robot '" << description->urdf().getName() << "', root link '" << root
            << "', " << leaves.size() << " chains\n";
  for (const std::string& leaf : leaves) {
    auto chain = description->chain(root, leaf);
    if (!chain) return fail(chain.error());
    std::cout << "\nchain " << root << " -> " << leaf << ": " << chain->dofs() << " moving joints\n";
    for (const duet::Joint& j : chain->joints()) {
      std::cout << "  " << std::left << std::setw(24) << j.name << std::setw(11)
                << duet::to_string(j.type) << " axis [" << j.axis.transpose() << "]"
                << "  q [" << limit_text(j.limits.lower) << ", " << limit_text(j.limits.upper)
                << "]  qd_max " << j.limits.velocity << "  effort " << j.limits.effort;
      if (j.limits.acceleration) std::cout << "  qdd_max " << *j.limits.acceleration;
      std::cout << "\n";
    }
  }
  std::cout << "\nok\n";
  return 0;
}

int fk(const std::string& file, const std::string& base, const std::string& tip,
       std::span<char*> q_args) {
  auto chain = duet::load_chain(file, base, tip);
  if (!chain) return fail(chain.error());
  if (static_cast<int>(q_args.size()) != chain->dofs()) {
    std::cerr << "error: chain " << base << " -> " << tip << " has " << chain->dofs()
              << " moving joints, got " << q_args.size() << " joint values\n";
    return 1;
  }
  Eigen::VectorXd q(chain->dofs());
  for (int i = 0; i < chain->dofs(); ++i) {
    const std::string_view text = q_args[static_cast<std::size_t>(i)];
    const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), q[i]);
    if (ec != std::errc{} || end != text.data() + text.size() || !std::isfinite(q[i])) {
      std::cerr << "error: joint value " << i + 1 << " ('" << text << "') is not a finite number\n";
      return 1;
    }
  }
  duet::DynamicData data(*chain);
  duet::forward_kinematics(*chain, data, q);
  const Eigen::Isometry3d& T = data.base_T_tool;
  const Eigen::Quaterniond rotation(T.linear());
  std::cout << std::setprecision(17) << "{\n  \"base\": \"" << base << "\",\n  \"tip\": \"" << tip
            << "\",\n  \"q\": [";
  for (int i = 0; i < q.size(); ++i) std::cout << (i ? ", " : "") << q[i];
  const Eigen::Vector3d p = T.translation();
  std::cout << "],\n  \"position\": [" << p.x() << ", " << p.y() << ", " << p.z() << "],\n"
            << "  \"quaternion_xyzw\": [" << rotation.x() << ", " << rotation.y() << ", "
            << rotation.z() << ", " << rotation.w() << "],\n  \"matrix\": [";
  for (int r = 0; r < 4; ++r) {
    std::cout << (r ? ", " : "") << "[";
    for (int c = 0; c < 4; ++c) std::cout << (c ? ", " : "") << T.matrix()(r, c);
    std::cout << "]";
  }
  std::cout << "]\n}\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const std::span<char*> args(argv, static_cast<std::size_t>(argc));
  if (args.size() < 3) return usage();
  const std::string_view command = args[1];
  if (command == "check" && args.size() == 3) return check(args[2]);
  if (command == "fk" && args.size() >= 5) return fk(args[2], args[3], args[4], args.subspan(5));
  return usage();
}
