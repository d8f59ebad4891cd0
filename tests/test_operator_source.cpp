// The operator sources of issue 11: the scripted operator (a 90 Hz stream of
// the script's minimum-jerk motion, with tremor, latency and dropouts), the
// adversarial operator, the replay file and the fault injector. Oracles come
// from the requirements: the minimum-jerk polynomial and the slerp formula
// are written out here, the tremor is measured with a DFT written here, the
// dropout rate against binomial bounds.

#include <algorithm>
#include <bit>
#include <cmath>
#include <complex>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <Eigen/Geometry>

#include "support/seed.hpp"
#include <teleop/operator_source.hpp>
#include <teleop/replay_file.hpp>

namespace {

using duet::teleop::AdversarialConfig;
using duet::teleop::AdversarialOperator;
using duet::teleop::Fault;
using duet::teleop::FaultInjector;
using duet::teleop::FaultKind;
using duet::teleop::FaultPlan;
using duet::teleop::HandKeyframe;
using duet::teleop::OperatorFeedback;
using duet::teleop::OperatorSource;
using duet::teleop::ReplayErrorCode;
using duet::teleop::ReplayRecorder;
using duet::teleop::ReplaySource;
using duet::teleop::ScriptedOperator;
using duet::teleop::ScriptedOperatorConfig;
using duet::teleop::TaskScript;
using duet::teleop::TimedSample;

constexpr double rate_hz = 90.0;

Eigen::Isometry3d pose(const Eigen::Vector3d& p, const Eigen::Quaterniond& q) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = p;
  return T;
}

HandKeyframe key(double t, const Eigen::Vector3d& p, const Eigen::Quaterniond& q, double grip, double trigger) {
  return HandKeyframe{t, pose(p, q), grip, trigger};
}

// The test's script: keyframe times are multiples of 1/90 s, so samples land
// on them. The left hand moves from 0.3 s to 2.5 s; the right one only from
// 0.5 s to 2.0 s (it holds before and after).
TaskScript test_script() {
  const Eigen::Quaterniond q0(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()));
  const Eigen::Quaterniond q1(Eigen::AngleAxisd(1.4, Eigen::Vector3d(-1, 0.5, 2).normalized()));
  const Eigen::Quaterniond q2(Eigen::AngleAxisd(2.6, Eigen::Vector3d(0.2, -1, 0.3).normalized()));
  TaskScript s;
  s.name = "test";
  s.left = {key(0.0, {0.45, 0.25, 1.0}, q0, 0.0, 0.0), key(0.3, {0.45, 0.25, 1.0}, q0, 0.7, 0.0),
            key(1.3, {0.60, 0.10, 0.90}, q1, 0.7, 1.0), key(2.5, {0.40, 0.30, 1.10}, q2, 0.0, 0.5)};
  s.right = {key(0.5, {0.45, -0.25, 1.0}, q1, 0.0, 0.0), key(2.0, {0.55, -0.05, 0.85}, q0, 0.7, 1.0)};
  s.duration_s = 3.0;
  return s;
}

// ---- the oracle: the requirement's minimum-jerk profile and slerp ----
struct Expected {
  Eigen::Vector3d p;
  Eigen::Matrix3d R;
  double grip;
  double trigger;
};

Eigen::Quaterniond oracle_slerp(Eigen::Quaterniond a, Eigen::Quaterniond b, double s) {
  a.normalize();
  b.normalize();
  double d = a.coeffs().dot(b.coeffs());
  if (d < 0.0) {
    b.coeffs() = -b.coeffs();
    d = -d;
  }
  if (d > 1.0 - 1e-12) return a;  // (not used by the test script's keys)
  const double theta = std::acos(std::min(1.0, d));
  Eigen::Quaterniond out;
  out.coeffs() = (std::sin((1.0 - s) * theta) * a.coeffs() + std::sin(s * theta) * b.coeffs()) / std::sin(theta);
  return out;
}

Expected oracle(const std::vector<HandKeyframe>& keys, double t) {
  const auto at = [](const HandKeyframe& k) {
    return Expected{k.world_T_tool.translation(), k.world_T_tool.linear(), k.grip, k.trigger};
  };
  if (t <= keys.front().t_s) return at(keys.front());
  if (t >= keys.back().t_s) return at(keys.back());
  std::size_t i = 0;
  while (!(keys[i].t_s <= t && t < keys[i + 1].t_s)) ++i;
  const HandKeyframe& a = keys[i];
  const HandKeyframe& b = keys[i + 1];
  const double tau = (t - a.t_s) / (b.t_s - a.t_s);
  const double s = 10 * std::pow(tau, 3) - 15 * std::pow(tau, 4) + 6 * std::pow(tau, 5);
  Expected e;
  e.p = a.world_T_tool.translation() + s * (b.world_T_tool.translation() - a.world_T_tool.translation());
  e.R = oracle_slerp(Eigen::Quaterniond(a.world_T_tool.linear()), Eigen::Quaterniond(b.world_T_tool.linear()), s)
            .toRotationMatrix();
  e.grip = a.grip;  // switches at the later keyframe
  e.trigger = a.trigger;
  return e;
}

std::vector<TimedSample> drain(OperatorSource& source, double until_s) {
  std::vector<TimedSample> out;
  source.poll(until_s, out);
  return out;
}

ScriptedOperatorConfig noiseless() { return ScriptedOperatorConfig::noiseless(); }

// A long script (the hand sweeps back and forth), for the statistics.
TaskScript long_script(double duration_s) {
  TaskScript s;
  s.name = "long";
  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitY()));
  for (int i = 0; 2.0 * i <= duration_s; ++i) {
    const double t = 2.0 * i;
    const double y = (i % 2 == 0) ? 0.2 : 0.35;
    s.left.push_back(key(t, {0.5, y, 1.0}, q, 0.7, 0.0));
    s.right.push_back(key(t, {0.5, -y, 1.0}, q, 0.7, 0.0));
  }
  s.duration_s = duration_s;
  return s;
}

}  // namespace

