// Timestamp buffer lookups (1 000 joint-state samples, interpolated), the
// SPSC hand-over, and the per-tick cost of the safety parts for two arms
// (two dead-man FSMs, command validation, a 14-joint stop profile, the rate
// limiters of both Gen3 arms: 14 joints).
//
//   bench_time [--benchmark_filter=…]   (seed: DUET_BENCH_SEED, default 20261212)

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <string>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include <duet/safety/command_validation.hpp>
#include <duet/model/urdf.hpp>
#include <duet/safety/dead_man_fsm.hpp>
#include <duet/safety/rate_limiter.hpp>
#include <duet/safety/stop_profile.hpp>
#include <duet/time/spsc_queue.hpp>
#include <duet/time/timestamp_buffer.hpp>

#include "side_by_side.hpp"

namespace {

using Clock = std::chrono::steady_clock;
using JointState = Eigen::Matrix<double, 7, 1>;
using Buffer = duet::TimestampBuffer<JointState, 1024>;

struct Setup {
  Buffer buffer;
  std::vector<Clock::time_point> queries;
};

const Setup& setup() {
  static const Setup s = [] {
    Setup out;
    const char* env = std::getenv("DUET_BENCH_SEED");
    std::mt19937_64 rng(env ? std::strtoull(env, nullptr, 10) : 20261212ULL);
    const Clock::time_point start{};
    // 1 000 joint states at 1 kHz with jitter.
    for (int k = 0; k < 1000; ++k) {
      const auto stamp = start + std::chrono::microseconds(1000 * k + std::uniform_int_distribution<int>(-100, 100)(rng));
      out.buffer.insert(stamp, JointState::Random(), stamp);
    }
    std::uniform_int_distribution<long> t(1000, 998000);
    for (int q = 0; q < 4096; ++q) out.queries.push_back(start + std::chrono::microseconds(t(rng)) + std::chrono::nanoseconds(317));
    return out;
  }();
  return s;
}

void BM_buffer_lookup_interpolated(benchmark::State& state) {
  const auto& s = setup();
  std::size_t i = 0;
  for (auto _ : state) benchmark::DoNotOptimize(s.buffer.lookup(s.queries[i++ & 4095]));
}
BENCHMARK(BM_buffer_lookup_interpolated);

void BM_buffer_insert_in_order(benchmark::State& state) {
  Buffer buffer;
  const JointState q = JointState::Ones();
  Clock::time_point t{};
  for (auto _ : state) {
    t += std::chrono::microseconds(1000);
    benchmark::DoNotOptimize(buffer.insert(t, q, t));
  }
}
BENCHMARK(BM_buffer_insert_in_order);

void BM_spsc_push_pop(benchmark::State& state) {
  duet::SpscQueue<JointState, 64> queue;
  JointState in = JointState::Ones(), out;
  for (auto _ : state) {
    queue.try_push(in);
    queue.try_pop(out);
    benchmark::DoNotOptimize(out);
  }
}
BENCHMARK(BM_spsc_push_pop);

void BM_two_arm_fsm_and_validation_tick(benchmark::State& state) {
  duet::DeadManFsm<> left, right;
  duet::PoseCommandValidator<> left_pose, right_pose;
  for (auto* fsm : {&left, &right}) {
    fsm->robot_state_received(Clock::time_point{});
    fsm->enable_device(duet::EnablePosition::released);
    fsm->enable_device(duet::EnablePosition::middle);
  }
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
  Clock::time_point now{};
  for (auto _ : state) {
    now += std::chrono::milliseconds(1);
    target.translation().x() += 1e-5;
    for (auto* fsm : {&left, &right}) {
      fsm->robot_state_received(now);
      benchmark::DoNotOptimize(fsm->heartbeat({.received_at = now, .stamp = now}));
    }
    benchmark::DoNotOptimize(left_pose.check(now, target, now));
    benchmark::DoNotOptimize(right_pose.check(now, target, now));
    benchmark::DoNotOptimize(left.update(now, true));
    benchmark::DoNotOptimize(right.update(now, true));
  }
}
BENCHMARK(BM_two_arm_fsm_and_validation_tick);

/// The stop is the limiter driven to zero: starting it copies the limiter's
/// state, and each tick is one limiter tick with a zero command.
duet::RateLimiter<14> make_stop_limiter() {
  using V14 = Eigen::Matrix<double, 14, 1>;
  duet::RateLimits<14> limits;
  limits.position_min.setConstant(-10.0);
  limits.position_max.setConstant(10.0);
  limits.velocity_max.setConstant(1.3963);
  limits.acceleration_max.setConstant(8.6);
  limits.jerk_max.setConstant(200.0);
  auto limiter = *duet::RateLimiter<14>::create(limits, 1e-3);
  (void)limiter.reset(V14::Zero(), V14::Random(), V14::Zero());
  return limiter;
}

void BM_stop_profile_plan_14_joints(benchmark::State& state) {
  const auto limiter = make_stop_limiter();
  duet::StopProfile<14> stop;
  for (auto _ : state) {
    stop.start(limiter);
    benchmark::DoNotOptimize(stop.finished());
  }
}
BENCHMARK(BM_stop_profile_plan_14_joints);

void BM_stop_profile_tick_14_joints(benchmark::State& state) {
  using V14 = Eigen::Matrix<double, 14, 1>;
  const auto limiter = make_stop_limiter();
  duet::StopProfile<14> stop;
  stop.start(limiter);
  V14 qd;
  for (auto _ : state) {
    if (stop.finished()) stop.start(limiter);
    benchmark::DoNotOptimize(stop.tick(qd));
    benchmark::DoNotOptimize(qd);
  }
}
BENCHMARK(BM_stop_profile_tick_14_joints);

/// Both arms' limiters at the Gen3's limits, 1 kHz, and a seeded command
/// stream: smooth (every command passes) or a naive operator who jumps
/// between speeds beyond the limits and drives joints into their limits.
struct LimiterSetup {
  using Limiter = duet::RateLimiter<7>;
  std::vector<Limiter> arms;
  std::vector<JointState> smooth, jumpy;
};

LimiterSetup make_limiters() {
  LimiterSetup out;
  const auto chain = duet::load_chain<7>(std::string(DUET_ROBOTS_DIR) + "/gen3.urdf", "base_link", "tool_frame");
  if (!chain) {
    std::fprintf(stderr, "bench_time: %s\n", chain.error().what().c_str());
    std::exit(1);
  }
  const auto limits = duet::make_rate_limits(*chain, duet::RateLimiterConfig{});
  if (!limits) {
    std::fprintf(stderr, "bench_time: cannot load the Gen3's limits\n");
    std::exit(1);
  }
  for (int arm = 0; arm < 2; ++arm) out.arms.push_back(*LimiterSetup::Limiter::create(*limits, 1e-3));
  std::mt19937_64 rng(20261212ULL);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  JointState jump = JointState::Zero();
  for (int k = 0; k < 4096; ++k) {
    const double phase = 2.0 * std::numbers::pi * k / 4096.0;  // a 4 s period, zero mean
    out.smooth.push_back(0.3 * (std::cos(phase) - std::cos(2.0 * phase)) * JointState::Ones());
    if (k % 200 == 0)
      for (int i = 0; i < 7; ++i) jump[i] = 3.0 * u(rng);
    out.jumpy.push_back(jump);
  }
  return out;
}

void BM_rate_limiter_tick_14_joints(benchmark::State& state, bool jumpy) {
  LimiterSetup s = make_limiters();
  for (auto& arm : s.arms) (void)arm.reset(JointState::Zero());
  const auto& commands = jumpy ? s.jumpy : s.smooth;
  JointState out;
  std::size_t k = 0;
  for (auto _ : state) {
    const JointState& command = commands[k++ & 4095];
    for (auto& arm : s.arms) {
      benchmark::DoNotOptimize(arm.limit(command, out));
      benchmark::DoNotOptimize(out);
    }
  }
}
BENCHMARK_CAPTURE(BM_rate_limiter_tick_14_joints, within_limits, false);
BENCHMARK_CAPTURE(BM_rate_limiter_tick_14_joints, naive_operator, true);

}  // namespace

