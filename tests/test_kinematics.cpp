// Forward kinematics, Jacobians and manipulability against independent
// oracles: KDL on the same URDF, central finite differences, the SVD.

#include <csignal>
#include <random>
#include <string>

#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>

#include <duet/duet.hpp>

#include "support/kdl_oracle.hpp"
#include "support/paths.hpp"
#include "support/random_chain.hpp"
#include "support/seed.hpp"

namespace {

using duet::test::pose_distance;

/// Checks duet's FK, link frames and Jacobian against KDL at `samples` random q.
template <int N>
void check_against_kdl(const duet::Chain<N>& chain, const KDL::Chain& kdl, std::mt19937_64& rng,
                       int samples) {
  REQUIRE(static_cast<int>(kdl.getNrOfJoints()) == chain.dofs());
  REQUIRE(kdl.getNrOfSegments() + 1 == chain.bodies().size());
  duet::KinematicsData<N> data(chain);
  KDL::ChainFkSolverPos_recursive kdl_fk(kdl);
  KDL::ChainJntToJacSolver kdl_jac(kdl);
  KDL::Jacobian J_kdl(kdl.getNrOfJoints());
  for (int s = 0; s < samples; ++s) {
    const Eigen::VectorXd q = duet::test::random_configuration(chain, rng);
    CAPTURE(s, q.transpose());
    const KDL::JntArray q_kdl = duet::test::to_kdl(q);
    typename duet::Chain<N>::JointVector q_n = q;
    duet::compute_tool_jacobian(chain, data, q_n);
    duet::update_link_frames(chain, data);

    KDL::Frame tip;
    REQUIRE(kdl_fk.JntToCart(q_kdl, tip) >= 0);
    CHECK(pose_distance(data.base_T_tool, duet::test::to_eigen(tip)) < 1e-12);
    for (std::size_t b = 1; b < chain.bodies().size(); ++b) {
      KDL::Frame link;
      REQUIRE(kdl_fk.JntToCart(q_kdl, link, static_cast<int>(b)) >= 0);
      CAPTURE(chain.bodies()[b].link);
      CHECK(pose_distance(data.base_T_link[b], duet::test::to_eigen(link)) < 1e-12);
    }
    REQUIRE(kdl_jac.JntToJac(q_kdl, J_kdl) >= 0);
    CHECK((data.base_J_tool - J_kdl.data).cwiseAbs().maxCoeff() < 1e-12);
  }
}

/// Central finite differences of FK: linear rows from positions, angular rows
/// from log(R(q+h) R(q-h)ᵀ), both in the base frame; and the tool-frame rows.
template <int N>
void check_against_finite_differences(const duet::Chain<N>& chain, std::mt19937_64& rng,
                                      int samples) {
  duet::KinematicsData<N> data(chain);
  duet::KinematicsData<N> plus(chain);
  duet::KinematicsData<N> minus(chain);
  const double h = 1e-6;
  for (int s = 0; s < samples; ++s) {
    typename duet::Chain<N>::JointVector q = duet::test::random_configuration(chain, rng);
    CAPTURE(s, q.transpose());
    duet::compute_tool_jacobian(chain, data, q);
    duet::tool_jacobian_in_tool_frame(data);
    const Eigen::Matrix3d base_R_tool = data.base_T_tool.linear();
    for (int i = 0; i < chain.dofs(); ++i) {
      auto q_plus = q;
      auto q_minus = q;
      q_plus[i] += h;
      q_minus[i] -= h;
      duet::forward_kinematics(chain, plus, q_plus);
      duet::forward_kinematics(chain, minus, q_minus);
      const Eigen::Vector3d v =
          (plus.base_T_tool.translation() - minus.base_T_tool.translation()) / (2 * h);
      const Eigen::AngleAxisd dR(plus.base_T_tool.linear() * minus.base_T_tool.linear().transpose());
      const Eigen::Vector3d w = dR.axis() * dR.angle() / (2 * h);
      CAPTURE(i);
      CHECK((data.base_J_tool.col(i).template head<3>() - v).norm() < 1e-7);
      CHECK((data.base_J_tool.col(i).template tail<3>() - w).norm() < 1e-7);
      // Body-frame twist: R(q)ᵀ ṗ and the rotation increment seen from the tool.
      const Eigen::AngleAxisd dR_tool(minus.base_T_tool.linear().transpose() * plus.base_T_tool.linear());
      CHECK((data.tool_J_tool.col(i).template head<3>() - base_R_tool.transpose() * v).norm() < 1e-7);
      CHECK((data.tool_J_tool.col(i).template tail<3>() - dR_tool.axis() * dR_tool.angle() / (2 * h)).norm() < 1e-7);
    }
  }
}

}  // namespace

TEST_CASE("FK, link frames and Jacobian match KDL on the Gen3", "[kinematics][kdl]") {
  std::mt19937_64 rng(duet::test::seed());
  const std::string file = duet::test::robot_file("gen3.urdf");
  for (const char* tip : {"end_effector_link", "tool_frame"}) {
    CAPTURE(tip);
    auto chain = duet::load_chain<7>(file, "base_link", tip);
    REQUIRE(chain);
    check_against_kdl(*chain, duet::test::kdl_chain_from_file(file, "base_link", tip), rng, 500);
  }
}