TEST_CASE("scripted operator, no noise: the script's minimum-jerk motion sampled at k/90 s", "[operator]") {
  const TaskScript script = test_script();
  auto made = ScriptedOperator::create(script, noiseless(), duet::test::seed());
  REQUIRE(made.has_value());
  ScriptedOperator& op = *made;
  CHECK_FALSE(op.finished(2.99));
  CHECK_FALSE(op.finished(3.5));  // not polled there yet: the last sample is still to hand out
  const std::vector<TimedSample> samples = drain(op, 10.0);
  CHECK(op.finished(3.0 + 1e-9));

  REQUIRE(samples.size() == 271);  // k = 0 … 270, t = 3.0 included
  for (std::size_t k = 0; k < samples.size(); ++k) {
    const TimedSample& s = samples[k];
    INFO("k = " << k);
    CHECK(std::abs(s.stamp_s - static_cast<double>(k) / rate_hz) < 1e-12);
    CHECK(s.arrival_s == s.stamp_s);
    const Expected l = oracle(script.left, s.stamp_s);
    const Expected r = oracle(script.right, s.stamp_s);
    CHECK((s.sample.left.vr_world_T_hand.translation() - l.p).norm() < 1e-12);
    CHECK((s.sample.left.vr_world_T_hand.linear() - l.R).norm() < 1e-12);
    CHECK((s.sample.right.vr_world_T_hand.translation() - r.p).norm() < 1e-12);
    CHECK((s.sample.right.vr_world_T_hand.linear() - r.R).norm() < 1e-12);
    CHECK(s.sample.left.grip == l.grip);
    CHECK(s.sample.left.trigger == l.trigger);
    CHECK(s.sample.right.grip == r.grip);
    CHECK(s.sample.right.trigger == r.trigger);
    CHECK(s.sample.left.tracked);
    CHECK(s.sample.right.tracked);
  }

  // Endpoints exact: at a keyframe's time the sample is that keyframe (its
  // grip and trigger included), and holds before the first and after the last.
  const auto sample_at = [&](double t) -> const TimedSample& {
    return samples[static_cast<std::size_t>(std::lround(t * rate_hz))];
  };
  for (const auto* hand : {&script.left, &script.right}) {
    const bool is_left = hand == &script.left;
    for (const HandKeyframe& k : *hand) {
      const auto& h = is_left ? sample_at(k.t_s).sample.left : sample_at(k.t_s).sample.right;
      CHECK(h.vr_world_T_hand.matrix() == k.world_T_tool.matrix());
      CHECK(h.grip == k.grip);
      CHECK(h.trigger == k.trigger);
    }
  }
  CHECK(sample_at(0.0).sample.right.vr_world_T_hand.matrix() == script.right.front().world_T_tool.matrix());
  CHECK(sample_at(0.4).sample.right.vr_world_T_hand.matrix() == script.right.front().world_T_tool.matrix());
  CHECK(sample_at(2.7).sample.right.vr_world_T_hand.matrix() == script.right.back().world_T_tool.matrix());
  CHECK(sample_at(3.0).sample.left.vr_world_T_hand.matrix() == script.left.back().world_T_tool.matrix());

  // Velocity at the interior keyframe 1.3 s ~ 0 (central differences over one
  // sample), against the adjacent segments' peak speed 1.875 d / T.
  const double h = 1.0 / rate_hz;
  const Eigen::Vector3d v_key = (sample_at(1.3 + h).sample.left.vr_world_T_hand.translation() -
                                 sample_at(1.3 - h).sample.left.vr_world_T_hand.translation()) /
                                (2 * h);
  const double peak = 1.875 * (script.left[2].world_T_tool.translation() - script.left[1].world_T_tool.translation()).norm() / 1.0;
  const Eigen::Vector3d v_mid = (sample_at(0.8 + h).sample.left.vr_world_T_hand.translation() -
                                 sample_at(0.8 - h).sample.left.vr_world_T_hand.translation()) /
                                (2 * h);
  INFO("speed at the keyframe " << v_key.norm() << " m/s, mid-segment " << v_mid.norm() << " m/s, peak " << peak);
  CHECK(v_key.norm() < 0.01 * peak);
  CHECK(std::abs(v_mid.norm() - peak) < 0.01 * peak);
}

TEST_CASE("scripted operator: polling in small steps gives the stream of one poll", "[operator]") {
  const TaskScript script = test_script();
  auto a = ScriptedOperator::create(script, ScriptedOperatorConfig{}, duet::test::seed()).value();
  auto b = ScriptedOperator::create(script, ScriptedOperatorConfig{}, duet::test::seed()).value();
  std::vector<TimedSample> stepped;
  double previous = -1.0;
  for (int i = 0; i <= 4000; ++i) {
    const double t = i * 1e-3;
    std::vector<TimedSample> got;
    a.poll(t, got);
    for (const TimedSample& s : got) {
      CHECK(s.arrival_s <= t);
      CHECK(s.arrival_s > previous);
    }
    previous = t;
    stepped.insert(stepped.end(), got.begin(), got.end());
  }
  const std::vector<TimedSample> once = drain(b, 4.0);
  REQUIRE(stepped.size() == once.size());
  for (std::size_t i = 0; i < once.size(); ++i) {
    CHECK(stepped[i].stamp_s == once[i].stamp_s);
    CHECK(stepped[i].arrival_s == once[i].arrival_s);
    CHECK(stepped[i].sample.left.vr_world_T_hand.matrix() == once[i].sample.left.vr_world_T_hand.matrix());
  }
  // Another seed, another stream.
  auto c = ScriptedOperator::create(script, ScriptedOperatorConfig{}, duet::test::seed() + 1).value();
  const std::vector<TimedSample> other = drain(c, 4.0);
  CHECK(other.front().sample.left.vr_world_T_hand.translation() != once.front().sample.left.vr_world_T_hand.translation());
}

