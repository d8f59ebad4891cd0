// The hand-to-tool mapping against closed-form geometry: a clutch never
// jumps, displacements and rotations carry over as rigid motions of the VR
// frame, scaled; the absolute mode is a plain composition of frames.

#include <cmath>
#include <numbers>
#include <random>

#include <catch2/catch.hpp>

#include <duet/control/teleop_mapping.hpp>

#include "support/seed.hpp"

namespace {

Eigen::Isometry3d random_pose(std::mt19937_64& rng, double reach) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
  T.translation() = reach * Eigen::Vector3d(u(rng), u(rng), u(rng));
  return T;
}

Eigen::Vector3d random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
}

}  // namespace

TEST_CASE("Teleop mapping: the clutch never jumps, and motions carry over rigidly and scaled", "[control][mapping]") {
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> scale_of(0.2, 3.0);
  std::uniform_real_distribution<double> angle_of(0.05, 3.0);
  for (int trial = 0; trial < 500; ++trial) {
    duet::TeleopMappingConfig config;
    config.root_T_vr_world = random_pose(rng, 2.0);
    config.translation_scale = scale_of(rng);
    auto mapping = duet::TeleopMapping::create(config);
    REQUIRE(mapping);

    const Eigen::Isometry3d vr_T_hand0 = random_pose(rng, 1.0);
    const Eigen::Isometry3d root_T_tool0 = random_pose(rng, 1.0);
    mapping->engage(vr_T_hand0, root_T_tool0);
    REQUIRE(mapping->engaged());

    // No jump on engage.
    const Eigen::Isometry3d first = mapping->root_T_target(vr_T_hand0);
    CHECK((first.matrix() - root_T_tool0.matrix()).cwiseAbs().maxCoeff() < 1e-12);

    // A pure translation Δ of the hand in the VR world moves the tool by
    // s · R_root_vr · Δ and does not turn it.
    const Eigen::Vector3d delta_vr = 0.3 * random_unit(rng);
    Eigen::Isometry3d vr_T_hand1 = vr_T_hand0;
    vr_T_hand1.translation() += delta_vr;
    const Eigen::Isometry3d moved = mapping->root_T_target(vr_T_hand1);
    const Eigen::Vector3d expected_position =
        root_T_tool0.translation() + config.translation_scale * (config.root_T_vr_world.linear() * delta_vr);
    CHECK((moved.translation() - expected_position).norm() < 1e-12);
    CHECK((moved.linear() - root_T_tool0.linear()).cwiseAbs().maxCoeff() < 1e-12);

    // A pure rotation of the hand by θ about the VR-world axis a (hand
    // position fixed) turns the tool by θ about R_root_vr·a, in place.
    const Eigen::Vector3d axis_vr = random_unit(rng);
    const double angle = angle_of(rng);
    Eigen::Isometry3d vr_T_hand2 = vr_T_hand0;
    vr_T_hand2.linear() = Eigen::AngleAxisd(angle, axis_vr).toRotationMatrix() * vr_T_hand0.linear();
    const Eigen::Isometry3d turned = mapping->root_T_target(vr_T_hand2);
    CHECK((turned.translation() - root_T_tool0.translation()).norm() < 1e-12);
    const Eigen::AngleAxisd tool_turn(Eigen::Matrix3d(turned.linear() * root_T_tool0.linear().transpose()));
    CHECK(std::abs(tool_turn.angle() - angle) < 1e-9);
    CHECK((tool_turn.axis() - config.root_T_vr_world.linear() * axis_vr).norm() < 1e-9);
    CHECK(std::abs(turned.linear().determinant() - 1.0) < 1e-12);

    // Re-engaging elsewhere (the operator let go, moved, grabbed again)
    // starts from the new measured tool pose, not from the hand.
    const Eigen::Isometry3d vr_T_hand3 = random_pose(rng, 1.0);
    const Eigen::Isometry3d root_T_tool3 = random_pose(rng, 1.0);
    mapping->disengage();
    CHECK(!mapping->engaged());
    mapping->engage(vr_T_hand3, root_T_tool3);
    CHECK((mapping->root_T_target(vr_T_hand3).matrix() - root_T_tool3.matrix()).cwiseAbs().maxCoeff() < 1e-12);
  }
}

TEST_CASE("Teleop mapping: disengaged, the relative target holds the captured tool pose", "[control][mapping]") {
  std::mt19937_64 rng(duet::test::seed() + 1);
  auto mapping = duet::TeleopMapping::create({});
  REQUIRE(mapping);
  const Eigen::Isometry3d root_T_tool = random_pose(rng, 1.0);
  mapping->engage(random_pose(rng, 1.0), root_T_tool);
  mapping->disengage();
  const Eigen::Isometry3d held = mapping->root_T_target(random_pose(rng, 1.0));
  CHECK((held.matrix() - root_T_tool.matrix()).cwiseAbs().maxCoeff() < 1e-12);
}

TEST_CASE("Teleop mapping: the absolute mode composes the registered frames", "[control][mapping]") {
  std::mt19937_64 rng(duet::test::seed() + 2);
  for (int trial = 0; trial < 100; ++trial) {
    duet::TeleopMappingConfig config;
    config.mode = duet::MappingMode::absolute;
    config.root_T_vr_world = random_pose(rng, 2.0);
    config.hand_T_tool = random_pose(rng, 0.2);
    auto mapping = duet::TeleopMapping::create(config);
    REQUIRE(mapping);
    const Eigen::Isometry3d vr_T_hand = random_pose(rng, 1.0);
    const Eigen::Isometry3d target = mapping->root_T_target(vr_T_hand);
    // The tool origin, written out point by point: p = R_rv (R_h p_ht + p_h) + p_rv.
    const Eigen::Vector3d p = config.root_T_vr_world.linear() *
                                  (vr_T_hand.linear() * config.hand_T_tool.translation() + vr_T_hand.translation()) +
                              config.root_T_vr_world.translation();
    CHECK((target.translation() - p).norm() < 1e-12);
    const Eigen::Matrix3d R =
        config.root_T_vr_world.linear() * vr_T_hand.linear() * config.hand_T_tool.linear();
    CHECK((target.linear() - R).cwiseAbs().maxCoeff() < 1e-12);
  }
}

TEST_CASE("Teleop mapping: bad configurations are typed errors naming the field", "[control][mapping]") {
  const auto refused = [](const duet::TeleopMappingConfig& config, const char* field) {
    auto mapping = duet::TeleopMapping::create(config);
    REQUIRE(!mapping);
    CHECK(std::string(mapping.error().argument) == field);
  };
  duet::TeleopMappingConfig config;
  config.translation_scale = std::numeric_limits<double>::quiet_NaN();
  refused(config, "translation_scale");
  config.translation_scale = 0.0;
  refused(config, "translation_scale");
  config.translation_scale = -1.0;
  refused(config, "translation_scale");
  config = {};
  config.root_T_vr_world.linear() *= 2.0;
  refused(config, "root_T_vr_world");
  config = {};
  config.root_T_vr_world.translation().x() = std::numeric_limits<double>::infinity();
  refused(config, "root_T_vr_world");
  config = {};
  config.hand_T_tool.linear() = Eigen::Vector3d(1.0, 1.0, -1.0).asDiagonal();  // a reflection
  refused(config, "hand_T_tool");
}
