// The operator sources of duet-teleop: one interface (per hand a pose,
// grip, trigger, buttons; the head pose; each sample stamped and delivered at
// its arrival time), and the sources behind it:
// - ScriptedOperator: a task script streamed at 90 Hz with human-like
//   tremor, latency and dropouts;
// - AdversarialOperator: steers the hands into each other, the torso and the
//   table, through singularities and out of reach;
// - FaultInjector: wraps any source and injects heartbeat loss, NaN poses,
//   pose jumps, dead-man chatter and link loss;
// - ReplaySource / ReplayRecorder: examples/teleop/replay_file.hpp.
// Times are sim seconds since the episode started. Nothing here reads a wall
// clock: the same seed and the same calls give the same samples, bit for bit.
#pragma once

#include <algorithm>
#include <array>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include <duet/control/operator_input.hpp>
#include <duet/core/input_error.hpp>
#include <duet/safety/dead_man_fsm.hpp>
#include <duet/spatial/validation.hpp>
#include <teleop/task_script.hpp>

namespace duet::teleop {

// ---------------------------------------------------------------------------
// The interface
// ---------------------------------------------------------------------------

/// One operator sample as the controller receives it.
struct TimedSample {
  double arrival_s = 0.0;  ///< when it reaches the controller [s]
  double stamp_s = 0.0;    ///< when the operator's tracker measured it [s]
  OperatorSample sample{};
};

/// What goes back to the operator, per arm (index 0 left, 1 right).
struct OperatorFeedback {
  double haptic[2] = {0.0, 0.0};                          ///< haptic intensity, 0 … 1
  ArmState state[2] = {ArmState::idle, ArmState::idle};  ///< the dead-man FSM's state
  Eigen::Matrix<double, 7, 1> q[2] = {Eigen::Matrix<double, 7, 1>::Zero(),
                                      Eigen::Matrix<double, 7, 1>::Zero()};  ///< measured joints [rad]
};

/// A source of operator samples. Virtual: the app picks one at run time.
class OperatorSource {
 public:
  virtual ~OperatorSource() = default;
  /// Appends every sample that has arrived by sim time `t_s` and was not
  /// handed out before, in arrival order. `t_s` does not decrease.
  virtual void poll(double t_s, std::vector<TimedSample>& arrived) = 0;
  /// The controller's feedback at sim time `t_s`; stored (last_feedback()).
  virtual void feedback(double t_s, const OperatorFeedback& fb) {
    last_feedback_ = fb;
    last_feedback_s_ = t_s;
  }
  /// True once the source has handed out everything it will: a loop
  /// `while (!source.finished(t)) { source.poll(t, out); … }` loses nothing.
  [[nodiscard]] virtual bool finished(double t_s) const = 0;
  /// The episode starts now on the wall clock: a source fed in real time
  /// (over a network) measures its `t_s` from here. Generated sources ignore it.
  virtual void start(std::chrono::steady_clock::time_point /*episode_start*/) {}
  /// Appends what the source has to say for the episode's log since the
  /// last call (a message refused and why, the stream starting or ending).
  virtual void take_notes(std::vector<std::string>& /*notes*/) {}

  [[nodiscard]] const std::optional<OperatorFeedback>& last_feedback() const noexcept { return last_feedback_; }
  /// When the last feedback came [s] (NaN before any).
  [[nodiscard]] double last_feedback_s() const noexcept { return last_feedback_s_; }

 protected:
  OperatorSource() = default;
  OperatorSource(const OperatorSource&) = default;
  OperatorSource(OperatorSource&&) = default;
  OperatorSource& operator=(const OperatorSource&) = default;
  OperatorSource& operator=(OperatorSource&&) = default;

