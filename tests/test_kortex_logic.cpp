// The Kortex adapter's pure logic (examples/kinova/kortex_logic.hpp), apart
// from the SDK: units against long-double closed forms, wrapping and
// unwrapping against a brute-force search over whole turns, feedback parsing
// against the formulas written out here, the joint map's validation, frame
// ids wrapping at 16 bits, refused commands, the watchdog at exactly its
// timeout, the position-mode integration against q0 + v·t, the 40 Hz pacing
// over a simulated second, and the fault bits against Kinova's published
// table (api_cpp/doc/markdown/enums/ActuatorConfig/SafetyIdentifierBankA.md,
// enums/Base/SafetyIdentifier.md, enums/Common/ArmState.md), transcribed
// here from the documentation, not from the header under test.

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <random>
#include <set>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include "kinova/kortex_logic.hpp"
#include "support/seed.hpp"

namespace {

namespace k = duet::kortex;
using namespace std::chrono_literals;
using Clock = k::Clock;
using k::JointVector;

constexpr long double pi_l = 3.141592653589793238462643383279502884L;
constexpr double not_a_number = std::numeric_limits<double>::quiet_NaN();

Clock::time_point at(std::chrono::nanoseconds t) { return Clock::time_point(t); }

// The oracles' own conversions, in long double (not the header's).
double rad_of(double deg) { return static_cast<double>(static_cast<long double>(deg) * pi_l / 180.0L); }
double deg_of(double rad) { return static_cast<double>(static_cast<long double>(rad) * 180.0L / pi_l); }

k::KortexModel model_with(const k::KortexConfig& config) {
  auto created = k::KortexModel::create(config);
  REQUIRE(created);
  return *created;
}

// The member of {x + 360·k} in (−180, 180], by search over whole turns.
double brute_wrap(double x) {
  for (int turns = -40; turns <= 40; ++turns) {
    const double c = x + 360.0 * turns;
    if (c > -180.0 && c <= 180.0) return c;
  }
  return not_a_number;
}

// The member of {measured + 360·k} nearest to reference, by search.
double brute_nearest(double measured, double reference) {
  double best = not_a_number, best_distance = std::numeric_limits<double>::infinity();
  for (int turns = -40; turns <= 40; ++turns) {
    const double c = measured + 360.0 * turns;
    if (std::abs(c - reference) < best_distance) {
      best_distance = std::abs(c - reference);
      best = c;
    }
  }
  return best;
}

// A well-formed reply of seven actuators at the given positions [deg].
k::RawFeedback raw_at(const std::array<double, 7>& position_deg, Clock::time_point received) {
  k::RawFeedback raw;
  raw.actuator_count = 7;
  for (std::size_t a = 0; a < 7; ++a) raw.actuators[a].position_deg = static_cast<float>(position_deg[a]);
  raw.arm_state = 6;  // ARMSTATE_SERVOING_LOW_LEVEL
  raw.received = received;
  return raw;
}

k::JointFeedback parsed(const k::KortexModel& model, const k::RawFeedback& raw) {
  k::JointFeedback out;
  const auto ok = k::parse_feedback(model, raw, k::JointFeedback{}, out);
  REQUIRE(ok);
  return out;
}

// Kinova's URDF velocity limits [rad/s] (gen3.urdf): 80°/s and 70°/s.
constexpr std::array<double, 7> urdf_speed = {1.3963, 1.3963, 1.3963, 1.3963, 1.2218, 1.2218, 1.2218};

// The tests of the velocity-mode fields say so: position mode is the default.
k::KortexConfig velocity_mode() {
  k::KortexConfig config;
  config.mode = k::ActuatorMode::velocity;
  return config;
}

}  // namespace

TEST_CASE("Degrees and radians: closed forms and round trips", "[kortex][units]") {
  CHECK(k::rad_from_deg(180.0) == Approx(std::numbers::pi).epsilon(1e-16));
  CHECK(k::rad_from_deg(90.0) == Approx(std::numbers::pi / 2).epsilon(1e-16));
  CHECK(k::deg_from_rad(1.0) == Approx(57.29577951308232).epsilon(1e-15));
  CHECK(k::rad_from_deg(80.0) == Approx(1.3962634015954636).epsilon(1e-15));  // a large actuator's 80°/s
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> deg(-1e4, 1e4);
  constexpr double eps = std::numeric_limits<double>::epsilon();
  for (int i = 0; i < 100000; ++i) {
    const double x = deg(rng);
    CAPTURE(x);
    const long double exact = static_cast<long double>(x) * pi_l / 180.0L;
    REQUIRE(std::abs(static_cast<long double>(k::rad_from_deg(x)) - exact) <= 2 * eps * std::abs(exact));
    REQUIRE(std::abs(k::deg_from_rad(k::rad_from_deg(x)) - x) <= 2 * eps * std::abs(x));  // deg → rad → deg
    const double r = k::rad_from_deg(x);
    REQUIRE(std::abs(k::rad_from_deg(k::deg_from_rad(r)) - r) <= 2 * eps * std::abs(r));  // rad → deg → rad
  }
}

