// The emulated Gen3 (examples/teleop/kinematic_driver.hpp), written from the
// issue's requirement: "an emulated Gen3 behind the same driver concept
// (first-order actuator response, 1 kHz, configurable latency and jitter)",
// and "the emulated Gen3 under the controller stops when a command is late".
//
// The oracles are the physics, not the driver's code:
//   - a joint velocity that follows a held command c with dq̇/dt = (c − q̇)/τ
//     is c + (q̇0 − c)·e^{−t/τ}, its position q0 + c·t + (q̇0 − c)·τ(1 − e^{−t/τ});
//     the arm samples commands at its 1 kHz ticks and holds them over the
//     period, so these closed forms hold at every tick to round-off (the
//     tolerances below are round-off: ~1e-12);
//   - the same closed form over one period, inverted, gives the command the
//     actuator applied in it: c = (q̇1 − e·q̇0)/(1 − e), e = e^{−h/τ};
//   - a command sent at t takes effect at the first 1 kHz tick at or after
//     t + latency ± jitter: its response starts in [L − J, L + J + h) after
//     the send;
//   - the watchdog: without a new command for command_timeout_s the applied
//     command is zero, and q̇ decays as e^{−t/τ}.
// The controller test drives the arms from a real duet controller and an
// operator, then stops sending (the controller is late).

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/control/dual_arm_controller.hpp>
#include <duet/penalties/collision_penalty.hpp>
#include <duet/penalties/joint_limit_penalty.hpp>
#include <duet/penalties/singularity_penalty.hpp>

#include "support/dual_arm_robot.hpp"
#include "support/seed.hpp"
#include "teleop/kinematic_driver.hpp"

namespace {

using duet::DualJointState;
using duet::Side;
using duet::teleop::EmulatedGen3;
using duet::teleop::EmulatedGen3Config;
using Vec7 = EmulatedGen3::Vec7;

double seconds(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(t.time_since_epoch()).count();
}

Vec7 random_vector(std::mt19937_64& rng, double lo, double hi) {
  std::uniform_real_distribution<double> u(lo, hi);
  Vec7 v;
  for (int j = 0; j < 7; ++j) v[j] = u(rng);
  return v;
}

/// Some joint angles away from zero (the emulated arm has no limits).
Vec7 some_q0(double sign) {
  Vec7 q;
  q << 0.6 * sign, 0.8, 0.1, 1.6, -0.2, 0.6, 0.3;
  return q;
}

EmulatedGen3 make_arm(const EmulatedGen3Config& config, const Vec7& ql = some_q0(1), const Vec7& qr = some_q0(-1)) {
  auto made = EmulatedGen3::create(ql, qr, config);
  if (!made) FAIL("the emulated Gen3 refused its config: " << made.error().what());
  return std::move(*made);
}

DualJointState<7> read(EmulatedGen3& arm) {
  DualJointState<7> s;
  REQUIRE(arm.read_state(s));
  return s;
}

/// The command the actuator applied over one period h [s], from the
/// velocities before and after it (the closed form, inverted).
Vec7 applied_command(const Vec7& qd_before, const Vec7& qd_after, double tau_s, double h_s) {
  const double e = std::exp(-h_s / tau_s);
  return (qd_after - e * qd_before) / (1.0 - e);
}

}  // namespace

