// A seeded closed-loop fuzzer for the dual-arm controller: short episodes of
// random operators (wandering, spinning, stretching out of reach, steering
// straight at the other arm, the torso and the table) with injected faults
// (dropouts, NaN poses and grips, pose jumps and spikes, releases, panics,
// link loss, lost tracking, robot-state dropouts, late and reordered
// samples, stray clear_fault/reset calls), against the kinematic plant with
// a one-tick delay. Every tick the oracle checks the command by finite
// differences against the URDF's limits, the plant's positions against the
// position limits, and every pair of the collision model (closed forms,
// culled by a sound bounding-sphere bound) against ds_min, and with the tool
// speed cap on, each tool's own motion tick to tick against the cap. ZERO
// violations.
//
// DUET_FUZZ_EPISODES sets the episode count (default 10 000; the sanitizer
// stage uses 150); DUET_TEST_SEED the seed; DUET_FUZZ_EPISODE=i replays one
// episode alone, verbosely (DUET_FUZZ_EVERY=k prints every k-th tick of it,
// default 20); DUET_FUZZ_THREADS the worker threads (default
// up to 2: the episodes are independent, the result is the same);
// DUET_FUZZ_TOOL_CAP the percentage of episodes with the tool speed cap on
// (default 30).

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <mutex>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include "support/controller_harness.hpp"
#include "support/seed.hpp"

namespace {
using namespace duet::test;
using duet::ArmState;
using duet::OperatorSample;
using duet::TickStatus;

std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

long env_long(const char* name, long fallback) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return fallback;
  char* end = nullptr;
  const long out = std::strtol(v, &end, 10);
  return end != v ? out : fallback;
}

// ---------------------------------------------------------------- start configurations

/// Start configurations in three pools: anywhere free, near the other arm
/// or the torso (a self pair within 2–8 cm), near the table (2–10 cm);
/// every pair ≥ 2 cm, positions 0.05 rad inside the limits. Found once by
/// seeded rejection sampling (independent of the run's seed).
struct StartPools {
  std::vector<std::array<Vector7, 2>> free, near_self, near_table;
};

const StartPools& start_pools() {
  static const StartPools pools = [] {
    StartPools p;
    DistanceOracle distances(rig().model);
    KdlPlacement placement(rig());
    const ArmLimits L[2] = {read_limits("left_", 1.5, 200), read_limits("right_", 1.5, 200)};
    std::mt19937_64 rng(12345);
    std::normal_distribution<double> noise(0.0, 1.0);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    Vector7 base[2];
    arms_forward(base[0], base[1]);
    // A low pose (tools towards the table): shoulder and elbow lowered.
    Vector7 low[2] = {base[0], base[1]};
    low[0][1] = low[1][1] = 1.3;
    low[0][3] = low[1][3] = 1.2;
    std::vector<Eigen::Isometry3d> T;
    const auto& pairs = rig().model.pairs();
    for (int trial = 0; trial < 60000; ++trial) {
      if (p.free.size() >= 60 && p.near_self.size() >= 60 && p.near_table.size() >= 60) break;
      std::array<Vector7, 2> q;
      const bool from_low = u(rng) < 0.5;
      const double sigma = 0.2 + 0.6 * u(rng);
      for (int arm = 0; arm < 2; ++arm)
        for (int j = 0; j < 7; ++j) {
          double x = (from_low ? low : base)[arm][j] + sigma * noise(rng);
          if (std::isfinite(L[arm].q_min[j])) x = std::clamp(x, L[arm].q_min[j] + 0.05, L[arm].q_max[j] - 0.05);
          q[static_cast<std::size_t>(arm)][j] = x;
        }
      placement.place(q[0], q[1], T);
      double self = std::numeric_limits<double>::infinity(), env = self;
      for (std::size_t k = 0; k < pairs.size(); ++k) {
        if (distances.lower_bound(k, T) > 0.2) continue;
        const double d = distances.pair_distance(k, T, DistanceMethod::closed_form);
        double& smallest = rig().model.is_environment_pair(pairs[k]) ? env : self;
        smallest = std::min(smallest, d);
      }
      if (std::min(self, env) < 0.02) continue;
      if (env < 0.10) {
        if (p.near_table.size() < 60) p.near_table.push_back(q);
      } else if (self < 0.08) {
        if (p.near_self.size() < 60) p.near_self.push_back(q);
      } else if (p.free.size() < 60) {
        p.free.push_back(q);
      }
    }
    return p;
  }();
  return pools;
}

