#pragma once
/// @file
/// The three-position enabling device (dead-man): an analog grip mapped to
/// released / middle / panic with hysteresis, so a grip held near a
/// threshold does not chatter between positions; a non-finite grip is a
/// fault, never "released".
///
/// The device only says where the grip is. The panic latch (panic → middle
/// never enables; only a full release re-arms) lives in `DeadManFsm`, which
/// is the part that enables, so it holds however positions reach it.

#include <cmath>
#include <expected>
#include <string_view>

#include <duet/core/input_error.hpp>

namespace duet {

enum class EnablePosition {
  released,  ///< open hand: stop
  middle,    ///< the enabling position
  panic,     ///< squeezed hard: stop
  fault,     ///< the grip reading is not finite (NaN, ±inf): unknown, so stop
};

constexpr std::string_view to_string(EnablePosition p) noexcept {
  switch (p) {
    case EnablePosition::released: return "released";
    case EnablePosition::middle: return "middle";
    case EnablePosition::panic: return "panic";
    case EnablePosition::fault: return "fault";
  }
  return "?";
}

/// Grip value (0 open, 1 squeezed hard) to a position. Engaging a position
/// needs the value strictly past its engage threshold; leaving it needs the
/// value strictly back past its release threshold. A grip may jump across
/// several thresholds between samples: the position follows the value
/// (0.99 → 0.3 in one sample is panic → released).
///
/// NaN and ±inf give `fault` (+inf is a saturated squeeze, not an open
/// hand). The first sample after construction and the first finite sample
/// after a fault are judged without hysteresis memory, conservatively:
/// `released` only below middle_release, `panic` above panic_engage, else
/// `middle` (a grip that was never seen below middle_release was never
/// released). Before the first sample, `position()` is `fault` (unknown).
class EnablingDevice {
 public:
  struct Config {
    double middle_engage = 0.6;   ///< released → middle above this
    double middle_release = 0.4;  ///< middle → released below this
    double panic_engage = 0.95;   ///< → panic above this
    double panic_release = 0.85;  ///< panic → middle below this (and → released below middle_release)
  };

  /// Checks the thresholds: all finite, 0 < middle_release < middle_engage <
  /// panic_release < panic_engage < 1. `argument` names the first field out
  /// of place.
  [[nodiscard]] static std::expected<EnablingDevice, InputError> create(const Config& config) noexcept {
    const auto bad = [](InputErrorCode code, const char* field) { return std::unexpected(InputError{code, field}); };
    const double values[] = {config.middle_release, config.middle_engage, config.panic_release, config.panic_engage};
    const char* names[] = {"middle_release", "middle_engage", "panic_release", "panic_engage"};
    for (int i = 0; i < 4; ++i)
      if (!std::isfinite(values[i])) return bad(InputErrorCode::not_finite, names[i]);
    double below = 0.0;  // each threshold above the one before, the first above 0
    for (int i = 0; i < 4; ++i) {
      if (!(values[i] > below)) return bad(InputErrorCode::out_of_range, names[i]);
      below = values[i];
    }
    if (!(config.panic_engage < 1.0)) return bad(InputErrorCode::out_of_range, "panic_engage");
    return EnablingDevice(config);
  }

  /// The default thresholds (valid by construction).
  EnablingDevice() noexcept = default;

  /// Per sample: noexcept, allocation-free.
  EnablePosition update(double grip) noexcept {
    if (!std::isfinite(grip)) return position_ = EnablePosition::fault;
    switch (position_) {
      case EnablePosition::released:
        if (grip > config_.panic_engage) position_ = EnablePosition::panic;
        else if (grip > config_.middle_engage) position_ = EnablePosition::middle;
        break;
      case EnablePosition::middle:
        if (grip > config_.panic_engage) position_ = EnablePosition::panic;
        else if (grip < config_.middle_release) position_ = EnablePosition::released;
        break;
      case EnablePosition::panic:
        if (grip < config_.middle_release) position_ = EnablePosition::released;
        else if (grip < config_.panic_release) position_ = EnablePosition::middle;
        break;
      case EnablePosition::fault:
        if (grip < config_.middle_release) position_ = EnablePosition::released;
        else if (grip > config_.panic_engage) position_ = EnablePosition::panic;
        else position_ = EnablePosition::middle;
        break;
    }
    return position_;
  }

  [[nodiscard]] EnablePosition position() const noexcept { return position_; }
  [[nodiscard]] const Config& config() const noexcept { return config_; }

 private:
  explicit EnablingDevice(const Config& config) noexcept : config_(config) {}

  Config config_{};
  EnablePosition position_ = EnablePosition::fault;  // unknown until the first reading
};

}  // namespace duet
