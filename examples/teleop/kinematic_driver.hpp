// The emulated Gen3: two arms with hardware-like timing behind the driver
// concept (duet/driver/robot_driver.hpp), so that the app runs against the
// timing of the real arm without one. No physics, no contacts: the app's
// `--driver kinematic`.
//
// What it emulates, per arm, on its own 1 kHz loop (`step()`, one period h):
//   - the link: a command sent with `send_velocities` at emulated time t
//     reaches the arm at t + latency + u, u uniform in ±jitter (seeded), but
//     never before an earlier command (arrivals are made monotone: the link
//     delays, it does not reorder);
//   - the arm's loop samples the link at its ticks: at each tick the newest
//     command that has arrived becomes the commanded velocity c, held over
//     the period (a zero-order hold);
//   - the watchdog: when no new command has taken effect for
//     command_timeout_s, c becomes zero (the real arm stops when its
//     controller is late);
//   - a non-finite command is a fault of that arm: it is commanded zero
//     (it never moves on a NaN);
//   - the actuators: each joint's velocity follows c to first order,
//     dq̇/dt = (c − q̇)/τ, and q integrates q̇. With c held over the period
//     both have a closed form, used as is: over one period h, with
//     e = exp(−h/τ),
//         q̇ ← c + (q̇ − c)·e,      q ← q + c·h + (q̇ − c)·τ(1 − e),
//     exact at every tick (no discretisation error, round-off only).
// The measured state (`read_state`) is q, q̇ and the gripper at the arm's
// emulated time, which starts at the clock's epoch and advances by h per
// step, in whole nanoseconds.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include <duet/core/input_error.hpp>
#include <duet/driver/robot_driver.hpp>

#include "sim/bullet_driver.hpp"
#include "sim/sim_world.hpp"
#include "sim/task_scene.hpp"

namespace duet::teleop {

/// The emulated Gen3's timing and actuators. Checked by `EmulatedGen3::create`.
struct EmulatedGen3Config {
  /// The arm's control loop [s]: 1 kHz, as the Gen3's low-level loop; in
  /// [1e-4, 1].
  double period_s = 0.001;
  /// τ [s] of the first-order joint velocity response, > 0. 20 ms (a
  /// velocity step ~95 % reached after 60 ms) is a stand-in of the order of a
  /// Gen3 joint's velocity loop, not a measured figure: measure your arm.
  /// Small enough for the app's controller: its commands change at most at
  /// its acceleration and jerk limits, and the measured joints lag the
  /// commanded path by about q̇·(τ + latency), ≈ 0.03 rad at 1.5 rad/s, well
  /// inside its 0.1 rad max_tracking_error.
  double actuator_time_constant_s = 0.02;
  /// From `send_velocities` to the command reaching the arm [s], in [0, 1]:
  /// 2 ms, a direct Ethernet link and the arm's own loop.
  double command_latency_s = 0.002;
  /// The latency varies uniformly by ± this [s], in [0, command_latency_s].
  double command_jitter_s = 0.0005;
  /// The watchdog [s]: no new command for this long and the arm is
  /// commanded zero. At least 2·period + 2·jitter (a stream sent every
  /// period, with its jitter and the loop's sampling, is never that late),
  /// at most 3600 s. 50 ms: fifty missed periods, half the controller's
  /// 100 ms heartbeat timeout.
  double command_timeout_s = 0.05;
  std::uint64_t seed = 1;  ///< the jitter's random stream
};

class EmulatedGen3 {
 public:
  using Vec7 = Eigen::Matrix<double, 7, 1>;
  using clock = std::chrono::steady_clock;
  using time_point = clock::time_point;

  /// Both arms at rest at q0_left, q0_right [rad], time at the clock's
  /// epoch. The error names the bad field (out of range) or the joint that
  /// is not finite. Allocates the command queue; nothing allocates after.
  static std::expected<EmulatedGen3, InputError> create(const Vec7& q0_left, const Vec7& q0_right,
                                                        const EmulatedGen3Config& config = {}) {
    const auto in = [](double x, double lo, double hi) { return std::isfinite(x) && x >= lo && x <= hi; };
    const auto bad = [](const char* field) { return std::unexpected(InputError{InputErrorCode::out_of_range, field}); };
    if (!in(config.period_s, 1e-4, 1.0)) return bad("period_s");
    if (!(in(config.actuator_time_constant_s, 0.0, 3600.0) && config.actuator_time_constant_s > 0.0))
      return bad("actuator_time_constant_s");
    if (!in(config.command_latency_s, 0.0, 1.0)) return bad("command_latency_s");
    if (!in(config.command_jitter_s, 0.0, config.command_latency_s)) return bad("command_jitter_s");
    if (!in(config.command_timeout_s, 2.0 * config.period_s + 2.0 * config.command_jitter_s, 3600.0))
      return bad("command_timeout_s");
    for (int j = 0; j < 7; ++j) {
      if (!std::isfinite(q0_left[j])) return std::unexpected(InputError{InputErrorCode::not_finite, "q0_left", j});
      if (!std::isfinite(q0_right[j])) return std::unexpected(InputError{InputErrorCode::not_finite, "q0_right", j});
    }
    return EmulatedGen3(q0_left, q0_right, config);
  }

