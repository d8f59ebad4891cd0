// The dual-arm controller in CLOSED LOOP against a kinematic plant with a
// one-tick delay (support/controller_harness.hpp), written from the issue's
// requirements, not from the controller's code:
//   1. both arms follow smooth operator trajectories (measured error);
//   2. targets that cross the arms, drive into the torso or the table, pass
//      through a singularity or leave the workspace give feedback and damped
//      motion, and never a limit violation or a pair below ds_min;
//   3. heartbeat loss, release, panic, a NaN pose and a 0.5 m pose jump give
//      a controlled stop within the limits, and re-engaging starts without a
//      jump;
//   5. a user penalty that returns NaN or doubles the velocity is caught and
//      no limit is violated in the commands actually sent;
// and, from the fuzzer's findings, the tool speed cap's monitor stop.
// The oracle (limits from the URDF's XML, KDL link frames, FCL where exact,
// closed forms for boxes) checks every pair of the collision model at every
// tick. The fuzzer (4.) is in test_controller_fuzz.cpp.

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <functional>
#include <limits>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "support/controller_harness.hpp"
#include "support/seed.hpp"

namespace {
using namespace duet::test;
using duet::ArmState;
using duet::FeedbackCause;
using duet::OperatorSample;
using duet::TickStatus;
using duet::TransitionReason;

/// What the loop saw at one tick.
struct Record {
  std::int64_t tick = 0;
  double t = 0;
  Vector7 q[2], qd[2];
  ArmState state[2] = {ArmState::idle, ArmState::idle};
  duet::ArmFeedback feedback[2];
  std::optional<TransitionReason> transition[2];
  TickStatus status = TickStatus::ok;
  int guard_pair = -1;
  Eigen::Isometry3d tool[2];
};

/// The operator as a function of time [s]: the sample sent then, or none
/// (a dropout). Pure functions of t, so the test can ask for the target at
/// any time.
using Script = std::function<std::optional<OperatorSample>(double)>;

OperatorSample both(const duet::HandInput& l, const duet::HandInput& r) {
  OperatorSample s;
  s.left = l;
  s.right = r;
  return s;
}

/// Released for the first 50 ms, then in the middle: the enabling sequence.
double engage_grip(double t) { return t < 0.05 ? 0.0 : 0.7; }

/// Runs the closed loop for `duration` [s]; `before_tick(t, controller)`
/// may inject faults. The oracle checks every tick.
template <class C>
std::vector<Record> run_loop(C& controller, Oracle& oracle, const Vector7& ql, const Vector7& qr, double duration,
                             const Script& script, const std::function<void(double, C&)>& before_tick = {}) {
  ClosedLoop<C> loop(controller, ql, qr);
  std::int64_t next_sample = 0;
  const auto ticks = static_cast<std::int64_t>(std::llround(duration / kDt));
  std::vector<Record> log;
  log.reserve(static_cast<std::size_t>(ticks));
  for (std::int64_t k = 0; k < ticks; ++k) {
    const std::int64_t now_ns = k * kTickNs;
    while (sample_time_ns(next_sample) <= now_ns) {
      const std::int64_t ts = sample_time_ns(next_sample++);
      if (auto s = script(static_cast<double>(ts) * 1e-9)) loop.send({at_ns(ts), at_ns(ts), *s});
    }
    if (before_tick) before_tick(static_cast<double>(k) * kDt, controller);
    (void)loop.step();
    oracle.check(k, loop.q_at_tick[0], loop.q_at_tick[1], loop.out.left.qd, loop.out.right.qd);
    Record r;
    r.tick = k;
    r.t = static_cast<double>(k) * kDt;
    const duet::ArmOutput<7>* arm_out[2] = {&loop.out.left, &loop.out.right};
    for (int arm = 0; arm < 2; ++arm) {
      r.q[arm] = loop.q_at_tick[arm];
      r.qd[arm] = arm_out[arm]->qd;
      r.state[arm] = arm_out[arm]->state;
      r.feedback[arm] = arm_out[arm]->feedback;
      r.transition[arm] = arm_out[arm]->last_transition;
      r.tool[arm] = oracle.placement().root_T_tool(arm, loop.q_at_tick[arm]);
    }
    r.status = loop.out.status;
    r.guard_pair = loop.out.guard_pair;
    log.push_back(r);
  }
  oracle.check_distances(ticks, loop.q[0], loop.q[1]);
  return log;
}

/// The first tick at which `arm` is ACTIVE at or after `from` [s] (−1: never).
std::int64_t first_active(const std::vector<Record>& log, int arm, double from = 0.0) {
  for (const Record& r : log)
    if (r.t >= from && r.state[arm] == ArmState::active) return r.tick;
  return -1;
}

/// ∫0^τ smoothstep(u / T) du: a path parameter whose speed ramps smoothly
/// from 0 to 1 over T [s] (C¹: no step in the hand's velocity).
double ramped(double tau, double T) {
  if (tau <= 0) return 0;
  if (tau >= T) return T / 2 + (tau - T);
  const double x = tau / T;
  return T * (x * x * x - x * x * x * x / 2);
}

/// 0 → 1 over [t0, t0 + T] with smooth ends.
double blend(double t, double t0, double T) { return smoothstep((t - t0) / T); }

const char* name(FeedbackCause c) { return duet::to_string(c).data(); }

/// Feedback stays in range, every tick.
void check_feedback_range(const std::vector<Record>& log) {
  int bad = 0;
  for (const Record& r : log)
    for (int arm = 0; arm < 2; ++arm)
      if (!(r.feedback[arm].intensity >= 0.0 && r.feedback[arm].intensity <= 1.0)) ++bad;
  CHECK(bad == 0);
}

Oracle::Options fcl_options() {
  Oracle::Options o;
  o.method = DistanceMethod::fcl_where_exact;  // every pair, every tick
  return o;
}

Vector7 forward_left() {
  Vector7 l, r;
  arms_forward(l, r);
  return l;
}
Vector7 forward_right() {
  Vector7 l, r;
  arms_forward(l, r);
  return r;
}
}  // namespace

// ============================================================================ the oracle itself

