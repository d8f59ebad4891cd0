#pragma once
/// @file
/// Validation of the operator's pose stream before anything moves: a
/// command that is not finite, not a rotation, not newer than the last one,
/// or that jumps further than a hand can in one sample is rejected with its
/// reason, and the validator's state stays as it was.

#include <chrono>
#include <expected>
#include <optional>
#include <string_view>

#include <Eigen/Geometry>

#include <duet/core/input_error.hpp>
#include <duet/spatial/pose_error.hpp>
#include <duet/spatial/validation.hpp>
#include <duet/time/clock.hpp>

namespace duet {

enum class CommandFault {
  not_finite,          ///< NaN or infinite entries
  not_a_rotation,      ///< rotation not orthonormal, not unit, or a reflection
  stamp_not_newer,     ///< dt ≤ 0: the stamp repeats or goes backwards
  position_jump,       ///< further from the last accepted command than the bound
  rotation_jump,       ///< turned further from the last accepted command than the bound
};

constexpr std::string_view to_string(CommandFault fault) noexcept {
  switch (fault) {
    case CommandFault::not_finite: return "not finite";
    case CommandFault::not_a_rotation: return "not a rotation";
    case CommandFault::stamp_not_newer: return "stamp not newer than the last command";
    case CommandFault::position_jump: return "position jump beyond the bound";
    case CommandFault::rotation_jump: return "rotation jump beyond the bound";
  }
  return "unknown";
}

/// Checks one pose stream (one VR controller → one arm). Not thread-safe:
/// one validator per stream, called from the thread that consumes it.
template <Clock C = std::chrono::steady_clock>
class PoseCommandValidator {
 public:
  using time_point = typename C::time_point;

  struct Config {
    /// Largest step between consecutive accepted samples [m], [rad]. At
    /// 90 Hz, 0.05 m is 4.5 m/s: faster than a hand moves on purpose.
    double max_position_jump = 0.05;
    double max_rotation_jump = 0.5;
  };

  PoseCommandValidator() noexcept = default;
  explicit PoseCommandValidator(Config config) noexcept : config_(config) {}

  /// Accepts (and remembers) the sample, or rejects it and changes nothing.
  std::expected<void, CommandFault> check(time_point stamp, const Eigen::Isometry3d& base_T_target) noexcept {
    if (auto ok = validate_pose(base_T_target, "base_T_target"); !ok)
      return std::unexpected(ok.error().code == InputErrorCode::not_finite ? CommandFault::not_finite
                                                                            : CommandFault::not_a_rotation);
    if (last_) {
      if (!(stamp > last_->stamp)) return std::unexpected(CommandFault::stamp_not_newer);
      const Vector6d step = pose_error(last_->pose, base_T_target);
      if (step.head<3>().norm() > config_.max_position_jump) return std::unexpected(CommandFault::position_jump);
      if (step.tail<3>().norm() > config_.max_rotation_jump) return std::unexpected(CommandFault::rotation_jump);
    }
    last_ = Accepted{stamp, base_T_target};
    return {};
  }

  /// Forget the last accepted sample: the next one is judged on its own.
  /// Call when the stream (re)starts, e.g. on every entry to ACTIVE.
  void reset() noexcept { last_.reset(); }

  [[nodiscard]] bool has_reference() const noexcept { return last_.has_value(); }
  [[nodiscard]] const Config& config() const noexcept { return config_; }

 private:
  struct Accepted {
    time_point stamp;
    Eigen::Isometry3d pose;
  };
  Config config_{};
  std::optional<Accepted> last_;
};

}  // namespace duet