// ---------------------------------------------------------------- the random operator

enum class Mode { still, wander, at_other_arm, at_table, at_torso, stretch, spin, cross, count };
const char* mode_name(Mode m) {
  static const char* names[] = {"still", "wander", "at-other-arm", "at-table", "at-torso", "stretch", "spin", "cross"};
  return names[static_cast<int>(m)];
}

enum class FaultKind {
  dropout, nan_pose, nan_grip, jump, spike, release, panic, link_lost, untracked, state_dropout, late, clear, count
};
const char* fault_name(FaultKind f) {
  static const char* names[] = {"dropout", "nan-pose", "nan-grip", "jump", "spike", "release", "panic",
                                "link-lost", "untracked", "state-dropout", "late", "clear/reset"};
  return names[static_cast<int>(f)];
}

struct FaultEvent {
  FaultKind kind;
  double t0, t1;  // active over [t0, t1) [s]
  int hand;       // 0, 1 (or 2: both)
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  bool regrip = false;  // the operator releases and grips again afterwards
};

struct HandPlan {
  Mode mode = Mode::still, second = Mode::still;
  double switch_at = 1e9;
  double speed = 0.3;  // [m/s]
  Eigen::Vector3d dir = Eigen::Vector3d::UnitX();
  Eigen::Vector3d amplitude = Eigen::Vector3d::Zero(), frequency = Eigen::Vector3d::Ones(), phase = Eigen::Vector3d::Zero();
  Eigen::Vector3d omega = Eigen::Vector3d::Zero();  // [rad/s]
};

class FuzzOperator {
 public:
  FuzzOperator(std::mt19937_64& rng, double duration, std::vector<FaultEvent>& faults) : rng_(&rng), faults_(&faults) {
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (int h = 0; h < 2; ++h) {
      HandPlan& p = plan_[h];
      p.mode = static_cast<Mode>(std::uniform_int_distribution<int>(0, static_cast<int>(Mode::count) - 1)(rng));
      p.second = u(rng) < 0.4 ? static_cast<Mode>(std::uniform_int_distribution<int>(0, static_cast<int>(Mode::count) - 1)(rng))
                              : p.mode;
      p.switch_at = duration * (0.3 + 0.5 * u(rng));
      p.speed = 0.05 + 1.2 * u(rng) * u(rng) + (u(rng) < 0.15 ? 0.8 : 0.0);
      p.dir = random_unit();
      for (int k = 0; k < 3; ++k) {
        p.amplitude[k] = 0.3 * u(rng) * u(rng);
        p.frequency[k] = 0.3 + 3.0 * u(rng);
        p.phase[k] = 6.283 * u(rng);
      }
      p.omega = random_unit() * (0.5 + 7.0 * u(rng));
      pose_[h] = Eigen::Isometry3d::Identity();
      pose_[h].translation() = kHand0[h];
    }
    engage_at_ = u(rng) < 0.9 ? 0.02 + 0.03 * u(rng) : 0.1 + 0.2 * u(rng);  // a late first grip, sometimes
  }

  Mode mode(int h, double t) const { return t < plan_[h].switch_at ? plan_[h].mode : plan_[h].second; }