TEST_CASE("Oracle: KDL places every geometry on the link the model names, FCL is exact for capsules, "
          "GJK's box error is measured, the table is where the issue puts it",
          "[controller][oracle]") {
  const Rig& r = rig();
  const auto& geometries = r.model.geometries();
  KdlPlacement placement(r);
  int table = -1;
  for (std::size_t g = 0; g < geometries.size(); ++g) {
    CAPTURE(g, geometries[g].link);
    if (geometries[g].carrier != duet::Carrier::root) CHECK(placement.joints_above(g) == geometries[g].joint + 1);
    if (geometries[g].link == "table") table = static_cast<int>(g);
  }
  // The table is in the model as given, and its pairs are environment pairs.
  REQUIRE(table >= 0);
  const auto& t = geometries[static_cast<std::size_t>(table)];
  CHECK(t.carrier == duet::Carrier::root);
  CHECK(t.shape.type == duet::ShapeType::box);
  CHECK(t.shape.box_size.isApprox(Eigen::Vector3d(0.8, 1.2, 0.05)));
  CHECK(t.link_T_shape.isApprox(table_obstacle().root_T_shape));
  int table_pairs = 0;
  for (const auto& pair : r.model.pairs()) {
    const bool with_table = pair.a == table || pair.b == table;
    CHECK(r.model.is_environment_pair(pair) == with_table);
    table_pairs += with_table;
  }
  CHECK(table_pairs >= 14);  // every moving arm geometry against it

  // Random configurations within the limits: FCL and the closed forms agree
  // on capsule–capsule to round-off; on boxes GJK is never below the exact
  // distance by more than round-off, and above it by at most ~1 mm.
  std::mt19937_64 rng(seed());
  const ArmLimits L[2] = {read_limits("left_", 1.5, 200), read_limits("right_", 1.5, 200)};
  DistanceOracle distances(r.model);
  std::vector<Eigen::Isometry3d> T;
  double worst_capsule = 0, worst_box_over = 0, worst_box_under = 0;
  int box_pairs = 0;
  for (int trial = 0; trial < 300; ++trial) {
    Vector7 q[2];
    for (int arm = 0; arm < 2; ++arm)
      for (int j = 0; j < 7; ++j) {
        const double lo = std::isfinite(L[arm].q_min[j]) ? L[arm].q_min[j] : -3.0;
        const double hi = std::isfinite(L[arm].q_max[j]) ? L[arm].q_max[j] : 3.0;
        q[arm][j] = std::uniform_real_distribution<double>(lo, hi)(rng);
      }
    placement.place(q[0], q[1], T);
    for (std::size_t p = 0; p < r.model.pairs().size(); ++p) {
      const double exact = distances.pair_distance(p, T, DistanceMethod::closed_form);
      if (exact <= 0.002) continue;  // FCL's unsigned distance says nothing about depth
      const double fcl = distances.pair_distance(p, T, DistanceMethod::fcl_everywhere);
      const auto& pair = r.model.pairs()[p];
      const bool box = geometries[static_cast<std::size_t>(pair.a)].shape.type == duet::ShapeType::box ||
                       geometries[static_cast<std::size_t>(pair.b)].shape.type == duet::ShapeType::box;
      if (box) {
        ++box_pairs;
        worst_box_over = std::max(worst_box_over, fcl - exact);
        worst_box_under = std::max(worst_box_under, exact - fcl);
      } else {
        worst_capsule = std::max(worst_capsule, std::abs(fcl - exact));
      }
    }
  }
  std::printf("oracle: capsule-capsule |FCL - closed form| <= %.2e m; box pairs (%d): GJK above exact by <= %.2e m, "
              "below by <= %.2e m\n",
              worst_capsule, box_pairs, worst_box_over, worst_box_under);
  CHECK(worst_capsule < 1e-9);
  CHECK(worst_box_under < 1e-6);  // the closed-form search is never above the truth by more
  CHECK(worst_box_over < 2e-3);

  // The tools can reach the table: some configuration in the limits puts a
  // tool on its top within 2 cm, over the table's area.
  double best = std::numeric_limits<double>::infinity();
  for (int trial = 0; trial < 20000 && best > 0.02; ++trial) {
    Vector7 q;
    for (int j = 0; j < 7; ++j)
      q[j] = std::isfinite(L[0].q_min[j]) ? std::uniform_real_distribution<double>(L[0].q_min[j], L[0].q_max[j])(rng)
                                          : std::uniform_real_distribution<double>(-3.0, 3.0)(rng);
    const Eigen::Vector3d p = placement.root_T_tool(0, q).translation();
    if (p.x() > 0.4 && p.x() < 1.1 && std::abs(p.y()) < 0.55) best = std::min(best, std::abs(p.z() - kTableTop));
  }
  CHECK(best <= 0.02);
}

// ============================================================================ 1. tracking

namespace {
struct TrackingFigures {
  double max_error = 0, rms_error = 0, max_error_delayed = 0, max_angle = 0;
  bool stayed_active = true;
};

/// Both hands draw circles of radius 5 cm at `speed` [m/s] (left in the y–z
/// plane, right in the x–z plane), after a still start and a smooth ramp.
/// The error is |tool − target| where target = tool at engage + hand
/// displacement since engage (identity VR frame, scale 1), measured from
/// `settle` [s] after the motion starts; "delayed" compares with the target 25 ms
/// earlier (the controller's operator delay), the lag the config asks for.
TrackingFigures track_circles(double speed, double circles, double gain = 0.0, bool feed_forward = true,
                              double settle = 1.0) {
  auto config = default_config();
  if (gain > 0) config.resolved_rate.linear_gain = config.resolved_rate.angular_gain = gain;
  if (!feed_forward) config.feed_forward_window = config.feed_forward_window.zero();
  auto controller = make_controller(config);
  Oracle oracle(fcl_options());
  const double radius = 0.05, omega = speed / radius, t_move = 0.5, ramp = 0.5;
  const double duration = t_move + ramp / 2 + circles * 2 * M_PI / omega + 0.3;
  const auto hand = [&](int arm, double t) -> Eigen::Vector3d {
    const double phi = omega * ramped(t - t_move, ramp);
    const Eigen::Vector3d circle = arm == 0 ? Eigen::Vector3d(0, std::cos(phi) - 1, std::sin(phi))
                                            : Eigen::Vector3d(std::sin(phi), 0, std::cos(phi) - 1);
    return kHand0[arm] + radius * circle;
  };
  const Script script = [&](double t) -> std::optional<OperatorSample> {
    return both(hand_at(hand(0, t), engage_grip(t)), hand_at(hand(1, t), engage_grip(t)));
  };
  const auto log = run_loop(controller, oracle, forward_left(), forward_right(), duration, script);
  INFO(oracle.report());
  REQUIRE(oracle.violations() == 0);
  check_feedback_range(log);

  TrackingFigures f;
  double sum = 0;
  int n = 0;
  for (int arm = 0; arm < 2; ++arm) {
    const std::int64_t engaged = first_active(log, arm);
    REQUIRE(engaged >= 0);
    REQUIRE(log[static_cast<std::size_t>(engaged)].t < t_move);  // engaged while the hand is still
    const Eigen::Isometry3d tool0 = log[static_cast<std::size_t>(engaged)].tool[arm];
    for (const Record& r : log) {
      if (r.tick < engaged) continue;
      if (r.state[arm] != ArmState::active) f.stayed_active = false;
      if (r.t < t_move + settle) continue;
      const Eigen::Vector3d target = tool0.translation() + hand(arm, r.t) - kHand0[arm];
      const Eigen::Vector3d delayed = tool0.translation() + hand(arm, r.t - 0.025) - kHand0[arm];
      const double e = (r.tool[arm].translation() - target).norm();
      f.max_error = std::max(f.max_error, e);
      f.max_error_delayed = std::max(f.max_error_delayed, (r.tool[arm].translation() - delayed).norm());
      f.max_angle = std::max(f.max_angle, Eigen::AngleAxisd(tool0.linear().transpose() * r.tool[arm].linear()).angle());
      sum += e * e;
      ++n;
    }
  }
  f.rms_error = std::sqrt(sum / std::max(n, 1));
  std::printf("tracking %.2f m/s circles, gain %.1f/s: max error %.2f mm (vs 25 ms delayed target %.2f mm), rms %.2f mm, "
              "max orientation error %.4f rad; max |qd|/v_max %.2f, |qdd|/A %.2f, |jerk|/J %.2f; smallest distance %.4f m\n",
              speed, config.resolved_rate.linear_gain, 1e3 * f.max_error, 1e3 * f.max_error_delayed, 1e3 * f.rms_error, f.max_angle,
              oracle.worst_velocity(), oracle.worst_acceleration(), oracle.worst_jerk(),
              std::min(oracle.smallest_self(), oracle.smallest_environment()));
  return f;
}
}  // namespace

