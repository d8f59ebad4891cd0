#pragma once
/// @file
/// The last gate before the arm: joint velocity commands are limited in
/// velocity, acceleration and jerk, and near a position limit the allowed
/// velocity shrinks so the joint can always brake in time (the jerk-limited
/// form of v ≤ sqrt(2·a·d)). Commands that keep all limits pass unchanged.
///
/// Each tick picks one acceleration per joint from the window the jerk limit
/// leaves, among those from which a jerk-limited stop still keeps every
/// limit: the command's own when it is in there, otherwise the jerk-limited
/// approach to it. That "can still stop" test is what makes the limits hold
/// on every later tick, not only on this one.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <expected>
#include <limits>
#include <optional>

#include <Eigen/Core>

#include <duet/core/contract.hpp>
#include <duet/core/input_error.hpp>
#include <duet/model/chain.hpp>

namespace duet {

/// Joint limits the rate limiter enforces (dim N): positions [rad or m];
/// velocity [/s], acceleration [/s²] and jerk [/s³] magnitudes, all positive.
/// Continuous joints have position limits ±infinity.
template <int N>
struct RateLimits {
  using JointVector = Eigen::Matrix<double, N, 1>;
  JointVector position_min;
  JointVector position_max;
  JointVector velocity_max;
  JointVector acceleration_max;
  JointVector jerk_max;
};

struct RateLimiterConfig {
  /// Joint speed cap [rad/s or m/s]; each joint gets min(cap, its own limit).
  double speed_cap = 1.5;
  /// For joints whose URDF gives no acceleration limit [/s²]; without it,
  /// such a joint is an error.
  std::optional<double> default_acceleration;
  /// URDF has no jerk limits [/s³]. 200 rad/s³ takes the Gen3's 8.6 rad/s²
  /// in 43 ms: about four ticks at 90 Hz.
  double jerk = 200.0;
};

/// The chain's limits under the configuration: the speed cap applied, the
/// default acceleration filled in, every value checked (typed error naming
/// the joint when one is missing, not positive or not finite).
template <int N>
std::expected<RateLimits<N>, InputError> make_rate_limits(const Chain<N>& chain,
                                                          const RateLimiterConfig& config) {
  const int n = chain.dofs();
  RateLimits<N> out;
  out.position_min = chain.q_min();
  out.position_max = chain.q_max();
  out.velocity_max.resize(n);
  out.acceleration_max.resize(n);
  out.jerk_max.setConstant(n, config.jerk);
  const auto positive = [](double x) { return std::isfinite(x) && x > 0.0; };
  if (!positive(config.speed_cap)) return std::unexpected(InputError{InputErrorCode::out_of_range, "speed_cap"});
  if (!positive(config.jerk)) return std::unexpected(InputError{InputErrorCode::out_of_range, "jerk"});
  for (int i = 0; i < n; ++i) {
    const JointLimits& limits = chain.joints()[static_cast<std::size_t>(i)].limits;
    if (!positive(limits.velocity))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "velocity limit", i});
    out.velocity_max[i] = std::min(config.speed_cap, limits.velocity);
    const std::optional<double> accel = limits.acceleration ? limits.acceleration : config.default_acceleration;
    if (!accel || !positive(*accel))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "acceleration limit", i});
    out.acceleration_max[i] = *accel;
  }
  return out;
}

