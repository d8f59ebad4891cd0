// The dead-man FSM and the enabling device, driven by seeded random event
// sequences (grip chatter, jumps, NaN/inf, panic, heartbeats with skewed
// stamps, robot-state dropouts, link loss, faults, resets, clock jumps up to
// the ends of the clock's range) and compared on every update with an
// independent model of the three-position and category-1 rules. (The stop
// profile's tests are in test_stop_profile.cpp.)

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <optional>
#include <random>
#include <sstream>
#include <string_view>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/safety/dead_man_fsm.hpp>
#include <duet/safety/enabling_device.hpp>
#include <duet/time/clock.hpp>

#include "support/seed.hpp"
#include "support/test_clocks.hpp"

namespace {
using namespace std::chrono_literals;
using Clock = duet::TestClock;
using Fsm = duet::DeadManFsm<Clock>;
using duet::ArmState;
using duet::EnablePosition;
}  // namespace

TEST_CASE("Enabling device: hysteresis, panic, jumps, a non-finite grip is a fault", "[safety][dead-man]") {
  duet::EnablingDevice grip;
  CHECK(grip.update(0.3) == EnablePosition::released);  // below release: a real release
  CHECK(grip.update(0.5) == EnablePosition::released);  // below engage
  CHECK(grip.update(0.65) == EnablePosition::middle);
  CHECK(grip.update(0.45) == EnablePosition::middle);   // inside the band: no chatter
  CHECK(grip.update(0.39) == EnablePosition::released);
  CHECK(grip.update(0.62) == EnablePosition::middle);
  CHECK(grip.update(0.97) == EnablePosition::panic);
  CHECK(grip.update(0.90) == EnablePosition::panic);
  CHECK(grip.update(0.80) == EnablePosition::middle);
  CHECK(grip.update(std::nan("")) == EnablePosition::fault);  // not "released"
  CHECK(grip.update(0.5) == EnablePosition::middle);          // after a fault: released only below 0.4
  CHECK(grip.update(0.3) == EnablePosition::released);
  CHECK(grip.update(1.0) == EnablePosition::panic);           // straight from released to panic
  CHECK(grip.update(0.1) == EnablePosition::released);        // and straight back: a full release
  CHECK(grip.update(0.7) == EnablePosition::middle);
  CHECK(grip.update(std::numeric_limits<double>::infinity()) == EnablePosition::fault);  // a saturated squeeze
  CHECK(grip.update(-std::numeric_limits<double>::infinity()) == EnablePosition::fault);
  CHECK(grip.update(0.99) == EnablePosition::panic);
}

TEST_CASE("Enabling device: create() refuses non-finite and out-of-order thresholds", "[safety][dead-man][config]") {
  using Config = duet::EnablingDevice::Config;
  CHECK(duet::EnablingDevice::create(Config{}).has_value());
  const auto refused = [](Config c, const char* field) {
    const auto device = duet::EnablingDevice::create(c);
    REQUIRE_FALSE(device.has_value());
    CHECK(std::string_view(device.error().argument) == field);
  };
  Config c;
  c.middle_engage = std::nan("");
  refused(c, "middle_engage");
  c = Config{};
  c.panic_engage = std::numeric_limits<double>::infinity();
  refused(c, "panic_engage");
  c = Config{};
  c.middle_release = 0.0;  // released could never be reached
  refused(c, "middle_release");
  c = Config{};
  c.middle_engage = 0.3;  // below middle_release: no hysteresis
  refused(c, "middle_engage");
  c = Config{};
  c.panic_release = 0.5;  // below middle_engage
  refused(c, "panic_release");
  c = Config{};
  c.panic_engage = 0.8;  // below panic_release
  refused(c, "panic_engage");
  c = Config{};
  c.panic_engage = 1.0;  // a grip cannot exceed 1: panic unreachable
  refused(c, "panic_engage");
}

namespace {

// ---------------------------------------------------------------------------
// An independent model of the dead-man rules, written from the three-position
// enabling-device rule and the category-1 stop rule (DESIGN.md "Safety
// semantics", as documented in dead_man_fsm.hpp), not from the
// implementation: the latch is a comparison of event sequence numbers (a
// release must come after the last enabling and after the last de-arming
// event), the device a table of grip zones, time exact 128-bit arithmetic.
// Enabling is an operator action: every update at which an enabling
// condition (link, fresh heartbeat, fresh robot state) does not hold, or was
// lost since the previous update (a silence between two arrivals longer than
// its limit), is a de-arming event, so the operator must release fully after
// it; a device released at that moment counts as released after it.
// ---------------------------------------------------------------------------
__extension__ typedef __int128 i128;  // exact, overflow-free time arithmetic for the model
constexpr i128 kMs = 1'000'000;  // [ns]

Clock::time_point to_time(i128 ns) {
  const i128 lo = std::numeric_limits<std::int64_t>::min(), hi = std::numeric_limits<std::int64_t>::max();
  return Clock::time_point(Clock::duration(static_cast<std::int64_t>(std::clamp(ns, lo, hi))));
}
i128 ns_of(Clock::time_point t) { return t.time_since_epoch().count(); }

/// The grip as a three-position device: five zones, hysteresis in the two bands.
EnablePosition model_position(double g, EnablePosition previous) {
  const duet::EnablingDevice::Config c;  // the defaults the test uses
  if (!std::isfinite(g)) return EnablePosition::fault;
  if (g < c.middle_release) return EnablePosition::released;
  if (g > c.panic_engage) return EnablePosition::panic;
  if (g > c.middle_engage && g < c.panic_release) return EnablePosition::middle;
  if (g <= c.middle_engage) return previous == EnablePosition::released ? EnablePosition::released : EnablePosition::middle;
  return previous == EnablePosition::panic ? EnablePosition::panic : EnablePosition::middle;  // upper band
}

struct Model {
  i128 timeout, robot_age, ahead, delay;
  bool reset_required;
  ArmState state = ArmState::idle;
  EnablePosition position = EnablePosition::fault;  // the device's memory: unknown before the first reading
  std::int64_t seq = 0, last_release = -1, last_dearm = 0, last_enable = 0;
  bool fault_latched = false, link_up = false, reset_since_stop = false;
  // Times of the last accepted heartbeat and robot state (ever_* false: none yet).
  bool ever_heartbeat = false, ever_robot_state = false;
  i128 heartbeat_at = 0, robot_state_at = 0;
  bool ev_release = false, ev_panic = false, ev_device_fault = false, ev_fault = false, ev_link_lost = false;
  bool ev_heartbeat_gap = false, ev_robot_state_gap = false;  // a silence longer than the limit between two arrivals