TEST_CASE("Tracking: both arms follow 5 cm/s hand circles within 1 cm after settling, in closed loop",
          "[controller][tracking]") {
  const TrackingFigures f = track_circles(0.05, 2.0);
  CHECK(f.stayed_active);
  CHECK(f.max_error < 0.01);
  CHECK(f.max_angle < 0.05);
}

TEST_CASE("Tracking: 20 cm/s hand circles within 3 cm", "[controller][tracking]") {
  const TrackingFigures f = track_circles(0.20, 1.0);
  CHECK(f.stayed_active);
  CHECK(f.max_error < 0.03);
}

TEST_CASE("Tracking: without feed-forward the error is the first-order lag of the closed form, with it, about the "
          "operator delay's",
          "[controller][tracking]") {
  // Closed form: a proportional step moves the tool at K·(target − tool),
  // and the target is the hand τ = 25 ms ago. For a hand on a circle
  // r·e^{iωt} the steady tool is K e^{−iωτ} / (K + iω) · r e^{iωt}, so the
  // error against the hand now is |1 − K e^{−iωτ} / (K + iω)|·r. Feeding
  // the target's velocity forward leaves only the delay: |1 − e^{−iωτ}|·r,
  // plus what the 20 ms finite-difference window adds (bounded here by
  // one more v·window).
  const double r = 0.05, tau = 0.025, window = 0.020;
  for (const double gain : {2.0, 5.0})
    for (const double speed : {0.05, 0.20}) {
      const double omega = speed / r;
      const std::complex<double> i(0.0, 1.0);
      const double lag = std::abs(1.0 - gain * std::exp(-i * omega * tau) / (gain + i * omega)) * r;
      const double delay_only = std::abs(1.0 - std::exp(-i * omega * tau)) * r;
      // Measured after the start's transient (e^{−K t}) has died out: 3 s,
      // then over a whole circle.
      const double settle = 3.0, circles = 1.0 + settle * omega / (2 * M_PI);
      const TrackingFigures without = track_circles(speed, circles, gain, false, settle);
      const TrackingFigures with = track_circles(speed, circles, gain, true, settle);
      std::printf("gain %.0f/s, %.2f m/s: closed-form lag %.2f mm, measured %.2f mm; with feed-forward %.2f mm "
                  "(delay alone %.2f mm)\n",
                  gain, speed, 1e3 * lag, 1e3 * without.max_error, 1e3 * with.max_error, 1e3 * delay_only);
      CHECK(without.stayed_active);
      CHECK(with.stayed_active);
      CHECK(without.max_error == Approx(lag).epsilon(0.15));
      CHECK(with.max_error <= delay_only + speed * window);
    }
}

// ============================================================================ 2. hazards