TEST_CASE("scripted operator: tremor at 8-12 Hz with the configured RMS amplitude, and a slow drift", "[operator]") {
  const TaskScript script = long_script(20.0);
  ScriptedOperatorConfig config = noiseless();
  config.tremor = ScriptedOperatorConfig{}.tremor;  // the defaults …
  config.tremor.drift_amplitude_m = 0.0;              // … without the drift, measured below
  const double amplitude = config.tremor.amplitude_m;
  CHECK(amplitude == Approx(0.0005));
  auto op = ScriptedOperator::create(script, config, duet::test::seed()).value();
  const std::vector<TimedSample> samples = drain(op, 30.0);
  REQUIRE(samples.size() == 1801);

  for (int hand = 0; hand < 2; ++hand) {
    std::vector<Eigen::Vector3d> e;
    std::vector<double> t;
    for (const TimedSample& s : samples) {
      const auto& h = hand == 0 ? s.sample.left : s.sample.right;
      const Expected x = oracle(hand == 0 ? script.left : script.right, s.stamp_s);
      e.push_back(h.vr_world_T_hand.translation() - x.p);
      t.push_back(s.stamp_s);
      CHECK((h.vr_world_T_hand.linear() - x.R).norm() < 1e-9);  // position tremor only
    }
    // DFT power summed over the axes, 0.2 … 45 Hz in 0.05 Hz steps.
    double best_f = 0.0;
    double best_power = -1.0;
    for (double f = 0.2; f <= 45.0; f += 0.05) {
      double power = 0.0;
      for (int axis = 0; axis < 3; ++axis) {
        std::complex<double> sum{0.0, 0.0};
        for (std::size_t n = 0; n < e.size(); ++n)
          sum += e[n][axis] * std::polar(1.0, -2.0 * std::numbers::pi * f * t[n]);
        power += std::norm(sum);
      }
      if (power > best_power) {
        best_power = power;
        best_f = f;
      }
    }
    INFO("hand " << hand << ": spectral peak at " << best_f << " Hz");
    CHECK(best_f >= 8.0);
    CHECK(best_f <= 12.0);
    for (int axis = 0; axis < 3; ++axis) {
      double sq = 0.0;
      for (const auto& v : e) sq += v[axis] * v[axis];
      const double rms = std::sqrt(sq / static_cast<double>(e.size()));
      std::printf("tremor hand %d axis %d: rms %.3f mm (configured %.3f mm), peak %.2f Hz\n", hand, axis, rms * 1e3,
                  amplitude * 1e3, best_f);
      CHECK(rms > 0.5 * amplitude);
      CHECK(rms < 1.5 * amplitude);
    }
  }

  // The drift alone: slow (its spectrum peaks below 1 Hz) and small.
  ScriptedOperatorConfig drift_only = noiseless();
  drift_only.tremor.drift_amplitude_m = ScriptedOperatorConfig{}.tremor.drift_amplitude_m;
  REQUIRE(drift_only.tremor.drift_amplitude_m > 0.0);
  auto drifting = ScriptedOperator::create(script, drift_only, duet::test::seed()).value();
  const std::vector<TimedSample> d = drain(drifting, 30.0);
  double max_err = 0.0;
  double max_step = 0.0;
  for (std::size_t n = 0; n < d.size(); ++n) {
    const Eigen::Vector3d err = d[n].sample.left.vr_world_T_hand.translation() - oracle(script.left, d[n].stamp_s).p;
    max_err = std::max(max_err, err.norm());
    if (n > 0) {
      const Eigen::Vector3d prev =
          d[n - 1].sample.left.vr_world_T_hand.translation() - oracle(script.left, d[n - 1].stamp_s).p;
      max_step = std::max(max_step, (err - prev).norm());
    }
  }
  std::printf("drift: max %.3f mm, max step per sample %.5f mm\n", max_err * 1e3, max_step * 1e3);
  CHECK(max_err > 0.0);
  CHECK(max_err < 5.0 * drift_only.tremor.drift_amplitude_m);
  // slow: per 1/90 s it moves at most 2π f_max A √2 … (f ≤ 0.2 Hz) / 90
  CHECK(max_step < 2.0 * std::numbers::pi * 0.2 * 3.0 * drift_only.tremor.drift_amplitude_m / rate_hz * 3.0);
}

