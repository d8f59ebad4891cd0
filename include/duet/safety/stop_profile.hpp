#pragma once
/// @file
/// The controlled stop: every joint decelerates from its current velocity to
/// zero within its acceleration and jerk limits, all joints along one common
/// time profile, so they stop together and the arm keeps its direction of
/// motion in joint space (a straight line) while it stops.

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

namespace duet {

/// Velocity of joint i during the stop: v_i(t) = v_i(0) · s(t), where s falls
/// from 1 to 0 over T with a trapezoidal deceleration: ramps of r·T at the
/// jerk limit at both ends, a plateau between. T and r are the smallest the
/// slowest-to-stop joint allows, so the stop is as short as the limits allow
/// for a synchronised stop of this shape.
template <int N>
class StopProfile {
 public:
  using JointVector = Eigen::Matrix<double, N, 1>;

  StopProfile() = default;
  explicit StopProfile(int dofs) : v0_(JointVector::Zero(dofs)) {}

  /// Plans the stop from velocities qd0 [rad/s] with limits qdd_max
  /// [rad/s²] and jerk_max [rad/s³] (all dim N, limits positive).
  template <class V, class A, class J>
  void start(const Eigen::MatrixBase<V>& qd0, const Eigen::MatrixBase<A>& qdd_max,
             const Eigen::MatrixBase<J>& jerk_max) noexcept {
    v0_ = qd0;
    // T(r) = max_i max(|v_i| / (A_i (1 − r)), sqrt(|v_i| / (J_i r (1 − r)))):
    // convex enough in r on (0, ½] for a golden-section search.
    auto duration = [&](double r) {
      double T = 0.0;
      for (int i = 0; i < v0_.size(); ++i) {
        const double v = std::abs(v0_[i]);
        T = std::max({T, v / (qdd_max[i] * (1.0 - r)), std::sqrt(v / (jerk_max[i] * r * (1.0 - r)))});
      }
      return T;
    };
    double lo = 1e-3, hi = 0.5;
    constexpr double golden = 0.6180339887498949;
    double a = hi - golden * (hi - lo), b = lo + golden * (hi - lo);
    double Ta = duration(a), Tb = duration(b);
    for (int it = 0; it < 40; ++it) {
      if (Ta < Tb) {
        hi = b;
        b = a;
        Tb = Ta;
        a = hi - golden * (hi - lo);
        Ta = duration(a);
      } else {
        lo = a;
        a = b;
        Ta = Tb;
        b = lo + golden * (hi - lo);
        Tb = duration(b);
      }
    }
    ramp_fraction_ = 0.5 * (lo + hi);
    duration_ = duration(ramp_fraction_);
  }

  /// Total stop time [s]; 0 when already at rest.
  [[nodiscard]] double duration() const noexcept { return duration_; }
  [[nodiscard]] bool finished(double t) const noexcept { return t >= duration_; }

  /// The velocity scale s(t) ∈ [0, 1], t in seconds since start.
  [[nodiscard]] double scale(double t) const noexcept {
    if (duration_ <= 0.0 || t >= duration_) return 0.0;
    if (t <= 0.0) return 1.0;
    const double T = duration_, r = ramp_fraction_ * T;
    const double peak = 1.0 / (T - r);  // plateau deceleration of s [1/s]
    const double jerk = peak / r;
    // ∫ of the deceleration up to t.
    double used;
    if (t < r) used = 0.5 * jerk * t * t;
    else if (t < T - r) used = 0.5 * peak * r + peak * (t - r);
    else {
      const double left = T - t;
      used = 1.0 - 0.5 * jerk * left * left;
    }
    return std::clamp(1.0 - used, 0.0, 1.0);
  }

  /// Joint velocities at time t since start (dim N).
  template <class Out>
  void velocity(double t, Eigen::MatrixBase<Out>& qd) const noexcept {
    qd = scale(t) * v0_;
  }

  [[nodiscard]] const JointVector& initial_velocity() const noexcept { return v0_; }

 private:
  JointVector v0_;
  double duration_ = 0.0;
  double ramp_fraction_ = 0.25;
};

}  // namespace duet