namespace {
struct Hazard {
  const char* name;
  double duration;
  /// Hand displacement and rotation of each arm at t (from the start pose).
  std::function<Eigen::Vector3d(int, double)> displacement;
  std::function<Eigen::Matrix3d(int, double)> rotation = [](int, double) { return Eigen::Matrix3d::Identity(); };
  std::vector<FeedbackCause> expected;  ///< one of these must be reported, with intensity > 0
  bool left_expected = true, right_expected = true;  ///< on which arms (at least one of those marked)
  /// The scenario must bring a pair this close [m] (or it exercises nothing);
  /// environment: a table pair, else a self pair. Infinite: not checked.
  double must_get_within = std::numeric_limits<double>::infinity();
  bool environment = false;
  Vector7 start_left = forward_left(), start_right = forward_right();
};

void run_hazard(const Hazard& h) {
  const auto config = default_config();
  auto controller = make_controller(config);
  Oracle oracle(fcl_options());
  const Script script = [&](double t) -> std::optional<OperatorSample> {
    return both(hand_at(kHand0[0] + h.displacement(0, t), engage_grip(t), h.rotation(0, t)),
                hand_at(kHand0[1] + h.displacement(1, t), engage_grip(t), h.rotation(1, t)));
  };
  const auto log = run_loop(controller, oracle, h.start_left, h.start_right, h.duration, script);
  INFO(h.name);
  INFO(oracle.report());
  CHECK(oracle.violations() == 0);
  check_feedback_range(log);

  // Feedback: the expected cause on an expected arm, with the command damped.
  int seen = 0, monitor_stops = 0, not_active = 0, guard = 0;
  double peak[2] = {0, 0};
  for (const Record& r : log) {
    monitor_stops += r.status == TickStatus::monitor_stop;
    guard += r.guard_pair >= 0;
    for (int arm = 0; arm < 2; ++arm) {
      if (r.t > 0.2 && r.state[arm] != ArmState::active) ++not_active;
      const bool wanted = arm == 0 ? h.left_expected : h.right_expected;
      if (!wanted) continue;
      if (std::find(h.expected.begin(), h.expected.end(), r.feedback[arm].cause) != h.expected.end() &&
          r.feedback[arm].intensity > 0.0) {
        ++seen;
        peak[arm] = std::max(peak[arm], r.feedback[arm].intensity);
      }
    }
  }
  // The causes reported, for the figures.
  std::string causes;
  for (int arm = 0; arm < 2; ++arm) {
    std::vector<int> count(16, 0);
    for (const Record& r : log) ++count[static_cast<std::size_t>(r.feedback[arm].cause)];
    causes += arm == 0 ? " left:" : " right:";
    for (int c = 0; c < 16; ++c)
      if (count[static_cast<std::size_t>(c)] > 0)
        causes += std::string(" ") + name(static_cast<FeedbackCause>(c)) + "=" + std::to_string(count[static_cast<std::size_t>(c)]);
  }
  const Eigen::Vector3d moved[2] = {log.back().tool[0].translation() - log.front().tool[0].translation(),
                                    log.back().tool[1].translation() - log.front().tool[1].translation()};
  std::printf("hazard %-22s violations %d, smallest self %.4f m, environment %.4f m, expected feedback on %d ticks "
              "(peak intensity L %.2f R %.2f), guard %d ticks, monitor stops %d, max |qd|/v_max %.2f; tools moved "
              "%.3f / %.3f m;%s\n",
              h.name, oracle.violations(), oracle.smallest_self(), oracle.smallest_environment(), seen, peak[0],
              peak[1], guard, monitor_stops, oracle.worst_velocity(), moved[0].norm(), moved[1].norm(), causes.c_str());
  CHECK(seen > 0);
  // Damped motion, not a stop: the soft layers handle it (no monitor stop, no SAFE-STOP).
  CHECK(monitor_stops == 0);
  CHECK(not_active == 0);
  if (std::isfinite(h.must_get_within))
    CHECK((h.environment ? oracle.smallest_environment() : oracle.smallest_self()) < h.must_get_within);
}

/// A straight displacement `to` reached with smooth ends, starting at 0.3 s
/// and lasting |to| / speed.
std::function<Eigen::Vector3d(int, double)> straight(Eigen::Vector3d left_to, Eigen::Vector3d right_to,
                                                     double speed) {
  return [=](int arm, double t) -> Eigen::Vector3d {
    const Eigen::Vector3d& to = arm == 0 ? left_to : right_to;
    const double T = to.norm() / speed;
    return to * blend(t, 0.3, T);
  };
}
}  // namespace

TEST_CASE("Hazard: hands that cross the arms: self-collision feedback, damped, never below ds_min",
          "[controller][hazard]") {
  Hazard h;
  h.name = "cross the arms";
  h.duration = 8.0;
  h.displacement = straight({0.05, -0.7, -0.05}, {0.05, 0.7, 0.05}, 0.1);
  h.expected = {FeedbackCause::self_collision};
  h.must_get_within = 0.05;
  run_hazard(h);
}

TEST_CASE("Hazard: each tool driven at the other's start, fast: self-collision feedback, never below ds_min",
          "[controller][hazard]") {
  Oracle probe(fcl_options());
  Vector7 ql, qr;
  arms_forward(ql, qr);
  const Eigen::Vector3d pl = probe.placement().root_T_tool(0, ql).translation();
  const Eigen::Vector3d pr = probe.placement().root_T_tool(1, qr).translation();
  Hazard h;
  h.name = "head-on 0.3 m/s";
  h.duration = 3.0;
  h.displacement = straight(pr - pl, pl - pr, 0.3);
  h.expected = {FeedbackCause::self_collision};
  h.must_get_within = 0.05;
  run_hazard(h);
}

TEST_CASE("Hazard: hands driven back into the torso: self-collision feedback, never below ds_min",
          "[controller][hazard]") {
  Hazard h;
  h.name = "into the torso";
  h.duration = 8.0;
  h.displacement = straight({-0.65, -0.2, -0.1}, {-0.65, 0.2, -0.1}, 0.1);
  h.expected = {FeedbackCause::self_collision};
  h.must_get_within = 0.05;
  run_hazard(h);
}

TEST_CASE("Hazard: hands driven down through the table: environment feedback, never below ds_min",
          "[controller][hazard]") {
  Hazard h;
  h.name = "into the table";
  h.duration = 8.0;
  h.displacement = straight({0.15, 0.0, -0.75}, {0.15, 0.0, -0.75}, 0.12);
  h.expected = {FeedbackCause::environment};
  h.must_get_within = 0.05;
  h.environment = true;
  run_hazard(h);
}

TEST_CASE("Hazard: a hand that leaves the workspace: out-of-reach (or singularity) feedback, within the limits",
          "[controller][hazard]") {
  Hazard h;
  h.name = "out of reach";
  h.duration = 6.0;
  h.displacement = straight({1.0, 0.3, 0.1}, {0, 0, 0}, 0.25);
  h.expected = {FeedbackCause::out_of_reach, FeedbackCause::singularity};
  h.right_expected = false;
  run_hazard(h);
}

TEST_CASE("Hazard: a target path through the elbow singularity (q4 = 0, the arm straight): singularity feedback, "
          "within the limits",
          "[controller][hazard]") {
  // The target is the tool's pose along a joint path that turns q4 from
  // 0.5 through 0 (the arm straight: the radial direction is lost, w = 0)
  // to −0.5: reachable everywhere, singular in the middle. Expressed as the
  // hand's motion (relative mode, identity VR frame): Δp = p_tool(τ) −
  // p_tool0, R_hand = R_tool(τ) R_tool0ᵀ. (q6 = 0, the wrist joints 5 and 7
  // aligned, is no singularity of this 7-joint arm: w stays 0.056 there.)
  auto probe = std::make_shared<Oracle>(fcl_options());
  Vector7 ql, qr;
  arms_forward(ql, qr);
  ql[3] = 0.5;
  const Eigen::Isometry3d tool0 = probe->placement().root_T_tool(0, ql);
  const auto along = [=](double t) {
    Vector7 q = ql;
    q[3] = 0.5 - 1.0 * blend(t, 0.3, 3.0);
    return probe->placement().root_T_tool(0, q);
  };
  Hazard h;
  h.name = "elbow singularity";
  h.duration = 4.5;
  h.start_left = ql;
  h.displacement = [=](int arm, double t) -> Eigen::Vector3d {
    if (arm == 1) return Eigen::Vector3d::Zero();
    return along(t).translation() - tool0.translation();
  };
  h.rotation = [=](int arm, double t) -> Eigen::Matrix3d {
    if (arm == 1) return Eigen::Matrix3d::Identity();
    return along(t).linear() * tool0.linear().transpose();
  };
  h.expected = {FeedbackCause::singularity, FeedbackCause::out_of_reach};
  h.right_expected = false;
  run_hazard(h);
}

