// The dead-man FSM, the enabling device and the stop profile, driven by
// seeded random event sequences on a test clock (dead-man chatter, panic,
// heartbeat loss at every phase, reconnects during a stop, faults), with the
// safety invariants checked on every 1 ms tick against independent
// bookkeeping; the stop profile against finite differences and a brute-force
// search for the shortest synchronised stop.

#include <chrono>
#include <random>

#include <catch2/catch.hpp>

#include <duet/safety/dead_man_fsm.hpp>
#include <duet/safety/enabling_device.hpp>
#include <duet/safety/stop_profile.hpp>
#include <duet/time/clock.hpp>

#include "support/seed.hpp"

namespace {
using namespace std::chrono_literals;
using Clock = duet::TestClock;
using Fsm = duet::DeadManFsm<Clock>;
using duet::ArmState;
using duet::EnablePosition;
using Vector7 = Eigen::Matrix<double, 7, 1>;
const Vector7 kAccel = Vector7::Constant(8.6);     // [rad/s²], the Gen3's
const Vector7 kJerk = Vector7::Constant(200.0);    // [rad/s³]
const Vector7 kVelocity = (Vector7() << 1.3963, 1.3963, 1.3963, 1.3963, 1.2218, 1.2218, 1.2218).finished();
}  // namespace

TEST_CASE("Enabling device: hysteresis, panic, NaN", "[safety][dead-man]") {
  duet::EnablingDevice grip;
  CHECK(grip.update(0.5) == EnablePosition::released);  // below engage
  CHECK(grip.update(0.65) == EnablePosition::middle);
  CHECK(grip.update(0.45) == EnablePosition::middle);   // inside the band: no chatter
  CHECK(grip.update(0.39) == EnablePosition::released);
  CHECK(grip.update(0.62) == EnablePosition::middle);
  CHECK(grip.update(0.97) == EnablePosition::panic);
  CHECK(grip.update(0.90) == EnablePosition::panic);
  CHECK(grip.update(0.80) == EnablePosition::middle);
  CHECK(grip.update(std::nan("")) == EnablePosition::released);
  CHECK(grip.update(1.0) == EnablePosition::panic);      // straight from released to panic
}

TEST_CASE("Stop profile: synchronised, within limits, as short as the limits allow", "[safety][stop]") {
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    Vector7 v0, A, J;
    for (int i = 0; i < 7; ++i) {
      v0[i] = kVelocity[i] * u(rng);
      A[i] = 2.0 + 8.0 * std::abs(u(rng));
      J[i] = 20.0 + 400.0 * std::abs(u(rng));
    }
    if (trial % 10 == 0) v0.setZero();
    duet::StopProfile<7> stop(7);
    stop.start(v0, A, J);
    CAPTURE(trial, v0.transpose(), A.transpose(), J.transpose(), stop.duration());
    // Finite differences over a fine grid.
    const double h = 1e-5;
    Vector7 v_prev, v, a_prev = Vector7::Zero();
    stop.velocity(0.0, v_prev);
    CHECK(v_prev == v0);
    double worst_a = 0, worst_j = 0;
    for (double t = h; t <= stop.duration() + 2 * h; t += h) {
      stop.velocity(t, v);
      const Vector7 a = (v - v_prev) / h;
      for (int i = 0; i < 7; ++i) {
        CHECK(v[i] * v0[i] >= 0.0);                        // never reverses
        CHECK(std::abs(v[i]) <= std::abs(v_prev[i]) + 1e-15);  // only slows down
        if (A[i] > 0) worst_a = std::max(worst_a, std::abs(a[i]) / A[i]);
        if (t > 2 * h) worst_j = std::max(worst_j, std::abs(a[i] - a_prev[i]) / h / J[i]);
      }
      v_prev = v;
      a_prev = a;
    }
    CHECK(v.isZero());  // all joints at rest together at T
    CHECK(worst_a <= 1.0 + 1e-3);
    CHECK(worst_j <= 1.0 + 1e-2);
    if (v0.isZero()) continue;
    CHECK(std::max(worst_a, worst_j) > 0.95);  // some limit is used: no slack
    // No ramp share of the same shape stops faster.
    double best = std::numeric_limits<double>::infinity();
    for (double r = 0.001; r <= 0.5; r += 0.0005) {
      double T = 0;
      for (int i = 0; i < 7; ++i)
        T = std::max({T, std::abs(v0[i]) / (A[i] * (1 - r)), std::sqrt(std::abs(v0[i]) / (J[i] * r * (1 - r)))});
      best = std::min(best, T);
    }
    CHECK(stop.duration() <= best * (1 + 1e-6));
  }
}