  bool armed() const { return last_release > std::max(last_dearm, last_enable); }
  static bool fresh(bool ever, i128 at, i128 now, i128 limit) { return ever && at <= now && now - at <= limit; }
  void device(EnablePosition p) {
    ++seq;
    position = p;
    if (p == EnablePosition::released) { last_release = seq; ev_release = true; }
    if (p == EnablePosition::panic) { last_dearm = seq; ev_panic = true; }
    if (p == EnablePosition::fault) { last_dearm = seq; ev_device_fault = true; }
  }
  void fault() { last_dearm = ++seq; fault_latched = true; ev_fault = true; }
  void link_lost() { last_dearm = ++seq; link_up = false; ev_link_lost = true; }
  void robot_state(i128 received) {
    if (ever_robot_state && !(robot_state_at <= received && received - robot_state_at <= robot_age)) ev_robot_state_gap = true;
    robot_state_at = received;
    ever_robot_state = true;
  }
  duet::HeartbeatStatus heartbeat(i128 received, i128 stamp) {
    if (stamp - received > ahead) return duet::HeartbeatStatus::rejected_stamp_ahead;
    if (received - stamp > delay) return duet::HeartbeatStatus::rejected_stamp_stale;
    if (ever_heartbeat && !(heartbeat_at <= received && received - heartbeat_at <= timeout)) ev_heartbeat_gap = true;
    heartbeat_at = received;
    ever_heartbeat = true;
    link_up = true;
    return duet::HeartbeatStatus::accepted;
  }
  /// The stop reasons that hold now (any of them may be reported).
  std::vector<duet::TransitionReason> stop_reasons(i128 now) const {
    using R = duet::TransitionReason;
    std::vector<R> out;
    if (fault_latched || ev_fault) out.push_back(R::fault);
    if (position == EnablePosition::fault || ev_device_fault) out.push_back(R::enabling_device_fault);
    if (!link_up || ev_link_lost) out.push_back(R::link_lost);
    if (!fresh(ever_heartbeat, heartbeat_at, now, timeout) || ev_heartbeat_gap) out.push_back(R::heartbeat_timeout);
    if (!fresh(ever_robot_state, robot_state_at, now, robot_age) || ev_robot_state_gap) out.push_back(R::robot_state_stale);
    if (position == EnablePosition::panic || ev_panic) out.push_back(R::panic);
    return out;
  }
  bool may_enable(i128 now) const {
    return position == EnablePosition::middle && armed() && !fault_latched && link_up &&
           fresh(ever_heartbeat, heartbeat_at, now, timeout) && fresh(ever_robot_state, robot_state_at, now, robot_age);
  }
  bool may_leave_stop(i128 now, bool at_standstill) const {
    return at_standstill && link_up && fresh(ever_heartbeat, heartbeat_at, now, timeout) && (!reset_required || reset_since_stop);
  }
  /// The next state; `stop_set` gets the reasons a SAFE-STOP may carry.
  ArmState next(i128 now, bool at_standstill, std::vector<duet::TransitionReason>& stop_set) {
    ArmState to = state;
    stop_set.clear();
    const bool conditions_hold = link_up && !ev_link_lost && fresh(ever_heartbeat, heartbeat_at, now, timeout) &&
                                 fresh(ever_robot_state, robot_state_at, now, robot_age) && !ev_heartbeat_gap &&
                                 !ev_robot_state_gap;
    if (!conditions_hold) {
      last_dearm = ++seq;
      if (position == EnablePosition::released) last_release = ++seq;
    }
    if (state == ArmState::active) {
      stop_set = stop_reasons(now);
      if (!stop_set.empty()) {
        to = ArmState::safe_stop;
        last_dearm = ++seq;                                          // a stop de-arms ...
        if (position == EnablePosition::released) last_release = ++seq;  // ... unless released now
        reset_since_stop = false;
      } else if (position == EnablePosition::released || ev_release) {
        to = ArmState::idle;
      }
    } else if (state == ArmState::safe_stop) {
      if (may_leave_stop(now, at_standstill)) to = ArmState::idle;
    } else if (may_enable(now)) {
      to = ArmState::active;
      last_enable = ++seq;
    }
    ev_release = ev_panic = ev_device_fault = ev_fault = ev_link_lost = false;
    ev_heartbeat_gap = ev_robot_state_gap = false;
    state = to;
    return to;
  }
};

}  // namespace

