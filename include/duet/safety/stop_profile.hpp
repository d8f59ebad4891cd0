#pragma once
/// @file
/// The controlled stop of SAFE-STOP (stop category 1): every joint brakes
/// from its current velocity and acceleration to rest within its velocity,
/// acceleration and jerk limits and before its position limits.
///
/// One braking rule for the limiter and the stop: the stop *is* the
/// `RateLimiter` driven to a zero command (`RateLimiter::brake`: its
/// jerk-limited approach, without following a step to zero it could not hold). The limiter only ever picks an
/// acceleration from which the fastest jerk-limited stop still keeps every
/// limit (its "can still stop" test, with the braking reserve before each
/// position limit), so a stop by the same rule from the limiter's state is
/// feasible by construction, starts from the current acceleration (no jerk
/// step on the first tick) and spends exactly the reserve the limiter kept.
/// A synchronised stop (all joints along one time profile, a straight line
/// in joint space) was dropped: it slows the quick-to-stop joints down, so
/// they travel further than the reserve the limiter kept for them (with the
/// Gen3's limits 0.46 mrad against 0.015 mrad), and it could not start from a
/// non-zero acceleration. Each joint now stops as soon as its own limits
/// allow; the joints do not keep a common direction while they stop.

#include <expected>
#include <optional>
#include <utility>

#include <Eigen/Core>

#include <duet/core/input_error.hpp>
#include <duet/safety/rate_limiter.hpp>

namespace duet {

/// A stop in progress, one tick per control period. Default-constructed it
/// has no limits and nothing to stop: `finished()` and `tick` commands rest.
/// `tick` allocates nothing and never throws; so do both `start`s once the
/// stop holds a limiter of the same size (always, for a fixed N).
template <int N>
class StopProfile {
 public:
  using JointVector = Eigen::Matrix<double, N, 1>;

  StopProfile() = default;

  /// A stop with its own limits and period [s], checked as
  /// `RateLimiter::create` checks them (positive, finite; typed error naming
  /// the field and joint). At rest until started.
  static std::expected<StopProfile, InputError> create(const RateLimits<N>& limits, double period_s) {
    auto limiter = RateLimiter<N>::create(limits, period_s);
    if (!limiter) return std::unexpected(limiter.error());
    StopProfile stop;
    stop.limiter_ = std::move(*limiter);
    return stop;
  }

  /// Stops from the limiter's state (positions, last output, its
  /// acceleration) under its limits and period: the usual start on entering
  /// SAFE-STOP. Never fails: the limiter's state is always finite.
  void start(const RateLimiter<N>& limiter) noexcept {
    limiter_ = limiter;  // same size: copies into the kept storage
    ticks_ = 0;
  }

  /// Stops from a measured state (dim N): positions, velocities,
  /// accelerations, under the limits of `create`. A NaN or infinite entry is
  /// a typed error naming it, and nothing changes: start from the limiter's
  /// own state instead. A stop without limits (default-constructed) refuses.
  template <class Q, class V, class A>
  std::expected<void, InputError> start(const Eigen::MatrixBase<Q>& q, const Eigen::MatrixBase<V>& qd,
                                        const Eigen::MatrixBase<A>& qdd) noexcept {
    if (!limiter_) return std::unexpected(InputError{InputErrorCode::out_of_range, "limits"});
    auto r = limiter_->reset(q, qd, qdd);
    if (r) ticks_ = 0;
    return r;
  }

  /// One period of the stop: the joint velocities to send now (dim N). The
  /// result is the limiter's `brake` (`velocity`, `acceleration`,
  /// `jerk`, `position` name the limit that shapes the braking).
  template <class Out>
  RateLimitResult tick(Eigen::MatrixBase<Out>& qd_out) noexcept {
    if (!limiter_) {
      qd_out.setZero();
      return {};
    }
    ++ticks_;
    return limiter_->brake(qd_out);
  }

  /// At rest: zero velocity and zero acceleration on every joint, so every
  /// later tick commands rest as well.
  [[nodiscard]] bool finished() const noexcept {
    return !limiter_ || (limiter_->velocity().isZero(0.0) && limiter_->acceleration().isZero(0.0));
  }
  /// Ticks since the last start.
  [[nodiscard]] int ticks() const noexcept { return ticks_; }
  [[nodiscard]] int dofs() const noexcept { return limiter_ ? limiter_->dofs() : (N > 0 ? N : 0); }
  /// The limiter that runs the stop (state and limits), if any.
  [[nodiscard]] const std::optional<RateLimiter<N>>& limiter() const noexcept { return limiter_; }

 private:
  std::optional<RateLimiter<N>> limiter_;
  int ticks_ = 0;
};

}  // namespace duet