// ============================================================================ 3. stops and re-engaging

namespace {
enum class Fault { heartbeat_loss, release, panic, nan_pose, pose_jump };

const char* fault_name(Fault f) {
  switch (f) {
    case Fault::heartbeat_loss: return "heartbeat loss";
    case Fault::release: return "release";
    case Fault::panic: return "panic";
    case Fault::nan_pose: return "NaN pose";
    case Fault::pose_jump: return "0.5 m jump";
  }
  return "?";
}

struct StopFigures {
  double detect_s = 0;  ///< from the fault to the state change [s]
  double stop_s = 0;    ///< from the fault to a zero command [s]
  double first_qd = 0;  ///< max |q̇| over the first 50 ms after re-engaging [rad/s]
  double drift = 0;     ///< tool displacement over the 0.5 s after re-engaging, hand still [m]
  double follow = 0.03; ///< tool displacement for a 3 cm hand motion after that, the worst arm [m]
};

/// Both hands move (0.15 m/s, away from each other and up) when the fault
/// hits at t_f = 0.8 s. Affected: both arms (heartbeat, release, panic) or
/// the left arm only (NaN, jump; the right keeps following). After the stop
/// the operator holds still, releases fully, grips the middle again (0.7)
/// and, 0.5 s later, moves 3 cm up.
StopFigures stop_and_reengage(Fault fault) {
  const auto config = default_config();
  auto controller = make_controller(config);
  Oracle oracle(fcl_options());
  const double t_f = 0.8, speed = 0.15;
  const double t_release = 1.6, t_regrip = 1.7, t_move = t_regrip + 0.5, t_end = t_move + 1.5;
  const Eigen::Vector3d dir[2] = {Eigen::Vector3d(0.0, 1.0, 1.0).normalized(), Eigen::Vector3d(0.0, -1.0, 1.0).normalized()};
  const bool both_arms = fault == Fault::heartbeat_loss || fault == Fault::release || fault == Fault::panic;
  // Hand paths: moving from 0.3 s; the affected hands stop at t_f (the
  // operator reacts), the other keeps going until 1.4 s.
  const auto hand = [&](int arm, double t) -> Eigen::Vector3d {
    const bool affected = arm == 0 || both_arms;
    const double stop_at = affected ? t_f : 1.4;
    Eigen::Vector3d p = kHand0[arm] + dir[arm] * speed * (ramped(std::min(t, stop_at) - 0.3, 0.2));
    if (fault == Fault::pose_jump && arm == 0 && t >= t_f) p += Eigen::Vector3d(0.5, 0, 0);  // re-registered tracker
    if (t >= t_move) p += Eigen::Vector3d(0, 0, 0.03) * blend(t, t_move, 0.6);
    return p;
  };
  const auto grip = [&](int arm, double t) -> double {
    const bool affected = arm == 0 || both_arms;
    if (t < 0.05) return 0.0;
    if (!affected || t < t_f) return 0.7;
    switch (fault) {
      case Fault::release: return t < t_regrip ? 0.0 : 0.7;
      case Fault::panic:
        if (t < t_release - 0.3) return 1.0;  // squeezed
        if (t < t_release) return 0.7;        // back to the middle: must NOT enable (panic latch)
        return t < t_regrip ? 0.0 : 0.7;
      default:  // held in the middle throughout the fault: must not re-enable on its own
        return t < t_release ? 0.7 : t < t_regrip ? 0.0 : 0.7;
    }
  };
  const Script script = [&](double t) -> std::optional<OperatorSample> {
    if (fault == Fault::heartbeat_loss && t >= t_f && t < t_f + 0.5) return std::nullopt;
    OperatorSample s = both(hand_at(hand(0, t), grip(0, t)), hand_at(hand(1, t), grip(1, t)));
    if (fault == Fault::nan_pose && t >= t_f && t < t_f + 0.012)
      s.left.vr_world_T_hand.translation().x() = std::numeric_limits<double>::quiet_NaN();
    return s;
  };
  const auto log = run_loop(controller, oracle, forward_left(), forward_right(), t_end, script);
  INFO(fault_name(fault));
  INFO(oracle.report());
  CHECK(oracle.violations() == 0);
  check_feedback_range(log);

  StopFigures f;
  const int arms = both_arms ? 2 : 1;
  const ArmState expected_state = fault == Fault::release ? ArmState::idle : ArmState::safe_stop;
  for (int arm = 0; arm < arms; ++arm) {
    CAPTURE(arm);
    // Moving just before the fault (its sample arrives at the tick of t_f).
    const Record& at_fault = log[static_cast<std::size_t>(std::llround(t_f / kDt)) - 1];
    REQUIRE(at_fault.state[arm] == ArmState::active);
    REQUIRE(at_fault.qd[arm].norm() > 0.05);
    // The state change, its reason, and standstill.
    std::int64_t changed = -1, zero = -1;
    for (const Record& r : log) {
      if (r.t < t_f) continue;
      if (changed < 0 && r.state[arm] != ArmState::active) {
        changed = r.tick;
        CHECK(r.state[arm] == expected_state);
        REQUIRE(r.transition[arm].has_value());
        switch (fault) {
          case Fault::heartbeat_loss: CHECK(*r.transition[arm] == TransitionReason::heartbeat_timeout); break;
          case Fault::release: CHECK(*r.transition[arm] == TransitionReason::released); break;
          case Fault::panic: CHECK(*r.transition[arm] == TransitionReason::panic); break;
          default: CHECK(*r.transition[arm] == TransitionReason::fault); break;
        }
      }
      if (changed >= 0 && zero < 0 && r.qd[arm].isZero(0.0)) zero = r.tick;
      if (r.t >= t_regrip) break;
    }
    REQUIRE(changed >= 0);
    REQUIRE(zero >= 0);
    // Once at zero, it stays at zero until the operator re-engages.
    for (const Record& r : log)
      if (r.tick >= zero && r.t < t_regrip) CHECK(r.qd[arm].isZero(0.0));
    // (A controlled stop, never a jump to zero: the oracle's jerk and
    // acceleration checks. After a heartbeat loss the arm has already braked
    // when the timeout fires: no sample after the last, so no target.)
    f.detect_s = std::max(f.detect_s, static_cast<double>(changed) * kDt - t_f);
    f.stop_s = std::max(f.stop_s, static_cast<double>(zero) * kDt - t_f);
    // Not re-enabled by the grip held in the middle (or back from panic).
    for (const Record& r : log)
      if (r.tick > changed && r.t < t_regrip) CHECK(r.state[arm] != ArmState::active);

    // Re-engaging: ACTIVE soon after the middle grip, small first commands,
    // the tool stays put while the hand is still, then follows the new motion.
    const std::int64_t again = first_active(log, arm, t_regrip);
    REQUIRE(again >= 0);
    CHECK(static_cast<double>(again) * kDt - t_regrip < 0.06);
    const Eigen::Vector3d tool_again = log[static_cast<std::size_t>(again)].tool[arm].translation();
    for (const Record& r : log) {
      if (r.tick < again) continue;
      if (r.t < static_cast<double>(again) * kDt + 0.05) f.first_qd = std::max(f.first_qd, r.qd[arm].cwiseAbs().maxCoeff());
      if (r.t < t_move) f.drift = std::max(f.drift, (r.tool[arm].translation() - tool_again).norm());
      CHECK(r.state[arm] == ArmState::active);
    }
    const double follow = (log.back().tool[arm].translation() - tool_again).z();
    if (std::abs(follow - 0.03) > std::abs(f.follow - 0.03)) f.follow = follow;
  }
  if (!both_arms) {
    // The other arm kept following: never left ACTIVE.
    for (const Record& r : log)
      if (r.t > 0.2) CHECK(r.state[1] == ArmState::active);
  }
  std::printf("stop %-15s detected after %5.1f ms, commands zero after %5.1f ms; re-engaged: first 50 ms max |qd| "
              "%.4f rad/s, tool drift %.2f mm, then followed a 30 mm hand motion by %.1f mm\n",
              fault_name(fault), 1e3 * f.detect_s, 1e3 * f.stop_s, f.first_qd, 1e3 * f.drift, 1e3 * f.follow);
  CHECK(f.first_qd < 0.02);
  CHECK(f.drift < 0.005);
  CHECK(std::abs(f.follow - 0.03) < 0.01);
  return f;
}
}  // namespace