TEST_CASE("Emulated Gen3: the config is refused by the name of its bad field", "[drivers][gen3]") {
  const Vec7 q0 = some_q0(1);
  const EmulatedGen3Config defaults;
  REQUIRE(EmulatedGen3::create(q0, q0, defaults).has_value());
  // The defaults are a Gen3 at 1 kHz.
  CHECK(defaults.period_s == 0.001);
  CHECK(defaults.actuator_time_constant_s > 0.0);
  CHECK(defaults.command_jitter_s <= defaults.command_latency_s);

  struct Case {
    const char* field;
    double EmulatedGen3Config::*member;
    double value;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  const Case cases[] = {
      {"period_s", &EmulatedGen3Config::period_s, 0.0},
      {"period_s", &EmulatedGen3Config::period_s, -0.001},
      {"period_s", &EmulatedGen3Config::period_s, nan},
      {"period_s", &EmulatedGen3Config::period_s, inf},
      {"actuator_time_constant_s", &EmulatedGen3Config::actuator_time_constant_s, 0.0},
      {"actuator_time_constant_s", &EmulatedGen3Config::actuator_time_constant_s, -0.02},
      {"actuator_time_constant_s", &EmulatedGen3Config::actuator_time_constant_s, nan},
      {"actuator_time_constant_s", &EmulatedGen3Config::actuator_time_constant_s, inf},
      {"command_latency_s", &EmulatedGen3Config::command_latency_s, -0.001},
      {"command_latency_s", &EmulatedGen3Config::command_latency_s, nan},
      {"command_latency_s", &EmulatedGen3Config::command_latency_s, inf},
      {"command_jitter_s", &EmulatedGen3Config::command_jitter_s, -0.0001},
      {"command_jitter_s", &EmulatedGen3Config::command_jitter_s, nan},
      // Jitter larger than the latency would deliver a command before it was sent.
      {"command_jitter_s", &EmulatedGen3Config::command_jitter_s, 0.0021},
      {"command_timeout_s", &EmulatedGen3Config::command_timeout_s, nan},
      {"command_timeout_s", &EmulatedGen3Config::command_timeout_s, inf},
      {"command_timeout_s", &EmulatedGen3Config::command_timeout_s, -0.05},
      // A watchdog that a command stream on time would trip: one period.
      {"command_timeout_s", &EmulatedGen3Config::command_timeout_s, 0.001},
  };
  for (const Case& c : cases) {
    EmulatedGen3Config config;
    config.*c.member = c.value;
    INFO(c.field << " = " << c.value);
    auto made = EmulatedGen3::create(q0, q0, config);
    REQUIRE_FALSE(made.has_value());
    CHECK(std::string(made.error().argument) == c.field);
    CHECK(made.error().code == duet::InputErrorCode::out_of_range);
  }
  // Jitter equal to the latency is allowed (a command may arrive at once).
  EmulatedGen3Config edge;
  edge.command_jitter_s = edge.command_latency_s;
  CHECK(EmulatedGen3::create(q0, q0, edge).has_value());

  Vec7 bad = q0;
  bad[3] = std::numeric_limits<double>::quiet_NaN();
  auto left = EmulatedGen3::create(bad, q0, defaults);
  REQUIRE_FALSE(left.has_value());
  CHECK(std::string(left.error().argument) == "q0_left");
  CHECK(left.error().index == 3);
  CHECK(left.error().code == duet::InputErrorCode::not_finite);
  auto right = EmulatedGen3::create(q0, bad, defaults);
  REQUIRE_FALSE(right.has_value());
  CHECK(std::string(right.error().argument) == "q0_right");
}

TEST_CASE("Emulated Gen3: a velocity step is 1 - exp(-t/tau) at every 1 kHz tick, its position the integral",
          "[drivers][gen3]") {
  std::mt19937_64 rng(duet::test::seed());
  for (int trial = 0; trial < 8; ++trial) {
    EmulatedGen3Config config;
    config.actuator_time_constant_s = std::uniform_real_distribution<double>(0.005, 0.1)(rng);
    // A latency that is a whole number of ticks or not (the 1 kHz loop picks
    // the command up at the first tick at or after its arrival), no jitter.
    config.command_latency_s = trial % 2 == 0 ? 0.0 : std::uniform_real_distribution<double>(0.0, 0.006)(rng);
    config.command_jitter_s = 0.0;
    config.command_timeout_s = 10.0;  // one command, held
    config.seed = rng();
    const double tau = config.actuator_time_constant_s, h = config.period_s;
    const double start_s = std::ceil(config.command_latency_s / h - 1e-9) * h;  // the tick it takes effect
    INFO("trial " << trial << ": tau " << tau << " s, latency " << config.command_latency_s << " s");

    EmulatedGen3 arm = make_arm(config);
    const DualJointState<7> s0 = read(arm);
    CHECK(seconds(s0.stamp) == 0.0);
    const Vec7 cl = random_vector(rng, -1.0, 1.0), cr = random_vector(rng, -1.0, 1.0);
    arm.send_velocities(cl, cr);
    double worst_v = 0.0, worst_q = 0.0;
    for (int k = 1; k <= 600; ++k) {
      arm.step();
      const DualJointState<7> s = read(arm);
      const double t = static_cast<double>(k) * h;
      REQUIRE(std::abs(seconds(s.stamp) - t) < 1e-12);
      const double u = std::max(0.0, t - start_s);  // time since the step took effect
      const double rise = -std::expm1(-u / tau);    // 1 − e^{−u/τ}
      const double travel = u - tau * rise;         // ∫0^u (1 − e^{−s/τ}) ds
      for (int arm_index = 0; arm_index < 2; ++arm_index) {
        const Vec7& c = arm_index == 0 ? cl : cr;
        const Vec7& qd = arm_index == 0 ? s.qd_left : s.qd_right;
        const Vec7& q = arm_index == 0 ? s.q_left : s.q_right;
        const Vec7& q0 = arm_index == 0 ? s0.q_left : s0.q_right;
        worst_v = std::max(worst_v, (qd - c * rise).cwiseAbs().maxCoeff());
        worst_q = std::max(worst_q, (q - q0 - c * travel).cwiseAbs().maxCoeff());
      }
    }
    CHECK(worst_v < 1e-12);
    CHECK(worst_q < 1e-12);
  }
}

TEST_CASE("Emulated Gen3: a command's response starts between latency - jitter and latency + jitter (+ the 1 kHz "
          "pick-up) after the send, and jitter spreads it",
          "[drivers][gen3]") {
  std::mt19937_64 rng(duet::test::seed() + 1);
  struct Timing {
    double latency_s, jitter_s;
  };
  const Timing timings[] = {{0.0053, 0.0021}, {0.002, 0.0005}, {0.004, 0.004}, {0.003, 0.0}};
  for (const Timing& timing : timings) {
    EmulatedGen3Config config;
    config.command_latency_s = timing.latency_s;
    config.command_jitter_s = timing.jitter_s;
    const double h = config.period_s, L = timing.latency_s, J = timing.jitter_s;
    INFO("latency " << L << " s, jitter " << J << " s");
    double earliest = std::numeric_limits<double>::infinity(), latest = -earliest;
    int out_of_bounds = 0;
    for (int trial = 0; trial < 300; ++trial) {
      config.seed = rng();
      EmulatedGen3 arm = make_arm(config);
      // Idle a random number of ticks, then one step command.
      const int idle = std::uniform_int_distribution<int>(0, 5)(rng);
      for (int k = 0; k < idle; ++k) arm.step();
      const double sent_s = seconds(read(arm).stamp);
      arm.send_velocities(Vec7::Constant(0.5), Vec7::Constant(-0.5));
      // The response starts in the period that ends at the first stamp with
      // q̇ ≠ 0, i.e. at that stamp − h.
      double start_s = std::numeric_limits<double>::quiet_NaN();
      for (int k = 0; k < 20; ++k) {
        arm.step();
        const DualJointState<7> s = read(arm);
        if (s.qd_left.cwiseAbs().maxCoeff() > 0.0) {
          start_s = seconds(s.stamp) - h;
          // Both arms get the same message.
          CHECK(s.qd_right.cwiseAbs().maxCoeff() > 0.0);
          break;
        }
        CHECK(s.qd_right.cwiseAbs().maxCoeff() == 0.0);
      }
      const double delay = start_s - sent_s;
      if (!(delay >= L - J - 1e-9 && delay < L + J + h - 1e-9)) ++out_of_bounds;
      earliest = std::min(earliest, delay);
      latest = std::max(latest, delay);
    }
    std::printf("emulated Gen3, latency %.4f s ± %.4f s: responses started %.4f … %.4f s after the send\n", L, J,
                earliest, latest);
    CHECK(out_of_bounds == 0);
    // Jitter is there: the delays span the window the 1 kHz ticks allow
    // (up to a tick at either end), or are fixed without jitter.
    if (J > 0.0)
      CHECK(latest - earliest >= 2.0 * J - 2.0 * h - 1e-9);
    else
      CHECK(latest == Approx(earliest).margin(1e-9));
  }
}

TEST_CASE("Emulated Gen3: jitter never reorders commands", "[drivers][gen3]") {
  // Command k is k·1 mrad/s: the applied sequence must never go down, even
  // with the jitter as large as the latency (every command's arrival can
  // move by ±4 ticks).
  EmulatedGen3Config config;
  config.command_latency_s = 0.004;
  config.command_jitter_s = 0.004;
  config.seed = duet::test::seed() + 2;
  const double tau = config.actuator_time_constant_s, h = config.period_s;
  EmulatedGen3 arm = make_arm(config);
  Vec7 qd_before = read(arm).qd_left;
  double previous = 0.0;
  int decreases = 0, skipped = 0, repeated = 0;
  const int sends = 2000;
  for (int k = 0; k < sends + 20; ++k) {
    if (k < sends) arm.send_velocities(Vec7::Constant(1e-3 * (k + 1)), Vec7::Constant(-1e-3 * (k + 1)));
    arm.step();
    const Vec7 qd_after = read(arm).qd_left;
    const double applied = applied_command(qd_before, qd_after, tau, h)[0];
    qd_before = qd_after;
    const double index = applied / 1e-3;  // which command (0: none yet)
    REQUIRE(std::abs(index - std::round(index)) < 1e-6);
    if (index < previous - 0.5) ++decreases;
    if (index > previous + 1.5) ++skipped;
    if (std::round(index) == std::round(previous) && previous > 0.5) ++repeated;
    previous = index;
  }
  std::printf("emulated Gen3, jitter = latency = 4 ms: of %d commands, %d skipped over, %d held twice, 0 reordered\n",
              sends, skipped, repeated);
  CHECK(decreases == 0);
  CHECK(std::round(previous) == sends);  // the last command arrived and holds
  CHECK(skipped > 0);  // the jitter is there
}

TEST_CASE("Emulated Gen3: the watchdog zeroes the command when no new command arrives for command_timeout_s, "
          "the velocity then decays as exp(-t/tau)",
          "[drivers][gen3]") {
  std::mt19937_64 rng(duet::test::seed() + 3);
  for (int trial = 0; trial < 6; ++trial) {
    EmulatedGen3Config config;  // the defaults: the app's emulated Gen3
    config.seed = rng();
    if (trial > 0) {
      config.command_timeout_s = std::uniform_real_distribution<double>(0.01, 0.1)(rng);
      config.actuator_time_constant_s = std::uniform_real_distribution<double>(0.005, 0.05)(rng);
    }
    const double tau = config.actuator_time_constant_s, h = config.period_s, L = config.command_latency_s,
                 J = config.command_jitter_s, T = config.command_timeout_s;
    INFO("trial " << trial << ": timeout " << T << " s, tau " << tau << " s");
    EmulatedGen3 arm = make_arm(config);
    const Vec7 cl = random_vector(rng, -1.0, 1.0), cr = random_vector(rng, -1.0, 1.0);

    // Commands every tick for 0.4 s: once the first arrived, the applied
    // command is c at every tick (the watchdog stays quiet).
    DualJointState<7> before = read(arm);
    int quiet_ticks = 0, tripped_while_sending = 0;
    double last_send_s = 0.0;
    for (int k = 0; k < 400; ++k) {
      last_send_s = seconds(before.stamp);
      arm.send_velocities(cl, cr);
      arm.step();
      const DualJointState<7> after = read(arm);
      const Vec7 applied = applied_command(before.qd_left, after.qd_left, tau, h);
      if ((applied - cl).cwiseAbs().maxCoeff() < 1e-9) ++quiet_ticks;
      else if (quiet_ticks > 0) ++tripped_while_sending;
      before = after;
    }
    CHECK(tripped_while_sending == 0);
    CHECK(quiet_ticks > 390);

    // Then nothing: find the tick the applied command became zero.
    double zero_s = std::numeric_limits<double>::quiet_NaN();
    DualJointState<7> at_zero;
    std::vector<DualJointState<7>> after_zero;
    for (int k = 0; k < 1500; ++k) {
      arm.step();
      const DualJointState<7> after = read(arm);
      const Vec7 al = applied_command(before.qd_left, after.qd_left, tau, h);
      const Vec7 ar = applied_command(before.qd_right, after.qd_right, tau, h);
      if (std::isnan(zero_s)) {
        if (al.cwiseAbs().maxCoeff() < 1e-9 && ar.cwiseAbs().maxCoeff() < 1e-9) {
          zero_s = seconds(before.stamp);
          at_zero = before;
        } else {
          // Until then, the last command holds.
          CHECK((al - cl).cwiseAbs().maxCoeff() < 1e-9);
        }
      }
      if (!std::isnan(zero_s)) after_zero.push_back(after);
      before = after;
    }
    REQUIRE(!std::isnan(zero_s));
    // The last command took effect in [last + L − J, last + L + J + h), and
    // held for the timeout (rounded up to the next tick).
    const double delay = zero_s - last_send_s;
    CHECK(delay >= L - J + T - 1e-9);
    CHECK(delay < L + J + T + 2 * h + 1e-9);

    // The decay: q̇(t) = q̇(t0)·e^{−(t−t0)/τ}, q(t) = q(t0) + q̇(t0)·τ(1 − e^{−(t−t0)/τ}).
    double worst_v = 0.0, worst_q = 0.0, rest_s = std::numeric_limits<double>::quiet_NaN();
    for (const DualJointState<7>& s : after_zero) {
      const double u = seconds(s.stamp) - zero_s;
      const double e = std::exp(-u / tau), rise = -std::expm1(-u / tau);
      worst_v = std::max({worst_v, (s.qd_left - at_zero.qd_left * e).cwiseAbs().maxCoeff(),
                          (s.qd_right - at_zero.qd_right * e).cwiseAbs().maxCoeff()});
      worst_q = std::max({worst_q, (s.q_left - at_zero.q_left - at_zero.qd_left * tau * rise).cwiseAbs().maxCoeff(),
                          (s.q_right - at_zero.q_right - at_zero.qd_right * tau * rise).cwiseAbs().maxCoeff()});
      const double speed = std::max(s.qd_left.cwiseAbs().maxCoeff(), s.qd_right.cwiseAbs().maxCoeff());
      if (std::isnan(rest_s) && speed < 1e-6) rest_s = seconds(s.stamp);
      // Within timeout + 5τ of the last send's arrival, at most e^{-5} of
      // the speed is left.
      if (seconds(s.stamp) >= last_send_s + L + J + h + T + h + 5 * tau)
        CHECK(speed <= std::exp(-5.0) * std::max(cl.cwiseAbs().maxCoeff(), cr.cwiseAbs().maxCoeff()) * (1 + 1e-9));
    }
    CHECK(worst_v < 1e-12);
    CHECK(worst_q < 1e-12);
    // Standstill (|q̇| < 1e-6 rad/s) τ·ln(|q̇0| / 1e-6) after the zero, to the next tick.
    const double speed0 = std::max(at_zero.qd_left.cwiseAbs().maxCoeff(), at_zero.qd_right.cwiseAbs().maxCoeff());
    REQUIRE(!std::isnan(rest_s));
    CHECK(rest_s - zero_s <= tau * std::log(speed0 / 1e-6) + h + 1e-9);
  }
}

TEST_CASE("Emulated Gen3: a non-finite command is a fault: that arm is commanded zero and never moves on it",
          "[drivers][gen3]") {
  EmulatedGen3Config config;
  config.seed = duet::test::seed() + 4;
  const double tau = config.actuator_time_constant_s, h = config.period_s;
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();

  SECTION("from rest: NaN and inf commands to the left arm leave it where it is; the right arm follows its own") {
    EmulatedGen3 arm = make_arm(config);
    const DualJointState<7> s0 = read(arm);
    Vec7 bad = Vec7::Constant(0.3);
    for (int k = 0; k < 300; ++k) {
      bad[k % 7] = k % 2 == 0 ? nan : inf;
      arm.send_velocities(bad, Vec7::Constant(0.2));
      arm.step();
    }
    const DualJointState<7> s = read(arm);
    CHECK(s.q_left == s0.q_left);
    CHECK(s.qd_left == Vec7::Zero());
    CHECK(s.q_right.allFinite());
    CHECK((s.qd_right - Vec7::Constant(0.2)).cwiseAbs().maxCoeff() < 1e-3);
  }
  SECTION("mid-motion: a NaN command stops the arm as a zero command would, nothing becomes NaN") {
    EmulatedGen3 arm = make_arm(config);
    const Vec7 c = Vec7::Constant(0.4);
    for (int k = 0; k < 300; ++k) {
      arm.send_velocities(c, c);
      arm.step();
    }
    DualJointState<7> before = read(arm);
    Vec7 poisoned = c;
    poisoned[2] = nan;
    bool all_finite = true;
    int zero_ticks = 0;
    for (int k = 0; k < 500; ++k) {
      arm.send_velocities(poisoned, c);
      arm.step();
      const DualJointState<7> after = read(arm);
      all_finite = all_finite && after.q_left.allFinite() && after.qd_left.allFinite();
      const Vec7 applied = applied_command(before.qd_left, after.qd_left, tau, h);
      if (applied.cwiseAbs().maxCoeff() < 1e-9) ++zero_ticks;
      before = after;
    }
    CHECK(all_finite);
    CHECK(zero_ticks >= 500 - 10);  // zero from the first NaN's arrival on
    CHECK(before.qd_left.cwiseAbs().maxCoeff() < 1e-6);
    CHECK((before.qd_right - c).cwiseAbs().maxCoeff() < 1e-9);  // the other arm keeps going
  }
}

TEST_CASE("Emulated Gen3: the app's task driver runs the emulated arms with the scene's world", "[drivers][gen3]") {
  using duet::teleop::KinematicTaskDriver;
  const Vec7 ql = some_q0(1), qr = some_q0(-1);
  auto driver = KinematicTaskDriver::create(ql, qr, duet::sim::Task::pencil, duet::test::seed(), 0.001);
  REQUIRE(driver.has_value());
  CHECK(driver->capabilities().command_rate_hz == Approx(1000.0));
  CHECK(driver->capabilities().simulated);
  std::vector<duet::sim::CollisionEvent> collisions;
  std::vector<duet::sim::GraspChange> grasps;
  for (int k = 0; k < 200; ++k) {
    driver->send_velocities(Vec7::Constant(0.1), Vec7::Zero());
    driver->step(collisions, grasps);
  }
  DualJointState<7> s;
  REQUIRE(driver->read_state(s));
  CHECK(driver->time_s() == Approx(0.2).margin(1e-9));
  CHECK(seconds(s.stamp) == Approx(0.2).margin(1e-9));
  CHECK(s.qd_left[0] == Approx(0.1).margin(1e-3));  // lagged, latency-delayed, but there
  CHECK(s.q_left[0] > ql[0]);
  CHECK(s.q_right == qr);
  CHECK(collisions.empty());
  CHECK(grasps.empty());

  EmulatedGen3Config bad;
  bad.command_jitter_s = 1.0;
  auto refused = KinematicTaskDriver::create(ql, qr, duet::sim::Task::pencil, 1, 0.001, bad);
  REQUIRE_FALSE(refused.has_value());
  CHECK(refused.error().find("command_jitter_s") != std::string::npos);
}

// ---------------------------------------------------------------- under the controller

namespace {

using Controller = duet::DualArmController<7, std::chrono::steady_clock, duet::JointLimitPenalty<7>,
                                           duet::SingularityPenalty<7>, duet::CollisionPenalty<7>>;

const duet::test::DualArmRobot& robot() {
  static const duet::test::DualArmRobot r;
  return r;
}

Controller make_controller(const duet::ControllerConfig<std::chrono::steady_clock>& config) {
  const auto& r = robot();
  auto made = Controller::create(r.arms, r.model, config, duet::JointLimitPenalty<7>::create().value(),
                                 duet::SingularityPenalty<7>::create(r.arms).value(),
                                 duet::CollisionPenalty<7>::create(r.model, 7, config.collision).value());
  if (!made) FAIL("controller refused its config: " << made.error().what());
  return std::move(*made);
}

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3.0 - 2.0 * x);
}

