#pragma once
/// @file
/// A cloud and the arms at its capture time: each arm's joint state looked
/// up in its own timestamp buffer at the instant the cloud was captured (on
/// one clock: PTP-synchronised sensors and arms), so the digital twin's arms
/// stand where the cloud saw them. The buffers' own typed results say when
/// they cannot (too old, too new, a gap): never an extrapolation.

#include <chrono>
#include <cstddef>

#include <duet/perception/point_cloud.hpp>
#include <duet/time/clock.hpp>
#include <duet/time/timestamp_buffer.hpp>

namespace duet::perception {

/// A cloud in the base frame and the instant it was captured.
template <Clock C = std::chrono::steady_clock>
struct StampedCloud {
  typename C::time_point capture_time{};
  PointCloud base_cloud;
};

template <class T, class Duration>
struct ArmsAtCapture {
  Lookup<T, Duration> left, right;  ///< each buffer's own result (status, value, age)
  /// Both arms known at the capture time (exactly or interpolated).
  [[nodiscard]] bool found() const noexcept { return left.found() && right.found(); }
};

/// Both arms' states at `capture_time`.
template <class T, std::size_t Capacity, Clock C>
[[nodiscard]] ArmsAtCapture<T, typename C::duration> arms_at(const TimestampBuffer<T, Capacity, C>& left,
                                                             const TimestampBuffer<T, Capacity, C>& right,
                                                             typename C::time_point capture_time) noexcept {
  return {left.lookup(capture_time), right.lookup(capture_time)};
}

}  // namespace duet::perception