/// What changed a command (bit flags; `none` means it passed unchanged).
/// Each flag names the constraint that bound the output, read off the
/// limiter's own bookkeeping of which bound was active (never by comparing
/// the output with a limit afterwards).
enum class RateLimit : std::uint8_t {
  none = 0,
  velocity = 1 << 0,        ///< the speed limit, or braking in time to keep it
  acceleration = 1 << 1,
  jerk = 1 << 2,            ///< the jerk limit, or the jerk-limited approach to the command
  position = 1 << 3,        ///< braking in time before a position limit
  /// The joint was already past a limit or unable to stop before it (only
  /// after a reset outside the limits): it may only stop or move back.
  position_infeasible = 1 << 4,
  invalid_command = 1 << 5, ///< NaN/inf in the command: the joints brake to rest
  /// Faster than the velocity limit, or unable to avoid passing it (after a
  /// `reset` above it or a lowered limit): returning inside it as fast as the
  /// acceleration and jerk limits allow, without undershoot.
  over_speed = 1 << 6,
  /// Acceleration above its limit (after a `reset` with it or a lowered
  /// limit): falling back inside it at the full jerk.
  over_acceleration = 1 << 7,
};
constexpr RateLimit operator|(RateLimit a, RateLimit b) noexcept {
  return static_cast<RateLimit>(static_cast<std::uint8_t>(a) | static_cast<std::uint8_t>(b));
}
constexpr RateLimit& operator|=(RateLimit& a, RateLimit b) noexcept { return a = a | b; }
constexpr bool has(RateLimit set, RateLimit flag) noexcept {
  return (static_cast<std::uint8_t>(set) & static_cast<std::uint8_t>(flag)) != 0;
}

struct RateLimitResult {
  RateLimit limited_by = RateLimit::none;
  int first_limited_joint = -1;  ///< the lowest-index joint that was changed
};

namespace detail {

/// How far [rad or m] a joint moving with velocity v and acceleration a
/// still goes in the + direction when it stops as fast as the acceleration
/// limit A and jerk limit J allow: ramp the acceleration down at J (to −A at
/// most), hold, ramp it back to 0 as the velocity reaches 0. An acceleration
/// below −A (after a lowered limit) first ramps back up to −A. Never
/// negative; grows with v and with a, which the limiter's search relies on.
inline double brake_travel(double v, double a, double A, double J) noexcept {
  double x = 0.0;
  const auto advance = [&](double jerk, double t) {
    x += v * t + a * t * t / 2.0 + jerk * t * t * t / 6.0;
    v += a * t + jerk * t * t / 2.0;
    a += jerk * t;
  };
  const double v_if_a_ramped_to_zero = v + a * std::abs(a) / (2.0 * J);
  if (v_if_a_ramped_to_zero <= 0.0) {
    if (v <= 0.0) return 0.0;  // it never moves forward again
    // Already braking hard enough: ramp a up; v reaches 0 on the way.
    advance(J, (-a - std::sqrt(std::max(a * a - 2.0 * J * v, 0.0))) / J);
    return std::max(x, 0.0);
  }
  if (a < -A) {  // braking harder than the (new) limit allows: back to −A first
    advance(J, (-A - a) / J);
    a = -A;
  }
  double a_peak = -std::sqrt(J * v + a * a / 2.0);
  double hold = 0.0;
  if (a_peak < -A) {
    hold = (v + (a * a - 2.0 * A * A) / (2.0 * J)) / A;
    a_peak = -A;
  }
  advance(-J, std::max(a - a_peak, 0.0) / J);
  advance(0.0, std::max(hold, 0.0));
  advance(J, -a_peak / J);
  return std::max(x, 0.0);
}

/// The acceleration x this tick that heads for a velocity `room` [/s] away
/// (either sign) as fast as the jerk allows while still arriving on it with
/// zero acceleration: after x, ramping the acceleration back to zero by J·dt
/// a tick changes the velocity by dt·(x + (x ∓ J·dt) + …) = room at most.
/// Exact for the ticked ramp, so a command stream that keeps its limits is
/// never held back by it, and following it lands on the velocity exactly.
/// Continuous and increasing in `room`, odd, zero at zero.
inline double acceleration_towards(double room, double J, double dt) noexcept {
  const double r = std::abs(room);
  // With m full jerk steps after this tick, the gain is dt·((m+1)·x − J·dt·m(m+1)/2),
  // and m is the largest with m(m+1)/2 ≤ r / (J·dt²).
  const double steps = r / (J * dt * dt);
  double m = std::floor((std::sqrt(1.0 + 8.0 * steps) - 1.0) / 2.0);
  if ((m + 1.0) * (m + 2.0) / 2.0 <= steps) m += 1.0;  // rounding of the sqrt
  if (m > 0.0 && m * (m + 1.0) / 2.0 > steps) m -= 1.0;
  return std::copysign(r / (dt * (m + 1.0)) + J * dt * m / 2.0, room);
}

}  // namespace detail

