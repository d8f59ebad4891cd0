// A full self-collision pass over every pair of the dual-arm robot at seeded
// random configurations: placing the geometries, culling by separation bounds and
// exact distances for the pairs inside the influence distance, then the
// damper rows for both arms (14 joints). Mean and p99 per pass, with the
// number of pairs whose exact distance was computed.
//
//   bench_collision

#include <cstdio>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include <duet/collision/distance.hpp>
#include <duet/ik/detail/joint_space.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/penalties/self_collision.hpp>

#include "side_by_side.hpp"

int main() {
  const std::string dir = DUET_ROBOTS_DIR;
  const auto description = duet::UrdfDescription::from_file(dir + "/dual_arm.urdf");
  const auto allowed = duet::AllowedCollisions::from_srdf(dir + "/dual_arm.srdf");
  if (!description || !allowed) return 1;
  const auto robot = duet::load_dual_arm<7>(*description, "left_base_link", "left_tool_frame", "right_base_link",
                                            "right_tool_frame");
  if (!robot) return 1;
  const auto model = duet::CollisionModel::build(*description, *robot, *allowed);
  if (!model) return 1;
  duet::KinematicsData<7> left(robot->left), right(robot->right);
  auto damper = *duet::SelfCollisionDamper<7>::create(*model, 7);
  duet::CollisionData data = damper.make_data(*model);  // culls at the damper's influence distance

  std::mt19937_64 rng(20261212ULL);
  std::vector<Eigen::Matrix<double, 7, 1>> qs_left(4096), qs_right(4096);
  for (int i = 0; i < 4096; ++i) {
    duet::detail::random_configuration(robot->left, rng, qs_left[static_cast<std::size_t>(i)]);
    duet::detail::random_configuration(robot->right, rng, qs_right[static_cast<std::size_t>(i)]);
  }
  long near = 0, passes = 0, colliding = 0;
  Eigen::Matrix<double, 14, 1> qd;
  const auto pass = [&](int i, bool with_damper) {
    const auto k = static_cast<std::size_t>(i);
    duet::forward_kinematics(robot->left, left, qs_left[k]);
    duet::update_link_frames(robot->left, left);
    duet::forward_kinematics(robot->right, right, qs_right[k]);
    duet::update_link_frames(robot->right, right);
    duet::place_geometries(*model, data, *robot, left, right);
    colliding += !duet::compute_distances(*model, data);
    near += data.near_pairs;
    ++passes;
    if (with_damper) {
      qd.setConstant(0.5);
      benchmark::DoNotOptimize(damper.apply(*model, data, *robot, left, right, qd, 1e-3));
    }
    benchmark::DoNotOptimize(data.pairs.data());
  };
  // The configurations a damped controller lives in: free of collisions.
  std::vector<int> free_configurations;
  for (int i = 0; i < 4096; ++i) {
    pass(i, false);
    if (data.colliding_pairs == 0) free_configurations.push_back(i);
  }
  const int n_free = static_cast<int>(free_configurations.size());
  near = passes = colliding = 0;
  const auto stats = duet::bench::side_by_side({[&](int i) { pass(i, false); }, [&](int i) { pass(i, true); }},
                                               4096, 16, 5000);
  const double near_all = static_cast<double>(near) / static_cast<double>(passes);
  const double colliding_share = 100.0 * static_cast<double>(colliding) / static_cast<double>(passes);
  near = passes = 0;
  const auto free_stats = duet::bench::side_by_side(
      {[&](int i) { pass(free_configurations[static_cast<std::size_t>(i % n_free)], false); }}, n_free, 16, 5000);
  const double near_free = static_cast<double>(near) / static_cast<double>(passes);
  std::fprintf(stderr, "%zu geometries, %zu pairs checked per pass (of %zu without the allowed list)\n",
              model->geometries().size(), model->pairs().size(),
              duet::CollisionModel::build(*description, *robot)->pairs().size());
  duet::bench::print_row("full pass (FK, place, distances)", stats[0]);
  duet::bench::print_row("full pass + damper (14 joints)", stats[1]);
  std::fprintf(stderr, "  pairs with an exact distance per pass: %.2f on average; passes in collision: %.1f %%\n", near_all,
              colliding_share);
  duet::bench::print_row("full pass, collision-free configurations only", free_stats[0]);
  std::fprintf(stderr, "  pairs with an exact distance per pass: %.2f on average (%d configurations)\n", near_free, n_free);
  return 0;
}