  [[nodiscard]] DriverCapabilities capabilities() const noexcept {
    return {.joints_per_arm = 7, .state_rate_hz = 1.0 / h_s_, .command_rate_hz = 1.0 / h_s_, .has_gripper = true,
            .simulated = true};
  }
  /// The state at the arm's time: always fresh (one per period).
  bool read_state(DualJointState<7>& out) noexcept {
    out = state_;
    return true;
  }
  /// Joint velocity commands [rad/s] into the link, arriving after the
  /// latency ± jitter. A non-finite entry makes that arm's command zero.
  void send_velocities(const Vec7& qd_left, const Vec7& qd_right) noexcept {
    Command& c = push();
    const std::int64_t jitter_ns =
        jitter_ns_ > 0 ? std::uniform_int_distribution<std::int64_t>(-jitter_ns_, jitter_ns_)(rng_) : 0;
    c.arrival_ns = std::max(now_ns_ + latency_ns_ + jitter_ns, last_arrival_ns_);  // never overtakes
    last_arrival_ns_ = c.arrival_ns;
    c.qd[0] = qd_left.allFinite() ? qd_left : Vec7::Zero();
    c.qd[1] = qd_right.allFinite() ? qd_right : Vec7::Zero();
  }
  /// The gripper follows at once, while the controller's command is active.
  void send_gripper(Side side, const GripperCommand& command) noexcept {
    if (!command.active) return;  // the gripper holds outside ACTIVE
    (side == Side::left ? state_.gripper_left : state_.gripper_right) = command.closing;
  }

  /// One period of the arm's loop: the commands that have arrived take
  /// effect (the newest wins), the watchdog, then the exact first-order
  /// response over the period.
  void step() noexcept {
    for (; count_ > 0 && queue_[head_].arrival_ns <= now_ns_; --count_, head_ = (head_ + 1) % queue_.size()) {
      commanded_[0] = queue_[head_].qd[0];
      commanded_[1] = queue_[head_].qd[1];
      last_effect_ns_ = now_ns_;
    }
    if (now_ns_ - last_effect_ns_ >= timeout_ns_) commanded_[0] = commanded_[1] = Vec7::Zero();
    respond(state_.q_left, state_.qd_left, commanded_[0]);
    respond(state_.q_right, state_.qd_right, commanded_[1]);
    now_ns_ += period_ns_;
    state_.stamp = time_point(std::chrono::duration_cast<clock::duration>(std::chrono::nanoseconds(now_ns_)));
  }

 private:
  struct Command {
    std::int64_t arrival_ns = 0;  ///< when it reaches the arm [ns of emulated time]
    Vec7 qd[2] = {Vec7::Zero(), Vec7::Zero()};  ///< left, right [rad/s]
  };

  EmulatedGen3(const Vec7& q0_left, const Vec7& q0_right, const EmulatedGen3Config& config)
      : period_ns_(to_ns(config.period_s)),
        latency_ns_(to_ns(config.command_latency_s)),
        jitter_ns_(to_ns(config.command_jitter_s)),
        timeout_ns_(to_ns(config.command_timeout_s)),
        h_s_(static_cast<double>(period_ns_) * 1e-9),
        decay_(std::exp(-h_s_ / config.actuator_time_constant_s)),
        travel_s_(-config.actuator_time_constant_s * std::expm1(-h_s_ / config.actuator_time_constant_s)),
        rng_(config.seed) {
    state_.q_left = q0_left;
    state_.q_right = q0_right;
    // Sent once a period, at most (latency + jitter)/h + 1 commands are on
    // their way; twice that, for a caller that sends more often.
    queue_.resize(2 * static_cast<std::size_t>((latency_ns_ + jitter_ns_) / period_ns_ + 2));
  }

  static std::int64_t to_ns(double s) noexcept { return std::llround(s * 1e9); }