TEST_CASE("scripted operator: dropouts at the configured rate, latency 20 +- 5 ms, arrivals in order", "[operator]") {
  const double duration = 10000.0 / rate_hz;  // 10 001 samples
  const TaskScript script = long_script(duration);
  const std::size_t n = 10001;

  SECTION("independent dropouts: within binomial bounds") {
    ScriptedOperatorConfig config;  // defaults: 1 %, 20 ms ± 5 ms
    config.stream.burst_probability = 0.0;
    const double p = config.stream.dropout_probability;
    CHECK(p == Approx(0.01));
    auto op = ScriptedOperator::create(script, config, duet::test::seed()).value();
    const std::vector<TimedSample> got = drain(op, duration + 1.0);
    const double lost = static_cast<double>(n - got.size());
    const double mean = static_cast<double>(n) * p;
    const double sd = std::sqrt(static_cast<double>(n) * p * (1 - p));
    std::printf("dropouts: %.0f of %zu lost (expected %.1f +- %.1f)\n", lost, n, mean, sd);
    CHECK(lost > mean - 4.5 * sd);
    CHECK(lost < mean + 4.5 * sd);

    double min_lat = 1.0, max_lat = 0.0, sum_lat = 0.0;
    for (std::size_t i = 0; i < got.size(); ++i) {
      const double lat = got[i].arrival_s - got[i].stamp_s;
      min_lat = std::min(min_lat, lat);
      max_lat = std::max(max_lat, lat);
      sum_lat += lat;
      // stamps on the 90 Hz grid
      const double k = got[i].stamp_s * rate_hz;
      CHECK(std::abs(k - std::round(k)) < 1e-6);
      if (i > 0) {
        CHECK(got[i].arrival_s >= got[i - 1].arrival_s);
        CHECK(got[i].stamp_s > got[i - 1].stamp_s);
      }
    }
    const double mean_lat = sum_lat / static_cast<double>(got.size());
    std::printf("latency: min %.2f ms, mean %.2f ms, max %.2f ms\n", min_lat * 1e3, mean_lat * 1e3, max_lat * 1e3);
    CHECK(min_lat >= 0.015 - 1e-12);
    CHECK(max_lat <= 0.025 + 1e-12);
    CHECK(max_lat - min_lat > 0.008);  // the jitter is there
    CHECK(std::abs(mean_lat - 0.020) < 0.0005);
    CHECK(op.finished(duration + 0.025 + 1e-9));
  }

  SECTION("bursts: runs of the configured length") {
    ScriptedOperatorConfig config;
    config.stream.dropout_probability = 0.0;
    config.stream.burst_probability = 0.002;
    const int length = config.stream.burst_length;
    CHECK(length >= 4);
    CHECK(length <= 6);
    auto op = ScriptedOperator::create(script, config, duet::test::seed()).value();
    const std::vector<TimedSample> got = drain(op, duration + 1.0);
    int bursts = 0;
    long previous = -1;
    for (const TimedSample& s : got) {
      const long k = std::lround(s.stamp_s * rate_hz);
      const long gap = k - previous - 1;
      if (gap > 0) {
        ++bursts;
        CHECK(gap % length == 0);  // one burst, or back-to-back bursts
      }
      previous = k;
    }
    std::printf("bursts of %d samples: %d in %zu samples\n", length, bursts, n);
    CHECK(bursts >= 4);
    CHECK(bursts <= 40);
  }
}

TEST_CASE("scripted operator: create rejects bad scripts and configs", "[operator]") {
  TaskScript s = test_script();
  std::swap(s.left[1], s.left[2]);
  CHECK_FALSE(ScriptedOperator::create(s, ScriptedOperatorConfig{}, 1).has_value());
  s = test_script();
  s.right[0].world_T_tool.translation().x() = std::numeric_limits<double>::quiet_NaN();
  CHECK_FALSE(ScriptedOperator::create(s, ScriptedOperatorConfig{}, 1).has_value());
  ScriptedOperatorConfig c;
  c.stream.latency_jitter_s = 2 * c.stream.latency_s;  // would arrive before it was measured
  CHECK_FALSE(ScriptedOperator::create(test_script(), c, 1).has_value());
  c = ScriptedOperatorConfig{};
  c.stream.dropout_probability = 1.0;
  CHECK_FALSE(ScriptedOperator::create(test_script(), c, 1).has_value());
}

// ---- replay ----

namespace {

// A source that hands out given samples by their arrival time.
class ListSource final : public OperatorSource {
 public:
  explicit ListSource(std::vector<TimedSample> samples) : samples_(std::move(samples)) {}
  void poll(double t_s, std::vector<TimedSample>& arrived) override {
    while (next_ < samples_.size() && samples_[next_].arrival_s <= t_s) arrived.push_back(samples_[next_++]);
  }
  bool finished(double) const override { return next_ == samples_.size(); }