TEST_CASE("Dead-man FSM: random event sequences keep every safety invariant", "[safety][dead-man][fsm]") {
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int activations = 0, safe_stops = 0, heartbeat_stops = 0, panics = 0;
  for (int run = 0; run < 300; ++run) {
    Fsm::Config config;
    config.reset_required_after_safe_stop = run % 3 == 0;
    Fsm fsm(config);
    duet::EnablingDevice grip;
    duet::StopProfile<7> stop(7);
    Clock::set(Clock::time_point(std::chrono::seconds(100)));
    Vector7 v = Vector7::Zero(), v_prev = Vector7::Zero();
    double stop_started = 0.0;      // seconds, since the run's start
    bool stopping = false;
    double grip_value = 0.0;
    bool link = true, heartbeats_flowing = true, robot_state = false;
    bool released_seen = false;     // the oracle's own latch bookkeeping
    std::optional<Clock::time_point> last_heartbeat;
    ArmState previous = ArmState::idle;
    for (int k = 0; k < 6000; ++k) {
      const double t = k * 1e-3;
      Clock::advance(1ms);
      const auto now = Clock::now();
      // Environment: robot state after a while, heartbeats with drop-outs,
      // link loss and reconnects, a grip that wanders, chatters and panics.
      if (k == 50 + run % 200) { robot_state = true; fsm.robot_state_received(); }
      if (u(rng) < 0.002) heartbeats_flowing = !heartbeats_flowing;
      if (u(rng) < 0.0005) link = !link;
      if (!link) fsm.link_lost();
      if (link && heartbeats_flowing && k % 11 == 0) { fsm.heartbeat(now); last_heartbeat = now; }
      const double r = u(rng);
      if (r < 0.002) grip_value = 0.0;
      else if (r < 0.004) grip_value = 0.7;
      else if (r < 0.0045) grip_value = 1.0;                          // panic squeeze
      else if (r < 0.02) grip_value += 0.3 * (u(rng) - 0.5);         // chatter
      if (u(rng) < 0.0003) grip_value = std::nan("");
      const EnablePosition position = grip.update(grip_value);
      fsm.enable_device(position);
      if (position == EnablePosition::released) released_seen = true;
      if (u(rng) < 0.0003) fsm.fault();                              // e.g. a NaN command
      if (config.reset_required_after_safe_stop && u(rng) < 0.002) fsm.reset();

      const bool at_rest = !stopping || stop.finished(t - stop_started);
      const auto transition = fsm.update(now, at_rest);
      const ArmState state = fsm.state();
      CAPTURE(run, k, to_string(previous), to_string(state));

      // ACTIVE only when every condition holds (checked from the oracle's side).
      if (state == ArmState::active && previous != ArmState::active) {
        ++activations;
        CHECK(position == EnablePosition::middle);
        CHECK(robot_state);
        CHECK(link);
        REQUIRE(last_heartbeat);
        CHECK(now - *last_heartbeat <= 100ms);
        CHECK(released_seen);
        REQUIRE(transition);
        CHECK(transition->reason == duet::TransitionReason::enabled);
        CHECK(transition->at == now);
      }
      // A stale heartbeat stops the arm within one tick of the deadline.
      if (previous == ArmState::active && last_heartbeat && now - *last_heartbeat > 100ms)
        CHECK(state != ArmState::active);
      if (previous == ArmState::active && state != ArmState::active) {
        released_seen = position == EnablePosition::released;
        if (state == ArmState::safe_stop) ++safe_stops;
        if (transition && transition->reason == duet::TransitionReason::heartbeat_timeout) ++heartbeat_stops;
        if (transition && transition->reason == duet::TransitionReason::panic) ++panics;
        stop.start(v, kAccel, kJerk);
        stop_started = t;
        stopping = true;
      }
      // A stop once started completes: SAFE-STOP holds until standstill.
      if (previous == ArmState::safe_stop && state != ArmState::safe_stop) CHECK(stop.finished(t - stop_started));

      // The arm: tracks a wandering command in ACTIVE, follows the stop otherwise.
      if (state == ArmState::active) {
        stopping = false;
        for (int i = 0; i < 7; ++i)
          v[i] = std::clamp(v[i] + (u(rng) - 0.5) * 8.0 * 1e-3, -kVelocity[i], kVelocity[i]);
      } else if (stopping) {
        stop.velocity(t - stop_started, v);
      } else {
        v.setZero();
      }
      // No motion outside ACTIVE but the stop itself: speeds only fall.
      if (state != ArmState::active)
        for (int i = 0; i < 7; ++i) CHECK(std::abs(v[i]) <= std::abs(v_prev[i]) + 1e-12);
      v_prev = v;
      previous = state;
    }
  }
  INFO(activations << " activations, " << safe_stops << " safe stops (" << heartbeat_stops
                   << " for the heartbeat, " << panics << " panics)");
  // The sequences must really exercise the machine.
  CHECK(activations > 300);
  CHECK(heartbeat_stops > 30);
  CHECK(panics > 30);
}