TEST_CASE("Dead-man FSM: seeded random event sequences agree with an independent model of the rules",
          "[safety][dead-man][fsm]") {
  using R = duet::TransitionReason;
  using W = duet::NotEnabledReason;
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const auto ms_between = [&](double lo, double hi) { return static_cast<i128>((lo + (hi - lo) * u(rng)) * 1e6); };
  std::map<R, int> reasons;
  std::map<W, int> refusals;
  int activations = 0, rejected_beats = 0, steps = 0, disagreements = 0;
  std::vector<R> stop_set;
  for (int run = 0; run < 500; ++run) {
    Fsm::Config config;
    const int timeouts_ms[] = {50, 100, 200};
    config.heartbeat_timeout = std::chrono::milliseconds(timeouts_ms[run % 3]);
    config.max_robot_state_age = std::chrono::milliseconds(20 + run % 40);
    config.max_stamp_ahead = std::chrono::milliseconds(run % 4 == 0 ? 0 : 10);
    config.max_heartbeat_delay = std::chrono::milliseconds(std::min(100, timeouts_ms[run % 3]));  // ≤ the timeout
    config.reset_required_after_safe_stop = run % 5 == 0;
    auto created = Fsm::create(config);
    REQUIRE(created);
    Fsm fsm = *created;
    Model model{ns_of(Clock::time_point(config.heartbeat_timeout)), ns_of(Clock::time_point(config.max_robot_state_age)),
                ns_of(Clock::time_point(config.max_stamp_ahead)), ns_of(Clock::time_point(config.max_heartbeat_delay)),
                config.reset_required_after_safe_stop};
    duet::EnablingDevice grip;
    // Time: mostly an ordinary epoch, sometimes next to either end of the clock's range.
    i128 t = run % 8 == 0 ? i128(std::numeric_limits<std::int64_t>::max()) - 2000 * kMs
           : run % 8 == 1 ? i128(std::numeric_limits<std::int64_t>::min()) + 1000 * kMs
                          : static_cast<i128>(u(rng) * 1e18);
    double g = 0.0;
    bool link = true, beats = true, robot = u(rng) < 0.8;
    i128 stop_until = t;  // the modelled arm is at rest from then on
    ArmState before = ArmState::idle, expected = ArmState::idle;
    int k = 0;
    // Catch's assertions are slow at millions of steps: test, and report only a disagreement.
    const auto expect = [&](bool ok, const char* what) {
      if (ok) return;
      FAIL_CHECK("run " << run << ", step " << k << ": " << what << " (before " << to_string(before) << ", model "
                        << to_string(expected) << ", fsm " << to_string(fsm.state()) << ", why "
                        << to_string(fsm.why_not_enabled()) << ")");
      REQUIRE(++disagreements < 20);
    };
    for (k = 0; k < 6000; ++k, ++steps) {
      // The local clock: 1 ms ticks, some forward jumps, a few backwards, rare jumps of ~146 years.
      const double jump = u(rng);
      if (jump < 0.0015) t += ms_between(100, 2000);
      else if (jump < 0.0025) t -= ms_between(1, 200);
      else if (jump < 0.0027) t += i128(4'600'000'000'000'000'000);
      else t += kMs;
      t = ns_of(to_time(t));  // the clock saturates at its ends
      const Clock::time_point now = to_time(t);

      if (u(rng) < 0.003) robot = !robot;
      if (robot && u(rng) < 0.8) {
        const i128 at = u(rng) < 0.001 ? i128(std::numeric_limits<std::int64_t>::min()) : t;
        fsm.robot_state_received(to_time(at));
        model.robot_state(ns_of(to_time(at)));
      }
      if (u(rng) < 0.001) {
        link = !link;
        if (!link) { fsm.link_lost(); model.link_lost(); }
      }
      if (!link && u(rng) < 0.01) { fsm.link_lost(); model.link_lost(); }
      if (u(rng) < 0.002) beats = !beats;
      if (link && beats && k % 11 == 0) {
        const i128 received = ns_of(to_time(t - ms_between(0, 1)));
        const double s = u(rng);
        i128 stamp = received + ms_between(-5, 5);                       // honest, small skew
        if (s < 0.04) stamp = received + i128(60'000) * kMs;             // 60 s ahead
        else if (s < 0.07) stamp = received - i128(1000) * kMs;          // delivered 1 s late
        else if (s < 0.12) stamp = received + ms_between(-150, 150);     // around the tolerances
        else if (s < 0.13) stamp = u(rng) < 0.5 ? i128(std::numeric_limits<std::int64_t>::min())
                                                : i128(std::numeric_limits<std::int64_t>::max());
        const bool unstamped = u(rng) < 0.1;
        if (unstamped) stamp = received;
        stamp = ns_of(to_time(stamp));
        const auto status = unstamped ? fsm.heartbeat(to_time(received))
                                      : fsm.heartbeat({.received_at = to_time(received), .stamp = to_time(stamp)});
        expect(status == model.heartbeat(received, stamp), "heartbeat status");
        rejected_beats += status != duet::HeartbeatStatus::accepted;
      }
      // The grip: holds, chatters, jumps anywhere, panics, reads NaN or ±inf;
      // sometimes two samples arrive between two updates.
      for (int sample = 0; sample < (u(rng) < 0.01 ? 2 : 1); ++sample) {
        const double r = u(rng);
        if (r < 0.002) g = 0.0;
        else if (r < 0.004) g = 0.7;
        else if (r < 0.0045) g = 1.0;
        else if (r < 0.02) g += 0.3 * (u(rng) - 0.5);
        else if (r < 0.024) g = -0.2 + 1.4 * u(rng);
        else if (r < 0.0243) g = std::nan("");
        else if (r < 0.0245) g = std::numeric_limits<double>::infinity();
        else if (r < 0.0246) g = -std::numeric_limits<double>::infinity();
        const EnablePosition position = grip.update(g);
        expect(position == model_position(g, model.position), "device position");
        fsm.enable_device(position);
        model.device(position);
        if (!std::isfinite(g)) g = 0.5;
      }
      if (u(rng) < 0.0008) { fsm.fault(); model.fault(); }
      if (u(rng) < 0.003) { fsm.clear_fault(); model.fault_latched = false; }
      if (u(rng) < 0.003) { fsm.reset(); model.reset_since_stop = true; }

      const bool at_standstill = t >= stop_until;
      before = fsm.state();
      expected = model.next(t, at_standstill, stop_set);
      const auto transition = fsm.update(now, at_standstill);
      expect(fsm.state() == expected, "state");
      expect(transition.has_value() == (expected != before), "a transition exactly when the state changes");
      if (transition) {
        expect(transition->from == before && transition->to == expected && transition->at == now, "transition record");
        ++reasons[transition->reason];
        if (expected == ArmState::safe_stop)
          expect(std::find(stop_set.begin(), stop_set.end(), transition->reason) != stop_set.end(), "stop reason holds");
        if (before == ArmState::active && expected == ArmState::idle) expect(transition->reason == R::released, "released");
        if (expected == ArmState::active) { expect(transition->reason == R::enabled, "enabled"); ++activations; }
        if (before == ArmState::safe_stop) expect(transition->reason == R::stopped, "stopped");
        if (before == ArmState::active) stop_until = t + ms_between(0, 300);  // the arm brakes for a while
      }
      // The refusal names a reason that really holds.
      const W why = fsm.why_not_enabled();
      ++refusals[why];
      const bool hb = Model::fresh(model.ever_heartbeat, model.heartbeat_at, t, model.timeout);
      const bool rs = Model::fresh(model.ever_robot_state, model.robot_state_at, t, model.robot_age);
      switch (why) {
        case W::none: expect(expected == ArmState::active || (transition && transition->reason == R::stopped), "why_not_enabled: none"); break;
        case W::not_updated: expect(false, "why_not_enabled: not_updated after an update"); break;
        case W::stopping: expect(expected == ArmState::safe_stop && (!at_standstill || (transition && transition->to == ArmState::safe_stop)), "why_not_enabled: stopping"); break;
        case W::link_down: expect(expected != ArmState::active && (!model.link_up || !hb), "why_not_enabled: link_down"); break;
        case W::reset_required: expect(expected == ArmState::safe_stop && model.reset_required && !model.reset_since_stop, "why_not_enabled: reset_required"); break;
        case W::fault: expect(model.fault_latched, "why_not_enabled: fault"); break;
        case W::enabling_device_fault: expect(model.position == EnablePosition::fault, "why_not_enabled: enabling_device_fault"); break;
        case W::device_released: expect(model.position == EnablePosition::released, "why_not_enabled: device_released"); break;
        case W::device_panic: expect(model.position == EnablePosition::panic, "why_not_enabled: device_panic"); break;
        case W::not_rearmed: expect(!(model.armed()), "why_not_enabled: not_rearmed"); break;
        case W::engaging: expect(false, "why_not_enabled: engaging, with no engage_hold configured"); break;
        case W::no_heartbeat: expect(!model.ever_heartbeat, "why_not_enabled: no_heartbeat"); break;
        case W::heartbeat_stale: expect(!(hb), "why_not_enabled: heartbeat_stale"); break;
        case W::no_robot_state: expect(!model.ever_robot_state, "why_not_enabled: no_robot_state"); break;
        case W::robot_state_stale: expect(!(rs), "why_not_enabled: robot_state_stale"); break;
      }
      if (expected == ArmState::idle && why == W::none) expect(model.may_enable(t), "none: nothing blocks");
    }
  }
  std::ostringstream counts;
  for (const auto& [reason, n] : reasons) counts << to_string(reason) << ": " << n << "; ";
  for (const auto& [why, n] : refusals) counts << to_string(why) << ": " << n << "; ";
  INFO(counts.str());
  INFO(steps << " steps, " << activations << " activations, " << rejected_beats << " rejected heartbeats");
  // The sequences must really exercise the machine: every reason, many times.
  CHECK(activations > 600);
  for (R r : {R::released, R::panic, R::heartbeat_timeout, R::link_lost, R::fault, R::enabling_device_fault,
              R::robot_state_stale, R::stopped})
    CHECK(reasons[r] >= 10);
  for (W w : {W::stopping, W::fault, W::not_rearmed, W::device_panic, W::heartbeat_stale, W::robot_state_stale,
              W::reset_required, W::link_down})
    CHECK(refusals[w] >= 10);
}

namespace {
/// A machine with a fresh robot state and heartbeat at `now`, the device released (armed).
struct Rig {
  Fsm fsm;
  Clock::time_point now = Clock::time_point(std::chrono::seconds(1));
  explicit Rig(Fsm machine = Fsm()) : fsm(machine) {
    fsm.robot_state_received(now);
    fsm.heartbeat(now);
    fsm.enable_device(EnablePosition::released);
  }
  /// One 1 ms tick with fresh inputs (unless told otherwise).
  std::optional<duet::Transition<Clock>> tick(bool at_rest = true, bool fresh = true) {
    now += 1ms;
    if (fresh) {
      fsm.robot_state_received(now);
      fsm.heartbeat(now);
    }
    return fsm.update(now, at_rest);
  }
};
}  // namespace

TEST_CASE("Dead-man FSM: the panic latch holds from IDLE, and a non-finite grip never re-arms", "[safety][dead-man][fsm]") {
  {  // released → panic → middle from IDLE, through the real device: never ACTIVE
    Rig rig;
    duet::EnablingDevice grip;
    for (double g : {0.0, 0.99, 0.7, 0.7, 0.7}) {
      rig.fsm.enable_device(grip.update(g));
      (void)rig.tick();
      CHECK(rig.fsm.state() == ArmState::idle);
    }
    CHECK(rig.fsm.why_not_enabled() == duet::NotEnabledReason::not_rearmed);
    rig.fsm.enable_device(grip.update(0.1));  // a full release re-arms
    rig.fsm.enable_device(grip.update(0.7));
    (void)rig.tick();
    CHECK(rig.fsm.state() == ArmState::active);
  }
  {  // panic, then NaN or +inf, then middle: still latched (NaN is not a release)
    for (double bad : {std::nan(""), std::numeric_limits<double>::infinity()}) {
      Rig rig;
      duet::EnablingDevice grip;
      for (double g : {0.0, 0.99, bad, 0.7, 0.7}) {
        rig.fsm.enable_device(grip.update(g));
        (void)rig.tick();
        CHECK(rig.fsm.state() == ArmState::idle);
      }
    }
  }
  {  // while ACTIVE, a NaN grip stops with its own reason
    Rig rig;
    rig.fsm.enable_device(EnablePosition::middle);
    (void)rig.tick();
    REQUIRE(rig.fsm.active());
    duet::EnablingDevice grip;
    rig.fsm.enable_device(grip.update(std::numeric_limits<double>::infinity()));
    const auto t = rig.tick();
    REQUIRE(t);
    CHECK(t->reason == duet::TransitionReason::enabling_device_fault);
  }
  {  // a panic between two updates is acted on even if the grip is back in the middle
    Rig rig;
    rig.fsm.enable_device(EnablePosition::middle);
    (void)rig.tick();
    REQUIRE(rig.fsm.active());
    rig.fsm.enable_device(EnablePosition::panic);
    rig.fsm.enable_device(EnablePosition::middle);
    const auto t = rig.tick();
    REQUIRE(t);
    CHECK(t->reason == duet::TransitionReason::panic);
  }
}

TEST_CASE("Dead-man FSM: a fault blocks ACTIVE in every state until clear_fault(), with its reason", "[safety][dead-man][fsm]") {
  Rig rig;
  (void)rig.tick();
  rig.fsm.fault();  // in IDLE
  rig.fsm.enable_device(EnablePosition::middle);
  CHECK_FALSE(rig.tick());
  CHECK(rig.fsm.state() == ArmState::idle);
  CHECK(rig.fsm.why_not_enabled() == duet::NotEnabledReason::fault);
  for (int k = 0; k < 100; ++k) CHECK_FALSE(rig.tick());  // not forgotten
  rig.fsm.clear_fault();
  CHECK_FALSE(rig.tick());  // the fault de-armed the device: a release first
  CHECK(rig.fsm.why_not_enabled() == duet::NotEnabledReason::not_rearmed);
  rig.fsm.enable_device(EnablePosition::released);
  rig.fsm.enable_device(EnablePosition::middle);
  auto t = rig.tick();
  REQUIRE(t);
  CHECK(t->to == ArmState::active);
  CHECK(rig.fsm.why_not_enabled() == duet::NotEnabledReason::none);
  // In ACTIVE: a fault raised and cleared between two updates still stops.
  rig.fsm.fault();
  rig.fsm.clear_fault();
  t = rig.tick();
  REQUIRE(t);
  CHECK(t->reason == duet::TransitionReason::fault);
  // In SAFE-STOP: the stop ends at standstill, the latched fault still blocks.
  rig.fsm.fault();
  t = rig.tick();
  REQUIRE(t);
  CHECK(t->reason == duet::TransitionReason::stopped);
  rig.fsm.enable_device(EnablePosition::released);
  rig.fsm.enable_device(EnablePosition::middle);
  CHECK_FALSE(rig.tick());
  CHECK(rig.fsm.why_not_enabled() == duet::NotEnabledReason::fault);
  CHECK(rig.fsm.fault_latched());
  rig.fsm.clear_fault();
  t = rig.tick();
  REQUIRE(t);
  CHECK(t->to == ArmState::active);
}

TEST_CASE("Dead-man FSM: freshness by local receive time, bad stamps are rejected and lock nothing out, no overflow",
          "[safety][dead-man][fsm]") {
  using duet::HeartbeatStatus;
  {  // stamped 1000 ms, received at t = 0, then silence: stale at 1000 ms
    Fsm fsm;
    const auto t0 = Clock::time_point(0ms);
    fsm.robot_state_received(t0 + 1000ms);
    CHECK(fsm.heartbeat({.received_at = t0, .stamp = t0 + 1000ms}) == HeartbeatStatus::rejected_stamp_ahead);
    CHECK(fsm.heartbeat({.received_at = t0, .stamp = t0 + 5ms}) == HeartbeatStatus::accepted);  // within 10 ms
    fsm.enable_device(EnablePosition::released);
    fsm.enable_device(EnablePosition::middle);
    CHECK_FALSE(fsm.update(t0 + 1000ms, true));
    CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::heartbeat_stale);
  }
  {  // a stamp 60 s ahead is refused and does not block honest heartbeats after it
    Rig rig;
    CHECK(rig.fsm.heartbeat({.received_at = rig.now, .stamp = rig.now + 60s}) == HeartbeatStatus::rejected_stamp_ahead);
    rig.fsm.enable_device(EnablePosition::middle);
    const auto t = rig.tick();
    REQUIRE(t);
    CHECK(t->to == ArmState::active);
    // While ACTIVE, only bogus heartbeats: they are no sign of life.
    for (int k = 0; k < 150; ++k) {
      rig.now += 1ms;
      rig.fsm.robot_state_received(rig.now);
      CHECK(rig.fsm.heartbeat({.received_at = rig.now, .stamp = rig.now + 60s}) == HeartbeatStatus::rejected_stamp_ahead);
      CHECK(rig.fsm.heartbeat({.received_at = rig.now, .stamp = rig.now - 5s}) == HeartbeatStatus::rejected_stamp_stale);
      (void)rig.fsm.update(rig.now, true);
    }
    REQUIRE(rig.fsm.last_transition());
    CHECK(rig.fsm.last_transition()->reason == duet::TransitionReason::heartbeat_timeout);
  }
  {  // heartbeat(time_point::min()) then update(+4.6e18 ns): stale, not fresh by overflow
    Fsm fsm;
    const auto late = Clock::time_point(std::chrono::nanoseconds(4'600'000'000'000'000'000));
    fsm.robot_state_received(late);
    CHECK(fsm.heartbeat(Clock::time_point::min()) == HeartbeatStatus::accepted);
    fsm.enable_device(EnablePosition::released);
    fsm.enable_device(EnablePosition::middle);
    CHECK_FALSE(fsm.update(late, true));
    CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::heartbeat_stale);
    CHECK_FALSE(fsm.update(Clock::time_point::max(), true));
    // Stamps at the ends of the range are refused without overflow.
    CHECK(fsm.heartbeat({.received_at = Clock::time_point::min(), .stamp = Clock::time_point::max()}) ==
          HeartbeatStatus::rejected_stamp_ahead);
    CHECK(fsm.heartbeat({.received_at = Clock::time_point::max(), .stamp = Clock::time_point::min()}) ==
          HeartbeatStatus::rejected_stamp_stale);
  }
  {  // a receive time from the future is not fresh (a clock that went back)
    Rig rig;
    rig.fsm.enable_device(EnablePosition::middle);
    rig.fsm.heartbeat(rig.now + 10s);
    CHECK_FALSE(rig.fsm.update(rig.now + 1ms, true));
  }
}