TEST_CASE("Wrapping to -180 (excluded) … 180 (included) matches a search over whole turns", "[kortex][units]") {
  CHECK(k::wrap_deg(180.0) == 180.0);
  CHECK(k::wrap_deg(-180.0) == 180.0);
  CHECK(k::wrap_deg(540.0) == 180.0);
  CHECK(k::wrap_deg(360.0) == 0.0);
  CHECK(k::wrap_deg(350.0) == -10.0);
  CHECK(std::isnan(k::wrap_deg(not_a_number)));
  CHECK(std::isnan(k::wrap_deg(std::numeric_limits<double>::infinity())));
  std::mt19937_64 rng(duet::test::seed() + 1);
  std::uniform_real_distribution<double> deg(-5000.0, 5000.0);
  for (int i = 0; i < 100000; ++i) {
    const double x = deg(rng);
    CAPTURE(x);
    const double w = k::wrap_deg(x);
    REQUIRE(w > -180.0);
    REQUIRE(w <= 180.0);
    REQUIRE(w == Approx(brute_wrap(x)).margin(1e-9));
  }
  // The actuator's own range, [0, 360), for the command's position field.
  CHECK(k::actuator_position_field(-10.0) == 350.0f);
  CHECK(k::actuator_position_field(720.5) == 0.5f);
  CHECK(k::actuator_position_field(-1e-20) == 0.0f);          // 360 after rounding is 0
  CHECK(k::actuator_position_field(359.99999999) == 0.0f);    // rounds to 360.0f: 0
  for (int i = 0; i < 100000; ++i) {
    const float f = k::actuator_position_field(deg(rng));
    REQUIRE(f >= 0.0f);
    REQUIRE(f < 360.0f);
  }
}

TEST_CASE("Unwrapping picks the whole turn nearest the reference", "[kortex][units]") {
  std::mt19937_64 rng(duet::test::seed() + 2);
  std::uniform_real_distribution<double> measured(0.0, 360.0), reference(-3000.0, 3000.0);
  for (int i = 0; i < 100000; ++i) {
    const double m = measured(rng), r = reference(rng);
    CAPTURE(m, r);
    const double u = k::unwrap_deg(m, r);
    REQUIRE(u == Approx(brute_nearest(m, r)).margin(1e-9));
    const double turns = (u - m) / 360.0;
    REQUIRE(turns == Approx(std::round(turns)).margin(1e-12));  // the same angle
    REQUIRE(u - r > -180.0);
    REQUIRE(u - r <= 180.0);
  }
  CHECK(k::unwrap_deg(10.0, 350.0) == 370.0);
  CHECK(k::unwrap_deg(350.0, 10.0) == -10.0);
  CHECK(k::unwrap_deg(0.0, 180.0) == 360.0);  // a tie goes to reference + 180
  CHECK(k::unwrap_deg(30.0, not_a_number) == 30.0);    // no reference: the wrapped angle
}

TEST_CASE("The joint map: a permutation of the actuators and signs of ±1", "[kortex][map]") {
  const k::JointMap identity;
  for (int j = 0; j < 7; ++j) {
    CHECK(identity.actuator(j) == j);
    CHECK(identity.sign(j) == 1.0);
  }
  auto made = k::JointMap::create({6, 5, 4, 3, 2, 1, 0}, {1, -1, 1, -1, 1, -1, 1});
  REQUIRE(made);
  CHECK(made->actuator(0) == 6);
  CHECK(made->sign(1) == -1.0);

  auto duplicate = k::JointMap::create({0, 1, 2, 3, 4, 2, 6}, {1, 1, 1, 1, 1, 1, 1});
  REQUIRE_FALSE(duplicate);
  CHECK(duplicate.error().what() == "joint_map.actuator[5]: out of range");
  auto beyond = k::JointMap::create({0, 1, 2, 3, 4, 5, 7}, {1, 1, 1, 1, 1, 1, 1});
  REQUIRE_FALSE(beyond);
  CHECK(beyond.error().what() == "joint_map.actuator[6]: out of range");
  auto negative = k::JointMap::create({-1, 1, 2, 3, 4, 5, 6}, {1, 1, 1, 1, 1, 1, 1});
  REQUIRE_FALSE(negative);
  CHECK(negative.error().what() == "joint_map.actuator[0]: out of range");
  auto zero_sign = k::JointMap::create({0, 1, 2, 3, 4, 5, 6}, {1, 1, 1, 1, 0, 1, 1});
  REQUIRE_FALSE(zero_sign);
  CHECK(zero_sign.error().what() == "joint_map.sign[4]: out of range");
  auto two = k::JointMap::create({0, 1, 2, 3, 4, 5, 6}, {1, 1, 2, 1, 1, 1, 1});
  REQUIRE_FALSE(two);
  CHECK(two.error().what() == "joint_map.sign[2]: out of range");
}

TEST_CASE("The model's configuration is validated", "[kortex][config]") {
  CHECK(k::KortexModel::create(k::KortexConfig{}));
  const auto error_of = [](const k::KortexConfig& config) {
    auto created = k::KortexModel::create(config);
    REQUIRE_FALSE(created);
    return created.error().what();
  };
  k::KortexConfig c;
  c.speed_max[3] = 0.0;
  CHECK(error_of(c) == "kortex.speed_max[3]: out of range");
  c = {};
  c.speed_max[6] = urdf_speed[6] * 1.001;  // above the actuator's own limit
  CHECK(error_of(c) == "kortex.speed_max[6]: out of range");
  c = {};
  c.speed_max[1] = not_a_number;
  CHECK(error_of(c) == "kortex.speed_max[1]: not finite");
  c = {};
  c.period = 0ns;
  CHECK(error_of(c) == "kortex.period: out of range");
  c = {};
  c.command_timeout = 999us;  // shorter than a period: every frame would be late
  CHECK(error_of(c) == "kortex.command_timeout: out of range");
  c = {};
  c.fallback_period = -1ms;
  CHECK(error_of(c) == "kortex.fallback_period: out of range");
  // With a permuted map, a joint's limit is that of the actuator it drives.
  c = {};
  c.joint_map = *k::JointMap::create({6, 1, 2, 3, 4, 5, 0}, {1, 1, 1, 1, 1, 1, 1});
  c.speed_max[0] = 1.3;  // joint 0 drives a small actuator (70°/s = 1.2218 rad/s)
  CHECK(error_of(c) == "kortex.speed_max[0]: out of range");
}

