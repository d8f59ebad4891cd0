// duet's own Gen3 description against Kinova's reference URDF (BSD-3, kept
// with its licence in tests/reference): same kinematics to 1e-9 at any joint
// vector, same limits. Both through duet, and the reference through KDL as well.

#include <filesystem>
#include <random>

#include <catch2/catch.hpp>

#include <duet/duet.hpp>

#include "support/kdl_oracle.hpp"
#include "support/paths.hpp"
#include "support/random_chain.hpp"
#include "support/seed.hpp"

TEST_CASE("gen3.urdf has the kinematics and limits of Kinova's reference", "[gen3][reference]") {
  std::mt19937_64 rng(duet::test::seed());
  auto ours = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "end_effector_link");
  // Never skipped: a missing reference fails here, loudly.
  INFO("Kinova's reference: " << DUET_KINOVA_REFERENCE_URDF);
  REQUIRE(std::filesystem::exists(DUET_KINOVA_REFERENCE_URDF));
  auto theirs = duet::load_chain<7>(DUET_KINOVA_REFERENCE_URDF, "base_link", "end_effector_link");
  if (!ours) FAIL(ours.error().what());
  if (!theirs) FAIL(theirs.error().what());
  const KDL::Chain kdl = duet::test::kdl_chain_from_file(DUET_KINOVA_REFERENCE_URDF, "base_link", "end_effector_link");
  KDL::ChainFkSolverPos_recursive kdl_fk(kdl);

  for (int i = 0; i < 7; ++i) {
    const auto& a = ours->joint(i);
    const auto& b = theirs->joint(i);
    CAPTURE(a.name);
    CHECK(a.name == b.name);
    CHECK(a.type == b.type);
    CHECK(a.limits.lower == b.limits.lower);
    CHECK(a.limits.upper == b.limits.upper);
    CHECK(a.limits.velocity == b.limits.velocity);
    CHECK(a.limits.effort == b.limits.effort);
    CHECK(a.child_link == b.child_link);
  }
  // DESIGN.md's facts, independently of both files.
  CHECK(ours->q_max()[1] == 2.24);
  CHECK(ours->q_max()[3] == 2.57);
  CHECK(ours->q_max()[5] == 2.09);
  CHECK(ours->qd_max()[0] == 1.3963);
  CHECK(ours->qd_max()[6] == 1.2218);

  duet::Gen3Data a(*ours);
  duet::Gen3Data b(*theirs);
  double worst = 0.0;
  for (int s = 0; s < 10000; ++s) {
    duet::Gen3Chain::JointVector q = duet::test::random_configuration(*ours, rng);
    if (s % 2) q = q.array() * 4.0;  // "any joint vector": far outside the limits too
    duet::forward_kinematics(*ours, a, q);
    duet::forward_kinematics(*theirs, b, q);
    duet::update_link_frames(*ours, a);
    duet::update_link_frames(*theirs, b);
    KDL::Frame reference;
    REQUIRE(kdl_fk.JntToCart(duet::test::to_kdl(q), reference) >= 0);
    worst = std::max({worst, duet::test::pose_distance(a.base_T_tool, b.base_T_tool),
                      duet::test::pose_distance(a.base_T_tool, duet::test::to_eigen(reference))});
    for (std::size_t l = 0; l < a.base_T_link.size(); ++l)
      worst = std::max(worst, duet::test::pose_distance(a.base_T_link[l], b.base_T_link[l]));
  }
  INFO("worst pose difference " << worst);
  CHECK(worst < 1e-9);
}