  /// The sample sent at t (none during a dropout), from the plant's tools.
  std::optional<OperatorSample> sample(double t, double dt, const Eigen::Vector3d tool[2]) {
    for (const FaultEvent& f : *faults_)
      if (f.kind == FaultKind::dropout && t >= f.t0 && t < f.t1) return std::nullopt;
    OperatorSample s;
    for (int h = 0; h < 2; ++h) {
      move(h, t, dt, tool);
      duet::HandInput& hand = h == 0 ? s.left : s.right;
      hand.vr_world_T_hand = pose_[h];
      hand.grip = grip(h, t);
      hand.trigger = 0.5 + 0.5 * std::sin(3.0 * t + h);
      hand.tracked = true;
      for (const FaultEvent& f : *faults_) {
        if (!(f.hand == h || f.hand == 2)) continue;
        const bool now = t >= f.t0 && t < f.t1;
        switch (f.kind) {
          case FaultKind::nan_pose:
            if (now) hand.vr_world_T_hand.linear()(0, 0) = std::numeric_limits<double>::quiet_NaN();
            break;
          case FaultKind::nan_grip:
            if (now) hand.grip = std::numeric_limits<double>::quiet_NaN();
            break;
          case FaultKind::jump:
            if (t >= f.t0) hand.vr_world_T_hand.translation() += f.offset;
            break;
          case FaultKind::spike:
            if (now) hand.vr_world_T_hand.translation() += f.offset;
            break;
          case FaultKind::untracked:
            if (now) hand.tracked = false;
            break;
          default: break;
        }
      }
    }
    return s;
  }

 private:
  Eigen::Vector3d random_unit() {
    std::normal_distribution<double> n(0.0, 1.0);
    Eigen::Vector3d v(n(*rng_), n(*rng_), n(*rng_));
    return v.norm() > 1e-9 ? Eigen::Vector3d(v.normalized()) : Eigen::Vector3d(Eigen::Vector3d::UnitX());
  }

  double grip(int h, double t) const {
    if (t < engage_at_) return 0.0;
    double g = 0.7;
    for (const FaultEvent& f : *faults_) {
      if (!(f.hand == h || f.hand == 2)) continue;
      if (f.kind == FaultKind::release && t >= f.t0 && t < f.t1) g = 0.0;
      if (f.kind == FaultKind::panic && t >= f.t0 && t < f.t1) g = 1.0;
      // After a fault, the operator may release for 40 ms and grip again.
      if (f.regrip && t >= f.t1 + 0.03 && t < f.t1 + 0.07) g = 0.0;
    }
    return g;
  }

  void move(int h, double t, double dt, const Eigen::Vector3d tool[2]) {
    const HandPlan& p = plan_[h];
    // Steering modes aim the hand's velocity at a point in the tool's
    // space: relative mapping, so hand velocity = tool target velocity.
    const auto steer = [&](const Eigen::Vector3d& goal) {
      const Eigen::Vector3d d = goal - tool[h];
      if (d.norm() > 1e-6) pose_[h].translation() += p.speed * dt * d.normalized();
    };
    switch (mode(h, t)) {
      case Mode::still: break;
      case Mode::wander:
        for (int k = 0; k < 3; ++k)
          pose_[h].translation()[k] +=
              dt * p.amplitude[k] * 6.283 * p.frequency[k] * std::cos(6.283 * p.frequency[k] * t + p.phase[k]);
        break;
      case Mode::at_other_arm: steer(tool[1 - h] + 0.1 * p.dir); break;
      case Mode::at_table: steer(Eigen::Vector3d(tool[h].x() + 0.1 * p.dir.x(), tool[h].y() + 0.1 * p.dir.y(), 0.5)); break;
      case Mode::at_torso: steer(Eigen::Vector3d(-0.15, 0.05 * p.dir.y(), 0.9 + 0.3 * p.dir.z())); break;
      case Mode::stretch: pose_[h].translation() += p.speed * dt * p.dir; break;
      case Mode::spin:
        pose_[h].linear() = (Eigen::AngleAxisd(p.omega.norm() * dt, p.omega.normalized()) * pose_[h].linear()).eval();
        pose_[h].translation() += 0.2 * p.speed * dt * p.dir;
        break;
      case Mode::cross: steer(Eigen::Vector3d(tool[h].x() + 0.05, h == 0 ? -0.5 : 0.5, tool[h].z() - 0.1)); break;
      case Mode::count: break;
    }
    // Keep the rotation a rotation through the integration.
    pose_[h].linear() = Eigen::Quaterniond(pose_[h].linear()).normalized().toRotationMatrix();
  }

