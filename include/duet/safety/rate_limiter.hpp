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
enum class RateLimit : std::uint8_t {
  none = 0,
  velocity = 1 << 0,        ///< the speed limit, or braking in time to keep it
  acceleration = 1 << 1,
  jerk = 1 << 2,
  position = 1 << 3,        ///< braking in time before a position limit
  /// The joint was already past a limit or unable to stop before it (only
  /// after a reset outside the limits): it may only stop or move back.
  position_infeasible = 1 << 4,
  invalid_command = 1 << 5, ///< NaN/inf in the command: the joints brake to rest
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
/// most), hold, ramp it back to 0 as the velocity reaches 0. Never negative;
/// grows with v and with a, which the limiter's bisection relies on.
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
  double a_peak = -std::sqrt(J * v + a * a / 2.0);
  double hold = 0.0;
  if (a_peak < -A) {
    hold = (v + (a * a - 2.0 * A * A) / (2.0 * J)) / A;
    a_peak = -A;
  }
  advance(-J, (a - a_peak) / J);
  advance(0.0, std::max(hold, 0.0));
  advance(J, -a_peak / J);
  return std::max(x, 0.0);
}

/// Largest acceleration x this tick after which ramping the acceleration
/// back to zero, J·dt per tick, keeps the velocity gain within `room` [/s]:
/// dt·(x + (x − J·dt) + (x − 2·J·dt) + …) ≤ room, summed while positive.
/// Exact for the ticked ramp, so a command stream that keeps its limits is
/// never held back by it, and following it lands on the velocity exactly.
inline double acceleration_towards_ceiling(double room, double J, double dt) noexcept {
  if (room <= 0.0) return room / dt;  // at or over the ceiling: back down
  // With m full jerk steps after this tick, the gain is dt·((m+1)·x − J·dt·m(m+1)/2),
  // and m is the largest with m(m+1)/2 ≤ room / (J·dt²).
  const double steps = room / (J * dt * dt);
  double m = std::floor((std::sqrt(1.0 + 8.0 * steps) - 1.0) / 2.0);
  if ((m + 1.0) * (m + 2.0) / 2.0 <= steps) m += 1.0;  // rounding of the sqrt
  if (m > 0.0 && m * (m + 1.0) / 2.0 > steps) m -= 1.0;
  return room / (dt * (m + 1.0)) + J * dt * m / 2.0;
}

}  // namespace detail

/// Velocity, acceleration and jerk limiter for one arm's joint commands, at
/// a fixed control period. Holds the limits (model) and the last output with
/// the position it leads to (state). Not thread-safe: one per arm, called
/// from the control thread. `limit` allocates nothing and never throws.
///
/// The position is integrated from the commands (each held for one period),
/// so the limiter must be `reset` to the measured state whenever control
/// (re)starts: on every entry to ACTIVE, so no stale command survives a pause.
template <int N>
class RateLimiter {
 public:
  using JointVector = Eigen::Matrix<double, N, 1>;

  /// Checks the limits (positive and finite; position_min < position_max)
  /// and the period [s]. The state starts at rest at the range's centre and
  /// must be `reset` to the measured state before use.
  static std::expected<RateLimiter, InputError> create(const RateLimits<N>& limits, double period_s) {
    const auto bad = [](const char* what, int i) {
      return std::unexpected(InputError{InputErrorCode::out_of_range, what, i});
    };
    if (!(std::isfinite(period_s) && period_s > 0.0)) return bad("period_s", -1);
    const auto n = limits.velocity_max.size();
    if (limits.position_min.size() != n || limits.position_max.size() != n ||
        limits.acceleration_max.size() != n || limits.jerk_max.size() != n)
      return std::unexpected(InputError{InputErrorCode::wrong_size, "limits"});
    const auto positive = [](double x) { return std::isfinite(x) && x > 0.0; };
    for (int i = 0; i < n; ++i) {
      if (!positive(limits.velocity_max[i])) return bad("velocity_max", i);
      if (!positive(limits.acceleration_max[i])) return bad("acceleration_max", i);
      if (!positive(limits.jerk_max[i])) return bad("jerk_max", i);
      if (!(limits.position_min[i] < limits.position_max[i]) || std::isnan(limits.position_min[i]) ||
          std::isnan(limits.position_max[i]))
        return bad("position_min/position_max", i);
    }
    return RateLimiter(limits, period_s);
  }

