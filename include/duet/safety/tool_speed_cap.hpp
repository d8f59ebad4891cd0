#pragma once
/// @file
/// An optional cap on the tool's Cartesian speed, for reduced-speed modes
/// (for example 250 mm/s while a person is near, as ISO 10218 asks of
/// collaborative operation). It scales all joint velocities by one factor,
/// so the tool keeps its direction of motion and only slows down.
///
/// Apply it to the joint command before the `RateLimiter`: the limiter then
/// reaches the capped speed as fast as the joint limits allow.

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Core>

namespace duet {

struct ToolSpeedCap {
  /// Speed of the tool frame's origin [m/s]; infinity for no cap.
  double max_linear_speed = std::numeric_limits<double>::infinity();
  /// Angular speed of the tool [rad/s]; infinity for no cap.
  double max_angular_speed = std::numeric_limits<double>::infinity();

  /// Scales qd (dim N) in place so that the twist base_J_tool · qd ([v; ω],
  /// base frame, 6×N) keeps both caps, and returns the factor in [0, 1]. A
  /// command within the caps is left as it is (factor 1). A Jacobian or
  /// command that is not finite gives factor 0: the joints are told to stop.
  template <class Jacobian, class Velocity>
  double apply(const Eigen::MatrixBase<Jacobian>& base_J_tool, Eigen::MatrixBase<Velocity>& qd) const noexcept {
    const Eigen::Matrix<double, 6, 1> twist = base_J_tool * qd;
    if (!twist.allFinite()) {
      qd.setZero();
      return 0.0;
    }
    const double linear = twist.template head<3>().norm(), angular = twist.template tail<3>().norm();
    double factor = 1.0;
    if (linear > max_linear_speed) factor = std::min(factor, max_linear_speed / linear);
    if (angular > max_angular_speed) factor = std::min(factor, max_angular_speed / angular);
    factor = std::max(factor, 0.0);  // a negative cap means stop, never reverse
    if (factor < 1.0) qd *= factor;
    return factor;
  }
};

}  // namespace duet