 private:
  std::optional<OperatorFeedback> last_feedback_;
  double last_feedback_s_ = std::numeric_limits<double>::quiet_NaN();
};

// ---------------------------------------------------------------------------
// Stream timing, shared by the generated sources
// ---------------------------------------------------------------------------

/// How a generated stream reaches the controller.
struct StreamConfig {
  double rate_hz = 90.0;             ///< samples measured at k / rate_hz [Hz]
  double latency_s = 0.020;          ///< mean delay from stamp to arrival [s]
  double latency_jitter_s = 0.005;   ///< uniform ± on the delay (≤ latency_s) [s]
  double dropout_probability = 0.01; ///< each sample lost independently
  /// Per sample, the chance that a burst of `burst_length` lost samples starts.
  double burst_probability = 0.001;
  /// Lost samples in a burst. 5 samples leave a 6-period gap (66.7 ms at
  /// 90 Hz), more than the controller's operator_max_gap of 60 ms in
  /// examples/config/dual_arm_gen3.json: a burst is a real hiccup.
  int burst_length = 5;
};

namespace detail {

inline std::uint64_t splitmix64(std::uint64_t x) noexcept {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

/// A seeded generator whose numbers do not depend on the standard library
/// (mt19937_64 is specified bit for bit; the distributions are not).
class Rng {
 public:
  Rng(std::uint64_t seed, std::uint64_t stream) : engine_(splitmix64(seed ^ splitmix64(stream))) {}
  /// Uniform in [0, 1).
  double uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  /// Three uniform draws in [lo, hi), in order (x, y, z): a constructor's
  /// arguments are evaluated in an unspecified order.
  Eigen::Vector3d uniform3(double lo, double hi) {
    const double x = uniform(lo, hi);
    const double y = uniform(lo, hi);
    const double z = uniform(lo, hi);
    return {x, y, z};
  }
  /// Uniform integer in [0, n).
  std::size_t below(std::size_t n) { return static_cast<std::size_t>(uniform() * static_cast<double>(n)) % n; }

 private:
  std::mt19937_64 engine_;
};

inline std::expected<void, InputError> check(bool ok, InputErrorCode code, const char* argument, int index = -1) {
  if (ok) return {};
  return std::unexpected(InputError{code, argument, index});
}

inline std::expected<void, InputError> validate_stream(const StreamConfig& c) {
  using enum InputErrorCode;
  const auto finite = [](double x) { return std::isfinite(x); };
  if (auto r = check(finite(c.rate_hz), not_finite, "stream.rate_hz"); !r) return r;
  if (auto r = check(c.rate_hz > 0.0 && c.rate_hz <= 10000.0, out_of_range, "stream.rate_hz"); !r) return r;
  if (auto r = check(finite(c.latency_s), not_finite, "stream.latency_s"); !r) return r;
  if (auto r = check(c.latency_s >= 0.0 && c.latency_s <= 10.0, out_of_range, "stream.latency_s"); !r) return r;
  if (auto r = check(finite(c.latency_jitter_s), not_finite, "stream.latency_jitter_s"); !r) return r;
  // A larger jitter would deliver samples before they were measured.
  if (auto r = check(c.latency_jitter_s >= 0.0 && c.latency_jitter_s <= c.latency_s, out_of_range,
                     "stream.latency_jitter_s");
      !r)
    return r;
  if (auto r = check(c.dropout_probability >= 0.0 && c.dropout_probability < 1.0, out_of_range,
                     "stream.dropout_probability");
      !r)
    return r;
  if (auto r = check(c.burst_probability >= 0.0 && c.burst_probability < 1.0, out_of_range,
                     "stream.burst_probability");
      !r)
    return r;
  return check(c.burst_length >= 1 && c.burst_length <= 100000, out_of_range, "stream.burst_length");
}

/// The timing of a generated stream: sample k is measured at k / rate, and
/// arrives latency ± jitter later, never before the sample ahead of it; it is
/// lost independently or in a burst. Each sample's draws are made in order,
/// once, whatever the polling pattern.
class StreamClock {
 public:
  struct Tick {
    double stamp_s;
    double arrival_s;
    bool lost;
  };

  StreamClock(const StreamConfig& config, double duration_s, std::uint64_t seed)
      : config_(config),
        last_k_(static_cast<std::int64_t>(std::floor(duration_s * config.rate_hz + 1e-9))),
        latency_rng_(seed, 2),
        loss_rng_(seed, 3) {}

  /// The next sample's timing, or null after the last one.
  [[nodiscard]] const Tick* peek() {
    if (!pending_ && k_ <= last_k_) {
      const double stamp = static_cast<double>(k_) / config_.rate_hz;
      const double jitter = config_.latency_jitter_s * (2.0 * latency_rng_.uniform() - 1.0);
      const double arrival = std::max(stamp + config_.latency_s + jitter, previous_arrival_);
      previous_arrival_ = arrival;
      const bool dropped = loss_rng_.uniform() < config_.dropout_probability;
      const double burst_draw = loss_rng_.uniform();
      bool lost = dropped;
      if (burst_left_ > 0) {
        lost = true;
        --burst_left_;
      } else if (burst_draw < config_.burst_probability) {
        lost = true;
        burst_left_ = config_.burst_length - 1;
      }
      pending_ = Tick{stamp, arrival, lost};
      ++k_;
    }
    return pending_ ? &*pending_ : nullptr;
  }
  void pop() noexcept { pending_.reset(); }

  /// The last sample's stamp [s].
  [[nodiscard]] double last_stamp_s() const noexcept { return static_cast<double>(last_k_) / config_.rate_hz; }
  /// No sample arrives after this [s].
  [[nodiscard]] double last_arrival_bound_s() const noexcept {
    return last_stamp_s() + config_.latency_s + config_.latency_jitter_s;
  }

 private:
  StreamConfig config_;
  std::int64_t last_k_;
  std::int64_t k_ = 0;
  std::optional<Tick> pending_;
  double previous_arrival_ = -std::numeric_limits<double>::infinity();
  int burst_left_ = 0;
  Rng latency_rng_;
  Rng loss_rng_;
};

/// A keyframe with its rotation as a quaternion, for slerp.
struct Key {
  double t_s;
  Eigen::Isometry3d pose;
  Eigen::Quaterniond q;
  double grip;
  double trigger;
};

inline std::vector<Key> to_keys(const std::vector<HandKeyframe>& frames) {
  std::vector<Key> keys;
  keys.reserve(frames.size());
  for (const HandKeyframe& f : frames)
    keys.push_back(Key{f.t_s, f.world_T_tool, Eigen::Quaterniond(f.world_T_tool.linear()).normalized(), f.grip,
                       f.trigger});
  return keys;
}

/// The minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ ∈ [0, 1].
inline double minimum_jerk(double tau) noexcept {
  tau = std::clamp(tau, 0.0, 1.0);
  return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
}

/// The hand at time t: minimum-jerk between the keyframes around t (slerp on
/// the same profile), grip and trigger of the earlier one (they switch at the
/// later keyframe); before the first and after the last keyframe it holds
/// that keyframe exactly. No keyframes: the hand is not tracked.
inline HandInput evaluate(const std::vector<Key>& keys, double t_s) {
  HandInput h;
  if (keys.empty()) {
    h.tracked = false;
    return h;
  }
  const auto after = std::upper_bound(keys.begin(), keys.end(), t_s, [](double t, const Key& k) { return t < k.t_s; });
  const Key* a = nullptr;
  if (after == keys.begin()) {
    a = &keys.front();
    h.vr_world_T_hand = a->pose;
  } else {
    a = &*(after - 1);
    if (after == keys.end() || t_s == a->t_s) {
      h.vr_world_T_hand = a->pose;  // exact at keyframes and while holding
    } else {
      const Key& b = *after;
      const double s = minimum_jerk((t_s - a->t_s) / (b.t_s - a->t_s));
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = a->q.slerp(s, b.q).toRotationMatrix();
      T.translation() = a->pose.translation() + s * (b.pose.translation() - a->pose.translation());
      h.vr_world_T_hand = T;
    }
  }
  h.grip = a->grip;
  h.trigger = a->trigger;
  return h;
}

inline std::expected<void, InputError> validate_keys(const std::vector<HandKeyframe>& keys, const char* argument) {
  using enum InputErrorCode;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    const int index = static_cast<int>(i);
    const HandKeyframe& k = keys[i];
    if (!std::isfinite(k.t_s) || !std::isfinite(k.grip) || !std::isfinite(k.trigger))
      return std::unexpected(InputError{not_finite, argument, index});
    if (i > 0 && k.t_s < keys[i - 1].t_s) return std::unexpected(InputError{out_of_range, argument, index});
    if (!(k.grip >= 0.0 && k.grip <= 1.0 && k.trigger >= 0.0 && k.trigger <= 1.0))
      return std::unexpected(InputError{out_of_range, argument, index});
    if (auto ok = validate_bounded_pose(k.world_T_tool, argument); !ok)
      return std::unexpected(InputError{ok.error().code, argument, index});
  }
  return {};
}

/// A sum of sinusoids Σ aᵢ sin(2π fᵢ t + φᵢ).
struct Oscillator {
  double amplitude;
  double frequency_hz;
  double phase;
};

/// `n` sinusoids at seeded frequencies in [lo, hi], phases and weights, scaled
/// so that the sum's RMS is `rms` (for distinct frequencies).
inline std::vector<Oscillator> oscillators(Rng& rng, int n, double lo, double hi, double rms) {
  std::vector<Oscillator> out;
  double weight_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    const double w = rng.uniform(0.5, 1.0);
    out.push_back(Oscillator{w, rng.uniform(lo, hi), rng.uniform(0.0, 2.0 * std::numbers::pi)});
    weight_sq += w * w;
  }
  const double scale = weight_sq > 0.0 ? rms * std::sqrt(2.0 / weight_sq) : 0.0;
  for (Oscillator& o : out) o.amplitude *= scale;
  return out;
}

inline double evaluate(const std::vector<Oscillator>& sum, double t_s) {
  double x = 0.0;
  for (const Oscillator& o : sum) x += o.amplitude * std::sin(2.0 * std::numbers::pi * o.frequency_hz * t_s + o.phase);
  return x;
}

}  // namespace detail