TEST_CASE("Feedback: bounded joints in -pi (excluded) … pi (included), continuous joints follow the last sample", "[kortex][feedback]") {
  const k::KortexModel model = model_with({});
  std::mt19937_64 rng(duet::test::seed() + 3);
  std::uniform_real_distribution<double> deg(0.0, 360.0), step(-100.0, 100.0);
  for (int trial = 0; trial < 2000; ++trial) {
    std::array<double, 7> first{}, second{};
    for (std::size_t a = 0; a < 7; ++a) first[a] = static_cast<float>(deg(rng));
    const k::JointFeedback f1 = parsed(model, raw_at(first, at(1s)));
    for (int j = 0; j < 7; ++j) {  // no previous sample: every joint in (−180°, 180°]
      CAPTURE(trial, j, first[static_cast<std::size_t>(j)]);
      REQUIRE(f1.q[j] == Approx(static_cast<double>(brute_wrap(first[static_cast<std::size_t>(j)]) * pi_l / 180.0L)).margin(1e-12));
    }
    for (std::size_t a = 0; a < 7; ++a) second[a] = static_cast<float>(std::fmod(first[a] + step(rng) + 360.0, 360.0));
    k::JointFeedback f2;
    REQUIRE(k::parse_feedback(model, raw_at(second, at(1s + 1ms)), f1, f2));
    for (int j = 0; j < 7; ++j) {
      const auto a = static_cast<std::size_t>(j);
      CAPTURE(trial, j, first[a], second[a]);
      const double expected_deg = j % 2 == 1 ? brute_wrap(second[a])  // bounded: limits apply
                                             : brute_nearest(second[a], deg_of(f1.q[j]));
      REQUIRE(f2.q[j] == Approx(static_cast<double>(expected_deg * pi_l / 180.0L)).margin(1e-12));
      if (j % 2 == 1) {
        REQUIRE(f2.q[j] > -std::numbers::pi);
        REQUIRE(f2.q[j] <= std::numbers::pi);
      }
    }
  }
  // 350° on joint 1 (bounded) is −10°: inside the ±2.24 rad limits, not 6.1 rad beyond them.
  const k::JointFeedback f = parsed(model, raw_at({0, 350, 0, 200, 0, 0, 0}, at(1s)));
  CHECK(f.q[1] == Approx(-10.0 * std::numbers::pi / 180.0).margin(1e-12));
  CHECK(f.q[3] == Approx(-160.0 * std::numbers::pi / 180.0).margin(1e-12));
}

TEST_CASE("Feedback: a continuous joint turning through 0 degrees unwraps to q0 + v t", "[kortex][feedback]") {
  const k::KortexModel model = model_with({});
  constexpr double start_deg = 300.0, v_deg_s = -79.0;  // joint 6 (continuous), through 0° twice a turn
  k::JointFeedback previous;
  const auto t0 = at(10s);
  for (int i = 0; i <= 10000; ++i) {  // 10 s at 1 kHz: more than two turns
    const double t_s = i * 1e-3;
    const double true_deg = start_deg + v_deg_s * t_s;
    std::array<double, 7> pos{};
    pos[6] = std::fmod(std::fmod(true_deg, 360.0) + 360.0, 360.0);  // what Kortex reports, [0, 360)
    k::RawFeedback raw = raw_at(pos, t0 + std::chrono::milliseconds(i));
    raw.actuators[6].velocity_deg_s = static_cast<float>(v_deg_s);
    k::JointFeedback out;
    REQUIRE(k::parse_feedback(model, raw, previous, out));
    // The first sample is −60° (300° wrapped): q follows true − 360° from there on.
    CAPTURE(i);
    REQUIRE(out.q[6] == Approx(rad_of(true_deg - 360.0)).margin(1e-4));
    REQUIRE(out.qd[6] == Approx(rad_of(v_deg_s)).epsilon(1e-7));
    previous = out;
  }
  CHECK(previous.q[6] == Approx(rad_of(start_deg - 790.0 - 360.0)).margin(1e-4));  // −850°: beyond a turn
}

TEST_CASE("Feedback: signs, actuator order, units and the reply's stamp", "[kortex][feedback]") {
  k::KortexConfig config;
  config.joint_map = *k::JointMap::create({3, 1, 2, 0, 6, 5, 4}, {-1, 1, 1, -1, 1, -1, 1});
  const k::KortexModel model = model_with(config);
  std::mt19937_64 rng(duet::test::seed() + 4);
  std::uniform_real_distribution<double> deg(0.0, 360.0), rate(-80.0, 80.0), torque(-30.0, 30.0);
  for (int trial = 0; trial < 1000; ++trial) {
    k::RawFeedback raw;
    raw.actuator_count = 7;
    for (auto& act : raw.actuators) {
      act.position_deg = static_cast<float>(deg(rng));
      act.velocity_deg_s = static_cast<float>(rate(rng));
      act.torque_nm = static_cast<float>(torque(rng));
    }
    raw.received = at(std::chrono::microseconds(123456789 + trial));
    const k::JointFeedback f = parsed(model, raw);
    CHECK(f.stamp == raw.received);
    CHECK(f.valid);
    for (int j = 0; j < 7; ++j) {
      const auto a = static_cast<std::size_t>(config.joint_map.actuator(j));
      const double s = config.joint_map.sign(j);
      CAPTURE(trial, j);
      REQUIRE(f.q[j] == Approx(static_cast<double>(brute_wrap(s * raw.actuators[a].position_deg) * pi_l / 180.0L)).margin(1e-12));
      REQUIRE(f.qd[j] == Approx(static_cast<double>(s * raw.actuators[a].velocity_deg_s * pi_l / 180.0L)).margin(1e-12));
      REQUIRE(f.tau[j] == s * raw.actuators[a].torque_nm);
      REQUIRE(f.actuator_position_deg[a] == raw.actuators[a].position_deg);
    }
  }
}