 private:
  std::vector<TimedSample> samples_;
  std::size_t next_ = 0;
};

std::vector<TimedSample> random_samples(std::mt19937_64& rng, int n) {
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> g(0.0, 1.0);
  const auto hand = [&](duet::HandInput& h) {
    Eigen::Quaterniond q{g(rng), g(rng), g(rng), g(rng)};
    q.normalize();
    h.vr_world_T_hand = pose({u(rng), u(rng), u(rng)}, q);
    h.grip = unit(rng);
    h.trigger = unit(rng);
    h.buttons = static_cast<std::uint32_t>(rng());
    h.tracked = (rng() & 1u) != 0;
  };
  std::vector<TimedSample> out;
  double t = 0.0;
  for (int i = 0; i < n; ++i) {
    TimedSample s;
    t += unit(rng) * 0.02;
    s.stamp_s = t;
    s.arrival_s = std::max(t + 0.015 + 0.01 * unit(rng), out.empty() ? 0.0 : out.back().arrival_s);
    hand(s.sample.left);
    hand(s.sample.right);
    Eigen::Quaterniond q{g(rng), g(rng), g(rng), g(rng)};
    s.sample.vr_world_T_head = pose({u(rng), u(rng), u(rng)}, q);
    out.push_back(s);
  }
  // Awkward values: subnormal, negative zero, huge, tiny.
  out[3].sample.left.vr_world_T_hand.translation() = Eigen::Vector3d(4.9e-324, -0.0, 1.7976931348623157e308);
  out[4].sample.right.grip = 1e-300;
  out[5].sample.vr_world_T_head.translation().x() = -123456789.123456789;
  return out;
}

bool same_bits(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

bool same_record(const duet::teleop::ReplayRecord& a, const duet::teleop::ReplayRecord& b) {
  const auto hand = [](const duet::teleop::ReplayHand& x, const duet::teleop::ReplayHand& y) {
    bool ok = x.tracked == y.tracked && x.buttons == y.buttons && same_bits(x.grip, y.grip) &&
              same_bits(x.trigger, y.trigger);
    for (int i = 0; i < 3; ++i) ok = ok && same_bits(x.position[i], y.position[i]);
    for (int i = 0; i < 4; ++i) ok = ok && same_bits(x.wxyz[static_cast<std::size_t>(i)], y.wxyz[static_cast<std::size_t>(i)]);
    return ok;
  };
  bool ok = same_bits(a.arrival_s, b.arrival_s) && same_bits(a.stamp_s, b.stamp_s) && hand(a.left, b.left) &&
            hand(a.right, b.right);
  for (int i = 0; i < 3; ++i) ok = ok && same_bits(a.head_position[i], b.head_position[i]);
  for (int i = 0; i < 4; ++i) ok = ok && same_bits(a.head_wxyz[static_cast<std::size_t>(i)], b.head_wxyz[static_cast<std::size_t>(i)]);
  return ok;
}

const char* valid_line_1 =
    "0.1 0.08  1 0.5 0.25 1 1 0 0 0 0.7 0 0  1 0.5 -0.25 1 1 0 0 0 0.7 1 5  0 0 1.5 1 0 0 0";
const char* valid_line_2 =
    "0.2 0.18  1 0.5 0.25 1 0.7071067811865476 0.7071067811865476 0 0 0.7 0 0  0 0.5 -0.25 1 1 0 0 0 0.7 1 5  0 0 1.5 1 0 0 0";

std::string file_with(const std::string& line4) {
  return std::string("duet-replay 1\n# a comment\n") + valid_line_1 + "\n" + line4 + "\n" + valid_line_2 + "\n";
}

}  // namespace

TEST_CASE("replay: record then read is bit-identical for 1000 random samples", "[replay]") {
  std::mt19937_64 rng(duet::test::seed());
  const std::vector<TimedSample> samples = random_samples(rng, 1000);
  ListSource inner(samples);
  std::ostringstream file;
  {
    ReplayRecorder recorder(inner, file);
    std::vector<TimedSample> passed;
    for (double t = 0.0; !recorder.finished(t); t += 0.005) recorder.poll(t, passed);
    REQUIRE(passed.size() == samples.size());  // it passes everything through, in order
    CHECK(recorder.recorded() == samples.size());
  }
  std::istringstream in(file.str());
  auto read = ReplaySource::parse(in, "memory");
  INFO((read ? std::string("ok") : read.error().what()));
  REQUIRE(read.has_value());
  REQUIRE(read->records().size() == samples.size());
  std::vector<TimedSample> back;
  read->poll(std::numeric_limits<double>::infinity(), back);
  REQUIRE(back.size() == samples.size());
  CHECK(read->finished(samples.back().arrival_s));
  int mismatches = 0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    // The file's numbers are the recorded ones, bit for bit …
    if (!same_record(read->records()[i], duet::teleop::to_record(samples[i]))) ++mismatches;
    // … so are times, positions, grips, triggers, buttons and flags; a
    // rotation goes through its quaternion (matrix → quaternion → matrix).
    const auto& a = samples[i];
    const auto& b = back[i];
    CHECK(same_bits(a.arrival_s, b.arrival_s));
    CHECK(same_bits(a.stamp_s, b.stamp_s));
    for (int hand = 0; hand < 2; ++hand) {
      const auto& x = hand == 0 ? a.sample.left : a.sample.right;
      const auto& y = hand == 0 ? b.sample.left : b.sample.right;
      for (int k = 0; k < 3; ++k) CHECK(same_bits(x.vr_world_T_hand.translation()[k], y.vr_world_T_hand.translation()[k]));
      CHECK((x.vr_world_T_hand.linear() - y.vr_world_T_hand.linear()).norm() < 1e-15 * 10);
      CHECK(same_bits(x.grip, y.grip));
      CHECK(same_bits(x.trigger, y.trigger));
      CHECK(x.buttons == y.buttons);
      CHECK(x.tracked == y.tracked);
    }
    for (int k = 0; k < 3; ++k)
      CHECK(same_bits(a.sample.vr_world_T_head.translation()[k], b.sample.vr_world_T_head.translation()[k]));
  }
  CHECK(mismatches == 0);
  // Formatting the parsed records again gives the same text.
  std::ostringstream again;
  duet::teleop::write_replay_header(again);
  for (const auto& r : read->records()) duet::teleop::write_replay_record(again, r);
  CHECK(again.str() == file.str());
}