// ---------------------------------------------------------------------------
// The scripted operator
// ---------------------------------------------------------------------------

/// Physiological tremor and a slow drift, added to each tracked hand's position.
struct TremorConfig {
  double amplitude_m = 0.0005;  ///< tremor RMS per axis [m]
  int components = 3;           ///< sinusoids per axis
  double min_hz = 8.0;          ///< tremor band [Hz]
  double max_hz = 12.0;
  double drift_amplitude_m = 0.001;  ///< drift RMS per axis [m]
  int drift_components = 2;
  double drift_min_hz = 0.02;  ///< drift band [Hz]
  double drift_max_hz = 0.1;
};

struct ScriptedOperatorConfig {
  StreamConfig stream{};
  TremorConfig tremor{};
  /// The operator's head, constant [m].
  Eigen::Isometry3d vr_world_T_head = Eigen::Isometry3d(Eigen::Translation3d(0.0, 0.0, 1.6));

  /// No tremor, no drift, no latency, no loss: the script exactly.
  [[nodiscard]] static ScriptedOperatorConfig noiseless() {
    ScriptedOperatorConfig c;
    c.stream.latency_s = 0.0;
    c.stream.latency_jitter_s = 0.0;
    c.stream.dropout_probability = 0.0;
    c.stream.burst_probability = 0.0;
    c.tremor.amplitude_m = 0.0;
    c.tremor.drift_amplitude_m = 0.0;
    return c;
  }
};

/// A task script streamed as an operator would: samples measured at
/// k / rate_hz for k = 0 … ⌊duration·rate⌋, each the script's hand (see
/// detail::evaluate) plus tremor and drift, delivered latency ± jitter later
/// in order, some lost. Ignores feedback (stores it).
class ScriptedOperator final : public OperatorSource {
 public:
  using Config = ScriptedOperatorConfig;

  [[nodiscard]] static std::expected<void, InputError> validate(const TaskScript& script, const Config& config) {
    using enum InputErrorCode;
    const auto fail = [](InputErrorCode code, const char* argument) {
      return std::expected<void, InputError>(std::unexpected(InputError{code, argument}));
    };
    if (auto ok = detail::validate_stream(config.stream); !ok) return ok;
    const TremorConfig& t = config.tremor;
    const auto band = [](double lo, double hi) { return std::isfinite(lo) && std::isfinite(hi) && lo > 0.0 && lo <= hi; };
    if (!std::isfinite(t.amplitude_m) || !(t.amplitude_m >= 0.0 && t.amplitude_m <= 0.1))
      return fail(out_of_range, "tremor.amplitude_m");
    if (!std::isfinite(t.drift_amplitude_m) || !(t.drift_amplitude_m >= 0.0 && t.drift_amplitude_m <= 0.1))
      return fail(out_of_range, "tremor.drift_amplitude_m");
    if (t.components < 1 || t.components > 64) return fail(out_of_range, "tremor.components");
    if (t.drift_components < 1 || t.drift_components > 64) return fail(out_of_range, "tremor.drift_components");
    if (!band(t.min_hz, t.max_hz)) return fail(out_of_range, "tremor.min_hz");
    if (!band(t.drift_min_hz, t.drift_max_hz)) return fail(out_of_range, "tremor.drift_min_hz");
    if (auto ok = validate_bounded_pose(config.vr_world_T_head, "vr_world_T_head"); !ok) return ok;
    if (!std::isfinite(script.duration_s)) return fail(not_finite, "script.duration_s");
    if (!(script.duration_s >= 0.0 && script.duration_s <= 1e6)) return fail(out_of_range, "script.duration_s");
    if (auto ok = detail::validate_keys(script.left, "script.left"); !ok) return ok;
    return detail::validate_keys(script.right, "script.right");
  }