TEST_CASE("Feedback: malformed replies are refused, naming the field", "[kortex][feedback]") {
  const k::KortexModel model = model_with({});
  k::RawFeedback raw = raw_at({1, 2, 3, 4, 5, 6, 7}, at(1s));
  k::JointFeedback out;
  raw.actuator_count = 6;
  auto r = k::parse_feedback(model, raw, k::JointFeedback{}, out);
  REQUIRE_FALSE(r);
  CHECK(r.error().what() == "feedback.actuators: wrong size");
  CHECK_FALSE(out.valid);
  raw.actuator_count = 7;
  raw.actuators[2].velocity_deg_s = std::numeric_limits<float>::quiet_NaN();
  r = k::parse_feedback(model, raw, k::JointFeedback{}, out);
  REQUIRE_FALSE(r);
  CHECK(r.error().what() == "feedback.velocity[2]: not finite");
  raw.actuators[2].velocity_deg_s = 0.0f;
  raw.actuators[5].position_deg = std::numeric_limits<float>::infinity();
  r = k::parse_feedback(model, raw, k::JointFeedback{}, out);
  REQUIRE_FALSE(r);
  CHECK(r.error().what() == "feedback.position[5]: not finite");
  // The previous sample may be the output (the driver parses in place).
  raw.actuators[5].position_deg = 5.0f;
  k::JointFeedback in_place = parsed(model, raw);
  raw.actuators[0].position_deg = 359.0f;  // −1°, from +1°: continuous joint 0 goes to −1°, not 359°
  REQUIRE(k::parse_feedback(model, raw, in_place, in_place));
  CHECK(in_place.q[0] == Approx(rad_of(-1.0)).margin(1e-7));
}

TEST_CASE("Frame ids increment and wrap at 65536, as Kortex's frame_id does", "[kortex][frame]") {
  CHECK(k::next_frame_id(0) == 1);
  CHECK(k::next_frame_id(65534) == 65535);
  CHECK(k::next_frame_id(65535) == 0);
  const k::KortexModel model = model_with({});
  const k::JointFeedback feedback = parsed(model, raw_at({10, 20, 30, 40, 50, 60, 70}, at(1s)));
  k::KortexData data;
  k::LowLevelFrame frame;
  k::StampedCommand command{JointVector::Zero(), at(1s)};
  std::uint32_t expected = 0;
  for (int i = 0; i < 3 * 65536 + 10; ++i) {
    expected = (expected + 1) % 65536;
    const k::FrameResult result = k::frame_low_level(model, command, feedback, at(1s), data, frame);
    REQUIRE(result.refusal == k::Refusal::none);
    REQUIRE(frame.frame_id == expected);
    for (const auto& act : frame.actuators) REQUIRE(act.command_id == expected);
  }
}

TEST_CASE("Velocity mode: deg/s per actuator, position field = the measured position", "[kortex][frame]") {
  k::KortexConfig config = velocity_mode();
  config.joint_map = *k::JointMap::create({1, 0, 2, 4, 3, 5, 6}, {1, -1, -1, 1, 1, -1, 1});
  config.speed_max = {1.2, 1.2, 1.2, 1.2, 1.2, 1.2, 1.2};  // ≤ every actuator's own limit
  const k::KortexModel model = model_with(config);
  std::mt19937_64 rng(duet::test::seed() + 5);
  std::uniform_real_distribution<double> deg(0.0, 360.0), qd(-1.2, 1.2);
  k::KortexData data;
  for (int trial = 0; trial < 2000; ++trial) {
    std::array<double, 7> pos{};
    for (auto& p : pos) p = deg(rng);
    const k::JointFeedback feedback = parsed(model, raw_at(pos, at(2s)));
    k::StampedCommand command{JointVector::Zero(), at(2s)};
    for (int j = 0; j < 7; ++j) command.qd[j] = qd(rng);
    k::LowLevelFrame frame;
    REQUIRE(k::frame_low_level(model, command, feedback, at(2s) + 500us, data, frame).refusal == k::Refusal::none);
    for (int j = 0; j < 7; ++j) {
      const auto a = static_cast<std::size_t>(config.joint_map.actuator(j));
      const auto expected = static_cast<float>(config.joint_map.sign(j) * command.qd[j] * 180.0L / pi_l);
      CAPTURE(trial, j);
      REQUIRE(frame.actuators[a].velocity_deg_s == expected);
      REQUIRE(frame.actuators[a].position_deg == static_cast<float>(pos[a]));
    }
  }
}