int main(int argc, char** argv) {
  if (!duet::bench::run_registered_benchmarks(argc, argv)) return 1;
  const auto& s = setup();
  int found = 0;
  const auto stats = duet::bench::side_by_side(
      {[&](int i) {
        const auto r = s.buffer.lookup(s.queries[static_cast<std::size_t>(i)]);
        found += r.status == duet::LookupStatus::interpolated;
        benchmark::DoNotOptimize(r);
      }},
      4096, 32, 20000);
  duet::bench::print_row("buffer lookup (1000 entries, interpolated)", stats[0]);
  std::fprintf(stderr, "interpolated lookups: %d of %d\n", found, 32 * 20000);

  // The limiters per 1 kHz tick, both arms; the state runs on across calls
  // as it does in a control loop, so limited and free ticks mix as they come.
  LimiterSetup limiters = make_limiters();
  for (auto& arm : limiters.arms) (void)arm.reset(JointState::Zero());
  JointState out;
  int limited = 0;
  const auto tick = [&](const std::vector<JointState>& commands) {
    return [&](int i) {
      for (auto& arm : limiters.arms) {
        limited += arm.limit(commands[static_cast<std::size_t>(i)], out).limited_by != duet::RateLimit::none;
        benchmark::DoNotOptimize(out);
      }
    };
  };
  const auto limiter_stats = duet::bench::side_by_side({tick(limiters.smooth)}, 4096, 32, 20000);
  duet::bench::print_row("rate limiters, 14 joints, within limits", limiter_stats[0]);
  std::fprintf(stderr, "limited arm-ticks: %d of %d\n", limited, 2 * 32 * 20000);
  limited = 0;
  for (auto& arm : limiters.arms) (void)arm.reset(JointState::Zero());
  const auto jumpy_stats = duet::bench::side_by_side({tick(limiters.jumpy)}, 4096, 32, 20000);
  duet::bench::print_row("rate limiters, 14 joints, naive operator", jumpy_stats[0]);
  std::fprintf(stderr, "limited arm-ticks: %d of %d\n", limited, 2 * 32 * 20000);
  return 0;
}