  [[nodiscard]] static std::expected<ScriptedOperator, InputError> create(const TaskScript& script,
                                                                          const Config& config, std::uint64_t seed) {
    if (auto ok = validate(script, config); !ok) return std::unexpected(ok.error());
    return ScriptedOperator(Unchecked{}, script, config, seed);
  }

  /// As create(), throwing std::invalid_argument on a bad script or config.
  ScriptedOperator(const TaskScript& script, const Config& config, std::uint64_t seed)
      : ScriptedOperator(Unchecked{}, checked(script, config), config, seed) {}

  void poll(double t_s, std::vector<TimedSample>& arrived) override {
    last_poll_s_ = std::max(last_poll_s_, t_s);
    for (const auto* tick = clock_.peek(); tick != nullptr && tick->arrival_s <= t_s; tick = clock_.peek()) {
      if (!tick->lost) arrived.push_back(TimedSample{tick->arrival_s, tick->stamp_s, sample_at(tick->stamp_s)});
      clock_.pop();
    }
  }

  /// After script.duration_s + latency + jitter, once polled there.
  [[nodiscard]] bool finished(double t_s) const override {
    return t_s >= clock_.last_arrival_bound_s() && last_poll_s_ >= clock_.last_arrival_bound_s();
  }

  /// The measured sample at `t_s` (tremor and drift included), before latency and loss.
  [[nodiscard]] OperatorSample sample_at(double t_s) const {
    OperatorSample s;
    s.left = hand_at(0, t_s);
    s.right = hand_at(1, t_s);
    s.vr_world_T_head = head_;
    return s;
  }

  [[nodiscard]] const std::string& name() const noexcept { return name_; }

 private:
  struct Unchecked {};
  static const TaskScript& checked(const TaskScript& script, const Config& config) {
    if (auto ok = validate(script, config); !ok) throw std::invalid_argument("ScriptedOperator: " + ok.error().what());
    return script;
  }

  ScriptedOperator(Unchecked, const TaskScript& script, const Config& config, std::uint64_t seed)
      : name_(script.name),
        keys_{detail::to_keys(script.left), detail::to_keys(script.right)},
        head_(config.vr_world_T_head),
        clock_(config.stream, script.duration_s, seed) {
    // Separate streams: switching the drift off leaves the tremor as it was.
    detail::Rng rng(seed, 1);
    detail::Rng drift_rng(seed, 5);
    const TremorConfig& t = config.tremor;
    for (int hand = 0; hand < 2; ++hand)
      for (int axis = 0; axis < 3; ++axis) {
        const auto h = static_cast<std::size_t>(hand);
        const auto a = static_cast<std::size_t>(axis);
        if (t.amplitude_m > 0.0) tremor_[h][a] = detail::oscillators(rng, t.components, t.min_hz, t.max_hz, t.amplitude_m);
        if (t.drift_amplitude_m > 0.0)
          drift_[h][a] = detail::oscillators(drift_rng, t.drift_components, t.drift_min_hz, t.drift_max_hz, t.drift_amplitude_m);
      }
  }

  HandInput hand_at(int hand, double t_s) const {
    const auto h = static_cast<std::size_t>(hand);
    HandInput in = detail::evaluate(keys_[h], t_s);
    if (!in.tracked) return in;
    for (std::size_t a = 0; a < 3; ++a) {
      if (!tremor_[h][a].empty()) in.vr_world_T_hand.translation()[static_cast<Eigen::Index>(a)] += detail::evaluate(tremor_[h][a], t_s);
      if (!drift_[h][a].empty()) in.vr_world_T_hand.translation()[static_cast<Eigen::Index>(a)] += detail::evaluate(drift_[h][a], t_s);
    }
    return in;
  }

  std::string name_;
  std::array<std::vector<detail::Key>, 2> keys_;
  Eigen::Isometry3d head_;
  std::array<std::array<std::vector<detail::Oscillator>, 3>, 2> tremor_{};
  std::array<std::array<std::vector<detail::Oscillator>, 3>, 2> drift_{};
  detail::StreamClock clock_;
  double last_poll_s_ = -std::numeric_limits<double>::infinity();
};

// ---------------------------------------------------------------------------
// The adversarial operator
// ---------------------------------------------------------------------------

enum class AdversarialMotion : std::uint8_t {
  into_each_other,  ///< each hand's target at the other tool's start position
  into_torso,       ///< targets in front of the torso, x ≈ 0, z ≈ 0.9
  into_table,       ///< targets 10 cm below the table top, x ≈ 0.6
  singularity,      ///< the arm fully stretched: 1.2 m from its base
  out_of_reach,     ///< 2 m from the base
  fast_jumps,       ///< back-to-back moves between random points at the peak speed
};

constexpr std::string_view to_string(AdversarialMotion m) noexcept {
  switch (m) {
    case AdversarialMotion::into_each_other: return "into_each_other";
    case AdversarialMotion::into_torso: return "into_torso";
    case AdversarialMotion::into_table: return "into_table";
    case AdversarialMotion::singularity: return "singularity";
    case AdversarialMotion::out_of_reach: return "out_of_reach";
    case AdversarialMotion::fast_jumps: return "fast_jumps";
  }
  return "unknown";
}

inline constexpr std::size_t adversarial_motion_count = 6;