/// Velocity, acceleration and jerk limiter for one arm's joint commands, at
/// a fixed control period. Holds the limits (model) and the last output with
/// the position it leads to (state). Not thread-safe: one per arm, called
/// from the control thread. `limit`, `reset` and `set_limits` allocate
/// nothing and never throw.
///
/// The position is integrated from the commands (each held for one period),
/// so the limiter must be `reset` to the measured state whenever control
/// (re)starts: on every entry to ACTIVE, so no stale command survives a pause.
///
/// Every state the limiter can be put in is handled: a reset above the speed
/// limit or with an acceleration, a reset past a position limit, limits
/// changed while moving (`set_limits`, e.g. entering a reduced-speed mode).
/// The output returns inside the limits as fast as A and J allow, never
/// reversing against the command, and the status says `over_speed`.
template <int N>
class RateLimiter {
 public:
  using JointVector = Eigen::Matrix<double, N, 1>;

  /// Checks limits: positive and finite velocity, acceleration and jerk
  /// limits; position_min < position_max, not NaN (±infinity for continuous
  /// joints); all of one size. The typed error names the field and joint.
  /// The ranges `check` and `create` accept: limits in [min_limit, max_*]
  /// (per second, per s², per s³) and a period in [min_period_s, max_period_s].
  static constexpr double min_limit = 1e-6;
  static constexpr double max_velocity = 1e3;
  static constexpr double max_acceleration = 1e6;
  static constexpr double max_jerk = 1e9;
  static constexpr double min_period_s = 1e-6;
  static constexpr double max_period_s = 1.0;

  static std::expected<void, InputError> check(const RateLimits<N>& limits) noexcept {
    const auto bad = [](const char* what, int i) {
      return std::unexpected(InputError{InputErrorCode::out_of_range, what, i});
    };
    const auto n = limits.velocity_max.size();
    if (limits.position_min.size() != n || limits.position_max.size() != n ||
        limits.acceleration_max.size() != n || limits.jerk_max.size() != n)
      return std::unexpected(InputError{InputErrorCode::wrong_size, "limits"});
    // Beyond what a physical joint has, the limiter's arithmetic breaks
    // down: a subnormal J·dt² divides 0 by 0, and a huge A·dt² braking margin
    // is wider than the joint's range. Inside these ranges every product
    // with a period in [min_period_s, max_period_s] is a normal number.
    const auto within_range = [](double x, double hi) { return std::isfinite(x) && x >= min_limit && x <= hi; };
    for (int i = 0; i < n; ++i) {
      if (!within_range(limits.velocity_max[i], max_velocity)) return bad("velocity_max", i);
      if (!within_range(limits.acceleration_max[i], max_acceleration)) return bad("acceleration_max", i);
      if (!within_range(limits.jerk_max[i], max_jerk)) return bad("jerk_max", i);
      if (!(limits.position_min[i] < limits.position_max[i]) || std::isnan(limits.position_min[i]) ||
          std::isnan(limits.position_max[i]))
        return bad("position_min/position_max", i);
    }
    return {};
  }

