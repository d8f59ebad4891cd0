// duet-inspect — check a robot description and ask it questions.
//
//   duet-inspect check URDF                      validate; print chains, joints, limits
//   duet-inspect fk URDF BASE TIP q1 … qn        tool pose as JSON
//   duet-inspect ik URDF BASE TIP x y z qx qy qz qw [--seed q1 … qn]
//                                                joint solution as JSON
//
// Exit status: 0 on success, 1 when the description or the question is
// wrong (the typed error goes to stderr) or the IK did not converge, 2 on
// bad usage.

#include <charconv>
#include <cmath>
#include <iomanip>
#include <iostream>
#include <span>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include <duet/duet.hpp>

namespace {

int usage() {
  std::cerr << "usage:\n"
               "  duet-inspect check URDF\n"
               "  duet-inspect fk URDF BASE TIP q1 ... qn\n"
               "  duet-inspect ik URDF BASE TIP x y z qx qy qz qw [--seed q1 ... qn]\n";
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
/// Depth first with an explicit stack: a description may be thousands of
/// links deep, and recursion would put each on the call stack.
std::vector<std::string> collect_leaves(const urdf::Link& root) {
  std::vector<std::string> leaves;
  std::vector<const urdf::Link*> stack{&root};
  while (!stack.empty()) {
    const urdf::Link* link = stack.back();
    stack.pop_back();
    if (link->child_links.empty()) leaves.push_back(link->name);
    for (auto child = link->child_links.rbegin(); child != link->child_links.rend(); ++child)
      stack.push_back(child->get());
  }
  return leaves;
}

int check(const std::string& file) {
  auto description = duet::UrdfDescription::from_file(file);
  if (!description) return fail(description.error());
  const std::string root = description->root_link();
  const std::vector<std::string> leaves = collect_leaves(*description->urdf().getRoot());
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

/// Parses `texts` as finite numbers into `out`; names the bad one on failure.
bool parse_numbers(std::span<char*> texts, const char* what, Eigen::VectorXd& out) {
  out.resize(static_cast<int>(texts.size()));
  for (std::size_t i = 0; i < texts.size(); ++i) {
    const std::string_view text = texts[i];
    double& value = out[static_cast<int>(i)];
    const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
    if (ec != std::errc{} || end != text.data() + text.size() || !std::isfinite(value)) {
      std::cerr << "error: " << what << " " << i + 1 << " ('" << text << "') is not a finite number\n";
      return false;
    }
  }
  return true;
}

void print_vector(const char* name, const Eigen::VectorXd& v) {
  std::cout << "  \"" << name << "\": [";
  for (int i = 0; i < v.size(); ++i) std::cout << (i ? ", " : "") << v[i];
  std::cout << "]";
}

int fk(const std::string& file, const std::string& base, const std::string& tip,
       std::span<char*> q_args) {
  auto chain = duet::load_chain(file, base, tip);
  if (!chain) return fail(chain.error());
  Eigen::VectorXd q;
  if (!parse_numbers(q_args, "joint value", q)) return 1;
  if (q.size() != chain->dofs()) {
    std::cerr << "error: chain " << base << " -> " << tip << " has " << chain->dofs()
              << " moving joints, got " << q.size() << " joint values\n";
    return 1;
  }
  duet::DynamicData data(*chain);
  duet::forward_kinematics(*chain, data, q);
  const Eigen::Isometry3d& T = data.base_T_tool;
  const Eigen::Quaterniond rotation(T.linear());
  std::cout << std::setprecision(17) << "{\n  \"base\": \"" << base << "\",\n  \"tip\": \"" << tip << "\",\n";
  print_vector("q", q);
  std::cout << ",\n";
  print_vector("position", T.translation());
  std::cout << ",\n";
  print_vector("quaternion_xyzw", rotation.coeffs());
  std::cout << ",\n  \"matrix\": [";
  for (int r = 0; r < 4; ++r) {
    std::cout << (r ? ", " : "") << "[";
    for (int c = 0; c < 4; ++c) std::cout << (c ? ", " : "") << T.matrix()(r, c);
    std::cout << "]";
  }
  std::cout << "]\n}\n";
  return 0;
}

int ik(const std::string& file, const std::string& base, const std::string& tip, std::span<char*> args) {
  auto chain = duet::load_chain(file, base, tip);
  if (!chain) return fail(chain.error());
  std::span<char*> seed_args;
  for (std::size_t i = 0; i < args.size(); ++i) {
    if (std::string_view(args[i]) == "--seed") {
      seed_args = args.subspan(i + 1);
      args = args.first(i);
      break;
    }
  }
  Eigen::VectorXd pose;
  if (args.size() != 7) return usage();
  if (!parse_numbers(args, "pose value", pose)) return 1;
  Eigen::Quaterniond rotation(pose[6], pose[3], pose[4], pose[5]);
  // Typed-in quaternions have few digits: normalise those close to unit.
  if (std::abs(rotation.norm() - 1.0) > 1e-3) {
    std::cerr << "error: quaternion (" << pose.tail<4>().transpose() << ") is not a unit quaternion\n";
    return 1;
  }
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  target.translation() = pose.head<3>();
  target.linear() = rotation.normalized().toRotationMatrix();

  Eigen::VectorXd seed = Eigen::VectorXd::Zero(chain->dofs());
  if (!seed_args.empty()) {
    if (!parse_numbers(seed_args, "seed value", seed)) return 1;
    if (seed.size() != chain->dofs()) {
      std::cerr << "error: chain " << base << " -> " << tip << " has " << chain->dofs()
                << " moving joints, got " << seed.size() << " seed values\n";
      return 1;
    }
  }
  duet::LevenbergMarquardt<Eigen::Dynamic, duet::damping::Adaptive> solver(*chain);
  auto result = solver.solve(target, seed);
  if (!result) {
    std::cerr << "error: " << result.error().what() << "\n";
    return 1;
  }
  static constexpr const char* status_names[] = {"converged", "iteration_limit", "deadline", "unreachable"};
  std::cout << std::setprecision(17) << "{\n  \"status\": \"" << status_names[static_cast<int>(result->status)]
            << "\",\n";
  print_vector("q", result->q);
  std::cout << ",\n  \"position_error\": " << result->position_error
            << ",\n  \"rotation_error\": " << result->rotation_error
            << ",\n  \"iterations\": " << result->iterations << ",\n  \"restarts\": " << result->restarts
            << "\n}\n";
  return result->converged() ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  const std::span<char*> args(argv, static_cast<std::size_t>(argc));
  if (args.size() < 3) return usage();
  const std::string_view command = args[1];
  if (command == "check" && args.size() == 3) return check(args[2]);
  if (command == "fk" && args.size() >= 5) return fk(args[2], args[3], args[4], args.subspan(5));
  if (command == "ik" && args.size() >= 5) return ik(args[2], args[3], args[4], args.subspan(5));
  return usage();
}