struct AdversarialConfig {
  StreamConfig stream{};
  /// At least this long [s]; longer if the first round of all six motions
  /// needs it (every run has each motion at least once).
  double duration_s = 20.0;
  double max_speed = 1.0;  ///< peak hand speed [m/s]
  /// The controller's validation bound (examples/config: 4.5 m/s); max_speed
  /// must stay below it, so the adversary is fast but never a rejected jump.
  double validation_max_linear_speed = 4.5;
  double engage_after_s = 0.3;  ///< grips released until then (the dead-man needs it)
  double grip_engaged = 0.7;
  double min_motion_s = 1.5;  ///< each motion lasts this … [s]
  double max_motion_s = 3.0;  ///< … to this (longer if its move needs it) [s]
  double min_hold_s = 0.3;    ///< at least this long pressing at the target [s]
  double target_jitter_m = 0.03;  ///< seeded ± on the torso, table and jump targets [m]
  /// The arm bases (dual_arm.urdf: left_mount / right_mount on the torso) [m].
  Eigen::Vector3d world_p_base_left{0.0, 0.053, 1.03};
  Eigen::Vector3d world_p_base_right{0.0, -0.053, 1.03};
  Eigen::Vector3d torso_target{0.0, 0.0, 0.9};  ///< each hand at ±0.08 m in y from it [m]
  double table_top_z = 0.75;  ///< [m]
  double table_x = 0.6;       ///< [m]
  double below_table_m = 0.10;
  double stretch_m = 1.2;       ///< the singular target's distance from the base [m]
  double out_of_reach_m = 2.0;  ///< [m]
  /// Re-engagement on feedback: when the arm is not ACTIVE for `settle_s`
  /// after an engagement, release the grip for `release_s`, then squeeze again.
  double settle_s = 0.5;
  double release_s = 0.3;
  Eigen::Isometry3d vr_world_T_head = Eigen::Isometry3d(Eigen::Translation3d(0.0, 0.0, 1.6));
};

/// One planned motion: its kind, when, and the hands' targets (the last
/// point, for jumps) [m].
struct AdversarialMotionPlan {
  AdversarialMotion kind;
  double start_s;
  double end_s;
  Eigen::Vector3d target[2];
};

/// Engages both grips, then a seeded sequence of bad motions (each kind at
/// least once, in a seeded order, then seeded picks), each hand moving on
/// minimum-jerk segments at most `max_speed`, keeping its start orientation.
/// Hand poses are tool targets in the world (the relative mapping with
/// identity frames turns hand displacement into tool displacement). It uses
/// the feedback to re-engage an arm that stopped, so it keeps attacking.
class AdversarialOperator final : public OperatorSource {
 public:
  using Config = AdversarialConfig;

  [[nodiscard]] static std::expected<void, InputError> validate(const Eigen::Isometry3d& left,
                                                                const Eigen::Isometry3d& right, const Config& c) {
    using enum InputErrorCode;
    const auto fail = [](InputErrorCode code, const char* argument) {
      return std::expected<void, InputError>(std::unexpected(InputError{code, argument}));
    };
    if (auto ok = validate_bounded_pose(left, "world_T_tool0_left"); !ok) return ok;
    if (auto ok = validate_bounded_pose(right, "world_T_tool0_right"); !ok) return ok;
    if (auto ok = detail::validate_stream(c.stream); !ok) return ok;
    const auto positive = [](double x) { return std::isfinite(x) && x > 0.0; };
    const auto nonnegative = [](double x) { return std::isfinite(x) && x >= 0.0; };
    if (!positive(c.duration_s) || c.duration_s > 1e6) return fail(out_of_range, "duration_s");
    if (!positive(c.max_speed)) return fail(out_of_range, "max_speed");
    if (!positive(c.validation_max_linear_speed) || !(c.max_speed < c.validation_max_linear_speed))
      return fail(out_of_range, "validation_max_linear_speed");
    if (!nonnegative(c.engage_after_s)) return fail(out_of_range, "engage_after_s");
    if (!(c.grip_engaged >= 0.0 && c.grip_engaged <= 1.0)) return fail(out_of_range, "grip_engaged");
    if (!positive(c.min_motion_s) || !(std::isfinite(c.max_motion_s) && c.max_motion_s >= c.min_motion_s))
      return fail(out_of_range, "min_motion_s");
    if (!nonnegative(c.min_hold_s)) return fail(out_of_range, "min_hold_s");
    if (!nonnegative(c.target_jitter_m)) return fail(out_of_range, "target_jitter_m");
    if (!c.world_p_base_left.allFinite() || !c.world_p_base_right.allFinite() || !c.torso_target.allFinite())
      return fail(not_finite, "world_p_base");
    if (!std::isfinite(c.table_top_z) || !std::isfinite(c.table_x) || !nonnegative(c.below_table_m))
      return fail(not_finite, "table_top_z");
    if (!positive(c.stretch_m) || !positive(c.out_of_reach_m)) return fail(out_of_range, "stretch_m");
    if (!nonnegative(c.settle_s) || !positive(c.release_s)) return fail(out_of_range, "release_s");
    return validate_bounded_pose(c.vr_world_T_head, "vr_world_T_head");
  }

  [[nodiscard]] static std::expected<AdversarialOperator, InputError> create(const Eigen::Isometry3d& world_T_tool0_left,
                                                                             const Eigen::Isometry3d& world_T_tool0_right,
                                                                             const Config& config, std::uint64_t seed) {
    if (auto ok = validate(world_T_tool0_left, world_T_tool0_right, config); !ok) return std::unexpected(ok.error());
    return AdversarialOperator(world_T_tool0_left, world_T_tool0_right, config, seed);
  }

  /// As create(), throwing std::invalid_argument on a bad config.
  AdversarialOperator(const Eigen::Isometry3d& world_T_tool0_left, const Eigen::Isometry3d& world_T_tool0_right,
                      const Config& config, std::uint64_t seed)
      : config_(checked(world_T_tool0_left, world_T_tool0_right, config)),
        clock_(config.stream, plan(world_T_tool0_left, world_T_tool0_right, seed), seed) {}

  void poll(double t_s, std::vector<TimedSample>& arrived) override {
    last_poll_s_ = std::max(last_poll_s_, t_s);
    for (const auto* tick = clock_.peek(); tick != nullptr && tick->arrival_s <= t_s; tick = clock_.peek()) {
      // Every sample's grip logic runs, lost or not: the stream does not
      // depend on which samples get through.
      OperatorSample s = sample_at(tick->stamp_s);
      if (!tick->lost) arrived.push_back(TimedSample{tick->arrival_s, tick->stamp_s, s});
      clock_.pop();
    }
  }