TEST_CASE("Dead-man FSM: the scripted cases", "[safety][dead-man][fsm]") {
  Clock::set(Clock::time_point(std::chrono::seconds(1)));
  Fsm fsm;
  auto tick = [&](std::chrono::milliseconds dt, bool at_rest = true) {
    Clock::advance(dt);
    return fsm.update(Clock::now(), at_rest);
  };
  fsm.heartbeat(Clock::now());
  fsm.enable_device(EnablePosition::released);
  fsm.enable_device(EnablePosition::middle);
  CHECK_FALSE(tick(1ms));  // no robot state yet: never start from zero angles
  fsm.robot_state_received();
  auto t = tick(1ms);
  REQUIRE(t);
  CHECK(t->to == ArmState::active);
  // Heartbeat at 1.000 s: still ACTIVE at 100 ms, SAFE-STOP on the first tick past it.
  CHECK_FALSE(tick(98ms));
  t = tick(1ms);
  REQUIRE(t);
  CHECK(t->reason == duet::TransitionReason::heartbeat_timeout);
  // Reconnect during the stop: it runs to standstill regardless.
  fsm.heartbeat(Clock::now());
  CHECK_FALSE(tick(1ms, false));
  CHECK(fsm.state() == ArmState::safe_stop);
  t = tick(1ms, true);
  REQUIRE(t);
  CHECK(t->to == ArmState::idle);
  // The grip is still in the middle: no re-enable without a full release.
  fsm.heartbeat(Clock::now());
  CHECK_FALSE(tick(1ms));
  fsm.enable_device(EnablePosition::released);
  fsm.enable_device(EnablePosition::middle);
  t = tick(1ms);
  REQUIRE(t);
  CHECK(t->to == ArmState::active);
  // Panic, then back to the middle: stays out.
  fsm.enable_device(EnablePosition::panic);
  t = tick(1ms);
  REQUIRE(t);
  CHECK(t->reason == duet::TransitionReason::panic);
  fsm.enable_device(EnablePosition::middle);
  fsm.heartbeat(Clock::now());
  tick(1ms);
  CHECK(fsm.state() == ArmState::idle);
  fsm.heartbeat(Clock::now());
  CHECK_FALSE(tick(1ms));
  CHECK(fsm.state() == ArmState::idle);
  CHECK(fsm.transition_count() == 6);
}

TEST_CASE("Dead-man FSM: with reset required, only a reset after the stop ends it", "[safety][dead-man][fsm]") {
  Clock::set(Clock::time_point(std::chrono::seconds(5)));
  Fsm::Config config;
  config.reset_required_after_safe_stop = true;
  Fsm fsm(config);
  auto tick = [&] {
    Clock::advance(1ms);
    fsm.heartbeat(Clock::now());
    return fsm.update(Clock::now(), true);
  };
  fsm.robot_state_received();
  fsm.enable_device(EnablePosition::released);
  fsm.enable_device(EnablePosition::middle);
  tick();
  REQUIRE(fsm.active());
  fsm.reset();  // given before anything went wrong: must not count
  fsm.fault();
  auto t = tick();
  REQUIRE(t);
  CHECK(t->reason == duet::TransitionReason::fault);
  for (int k = 0; k < 10; ++k) CHECK_FALSE(tick());  // at rest, link fine, but no reset yet
  fsm.reset();
  t = tick();
  REQUIRE(t);
  CHECK(t->to == ArmState::idle);
  CHECK(t->reason == duet::TransitionReason::stopped);
}