  std::mt19937_64* rng_;
  std::vector<FaultEvent>* faults_;
  HandPlan plan_[2];
  Eigen::Isometry3d pose_[2];
  double engage_at_ = 0.03;
};

// ---------------------------------------------------------------- one episode

/// The share of episodes with the tool speed cap on (DUET_FUZZ_TOOL_CAP, in
/// percent; default 30), to isolate its failures when replaying.
double tool_cap_probability() {
  static const double p = static_cast<double>(env_long("DUET_FUZZ_TOOL_CAP", 30)) / 100.0;
  return p;
}

std::string format(const Vector7& v) {
  std::string out;
  char buffer[32];
  for (int j = 0; j < 7; ++j) {
    std::snprintf(buffer, sizeof buffer, "%s%.4f", j ? " " : "", v[j]);
    out += buffer;
  }
  return out;
}

struct Totals {
  long episodes = 0, ticks = 0, violations = 0, violating_episodes = 0;
  long violating_with_tool_cap = 0, tool_cap_episodes = 0;
  long monitor_stops = 0, safe_stop_ticks = 0, guard_ticks = 0, active_ticks = 0, invalid_time = 0;
  long close_calls = 0;  // episodes in which a pair came within 3 cm
  long tool_cap_exceeded = 0;      // tool-cap episodes in which a tool went faster than the cap
  double fastest_tool_capped = 0;  // the fastest tool [m/s] (finite differences) in those episodes
  std::vector<long> tool_cap_exceeding;  // the first few of those episodes, to replay
  double controller_s = 0;  // the controller's own compute time (its compute_time)
  long faults[static_cast<int>(FaultKind::count)] = {};
  long modes[static_cast<int>(Mode::count)] = {};
  double smallest_self = std::numeric_limits<double>::infinity();
  double smallest_env = std::numeric_limits<double>::infinity();
  double worst_velocity = 0, worst_acceleration = 0, worst_jerk = 0;
  std::vector<std::pair<long, std::string>> messages;  // (episode, what), the first few

  void merge(const Totals& o) {
    episodes += o.episodes;
    ticks += o.ticks;
    violations += o.violations;
    violating_episodes += o.violating_episodes;
    violating_with_tool_cap += o.violating_with_tool_cap;
    tool_cap_episodes += o.tool_cap_episodes;
    monitor_stops += o.monitor_stops;
    safe_stop_ticks += o.safe_stop_ticks;
    guard_ticks += o.guard_ticks;
    active_ticks += o.active_ticks;
    invalid_time += o.invalid_time;
    close_calls += o.close_calls;
    tool_cap_exceeded += o.tool_cap_exceeded;
    fastest_tool_capped = std::max(fastest_tool_capped, o.fastest_tool_capped);
    tool_cap_exceeding.insert(tool_cap_exceeding.end(), o.tool_cap_exceeding.begin(), o.tool_cap_exceeding.end());
    std::sort(tool_cap_exceeding.begin(), tool_cap_exceeding.end());
    if (tool_cap_exceeding.size() > 12) tool_cap_exceeding.resize(12);
    controller_s += o.controller_s;
    for (int f = 0; f < static_cast<int>(FaultKind::count); ++f) faults[f] += o.faults[f];
    for (int m = 0; m < static_cast<int>(Mode::count); ++m) modes[m] += o.modes[m];
    smallest_self = std::min(smallest_self, o.smallest_self);
    smallest_env = std::min(smallest_env, o.smallest_env);
    worst_velocity = std::max(worst_velocity, o.worst_velocity);
    worst_acceleration = std::max(worst_acceleration, o.worst_acceleration);
    worst_jerk = std::max(worst_jerk, o.worst_jerk);
    messages.insert(messages.end(), o.messages.begin(), o.messages.end());
    std::sort(messages.begin(), messages.end());
    if (messages.size() > 12) messages.resize(12);
  }
};