  void feedback(double t_s, const OperatorFeedback& fb) override {
    OperatorSource::feedback(t_s, fb);
    for (std::size_t h = 0; h < 2; ++h) {
      if (fb.state[h] == ArmState::active) {
        hands_[h].stopped_since_s.reset();
      } else if (!hands_[h].stopped_since_s) {
        hands_[h].stopped_since_s = t_s;
      }
    }
  }

  /// After script.duration_s + latency + jitter, once polled there.
  [[nodiscard]] bool finished(double t_s) const override {
    return t_s >= clock_.last_arrival_bound_s() && last_poll_s_ >= clock_.last_arrival_bound_s();
  }

  /// The planned motions, in order.
  [[nodiscard]] const std::vector<AdversarialMotionPlan>& motions() const noexcept { return motions_; }
  /// How long it streams [s].
  [[nodiscard]] double duration_s() const noexcept { return duration_s_; }

 private:
  struct HandState {
    std::optional<double> stopped_since_s;  ///< feedback: not ACTIVE since then
    double engaged_at_s = 0.0;
    double release_from_s = std::numeric_limits<double>::infinity();
    double release_to_s = -std::numeric_limits<double>::infinity();
  };

  static const Config& checked(const Eigen::Isometry3d& l, const Eigen::Isometry3d& r, const Config& c) {
    if (auto ok = validate(l, r, c); !ok) throw std::invalid_argument("AdversarialOperator: " + ok.error().what());
    return c;
  }

  // Builds keys_ and motions_; returns the duration.
  double plan(const Eigen::Isometry3d& tool0_left, const Eigen::Isometry3d& tool0_right, std::uint64_t seed) {
    const Config& c = config_;
    detail::Rng rng(seed, 4);
    const Eigen::Isometry3d tool0[2] = {tool0_left, tool0_right};
    const Eigen::Vector3d base[2] = {c.world_p_base_left, c.world_p_base_right};
    const double side[2] = {1.0, -1.0};
    Eigen::Vector3d at[2] = {tool0_left.translation(), tool0_right.translation()};
    double trigger = 0.0;
    const auto push = [&](double t, const Eigen::Vector3d* p, double grip) {
      for (std::size_t h = 0; h < 2; ++h) {
        Eigen::Isometry3d T = tool0[h];
        T.translation() = p[h];
        keys_[h].push_back(detail::Key{t, T, Eigen::Quaterniond(T.linear()).normalized(), grip, trigger});
      }
    };
    const auto jitter = [&]() -> Eigen::Vector3d { return rng.uniform3(-1.0, 1.0) * c.target_jitter_m; };
    // A minimum-jerk move of both hands at most max_speed (peak 1.875 d / T).
    const auto move = [&](double t, const Eigen::Vector3d* to, double min_s) {
      const double d = std::max((to[0] - at[0]).norm(), (to[1] - at[1]).norm());
      const double T = std::max(min_s, 1.875 * d / c.max_speed);
      at[0] = to[0];
      at[1] = to[1];
      push(t + T, at, c.grip_engaged);
      return t + T;
    };

    push(0.0, at, 0.0);
    push(c.engage_after_s, at, c.grip_engaged);
    double t = c.engage_after_s + c.settle_s;
    push(t, at, c.grip_engaged);

    std::array<AdversarialMotion, adversarial_motion_count> bag{};
    for (std::size_t i = 0; i < bag.size(); ++i) bag[i] = static_cast<AdversarialMotion>(i);
    for (std::size_t i = bag.size() - 1; i > 0; --i) std::swap(bag[i], bag[rng.below(i + 1)]);
    std::size_t done = 0;
    while (done < bag.size() || t < c.duration_s) {
      const AdversarialMotion kind = done < bag.size() ? bag[done] : static_cast<AdversarialMotion>(rng.below(bag.size()));
      ++done;
      trigger = rng.uniform() < 0.5 ? 0.0 : 1.0;
      const double planned = rng.uniform(c.min_motion_s, c.max_motion_s);
      const double start = t;
      Eigen::Vector3d target[2];
      if (kind == AdversarialMotion::fast_jumps) {
        while (t - start < planned) {
          for (std::size_t h = 0; h < 2; ++h) {
            const double x = rng.uniform(0.25, 0.65);
            const double y = side[h] * rng.uniform(0.05, 0.45);
            const double z = rng.uniform(0.8, 1.2);
            target[h] = Eigen::Vector3d(x, y, z);
          }
          t = move(t, target, 0.1);
        }
      } else {
        for (std::size_t h = 0; h < 2; ++h) {
          switch (kind) {
            case AdversarialMotion::into_each_other: target[h] = tool0[1 - h].translation(); break;
            case AdversarialMotion::into_torso:
              target[h] = c.torso_target + Eigen::Vector3d(0.0, side[h] * 0.08, 0.0) + jitter();
              break;
            case AdversarialMotion::into_table: {
              const double dx = rng.uniform(-1.0, 1.0) * c.target_jitter_m;
              const double dy = rng.uniform(-1.0, 1.0) * c.target_jitter_m;
              target[h] = Eigen::Vector3d(c.table_x + dx, side[h] * 0.15 + dy, c.table_top_z - c.below_table_m);
              break;
            }
            case AdversarialMotion::singularity: {
              Eigen::Vector3d dir = tool0[h].translation() - base[h];
              if (dir.norm() < 1e-6) dir = Eigen::Vector3d::UnitX();
              dir = dir.normalized() + 0.2 * rng.uniform3(-1.0, 1.0);
              target[h] = base[h] + c.stretch_m * dir.normalized();
              break;
            }
            case AdversarialMotion::out_of_reach: {
              const double x = rng.uniform(0.5, 1.0);
              const double y = side[h] * rng.uniform(0.1, 0.6);
              const double z = rng.uniform(-0.3, 0.3);
              const Eigen::Vector3d dir(x, y, z);
              target[h] = base[h] + c.out_of_reach_m * dir.normalized();
              break;
            }
            case AdversarialMotion::fast_jumps: break;
          }
        }
        t = move(t, target, 0.3);
        t = std::max(t + c.min_hold_s, start + planned);
        push(t, at, c.grip_engaged);
      }
      motions_.push_back(AdversarialMotionPlan{kind, start, t, {target[0], target[1]}});
    }
    duration_s_ = t;
    for (HandState& h : hands_) h.engaged_at_s = c.engage_after_s;
    return duration_s_;
  }