TEST_CASE("Stop: heartbeat loss stops both arms inside the envelope, held grip never re-enables, re-engage is smooth",
          "[controller][stop]") {
  const StopFigures f = stop_and_reengage(Fault::heartbeat_loss);
  CHECK(f.detect_s <= 0.100 + 0.012 + 0.002);  // the 100 ms timeout after the last sample (≤ 11.1 ms before t_f)
  CHECK(f.stop_s <= 0.45);
}

TEST_CASE("Stop: dead-man release stops both arms inside the envelope, re-engage is smooth", "[controller][stop]") {
  const StopFigures f = stop_and_reengage(Fault::release);
  CHECK(f.detect_s <= 0.013);
  CHECK(f.stop_s <= 0.35);
}

TEST_CASE("Stop: panic squeeze stops both arms, panic back to the middle never enables, re-engage is smooth",
          "[controller][stop]") {
  const StopFigures f = stop_and_reengage(Fault::panic);
  CHECK(f.detect_s <= 0.013);
  CHECK(f.stop_s <= 0.35);
}

TEST_CASE("Stop: a NaN hand pose stops its arm (the other keeps following), re-engage is smooth",
          "[controller][stop]") {
  const StopFigures f = stop_and_reengage(Fault::nan_pose);
  CHECK(f.detect_s <= 0.013);
  CHECK(f.stop_s <= 0.35);
}

TEST_CASE("Stop: a 0.5 m pose jump mid-motion stops its arm, re-engaging does not move towards the old target",
          "[controller][stop]") {
  const StopFigures f = stop_and_reengage(Fault::pose_jump);
  CHECK(f.detect_s <= 0.013);
  CHECK(f.stop_s <= 0.35);
}

// The hostile review's findings, as regression tests (its reproductions).

namespace {
/// The largest distance [m] the tool of `arm` moved from where it was at t0.
double tool_travel_after(const std::vector<Record>& log, int arm, double t0) {
  const Record* start = nullptr;
  double most = 0.0;
  for (const Record& r : log) {
    if (r.t < t0) continue;
    if (start == nullptr) start = &r;
    most = std::max(most, (r.tool[arm].translation() - start->tool[arm].translation()).norm());
  }
  return most;
}
}  // namespace

TEST_CASE("Stop: a 0.5 m pose jump behind a sample stamped in the future never moves the tool "
          "(relative: the clutch takes it, absolute: SAFE-STOP)",
          "[controller][stop][hostile]") {
  // The hands are still. At 1.0 s sample A (the still pose) arrives stamped
  // 9 ms ahead (inside the tolerance), then B, honestly stamped, 0.5 m up;
  // the stream goes on from there. B re-anchors the stream (A's stamp was
  // from the future), so the validator does not judge B's step.
  for (const auto mode : {duet::MappingMode::relative, duet::MappingMode::absolute}) {
    auto config = default_config();
    Oracle oracle(fcl_options());
    const Vector7 start[2] = {forward_left(), forward_right()};
    if (mode == duet::MappingMode::absolute)
      for (int arm = 0; arm < 2; ++arm) {
        auto& m = arm == 0 ? config.left_mapping : config.right_mapping;
        m.mode = duet::MappingMode::absolute;
        Eigen::Isometry3d hand0 = Eigen::Isometry3d::Identity();
        hand0.translation() = kHand0[arm];
        m.hand_T_tool = hand0.inverse() * oracle.placement().root_T_tool(arm, start[arm]);
      }
    auto controller = make_controller(config);
    const Eigen::Vector3d jump(0.0, 0.0, 0.5);
    const std::int64_t t_a = 1'000'000'000;
    const Script script = [&](double t) -> std::optional<OperatorSample> {
      const bool after = t * 1e9 > static_cast<double>(t_a);
      return both(hand_at(kHand0[0] + (after ? jump : Eigen::Vector3d::Zero()), engage_grip(t)),
                  hand_at(kHand0[1], engage_grip(t)));
    };
    bool sent_a = false, sent_b = false;
    const auto log = run_loop<Controller>(controller, oracle, start[0], start[1], 3.0, script, [&](double t, Controller& c) {
      if (!sent_a && t >= 1.0) {
        sent_a = true;
        (void)c.set_operator(at_ns(t_a + 9'000'000), at_ns(t_a), both(hand_at(kHand0[0], 0.7), hand_at(kHand0[1], 0.7)));
      }
      if (!sent_b && t >= 1.001) {
        sent_b = true;
        (void)c.set_operator(at_ns(t_a + 1'000'000), at_ns(t_a + 1'000'000),
                             both(hand_at(kHand0[0] + jump, 0.7), hand_at(kHand0[1], 0.7)));
      }
    });
    bool stopped = false;
    for (const Record& r : log)
      if (r.t > 1.0 && r.state[0] != ArmState::active) stopped = true;
    const double travel = tool_travel_after(log, 0, 1.0);
    std::printf("future-stamped jump, %s mapping: left tool moved %.4f m, left arm left ACTIVE: %s\n",
                mode == duet::MappingMode::absolute ? "absolute" : "relative", travel, stopped ? "yes" : "no");
    CHECK(oracle.violations() == 0);
    CHECK(travel < 0.01);
    if (mode == duet::MappingMode::absolute) CHECK(stopped);
  }
}

