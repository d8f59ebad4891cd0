// Forward kinematics and tool Jacobian of the Gen3: duet and KDL side by
// side on the same seeded joint vectors. Google Benchmark reports the means;
// the table after it reports mean, median, p99 and max and the KDL/duet
// ratios, measured in one interleaved loop.
//
//   bench_kinematics [--benchmark_filter=…]   (seed: DUET_BENCH_SEED, default 20261212)

#include <cstdio>
#include <cstdlib>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include <duet/duet.hpp>

#include "side_by_side.hpp"
#include "support/kdl_oracle.hpp"

namespace {

struct Gen3Setup {
  duet::Gen3Chain chain;
  KDL::Chain kdl;
  std::vector<duet::Gen3Chain::JointVector> q;
  std::vector<KDL::JntArray> q_kdl;

  static Gen3Setup make() {
    const std::string file = std::string(DUET_ROBOTS_DIR) + "/gen3.urdf";
    auto chain = duet::load_chain<7>(file, "base_link", "tool_frame");
    if (!chain) {
      std::fprintf(stderr, "%s\n", chain.error().what().c_str());
      std::exit(1);
    }
    Gen3Setup s{*chain, duet::test::kdl_chain_from_file(file, "base_link", "tool_frame"), {}, {}};
    const char* env = std::getenv("DUET_BENCH_SEED");
    const unsigned long long seed = env ? std::strtoull(env, nullptr, 10) : 20261212ULL;
    std::fprintf(stderr, "seed %llu\n", seed);
    std::mt19937_64 rng(seed);
    for (int i = 0; i < 1024; ++i) {
      duet::Gen3Chain::JointVector q;
      duet::detail::random_configuration(s.chain, rng, q);
      s.q.push_back(q);
      s.q_kdl.push_back(duet::test::to_kdl(q));
    }
    return s;
  }
};

const Gen3Setup& setup() {
  static const Gen3Setup s = Gen3Setup::make();
  return s;
}

void BM_fk_duet(benchmark::State& state) {
  const auto& s = setup();
  duet::Gen3Data data(s.chain);
  std::size_t i = 0;
  for (auto _ : state) {
    duet::forward_kinematics(s.chain, data, s.q[i++ & 1023]);
    benchmark::DoNotOptimize(data.base_T_tool);
  }
}
BENCHMARK(BM_fk_duet);

void BM_fk_kdl(benchmark::State& state) {
  const auto& s = setup();
  KDL::ChainFkSolverPos_recursive fk(s.kdl);
  KDL::Frame tip;
  std::size_t i = 0;
  for (auto _ : state) {
    fk.JntToCart(s.q_kdl[i++ & 1023], tip);
    benchmark::DoNotOptimize(tip);
  }
}
BENCHMARK(BM_fk_kdl);

void BM_jacobian_duet(benchmark::State& state) {
  const auto& s = setup();
  duet::Gen3Data data(s.chain);
  std::size_t i = 0;
  for (auto _ : state) {
    duet::compute_tool_jacobian(s.chain, data, s.q[i++ & 1023]);
    benchmark::DoNotOptimize(data.base_J_tool);
  }
}
BENCHMARK(BM_jacobian_duet);

void BM_jacobian_kdl(benchmark::State& state) {
  const auto& s = setup();
  KDL::ChainJntToJacSolver jac(s.kdl);
  KDL::Jacobian J(7);
  std::size_t i = 0;
  for (auto _ : state) {
    jac.JntToJac(s.q_kdl[i++ & 1023], J);
    benchmark::DoNotOptimize(J.data);
  }
}
BENCHMARK(BM_jacobian_kdl);

void BM_manipulability_duet(benchmark::State& state) {
  const auto& s = setup();
  duet::Gen3Data data(s.chain);
  std::size_t i = 0;
  for (auto _ : state) {
    duet::compute_tool_jacobian(s.chain, data, s.q[i++ & 1023]);
    benchmark::DoNotOptimize(duet::manipulability(data));
  }
}
BENCHMARK(BM_manipulability_duet);

void side_by_side_table() {
  const auto& s = setup();
  duet::Gen3Data data(s.chain);
  KDL::ChainFkSolverPos_recursive fk(s.kdl);
  KDL::ChainJntToJacSolver jac(s.kdl);
  KDL::Frame tip;
  KDL::Jacobian J(7);
  constexpr int batch = 32;
  constexpr int batches = 20000;
  std::fprintf(stderr, "\nside by side, Gen3 base_link -> tool_frame, %d batches of %d calls\n", batches, batch);

  const auto fk_stats = duet::bench::side_by_side(
      {[&](int i) { duet::forward_kinematics(s.chain, data, s.q[i]); benchmark::DoNotOptimize(data.base_T_tool); },
       [&](int i) { fk.JntToCart(s.q_kdl[i], tip); benchmark::DoNotOptimize(tip); }},
      1024, batch, batches);
  duet::bench::print_row("fk duet", fk_stats[0]);
  duet::bench::print_row("fk kdl", fk_stats[1]);

  const auto jac_stats = duet::bench::side_by_side(
      {[&](int i) { duet::compute_tool_jacobian(s.chain, data, s.q[i]); benchmark::DoNotOptimize(data.base_J_tool); },
       [&](int i) { jac.JntToJac(s.q_kdl[i], J); benchmark::DoNotOptimize(J.data); }},
      1024, batch, batches);
  duet::bench::print_row("jacobian duet", jac_stats[0]);
  duet::bench::print_row("jacobian kdl", jac_stats[1]);

  duet::bench::print_ratio("fk", fk_stats[0], fk_stats[1]);
  duet::bench::print_ratio("jacobian", jac_stats[0], jac_stats[1]);
}

}  // namespace

int main(int argc, char** argv) {
  if (!duet::bench::run_registered_benchmarks(argc, argv)) return 1;
  side_by_side_table();
  return 0;
}