TEST_CASE("Refused commands give a zero frame and name the joint", "[kortex][frame]") {
  for (const k::ActuatorMode mode : {k::ActuatorMode::velocity, k::ActuatorMode::position}) {
    k::KortexConfig config;
    config.mode = mode;
    const k::KortexModel model = model_with(config);
    const k::JointFeedback feedback = parsed(model, raw_at({10, 20, 30, 40, 50, 60, 70}, at(1s)));
    k::KortexData data;
    k::LowLevelFrame frame, held;
    k::StampedCommand command{JointVector::Constant(0.5), at(1s)};
    REQUIRE(k::frame_low_level(model, command, feedback, at(1s), data, held).refusal == k::Refusal::none);
    const auto check_zero = [&](const k::FrameResult& result, k::Refusal why, int joint, std::string_view names) {
      CAPTURE(static_cast<int>(mode), k::to_string(why));
      CHECK(result.refusal == why);
      CHECK(result.joint == joint);
      CHECK(result.sendable());
      CHECK(k::describe(result).find(names) != std::string::npos);
      for (std::size_t a = 0; a < 7; ++a) {
        CHECK(frame.actuators[a].velocity_deg_s == 0.0f);
        // Velocity mode: the measured position; position mode: where the last frame left it.
        CHECK(frame.actuators[a].position_deg ==
              (mode == k::ActuatorMode::velocity ? feedback.actuator_position_deg[a] : held.actuators[a].position_deg));
      }
    };
    command.qd[3] = not_a_number;
    check_zero(k::frame_low_level(model, command, feedback, at(1s), data, frame), k::Refusal::not_finite, 3, "qd[3] (joint_4)");
    command.qd[3] = -std::numeric_limits<double>::infinity();
    check_zero(k::frame_low_level(model, command, feedback, at(1s), data, frame), k::Refusal::not_finite, 3, "not finite");
    command.qd[3] = 0.5;
    command.qd[5] = urdf_speed[5] * (1 + 1e-12);
    check_zero(k::frame_low_level(model, command, feedback, at(1s), data, frame), k::Refusal::over_speed, 5, "qd[5] (joint_6): over speed");
    command.qd[5] = -urdf_speed[5] * (1 + 1e-12);
    check_zero(k::frame_low_level(model, command, feedback, at(1s), data, frame), k::Refusal::over_speed, 5, "over speed");
    command.qd[5] = -urdf_speed[5];  // exactly at the limit: accepted
    CHECK(k::frame_low_level(model, command, feedback, at(1s), data, frame).refusal == k::Refusal::none);
    // Two bad joints: the first is named.
    command.qd[1] = 99.0;
    command.qd[4] = not_a_number;
    check_zero(k::frame_low_level(model, command, feedback, at(1s), data, frame), k::Refusal::over_speed, 1, "qd[1]");
  }
}

TEST_CASE("The watchdog switches to zero exactly when the command is older than the timeout", "[kortex][watchdog]") {
  const auto arrived = at(100s);
  CHECK(k::command_fresh(arrived, arrived, 3ms));
  CHECK(k::command_fresh(arrived, arrived + 3ms - 1us, 3ms));
  CHECK(k::command_fresh(arrived, arrived + 3ms, 3ms));
  CHECK_FALSE(k::command_fresh(arrived, arrived + 3ms + 1us, 3ms));
  CHECK_FALSE(k::command_fresh(arrived, arrived - 1us, 3ms));  // from the future: not trusted
  CHECK_FALSE(k::command_fresh(Clock::time_point::min(), arrived, 3ms));  // never received
  CHECK_FALSE(k::command_fresh(arrived, Clock::time_point::max(), 3ms));  // no overflow

  const k::KortexModel model = model_with(velocity_mode());  // timeout 3 ms
  k::KortexData data;
  k::LowLevelFrame frame;
  const k::StampedCommand command{JointVector::Constant(0.25), arrived};
  const auto frame_at = [&](Clock::time_point now) {
    const k::JointFeedback feedback = parsed(model, raw_at({0, 0, 0, 0, 0, 0, 0}, now));  // fresh feedback
    return k::frame_low_level(model, command, feedback, now, data, frame);
  };
  CHECK(frame_at(arrived + 3ms - 1us).refusal == k::Refusal::none);
  CHECK(frame.actuators[0].velocity_deg_s == static_cast<float>(deg_of(0.25)));
  CHECK(frame_at(arrived + 3ms).refusal == k::Refusal::none);
  CHECK(frame.actuators[0].velocity_deg_s != 0.0f);
  const k::FrameResult late = frame_at(arrived + 3ms + 1us);
  CHECK(late.refusal == k::Refusal::late_command);
  CHECK(late.joint == -1);
  CHECK(late.sendable());
  for (const auto& act : frame.actuators) CHECK(act.velocity_deg_s == 0.0f);
  // Never received a command: zero from the first frame.
  const k::StampedCommand none{};
  const k::JointFeedback feedback = parsed(model, raw_at({0, 0, 0, 0, 0, 0, 0}, arrived));
  CHECK(k::frame_low_level(model, none, feedback, arrived, data, frame).refusal == k::Refusal::late_command);
}

TEST_CASE("Without fresh feedback the frame is zero, without any it is not sent", "[kortex][watchdog]") {
  const k::KortexModel model = model_with(velocity_mode());
  k::KortexData data;
  k::LowLevelFrame frame;
  const auto now = at(50s);
  const k::StampedCommand command{JointVector::Constant(0.1), now};
  k::JointFeedback feedback = parsed(model, raw_at({1, 2, 3, 4, 5, 6, 7}, now - 3ms));
  CHECK(k::frame_low_level(model, command, feedback, now, data, frame).refusal == k::Refusal::none);
  feedback.stamp = now - 3ms - 1us;
  const k::FrameResult stale = k::frame_low_level(model, command, feedback, now, data, frame);
  CHECK(stale.refusal == k::Refusal::stale_feedback);
  CHECK(stale.sendable());
  for (const auto& act : frame.actuators) CHECK(act.velocity_deg_s == 0.0f);
  const std::uint32_t id = data.frame_id;
  const k::FrameResult none = k::frame_low_level(model, command, k::JointFeedback{}, now, data, frame);
  CHECK(none.refusal == k::Refusal::no_feedback);
  CHECK_FALSE(none.sendable());
  CHECK(data.frame_id == id);  // no frame: no id spent
}