TEST_CASE("Dead-man FSM: enabling needs a fresh robot state, a stream that stops ends in SAFE-STOP", "[safety][dead-man][fsm]") {
  Fsm fsm;
  auto now = Clock::time_point(std::chrono::seconds(10));
  fsm.robot_state_received(now - 51ms);  // older than the default 50 ms
  fsm.heartbeat(now);
  fsm.enable_device(EnablePosition::released);
  fsm.enable_device(EnablePosition::middle);
  CHECK_FALSE(fsm.update(now, true));
  CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::robot_state_stale);
  fsm.robot_state_received(now);
  CHECK_FALSE(fsm.update(now, true));  // the stale state de-armed: the robot state coming back is no operator action
  CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::not_rearmed);
  fsm.enable_device(EnablePosition::released);
  fsm.enable_device(EnablePosition::middle);
  REQUIRE(fsm.update(now, true));
  REQUIRE(fsm.active());
  // The robot-state stream stops while heartbeats go on: SAFE-STOP at 50 ms + 1 tick.
  const auto last_state = now;
  std::optional<duet::Transition<Clock>> t;
  while (!t) {
    now += 1ms;
    fsm.heartbeat(now);
    t = fsm.update(now, true);
  }
  CHECK(t->to == ArmState::safe_stop);
  CHECK(t->reason == duet::TransitionReason::robot_state_stale);
  CHECK(now - last_state == 51ms);
}