TEST_CASE("Input: an untracked hand's NaN pose and NaN trigger leave the other arm following, "
          "a grip outside 0 … 1 is a fault, not a release",
          "[controller][hostile]") {
  const auto moving = [](int arm, double t) -> Eigen::Vector3d {  // a Vector3d, not an expression on a temporary
    return Eigen::Vector3d(0.0, arm == 0 ? 0.1 : -0.1, 0.1) * std::sin(2.0 * std::max(t - 0.3, 0.0));
  };
  {
    auto controller = make_controller(default_config());
    Oracle oracle(fcl_options());
    const Script script = [&](double t) -> std::optional<OperatorSample> {
      auto left = hand_at(kHand0[0] + moving(0, t), engage_grip(t));
      if (t > 1.0) {
        left.tracked = false;
        left.vr_world_T_hand.translation().x() = std::nan("");
        left.trigger = std::nan("");
      }
      return both(left, hand_at(kHand0[1] + moving(1, t), engage_grip(t)));
    };
    const auto log = run_loop(controller, oracle, forward_left(), forward_right(), 2.5, script);
    int right_active = 0, ticks = 0;
    for (const Record& r : log)
      if (r.t > 1.2) {
        ++ticks;
        right_active += r.state[1] == ArmState::active;
      }
    const double moved = tool_travel_after(log, 1, 1.2);
    std::printf("left hand untracked with a NaN pose: right ACTIVE %d of %d ticks, right tool moved %.3f m\n",
                right_active, ticks, moved);
    CHECK(oracle.violations() == 0);
    CHECK(right_active == ticks);
    CHECK(moved > 0.05);
  }
  for (const double bad : {-3.0, 5.0}) {
    auto controller = make_controller(default_config());
    Oracle oracle(fcl_options());
    const Script script = [&](double t) -> std::optional<OperatorSample> {
      const double grip = t > 1.0 && t < 1.2 ? bad : engage_grip(t);
      return both(hand_at(kHand0[0] + moving(0, t), grip), hand_at(kHand0[1] + moving(1, t), engage_grip(t)));
    };
    const auto log = run_loop(controller, oracle, forward_left(), forward_right(), 2.5, script);
    int active_after = 0;
    for (const Record& r : log) active_after += r.t > 1.05 && r.state[0] == ArmState::active;
    std::printf("grip %.0f for 0.2 s: left ACTIVE ticks after it %d (a fault; back at 0.7 without a release: never)\n",
                bad, active_after);
    CHECK(oracle.violations() == 0);
    CHECK(active_after == 0);
  }
}

// ============================================================================ 5. faulty stages

namespace {
/// A user penalty that misbehaves when told: NaN in the command, or the
/// command doubled. It runs after duet's penalties (the adversarial place).
struct FaultSwitch {
  enum Mode { off, nan, doubled } mode = off;
  int calls = 0;
};
struct FaultyPenalty {
  FaultSwitch* control;
  duet::PenaltyOutcome apply(const duet::PenaltyInput<7>&, duet::DualCommand<7>& qd) noexcept {
    ++control->calls;
    if (control->mode == FaultSwitch::nan) qd[3] = std::numeric_limits<double>::quiet_NaN();
    if (control->mode == FaultSwitch::doubled) qd *= 2.0;
    return {};
  }
};
static_assert(duet::Penalty<FaultyPenalty, 7>);

using FaultyController = duet::DualArmController<7, ManualClock, duet::JointLimitPenalty<7>,
                                                 duet::SingularityPenalty<7>, duet::CollisionPenalty<7>, FaultyPenalty>;

FaultyController make_faulty(FaultSwitch& control) {
  const Rig& r = rig();
  const auto config = default_config();
  auto made = FaultyController::create(r.arms, r.model, config, duet::JointLimitPenalty<7>::create({}).value(),
                                       duet::SingularityPenalty<7>::create(r.arms, {}).value(),
                                       duet::CollisionPenalty<7>::create(r.model, 7, config.collision).value(),
                                       FaultyPenalty{&control});
  REQUIRE(made);
  return std::move(*made);
}

struct FaultyFigures {
  int violations = 0, monitor_stops = 0, safe_stop_ticks = 0, guard_ticks = 0;
  int slowed_ticks = 0;  ///< ticks an arm was slowed for a pair (self or environment feedback)
  double smallest = 0, stop_s = -1;
  [[nodiscard]] bool caught() const { return monitor_stops > 0 || safe_stop_ticks > 0 || guard_ticks > 0 || slowed_ticks > 0; }
};

FaultyFigures run_faulty(FaultSwitch::Mode mode, const std::function<Eigen::Vector3d(int, double)>& displacement,
                         double duration, double t_f, const char* what) {
  FaultSwitch control;
  auto controller = make_faulty(control);
  Oracle oracle(fcl_options());
  const Script script = [&](double t) -> std::optional<OperatorSample> {
    return both(hand_at(kHand0[0] + displacement(0, t), engage_grip(t)),
                hand_at(kHand0[1] + displacement(1, t), engage_grip(t)));
  };
  const auto log = run_loop<FaultyController>(controller, oracle, forward_left(), forward_right(), duration, script,
                                              [&](double t, FaultyController&) {
                                                control.mode = t >= t_f ? mode : FaultSwitch::off;
                                              });
  INFO(what);
  INFO(oracle.report());
  FaultyFigures f;
  f.violations = oracle.violations();
  f.smallest = std::min(oracle.smallest_self(), oracle.smallest_environment());
  for (const Record& r : log) {
    if (r.t < t_f) continue;
    f.monitor_stops += r.status == TickStatus::monitor_stop;
    f.guard_ticks += r.guard_pair >= 0;
    for (int arm = 0; arm < 2; ++arm)
      f.slowed_ticks += r.feedback[arm].cause == FeedbackCause::self_collision ||
                        r.feedback[arm].cause == FeedbackCause::environment;
    f.safe_stop_ticks += r.state[0] == ArmState::safe_stop || r.state[1] == ArmState::safe_stop;
    if (f.stop_s < 0 && r.state[0] != ArmState::active && r.state[1] != ArmState::active && r.qd[0].isZero(0.0) &&
        r.qd[1].isZero(0.0))
      f.stop_s = r.t - t_f;
  }
  CHECK(control.calls > 0);
  const std::string rest = f.stop_s < 0 ? std::string("never (still ACTIVE)") : std::to_string(1e3 * f.stop_s) + " ms";
  std::printf("faulty penalty %-28s violations %d, monitor stops %d, SAFE-STOP ticks %d, guard ticks %d, slowed for a "
              "pair %d, smallest distance %.4f m, both at rest: %s, max |qd|/v_max %.3f |qdd|/A %.3f |jerk|/J %.3f\n",
              what, f.violations, f.monitor_stops, f.safe_stop_ticks, f.guard_ticks, f.slowed_ticks, f.smallest, rest.c_str(),
              oracle.worst_velocity(), oracle.worst_acceleration(), oracle.worst_jerk());
  CHECK(f.violations == 0);
  return f;
}
}  // namespace