  OperatorSample sample_at(double t_s) {
    OperatorSample s;
    HandInput* hand[2] = {&s.left, &s.right};
    for (std::size_t h = 0; h < 2; ++h) {
      *hand[h] = detail::evaluate(keys_[h], t_s);
      HandState& st = hands_[h];
      if (hand[h]->grip < config_.grip_engaged) continue;  // not in the engaged phase
      if (st.stopped_since_s && *st.stopped_since_s <= t_s && t_s >= st.engaged_at_s + config_.settle_s &&
          t_s >= st.release_to_s) {
        st.release_from_s = t_s;
        st.release_to_s = t_s + config_.release_s;
        st.engaged_at_s = st.release_to_s;
        st.stopped_since_s.reset();  // the next feedback says whether it worked
      }
      if (t_s >= st.release_from_s && t_s < st.release_to_s) hand[h]->grip = 0.0;
    }
    s.vr_world_T_head = config_.vr_world_T_head;
    return s;
  }

  Config config_;
  std::array<std::vector<detail::Key>, 2> keys_;
  std::vector<AdversarialMotionPlan> motions_;
  double duration_s_ = 0.0;
  std::array<HandState, 2> hands_{};
  detail::StreamClock clock_;  // after keys_ … hands_: its duration comes from plan()
  double last_poll_s_ = -std::numeric_limits<double>::infinity();
};

// ---------------------------------------------------------------------------
// Fault injection
// ---------------------------------------------------------------------------

enum class FaultKind : std::uint8_t {
  heartbeat_loss,    ///< no samples in the window
  nan_pose,          ///< the selected hands' poses are NaN in the window
  pose_jump,         ///< the selected hands' positions step by `jump_m` in the window
  dead_man_chatter,  ///< the selected hands' grips toggle at `chatter_hz` in the window
  link_loss,         ///< from `start_s` on, nothing, for good
};

constexpr std::string_view to_string(FaultKind k) noexcept {
  switch (k) {
    case FaultKind::heartbeat_loss: return "heartbeat_loss";
    case FaultKind::nan_pose: return "nan_pose";
    case FaultKind::pose_jump: return "pose_jump";
    case FaultKind::dead_man_chatter: return "dead_man_chatter";
    case FaultKind::link_loss: return "link_loss";
  }
  return "unknown";
}

/// One fault. Its window is [start_s, start_s + duration_s) in arrival time:
/// it touches exactly the samples that arrive in it.
struct Fault {
  FaultKind kind = FaultKind::heartbeat_loss;
  double start_s = 0.0;     ///< [s]
  double duration_s = 0.0;  ///< [s]; ignored by link_loss (for good)
  bool left = true;         ///< the hands it touches (nan_pose, pose_jump, chatter)
  bool right = true;
  Eigen::Vector3d jump_m{0.0, 0.0, 0.5};  ///< pose_jump's step [m]
  /// dead_man_chatter: a square wave of this frequency [Hz]; each half period
  /// (25 ms at 20 Hz) the grip is released (0) and then the operator's own,
  /// starting released at start_s.
  double chatter_hz = 20.0;

  [[nodiscard]] double end_s() const noexcept {
    return kind == FaultKind::link_loss ? std::numeric_limits<double>::infinity() : start_s + duration_s;
  }
  [[nodiscard]] bool covers(double t_s) const noexcept { return t_s >= start_s && t_s < end_s(); }
};

struct FaultPlan {
  std::vector<Fault> faults;

  [[nodiscard]] static std::expected<FaultPlan, InputError> create(std::vector<Fault> faults) {
    using enum InputErrorCode;
    for (std::size_t i = 0; i < faults.size(); ++i) {
      const Fault& f = faults[i];
      const int index = static_cast<int>(i);
      if (!std::isfinite(f.start_s) || !std::isfinite(f.chatter_hz) || !f.jump_m.allFinite() ||
          (f.kind != FaultKind::link_loss && !std::isfinite(f.duration_s)))
        return std::unexpected(InputError{not_finite, "faults", index});
      if (f.start_s < 0.0 || (f.kind != FaultKind::link_loss && f.duration_s < 0.0) || !(f.chatter_hz > 0.0) ||
          static_cast<std::size_t>(f.kind) > static_cast<std::size_t>(FaultKind::link_loss))
        return std::unexpected(InputError{out_of_range, "faults", index});
    }
    return FaultPlan{std::move(faults)};
  }
};

