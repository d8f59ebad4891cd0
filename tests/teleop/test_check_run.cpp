// The run folder and its checker: synthetic runs written with RunLog /
// EpisodeLog — a clean one (jerk-limited velocity profiles built here, a
// fault followed by a controlled stop and a re-engage) that must pass, and
// one broken copy per rule that must fail naming that rule. The limits come
// from a small lab (a URDF and a config JSON) written beside each run, as
// the checker derives them from the lab's files, not from run.json. Also:
// the bound on a jerk-limited stop against a tick-by-tick simulation, the
// example lab (Kinova Gen3 spec values), the lab's errors, the log's errors
// name their path, rows read back bit-exact, the row cost, the checker as a
// program (exit codes) and the gnuplot plots.

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <support/seed.hpp>
#include <teleop/run_log.hpp>
#include <teleop/run_checker.hpp>

namespace fs = std::filesystem;
using duet::teleop::ArmLimits;
using duet::teleop::ContactClass;
using duet::teleop::EpisodeLog;
using duet::teleop::EpisodeResult;
using duet::teleop::LogErrorCode;
using duet::teleop::RunInfo;
using duet::teleop::RunLog;
using duet::teleop::TickRow;

namespace {

constexpr int joints = 7;
constexpr double dt = 0.001;
constexpr int ticks = 2500;
constexpr double inf = std::numeric_limits<double>::infinity();

/// A scratch folder per test run, emptied first.
fs::path scratch(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("duet-test-check-run-" + std::to_string(duet::test::seed())) / name;
  fs::remove_all(dir);
  return dir;
}

/// The test's lab: two 7-joint chains under a torso. Per arm, from its base:
/// a fixed flange, joint 0 continuous, joints 1…6 revolute ±2 rad, a fixed
/// wrist mount between joints 3 and 4, a fixed tool joint to the tool link,
/// and off the path a prismatic finger on link 6. URDF velocity 1.2 + 0.1 j,
/// joint 6 at 3.0 (above the speed cap 1.8: capped to 1.8). The acceleration
/// attribute on even joints (8 + 0.5 j), none on odd ones (the default, 8).
/// Jerk 200 for all. The right arm's elements are written in reverse order.
struct LabSpec {
  double speed_cap = 1.8;
  nlohmann::json default_acceleration = 8.0;
  double jerk = 200.0;
  double heartbeat_timeout_ms = 100.0;
  std::array<std::array<double, joints>, 2> velocity{};  ///< URDF <limit velocity>
  bool left_joint_5_fixed = false;                       ///< a 6-joint left arm
  std::string right_tool = "right_tool";
  std::string urdf = "lab.urdf";  ///< in the config, relative to its folder
  bool write_urdf = true;
};

LabSpec lab_spec() {
  LabSpec s;
  for (std::size_t arm = 0; arm < 2; ++arm)
    for (int j = 0; j < joints; ++j) s.velocity[arm][static_cast<std::size_t>(j)] = j == 6 ? 3.0 : 1.2 + 0.1 * j;
  return s;
}

bool has_acceleration_attribute(int j) { return j % 2 == 0; }
double urdf_acceleration(int j) { return 8.0 + 0.5 * j; }

std::string exact(double x) {
  std::ostringstream out;
  out << std::setprecision(17) << x;
  return out.str();
}

/// Writes lab.urdf and lab.json into `dir`; returns the config's path.
fs::path write_lab(const fs::path& dir, const LabSpec& s) {
  fs::create_directories(dir);
  std::ostringstream u;
  u << "<?xml version=\"1.0\"?>\n<robot name=\"test_lab\">\n  <link name=\"torso\"/>\n";
  for (int arm = 0; arm < 2; ++arm) {
    const std::string p = arm == 0 ? "left_" : "right_";
    std::vector<std::string> elements;
    const auto link = [&](const std::string& name) { elements.push_back("  <link name=\"" + p + name + "\"/>\n"); };
    const auto fixed = [&](const std::string& name, const std::string& parent, const std::string& child) {
      elements.push_back("  <joint name=\"" + p + name + "\" type=\"fixed\"><parent link=\"" + parent +
                         "\"/><child link=\"" + p + child + "\"/></joint>\n");
    };
    link("base");
    fixed("mount", "torso", "base");
    link("flange");
    fixed("flange_joint", p + "base", "flange");
    std::string parent = p + "flange";
    for (int j = 0; j < joints; ++j) {
      const auto jj = static_cast<std::size_t>(j);
      link("link_" + std::to_string(j));
      const bool is_fixed = arm == 0 && j == 5 && s.left_joint_5_fixed;
      const std::string type = is_fixed ? "fixed" : j == 0 ? "continuous" : "revolute";
      std::string limit = "<limit effort=\"10\" velocity=\"" + exact(s.velocity[static_cast<std::size_t>(arm)][jj]) + "\"";
      if (j != 0) limit += " lower=\"-2\" upper=\"2\"";
      if (has_acceleration_attribute(j)) limit += " acceleration=\"" + exact(urdf_acceleration(j)) + "\"";
      limit += "/>";
      elements.push_back("  <joint name=\"" + p + "j_" + std::to_string(j) + "\" type=\"" + type + "\">\n    <parent link=\"" +
                         parent + "\"/><child link=\"" + p + "link_" + std::to_string(j) +
                         "\"/><axis xyz=\"0 0 1\"/>\n    " + limit + "\n  </joint>\n");
      parent = p + "link_" + std::to_string(j);
      if (j == 3) {
        link("wrist");
        fixed("wrist_mount", parent, "wrist");
        parent = p + "wrist";
      }
    }
    link("tool");
    fixed("tool_joint", parent, "tool");
    link("finger");
    elements.push_back("  <joint name=\"" + p + "finger_joint\" type=\"prismatic\"><parent link=\"" + parent +
                       "\"/><child link=\"" + p + "finger\"/><limit lower=\"0\" upper=\"0.04\" effort=\"5\" velocity=\"0.05\"/></joint>\n");
    if (arm == 1) std::reverse(elements.begin(), elements.end());
    for (const std::string& e : elements) u << e;
  }
  u << "</robot>\n";
  if (s.write_urdf) std::ofstream(dir / "lab.urdf") << u.str();
  nlohmann::json c;
  c["robot"] = {{"urdf", s.urdf},
                {"left_base", "left_base"},
                {"left_tool", "left_tool"},
                {"right_base", "right_base"},
                {"right_tool", s.right_tool}};
  c["fsm"] = {{"heartbeat_timeout_ms", s.heartbeat_timeout_ms}, {"engage_hold_ms", 100}};
  c["limiter"] = {{"speed_cap", s.speed_cap}, {"default_acceleration", s.default_acceleration}, {"jerk", s.jerk}};
  c["period_s"] = 0.001;
  std::ofstream(dir / "lab.json") << c.dump(2);
  return dir / "lab.json";
}

/// The limits the requirement gives for `s` (min(cap, URDF velocity), the
/// attribute or the default acceleration, ±inf for the continuous joint).
ArmLimits expected_limits(const LabSpec& s, std::size_t arm) {
  ArmLimits l;
  for (int j = 0; j < joints; ++j) {
    const auto k = static_cast<std::size_t>(j);
    l.position_min[k] = j == 0 ? -inf : -2.0;
    l.position_max[k] = j == 0 ? inf : 2.0;
    l.velocity[k] = std::min(s.speed_cap, s.velocity[arm][k]);
    l.acceleration[k] = has_acceleration_attribute(j)             ? urdf_acceleration(j)
                        : s.default_acceleration.is_number() ? s.default_acceleration.get<double>()
                                                             : std::numeric_limits<double>::quiet_NaN();
    l.jerk[k] = s.jerk;
  }
  return l;
}

/// Brute force: a time-optimal jerk-limited stop (bang-bang on jerk),
/// simulated tick by tick at `h` from (v, a) with |a| ≤ amax, |jerk| ≤ jmax.
/// Each tick it brakes as hard as it can (jerk towards -amax·s, s the sign
/// the velocity keeps once a is brought to 0) unless a look-ahead, also
/// simulated tick by tick, shows that after such a tick, bringing a back to
/// 0 at full jerk would carry the velocity across 0: then it ramps a to 0 at
/// full jerk. The tick where it switches (the continuous stop switches
/// inside a tick) takes the jerk between the two, by bisection, whose ramp
/// ends at v = 0. Returns the time until a = 0 and |v| ≤ 2·amax·h; fails if
/// |a| > amax or |jerk| > jmax on any tick.
double simulated_stop_s(double v, double a, double amax, double jmax, double h) {
  const double dj = jmax * h;
  // One tick to acceleration `next`: v integrates the linear a exactly.
  const auto step_to = [&](double& vv, double& aa, double next) {
    vv += 0.5 * (aa + next) * h;
    aa = next;
  };
  // The acceleration after one tick towards `target` at full jerk (a rounding residue of a ramp to 0 is 0).
  const auto toward = [&](double aa, double target) {
    double next = aa + std::clamp(target - aa, -dj, dj);
    if (target == 0.0 && std::abs(next) < 1e-9 * dj) next = 0.0;
    return next;
  };
  const auto ramp_to_zero = [&](double vv, double aa) {
    while (aa != 0.0) step_to(vv, aa, toward(aa, 0.0));
    return vv;
  };
  double t = 0.0;
  bool ramping = false;
  for (int guard = 0; guard < 100000000; ++guard) {
    if (a == 0.0 && std::abs(v) <= 2.000001 * amax * h) return t;
    const double s = ramp_to_zero(v, a) >= 0.0 ? 1.0 : -1.0;
    const double brake = toward(a, -s * amax), to_zero = toward(a, 0.0);
    // The sign of the velocity left after one tick to `next`, then a ramp to 0.
    const auto ends = [&](double next) { return s * ramp_to_zero(v + 0.5 * (a + next) * h, next); };
    double next = brake;
    if (ends(brake) < 0.0) {
      next = to_zero;
      if (!ramping && ends(to_zero) >= 0.0) {
        double lo = brake, hi = to_zero;
        for (int i = 0; i < 60; ++i) (ends(0.5 * (lo + hi)) < 0.0 ? lo : hi) = 0.5 * (lo + hi);
        next = hi;
      }
      ramping = true;
    } else {
      ramping = false;
    }
    if (!(std::abs(next) <= amax * (1.0 + 1e-12) && std::abs(next - a) <= dj * (1.0 + 1e-8)))
      FAIL("the simulated stop broke its limits at t = " << t << " s: a " << next << ", before " << a);
    step_to(v, a, next);
    t += h;
  }
  FAIL("the simulated stop did not end");
  return inf;
}

/// The acceleration [rad/s²] of one jerk-limited speed-up, tick by tick: up
/// at 150 rad/s³ for 20 ticks, hold 3 rad/s² for 60, back down to 0 in 20.
/// Its velocity gain is 0.24 rad/s; braking is the same sequence negated.
std::vector<double> speed_up() {
  constexpr double jerk = 150.0;
  constexpr int ramp = 20, hold = 60;
  std::vector<double> a;
  for (int k = 0; k < ramp; ++k) a.push_back(jerk * dt * (k + 1));
  for (int k = 0; k < hold; ++k) a.push_back(jerk * dt * ramp);
  for (int k = 0; k < ramp; ++k) a.push_back(jerk * dt * (ramp - 1 - k));
  return a;
}

enum class Break {
  none,
  velocity_over,         ///< the lab's URDF: right joint 3's velocity limit set 1 % below its peak
  velocity_within_tol,   ///< the same limit only 5e-7 below the peak: passes
  acceleration_spike,    ///< left joint 2: +0.01 rad/s for one tick (±10 rad/s²)
  jerk_spike,            ///< left joint 4: +0.001 rad/s for one tick (±1 rad/s², ±1000+ rad/s³)
  position_out,          ///< right joint 1 measured 0.01 rad above its upper limit at one tick
  self_contact,
  env_contact,
  finger_contact,        ///< a finger on an object: not a collision, passes
  fault_no_safe_state,   ///< left stays ACTIVE through the fault (it brakes, but never leaves ACTIVE)
  fault_keeps_moving,    ///< left goes SAFE-STOP but does not brake
  fault_slow_stop,       ///< left brakes, but reaches standstill 0.45 s after the fault started (the lab's bound: 0.4225 s)
  restart_during_fault,  ///< left moves again in IDLE before the fault ended
  restart_before_engage, ///< left moves again after the fault ended, before re-engaging
  reengage_during_loss,  ///< left re-engages (IDLE → ACTIVE) at 1.2 s, inside a heartbeat loss, and moves
  reengage_during_jump,  ///< the same inside a pose jump (a valid, shifted stream): passes
  jerk_during_stop,      ///< left joint 4: a jerk spike while braking after the fault
};

struct Profile {
  std::array<std::array<std::vector<double>, joints>, 2> qd;  // [arm][joint][tick]
  std::array<std::array<std::vector<double>, joints>, 2> q;
  std::array<std::vector<std::string>, 2> state;
};

/// Adds `scale` × the speed-up (or its negation, braking) to qd from tick `at`.
void add_pulse(std::vector<double>& acc, int at, double scale, const std::vector<double>& s) {
  for (std::size_t i = 0; i < s.size(); ++i) acc[static_cast<std::size_t>(at) + i] += scale * s[i];
}

Profile make_profile(Break b, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> mag(0.3, 0.9), start(-0.5, 0.5);
  const std::vector<double> s = speed_up();
  Profile p;
  for (int arm = 0; arm < 2; ++arm) {
    auto& st = p.state[static_cast<std::size_t>(arm)];
    st.assign(ticks, "IDLE");
    for (int j = 0; j < joints; ++j) {
      const double scale = mag(rng) * (rng() % 2 ? 1.0 : -1.0);
      std::vector<double> acc(ticks, 0.0);
      if (arm == 0) {  // left: the fault at 1.0 s, re-engaged at 1.6 s
        int brake_at = 1010;
        if (b == Break::fault_keeps_moving) brake_at = 1400;
        if (b == Break::fault_slow_stop) brake_at = 1350;
        add_pulse(acc, 150, scale, s);
        add_pulse(acc, brake_at, -scale, s);
        if (b == Break::restart_during_fault && j == 2) {
          add_pulse(acc, 1200, 0.2, s);
          add_pulse(acc, 1300, -0.2, s);
        }
        if ((b == Break::reengage_during_loss || b == Break::reengage_during_jump) && j == 2) {
          add_pulse(acc, 1220, 0.2, s);
          add_pulse(acc, 1320, -0.2, s);
        }
        if (b == Break::restart_before_engage && j == 2) {
          add_pulse(acc, 1420, 0.2, s);
          add_pulse(acc, 1520, -0.2, s);
        }
        add_pulse(acc, 1700, scale, s);
        add_pulse(acc, 2000, -scale, s);
      } else {  // right: no fault
        add_pulse(acc, 200, scale, s);
        add_pulse(acc, 1500, -scale, s);
      }
      auto& qd = p.qd[static_cast<std::size_t>(arm)][static_cast<std::size_t>(j)];
      auto& q = p.q[static_cast<std::size_t>(arm)][static_cast<std::size_t>(j)];
      qd.assign(ticks, 0.0);
      q.assign(ticks, 0.0);
      double v = 0.0, x = start(rng);
      bool moving = false;
      for (int k = 0; k < ticks; ++k) {
        const auto kk = static_cast<std::size_t>(k);
        v += acc[kk] * dt;
        if (acc[kk] != 0.0) moving = true;
        // A stop lands on exactly 0 (as the limiter's does): only the rounding residue is dropped.
        if (moving && acc[kk] == 0.0 && std::abs(v) < 1e-12) v = 0.0, moving = false;
        x += v * dt;
        qd[kk] = v;
        q[kk] = x;
      }
    }
    for (int k = 0; k < ticks; ++k) {
      std::string& state = st[static_cast<std::size_t>(k)];
      if (arm == 1) {
        state = k >= 100 ? "ACTIVE" : "IDLE";
        continue;
      }
      if (k >= 100 && k < 1005) state = "ACTIVE";
      else if (k >= 1005 && k < 1150) state = "SAFE-STOP";
      else if (k >= 1600) state = "ACTIVE";
      if ((b == Break::reengage_during_loss || b == Break::reengage_during_jump) && k >= 1200) state = "ACTIVE";
      if (b == Break::fault_no_safe_state && k >= 1005 && k < 1600) state = "ACTIVE";
      if ((b == Break::fault_keeps_moving || b == Break::fault_slow_stop) && k >= 1150 && k < 1600)
        state = "SAFE-STOP";
    }
  }
  if (b == Break::acceleration_spike) p.qd[0][2][600] += 0.01;
  if (b == Break::jerk_spike) p.qd[0][4][600] += 0.001;
  if (b == Break::jerk_during_stop) p.qd[0][4][1050] += 0.001;
  if (b == Break::position_out) p.q[1][1][800] = 2.01;
  return p;
}

double peak(const std::vector<double>& v) {
  double m = 0.0;
  for (double x : v) m = std::max(m, std::abs(x));
  return m;
}

/// Writes a run with one episode ("stack-s<seed>-r0") broken as `b`, its
/// lab in `<dir>-lab` (run.json's config_path, absolute), run.json's limits
/// as the lab gives them, then changed by `restate` (the app's statement).
fs::path write_run(const std::string& name, Break b, const std::function<void(RunInfo&)>& restate = {}) {
  const std::uint64_t seed = duet::test::seed();
  const Profile p = make_profile(b, seed);
  const std::string fault_kind = b == Break::reengage_during_jump ? "pose_jump" : "heartbeat_loss";
  LabSpec lab = lab_spec();
  if (b == Break::velocity_over) lab.velocity[1][3] = peak(p.qd[1][3]) / 1.01;
  if (b == Break::velocity_within_tol) lab.velocity[1][3] = peak(p.qd[1][3]) / (1.0 + 5e-7);
  const fs::path dir = scratch(name);
  const fs::path lab_dir = scratch(name + "-lab");
  RunInfo info;
  info.app_version = "test";
  info.command_line = {"duet-teleop", "--test"};
  info.seeds = {seed};
  info.config_path = fs::absolute(write_lab(lab_dir, lab)).string();
  info.limits = {expected_limits(lab, 0), expected_limits(lab, 1)};
  info.fault_reaction_s = 0.15;  // the app's own statement: the checker ignores it
  if (restate) restate(info);

  auto run = RunLog::create(dir, info);
  REQUIRE(run.has_value());
  auto ep = run->episode("stack", seed, 0);
  REQUIRE(ep.has_value());
  ep->event(0.0, "", duet::teleop::EventKind::task, "start");
  for (int k = 0; k < ticks; ++k) {
    const auto kk = static_cast<std::size_t>(k);
    TickRow r;
    r.t_s = static_cast<double>(k) * dt;
    r.state_l = p.state[0][kk];
    r.state_r = p.state[1][kk];
    r.status = r.state_l == "SAFE-STOP" ? "stopping" : "ok";
    r.cause_l = r.state_l == "ACTIVE" ? "tracking" : "stopped";
    r.cause_r = r.state_r == "ACTIVE" ? "tracking" : "stopped";
    r.haptic_l = 0.5 + 0.5 * std::sin(r.t_s * 3.0);
    r.haptic_r = 0.5 + 0.5 * std::cos(r.t_s * 2.0);
    r.tick_us = 20.0 + static_cast<double>(k % 7);
    r.track_err_l_m = 0.01 * std::abs(std::sin(r.t_s));
    r.track_err_r_m = 0.02 * std::abs(std::cos(r.t_s));
    r.min_pair_m = 0.2 + 0.1 * std::sin(r.t_s);
    r.min_obstacle_m = k < 50 ? inf : 0.15 + 0.05 * std::cos(r.t_s);  // none yet: inf
    r.grip_cmd_l = k > 500 ? 1.0 : 0.0;
    r.grip_cmd_r = 0.0;
    for (int j = 0; j < joints; ++j) {
      const auto jj = static_cast<std::size_t>(j);
      r.q_l[jj] = p.q[0][jj][kk];
      r.q_r[jj] = p.q[1][jj][kk];
      r.qd_l[jj] = p.qd[0][jj][kk];
      r.qd_r[jj] = p.qd[1][jj][kk];
    }
    ep->tick_row(r);
    if (k == 100) {
      ep->fsm(r.t_s, "left", "IDLE", "ACTIVE", "enabled");
      ep->fsm(r.t_s, "right", "IDLE", "ACTIVE", "enabled");
    }
    if (k == 1000) ep->fault_start(r.t_s, "left", fault_kind);
    if (k == 1005 && b != Break::fault_no_safe_state) ep->fsm(r.t_s, "left", "ACTIVE", "SAFE-STOP", "heartbeat timeout");
    if (k == 1150) ep->fsm(r.t_s, "left", "SAFE-STOP", "IDLE", "stopped");
    if (k == 1200 && (b == Break::reengage_during_loss || b == Break::reengage_during_jump))
      ep->fsm(r.t_s, "left", "IDLE", "ACTIVE", "enabled");
    if (k == 1400) ep->fault_end(r.t_s, "left", fault_kind);
    if (k == 1600) ep->fsm(r.t_s, "left", "IDLE", "ACTIVE", "enabled");
    if (k == 900 && b == Break::self_contact) ep->contact(r.t_s, "left", ContactClass::self, "left_link_4", "right_link_4");
    if (k == 900 && b == Break::env_contact) ep->contact(r.t_s, "right", ContactClass::environment, "right_link_6", "table");
    if (k == 900 && b == Break::finger_contact) ep->contact(r.t_s, "left", ContactClass::other, "left_finger_0", "cube_1");
    if (k == 1200) ep->event(r.t_s, "left", duet::teleop::EventKind::grasp, "made cube_1, with a comma");
  }
  ep->event(2.4, "", duet::teleop::EventKind::task, "success");
  EpisodeResult result;
  result.success = true;
  result.completion_s = 2.4;
  result.faults.push_back({fault_kind, "left", 1.0, 1.4});
  result.safety_events = 1;
  REQUIRE(ep->finish(result).has_value());
  return dir;
}

bool has_rule(const duet::check::CheckReport& r, const std::string& rule) {
  return std::any_of(r.violations.begin(), r.violations.end(), [&](const auto& v) { return v.rule == rule; });
}

std::string printed(const duet::check::CheckReport& r) {
  std::ostringstream out;
  duet::check::print(out, r);
  return out.str();
}

/// Checks `b`'s run and expects exactly the rules named (at least one violation of each, none of others).
void expect_rules(const std::string& name, Break b, std::vector<std::string> rules) {
  const fs::path dir = write_run(name, b);
  const duet::check::CheckReport report = duet::check::check_run(dir);
  INFO(printed(report));
  CHECK(report.errors.empty());
  CHECK(report.episodes == 1);
  for (const std::string& rule : rules) {
    INFO("rule " << rule);
    CHECK(has_rule(report, rule));
  }
  for (const auto& v : report.violations) {
    INFO("unexpected rule " << v.rule);
    CHECK(std::find(rules.begin(), rules.end(), v.rule) != rules.end());
  }
  CHECK(duet::check::exit_code(report) == (rules.empty() ? 0 : 1));
}

/// The lab folder write_run wrote beside `run`.
fs::path lab_of(const fs::path& run) { return fs::path(run.string() + "-lab"); }

bool has_error(const duet::check::CheckReport& r, const std::vector<std::string>& words) {
  return std::any_of(r.errors.begin(), r.errors.end(), [&](const std::string& e) {
    return std::all_of(words.begin(), words.end(), [&](const std::string& w) { return e.find(w) != std::string::npos; });
  });
}

std::string shell_quote(const fs::path& p) { return "'" + p.string() + "'"; }

int run_command(const std::string& command, std::string* output = nullptr) {
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  REQUIRE(pipe != nullptr);
  std::string out;
  std::array<char, 4096> buffer{};
  while (std::fgets(buffer.data(), static_cast<int>(buffer.size()), pipe) != nullptr) out += buffer.data();
  const int status = pclose(pipe);
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace

TEST_CASE("check_run: a clean run passes, with the fault followed by a controlled stop", "[check_run]") {
  const fs::path dir = write_run("clean", Break::none);
  const duet::check::CheckReport report = duet::check::check_run(dir);
  INFO(printed(report));
  CHECK(report.ok());
  CHECK(report.episodes == 1);
  CHECK(report.ticks == static_cast<std::size_t>(ticks));
  CHECK(duet::check::exit_code(report) == 0);
}

TEST_CASE("check_run: each broken copy fails naming its rule", "[check_run]") {
  SECTION("velocity 1 % over") { expect_rules("velocity_over", Break::velocity_over, {"velocity_limit"}); }
  SECTION("velocity within the relative tolerance") { expect_rules("velocity_tol", Break::velocity_within_tol, {}); }
  SECTION("acceleration spike") {
    expect_rules("acceleration_spike", Break::acceleration_spike, {"acceleration_limit", "jerk_limit"});
  }
  SECTION("jerk spike") { expect_rules("jerk_spike", Break::jerk_spike, {"jerk_limit"}); }
  SECTION("position out of limits") { expect_rules("position_out", Break::position_out, {"position_limit"}); }
  SECTION("self-collision") { expect_rules("self_contact", Break::self_contact, {"self_collision"}); }
  SECTION("environment collision") { expect_rules("env_contact", Break::env_contact, {"env_collision"}); }
  SECTION("finger contact is no collision") { expect_rules("finger_contact", Break::finger_contact, {}); }
  SECTION("fault, arm stays ACTIVE") {
    expect_rules("fault_no_safe_state", Break::fault_no_safe_state, {"fault_safe_state"});
  }
  SECTION("fault, arm keeps moving") {
    expect_rules("fault_keeps_moving", Break::fault_keeps_moving, {"fault_standstill"});
  }
  SECTION("fault, stop too slow") { expect_rules("fault_slow_stop", Break::fault_slow_stop, {"fault_standstill"}); }
  SECTION("motion restarts during the fault") {
    expect_rules("restart_during_fault", Break::restart_during_fault, {"fault_restart"});
  }
  SECTION("a re-engage inside a heartbeat loss (no stream to engage with)") {
    expect_rules("reengage_during_loss", Break::reengage_during_loss, {"fault_restart"});
  }
  SECTION("a re-engage inside a pose jump (the stream is valid, shifted): passes") {
    expect_rules("reengage_during_jump", Break::reengage_during_jump, {});
  }
  SECTION("motion restarts after the fault, before a re-engage") {
    expect_rules("restart_before_engage", Break::restart_before_engage, {"fault_restart"});
  }
}

TEST_CASE("check_run: violations carry episode, time, joint, value and limit", "[check_run]") {
  SECTION("velocity") {
    const fs::path dir = write_run("details_velocity", Break::velocity_over);
    const auto report = duet::check::check_run(dir);
    REQUIRE(!report.violations.empty());
    const auto& v = report.violations.front();
    CHECK(v.episode == RunLog::episode_name("stack", duet::test::seed(), 0));
    CHECK(v.arm == "right");
    CHECK(v.joint == 3);
    CHECK(std::abs(v.value) / v.limit == Approx(1.01).epsilon(1e-9));
    const std::string text = printed(report);
    CHECK(text.find("velocity_limit") != std::string::npos);
    CHECK(text.find("stack-s") != std::string::npos);
  }
  SECTION("position") {
    const fs::path dir = write_run("details_position", Break::position_out);
    const auto report = duet::check::check_run(dir);
    REQUIRE(report.violations.size() == 1);
    const auto& v = report.violations.front();
    CHECK(v.arm == "right");
    CHECK(v.joint == 1);
    CHECK(v.t_s == Approx(0.8));
    CHECK(v.value == 2.01);
    CHECK(v.limit == 2.0);
  }
}

TEST_CASE("check_run: a limit broken during a fault's stop says so", "[check_run]") {
  const fs::path dir = write_run("jerk_during_stop", Break::jerk_during_stop);
  const auto report = duet::check::check_run(dir);
  INFO(printed(report));
  REQUIRE(report.violations.size() == 1);
  CHECK(report.violations.front().rule == "jerk_limit");
  CHECK(report.violations.front().detail.find("during the stop after fault heartbeat_loss at 1 s") != std::string::npos);
}

TEST_CASE("check_run: unreadable or malformed folders are errors, not passes", "[check_run]") {
  SECTION("no folder") {
    const auto report = duet::check::check_run(scratch("missing"));
    CHECK(!report.errors.empty());
    CHECK(duet::check::exit_code(report) == 2);
  }
  SECTION("no episodes") {
    const fs::path dir = write_run("no_episodes", Break::none);
    fs::remove_all(dir / RunLog::episode_name("stack", duet::test::seed(), 0));
    const auto report = duet::check::check_run(dir);
    CHECK(!report.errors.empty());
    CHECK(duet::check::exit_code(report) == 2);
  }
  SECTION("a missing column") {
    const fs::path dir = write_run("missing_column", Break::none);
    const fs::path ticks_csv = dir / RunLog::episode_name("stack", duet::test::seed(), 0) / "ticks.csv";
    std::ifstream in(ticks_csv);
    std::stringstream all;
    all << in.rdbuf();
    in.close();
    std::string text = all.str();
    text.replace(text.find("qd_r6"), 5, "qd_rX");
    std::ofstream(ticks_csv) << text;
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    CHECK(!report.errors.empty());
    CHECK(printed(report).find("qd_r6") != std::string::npos);
    CHECK(duet::check::exit_code(report) == 2);
  }
  SECTION("a truncated row") {
    const fs::path dir = write_run("truncated", Break::none);
    const fs::path ticks_csv = dir / RunLog::episode_name("stack", duet::test::seed(), 0) / "ticks.csv";
    std::ofstream(ticks_csv, std::ios::app) << "2.5,ok,IDLE\n";
    const auto report = duet::check::check_run(dir);
    CHECK(!report.errors.empty());
  }
}

TEST_CASE("longest_stop_s: the longest jerk-limited stop, against a tick-by-tick simulation", "[check_run][stop]") {
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> uv(0.05, 3.0), ua(1.0, 20.0), uj(100.0, 1000.0);
  struct Limits {
    double v, a, j;
  };
  // Gen3's two joint kinds, a triangular case (vmax < amax²/(2 jmax): amax never held), seeded random ones.
  std::vector<Limits> cases{{1.3963, 8.6, 200.0}, {1.2218, 8.6, 200.0}, {0.1, 8.6, 200.0}};
  for (int i = 0; i < 3; ++i) cases.push_back({uv(rng), ua(rng), uj(rng)});
  constexpr double h = 2e-4;  // the simulation's tick [s]
  constexpr int grid = 9;
  for (const Limits& L : cases) {
    const double bound = duet::check::longest_stop_s(L.v, L.a, L.j);
    INFO("vmax " << L.v << " amax " << L.a << " jmax " << L.j << ": bound " << bound << " s");
    double worst = 0.0;
    for (int iv = 0; iv < grid; ++iv)
      for (int ia = 0; ia < grid; ++ia) {
        const double v = L.v * (-1.0 + 2.0 * iv / (grid - 1)), a = L.a * (-1.0 + 2.0 * ia / (grid - 1));
        const double t = simulated_stop_s(v, a, L.a, L.j, h);
        INFO("from v " << v << " a " << a << ": " << t << " s");
        CHECK(t <= bound + 2.0 * h);
        worst = std::max(worst, t);
      }
    std::uniform_real_distribution<double> sv(-L.v, L.v), sa(-L.a, L.a);
    for (int i = 0; i < 20; ++i) CHECK(simulated_stop_s(sv(rng), sa(rng), L.a, L.j, h) <= bound + 2.0 * h);
    // Tight: the worst start state (moving at vmax, still accelerating at +amax) needs it all.
    CHECK(worst >= bound - 2.0 * h);
    CHECK(simulated_stop_s(L.v, L.a, L.a, L.j, h) == Approx(bound).margin(2.0 * h));
    CHECK(simulated_stop_s(-L.v, -L.a, L.a, L.j, h) == Approx(bound).margin(2.0 * h));
    // vmax/amax + amax/jmax (the stop from vmax at zero acceleration) is not enough.
    if (L.v >= L.a * L.a / L.j) CHECK(simulated_stop_s(L.v, L.a, L.a, L.j, h) > L.v / L.a + L.a / L.j + 2.0 * h);
  }
  // Gen3's joints 1–4, finely: 0.1624 + 0.1075 s, 64.5 ms more than vmax/amax + amax/jmax.
  const double fine = 1e-5;
  CHECK(simulated_stop_s(1.3963, 8.6, 8.6, 200.0, fine) > 1.3963 / 8.6 + 8.6 / 200.0 + 0.06);
  CHECK(simulated_stop_s(1.3963, 8.6, 8.6, 200.0, fine) == Approx(duet::check::longest_stop_s(1.3963, 8.6, 200.0)).margin(2 * fine));
  CHECK(duet::check::longest_stop_s(1.3963, 8.6, 200.0) == Approx(1.3963 / 8.6 + 2.5 * 8.6 / 200.0).epsilon(1e-12));
}

TEST_CASE("read_lab: the example lab gives the Kinova Gen3 spec values", "[check_run][lab]") {
  const duet::check::Lab lab = duet::check::read_lab(DUET_EXAMPLE_CONFIG);
  INFO([&] { std::string e; for (const auto& x : lab.errors) e += x + "\n"; return e; }());
  REQUIRE(lab.errors.empty());
  const double deg = std::acos(-1.0) / 180.0;
  for (std::size_t arm = 0; arm < 2; ++arm) {
    const duet::check::ArmLimits& L = lab.limits[arm];
    for (std::size_t k = 0; k < 7; ++k) {
      INFO(duet::check::arm_names[arm] << " joint " << k + 1);
      CHECK(lab.joint_names[arm][k] == std::string(duet::check::arm_names[arm]) + "_joint_" + std::to_string(k + 1));
      // Kinova Gen3 (7 DOF) spec: 80°/s for the large actuators (joints 1–4), 70°/s for the small ones.
      CHECK(L.velocity[k] == Approx(k < 4 ? 80.0 * deg : 70.0 * deg).epsilon(1e-4));
      CHECK(L.velocity[k] == (k < 4 ? 1.3963 : 1.2218));
      CHECK(L.acceleration[k] == 8.6);
      CHECK(L.jerk[k] == 200.0);
      const double range = k == 1 ? 2.24 : k == 3 ? 2.57 : k == 5 ? 2.09 : inf;
      CHECK(L.position_min[k] == -range);
      CHECK(L.position_max[k] == range);
    }
  }
  CHECK(lab.heartbeat_timeout_s == 0.1);
  CHECK(lab.stop_s == Approx(1.3963 / 8.6 + 2.5 * 8.6 / 200.0).epsilon(1e-12));
  CHECK(lab.fault_reaction_s == Approx(0.1 + 0.16236 + 0.1075 + 0.01).epsilon(1e-5));
  CHECK(fs::equivalent(lab.urdf, fs::path(DUET_EXAMPLE_CONFIG).parent_path().parent_path() / "robots" / "dual_arm.urdf"));
}

TEST_CASE("read_lab: the test lab, joints in path order, capped, defaulted", "[check_run][lab]") {
  const LabSpec spec = lab_spec();
  const fs::path config = write_lab(scratch("lab"), spec);
  const duet::check::Lab lab = duet::check::read_lab(config);
  INFO([&] { std::string e; for (const auto& x : lab.errors) e += x + "\n"; return e; }());
  REQUIRE(lab.errors.empty());
  double worst = 0.0;
  for (std::size_t arm = 0; arm < 2; ++arm) {
    const ArmLimits want = expected_limits(spec, arm);
    const duet::check::ArmLimits& got = lab.limits[arm];
    for (std::size_t k = 0; k < 7; ++k) {
      INFO(duet::check::arm_names[arm] << " joint " << k);
      CHECK(lab.joint_names[arm][k] == std::string(duet::check::arm_names[arm]) + "_j_" + std::to_string(k));
      CHECK(got.position_min[k] == want.position_min[k]);
      CHECK(got.position_max[k] == want.position_max[k]);
      CHECK(got.velocity[k] == want.velocity[k]);
      CHECK(got.acceleration[k] == want.acceleration[k]);
      CHECK(got.jerk[k] == want.jerk[k]);
      worst = std::max(worst, simulated_stop_s(want.velocity[k], want.acceleration[k], want.acceleration[k], want.jerk[k], 2e-4));
    }
  }
  CHECK(lab.limits[0].velocity[6] == 1.8);      // URDF 3.0, capped
  CHECK(lab.limits[1].acceleration[1] == 8.0);  // no attribute: the default
  CHECK(lab.fault_reaction_s == Approx(0.1 + worst + 0.01).margin(4e-4));
  CHECK(lab.fault_reaction_s == Approx(0.4225).margin(1e-9));  // joint 5: 1.7/8 + 2.5·8/200
}

TEST_CASE("check_run: a lab that cannot be read is an error naming what is wrong", "[check_run][lab]") {
  const auto check = [](const std::string& name, const std::function<void(LabSpec&)>& change,
                        const std::vector<std::string>& words) {
    const fs::path dir = write_run(name, Break::none);
    LabSpec spec = lab_spec();
    change(spec);
    write_lab(lab_of(dir), spec);
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    CHECK(has_error(report, words));
    CHECK(report.episodes == 0);
    CHECK(duet::check::exit_code(report) == 2);
  };
  SECTION("no config file") {
    const fs::path dir = write_run("lab_no_config", Break::none);
    fs::remove(lab_of(dir) / "lab.json");
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    CHECK(has_error(report, {(lab_of(dir) / "lab.json").string(), "cannot read"}));
    CHECK(duet::check::exit_code(report) == 2);
  }
  SECTION("the URDF not found") {
    check("lab_no_urdf", [](LabSpec& s) { s.urdf = "robots/missing.urdf"; }, {"robots/missing.urdf"});
  }
  SECTION("a 6-joint arm") {
    check("lab_six_joints", [](LabSpec& s) { s.left_joint_5_fixed = true; }, {"left arm", "6 joints", "left_base", "left_tool"});
  }
  SECTION("no acceleration attribute, default_acceleration null") {
    check("lab_no_acceleration", [](LabSpec& s) { s.default_acceleration = nullptr; },
          {"left_j_1", "acceleration", "default_acceleration"});
  }
  SECTION("a tool link not below the base") {
    check("lab_tool_elsewhere", [](LabSpec& s) { s.right_tool = "left_tool"; }, {"right arm", "left_tool", "right_base"});
  }
  SECTION("a velocity that is not positive") {
    check("lab_zero_velocity", [](LabSpec& s) { s.velocity[1][4] = 0.0; }, {"right_j_4", "velocity"});
  }
}

TEST_CASE("check_run: run.json's limits must agree with the lab's", "[check_run][lab]") {
  SECTION("an acceleration restated differently") {
    const fs::path dir = write_run("restated_acceleration", Break::none, [](RunInfo& i) { i.limits[0].acceleration[2] = 9.5; });
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    REQUIRE(report.errors.size() == 1);
    CHECK(has_error(report, {"left", "joint 2", "left_j_2", "acceleration", "9.5", "lab", " 9"}));
    CHECK(duet::check::exit_code(report) == 2);
  }
  SECTION("the uncapped URDF velocity, a bounded continuous joint") {
    const fs::path dir = write_run("restated_velocity", Break::none, [](RunInfo& i) {
      i.limits[1].velocity[6] = 3.0;
      i.limits[1].position_max[0] = 3.0;
    });
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    CHECK(report.errors.size() == 2);
    CHECK(has_error(report, {"right", "joint 6", "velocity", "3", "1.8"}));
    CHECK(has_error(report, {"right", "joint 0", "position_max", "3", "inf"}));
  }
  SECTION("within 1e-9 relative, and another fault_reaction_s: accepted") {
    const fs::path dir = write_run("restated_close", Break::none, [](RunInfo& i) {
      i.limits[0].position_max[3] *= 1.0 + 5e-10;
      i.fault_reaction_s = 99.0;
    });
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    CHECK(report.ok());
    CHECK(report.fault_reaction_s == Approx(0.4225).margin(1e-9));
    CHECK(printed(report).find("0.4225") != std::string::npos);
  }
}

TEST_CASE("check_run: the lab's config from run.json (absolute or relative) or --config", "[check_run][lab]") {
  SECTION("relative to the current folder") {
    const fs::path dir = write_run("config_relative", Break::none, [](RunInfo& i) {
      i.config_path = fs::relative(i.config_path, fs::current_path()).string();
    });
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    CHECK(report.ok());
  }
  SECTION("an override") {
    const fs::path dir = write_run("config_override", Break::none, [](RunInfo& i) { i.config_path = "/nonexistent/lab.json"; });
    CHECK(has_error(duet::check::check_run(dir), {"/nonexistent/lab.json"}));
    const auto report = duet::check::check_run(dir, lab_of(dir) / "lab.json");
    INFO(printed(report));
    CHECK(report.ok());
  }
}

TEST_CASE("check_run: an episode that never finished (no result.json) or never ran is an error", "[check_run]") {
  SECTION("ticks, no result.json") {
    const fs::path dir = write_run("unfinished", Break::none);
    const fs::path episode = dir / RunLog::episode_name("stack", duet::test::seed(), 0);
    fs::remove(episode / "result.json");
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    CHECK(has_error(report, {episode.string(), "unfinished", std::to_string(ticks) + " ticks", "no result.json"}));
    CHECK(report.episodes == 0);
    CHECK(duet::check::exit_code(report) == 2);
  }
  SECTION("no tick") {
    const fs::path dir = write_run("never_ran", Break::none);
    const fs::path ticks_csv = dir / RunLog::episode_name("stack", duet::test::seed(), 0) / "ticks.csv";
    std::ifstream in(ticks_csv);
    std::string header;
    std::getline(in, header);
    in.close();
    std::ofstream(ticks_csv) << header << '\n';
    const auto report = duet::check::check_run(dir);
    INFO(printed(report));
    CHECK(has_error(report, {"unfinished", "0 ticks"}));
    CHECK(duet::check::exit_code(report) == 2);
  }
}

TEST_CASE("run_log: rows read back within 5e-13 (12 decimals), infinite limits become null", "[run_log]") {
  const fs::path dir = write_run("roundtrip", Break::none);
  const Profile p = make_profile(Break::none, duet::test::seed());
  std::ifstream in(dir / RunLog::episode_name("stack", duet::test::seed(), 0) / "ticks.csv");
  std::string line;
  std::getline(in, line);
  CHECK(line == duet::teleop::ticks_csv_header());
  int k = 0, mismatches = 0;
  while (std::getline(in, line)) {
    std::vector<std::string> fields;
    std::stringstream ss(line);
    for (std::string f; std::getline(ss, f, ',');) fields.push_back(f);
    REQUIRE(fields.size() == 15u + 4u * joints);
    for (int j = 0; j < joints; ++j)
      if (std::abs(std::strtod(fields[static_cast<std::size_t>(15 + 2 * joints + j)].c_str(), nullptr) -
                   p.qd[0][static_cast<std::size_t>(j)][static_cast<std::size_t>(k)]) > 5.01e-13)
        ++mismatches;
    if (k < 50) CHECK(fields[12] == "inf");
    if (k == 0) {
      CHECK(fields[0] == "0");
      CHECK(fields[1] == "ok");
      CHECK(fields[8] == "20");  // tick_us: no trailing zeros
      CHECK(fields[13] == "0");
    }
    if (k == 1) CHECK(fields[0] == "0.001");
    ++k;
  }
  CHECK(k == ticks);
  CHECK(mismatches == 0);
  std::ifstream run_json(dir / "run.json");
  const nlohmann::json j = nlohmann::json::parse(run_json);
  CHECK(j["limits"]["left"]["position_max"][0].is_null());
  CHECK(j["limits"]["left"]["position_max"][1] == 2.0);
  CHECK(j["fault_reaction_s"] == 0.15);
  std::ifstream result_json(dir / RunLog::episode_name("stack", duet::test::seed(), 0) / "result.json");
  const nlohmann::json r = nlohmann::json::parse(result_json);
  CHECK(r["task"] == "stack");
  CHECK(r["ticks"] == ticks);
  CHECK(r["tick_us"]["max"] == 26.0);
  CHECK(r["faults"][0]["name"] == "heartbeat_loss");
  // The quoted detail survives.
  std::ifstream events(dir / RunLog::episode_name("stack", duet::test::seed(), 0) / "events.csv");
  std::stringstream all;
  all << events.rdbuf();
  CHECK(all.str().find("\"made cube_1, with a comma\"") != std::string::npos);
}

TEST_CASE("run_log: errors name the path", "[run_log]") {
  RunInfo info;
  const fs::path base = scratch("errors");
  fs::create_directories(base);
  SECTION("a folder under a regular file") {
    std::ofstream(base / "file") << "x";
    auto run = RunLog::create(base / "file" / "run", info);
    REQUIRE(!run.has_value());
    CHECK(run.error().code == LogErrorCode::cannot_create_folder);
    CHECK(run.error().what().find((base / "file" / "run").string()) != std::string::npos);
  }
  SECTION("a non-empty folder, replaced only if it is a run") {
    std::ofstream(base / "precious.txt") << "x";
    auto run = RunLog::create(base, info);
    REQUIRE(!run.has_value());
    CHECK(run.error().code == LogErrorCode::folder_not_empty);
    auto replaced = RunLog::create(base, info, true);
    REQUIRE(!replaced.has_value());
    CHECK(replaced.error().code == LogErrorCode::not_a_run_folder);
    CHECK(fs::exists(base / "precious.txt"));
  }
  SECTION("a run replaced") {
    const fs::path dir = base / "run";
    REQUIRE(RunLog::create(dir, info).has_value());
    std::ofstream(dir / "old.txt") << "x";
    REQUIRE(RunLog::create(dir, info, true).has_value());
    CHECK(!fs::exists(dir / "old.txt"));
    CHECK(fs::exists(dir / "run.json"));
  }
  SECTION("a bad task name, an unopenable ticks.csv") {
    const fs::path dir = base / "run";
    auto run = RunLog::create(dir, info);
    REQUIRE(run.has_value());
    auto bad = run->episode("../escape", 1, 0);
    REQUIRE(!bad.has_value());
    CHECK(bad.error().code == LogErrorCode::bad_name);
    fs::create_directories(dir / RunLog::episode_name("pencil", 1, 0) / "ticks.csv");  // a folder in the way
    auto ep = run->episode("pencil", 1, 0);
    REQUIRE(!ep.has_value());
    CHECK(ep.error().code == LogErrorCode::cannot_open_file);
    CHECK(ep.error().what().find("ticks.csv") != std::string::npos);
  }
  SECTION("finish twice") {
    auto run = RunLog::create(base / "run", info);
    REQUIRE(run.has_value());
    auto ep = run->episode("pencil", 1, 0);
    REQUIRE(ep.has_value());
    REQUIRE(ep->finish({}).has_value());
    CHECK(ep->finish({}).error().code == LogErrorCode::already_finished);
  }
}

TEST_CASE("run_log: a row costs under 5 % of a 50 us tick", "[run_log][timing]") {
  RunInfo info;
  auto run = RunLog::create(scratch("timing"), info);
  REQUIRE(run.has_value());
  auto ep = run->episode("timing", 1, 0);
  REQUIRE(ep.has_value());
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  TickRow r;
  r.status = "ok";
  r.state_l = r.state_r = "ACTIVE";
  r.cause_l = "tracking";
  r.cause_r = "self-collision";
  for (auto* v : {&r.q_l, &r.q_r, &r.qd_l, &r.qd_r})
    for (double& x : *v) x = u(rng);
  constexpr int rows = 20000;
  // CPU time of this thread: on the shared 2-core machine, wall time counts
  // the other jobs' time slices too (both are printed).
  const auto cpu_us = [] {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) * 1e6 + static_cast<double>(ts.tv_nsec) / 1e3;
  };
  double best_us = inf, best_wall_us = inf;
  for (int batch = 0; batch < 3; ++batch) {  // best of three
    const auto w0 = std::chrono::steady_clock::now();
    const double c0 = cpu_us();
    for (int k = 0; k < rows; ++k) {
      r.t_s = (batch * rows + k) * dt;
      r.haptic_l = u(rng);
      r.qd_l[static_cast<std::size_t>(k % joints)] = u(rng);  // keep the digits varied
      ep->tick_row(r);
    }
    const double c1 = cpu_us();
    const auto w1 = std::chrono::steady_clock::now();
    best_us = std::min(best_us, (c1 - c0) / rows);
    best_wall_us = std::min(best_wall_us, std::chrono::duration<double, std::micro>(w1 - w0).count() / rows);
  }
  REQUIRE(ep->finish({}).has_value());
  std::cout << "run_log: " << best_us << " us CPU (" << best_wall_us << " us wall) per ticks.csv row: "
            << 100.0 * best_us / 50.0 << " % of a 50 us tick (bound 5 %)\n";
#ifdef NDEBUG
  CHECK(best_us < 2.5);
#else
  WARN("unoptimised build: the row cost is printed, not checked");
#endif
}

#ifdef DUET_CHECK_RUN_EXE
TEST_CASE("duet-check-run: exit codes 0, 1, 2 and the printed violation", "[check_run][exe]") {
  std::string out;
  CHECK(run_command(std::string(DUET_CHECK_RUN_EXE) + " " + shell_quote(write_run("exe_clean", Break::none)), &out) == 0);
  INFO(out);
  CHECK(run_command(std::string(DUET_CHECK_RUN_EXE) + " " + shell_quote(write_run("exe_jerk", Break::jerk_spike)), &out) == 1);
  CHECK(out.find("jerk_limit") != std::string::npos);
  CHECK(out.find("left") != std::string::npos);
  CHECK(run_command(std::string(DUET_CHECK_RUN_EXE) + " " + shell_quote(scratch("exe_missing")), &out) == 2);
  CHECK(run_command(std::string(DUET_CHECK_RUN_EXE), &out) == 2);
  // --config overrides run.json's config_path; the lab's reaction bound is printed.
  const fs::path moved = write_run("exe_config", Break::none, [](RunInfo& i) { i.config_path = "/nonexistent/lab.json"; });
  CHECK(run_command(std::string(DUET_CHECK_RUN_EXE) + " " + shell_quote(moved), &out) == 2);
  CHECK(out.find("/nonexistent/lab.json") != std::string::npos);
  CHECK(run_command(std::string(DUET_CHECK_RUN_EXE) + " --config " + shell_quote(lab_of(moved) / "lab.json") + " " +
                        shell_quote(moved), &out) == 0);
  CHECK(out.find("fault_reaction_s 0.4225") != std::string::npos);
  CHECK(run_command(std::string(DUET_CHECK_RUN_EXE) + " " + shell_quote(moved) + " --config", &out) == 2);
}
#endif

#ifdef DUET_SCRIPTS_DIR
TEST_CASE("plot_run.sh: every plot of every episode is a non-empty PNG", "[plots]") {
  if (run_command("command -v gnuplot") != 0) {
    WARN("gnuplot is not installed: plots not tested (apt-get install gnuplot-nox)");
    return;
  }
  const fs::path dir = write_run("plots", Break::none);
  std::string out;
  const int rc = run_command("bash " + shell_quote(fs::path(DUET_SCRIPTS_DIR) / "plot_run.sh") + " " + shell_quote(dir), &out);
  INFO(out);
  REQUIRE(rc == 0);
  const fs::path episode = dir / RunLog::episode_name("stack", duet::test::seed(), 0);
  for (const char* png : {"tracking_error.png", "joint_velocity.png", "distances.png", "haptic.png", "fsm_timeline.png"}) {
    INFO(png);
    CHECK(fs::exists(episode / png));
    CHECK((fs::exists(episode / png) && fs::file_size(episode / png) > 1000));
  }
  // A folder that is not a run: a clear failure.
  CHECK(run_command("bash " + shell_quote(fs::path(DUET_SCRIPTS_DIR) / "plot_run.sh") + " " + shell_quote(scratch("not_a_run")), &out) != 0);
}
#endif