  /// Checks the limits (see `check`) and the period [s]. The state starts at
  /// rest at the range's centre and must be `reset` to the measured state
  /// before use.
  static std::expected<RateLimiter, InputError> create(const RateLimits<N>& limits, double period_s) {
    if (!(std::isfinite(period_s) && period_s >= min_period_s && period_s <= max_period_s))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "period_s"});
    if (auto checked = check(limits); !checked) return std::unexpected(checked.error());
    return RateLimiter(limits, period_s);
  }

  /// New limits on a live limiter (e.g. a reduced-speed mode on or off), same
  /// size, checked as in `create`; the state is kept. From the next tick the
  /// output obeys them; where the state is outside them (faster than a lowered
  /// speed limit, accelerating harder than a lowered acceleration limit) it
  /// returns inside as fast as the new limits allow and says so
  /// (`over_speed`, `over_acceleration`). Nothing changes on error.
  std::expected<void, InputError> set_limits(const RateLimits<N>& limits) noexcept {
    if (limits.velocity_max.size() != dofs()) return std::unexpected(InputError{InputErrorCode::wrong_size, "limits"});
    if (auto checked = check(limits); !checked) return checked;
    limits_ = limits;  // same sizes: no allocation
    return {};
  }

  /// Starts from the measured positions, velocities and accelerations (dim
  /// N), forgetting every earlier command. Any finite state is accepted, also
  /// beyond the limits: the output then returns inside them. Nothing changes
  /// on error.
  template <class Q, class V, class A>
  std::expected<void, InputError> reset(const Eigen::MatrixBase<Q>& q_measured,
                                        const Eigen::MatrixBase<V>& qd_measured,
                                        const Eigen::MatrixBase<A>& qdd_measured) noexcept {
    if (q_measured.size() != dofs()) return std::unexpected(InputError{InputErrorCode::wrong_size, "q_measured"});
    if (qd_measured.size() != dofs()) return std::unexpected(InputError{InputErrorCode::wrong_size, "qd_measured"});
    if (qdd_measured.size() != dofs()) return std::unexpected(InputError{InputErrorCode::wrong_size, "qdd_measured"});
    for (int i = 0; i < dofs(); ++i) {
      if (!std::isfinite(q_measured[i])) return std::unexpected(InputError{InputErrorCode::not_finite, "q_measured", i});
      if (!std::isfinite(qd_measured[i])) return std::unexpected(InputError{InputErrorCode::not_finite, "qd_measured", i});
      if (!std::isfinite(qdd_measured[i]))
        return std::unexpected(InputError{InputErrorCode::not_finite, "qdd_measured", i});
    }
    q_ = q_measured;
    qd_ = qd_measured;
    qdd_ = qdd_measured;
    following_.setConstant(true);
    reasons_.setZero();
    return {};
  }
  /// With zero acceleration.
  template <class Q, class V>
  std::expected<void, InputError> reset(const Eigen::MatrixBase<Q>& q_measured,
                                        const Eigen::MatrixBase<V>& qd_measured) noexcept {
    return reset(q_measured, qd_measured, JointVector::Zero(dofs()));
  }
  /// At rest at the measured positions.
  template <class Q>
  std::expected<void, InputError> reset(const Eigen::MatrixBase<Q>& q_measured) noexcept {
    return reset(q_measured, JointVector::Zero(dofs()), JointVector::Zero(dofs()));
  }

  /// Limits one command qd_command (dim N) into qd_out (dim N). A command
  /// with a NaN or infinite entry is not followed: all joints brake to rest,
  /// and the result says so. qd_out may not alias qd_command.
  template <class In, class Out>
  RateLimitResult limit(const Eigen::MatrixBase<In>& qd_command, Eigen::MatrixBase<Out>& qd_out) noexcept {
    return run(qd_command, qd_out, true);
  }

  /// One tick of the controlled stop (SAFE-STOP) into qd_out (dim N): every
  /// joint heads for rest along the jerk-limited approach, never following a
  /// step to zero that its acceleration could not hold (which would overshoot
  /// and come back), and keeps every limit as `limit` does. At rest it stays.
  template <class Out>
  RateLimitResult brake(Eigen::MatrixBase<Out>& qd_out) noexcept {
    return run(JointVector::Zero(dofs()), qd_out, false);
  }

  [[nodiscard]] int dofs() const noexcept { return static_cast<int>(limits_.velocity_max.size()); }
  [[nodiscard]] double period() const noexcept { return dt_; }
  [[nodiscard]] const RateLimits<N>& limits() const noexcept { return limits_; }
  /// The state after the last tick: where the commands lead [rad or m], the
  /// last output [/s], and its change per period [/s²].
  [[nodiscard]] const JointVector& position() const noexcept { return q_; }
  [[nodiscard]] const JointVector& velocity() const noexcept { return qd_; }
  [[nodiscard]] const JointVector& acceleration() const noexcept { return qdd_; }
  /// What bound joint i in the last tick (`none`: its command passed).
  [[nodiscard]] RateLimit limited_by(int joint) const noexcept {
    DUET_EXPECTS(joint >= 0 && joint < dofs(), "a joint of this limiter");
    return static_cast<RateLimit>(reasons_[joint]);
  }

 private:
  RateLimiter(const RateLimits<N>& limits, double period_s)
      : limits_(limits),
        dt_(period_s),
        q_((limits.position_min + limits.position_max) / 2.0),
        qd_(JointVector::Zero(limits.velocity_max.size())),
        qdd_(JointVector::Zero(limits.velocity_max.size())),
        following_(Eigen::Matrix<bool, N, 1>::Constant(limits.velocity_max.size(), true)),
        reasons_(Eigen::Matrix<std::uint8_t, N, 1>::Zero(limits.velocity_max.size())) {
    for (int i = 0; i < dofs(); ++i)
      if (!std::isfinite(q_[i])) q_[i] = 0.0;  // continuous joints
  }

  template <class In, class Out>
  RateLimitResult run(const Eigen::MatrixBase<In>& qd_command, Eigen::MatrixBase<Out>& qd_out, bool may_follow) noexcept {
    DUET_EXPECTS(qd_command.size() == dofs(), "qd_command has one entry per joint");
    DUET_EXPECTS(qd_out.size() == dofs(), "qd_out has one entry per joint");
    RateLimitResult result;
    const bool command_ok = qd_command.allFinite();
    if (!command_ok) result.limited_by = RateLimit::invalid_command;
    for (int i = 0; i < dofs(); ++i) {
      const double wanted = command_ok ? qd_command[i] : 0.0;
      if (!may_follow && qd_[i] != wanted) following_[i] = false;
      const RateLimit joint = limit_joint(i, wanted);
      reasons_[i] = static_cast<std::uint8_t>(command_ok ? joint : joint | RateLimit::invalid_command);
      qd_out[i] = qd_[i];
      if (joint != RateLimit::none || !command_ok) {
        result.limited_by |= joint;
        if (result.first_limited_joint < 0) result.first_limited_joint = i;
      }
    }
    return result;
  }

  RateLimit limit_joint(int i, double wanted) noexcept {
    const double dt = dt_, v = qd_[i], a = qdd_[i];
    const double V = limits_.velocity_max[i], A = limits_.acceleration_max[i], J = limits_.jerk_max[i];
    const auto towards = [&](double room) { return detail::acceleration_towards(room, J, dt); };

    // The window [lo, hi] for this tick's acceleration, each end with the
    // constraint that set it. The jerk limit always holds; the acceleration
    // limit too, except that an acceleration left above a lowered limit
    // comes back at the full jerk.
    const double jerk_lo = a - J * dt, jerk_hi = a + J * dt;
    double lo = jerk_lo, hi = jerk_hi;
    RateLimit lo_by = RateLimit::jerk, hi_by = RateLimit::jerk;
    const bool over_acceleration = jerk_lo > A || jerk_hi < -A;
    if (jerk_lo > A) {
      hi = lo, hi_by = lo_by = RateLimit::over_acceleration;
    } else if (jerk_hi < -A) {
      lo = hi, hi_by = lo_by = RateLimit::over_acceleration;
    } else {
      if (-A > lo) lo = -A, lo_by = RateLimit::acceleration;
      if (A < hi) hi = A, hi_by = RateLimit::acceleration;
    }
    // The velocity limits, in the form that still lets the acceleration ramp
    // back to zero on them. Beyond them, or unable to avoid passing them, the
    // joint heads back as fast as the window allows: the bound gives way to
    // the hardest braking in the window, and the whole tick is over-speed.
    const double ceiling = towards(V - v), floor = towards(-V - v);
    const bool over_speed = std::abs(v) > V || ceiling < lo || floor > hi;
    const RateLimit velocity_by = over_speed ? RateLimit::over_speed : RateLimit::velocity;
    if (ceiling < hi) hi = std::max(ceiling, lo), hi_by = velocity_by;
    if (floor > lo) lo = std::min(floor, hi), lo_by = velocity_by;
    const auto clamp = [&](double x, RateLimit& why) {
      if (x < lo) return why = lo_by, lo;
      if (x > hi) return why = hi_by, hi;
      return x;
    };

    // Follow the command while it keeps the limits. Once off it, head for
    // the commanded velocity as fast as the jerk allows while still able to
    // arrive on it with zero acceleration (no overshoot, so never a reversal
    // against it), and follow again from the tick that lands on it.
    const double asked = (wanted - v) / dt;
    RateLimit why = RateLimit::none;
    double x = asked;
    if (!(following_[i] && asked >= lo && asked <= hi)) {
      why = RateLimit::jerk;  // on the approach, unless a bound is met
      x = clamp(towards(wanted - v), why);
      if (x == asked) why = RateLimit::none;  // landed on the command: passes bit for bit
    }
    if (over_speed) why = RateLimit::over_speed;  // what this tick is about, whatever bound met
    if (over_acceleration) why |= RateLimit::over_acceleration;

    // Position limits, through q̃ = q − v·dt/2: with each command held for a
    // period, q̃ moves by the trapezoid of consecutive velocities, which is
    // what a continuous motion with this acceleration would travel. While
    // the joint still moves on, the margin A·dt²/2 covers the half period
    // that q leads q̃ by in the tick where the velocity changes sign.
    const double q_mid = q_[i] - v * dt / 2.0;
    const double margin = A * dt * dt / 2.0;
    const double q_hi = limits_.position_max[i], q_lo = limits_.position_min[i];
    // Furthest point reached when stopping after accelerating by x this
    // tick (increasing in x, with a step where it starts to move on; an
    // acceleration the next tick can zero, |x| ≤ J·dt, moves nothing on).
    // v1 = v + acc·dt, with the rounding residue of landing on v = 0 (acc =
    // −v/dt) taken as 0: it must not switch the reach's margin on.
    const auto next_velocity = [&](double acc) {
      const double v1 = v + acc * dt;
      return std::abs(v1) <= 4.0 * std::numeric_limits<double>::epsilon() * std::abs(v) ? 0.0 : v1;
    };
    const auto reach_up = [&](double acc) {
      const double v1 = next_velocity(acc);
      const double travel = detail::brake_travel(v1, acc, A, J);
      return q_mid + (v + v1) * dt / 2.0 + travel + (v1 > 0.0 || (travel > 0.0 && acc > J * dt) ? margin : 0.0);
    };
    const auto reach_down = [&](double acc) {
      const double v1 = next_velocity(acc);
      const double travel = detail::brake_travel(-v1, -acc, A, J);
      return q_mid + (v + v1) * dt / 2.0 - travel - (v1 < 0.0 || (travel > 0.0 && -acc > J * dt) ? margin : 0.0);
    };
    // Each limit bounds x from one side. The search aims `slack` inside the
    // limit, so that braking along the boundary (where reach stays constant)
    // never turns infeasible by rounding. A joint that cannot stop before a
    // limit (past it after a reset, or a lowered acceleration limit) brakes
    // as hard as the window allows while it still moves out (but not past
    // v = 0 in one tick), which passes the limit by the least any profile
    // can, and then may only stop (landing at rest) or move back.
    constexpr double slack = 1e-10;
    RateLimit ignored;
    bool braking_for_max = false;
    if (std::isfinite(q_hi) && reach_up(x) > q_hi - slack) {
      if (reach_up(lo) > q_hi) {
        x = v > 0.0 ? std::min(hi, std::max(lo, -v / dt)) : std::min(x, clamp(towards(-v), ignored));
        why |= RateLimit::position_infeasible;
      } else {
        x = reach_up(lo) > q_hi - slack ? lo : largest_below(reach_up, lo, x, q_hi - slack);
        why |= RateLimit::position;
      }
      braking_for_max = true;
    }
    if (std::isfinite(q_lo) && reach_down(x) < q_lo + slack) {
      double bound;
      RateLimit bound_why;
      if (reach_down(hi) < q_lo) {
        bound = v < 0.0 ? std::max(lo, std::min(hi, -v / dt)) : clamp(towards(-v), ignored);
        bound_why = RateLimit::position_infeasible;
      } else {
        const auto mirrored = [&](double acc) { return -reach_down(-acc); };
        bound = reach_down(hi) < q_lo + slack ? hi : -largest_below(mirrored, -hi, -x, -(q_lo + slack));
        bound_why = RateLimit::position;
      }
      // Both limits bind only when the range is shorter than the stop: then
      // braking the motion under way wins, so a joint below q_min that moves
      // up still brakes for q_max.
      const bool moving_up = v + x * dt > 0.0 || (v + x * dt == 0.0 && v > 0.0);
      if (bound > x && !(braking_for_max && moving_up)) x = bound;
      why |= bound_why;
    }

    // Unchanged commands pass bit for bit.
    following_[i] = why == RateLimit::none;
    double v_next = following_[i] ? wanted : v + x * dt;
    // Landing on a speed limit may miss it by a rounding error: land on it
    // exactly where the jerk window allows.
    if (!following_[i] && std::abs(v_next) > V && std::abs(v_next) - V <= 1e-12 * V) {
      const double x_on_limit = (std::copysign(V, v_next) - v) / dt;
      if (x_on_limit >= jerk_lo && x_on_limit <= jerk_hi) v_next = std::copysign(V, v_next), x = x_on_limit;
    }
    qdd_[i] = following_[i] ? asked : x;
    qd_[i] = v_next;
    q_[i] += v_next * dt;
    return why;
  }

  /// The largest x in [lo, hi] with f(x) ≤ bound, for f non-decreasing with
  /// f(lo) ≤ bound < f(hi). Regula falsi with the Illinois weighting keeps
  /// the bracket and converges in a handful of steps where bisection needs
  /// forty; it always returns the feasible end.
  template <class F>
  static double largest_below(const F& f, double lo, double hi, double bound) noexcept {
    double f_lo = f(lo) - bound, f_hi = f(hi) - bound;  // ≤ 0 and > 0
    int last_side = 0;
    for (int it = 0; it < 60 && hi - lo > 1e-12 * (1.0 + std::abs(lo)); ++it) {
      double mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
      if (!(mid > lo && mid < hi)) mid = 0.5 * (lo + hi);  // a step of f: bisect
      const double f_mid = f(mid) - bound;
      if (f_mid <= 0.0) {
        lo = mid, f_lo = f_mid;
        if (last_side < 0) f_hi /= 2.0;
        last_side = -1;
      } else {
        hi = mid, f_hi = f_mid;
        if (last_side > 0) f_lo /= 2.0;
        last_side = 1;
      }
    }
    return lo;
  }

  RateLimits<N> limits_;
  double dt_;
  JointVector q_;    ///< where the commands so far lead (each held one period)
  JointVector qd_;   ///< the last output
  JointVector qdd_;  ///< its change per period, divided by the period
  /// Per joint: the last output was the command itself. Once off it, a
  /// joint only returns by landing on the command with an acceleration it
  /// can ramp to zero, so leaving a limit never overshoots.
  Eigen::Matrix<bool, N, 1> following_;
  Eigen::Matrix<std::uint8_t, N, 1> reasons_;  ///< per joint: the RateLimit flags of the last tick
};

}  // namespace duet