  /// The next slot of the queue. Full (a caller sending much faster than
  /// the arm's loop): the oldest command is dropped, it never takes effect.
  Command& push() noexcept {
    if (count_ == queue_.size()) {
      head_ = (head_ + 1) % queue_.size();
      --count_;
    }
    return queue_[(head_ + count_++) % queue_.size()];
  }

  /// q̇ follows the held command c to first order over one period, q its
  /// integral: the closed form (see the file's comment).
  void respond(Vec7& q, Vec7& qd, const Vec7& c) const noexcept {
    const Vec7 gap = qd - c;
    q += h_s_ * c + travel_s_ * gap;
    qd = c + decay_ * gap;
  }

  std::int64_t period_ns_, latency_ns_, jitter_ns_, timeout_ns_;
  double h_s_;       ///< the period [s], as the clock advances it
  double decay_;     ///< e^{−h/τ}
  double travel_s_;  ///< τ(1 − e^{−h/τ}) [s]
  std::mt19937_64 rng_;

  DualJointState<7> state_{};
  std::int64_t now_ns_ = 0;           ///< the arm's time since the epoch [ns]
  Vec7 commanded_[2] = {Vec7::Zero(), Vec7::Zero()};  ///< the velocities the actuators follow [rad/s]
  std::int64_t last_effect_ns_ = 0;   ///< when a command last took effect (the watchdog's reference)
  std::int64_t last_arrival_ns_ = 0;  ///< the newest arrival time handed out (arrivals never go back)
  std::vector<Command> queue_;        ///< a ring of the commands on their way, oldest at head_
  std::size_t head_ = 0, count_ = 0;
};

static_assert(RobotDriver<EmulatedGen3>);

/// The emulated Gen3 at a task: the emulated arms, and the task's scene in
/// a world of its own that the arms never touch (the operator's script is
/// made from where the objects lie). Nothing is grasped and no contact is
/// seen, so the task is never judged: the episode checks the controller's
/// limits and stops, not the task.
class KinematicTaskDriver {
 public:
  using Vec7 = EmulatedGen3::Vec7;

  /// `arm`'s period and seed are replaced by `period_s` and `seed`: the
  /// arms step with the scene's world, and the episode's seed fixes the
  /// link's jitter as well as the scene.
  static std::expected<KinematicTaskDriver, std::string> create(const Vec7& q0_left, const Vec7& q0_right,
                                                                sim::Task task, std::uint64_t seed, double period_s,
                                                                EmulatedGen3Config arm = {}) {
    arm.period_s = period_s;
    arm.seed = seed;
    auto arms = EmulatedGen3::create(q0_left, q0_right, arm);
    if (!arms) return std::unexpected("emulated Gen3: " + arms.error().what());
    sim::SimWorldConfig world_config;
    world_config.time_step_s = period_s;
    auto world = sim::SimWorld::create(world_config);
    if (!world) return std::unexpected("emulated Gen3: " + world.error().what());
    auto parts = std::make_unique<Parts>(std::move(*world), std::move(*arms));
    parts->scene.emplace(sim::TaskScene::create(parts->world.world(), task, seed));
    return KinematicTaskDriver(std::move(parts));
  }

  [[nodiscard]] DriverCapabilities capabilities() const { return p_->arms.capabilities(); }
  bool read_state(DualJointState<7>& out) { return p_->arms.read_state(out); }
  void send_velocities(const Vec7& qd_left, const Vec7& qd_right) { p_->arms.send_velocities(qd_left, qd_right); }
  void send_gripper(Side side, const GripperCommand& command) { p_->arms.send_gripper(side, command); }

  /// One period: the arms move, the scene's world steps; no contact, no grasp.
  void step(std::vector<sim::CollisionEvent>&, std::vector<sim::GraspChange>&) {
    p_->world.step();
    p_->arms.step();
    p_->scene->record_step();
  }

  static constexpr bool judges_task = false;
  [[nodiscard]] const sim::TaskScene& scene() const noexcept { return *p_->scene; }
  [[nodiscard]] double time_s() const noexcept { return p_->world.time_s(); }

 private:
  struct Parts {
    Parts(sim::SimWorld w, EmulatedGen3 a) : world(std::move(w)), arms(std::move(a)) {}
    sim::SimWorld world;
    EmulatedGen3 arms;
    std::optional<sim::TaskScene> scene;  // destroyed before the world
  };
  explicit KinematicTaskDriver(std::unique_ptr<Parts> parts) : p_(std::move(parts)) {}

  std::unique_ptr<Parts> p_;
};

static_assert(RobotDriver<KinematicTaskDriver>);

}  // namespace duet::teleop