  /// Starts from the measured positions and velocities (dim N) with zero
  /// acceleration, forgetting every earlier command. Nothing changes on error.
  template <class Q, class V>
  std::expected<void, InputError> reset(const Eigen::MatrixBase<Q>& q_measured,
                                        const Eigen::MatrixBase<V>& qd_measured) noexcept {
    if (q_measured.size() != dofs()) return std::unexpected(InputError{InputErrorCode::wrong_size, "q_measured"});
    if (qd_measured.size() != dofs()) return std::unexpected(InputError{InputErrorCode::wrong_size, "qd_measured"});
    for (int i = 0; i < dofs(); ++i) {
      if (!std::isfinite(q_measured[i])) return std::unexpected(InputError{InputErrorCode::not_finite, "q_measured", i});
      if (!std::isfinite(qd_measured[i])) return std::unexpected(InputError{InputErrorCode::not_finite, "qd_measured", i});
    }
    q_ = q_measured;
    qd_ = qd_measured;
    qdd_.setZero();
    following_.setConstant(true);
    return {};
  }
  /// At rest at the measured positions.
  template <class Q>
  std::expected<void, InputError> reset(const Eigen::MatrixBase<Q>& q_measured) noexcept {
    return reset(q_measured, JointVector::Zero(dofs()));
  }

  /// Limits one command qd_command (dim N) into qd_out (dim N). A command
  /// with a NaN or infinite entry is not followed: all joints brake to rest,
  /// and the result says so. qd_out may not alias qd_command.
  template <class In, class Out>
  RateLimitResult limit(const Eigen::MatrixBase<In>& qd_command, Eigen::MatrixBase<Out>& qd_out) noexcept {
    RateLimitResult result;
    const bool command_ok = qd_command.allFinite();
    if (!command_ok) result.limited_by = RateLimit::invalid_command;
    for (int i = 0; i < dofs(); ++i) {
      const double wanted = command_ok ? qd_command[i] : 0.0;
      const RateLimit joint = limit_joint(i, wanted);
      qd_out[i] = qd_[i];
      if (joint != RateLimit::none || !command_ok) {
        result.limited_by |= joint;
        if (result.first_limited_joint < 0) result.first_limited_joint = i;
      }
    }
    return result;
  }

  [[nodiscard]] int dofs() const noexcept { return static_cast<int>(limits_.velocity_max.size()); }
  [[nodiscard]] double period() const noexcept { return dt_; }
  [[nodiscard]] const RateLimits<N>& limits() const noexcept { return limits_; }
  /// The state after the last tick: where the commands lead [rad or m], the
  /// last output [/s], and its change per period [/s²].
  [[nodiscard]] const JointVector& position() const noexcept { return q_; }
  [[nodiscard]] const JointVector& velocity() const noexcept { return qd_; }
  [[nodiscard]] const JointVector& acceleration() const noexcept { return qdd_; }

 private:
  RateLimiter(const RateLimits<N>& limits, double period_s)
      : limits_(limits),
        dt_(period_s),
        q_((limits.position_min + limits.position_max) / 2.0),
        qd_(JointVector::Zero(limits.velocity_max.size())),
        qdd_(JointVector::Zero(limits.velocity_max.size())),
        following_(Eigen::Matrix<bool, N, 1>::Constant(limits.velocity_max.size(), true)) {
    for (int i = 0; i < dofs(); ++i)
      if (!std::isfinite(q_[i])) q_[i] = 0.0;  // continuous joints
  }