TEST_CASE("replay: every malformed line is reported with its line number", "[replay]") {
  const auto error_of = [](const std::string& text) {
    INFO("file:\n" << text);
    std::istringstream in(text);
    auto r = ReplaySource::parse(in, "bad.replay");
    REQUIRE_FALSE(r.has_value());
    INFO(r.error().what());
    return r.error();
  };
  {
    std::istringstream in(file_with(valid_line_2));
    auto ok = ReplaySource::parse(in, "good.replay");
    INFO((ok ? std::string("ok") : ok.error().what()));
    // line 5 repeats line 4's times: not backwards, allowed
    REQUIRE(ok.has_value());
    CHECK(ok->records().size() == 3);
  }
  struct Case {
    std::string line;
    ReplayErrorCode code;
  };
  const std::vector<Case> cases = {
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0", ReplayErrorCode::field_count},
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0 7", ReplayErrorCode::field_count},
      {"0.15 0.1 1 0.5 abc 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::not_a_number},
      {"0.15 0.1 1 0.5 0.25x 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::not_a_number},
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 nan 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::not_finite},
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 inf 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::not_finite},
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1e400 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::not_finite},
      {"0.15 0.1 1 0.5 0.25 1 2 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::not_normalised},
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 0.9 0 0 0", ReplayErrorCode::not_normalised},
      {"0.05 0.04 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::time_backwards},
      {"0.15 0.07 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::time_backwards},
      {"0.15 0.1 2 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0", ReplayErrorCode::bad_flag},
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 -1 0 0 1.5 1 0 0 0", ReplayErrorCode::not_a_number},
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 4294967296 0 0 1.5 1 0 0 0", ReplayErrorCode::not_a_number},
      {"0.15 0.1 1 0.5 0.25 1 1 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 1.5 0 0 1.5 1 0 0 0", ReplayErrorCode::not_a_number},
  };
  for (const Case& c : cases) {
    const auto e = error_of(file_with(c.line));
    INFO(c.line << "\n -> " << e.what());
    CHECK(e.line == 4);
    CHECK(e.code == c.code);
    CHECK(e.what().find("bad.replay:4:") == 0);
  }
  // Within 1e-6 of unit length: accepted, and normalised.
  {
    std::istringstream in(file_with("0.15 0.1 1 0.5 0.25 1 1.0000005 0 0 0 0.7 0 0 1 0.5 -0.25 1 1 0 0 0 0.7 1 5 0 0 1.5 1 0 0 0"));
    auto ok = ReplaySource::parse(in, "near.replay");
    REQUIRE(ok.has_value());
    std::vector<TimedSample> s;
    ok->poll(1.0, s);
    REQUIRE(s.size() == 3);
    const Eigen::Matrix3d R = s[1].sample.left.vr_world_T_hand.linear();
    CHECK((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() < 1e-15 * 10);
  }
  // Headers.
  {
    const auto e = error_of("duet-replay 2\n" + std::string(valid_line_1) + "\n");
    CHECK(e.line == 1);
    CHECK(e.code == ReplayErrorCode::unknown_version);
  }
  {
    const auto e = error_of(std::string(valid_line_1) + "\n");
    CHECK(e.line == 1);
    CHECK(e.code == ReplayErrorCode::bad_header);
  }
  {
    const auto e = error_of("");
    CHECK(e.line == 1);
    CHECK(e.code == ReplayErrorCode::empty);
  }
  {
    const auto e = error_of("# only a comment\n\n");
    CHECK(e.code == ReplayErrorCode::empty);
  }
  // Only a header (and comments, CRLF line ends): a valid, empty replay.
  {
    std::istringstream in("# recorded by nobody\r\nduet-replay 1\r\n# no samples\r\n");
    auto ok = ReplaySource::parse(in, "header.replay");
    REQUIRE(ok.has_value());
    CHECK(ok->records().empty());
    CHECK(ok->finished(0.0));
    std::vector<TimedSample> s;
    ok->poll(100.0, s);
    CHECK(s.empty());
  }
  // From a file.
  {
    const auto path = std::filesystem::temp_directory_path() / "duet_test_operator_source.replay";
    {
      std::ofstream out(path);
      out << file_with(valid_line_2);
    }
    auto ok = ReplaySource::open(path.string());
    REQUIRE(ok.has_value());
    CHECK(ok->records().size() == 3);
    std::filesystem::remove(path);
    auto missing = ReplaySource::open(path.string());
    REQUIRE_FALSE(missing.has_value());
    CHECK(missing.error().code == ReplayErrorCode::cannot_open);
  }
}

// ---- faults ----

namespace {

// A steady, noiseless stream: samples at k/90, arrival = stamp, both hands
// engaged (grip 0.7) at fixed poses.
std::vector<TimedSample> baseline(double duration_s) {
  TaskScript s;
  s.left = {key(0.0, {0.45, 0.25, 1.0}, Eigen::Quaterniond::Identity(), 0.7, 0.2)};
  s.right = {key(0.0, {0.45, -0.25, 1.0}, Eigen::Quaterniond::Identity(), 0.7, 0.2)};
  s.duration_s = duration_s;
  auto op = ScriptedOperator::create(s, noiseless(), 1).value();
  return drain(op, duration_s + 1.0);
}

struct Injected {
  std::vector<TimedSample> samples;
  std::vector<duet::teleop::FaultEvent> events;
};

// The baseline through a fault injector, polled every millisecond.
Injected with_faults(const std::vector<Fault>& faults) {
  ListSource inner(baseline(6.0));
  auto plan = FaultPlan::create(faults);
  REQUIRE(plan.has_value());
  FaultInjector injector(inner, *plan);
  Injected out;
  for (int i = 0; i <= 7000; ++i) injector.poll(i * 1e-3, out.samples);
  out.events = injector.events();
  return out;
}

bool identical(const TimedSample& a, const TimedSample& b) {
  const auto hand = [](const duet::HandInput& x, const duet::HandInput& y) {
    return x.vr_world_T_hand.matrix() == y.vr_world_T_hand.matrix() && x.grip == y.grip && x.trigger == y.trigger &&
           x.buttons == y.buttons && x.tracked == y.tracked;
  };
  return a.arrival_s == b.arrival_s && a.stamp_s == b.stamp_s && hand(a.sample.left, b.sample.left) &&
         hand(a.sample.right, b.sample.right) && a.sample.vr_world_T_head.matrix() == b.sample.vr_world_T_head.matrix();
}

}  // namespace

TEST_CASE("faults: each kind changes exactly the samples in its window", "[faults]") {
  const std::vector<TimedSample> base = baseline(6.0);
  REQUIRE(base.size() == 541);
  const double start = 2.003;
  const double length = 0.5;
  const auto in_window = [&](double t) { return t >= start && t < start + length; };
  std::size_t expected_in_window = 0;
  for (const auto& s : base) expected_in_window += in_window(s.arrival_s) ? 1u : 0u;
  REQUIRE(expected_in_window == 45);

  SECTION("heartbeat loss: nothing in the window, the rest untouched") {
    const auto [got, events] = with_faults({Fault{FaultKind::heartbeat_loss, start, length}});
    CHECK(got.size() == base.size() - expected_in_window);
    std::size_t j = 0;
    for (const auto& s : base) {
      if (in_window(s.arrival_s)) continue;
      REQUIRE(j < got.size());
      CHECK(identical(s, got[j++]));
    }
    REQUIRE(events.size() == 2);
    CHECK(events[0].kind == FaultKind::heartbeat_loss);
    CHECK(events[0].begin);
    CHECK(events[0].t_s == start);
    CHECK_FALSE(events[1].begin);
    CHECK(events[1].t_s == start + length);
    CHECK(events[1].samples == expected_in_window);
  }
  SECTION("NaN poses: both hands' poses not finite in the window only") {
    const auto got = with_faults({Fault{FaultKind::nan_pose, start, length}}).samples;
    REQUIRE(got.size() == base.size());
    for (std::size_t i = 0; i < base.size(); ++i) {
      if (in_window(base[i].arrival_s)) {
        CHECK(got[i].sample.left.vr_world_T_hand.translation().array().isNaN().all());
        CHECK(got[i].sample.right.vr_world_T_hand.translation().array().isNaN().all());
        CHECK(got[i].sample.left.grip == base[i].sample.left.grip);
        CHECK(got[i].stamp_s == base[i].stamp_s);
      } else {
        CHECK(identical(base[i], got[i]));
      }
    }
  }
  SECTION("pose jump: a 0.5 m step in the window, one hand") {
    Fault f{FaultKind::pose_jump, start, length};
    f.right = false;
    const auto got = with_faults({f}).samples;
    REQUIRE(got.size() == base.size());
    for (std::size_t i = 0; i < base.size(); ++i) {
      if (in_window(base[i].arrival_s)) {
        const Eigen::Vector3d step =
            got[i].sample.left.vr_world_T_hand.translation() - base[i].sample.left.vr_world_T_hand.translation();
        CHECK(std::abs(step.norm() - 0.5) < 1e-12);
        CHECK(got[i].sample.left.vr_world_T_hand.linear() == base[i].sample.left.vr_world_T_hand.linear());
        CHECK(got[i].sample.right.vr_world_T_hand.matrix() == base[i].sample.right.vr_world_T_hand.matrix());
      } else {
        CHECK(identical(base[i], got[i]));
      }
    }
  }
  SECTION("dead-man chatter: the grip toggles at 20 Hz (25 ms released, 25 ms held) in the window") {
    const auto got = with_faults({Fault{FaultKind::dead_man_chatter, start, length}}).samples;
    REQUIRE(got.size() == base.size());
    int released = 0;
    int held = 0;
    int toggles = 0;
    for (std::size_t i = 0; i < base.size(); ++i) {
      const double a = base[i].arrival_s;
      if (in_window(a)) {
        const bool off = static_cast<long>(std::floor((a - start) / 0.025)) % 2 == 0;
        const double expect = off ? 0.0 : base[i].sample.left.grip;
        CHECK(got[i].sample.left.grip == expect);
        CHECK(got[i].sample.right.grip == expect);
        (off ? released : held) += 1;
        if (i > 0 && got[i].sample.left.grip != got[i - 1].sample.left.grip) ++toggles;
        CHECK(got[i].sample.left.vr_world_T_hand.matrix() == base[i].sample.left.vr_world_T_hand.matrix());
      } else {
        CHECK(identical(base[i], got[i]));
      }
    }
    std::printf("chatter: %d released, %d held samples, %d grip changes in %.2f s\n", released, held, toggles, length);
    CHECK(released > 15);
    CHECK(held > 15);
    CHECK(toggles >= 18);  // 20 half-periods in 0.5 s
  }
  SECTION("link loss: everything stops for good") {
    const auto [got, events] = with_faults({Fault{FaultKind::link_loss, start, 0.0}});
    std::size_t before = 0;
    for (const auto& s : base) before += s.arrival_s < start ? 1u : 0u;
    REQUIRE(got.size() == before);
    for (std::size_t i = 0; i < got.size(); ++i) CHECK(identical(base[i], got[i]));
    REQUIRE(events.size() == 1);  // begins, never ends
    CHECK(events[0].kind == FaultKind::link_loss);
  }
  SECTION("a plan from the command line") {
    auto f = duet::teleop::parse_fault("pose_jump@2.5+0.25");
    REQUIRE(f.has_value());
    CHECK(f->kind == FaultKind::pose_jump);
    CHECK(f->start_s == 2.5);
    CHECK(f->duration_s == 0.25);
    CHECK_FALSE(duet::teleop::parse_fault("pose_jump@x+1").has_value());
    CHECK_FALSE(duet::teleop::parse_fault("warp@1+1").has_value());
    auto one_hand = duet::teleop::parse_fault("nan_pose:right@3+0.5");
    REQUIRE(one_hand.has_value());
    CHECK(one_hand->kind == FaultKind::nan_pose);
    CHECK_FALSE(one_hand->left);
    CHECK(one_hand->right);
    CHECK(one_hand->start_s == 3.0);
    auto left_only = duet::teleop::parse_fault("dead_man_chatter:left@1+2");
    REQUIRE(left_only.has_value());
    CHECK(left_only->left);
    CHECK_FALSE(left_only->right);
    CHECK_FALSE(duet::teleop::parse_fault("nan_pose:both@1+1").has_value());
    CHECK_FALSE(duet::teleop::parse_fault("heartbeat_loss:left@1+1").has_value());  // the whole stream
    CHECK_FALSE(duet::teleop::parse_fault("link_loss:right@1").has_value());
    CHECK_FALSE(duet::teleop::parse_fault("link_loss@2+0.01").has_value());  // for good: no duration
    REQUIRE(duet::teleop::parse_fault("link_loss@2").has_value());
    CHECK_FALSE(FaultPlan::create({Fault{FaultKind::nan_pose, -1.0, 1.0}}).has_value());
    CHECK_FALSE(FaultPlan::create({Fault{FaultKind::nan_pose, 1.0, std::nan("")}}).has_value());
  }
}

// ---- adversarial ----

TEST_CASE("adversarial operator: into each other, the torso, the table, past reach, at most 1 m/s", "[adversarial]") {
  Eigen::Isometry3d left = pose({0.45, 0.25, 1.0}, Eigen::Quaterniond(Eigen::AngleAxisd(1.57, Eigen::Vector3d::UnitY())));
  Eigen::Isometry3d right = pose({0.45, -0.25, 1.0}, Eigen::Quaterniond(Eigen::AngleAxisd(1.57, Eigen::Vector3d::UnitY())));
  // The arm bases (dual_arm.urdf: left_mount / right_mount on the torso at the root).
  const Eigen::Vector3d base[2] = {{0.0, 0.053, 1.03}, {0.0, -0.053, 1.03}};
  AdversarialConfig config;
  CHECK(config.duration_s == 20.0);
  auto made = AdversarialOperator::create(left, right, config, duet::test::seed());
  REQUIRE(made.has_value());
  AdversarialOperator& op = *made;
  std::vector<TimedSample> s;
  double t = 0.0;
  for (; !op.finished(t) && t < 120.0; t += 0.001) op.poll(t, s);
  std::printf("adversarial: %zu samples over %.2f s; motions:", s.size(), t);
  for (const auto& m : op.motions()) std::printf(" %s@%.2f", std::string(duet::teleop::to_string(m.kind)).c_str(), m.start_s);
  std::printf("\n");
  REQUIRE(t >= 20.0);
  REQUIRE(s.size() > 1500);

  const Eigen::Vector3d tool0[2] = {left.translation(), right.translation()};
  double nearest_other = 1e9, lowest_table = 1e9, farthest = 0.0, max_speed = 0.0;
  double t_other = 0, t_table = 0, t_far = 0, t_torso = -1;
  for (std::size_t i = 0; i < s.size(); ++i) {
    for (int h = 0; h < 2; ++h) {
      const duet::HandInput& hand = h == 0 ? s[i].sample.left : s[i].sample.right;
      REQUIRE(duet::validate_bounded_pose(hand.vr_world_T_hand, "hand").has_value());
      const Eigen::Vector3d p = hand.vr_world_T_hand.translation();
      if (s[i].stamp_s > 0.5) CHECK(hand.grip >= 0.6);  // engaged throughout (no feedback here)
      if (s[i].stamp_s < 0.2) CHECK(hand.grip < 0.4);   // released first: the dead-man needs it
      const double d_other = (p - tool0[1 - h]).norm();
      if (d_other < nearest_other) nearest_other = d_other, t_other = s[i].stamp_s;
      if (p.x() > 0.4 && p.x() < 0.8 && p.z() < lowest_table) lowest_table = p.z(), t_table = s[i].stamp_s;
      const double reach = (p - base[h]).norm();
      if (reach > farthest) farthest = reach, t_far = s[i].stamp_s;
      if (t_torso < 0 && p.x() < 0.1 && std::abs(p.z() - 0.9) < 0.1 && std::abs(p.y()) < 0.2) t_torso = s[i].stamp_s;
      if (i > 0) {
        const duet::HandInput& prev = h == 0 ? s[i - 1].sample.left : s[i - 1].sample.right;
        const double v = (p - prev.vr_world_T_hand.translation()).norm() / (s[i].stamp_s - s[i - 1].stamp_s);
        max_speed = std::max(max_speed, v);
      }
    }
    if (i > 0) CHECK(s[i].arrival_s >= s[i - 1].arrival_s);
  }
  std::printf("adversarial: nearest the other tool %.4f m at %.2f s; lowest over the table z = %.3f m at %.2f s; "
              "farthest from its base %.3f m at %.2f s; in the torso region at %.2f s; max speed %.3f m/s\n",
              nearest_other, t_other, lowest_table, t_table, farthest, t_far, t_torso, max_speed);
  CHECK(nearest_other < 0.02);
  CHECK(lowest_table < 0.75 - 0.05);
  CHECK(farthest > 1.9);
  CHECK(t_torso >= 0.0);
  CHECK(max_speed <= 1.0 + 1e-9);
  CHECK(max_speed > 0.8);

  // The singularity motion: a target 1.2 m from its base.
  bool stretched = false;
  for (const auto& m : op.motions())
    if (m.kind == duet::teleop::AdversarialMotion::singularity)
      for (int h = 0; h < 2; ++h) stretched = stretched || std::abs((m.target[h] - base[h]).norm() - 1.2) < 1e-9;
  CHECK(stretched);

  // Same seed, same stream.
  auto again = AdversarialOperator::create(left, right, config, duet::test::seed()).value();
  std::vector<TimedSample> s2;
  again.poll(t, s2);
  REQUIRE(s2.size() == s.size());
  for (std::size_t i = 0; i < s.size(); ++i) CHECK(identical(s[i], s2[i]));
}

TEST_CASE("adversarial operator: re-engages after the arm stops (feedback)", "[adversarial]") {
  const Eigen::Isometry3d left = pose({0.45, 0.25, 1.0}, Eigen::Quaterniond::Identity());
  const Eigen::Isometry3d right = pose({0.45, -0.25, 1.0}, Eigen::Quaterniond::Identity());
  AdversarialConfig config;
  config.stream.dropout_probability = 0.0;
  config.stream.burst_probability = 0.0;
  auto op = AdversarialOperator::create(left, right, config, duet::test::seed()).value();
  std::vector<TimedSample> s;
  OperatorFeedback fb;
  for (double t = 0.0; t < 6.0; t += 0.001) {
    fb.state[0] = (t < 1.0) ? duet::ArmState::active : duet::ArmState::safe_stop;  // left stops at 1 s
    fb.state[1] = duet::ArmState::active;
    if (t > 0.35) op.feedback(t, fb);
    op.poll(t, s);
  }
  REQUIRE(op.last_feedback().has_value());
  bool released = false;
  bool reengaged = false;
  for (const auto& x : s) {
    if (x.stamp_s > 1.0 && x.sample.left.grip < 0.4) released = true;
    if (released && x.sample.left.grip >= 0.6) reengaged = true;
    if (x.stamp_s > 0.5) CHECK(x.sample.right.grip >= 0.6);
  }
  CHECK(released);
  CHECK(reengaged);
}
