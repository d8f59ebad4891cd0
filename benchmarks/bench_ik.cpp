// Position IK and the resolved-rate step: every duet damping policy and
// KDL's ChainIkSolverPos_LMA and ChainIkSolverPos_NR_JL side by side on the
// same targets and seeds. One line per solver:
//   duet/chan: success 99.99 %, mean 8.1 us, median 5.0 us, p99 60.2 us, max 400.0 us
// Success: position error ≤ 1e-5 m and rotation error ≤ 1e-5 rad (checked
// with duet's FK, independently of the solver's own verdict) and every
// limited joint within its limits.
//
//   bench_ik [--targets=10000] [--benchmark_filter=…]   (seed: DUET_BENCH_SEED)

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>
#include <kdl/chainiksolverpos_lma.hpp>
#include <kdl/chainiksolverpos_nr_jl.hpp>
#include <kdl/chainiksolvervel_pinv.hpp>

#include <duet/duet.hpp>

#include "side_by_side.hpp"
#include "support/kdl_oracle.hpp"
#include "support/random_chain.hpp"

namespace {

using Clock = std::chrono::steady_clock;

struct Problem {
  Eigen::Isometry3d target;
  Eigen::VectorXd seed;
};

/// A solver under test: fills q from (target, seed); its verdict is ignored.
using Solve = std::function<void(const Problem&, Eigen::VectorXd& q)>;

struct Row {
  std::string name;
  double success_percent = 0;
  duet::bench::Stats us;
};

template <int N>
bool succeeded(const duet::Chain<N>& chain, duet::KinematicsData<N>& data, const Problem& p,
               const Eigen::VectorXd& q) {
  if (!q.allFinite()) return false;
  for (int i = 0; i < chain.dofs(); ++i)
    if (q[i] < chain.q_min()[i] || q[i] > chain.q_max()[i]) return false;
  typename duet::Chain<N>::JointVector q_n = q;
  duet::forward_kinematics(chain, data, q_n);
  const duet::Vector6d e = duet::pose_error(data.base_T_tool, p.target);
  return e.head<3>().norm() <= 1e-5 && e.tail<3>().norm() <= 1e-5;
}

/// Times every solve of `problems` into `us` and counts the successes.
template <int N>
int measure(const duet::Chain<N>& chain, const std::vector<Problem>& problems, const Solve& solve,
            std::vector<double>& us) {
  duet::KinematicsData<N> data(chain);
  int ok = 0;
  Eigen::VectorXd q(chain.dofs());
  for (const Problem& p : problems) {
    const auto start = Clock::now();
    solve(p, q);
    const auto stop = Clock::now();
    us.push_back(std::chrono::duration<double, std::micro>(stop - start).count());
    ok += succeeded(chain, data, p, q);
  }
  return ok;
}

template <int N, class Damping>
Solve duet_solver(const duet::Chain<N>& chain) {
  auto ik = std::make_shared<duet::LevenbergMarquardt<N, Damping>>(chain);
  return [ik](const Problem& p, Eigen::VectorXd& q) {
    typename duet::Chain<N>::JointVector seed = p.seed;
    auto result = ik->solve(p.target, seed);
    q = result ? Eigen::VectorXd(result->q) : p.seed;
  };
}

struct KdlSolvers {
  KDL::Chain chain;
  KDL::JntArray q_min, q_max;
  std::unique_ptr<KDL::ChainFkSolverPos_recursive> fk;
  std::unique_ptr<KDL::ChainIkSolverVel_pinv> vel;
  std::unique_ptr<KDL::ChainIkSolverPos_NR_JL> nr_jl;
  std::unique_ptr<KDL::ChainIkSolverPos_LMA> lma;

  template <int N>
  KdlSolvers(KDL::Chain kdl, const duet::Chain<N>& duet_chain) : chain(std::move(kdl)) {
    const unsigned n = chain.getNrOfJoints();
    q_min.resize(n);
    q_max.resize(n);
    for (unsigned i = 0; i < n; ++i) {
      // NR_JL needs finite limits: continuous joints get ±2π.
      q_min(i) = std::max(duet_chain.q_min()[i], -2 * M_PI);
      q_max(i) = std::min(duet_chain.q_max()[i], 2 * M_PI);
    }
    fk = std::make_unique<KDL::ChainFkSolverPos_recursive>(chain);
    vel = std::make_unique<KDL::ChainIkSolverVel_pinv>(chain);
    nr_jl = std::make_unique<KDL::ChainIkSolverPos_NR_JL>(chain, q_min, q_max, *fk, *vel, 100, 1e-6);
    lma = std::make_unique<KDL::ChainIkSolverPos_LMA>(chain, 1e-6, 500, 1e-15);
  }
};

KDL::Frame to_kdl_frame(const Eigen::Isometry3d& T) {
  KDL::Frame f;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) f.M(r, c) = T.linear()(r, c);
    f.p[r] = T.translation()[r];
  }
  return f;
}