TEST_CASE("Dead-man FSM: create() refuses non-positive timeouts", "[safety][dead-man][fsm][config]") {
  CHECK(Fsm::create(Fsm::Config{}).has_value());
  const auto refused = [](Fsm::Config c, const char* field) {
    const auto fsm = Fsm::create(c);
    REQUIRE_FALSE(fsm.has_value());
    CHECK(std::string_view(fsm.error().argument) == field);
  };
  Fsm::Config c;
  c.heartbeat_timeout = 0ms;
  refused(c, "heartbeat_timeout");
  c = Fsm::Config{};
  c.heartbeat_timeout = -1ms;
  refused(c, "heartbeat_timeout");
  c = Fsm::Config{};
  c.max_robot_state_age = 0ms;
  refused(c, "max_robot_state_age");
  c = Fsm::Config{};
  c.max_stamp_ahead = -1ms;
  refused(c, "max_stamp_ahead");
  c = Fsm::Config{};
  c.max_heartbeat_delay = Fsm::duration::min();
  refused(c, "max_heartbeat_delay");
  c = Fsm::Config{};
  c.max_stamp_ahead = 0ms;  // zero tolerance is allowed
  CHECK(Fsm::create(c).has_value());
}

TEST_CASE("Dead-man FSM: the scripted cases", "[safety][dead-man][fsm]") {
  auto now = Clock::time_point(std::chrono::seconds(1));
  Fsm fsm;
  auto tick = [&](std::chrono::milliseconds dt, bool at_rest = true) {
    for (auto k = 1ms; k <= dt; k += 1ms) fsm.robot_state_received(now + k);  // the robot streams at 1 kHz
    now += dt;
    return fsm.update(now, at_rest);
  };
  fsm.heartbeat(now);
  fsm.enable_device(EnablePosition::released);
  fsm.enable_device(EnablePosition::middle);
  CHECK_FALSE(fsm.update(now, true));  // no robot state yet: never start from zero angles
  CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::no_robot_state);
  CHECK_FALSE(tick(1ms));  // the robot state arrived: not enough, the operator enables after it
  CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::not_rearmed);
  fsm.enable_device(EnablePosition::released);
  fsm.enable_device(EnablePosition::middle);
  auto t = tick(1ms);
  REQUIRE(t);
  CHECK(t->to == ArmState::active);
  // Heartbeat at 1.000 s: still ACTIVE at 100 ms, SAFE-STOP on the first tick past it.
  CHECK_FALSE(tick(98ms));  // 1.100 s
  t = tick(1ms);
  REQUIRE(t);
  CHECK(t->reason == duet::TransitionReason::heartbeat_timeout);
  // Reconnect during the stop: it runs to standstill regardless.
  fsm.heartbeat(now);
  CHECK_FALSE(tick(1ms, false));
  CHECK(fsm.state() == ArmState::safe_stop);
  CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::stopping);
  t = tick(1ms, true);
  REQUIRE(t);
  CHECK(t->to == ArmState::idle);
  // The grip is still in the middle: no re-enable without a full release.
  fsm.heartbeat(now);
  CHECK_FALSE(tick(1ms));
  CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::not_rearmed);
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
  fsm.heartbeat(now);
  (void)tick(1ms);
  CHECK(fsm.state() == ArmState::idle);
  fsm.heartbeat(now);
  CHECK_FALSE(tick(1ms));
  CHECK(fsm.state() == ArmState::idle);
  CHECK(fsm.transition_count() == 6);
  // A link loss de-arms too: the link coming back while the grip is held does not enable.
  fsm.enable_device(EnablePosition::released);
  fsm.link_lost();
  fsm.enable_device(EnablePosition::middle);
  fsm.heartbeat(now);
  CHECK_FALSE(tick(1ms));
  CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::not_rearmed);
}