duet::HandInput hand_at(const Eigen::Vector3d& p, double grip) {
  duet::HandInput h;
  h.vr_world_T_hand.translation() = p;
  h.grip = grip;
  return h;
}

}  // namespace

TEST_CASE("Emulated Gen3 under the controller: when the controller's commands are late the arms come to rest "
          "within the watchdog's timeout and the actuators' decay, and stay there",
          "[drivers][gen3][controller]") {
  using clock = std::chrono::steady_clock;
  EmulatedGen3Config gen3;  // the app's emulated Gen3
  gen3.seed = duet::test::seed() + 5;
  const double h = gen3.period_s, L = gen3.command_latency_s, J = gen3.command_jitter_s,
               T = gen3.command_timeout_s, tau = gen3.actuator_time_constant_s;
  Vec7 ql, qr;  // both arms reaching forward: collision-free, away from limits
  ql << 0.6, 0.8, 0.0, 1.6, 0.0, 0.6, 0.0;
  qr << -0.6, 0.8, 0.0, 1.6, 0.0, 0.6, 0.0;
  EmulatedGen3 arm = make_arm(gen3, ql, qr);
  duet::ControllerConfig<clock> config;
  config.period_s = h;
  Controller controller = make_controller(config);
  auto out = controller.make_output();

  // The operator (90 Hz, no loss): grips released for 50 ms then held in
  // the middle; from 0.3 s each hand moves 15 cm (left forward, right up)
  // along a smoothstep over 1.2 s. The controller is late from 0.9 s on,
  // mid-motion.
  const Eigen::Vector3d hand0[2] = {{0.3, 0.25, 1.1}, {0.3, -0.25, 1.1}};
  const Eigen::Vector3d move[2] = {{0.15, 0.0, 0.0}, {0.0, 0.0, 0.15}};
  const auto sample_at = [&](double t) {
    duet::OperatorSample s;
    const double grip = t < 0.05 ? 0.0 : 0.7, x = smoothstep((t - 0.3) / 1.2);
    s.left = hand_at(hand0[0] + x * move[0], grip);
    s.right = hand_at(hand0[1] + x * move[1], grip);
    return s;
  };
  const double late_from_s = 0.9;
  std::int64_t next_sample = 0;
  double v_bound = 0.0;  // the largest command sent [rad/s]: the arm's q̇ is a mean of its commands
  double last_send_s = 0.0;
  bool active_throughout = true;
  DualJointState<7> s = read(arm);
  double engaged_s = -1.0;
  while (seconds(s.stamp) < late_from_s - 1e-9) {
    const double t = seconds(s.stamp);
    (void)controller.set_robot_state(s.stamp, s.q_left, s.q_right);
    for (; static_cast<double>(next_sample) / 90.0 <= t + 1e-12; ++next_sample) {
      const double ts = static_cast<double>(next_sample) / 90.0;
      const clock::time_point at{std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(ts))};
      (void)controller.set_operator(at, at, sample_at(ts));
    }
    (void)controller.tick(s.stamp, out);
    const bool active = out.left.state == duet::ArmState::active && out.right.state == duet::ArmState::active;
    if (active && engaged_s < 0) engaged_s = t;
    if (engaged_s >= 0 && !active) active_throughout = false;
    arm.send_velocities(out.left.qd, out.right.qd);
    v_bound = std::max({v_bound, out.left.qd.cwiseAbs().maxCoeff(), out.right.qd.cwiseAbs().maxCoeff()});
    last_send_s = t;
    arm.step();
    s = read(arm);
  }
  // The lag of the actuators and the link did not make the controller stop
  // (its tracking check), and the arms are moving when the commands stop.
  REQUIRE(engaged_s >= 0.0);
  REQUIRE(engaged_s < 0.3);
  CHECK(active_throughout);
  const double speed_at_late =
      std::max(s.qd_left.cwiseAbs().maxCoeff(), s.qd_right.cwiseAbs().maxCoeff());
  const Vec7 last_left = out.left.qd, last_right = out.right.qd;
  const double last_speed = std::max(last_left.cwiseAbs().maxCoeff(), last_right.cwiseAbs().maxCoeff());
  REQUIRE(speed_at_late > 0.05);

  // Late: nothing is sent any more; the arm's own 1 kHz loop runs on.
  // The last command takes effect before last_send + L + J + h, holds for T
  // (to the next tick), then q̇ decays from at most v_bound as e^{−t/τ}: at
  // rest (|q̇| < ε) within the bound below.
  const double eps = 1e-6;
  const double rest_bound_s = L + J + h + T + h + tau * std::log(v_bound / eps) + h;
  double rest_s = std::numeric_limits<double>::quiet_NaN();
  double speed_before_timeout = 0.0;
  DualJointState<7> at_rest;
  while (seconds(s.stamp) < last_send_s + 2.0) {
    arm.step();
    s = read(arm);
    const double t = seconds(s.stamp) - last_send_s;
    const double speed = std::max(s.qd_left.cwiseAbs().maxCoeff(), s.qd_right.cwiseAbs().maxCoeff());
    // The watchdog does not act before its timeout: the arm still runs on
    // the last command (q̇ near it after ~T/τ time constants).
    if (std::abs(t - T) < 0.5 * h) speed_before_timeout = speed;
    if (std::isnan(rest_s) && speed < eps) {
      rest_s = t;
      at_rest = s;
    }
  }
  std::printf("emulated Gen3 under the controller (latency %.1f ms ± %.1f ms, tau %.0f ms, timeout %.0f ms): moving at "
              "%.3f rad/s when the commands stopped, %.3f rad/s at the timeout, at rest (< 1e-6 rad/s) %.3f s after the "
              "last command (bound %.3f s)\n",
              1e3 * L, 1e3 * J, 1e3 * tau, 1e3 * T, speed_at_late, speed_before_timeout, rest_s, rest_bound_s);
  CHECK(speed_before_timeout > 0.5 * last_speed);
  REQUIRE(!std::isnan(rest_s));
  CHECK(rest_s <= rest_bound_s);
  CHECK(rest_s >= T + L - J);  // not at rest before the watchdog could act
  // And there it stays: what is left to travel is at most τ·ε.
  CHECK((s.q_left - at_rest.q_left).cwiseAbs().maxCoeff() <= tau * eps + 1e-12);
  CHECK((s.q_right - at_rest.q_right).cwiseAbs().maxCoeff() <= tau * eps + 1e-12);
  CHECK(std::max(s.qd_left.cwiseAbs().maxCoeff(), s.qd_right.cwiseAbs().maxCoeff()) < eps);
}