TEST_CASE("Position mode advances the position field by v dt from the measured start", "[kortex][frame]") {
  k::KortexConfig config;
  config.mode = k::ActuatorMode::position;
  config.joint_map = *k::JointMap::create({0, 1, 2, 3, 4, 5, 6}, {1, -1, 1, 1, 1, 1, -1});
  const k::KortexModel model = model_with(config);
  std::mt19937_64 rng(duet::test::seed() + 6);
  std::uniform_real_distribution<double> jitter_us(700.0, 1300.0), qd(-1.2, 1.2);
  const std::array<double, 7> start = {355.0, 2.0, 180.0, 90.0, 0.5, 270.0, 359.5};
  JointVector v;
  for (int j = 0; j < 7; ++j) v[j] = qd(rng);
  k::KortexData data;
  k::LowLevelFrame frame;
  const auto t0 = at(7s);
  auto now = t0;
  const k::JointFeedback first = parsed(model, raw_at(start, t0));
  REQUIRE(k::frame_low_level(model, {v, now}, first, now, data, frame).refusal == k::Refusal::none);
  for (std::size_t a = 0; a < 7; ++a) CHECK(frame.actuators[a].position_deg == static_cast<float>(start[a]));
  for (const auto& act : frame.actuators) CHECK(act.velocity_deg_s == 0.0f);  // as Kinova's example: position only
  while (now - t0 < 1s) {  // a second of jittered frames (feedback kept fresh, its position unused)
    now += std::chrono::microseconds(static_cast<std::int64_t>(jitter_us(rng)));
    k::JointFeedback fb = first;
    fb.stamp = now;
    REQUIRE(k::frame_low_level(model, {v, now}, fb, now, data, frame).refusal == k::Refusal::none);
  }
  const double elapsed_s = std::chrono::duration<double>(now - t0).count();
  for (int j = 0; j < 7; ++j) {
    const auto a = static_cast<std::size_t>(j);
    const double expected = std::fmod(std::fmod(start[a] + config.joint_map.sign(j) * deg_of(v[j]) * elapsed_s, 360.0) + 360.0, 360.0);
    CAPTURE(j, expected, frame.actuators[a].position_deg);
    double diff = std::abs(frame.actuators[a].position_deg - expected);
    diff = std::min(diff, 360.0 - diff);
    CHECK(diff < 1e-3);
  }
  // A stall of 50 ms advances only two periods' worth: the arm lags, never jumps.
  const float before = frame.actuators[0].position_deg;
  now += 50ms;
  k::JointFeedback fb = first;
  fb.stamp = now;
  REQUIRE(k::frame_low_level(model, {v, now}, fb, now, data, frame).refusal == k::Refusal::none);
  double step = std::abs(frame.actuators[0].position_deg - before);
  step = std::min(step, 360.0 - step);
  // Two float fields below 360°, each rounded by at most half an ulp (2^-16 °).
  CHECK(step == Approx(std::abs(deg_of(v[0])) * 2e-3).margin(2 * std::ldexp(1.0, -16)));
}

TEST_CASE("The high-level fallback: JointSpeeds in deg/s by joint identifier, refused alike", "[kortex][fallback]") {
  k::KortexConfig config;
  config.joint_map = *k::JointMap::create({0, 2, 1, 3, 4, 5, 6}, {1, 1, -1, 1, 1, 1, 1});
  const k::KortexModel model = model_with(config);
  k::JointSpeedsFrame frame;
  k::StampedCommand command{JointVector::Zero(), at(5s)};
  command.qd << 0.1, 0.2, 0.3, -0.4, 0.5, -0.6, 0.7;
  REQUIRE(k::frame_joint_speeds(model, command, at(5s) + 3ms, frame).refusal == k::Refusal::none);
  CHECK(frame.moving());
  CHECK(frame.speed_deg_s[0] == static_cast<float>(0.1 * 180.0L / pi_l));
  CHECK(frame.speed_deg_s[2] == static_cast<float>(0.2 * 180.0L / pi_l));   // joint 1 drives actuator 2
  CHECK(frame.speed_deg_s[1] == static_cast<float>(-0.3 * 180.0L / pi_l));  // joint 2 drives actuator 1, sign −1
  CHECK(k::frame_joint_speeds(model, command, at(5s) + 3ms + 1us, frame).refusal == k::Refusal::late_command);
  CHECK_FALSE(frame.moving());
  command.qd[6] = 2.0;
  const k::FrameResult over = k::frame_joint_speeds(model, command, at(5s), frame);
  CHECK(over.refusal == k::Refusal::over_speed);
  CHECK(over.joint == 6);
  for (const float s : frame.speed_deg_s) CHECK(s == 0.0f);
}