TEST_CASE("Dead-man FSM: with reset required, only a reset after the stop ends it", "[safety][dead-man][fsm]") {
  Fsm::Config config;
  config.reset_required_after_safe_stop = true;
  auto created = Fsm::create(config);
  REQUIRE(created);
  Rig rig(*created);
  rig.fsm.enable_device(EnablePosition::middle);
  (void)rig.tick();
  REQUIRE(rig.fsm.active());
  rig.fsm.reset();  // given before anything went wrong: must not count
  rig.fsm.fault();
  auto t = rig.tick();
  REQUIRE(t);
  CHECK(t->reason == duet::TransitionReason::fault);
  for (int k = 0; k < 10; ++k) CHECK_FALSE(rig.tick());  // at rest, link fine, but no reset yet
  CHECK(rig.fsm.why_not_enabled() == duet::NotEnabledReason::reset_required);
  rig.fsm.reset();
  t = rig.tick();
  REQUIRE(t);
  CHECK(t->to == ArmState::idle);
  CHECK(t->reason == duet::TransitionReason::stopped);
}

// ---------------------------------------------------------------------------
// Regressions from the hostile review (review_fsm.md D2, D3, D5–D9).
// ---------------------------------------------------------------------------

TEST_CASE("Dead-man FSM: a silent link or a robot-state dropout in IDLE de-arms, resuming never enables alone",
          "[safety][dead-man][fsm]") {
  // Enabling is an operator action: after any loss of the enabling conditions
  // the operator must release fully before the arm may enable again.
  {  // the link dies silently (only the heartbeat timeout shows it) while the grip goes to middle
    Fsm fsm;
    const auto t0 = Clock::time_point(1s);
    fsm.heartbeat(t0);
    fsm.robot_state_received(t0);
    fsm.enable_device(EnablePosition::released);
    CHECK_FALSE(fsm.update(t0, true));
    fsm.robot_state_received(t0 + 1s);
    fsm.enable_device(EnablePosition::middle);
    CHECK_FALSE(fsm.update(t0 + 1s, true));  // heartbeat stale
    fsm.heartbeat(t0 + 10s);
    fsm.robot_state_received(t0 + 10s);
    CHECK_FALSE(fsm.update(t0 + 10s, true));  // heartbeats resume, no operator action
    CHECK(fsm.state() == ArmState::idle);
    fsm.enable_device(EnablePosition::released);
    fsm.enable_device(EnablePosition::middle);
    fsm.heartbeat(t0 + 10s + 1ms);
    fsm.robot_state_received(t0 + 10s + 1ms);
    const auto t = fsm.update(t0 + 10s + 1ms, true);  // a full release: now it may enable
    REQUIRE(t);
    CHECK(t->to == ArmState::active);
  }
  {  // the robot-state stream stops for 10 s while the grip is held in the middle
    Fsm fsm;
    const auto t0 = Clock::time_point(1s);
    fsm.heartbeat(t0);
    fsm.robot_state_received(t0);
    fsm.enable_device(EnablePosition::released);
    (void)fsm.update(t0, true);
    bool enabled = false;
    for (auto t = t0 + 10ms; t <= t0 + 10s; t += 10ms) {
      fsm.heartbeat(t);
      if (t == t0 + 200ms) fsm.enable_device(EnablePosition::middle);
      enabled |= fsm.update(t, true).has_value();
    }
    CHECK_FALSE(enabled);
    const auto t1 = t0 + 10s + 10ms;
    fsm.heartbeat(t1);
    fsm.robot_state_received(t1);
    CHECK_FALSE(fsm.update(t1, true));  // robot state back: still no operator action
    CHECK(fsm.state() == ArmState::idle);
  }
}