  RateLimit limit_joint(int i, double wanted) noexcept {
    const double dt = dt_, v = qd_[i], a = qdd_[i];
    const double V = limits_.velocity_max[i], A = limits_.acceleration_max[i], J = limits_.jerk_max[i];

    // The window this tick: the jerk and acceleration limits, then the
    // velocity limits in the form that still allows ramping a back to 0.
    const double jerk_lo = a - J * dt, jerk_hi = a + J * dt;
    const double vel_lo = -detail::acceleration_towards_ceiling(V + v, J, dt);
    const double vel_hi = detail::acceleration_towards_ceiling(V - v, J, dt);
    double lo = std::max({jerk_lo, -A, vel_lo});
    double hi = std::min({jerk_hi, A, vel_hi});
    if (lo > hi) lo = hi = std::max(jerk_lo, std::min(jerk_hi, 0.5 * (lo + hi)));  // rounding only
    const auto clamp = [&](double x) { return std::min(std::max(x, lo), hi); };

    // Follow the command while it keeps the limits. Once off it, head for
    // the commanded velocity as fast as the jerk allows while still able to
    // arrive on it with zero acceleration (no overshoot), and follow again
    // from the tick that lands on it.
    const auto acceleration_for = [&](double target, bool may_follow) {
      const double asked = (target - v) / dt;
      if (may_follow && asked >= lo && asked <= hi) return asked;
      return clamp(target >= v ? detail::acceleration_towards_ceiling(target - v, J, dt)
                               : -detail::acceleration_towards_ceiling(v - target, J, dt));
    };
    const double asked = (wanted - v) / dt;
    double x = acceleration_for(wanted, following_[i]);
    RateLimit why = RateLimit::none;
    if (x != asked) {
      why = x == jerk_lo || x == jerk_hi ? RateLimit::jerk
          : x == -A || x == A             ? RateLimit::acceleration
          : x == vel_lo || x == vel_hi    ? RateLimit::velocity
                                          : RateLimit::jerk;  // on the approach to the command
    }

    // Position limits, through q̃ = q − v·dt/2: with each command held for a
    // period, q̃ moves by the trapezoid of consecutive velocities, which is
    // what a continuous motion with this acceleration would travel. While
    // the joint still moves on, the margin A·dt²/2 covers the half period
    // that q leads q̃ by in the tick where the velocity changes sign.
    const double q_mid = q_[i] - v * dt / 2.0;
    const double margin = A * dt * dt / 2.0;
    const double q_hi = limits_.position_max[i], q_lo = limits_.position_min[i];
    // Furthest point reached when stopping after accelerating by x this
    // tick (increasing in x, with a step where it starts to move on).
    const auto reach_up = [&](double acc) {
      const double v1 = v + acc * dt;
      const double travel = detail::brake_travel(v1, acc, A, J);
      return q_mid + (v + v1) * dt / 2.0 + travel + (v1 > 0.0 || travel > 0.0 ? margin : 0.0);
    };
    const auto reach_down = [&](double acc) {
      const double v1 = v + acc * dt;
      const double travel = detail::brake_travel(-v1, -acc, A, J);
      return q_mid + (v + v1) * dt / 2.0 - travel - (v1 < 0.0 || travel > 0.0 ? margin : 0.0);
    };
    // The search aims `slack` inside the limit, so that braking along the
    // boundary (where reach stays constant) never turns infeasible by rounding.
    constexpr double slack = 1e-10;
    if (std::isfinite(q_hi) && reach_up(x) > q_hi - slack) {
      if (reach_up(lo) > q_hi) {
        why |= RateLimit::position_infeasible;
        x = acceleration_for(std::min(wanted, 0.0), false);  // stop or move back only
      } else {
        x = reach_up(lo) > q_hi - slack ? lo : largest_below(reach_up, lo, x, q_hi - slack);
        why |= RateLimit::position;
      }
    }
    if (std::isfinite(q_lo) && reach_down(x) < q_lo + slack) {
      if (reach_down(hi) < q_lo) {
        why |= RateLimit::position_infeasible;
        x = acceleration_for(std::max(wanted, 0.0), false);
      } else {
        const auto mirrored = [&](double acc) { return -reach_down(-acc); };
        x = reach_down(hi) < q_lo + slack ? hi : -largest_below(mirrored, -hi, -x, -(q_lo + slack));
        why |= RateLimit::position;
      }
    }

    // Unchanged commands pass bit for bit.
    following_[i] = why == RateLimit::none;
    const double v_next = following_[i] ? wanted : v + x * dt;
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
};

}  // namespace duet