TEST_CASE("40 Hz pacing sends 40 +- 1 commands over a simulated second, and never bursts", "[kortex][fallback]") {
  const std::chrono::nanoseconds period = 25ms;
  std::mt19937_64 rng(duet::test::seed() + 7);
  for (const bool jittered : {false, true}) {
    std::uniform_int_distribution<std::int64_t> poll_us(500, 1500);
    auto next_due = Clock::time_point::min();  // nothing sent yet: send at once
    auto now = at(1000s);
    const auto end = now + 1s;
    int sent = 0;
    std::vector<Clock::time_point> sends;
    while (now < end) {
      const k::PaceStep step = k::pace(next_due, now, period);
      if (step.send) {
        ++sent;
        sends.push_back(now);
      }
      next_due = step.next_due;
      now += jittered ? std::chrono::microseconds(poll_us(rng)) : std::chrono::microseconds(1000);
    }
    CAPTURE(jittered, sent);
    CHECK(sent >= 39);
    CHECK(sent <= 41);
    for (std::size_t i = 1; i < sends.size(); ++i) CHECK(sends[i] - sends[i - 1] >= period - 1500us);
    // A 200 ms stall: one send when it ends, then the 40 Hz rhythm again (no catching up).
    now += 200ms;
    const k::PaceStep after = k::pace(next_due, now, period);
    CHECK(after.send);
    CHECK(after.next_due == now + period);
    CHECK_FALSE(k::pace(after.next_due, now + 1ms, period).send);
  }
}

TEST_CASE("The fallback stops at once when the command goes late, not at the next slot", "[kortex][fallback]") {
  const std::chrono::nanoseconds period = 25ms, timeout = 3ms;
  auto next_due = Clock::time_point::min();
  auto now = at(2000s);
  const auto last_command = now + 510ms;  // the controller's last command
  bool last_sent_moving = false;
  std::vector<std::pair<Clock::time_point, bool>> sends;  // (when, moving)
  for (int i = 0; i < 1000; ++i, now += 1ms) {
    const bool fresh = k::command_fresh(std::min(now, last_command), now, timeout);
    const k::PaceStep step = k::fallback_step(next_due, now, period, fresh, last_sent_moving);
    next_due = step.next_due;
    if (step.send) {
      last_sent_moving = fresh;  // a fresh command moves, a late one is zero
      sends.emplace_back(now, fresh);
    }
  }
  // The first zero goes out on the first poll after the timeout (1 ms after it), not up to 25 ms later.
  const auto first_zero = std::find_if(sends.begin(), sends.end(), [](const auto& s) { return !s.second; });
  REQUIRE(first_zero != sends.end());
  CHECK(first_zero->first == last_command + timeout + 1ms);
  const auto moving_sends = std::count_if(sends.begin(), sends.end(), [](const auto& s) { return s.second; });
  CHECK(moving_sends >= 20);
  CHECK(moving_sends <= 22);  // 510 ms at 40 Hz
}

TEST_CASE("Actuator fault bits decode to Kinova's names", "[kortex][faults]") {
  // Kinova's documentation (enums/ActuatorConfig/SafetyIdentifierBankA.md): value → name.
  const std::vector<std::pair<std::uint32_t, std::string_view>> documented = {
      {0x1, "FOLLOWING_ERROR"},          {0x2, "MAXIMUM_VELOCITY"},
      {0x4, "JOINT_LIMIT_HIGH"},         {0x8, "JOINT_LIMIT_LOW"},
      {0x10, "STRAIN_GAUGE_MISMATCH"},   {0x20, "MAXIMUM_TORQUE"},
      {0x40, "UNRELIABLE_ABSOLUTE_POSITION"}, {0x80, "MAGNETIC_POSITION"},
      {0x100, "HALL_POSITION"},          {0x200, "HALL_SEQUENCE"},
      {0x400, "INPUT_ENCODER_HALL_MISMATCH"}, {0x800, "INPUT_ENCODER_INDEX_MISMATCH"},
      {0x1000, "INPUT_ENCODER_MAGNETIC_MISMATCH"}, {0x2000, "MAXIMUM_MOTOR_CURRENT"},
      {0x4000, "MOTOR_CURRENT_MISMATCH"}, {0x8000, "MAXIMUM_VOLTAGE"},
      {0x10000, "MINIMUM_VOLTAGE"},      {0x20000, "MAXIMUM_MOTOR_TEMPERATURE"},
      {0x40000, "MAXIMUM_CORE_TEMPERATURE"}, {0x80000, "NON_VOLATILE_MEMORY_CORRUPTED"},
      {0x100000, "MOTOR_DRIVER_FAULT"},  {0x200000, "EMERGENCY_LINE_ASSERTED"},
      {0x400000, "COMMUNICATION_TICK_LOST"}, {0x800000, "WATCHDOG_TRIGGERED"},
      {0x1000000, "UNRELIABLE_CAPACITIVE_SENSOR"}, {0x2000000, "UNEXPECTED_GEAR_RATIO"},
      {0x4000000, "HALL_MAGNETIC_MISMATCH"}};
  for (const auto& [mask, name] : documented) {
    CAPTURE(mask);
    CHECK(k::fault_name(k::actuator_fault_bits, mask) == name);
  }
  // Several bits: every name, in bit order; an unknown bit is reported, not dropped.
  std::vector<std::pair<std::uint32_t, std::string_view>> seen;
  k::for_each_fault(k::actuator_fault_bits, 0x1u | 0x20u | 0x200000u | 0x80000000u,
                    [&](std::uint32_t mask, std::string_view name) { seen.emplace_back(mask, name); });
  REQUIRE(seen.size() == 4);
  CHECK(seen[0] == std::pair<std::uint32_t, std::string_view>{0x1, "FOLLOWING_ERROR"});
  CHECK(seen[1] == std::pair<std::uint32_t, std::string_view>{0x20, "MAXIMUM_TORQUE"});
  CHECK(seen[2] == std::pair<std::uint32_t, std::string_view>{0x200000, "EMERGENCY_LINE_ASSERTED"});
  CHECK(seen[3] == std::pair<std::uint32_t, std::string_view>{0x80000000u, ""});
  // The tables: one bit per entry, no bit or name twice.
  for (const auto table : {std::span<const k::FaultBit>(k::actuator_fault_bits), std::span<const k::FaultBit>(k::base_fault_bits)}) {
    std::set<std::uint32_t> masks;
    std::set<std::string_view> names;
    for (const k::FaultBit& bit : table) {
      CHECK(std::popcount(bit.mask) == 1);
      CHECK(masks.insert(bit.mask).second);
      CHECK(names.insert(bit.name).second);
    }
  }
}

