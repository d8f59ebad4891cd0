// The full dual-arm tick with every duet penalty on (and once more with the
// tool speed cap on, whose stop look-ahead costs the most),
// in closed loop with a kinematic robot, on random targets that bring the
// arms near each other and near the table: per-tick computation time (the
// controller's own measurement) as mean, median, p99, p99.9 and max, and
// the share of each stage. A yardstick runs beside each tick on the same
// joints: KDL's forward kinematics and tool Jacobian of both arms (the least
// a velocity controller computes), so the tick is also quoted as a ratio
// that the machine's load hits alike. The table goes to stderr; stdout
// stays Google Benchmark's.
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainjnttojacsolver.hpp>

#include <duet/duet.hpp>

#include "support/kdl_oracle.hpp"

namespace {
constexpr const char* stage_names[] = {"inputs", "kinematics", "resolved rate", "penalties", "limiter", "guard", "monitor"};

template <int N, bool ToolCap>
void BM_dual_arm_tick(benchmark::State& state) {
  const std::string urdf = std::string(DUET_ROBOTS_DIR) + "/dual_arm.urdf";
  const auto description = *duet::UrdfDescription::from_file(urdf);
  const auto robot = *duet::load_dual_arm<N>(description, "left_base_link", "left_tool_frame", "right_base_link",
                                             "right_tool_frame");
  const auto allowed = *duet::AllowedCollisions::from_srdf(std::string(DUET_ROBOTS_DIR) + "/dual_arm.srdf");
  Eigen::Isometry3d table = Eigen::Isometry3d::Identity();
  table.translation() << 0.75, 0.0, 0.725;
  const duet::Obstacle obstacles[] = {{"table", table, {duet::ShapeType::box, 0, 0, {0.8, 1.2, 0.05}}}};
  const auto model = *duet::CollisionModel::build(description, robot, allowed, obstacles);
  duet::ControllerConfig<> config;
  config.tool_speed_cap.enabled = ToolCap;
  auto controller = *duet::DualArmController<N, std::chrono::steady_clock, duet::JointLimitPenalty<N>,
                                             duet::SingularityPenalty<N>, duet::CollisionPenalty<N>>::
      create(robot, model, config, *duet::JointLimitPenalty<N>::create(), *duet::SingularityPenalty<N>::create(robot),
             *duet::CollisionPenalty<N>::create(model, robot.left.dofs()));
  auto out = controller.make_output();
  typename duet::Chain<N>::JointVector q_left(7), q_right(7);
  q_left << 0.0, -0.3, 0.0, 1.2, 0.0, 0.6, 0.0;
  q_right = q_left;
  std::mt19937_64 rng(20261217);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  duet::OperatorSample sample;
  Eigen::Vector3d goal_left = Eigen::Vector3d::Zero(), goal_right = Eigen::Vector3d::Zero();
  auto now = std::chrono::steady_clock::time_point{} + std::chrono::hours(1);
  std::vector<double> ns, kdl_ns;
  const KDL::Chain kdl_chains[2] = {duet::test::kdl_chain_from_file(urdf, "left_base_link", "left_tool_frame"),
                                    duet::test::kdl_chain_from_file(urdf, "right_base_link", "right_tool_frame")};
  KDL::ChainFkSolverPos_recursive kdl_fk[2] = {KDL::ChainFkSolverPos_recursive(kdl_chains[0]),
                                               KDL::ChainFkSolverPos_recursive(kdl_chains[1])};
  KDL::ChainJntToJacSolver kdl_jac[2] = {KDL::ChainJntToJacSolver(kdl_chains[0]), KDL::ChainJntToJacSolver(kdl_chains[1])};
  KDL::JntArray kdl_q[2] = {KDL::JntArray(7), KDL::JntArray(7)};
  KDL::Frame kdl_tool;
  KDL::Jacobian kdl_J(7);
  std::array<double, 7> stage_total{};
  long k = 0;
  long active_ticks = 0, guard_brakes = 0, monitor_stops = 0;
  for (auto _ : state) {
    now += std::chrono::milliseconds(1);
    (void)controller.set_robot_state(now, q_left, q_right);
    if (k % 11 == 0) {
      if (k % 2200 == 0) {  // a new random target every 2.2 s: inwards, down, around
        goal_left << 0.15 * u(rng), -0.3 + 0.15 * u(rng), -0.25 + 0.1 * u(rng);
        goal_right << 0.15 * u(rng), 0.3 + 0.15 * u(rng), -0.25 + 0.1 * u(rng);
      }
      sample.left.grip = sample.right.grip = k < 100 ? 0.0 : 0.7;
      auto pl = sample.left.vr_world_T_hand.translation();
      auto pr = sample.right.vr_world_T_hand.translation();
      pl += 0.02 * (goal_left - pl);
      pr += 0.02 * (goal_right - pr);
      (void)controller.set_operator(now, now, sample);
    }
    benchmark::DoNotOptimize(controller.tick(now, out));
    for (int i = 0; i < 7; ++i) kdl_q[0](static_cast<unsigned>(i)) = q_left[i], kdl_q[1](static_cast<unsigned>(i)) = q_right[i];
    const auto kdl_start = std::chrono::steady_clock::now();
    for (int arm = 0; arm < 2; ++arm) {
      kdl_fk[arm].JntToCart(kdl_q[arm], kdl_tool);
      kdl_jac[arm].JntToJac(kdl_q[arm], kdl_J);
      benchmark::DoNotOptimize(kdl_J.data.data());
    }
    const auto kdl_time = std::chrono::steady_clock::now() - kdl_start;
    q_left += config.period_s * out.left.qd;
    q_right += config.period_s * out.right.qd;
    if (k > 200) {
      active_ticks += (out.left.state == duet::ArmState::active) + (out.right.state == duet::ArmState::active);
      guard_brakes += out.guard_pair >= 0;
      monitor_stops += out.status == duet::TickStatus::monitor_stop;
      ns.push_back(static_cast<double>(out.compute_time.count()));
      kdl_ns.push_back(static_cast<double>(std::chrono::duration_cast<std::chrono::nanoseconds>(kdl_time).count()));
      for (std::size_t s = 0; s < stage_total.size(); ++s) stage_total[s] += static_cast<double>(out.stage_time[s].count());
    }
    ++k;
  }
  if (ns.empty()) return;
  std::vector<double> sorted = ns;
  std::sort(sorted.begin(), sorted.end());
  const auto at = [&](double p) { return sorted[std::min(sorted.size() - 1, static_cast<std::size_t>(p * static_cast<double>(sorted.size())))]; };
  double sum = 0.0;
  for (double x : ns) sum += x;
  const double mean = sum / static_cast<double>(ns.size());
  std::fprintf(stderr, "dual-arm tick (%s, tool cap %s, %zu ticks): mean %.1f us, median %.1f us, p99 %.1f us, p99.9 %.1f us, max %.1f us\n",
               N == Eigen::Dynamic ? "dynamic" : "fixed 7", ToolCap ? "on" : "off", ns.size(), mean / 1e3, at(0.5) / 1e3, at(0.99) / 1e3,
               at(0.999) / 1e3, sorted.back() / 1e3);
  double kdl_sum = 0.0;
  for (double x : kdl_ns) kdl_sum += x;
  const double kdl_mean = kdl_sum / static_cast<double>(kdl_ns.size());
  std::fprintf(stderr, "  beside it, KDL's FK + tool Jacobian of both arms: mean %.2f us; the tick = %.1fx that\n", kdl_mean / 1e3,
               mean / kdl_mean);
  double stages = 0.0;
  for (double x : stage_total) stages += x;
  std::fprintf(stderr, "  arms ACTIVE %.1f%% of the time; ticks where the guard braked an arm %ld, monitor stops %ld\n",
               50.0 * static_cast<double>(active_ticks) / static_cast<double>(ns.size()), guard_brakes, monitor_stops);
  std::fprintf(stderr, "  share of the tick by stage:");
  for (std::size_t s = 0; s < stage_total.size(); ++s) std::fprintf(stderr, " %s %.0f%%", stage_names[s], 100.0 * stage_total[s] / stages);
  std::fprintf(stderr, "\n");
  state.counters["mean_us"] = mean / 1e3;
  state.counters["p999_us"] = at(0.999) / 1e3;
  state.counters["tick_per_kdl_fk_jacobian"] = mean / kdl_mean;
}
}  // namespace

BENCHMARK(BM_dual_arm_tick<7, false>)->Iterations(20000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_dual_arm_tick<Eigen::Dynamic, false>)->Iterations(20000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_dual_arm_tick<7, true>)->Iterations(20000)->Unit(benchmark::kMicrosecond);
BENCHMARK_MAIN();