TEST_CASE("FK and Jacobian match KDL on both dual-arm chains", "[kinematics][kdl]") {
  std::mt19937_64 rng(duet::test::seed());
  const std::string file = duet::test::robot_file("dual_arm.urdf");
  for (const char* side : {"left", "right"}) {
    const std::string s = side;
    // From the arm's own base, and from the shared root through the torso mount.
    for (const std::string& base : {s + "_base_link", std::string("base_link")}) {
      CAPTURE(base);
      auto chain = duet::load_chain<7>(file, base, s + "_tool_frame");
      REQUIRE(chain);
      check_against_kdl(*chain, duet::test::kdl_chain_from_file(file, base, s + "_tool_frame"), rng, 200);
    }
  }
}

TEST_CASE("FK and Jacobian match KDL on seeded random chains", "[kinematics][kdl][random]") {
  std::mt19937_64 rng(duet::test::seed());
  for (int c = 0; c < 200; ++c) {
    const auto random = duet::test::random_chain(rng);
    CAPTURE(c, random.urdf);
    auto description = duet::UrdfDescription::from_string(random.urdf);
    REQUIRE(description);
    auto chain = description->chain(random.base, random.tip);
    REQUIRE(chain);
    REQUIRE(chain->dofs() == random.dofs);
    check_against_kdl(*chain, duet::test::kdl_chain_from_string(random.urdf, random.base, random.tip), rng, 20);
  }
}

TEST_CASE("Jacobians match central finite differences", "[kinematics][finite-differences]") {
  std::mt19937_64 rng(duet::test::seed());
  auto gen3 = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(gen3);
  check_against_finite_differences(*gen3, rng, 200);
  for (int c = 0; c < 50; ++c) {
    const auto random = duet::test::random_chain(rng);
    CAPTURE(c, random.urdf);
    auto chain = duet::UrdfDescription::from_string(random.urdf)->chain(random.base, random.tip);
    REQUIRE(chain);
    check_against_finite_differences(*chain, rng, 10);
  }
}

TEST_CASE("A tool offset composes with the tip frame", "[kinematics]") {
  std::mt19937_64 rng(duet::test::seed());
  auto flange = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "end_effector_link");
  REQUIRE(flange);
  Eigen::Isometry3d tip_T_tool = Eigen::Isometry3d::Identity();
  tip_T_tool.translation() << 0.01, -0.02, 0.15;
  tip_T_tool.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  auto tool = flange->with_tool(tip_T_tool);
  REQUIRE(tool);
  duet::Gen3Data a(*flange);
  duet::Gen3Data b(*tool);
  for (int s = 0; s < 100; ++s) {
    const duet::Gen3Chain::JointVector q = duet::test::random_configuration(*flange, rng);
    duet::forward_kinematics(*flange, a, q);
    duet::forward_kinematics(*tool, b, q);
    CHECK(pose_distance(a.base_T_tool * tip_T_tool, b.base_T_tool) < 1e-12);
  }
  Eigen::Isometry3d sheared = tip_T_tool;
  sheared.linear()(0, 1) += 0.1;
  CHECK(flange->with_tool(sheared).error().code == duet::ModelErrorCode::invalid_transform);
}

TEST_CASE("Manipulability equals the product of the singular values", "[kinematics]") {
  std::mt19937_64 rng(duet::test::seed());
  auto gen3 = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(gen3);
  duet::Gen3Data data(*gen3);
  for (int s = 0; s < 200; ++s) {
    const duet::Gen3Chain::JointVector q = duet::test::random_configuration(*gen3, rng);
    duet::compute_tool_jacobian(*gen3, data, q);
    const Eigen::JacobiSVD<Eigen::Matrix<double, 6, 7>> svd(data.base_J_tool);
    const double expected = svd.singularValues().prod();
    CHECK(duet::manipulability(data) == Approx(expected).epsilon(1e-9).margin(1e-15));
  }
  // Stretched straight up, joints 1, 3, 5 and 7 share one axis: singular.
  duet::compute_tool_jacobian(*gen3, data, duet::Gen3Chain::JointVector::Zero());
  CHECK(duet::manipulability(data) < 1e-9);

  // Fewer than six joints: sqrt(det(Jᵀ J)).
  for (int c = 0; c < 20; ++c) {
    const auto random = duet::test::random_chain(rng, 2, 5);
    auto chain = duet::UrdfDescription::from_string(random.urdf)->chain(random.base, random.tip);
    REQUIRE(chain);
    duet::DynamicData small(*chain);
    const Eigen::VectorXd q = duet::test::random_configuration(*chain, rng);
    duet::compute_tool_jacobian(*chain, small, q);
    const Eigen::JacobiSVD<Eigen::MatrixXd> svd(small.base_J_tool);
    CHECK(duet::manipulability(small) == Approx(svd.singularValues().prod()).epsilon(1e-9).margin(1e-15));
  }
}