void run_episode(std::uint64_t seed, long index, Totals& totals, bool verbose) {
  std::mt19937_64 rng(splitmix(seed ^ splitmix(static_cast<std::uint64_t>(index))));
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double duration = 0.3 + 0.2 * u(rng);  // [s]: short, so 10^4 episodes fit the time budget

  // The configuration: dead-man per arm or shared, the tool speed cap on or
  // off, the limiter's speed cap and jerk.
  auto config = default_config();
  config.dead_man = u(rng) < 0.3 ? duet::DeadManMode::shared : duet::DeadManMode::per_arm;
  config.tool_speed_cap.enabled = u(rng) < tool_cap_probability();
  const double caps[] = {1.5, 1.0, 0.6};
  const double jerks[] = {200.0, 100.0, 400.0};
  config.limiter.speed_cap = caps[std::uniform_int_distribution<int>(0, 2)(rng)];
  config.limiter.jerk = jerks[std::uniform_int_distribution<int>(0, 2)(rng)];
  auto controller = make_controller(config);

  Oracle::Options options;
  options.method = DistanceMethod::closed_form;
  options.cull_margin = 0.015;  // exact below 3 cm: the smallest distance is exact whenever it matters
  options.speed_cap = config.limiter.speed_cap;
  options.jerk = config.limiter.jerk;
  options.minimum_distance = config.collision.minimum_distance;
  options.keep_messages = 4;
  Oracle oracle(options);

  // Where the arms start.
  const StartPools& pools = start_pools();
  const double pick = u(rng);
  const auto& pool = pick < 0.15 || pools.near_self.empty() ? pools.free
                     : pick < 0.55 || pools.near_table.empty() ? pools.near_self
                                                                : pools.near_table;
  const auto& start = pool[std::uniform_int_distribution<std::size_t>(0, pool.size() - 1)(rng)];

  // The faults.
  std::vector<FaultEvent> faults;
  const int n_faults = std::uniform_int_distribution<int>(0, 3)(rng);
  for (int i = 0; i < n_faults; ++i) {
    FaultEvent f;
    f.kind = static_cast<FaultKind>(std::uniform_int_distribution<int>(0, static_cast<int>(FaultKind::count) - 1)(rng));
    f.t0 = duration * (0.1 + 0.75 * u(rng));
    f.hand = std::uniform_int_distribution<int>(0, 2)(rng);
    double length = 0.0;
    switch (f.kind) {
      case FaultKind::dropout: length = 0.015 + 0.25 * u(rng); break;
      case FaultKind::nan_pose:
      case FaultKind::nan_grip:
      case FaultKind::spike: length = 0.012 * (1 + std::floor(3 * u(rng))); break;
      case FaultKind::release:
      case FaultKind::panic: length = 0.01 + 0.2 * u(rng); break;
      case FaultKind::untracked: length = 0.02 + 0.2 * u(rng); break;
      case FaultKind::state_dropout: length = 0.005 + 0.12 * u(rng); break;
      case FaultKind::late: length = 0.05 + 0.2 * u(rng); break;
      default: length = 0.0; break;
    }
    f.t1 = f.t0 + length;
    std::normal_distribution<double> n(0.0, 1.0);
    f.offset = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized() * (0.1 + 0.5 * u(rng));
    f.regrip = u(rng) < 0.7;
    faults.push_back(f);
    ++totals.faults[static_cast<int>(f.kind)];
  }
  FuzzOperator op(rng, duration, faults);
  for (int h = 0; h < 2; ++h) ++totals.modes[static_cast<int>(op.mode(h, 0.0))];

  ClosedLoop<Controller> loop(controller, start[0], start[1]);
  const auto ticks = static_cast<std::int64_t>(std::llround(duration / kDt));
  std::int64_t next_send = 0, last_send = 0;
  std::normal_distribution<double> jitter(0.0, 1.0);
  std::uniform_real_distribution<double> late_by(0.001, 0.06);
  bool close = false;
  bool lost_done[8] = {};
  int printed_monitor = 0;
  if (verbose)
    std::printf("episode %ld: %s dead-man, tool cap %s, speed cap %.2f, jerk %.0f, modes %s/%s\n", index,
                config.dead_man == duet::DeadManMode::shared ? "shared" : "per-arm",
                config.tool_speed_cap.enabled ? "on" : "off", config.limiter.speed_cap, config.limiter.jerk,
                mode_name(op.mode(0, 0)), mode_name(op.mode(1, 0)));
  double fastest_tool = 0.0;
  Eigen::Vector3d tool_before[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  for (std::int64_t k = 0; k < ticks; ++k) {
    const std::int64_t now_ns = k * kTickNs;
    const double t = static_cast<double>(k) * kDt;
    // The operator's samples: ~90 Hz with ±2 ms jitter.
    while (next_send <= now_ns) {
      const std::int64_t sent = next_send;
      const double t_sent = static_cast<double>(sent) * 1e-9;
      Eigen::Vector3d tool[2];
      for (int arm = 0; arm < 2; ++arm) tool[arm] = oracle.placement().root_T_tool(arm, loop.q[arm]).translation();
      if (auto s = op.sample(t_sent, static_cast<double>(sent - last_send) * 1e-9, tool)) {
        std::int64_t arrives = sent;
        for (const FaultEvent& f : faults)
          if (f.kind == FaultKind::late && t_sent >= f.t0 && t_sent < f.t1)
            arrives = sent + static_cast<std::int64_t>(late_by(rng) * 1e9);
        loop.send({at_ns(sent), at_ns(arrives), *s});
      }
      last_send = sent;
      next_send = sent + 11'111'111 + static_cast<std::int64_t>(std::clamp(jitter(rng), -2.0, 2.0) * 1e6);
    }
    bool feed = true;
    for (std::size_t i = 0; i < faults.size(); ++i) {
      const FaultEvent& f = faults[i];
      if (f.kind == FaultKind::state_dropout && t >= f.t0 && t < f.t1) feed = false;
      if (f.kind == FaultKind::link_lost && t >= f.t0 && !lost_done[i]) {
        controller.link_lost();
        lost_done[i] = true;
      }
      if (f.kind == FaultKind::clear && t >= f.t0 && !lost_done[i]) {
        if (f.hand == 0) controller.clear_fault();
        else controller.reset();
        lost_done[i] = true;
      }
    }
    const TickStatus status = loop.step(feed);
    oracle.check(k, loop.q_at_tick[0], loop.q_at_tick[1], loop.out.left.qd, loop.out.right.qd);
    if (config.tool_speed_cap.enabled)
      for (int arm = 0; arm < 2; ++arm) {
        // The tool's speed from its own motion, tick to tick (a chord of the arc).
        const Eigen::Vector3d p = oracle.placement().root_T_tool(arm, loop.q_at_tick[arm]).translation();
        const double speed = (p - tool_before[arm]).norm() / kDt;
        if (k > 0) fastest_tool = std::max(fastest_tool, speed);
        if (verbose && k > 0 && speed > config.tool_speed_cap.max_linear_speed)
          std::printf("  t %.3f tool %d at %.4f m/s: %s %s status %s guard %d\n", t, arm, speed,
                      duet::to_string((arm == 0 ? loop.out.left : loop.out.right).state).data(),
                      duet::to_string((arm == 0 ? loop.out.left : loop.out.right).feedback.cause).data(),
                      duet::to_string(status).data(), loop.out.guard_pair);
        tool_before[arm] = p;
      }
    totals.controller_s += std::chrono::duration<double>(loop.out.compute_time).count();
    totals.monitor_stops += status == TickStatus::monitor_stop;
    totals.invalid_time += status == TickStatus::invalid_time;
    totals.guard_ticks += loop.out.guard_pair >= 0;
    totals.safe_stop_ticks += loop.out.left.state == ArmState::safe_stop || loop.out.right.state == ArmState::safe_stop;
    totals.active_ticks += loop.out.left.state == ArmState::active || loop.out.right.state == ArmState::active;
    if (verbose && (status == TickStatus::monitor_stop || loop.out.monitor.violation != duet::MonitorViolation::none) &&
        printed_monitor < 6) {
      ++printed_monitor;
      std::printf("  t %.3f monitor: %s arm %d index %d value %.6g limit %.6g; L qd %s; R qd %s\n", t,
                  duet::to_string(loop.out.monitor.violation).data(), loop.out.monitor.arm, loop.out.monitor.index,
                  loop.out.monitor.value, loop.out.monitor.limit, format(loop.out.left.qd).c_str(),
                  format(loop.out.right.qd).c_str());
    }
    if (verbose && k % env_long("DUET_FUZZ_EVERY", 20) == 0)
      std::printf("  t %.3f  L %-9s %-14s %.2f  R %-9s %-14s %.2f  status %s guard %d\n", t,
                  duet::to_string(loop.out.left.state).data(), duet::to_string(loop.out.left.feedback.cause).data(),
                  loop.out.left.feedback.intensity, duet::to_string(loop.out.right.state).data(),
                  duet::to_string(loop.out.right.feedback.cause).data(), loop.out.right.feedback.intensity,
                  duet::to_string(status).data(), loop.out.guard_pair);
  }
  oracle.check_distances(ticks, loop.q[0], loop.q[1]);
  close = std::min(oracle.smallest_self(), oracle.smallest_environment()) < 0.03;

  ++totals.episodes;
  totals.ticks += ticks;
  totals.violations += oracle.violations();
  totals.close_calls += close;
  totals.smallest_self = std::min(totals.smallest_self, oracle.smallest_self());
  totals.smallest_env = std::min(totals.smallest_env, oracle.smallest_environment());
  totals.worst_velocity = std::max(totals.worst_velocity, oracle.worst_velocity());
  totals.worst_acceleration = std::max(totals.worst_acceleration, oracle.worst_acceleration());
  totals.worst_jerk = std::max(totals.worst_jerk, oracle.worst_jerk());
  totals.tool_cap_episodes += config.tool_speed_cap.enabled;
  if (config.tool_speed_cap.enabled) {
    totals.fastest_tool_capped = std::max(totals.fastest_tool_capped, fastest_tool);
    const bool exceeded = fastest_tool > config.tool_speed_cap.max_linear_speed * (1.0 + 1e-6);
    totals.tool_cap_exceeded += exceeded;
    if (exceeded && totals.tool_cap_exceeding.size() < 12) totals.tool_cap_exceeding.push_back(index);
  }
  if (oracle.violations() > 0) {
    ++totals.violating_episodes;
    totals.violating_with_tool_cap += config.tool_speed_cap.enabled;
    if (totals.messages.size() < 12) {
      std::string what = "episode " + std::to_string(index) + " (" + std::to_string(duration).substr(0, 5) + " s, " +
                         (config.dead_man == duet::DeadManMode::shared ? "shared" : "per-arm") +
                         (config.tool_speed_cap.enabled ? ", tool cap on" : "") + ", modes " +
                         mode_name(op.mode(0, 0)) + "/" + mode_name(op.mode(1, 0)) + ", faults";
      for (const FaultEvent& f : faults)
        what += std::string(" ") + fault_name(f.kind) + "@" + std::to_string(f.t0).substr(0, 5);
      what += "):\n" + oracle.report();
      totals.messages.emplace_back(index, what);
    }
  }
  if (verbose)
    std::printf("episode %ld: %.3f s, violations %d, smallest self %.4f env %.4f\n%s", index, duration,
                oracle.violations(), oracle.smallest_self(), oracle.smallest_environment(), oracle.report().c_str());
}
}  // namespace

