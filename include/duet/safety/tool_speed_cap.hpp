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
#include <expected>
#include <limits>

#include <Eigen/Core>

#include <duet/core/contract.hpp>
#include <duet/core/input_error.hpp>

namespace duet {

class ToolSpeedCap {
 public:
  /// No cap (both speeds infinite): every command passes.
  ToolSpeedCap() = default;

  /// A cap of max_linear_speed [m/s] on the tool frame's origin and
  /// max_angular_speed [rad/s] on its rotation; infinity for no cap, zero to
  /// allow no tool motion. NaN or a negative speed is a typed error naming
  /// the field.
  static std::expected<ToolSpeedCap, InputError> create(double max_linear_speed, double max_angular_speed) noexcept {
    if (std::isnan(max_linear_speed) || max_linear_speed < 0.0)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "max_linear_speed"});
    if (std::isnan(max_angular_speed) || max_angular_speed < 0.0)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "max_angular_speed"});
    ToolSpeedCap cap;
    cap.max_linear_speed_ = max_linear_speed;
    cap.max_angular_speed_ = max_angular_speed;
    return cap;
  }

  /// Speed of the tool frame's origin [m/s]; infinity for no cap.
  [[nodiscard]] double max_linear_speed() const noexcept { return max_linear_speed_; }
  /// Angular speed of the tool [rad/s]; infinity for no cap.
  [[nodiscard]] double max_angular_speed() const noexcept { return max_angular_speed_; }

  /// Scales qd (dim N) in place so that the twist base_J_tool · qd ([v; ω],
  /// base frame, 6×N) keeps both caps, and returns the factor in [0, 1]. A
  /// command within the caps is left as it is (factor 1). A Jacobian or
  /// command that is not finite gives factor 0: the joints are told to stop.
  template <class Jacobian, class Velocity>
  double apply(const Eigen::MatrixBase<Jacobian>& base_J_tool, Eigen::MatrixBase<Velocity>& qd) const noexcept {
    DUET_EXPECTS(base_J_tool.rows() == 6, "base_J_tool is 6×N");
    DUET_EXPECTS(base_J_tool.cols() == qd.size(), "qd has one entry per Jacobian column");
    const Eigen::Matrix<double, 6, 1> twist = base_J_tool * qd;
    if (!twist.allFinite()) {
      qd.setZero();
      return 0.0;
    }
    const double linear = twist.template head<3>().norm(), angular = twist.template tail<3>().norm();
    double factor = 1.0;
    if (linear > max_linear_speed_) factor = std::min(factor, max_linear_speed_ / linear);
    if (angular > max_angular_speed_) factor = std::min(factor, max_angular_speed_ / angular);
    // A hair below the exact ratio: J·(f·q̇) rounds differently from f·(J·q̇),
    // by a few ulps, and the cap must hold for the twist actually commanded.
    if (factor < 1.0) {
      factor *= 1.0 - 1e-12;
      qd *= factor;
    }
    return factor;
  }

 private:
  double max_linear_speed_ = std::numeric_limits<double>::infinity();
  double max_angular_speed_ = std::numeric_limits<double>::infinity();
};

}  // namespace duet