TEST_CASE("Dead-man FSM: a heartbeat silence between two updates is seen (stalled control loop)", "[safety][dead-man][fsm]") {
  Fsm fsm;
  const auto t0 = Clock::time_point(1s);
  fsm.heartbeat(t0);
  fsm.robot_state_received(t0);
  fsm.enable_device(EnablePosition::released);
  (void)fsm.update(t0, true);
  fsm.enable_device(EnablePosition::middle);
  (void)fsm.update(t0, true);
  REQUIRE(fsm.active());
  for (auto t = t0 + 10ms; t <= t0 + 900ms; t += 10ms) fsm.robot_state_received(t);
  fsm.heartbeat(t0 + 900ms);  // 900 ms of silence (timeout 100 ms), then one heartbeat
  const auto t = fsm.update(t0 + 905ms, true);
  REQUIRE(t);
  CHECK(t->to == ArmState::safe_stop);
  CHECK(t->reason == duet::TransitionReason::heartbeat_timeout);
}

namespace {
using duet::test::SecondsClock;
using duet::test::CoarseClock;
}  // namespace

TEST_CASE("Dead-man FSM: a non-finite heartbeat stamp is rejected and is no sign of life", "[safety][dead-man][fsm]") {
  using TP = SecondsClock::time_point;
  using D = SecondsClock::duration;
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()}) {
    CAPTURE(bad);
    duet::DeadManFsm<SecondsClock> fsm;
    fsm.robot_state_received(TP(D(1.0)));
    fsm.enable_device(EnablePosition::released);
    fsm.enable_device(EnablePosition::middle);
    CHECK(fsm.heartbeat({.received_at = TP(D(1.0)), .stamp = TP(D(bad))}) == duet::HeartbeatStatus::rejected_not_finite);
    CHECK(fsm.heartbeat({.received_at = TP(D(bad)), .stamp = TP(D(1.0))}) == duet::HeartbeatStatus::rejected_not_finite);
    CHECK(fsm.heartbeat(TP(D(bad))) == duet::HeartbeatStatus::rejected_not_finite);
    fsm.robot_state_received(TP(D(bad)));  // ignored
    CHECK_FALSE(fsm.update(TP(D(1.0)), true));
    CHECK(fsm.state() == ArmState::idle);
    CHECK(fsm.why_not_enabled() == duet::NotEnabledReason::link_down);  // no heartbeat ever accepted
  }
}