TEST_CASE("Fuzz: random operators with injected faults in closed loop: zero limit or distance violations",
          "[controller][fuzz]") {
  const std::uint64_t seed = duet::test::seed();
  const long only = env_long("DUET_FUZZ_EPISODE", -1);
  const long episodes = only >= 0 ? 1 : env_long("DUET_FUZZ_EPISODES", 10000);
  const StartPools& pools = start_pools();
  REQUIRE(!pools.free.empty());
  REQUIRE(!pools.near_self.empty());
  REQUIRE(!pools.near_table.empty());

  // Episodes are independent (each seeded by its index, its own controller
  // and oracle), so they run on worker threads; the result does not depend
  // on how many (DUET_FUZZ_THREADS, default: up to 2).
  const long hardware = static_cast<long>(std::max(1u, std::thread::hardware_concurrency()));
  const long threads = only >= 0 ? 1 : std::clamp(env_long("DUET_FUZZ_THREADS", std::min(2L, hardware)), 1L, 64L);
  Totals totals;
  std::mutex merge;
  std::atomic<long> next{0};
  const auto started = std::chrono::steady_clock::now();
  const auto worker = [&] {
    Totals mine;
    for (long e = next++; e < episodes; e = next++) run_episode(seed, only >= 0 ? only : e, mine, only >= 0);
    const std::lock_guard<std::mutex> lock(merge);
    totals.merge(mine);
  };
  std::vector<std::thread> pool;
  for (long i = 1; i < threads; ++i) pool.emplace_back(worker);
  worker();
  for (auto& thread : pool) thread.join();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();

  std::printf("fuzz: seed %llu, %ld episodes, %ld ticks (%.1f s simulated) in %.1f s on %ld threads (%.1f us/tick "
              "per thread, of which the controller's tick %.1f us); start pools %zu/%zu/%zu\n",
              static_cast<unsigned long long>(seed), totals.episodes, totals.ticks,
              static_cast<double>(totals.ticks) * kDt, seconds, threads,
              1e6 * seconds * static_cast<double>(threads) / static_cast<double>(std::max(totals.ticks, 1L)),
              1e6 * totals.controller_s / static_cast<double>(std::max(totals.ticks, 1L)),
              pools.free.size(), pools.near_self.size(), pools.near_table.size());
  std::printf("fuzz: violations %ld in %ld episodes (%ld of them of the %ld with the tool speed cap on); smallest self distance %.4f m, environment %.4f m; "
              "episodes within 3 cm: %ld; worst |qd|/v %.4f |qdd|/A %.4f |jerk|/J %.4f\n",
              totals.violations, totals.violating_episodes, totals.violating_with_tool_cap, totals.tool_cap_episodes,
              totals.smallest_self, totals.smallest_env,
              totals.close_calls, totals.worst_velocity, totals.worst_acceleration, totals.worst_jerk);
  std::printf("fuzz: tool cap episodes in which a tool went faster than the cap (finite differences): %ld; "
              "fastest %.4f m/s\n",
              totals.tool_cap_exceeded, totals.fastest_tool_capped);
  for (const long episode : totals.tool_cap_exceeding)
    std::printf("fuzz: tool over the cap (replay: DUET_TEST_SEED=%llu DUET_FUZZ_EPISODE=%ld)\n",
                static_cast<unsigned long long>(seed), episode);
  std::printf("fuzz: ticks with an arm ACTIVE %ld, in SAFE-STOP %ld, guard braking %ld, monitor stops %ld, "
              "invalid time %ld\n",
              totals.active_ticks, totals.safe_stop_ticks, totals.guard_ticks, totals.monitor_stops,
              totals.invalid_time);
  std::string faults = "fuzz: faults injected:";
  for (int f = 0; f < static_cast<int>(FaultKind::count); ++f)
    faults += std::string(" ") + fault_name(static_cast<FaultKind>(f)) + "=" + std::to_string(totals.faults[f]);
  faults += "; first modes:";
  for (int m = 0; m < static_cast<int>(Mode::count); ++m)
    faults += std::string(" ") + mode_name(static_cast<Mode>(m)) + "=" + std::to_string(totals.modes[m]);
  std::printf("%s\n", faults.c_str());
  for (const auto& [episode, what] : totals.messages)
    std::printf("fuzz violation (replay: DUET_TEST_SEED=%llu DUET_FUZZ_EPISODE=%ld) %s",
                static_cast<unsigned long long>(seed), episode, what.c_str());

  CHECK(totals.episodes == episodes);
  CHECK(totals.invalid_time == 0);
  CHECK(totals.violations == 0);
  // With the cap on, no tool goes faster than the cap, stops included (its
  // own motion tick to tick: a chord, never longer than the arc).
  CHECK(totals.tool_cap_exceeded == 0);
  // The fuzzer exercises what it claims: arms enabled, close calls, stops.
  CHECK(totals.active_ticks > totals.ticks / 4);
  if (episodes >= 100) {
    CHECK(totals.close_calls > episodes / 50);
    CHECK(totals.safe_stop_ticks > 0);
  }
}