Solve kdl_solver(KDL::ChainIkSolverPos& solver) {
  return [&solver](const Problem& p, Eigen::VectorXd& q) {
    KDL::JntArray seed = duet::test::to_kdl(p.seed);
    KDL::JntArray out(seed.rows());
    solver.CartToJnt(seed, to_kdl_frame(p.target), out);
    q = out.data;
  };
}

void print(const Row& row) {
  std::fprintf(stderr, "%s: success %.2f %%, mean %.1f us, median %.1f us, p99 %.1f us, max %.1f us\n", row.name.c_str(),
              row.success_percent, row.us.mean_ns, row.us.median_ns, row.us.p99_ns, row.us.max_ns);
}

template <int N>
std::vector<Row> table(const std::string& title, const std::vector<const duet::Chain<N>*>& chains,
                       const std::vector<std::vector<Problem>>& problems,
                       const std::vector<KDL::Chain>& kdl_chains) {
  // Solve chain by chain; every solver's times and successes pooled over chains.
  const std::vector<std::string> order = {"duet/sugihara", "duet/chan", "duet/wampler",
                                          "duet/adaptive", "kdl/lma",   "kdl/nr_jl"};
  std::map<std::string, std::vector<double>> us;
  std::map<std::string, int> ok;
  std::size_t total = 0;
  for (std::size_t c = 0; c < chains.size(); ++c) {
    const auto& chain = *chains[c];
    const auto& set = problems[c];
    total += set.size();
    KdlSolvers kdl(kdl_chains[c], chain);
    ok["duet/sugihara"] += measure(chain, set, duet_solver<N, duet::damping::Sugihara>(chain), us["duet/sugihara"]);
    ok["duet/chan"] += measure(chain, set, duet_solver<N, duet::damping::Chan>(chain), us["duet/chan"]);
    ok["duet/wampler"] += measure(chain, set, duet_solver<N, duet::damping::Wampler>(chain), us["duet/wampler"]);
    ok["duet/adaptive"] += measure(chain, set, duet_solver<N, duet::damping::Adaptive>(chain), us["duet/adaptive"]);
    ok["kdl/lma"] += measure(chain, set, kdl_solver(*kdl.lma), us["kdl/lma"]);
    ok["kdl/nr_jl"] += measure(chain, set, kdl_solver(*kdl.nr_jl), us["kdl/nr_jl"]);
  }
  std::fprintf(stderr, "\n%s (%zu targets)\n", title.c_str(), total);
  std::vector<Row> rows;
  for (const std::string& name : order) {
    rows.push_back(Row{name, 100.0 * ok[name] / static_cast<double>(total), duet::bench::summarise(us[name])});
    print(rows.back());
  }
  const Row& best = *std::min_element(rows.begin(), rows.begin() + 4, [](const Row& a, const Row& b) {
    return a.us.mean_ns < b.us.mean_ns;
  });
  for (const Row& peer : {rows[4], rows[5]})
    std::fprintf(stderr, "ratio %s/%s: mean %.1fx, p99 %.1fx, success %+.2f points\n", peer.name.c_str(), best.name.c_str(),
                peer.us.mean_ns / best.us.mean_ns, peer.us.p99_ns / best.us.p99_ns,
                best.success_percent - peer.success_percent);
  return rows;
}

unsigned long long bench_seed() {
  const char* env = std::getenv("DUET_BENCH_SEED");
  return env ? std::strtoull(env, nullptr, 10) : 20261212ULL;
}

std::string gen3_file() { return std::string(DUET_ROBOTS_DIR) + "/gen3.urdf"; }

duet::Gen3Chain load_gen3() {
  auto chain = duet::load_chain<7>(gen3_file(), "base_link", "tool_frame");
  if (!chain) {
    std::fprintf(stderr, "%s\n", chain.error().what().c_str());
    std::exit(1);
  }
  return *chain;
}

/// Targets from FK of uniform samples; `hard` moves one joint to within 3°
/// of a singularity (elbow or wrist straight) or of a position limit.
template <int N>
std::vector<Problem> make_problems(const duet::Chain<N>& chain, int count, std::mt19937_64& rng, bool hard) {
  duet::KinematicsData<N> data(chain);
  std::uniform_real_distribution<double> near(-0.05, 0.05);
  std::vector<Problem> problems;
  for (int k = 0; k < count; ++k) {
    Eigen::VectorXd q = duet::test::random_configuration(chain, rng);
    if (hard) {
      switch (k % 4) {
        case 0: q[3] = near(rng); break;   // elbow straight
        case 1: q[5] = near(rng); break;   // wrist aligned
        case 2: { const int j = 1 + 2 * (k / 4 % 3); q[j] = chain.q_max()[j] - std::abs(near(rng)); break; }
        default: { const int j = 1 + 2 * (k / 4 % 3); q[j] = chain.q_min()[j] + std::abs(near(rng)); break; }
      }
    }
    typename duet::Chain<N>::JointVector q_n = q;
    duet::forward_kinematics(chain, data, q_n);
    problems.push_back(Problem{data.base_T_tool, duet::test::random_configuration(chain, rng)});
  }
  return problems;
}