TEST_CASE("Base fault bits and arm states decode to Kinova's names", "[kortex][faults]") {
  // enums/Base/SafetyIdentifier.md
  CHECK(k::fault_name(k::base_fault_bits, 0x10) == "JOINT_FAULT");
  CHECK(k::fault_name(k::base_fault_bits, 0x1) == "FIRMWARE_UPDATE_FAILURE");
  CHECK(k::fault_name(k::base_fault_bits, 0x400) == "UNABLE_TO_REACH_POSE");
  CHECK(k::fault_name(k::base_fault_bits, 0x800000) == "EMERGENCY_STOP_ACTIVATED");
  CHECK(k::fault_name(k::base_fault_bits, 0x1000000) == "EMERGENCY_LINE_ACTIVATED");
  CHECK(k::fault_name(k::base_fault_bits, 0x40000000) == "ARM_INTO_ILLEGAL_POSITION");
  CHECK(k::fault_name(k::base_fault_bits, 0x3) == "");  // not a single bit
  // enums/Common/ArmState.md
  CHECK(k::to_string(k::KortexArmState{4}) == "ARMSTATE_IN_FAULT");
  CHECK(k::to_string(k::KortexArmState{6}) == "ARMSTATE_SERVOING_LOW_LEVEL");
  CHECK(k::to_string(k::KortexArmState{7}) == "ARMSTATE_SERVOING_READY");
  CHECK(k::to_string(k::KortexArmState{2}) == "ARMSTATE_IDLE");
  CHECK(k::to_string(k::KortexArmState{42}) == "unknown");
  CHECK(k::accepts_low_level(k::KortexArmState{6}));
  CHECK_FALSE(k::accepts_low_level(k::KortexArmState{4}));
  CHECK(k::accepts_high_level(k::KortexArmState{7}));
  CHECK_FALSE(k::accepts_high_level(k::KortexArmState{6}));
}

TEST_CASE("Feedback decodes faults by duet joint", "[kortex][faults]") {
  k::KortexConfig config;
  config.joint_map = *k::JointMap::create({0, 1, 4, 3, 2, 5, 6}, {1, 1, 1, 1, 1, 1, 1});
  config.speed_max.fill(1.2);  // joint 2 now drives a small actuator (70°/s)
  const k::KortexModel model = model_with(config);
  k::RawFeedback raw = raw_at({0, 0, 0, 0, 0, 0, 0}, at(1s));
  k::JointFeedback f = parsed(model, raw);
  CHECK_FALSE(f.faults.in_fault());
  CHECK(f.faults.first_faulted_joint() == -1);
  raw.actuators[2].fault_bank_a = 0x1 | 0x20;  // actuator 2 drives duet joint 4
  raw.actuators[6].fault_bank_b = 0x8;
  raw.arm_state = 4;
  raw.base_fault_bank_a = 0x10;
  f = parsed(model, raw);
  CHECK(f.faults.in_fault());
  CHECK(f.faults.arm_state == k::KortexArmState::in_fault);
  CHECK(f.faults.joint_bank_a[4] == 0x21u);
  CHECK(f.faults.joint_bank_b[6] == 0x8u);
  CHECK(f.faults.first_faulted_joint() == 4);
  const std::string text = k::describe(f.faults);
  CAPTURE(text);
  CHECK(text.find("ARMSTATE_IN_FAULT") != std::string::npos);
  CHECK(text.find("JOINT_FAULT") != std::string::npos);
  CHECK(text.find("qd[4] (joint_5): FOLLOWING_ERROR MAXIMUM_TORQUE") != std::string::npos);
  CHECK(text.find("qd[6] (joint_7): bank B 0x8") != std::string::npos);
  // An arm in fault with no bit set is still in fault; bits with the arm servoing are too.
  k::FaultReport state_only;
  state_only.arm_state = k::KortexArmState::in_fault;
  CHECK(state_only.in_fault());
  k::FaultReport bits_only;
  bits_only.arm_state = k::KortexArmState::servoing_low_level;
  bits_only.base_bank_b = 1;
  CHECK(bits_only.in_fault());
}

TEST_CASE("Gripper closing maps to Kortex's percent, refusing what is not in 0 … 1", "[kortex][gripper]") {
  CHECK(*k::gripper_percent(0.0) == 0.0f);
  CHECK(*k::gripper_percent(1.0) == 100.0f);
  CHECK(*k::gripper_percent(0.25) == 25.0f);
  CHECK(k::gripper_percent(not_a_number).error().what() == "gripper.closing: not finite");
  CHECK(k::gripper_percent(-0.01).error().what() == "gripper.closing: out of range");
  CHECK(k::gripper_percent(1.01).error().what() == "gripper.closing: out of range");
  const k::KortexModel model = model_with({});
  k::RawFeedback raw = raw_at({0, 0, 0, 0, 0, 0, 0}, at(1s));
  CHECK(std::isnan(parsed(model, raw).gripper));  // no gripper
  raw.gripper_position_percent = 40.0f;
  CHECK(parsed(model, raw).gripper == Approx(0.4));
}