/// "kind[:left|:right]@start+duration" (seconds), e.g. "nan_pose@5+0.2",
/// "pose_jump:right@6+0.3", "link_loss@8" (for good); the app's --fault
/// option. Without a hand a fault touches both; heartbeat_loss and
/// link_loss lose the whole stream and take no hand.
[[nodiscard]] inline std::expected<Fault, std::string> parse_fault(std::string_view spec) {
  const auto at = spec.find('@');
  if (at == std::string_view::npos)
    return std::unexpected("fault '" + std::string(spec) + "': expected kind[:left|:right]@start+duration");
  std::string_view name = spec.substr(0, at);
  Fault f;
  if (const auto colon = name.find(':'); colon != std::string_view::npos) {  // kind:left or kind:right
    const std::string_view hand = name.substr(colon + 1);
    if (hand != "left" && hand != "right")
      return std::unexpected("fault '" + std::string(spec) + "': the hand after ':' must be left or right");
    f.left = hand == "left";
    f.right = hand == "right";
    name = name.substr(0, colon);
  }
  bool known = false;
  for (std::size_t k = 0; k <= static_cast<std::size_t>(FaultKind::link_loss); ++k)
    if (to_string(static_cast<FaultKind>(k)) == name) {
      f.kind = static_cast<FaultKind>(k);
      known = true;
    }
  if (!known)
    return std::unexpected("fault '" + std::string(spec) +
                           "': unknown kind (heartbeat_loss, nan_pose, pose_jump, dead_man_chatter, link_loss)");
  if (!(f.left && f.right) && (f.kind == FaultKind::heartbeat_loss || f.kind == FaultKind::link_loss))
    return std::unexpected("fault '" + std::string(spec) + "': " + std::string(to_string(f.kind)) +
                           " loses the whole stream: it takes no hand");
  const std::string_view times = spec.substr(at + 1);
  const auto plus = times.find('+');
  const auto number = [](std::string_view text, double& out) {
    const auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), out);
    return ec == std::errc{} && ptr == text.data() + text.size() && std::isfinite(out);
  };
  if (!number(times.substr(0, plus), f.start_s) || f.start_s < 0.0)
    return std::unexpected("fault '" + std::string(spec) + "': the start is not a number of seconds >= 0");
  if (plus == std::string_view::npos) {
    if (f.kind != FaultKind::link_loss)
      return std::unexpected("fault '" + std::string(spec) + "': needs a duration (kind@start+duration)");
  } else if (f.kind == FaultKind::link_loss) {
    return std::unexpected("fault '" + std::string(spec) + "': link_loss lasts for good: it takes no duration");
  } else if (!number(times.substr(plus + 1), f.duration_s) || f.duration_s < 0.0) {
    return std::unexpected("fault '" + std::string(spec) + "': the duration is not a number of seconds >= 0");
  }
  return f;
}

/// A fault starting or ending, for the logs (events.csv: kind fault).
struct FaultEvent {
  double t_s;              ///< the window's start or end [s]
  FaultKind kind;
  bool begin;              ///< true at the start, false at the end
  std::size_t fault;       ///< index in the plan
  std::size_t samples;     ///< at the end: the samples it touched (dropped or changed)
};

/// Wraps a source and injects the plan's faults into what it hands out.
/// Feedback goes through to the wrapped source.
class FaultInjector final : public OperatorSource {
 public:
  FaultInjector(OperatorSource& inner, FaultPlan plan)
      : inner_(&inner), plan_(std::move(plan)), state_(plan_.faults.size()) {}

  void poll(double t_s, std::vector<TimedSample>& arrived) override {
    scratch_.clear();
    inner_->poll(t_s, scratch_);
    for (TimedSample& s : scratch_) {
      bool drop = false;
      for (std::size_t i = 0; i < plan_.faults.size(); ++i) {
        const Fault& f = plan_.faults[i];
        if (!f.covers(s.arrival_s)) continue;
        ++state_[i].samples;
        HandInput* hands[2] = {f.left ? &s.sample.left : nullptr, f.right ? &s.sample.right : nullptr};
        switch (f.kind) {
          case FaultKind::heartbeat_loss:
          case FaultKind::link_loss: drop = true; break;
          case FaultKind::nan_pose:
            for (HandInput* h : hands)
              if (h) h->vr_world_T_hand.matrix().topRows<3>().setConstant(std::numeric_limits<double>::quiet_NaN());
            break;
          case FaultKind::pose_jump:
            for (HandInput* h : hands)
              if (h) h->vr_world_T_hand.translation() += f.jump_m;
            break;
          case FaultKind::dead_man_chatter: {
            const double half_period = 0.5 / f.chatter_hz;
            const auto phase = static_cast<std::int64_t>(std::floor((s.arrival_s - f.start_s) / half_period));
            if (phase % 2 == 0)
              for (HandInput* h : hands)
                if (h) h->grip = 0.0;
            break;
          }
        }
      }
      if (!drop) arrived.push_back(s);
    }
    for (std::size_t i = 0; i < plan_.faults.size(); ++i) {
      const Fault& f = plan_.faults[i];
      State& st = state_[i];
      if (!st.begun && t_s >= f.start_s) {
        st.begun = true;
        events_.push_back(FaultEvent{f.start_s, f.kind, true, i, 0});
      }
      if (st.begun && !st.ended && t_s >= f.end_s()) {
        st.ended = true;
        events_.push_back(FaultEvent{f.end_s(), f.kind, false, i, st.samples});
      }
    }
  }

  void feedback(double t_s, const OperatorFeedback& fb) override {
    OperatorSource::feedback(t_s, fb);
    inner_->feedback(t_s, fb);
  }

  [[nodiscard]] bool finished(double t_s) const override { return inner_->finished(t_s); }
  void start(std::chrono::steady_clock::time_point episode_start) override { inner_->start(episode_start); }
  void take_notes(std::vector<std::string>& notes) override { inner_->take_notes(notes); }

  /// Every fault start and end so far, in order.
  [[nodiscard]] const std::vector<FaultEvent>& events() const noexcept { return events_; }
  /// The samples fault `i` touched so far.
  [[nodiscard]] std::size_t samples_touched(std::size_t i) const { return state_.at(i).samples; }
  [[nodiscard]] const FaultPlan& plan() const noexcept { return plan_; }

 private:
  struct State {
    bool begun = false;
    bool ended = false;
    std::size_t samples = 0;
  };
  OperatorSource* inner_;
  FaultPlan plan_;
  std::vector<State> state_;
  std::vector<TimedSample> scratch_;
  std::vector<FaultEvent> events_;
};

}  // namespace duet::teleop