void BM_ik_solve_adaptive(benchmark::State& state) {
  static const duet::Gen3Chain chain = load_gen3();
  std::mt19937_64 rng(bench_seed());
  const auto problems = make_problems(chain, 256, rng, false);
  duet::LevenbergMarquardt<7, duet::damping::Adaptive> ik(chain);
  std::size_t i = 0;
  for (auto _ : state) {
    const Problem& p = problems[i++ % problems.size()];
    duet::Gen3Chain::JointVector seed = p.seed;
    benchmark::DoNotOptimize(ik.solve(p.target, seed));
  }
}
BENCHMARK(BM_ik_solve_adaptive);

/// Resolved-rate steps towards targets a few centimetres away.
struct RateProblems {
  std::vector<duet::Gen3Chain::JointVector> q;
  std::vector<Eigen::Isometry3d> target;
};
RateProblems rate_problems(const duet::Gen3Chain& chain) {
  std::mt19937_64 rng(bench_seed());
  duet::Gen3Data data(chain);
  RateProblems out;
  std::uniform_real_distribution<double> u(-0.05, 0.05);
  for (int k = 0; k < 1024; ++k) {
    duet::Gen3Chain::JointVector q;
    duet::detail::random_configuration(chain, rng, q);
    duet::forward_kinematics(chain, data, q);
    Eigen::Isometry3d target = data.base_T_tool;
    target.translation() += Eigen::Vector3d(u(rng), u(rng), u(rng));
    out.q.push_back(q);
    out.target.push_back(target);
  }
  return out;
}

void BM_rrmc_step(benchmark::State& state) {
  static const duet::Gen3Chain chain = load_gen3();
  static const RateProblems problems = rate_problems(chain);
  duet::ResolvedRate<7> rrmc(chain);
  std::size_t i = 0;
  for (auto _ : state) {
    const std::size_t k = i++ & 1023;
    benchmark::DoNotOptimize(rrmc.step(problems.q[k], problems.target[k]));
  }
}
BENCHMARK(BM_rrmc_step);

int targets_from(int& argc, char** argv) {
  int targets = 10000;
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--targets=", 10) == 0) {
      targets = std::atoi(argv[i] + 10);
      for (int j = i; j + 1 < argc; ++j) argv[j] = argv[j + 1];
      --argc;
      break;
    }
  }
  return targets;
}

}  // namespace

int main(int argc, char** argv) {
  const int targets = targets_from(argc, argv);
  if (!duet::bench::run_registered_benchmarks(argc, argv)) return 1;
  std::fprintf(stderr, "\nseed %llu; times in microseconds per solve\n", bench_seed());

  const duet::Gen3Chain gen3 = load_gen3();
  const KDL::Chain gen3_kdl = duet::test::kdl_chain_from_file(gen3_file(), "base_link", "tool_frame");
  std::mt19937_64 rng(bench_seed());
  table<7>("Gen3, uniform reachable targets", {&gen3}, {make_problems(gen3, targets, rng, false)}, {gen3_kdl});
  table<7>("Gen3, hard set (within 3 deg of a singularity or a joint limit)", {&gen3},
           {make_problems(gen3, targets, rng, true)}, {gen3_kdl});

  std::vector<duet::DynamicChain> random_chains;
  std::vector<KDL::Chain> random_kdl;
  std::vector<std::vector<Problem>> random_problems;
  const int chain_count = 100;
  for (int c = 0; c < chain_count; ++c) {
    const auto random = duet::test::random_chain(rng);
    random_chains.push_back(*duet::UrdfDescription::from_string(random.urdf)->chain(random.base, random.tip));
    random_kdl.push_back(duet::test::kdl_chain_from_string(random.urdf, random.base, random.tip));
  }
  std::vector<const duet::DynamicChain*> pointers;
  for (const auto& chain : random_chains) {
    pointers.push_back(&chain);
    random_problems.push_back(make_problems(chain, std::max(1, targets / chain_count), rng, false));
  }
  table<Eigen::Dynamic>("Seeded random chains, 6-9 joints, asymmetric limits",
                        pointers, random_problems, random_kdl);

  // The resolved-rate step, per call.
  const RateProblems rate = rate_problems(gen3);
  duet::ResolvedRate<7> rrmc(gen3);
  const auto stats = duet::bench::side_by_side(
      {[&](int k) { benchmark::DoNotOptimize(rrmc.step(rate.q[k], rate.target[k])); }}, 1024, 1, 100000);
  std::fprintf(stderr, "\nrrmc step (Gen3, one arm): mean %.2f us, median %.2f us, p99 %.2f us, max %.2f us\n",
              stats[0].mean_ns / 1000, stats[0].median_ns / 1000, stats[0].p99_ns / 1000, stats[0].max_ns / 1000);
  return 0;
}