TEST_CASE("Faulty stage: a user penalty that returns NaN is caught, the commands sent stay finite and in the limits",
          "[controller][faulty]") {
  const FaultyFigures f = run_faulty(FaultSwitch::nan, straight({0, 0.15, 0.15}, {0, -0.15, 0.15}, 0.15), 2.0, 0.6,
                                     "NaN, in motion");
  CHECK((f.monitor_stops > 0 || f.safe_stop_ticks > 0));
  CHECK(f.stop_s >= 0.0);
  CHECK(f.stop_s <= 0.35);
}

TEST_CASE("Faulty stage: a user penalty that doubles the velocity: no limit is violated in the commands sent",
          "[controller][faulty]") {
  SECTION("fast motion in free space: the hard layer bounds the doubled command") {
    const FaultyFigures f = run_faulty(FaultSwitch::doubled, straight({0, 0.3, 0.2}, {0, -0.3, 0.2}, 0.4), 2.0, 0.4,
                                       "doubled, free space");
    (void)f;
  }
  SECTION("the tools driven at each other: the doubled approach is caught (monitor, SAFE-STOP, the guard or its "
          "slowing)") {
    Oracle probe(fcl_options());
    Vector7 ql, qr;
    arms_forward(ql, qr);
    const Eigen::Vector3d pl = probe.placement().root_T_tool(0, ql).translation();
    const Eigen::Vector3d pr = probe.placement().root_T_tool(1, qr).translation();
    const FaultyFigures f = run_faulty(FaultSwitch::doubled, straight(pr - pl, pl - pr, 0.3), 3.0, 0.3,
                                       "doubled, head-on");
    CHECK(f.caught());
  }
  SECTION("the tools driven into the table: caught, never below ds_min") {
    const FaultyFigures f = run_faulty(FaultSwitch::doubled,
                                       straight({0.15, 0.0, -0.75}, {0.15, 0.0, -0.75}, 0.2), 5.0, 0.3,
                                       "doubled, into the table");
    CHECK(f.caught());
  }
}

// ============================================================================ the tool speed cap

TEST_CASE("Tool speed cap on: fast hand circles keep the tools within the cap and every limit, without a stop",
          "[controller][tool-cap]") {
  // Hands circling (r = 0.1 m) faster than the cap (0.25 m/s, ISO 10218's
  // reduced speed): the joint velocities keep turning, and the limiter's lag
  // must not carry the tool past the cap. The oracle is the tools' own
  // motion: finite differences of their logged poses, tick to tick.
  // (Found by the fuzzer: before the post-limiter check, 0.8 m/s circles
  // reached 0.252 m/s and the monitor stopped the arms.)
  const double speeds[] = {0.4, 0.8, 2.0};
  int total_violations = 0, total_stops = 0;
  double fastest = 0.0, fastest_turn = 0.0;
  for (const double speed : speeds) {
    auto config = default_config();
    config.tool_speed_cap.enabled = true;
    auto controller = make_controller(config);
    Oracle oracle(fcl_options());
    const double radius = 0.1, omega = speed / radius;
    const auto hand = [&](int arm, double t) -> Eigen::Vector3d {
      const double phi = omega * ramped(t - 0.3, 0.2);
      const double sign = arm == 0 ? 1.0 : -1.0;
      return kHand0[arm] + radius * Eigen::Vector3d(std::sin(phi), sign * (1 - std::cos(phi)), 0.0);
    };
    const Script script = [&](double t) -> std::optional<OperatorSample> {
      return both(hand_at(hand(0, t), engage_grip(t)), hand_at(hand(1, t), engage_grip(t)));
    };
    const auto log = run_loop(controller, oracle, forward_left(), forward_right(), 1.5, script);
    int monitor_stops = 0;
    double top = 0.0, top_turn = 0.0;
    for (std::size_t k = 1; k < log.size(); ++k) {
      if (log[k].status == TickStatus::monitor_stop) ++monitor_stops;
      for (int arm = 0; arm < 2; ++arm) {
        const Eigen::Isometry3d& a = log[k - 1].tool[arm];
        const Eigen::Isometry3d& b = log[k].tool[arm];
        top = std::max(top, (b.translation() - a.translation()).norm() / kDt);
        top_turn = std::max(top_turn, Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() / kDt);
      }
    }
    total_violations += oracle.violations();
    total_stops += monitor_stops;
    fastest = std::max(fastest, top);
    fastest_turn = std::max(fastest_turn, top_turn);
    std::printf("tool cap on, %.1f m/s hand circles: fastest tool %.4f m/s, %.4f rad/s; violations %d, monitor stops %d; "
                "max |qdd|/A %.3f |jerk|/J %.3f\n%s",
                speed, top, top_turn, oracle.violations(), monitor_stops, oracle.worst_acceleration(),
                oracle.worst_jerk(), oracle.report().c_str());
  }
  CHECK(total_violations == 0);
  CHECK(total_stops == 0);
  // The finite difference is a chord of the tick's arc: never longer.
  CHECK(fastest <= 0.25 * (1.0 + 1e-6));
  CHECK(fastest_turn <= 1.0 * (1.0 + 1e-6));
  CHECK(fastest > 0.2);  // the cap was reached: the scenario exercised it
}
