#pragma once
/// @file
/// The three-position enabling device (dead-man): an analog grip mapped to
/// released / middle / panic with hysteresis, so a grip held near a
/// threshold does not chatter between positions.

#include <cmath>

namespace duet {

enum class EnablePosition { released, middle, panic };

/// Grip value in [0, 1] (0 open, 1 squeezed hard) to a position. Engaging a
/// position needs the value past its engage threshold; leaving it needs the
/// value back past its release threshold. NaN counts as released.
class EnablingDevice {
 public:
  struct Config {
    double middle_engage = 0.6;   ///< released → middle above this
    double middle_release = 0.4;  ///< middle → released below this
    double panic_engage = 0.95;   ///< → panic above this
    double panic_release = 0.85;  ///< panic → middle below this (and → released below middle_release)
  };

  EnablingDevice() noexcept = default;
  explicit EnablingDevice(Config config) noexcept : config_(config) {}

  EnablePosition update(double grip) noexcept {
    if (!std::isfinite(grip)) return position_ = EnablePosition::released;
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
    }
    return position_;
  }

  [[nodiscard]] EnablePosition position() const noexcept { return position_; }

 private:
  Config config_{};
  EnablePosition position_ = EnablePosition::released;
};

}  // namespace duet