TEST_CASE("Dead-man FSM: create() checks the relations between its durations and refuses saturating ones",
          "[safety][dead-man][fsm][config]") {
  Fsm::Config c;
  c.heartbeat_timeout = 100ms;
  c.max_heartbeat_delay = 10s;  // a heartbeat 9.9 s old is no proof that the operator is alive now
  REQUIRE_FALSE(Fsm::create(c).has_value());
  CHECK(std::string_view(Fsm::create(c).error().argument) == "max_heartbeat_delay");
  c = Fsm::Config{};
  c.max_stamp_ahead = c.heartbeat_timeout + 1ms;
  CHECK_FALSE(Fsm::create(c).has_value());
  c = Fsm::Config{};
  c.max_heartbeat_delay = c.heartbeat_timeout;  // equal: allowed
  CHECK(Fsm::create(c).has_value());
  // A limit so large that saturation could make extreme times look close.
  for (auto big : {Fsm::duration::max(), Fsm::duration::max() / 4}) {
    c = Fsm::Config{};
    c.heartbeat_timeout = big;
    c.max_heartbeat_delay = 100ms;
    CHECK_FALSE(Fsm::create(c).has_value());
    c = Fsm::Config{};
    c.max_robot_state_age = big;
    CHECK_FALSE(Fsm::create(c).has_value());
  }
  // within() is exact: time_point::min() and max() are never within any limit.
  using TP = Clock::time_point;
  CHECK_FALSE(duet::within(TP::min(), TP::max(), Clock::duration::max()));
  CHECK_FALSE(duet::within(TP(-1ns), TP::max(), Clock::duration::max()));
  CHECK(duet::within(TP(0ns), TP::max(), Clock::duration::max()));
}

TEST_CASE("Enabling device: the first reading after construction is judged without memory", "[safety][dead-man]") {
  // A grip that never went below middle_release was never released.
  {
    duet::EnablingDevice grip;
    CHECK(grip.update(0.5) != EnablePosition::released);
    CHECK(grip.update(0.61) == EnablePosition::middle);
  }
  {  // through the FSM: no enable without a real release
    duet::EnablingDevice grip;
    Rig rig;
    rig.fsm.enable_device(EnablePosition::middle);  // undo the rig's release: start from no release
    rig.fsm = Fsm();
    for (double g : {0.5, 0.61, 0.7}) {
      rig.fsm.enable_device(grip.update(g));
      (void)rig.tick();
      CHECK(rig.fsm.state() == ArmState::idle);
    }
  }
  {
    duet::EnablingDevice grip;
    CHECK(grip.update(0.2) == EnablePosition::released);
    CHECK(grip.update(0.97) == EnablePosition::panic);
  }
}

TEST_CASE("Dead-man FSM: the default config is valid on a coarse clock", "[safety][dead-man][fsm][config]") {
  duet::DeadManFsm<CoarseClock> fsm;
  CHECK(fsm.config().heartbeat_timeout > CoarseClock::duration::zero());
  CHECK(fsm.config().max_robot_state_age > CoarseClock::duration::zero());
  CHECK(duet::DeadManFsm<CoarseClock>::create(fsm.config()).has_value());
  duet::DeadManFsm<SecondsClock> fine;
  CHECK(fine.config().heartbeat_timeout == std::chrono::duration<double>(0.1));
  CHECK(duet::DeadManFsm<SecondsClock>::create(fine.config()).has_value());
}

// A chattering enabling device (a loose contact, a flaky radio link) must
// not re-enable the arm at every closure: with `engage_hold`, ACTIVE needs
// the grip in the middle position without a break for that long. Oracle:
// the requirement itself — ACTIVE first at the first update at or after
// t_squeeze + hold, never while the squeezes are shorter than the hold.
TEST_CASE("Dead-man: engage_hold — a chattering grip never enables, a steady one after exactly the hold",
          "[safety][dead-man]") {
  Fsm::Config config;
  config.engage_hold = 100ms;
  auto fsm = Fsm::create(config).value();
  Clock::set(Clock::time_point{});
  auto t = Clock::now();
  const auto live = [&](Clock::time_point now) {  // heartbeat and robot state every tick
    (void)fsm.heartbeat(now);
    fsm.robot_state_received(now);
  };
  fsm.enable_device(EnablePosition::released);
  live(t);
  (void)fsm.update(t, true);
  // 20 Hz chatter: 25 ms squeezed, 25 ms released, for 2 s (1 ms ticks).
  for (int k = 1; k <= 2000; ++k) {
    t += 1ms;
    fsm.enable_device((k / 25) % 2 == 0 ? EnablePosition::released : EnablePosition::middle);
    live(t);
    (void)fsm.update(t, true);
    REQUIRE(fsm.state() == ArmState::idle);
  }
  // A release, then a steady squeeze from t_squeeze: IDLE for 99 ms, ACTIVE at 100 ms.
  fsm.enable_device(EnablePosition::released);
  t += 1ms;
  live(t);
  (void)fsm.update(t, true);
  t += 1ms;
  const auto t_squeeze = t;
  fsm.enable_device(EnablePosition::middle);
  for (;; t += 1ms) {
    live(t);
    (void)fsm.update(t, true);
    if (t - t_squeeze < 100ms) {
      REQUIRE(fsm.state() == ArmState::idle);
    } else {
      CHECK(fsm.state() == ArmState::active);
      CHECK(t - t_squeeze == 100ms);
      break;
    }
  }
  // A release and a squeeze between two updates restart the hold.
  fsm.enable_device(EnablePosition::released);
  t += 1ms;
  live(t);
  (void)fsm.update(t, true);
  CHECK(fsm.state() == ArmState::idle);
  fsm.enable_device(EnablePosition::middle);
  for (int k = 0; k < 50; ++k) {
    t += 1ms;
    live(t);
    (void)fsm.update(t, true);
  }
  fsm.enable_device(EnablePosition::released);
  fsm.enable_device(EnablePosition::middle);  // a 0 ms release, seen by no update
  for (int k = 0; k < 99; ++k) {
    t += 1ms;
    live(t);
    (void)fsm.update(t, true);
    REQUIRE(fsm.state() == ArmState::idle);
  }
  // The default (0) enables at once, as before.
  auto plain = Fsm::create(Fsm::Config{}).value();
  plain.enable_device(EnablePosition::released);
  (void)plain.heartbeat(t);
  plain.robot_state_received(t);
  (void)plain.update(t, true);
  plain.enable_device(EnablePosition::middle);
  (void)plain.update(t, true);
  CHECK(plain.state() == ArmState::active);
  // A negative hold is refused, naming the field.
  Fsm::Config bad;
  bad.engage_hold = -1ms;
  const auto refused = Fsm::create(bad);
  REQUIRE_FALSE(refused);
  CHECK(std::string(refused.error().argument) == "engage_hold");
}