// --- issue 9, item 12: a Data is checked against the model it is used with ---

namespace {

/// Runs `violation` in a child process and reports whether it stopped there
/// with SIGABRT after printing a duet precondition message containing
/// `expected_text`: DUET_EXPECTS's contract, tested as a death test.
template <class F>
bool aborts_with(F&& violation, const std::string& expected_text) {
  int pipe_fds[2];
  REQUIRE(::pipe(pipe_fds) == 0);
  const pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    ::close(pipe_fds[0]);
    ::dup2(pipe_fds[1], STDERR_FILENO);
    std::signal(SIGABRT, SIG_DFL);  // not Catch's handler: the child is to die, silently
    violation();
    ::_exit(0);  // it returned: the check is missing
  }
  ::close(pipe_fds[1]);
  std::string message;
  char buffer[512];
  for (ssize_t got; (got = ::read(pipe_fds[0], buffer, sizeof buffer)) > 0;)
    message.append(buffer, static_cast<std::size_t>(got));
  ::close(pipe_fds[0]);
  int status = 0;
  ::waitpid(child, &status, 0);
  INFO("child said: " << message);
  return WIFSIGNALED(status) && WTERMSIG(status) == SIGABRT &&
         message.find("duet: precondition failed") != std::string::npos &&
         message.find(expected_text) != std::string::npos;
}

}  // namespace

TEST_CASE("A Data knows the chain it was built for (model.check(data))", "[kinematics][contract]") {
  const std::string file = duet::test::robot_file("gen3.urdf");
  auto flange = duet::load_chain<7>(file, "base_link", "end_effector_link");
  auto tool = duet::load_chain<7>(file, "base_link", "tool_frame");
  REQUIRE((flange && tool));
  Eigen::Isometry3d gripper = Eigen::Isometry3d::Identity();
  gripper.translation() << 0.0, 0.0, 0.12;
  auto flange_with_tool = flange->with_tool(gripper);
  REQUIRE(flange_with_tool);
  auto again = duet::load_chain<7>(file, "base_link", "end_effector_link");  // the same file, another build
  REQUIRE(again);
  const duet::Gen3Chain copy = *flange;
  duet::Gen3Data data(*flange);
  CHECK(data.built_for(*flange));
  CHECK(data.built_for(copy));  // a copy of an immutable chain is the same chain
  CHECK_FALSE(data.built_for(*tool));  // one link more: the case that wrote out of bounds
  CHECK_FALSE(data.built_for(*flange_with_tool));  // same sizes, another tool frame
  CHECK_FALSE(data.built_for(*again));
  duet::Gen3Data resized(*flange);
  resized.base_T_link.pop_back();  // the public buffers can be resized behind its back
  CHECK_FALSE(resized.built_for(*flange));

  auto dynamic = duet::load_chain(file, "base_link", "tool_frame");
  REQUIRE(dynamic);
  duet::DynamicData dynamic_data(*dynamic);
  CHECK(dynamic_data.built_for(*dynamic));
  duet::DynamicData short_data(dynamic_data);
  short_data.q.resize(6);
  CHECK_FALSE(short_data.built_for(*dynamic));
}

TEST_CASE("Kinematics abort on a Data of another chain or a q of the wrong size (death tests)",
          "[kinematics][contract]") {
  const std::string file = duet::test::robot_file("gen3.urdf");
  auto flange = duet::load_chain<7>(file, "base_link", "end_effector_link");
  auto tool = duet::load_chain<7>(file, "base_link", "tool_frame");
  auto dynamic = duet::load_chain(file, "base_link", "tool_frame");
  REQUIRE((flange && tool && dynamic));
  const duet::Gen3Chain::JointVector q = duet::Gen3Chain::JointVector::Constant(0.2);
  // The case: a Data for the flange chain used with the tool chain.
  CHECK(aborts_with([&] {
    duet::Gen3Data data(*flange);
    duet::forward_kinematics(*tool, data, q);
  }, "data was built for this chain"));
  CHECK(aborts_with([&] {
    duet::Gen3Data data(*flange);
    duet::forward_kinematics(*flange, data, q);
    duet::update_link_frames(*tool, data);
  }, "data was built for this chain"));
  CHECK(aborts_with([&] {
    duet::Gen3Data data(*flange);
    duet::compute_tool_jacobian(*tool, data, q);
  }, "data was built for this chain"));
  CHECK(aborts_with([&] {
    duet::DynamicData data(*dynamic);
    duet::forward_kinematics(*dynamic, data, Eigen::VectorXd::Zero(6));
  }, "q has one entry per joint"));
  CHECK(aborts_with([&] {
    Eigen::VectorXd too_short(3);
    std::mt19937_64 rng(1);
    duet::detail::random_configuration(*dynamic, rng, too_short);
  }, "q has one entry per joint"));
  // Negative control: the right Data runs to the end in the child too.
  CHECK_FALSE(aborts_with([&] {
    duet::Gen3Data data(*tool);
    duet::forward_kinematics(*tool, data, q);
    duet::update_link_frames(*tool, data);
  }, "data was built for this chain"));
}
