// The perception pipeline of the example rig: a rotating LiDAR's scans
// coloured from a 360° camera, a stereo camera's cloud merged in, a voxel
// grid over the result, and the arms' joint states at the scan's capture
// time (all on one clock, as on the reference rig's PTP-synchronised PCs).
//
// Sensors deliver captures after their own latency and at their own rates;
// a scan is fused once every capture that could belong to it has had time to
// arrive (`fuse_after`), with the image and the stereo frame captured
// nearest to it, if within `max_skew`. The cloud's parts then describe the
// world within that skew of one instant; a scan with no image in time stays
// uncoloured (marked, not painted from another instant).
#pragma once

#include <chrono>
#include <cmath>
#include <cstddef>
#include <deque>
#include <expected>
#include <iterator>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/perception/cloud_merge.hpp>
#include <duet/perception/cloud_sync.hpp>
#include <duet/perception/colourise.hpp>
#include <duet/perception/pinhole.hpp>
#include <duet/perception/voxel_grid.hpp>
#include <duet/spatial/validation.hpp>
#include <duet/time/timestamp_buffer.hpp>

namespace duet::perception {

using Vec7 = Eigen::Matrix<double, 7, 1>;
using SensorClock = std::chrono::steady_clock;

struct LidarCapture {
  SensorClock::time_point capture_time{};
  PointCloud lidar_cloud;  ///< in the LiDAR's frame
};
struct PanoramaCapture {
  SensorClock::time_point capture_time{};
  ImageRgb8 image;  ///< equirectangular, camera frame x forward, y left, z up
};
struct StereoCapture {
  SensorClock::time_point capture_time{};
  DepthImage depth;     ///< along the optical axis [m]
  ImageRgb8 colour;     ///< registered with `depth`
};

struct CloudPipelineConfig {
  Eigen::Isometry3d base_T_lidar = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d base_T_camera = Eigen::Isometry3d::Identity();   ///< the 360° camera
  Eigen::Isometry3d base_T_stereo = Eigen::Isometry3d::Identity();   ///< the stereo camera's optical frame
  PinholeIntrinsics stereo_intrinsics{};
  double stereo_min_depth_m = 0.2, stereo_max_depth_m = 3.0;
  ColouriseConfig colourise{};
  VoxelGridConfig voxels{0.01, Eigen::Vector3d::Zero()};
  std::chrono::milliseconds max_skew{30};     ///< an image or stereo frame further from the scan is not used
  std::chrono::milliseconds fuse_after{150};  ///< a scan is fused this long after its capture
};

/// One fused cloud and what it is made of.
struct FusedCloud {
  StampedCloud<SensorClock> cloud;  ///< downsampled, in base
  std::size_t lidar_points = 0, stereo_points = 0;
  ColouriseCounts lidar_colours;     ///< of the scan's points, before the voxel grid
  double image_skew_ms = NAN, stereo_skew_ms = NAN;  ///< NaN: none within max_skew
  ArmsAtCapture<Vec7, SensorClock::duration> arms;    ///< the arms at the capture time
};

class CloudPipeline {
 public:
  /// Checks the extrinsics, the limits and the sub-configurations; the error names the field.
  static std::expected<CloudPipeline, std::string> create(const CloudPipelineConfig& config) {
    for (const auto& [pose, name] : {std::pair{&config.base_T_lidar, "base_T_lidar"},
                                     std::pair{&config.base_T_camera, "base_T_camera"},
                                     std::pair{&config.base_T_stereo, "base_T_stereo"}})
      if (auto ok = validate_bounded_pose(*pose, name); !ok) return std::unexpected(ok.error().what());
    const PinholeIntrinsics& K = config.stereo_intrinsics;
    if (auto ok = PinholeIntrinsics::create(K.fx, K.fy, K.cx, K.cy, K.width, K.height); !ok)
      return std::unexpected("stereo_intrinsics." + ok.error().what());
    if (!(config.stereo_min_depth_m > 0.0 && config.stereo_min_depth_m <= config.stereo_max_depth_m &&
          std::isfinite(config.stereo_max_depth_m)))
      return std::unexpected(std::string("stereo_min_depth_m, stereo_max_depth_m: not 0 < min ≤ max < ∞"));
    if (auto ok = ColouriseConfig::create(config.colourise); !ok) return std::unexpected("colourise." + ok.error().what());
    if (auto ok = VoxelGridConfig::create(config.voxels); !ok) return std::unexpected("voxels." + ok.error().what());
    if (config.max_skew.count() < 0 || config.fuse_after < config.max_skew || config.fuse_after > max_fuse_after)
      return std::unexpected(std::string("max_skew, fuse_after: not 0 ≤ max_skew ≤ fuse_after ≤ 500 ms (the arms' history)"));
    auto buffer = TimestampBuffer<Vec7, arm_history, SensorClock>::create(arm_buffer_config());
    if (!buffer) return std::unexpected(buffer.error().what());
    return CloudPipeline(config, *buffer);
  }

  /// The arms' measured joint positions at `stamp` (every control tick).
  void record_arms(SensorClock::time_point stamp, const Vec7& q_left, const Vec7& q_right) noexcept {
    (void)left_.insert(stamp, q_left, stamp);
    (void)right_.insert(stamp, q_right, stamp);
  }
  /// Queues a scan in capture order. Refused (the error says why): one
  /// stamped more than `max_stamp_ahead` after the arms' newest state (a
  /// wrong clock: it would hold back every scan after it), and one past a
  /// full queue (the pipeline is not being polled).
  std::expected<void, std::string> add(LidarCapture c) {
    if (auto ok = plausible(c.capture_time, "LiDAR scan"); !ok) return ok;
    if (scans_.size() >= max_queued_scans) return std::unexpected(std::string("LiDAR scan: the queue is full"));
    auto at = scans_.end();
    while (at != scans_.begin() && std::prev(at)->capture_time > c.capture_time) --at;
    scans_.insert(at, std::move(c));
    return {};
  }
  std::expected<void, std::string> add(PanoramaCapture c) { return keep(images_, std::move(c), "360° image"); }
  std::expected<void, std::string> add(StereoCapture c) { return keep(stereo_, std::move(c), "stereo frame"); }

  /// Fuses every scan captured at least `fuse_after` before `now`, oldest
  /// first, appending to `out`. A scan that cannot be fused (a sensor's data
  /// refused) is dropped, and why is appended to `errors`.
  void poll(SensorClock::time_point now, std::vector<FusedCloud>& out, std::vector<std::string>& errors) {
    while (!scans_.empty() && saturating_difference(now, scans_.front().capture_time) >= config_.fuse_after) {
      auto fused = fuse(scans_.front());
      if (fused) out.push_back(std::move(*fused));
      else errors.push_back(fused.error());
      scans_.pop_front();
    }
  }

  /// The longest `fuse_after`: the arms' history (1024 states at 1 kHz) must
  /// still hold a scan's capture time when it is fused.
  static constexpr std::chrono::milliseconds max_fuse_after{500};
  /// How far after the arms' newest state a capture may be stamped.
  static constexpr std::chrono::milliseconds max_stamp_ahead{100};
  static constexpr std::size_t max_queued_scans = 64;

  [[nodiscard]] const CloudPipelineConfig& config() const noexcept { return config_; }

 private:
  static constexpr std::size_t arm_history = 1024;  // > max_fuse_after + max_skew at 1 kHz
  static TimestampBuffer<Vec7, arm_history, SensorClock>::Config arm_buffer_config() {
    TimestampBuffer<Vec7, arm_history, SensorClock>::Config c;
    c.max_gap = std::chrono::milliseconds(20);  // a control loop that stalled longer: no interpolation
    return c;
  }

  CloudPipeline(const CloudPipelineConfig& config, const TimestampBuffer<Vec7, arm_history, SensorClock>& buffer)
      : config_(config), left_(buffer), right_(buffer) {}

  /// A capture stamped after the arms' newest state by more than
  /// max_stamp_ahead is refused (before any arm state, anything goes).
  std::expected<void, std::string> plausible(SensorClock::time_point stamp, const char* what) const {
    if (!left_.empty() && stamp > left_.newest_stamp() &&
        saturating_difference(stamp, left_.newest_stamp()) > max_stamp_ahead)
      return std::unexpected(std::string(what) + ": stamped more than 100 ms after the arms' newest state");
    return {};
  }

  /// Keeps a camera's captures for as long as a scan may still need them:
  /// fuse_after + max_skew back from the newest.
  template <class Capture>
  std::expected<void, std::string> keep(std::deque<Capture>& queue, Capture c, const char* what) {
    if (auto ok = plausible(c.capture_time, what); !ok) return ok;
    auto at = queue.end();
    while (at != queue.begin() && std::prev(at)->capture_time > c.capture_time) --at;
    queue.insert(at, std::move(c));
    const auto newest = queue.back().capture_time;
    while (queue.size() > 1 && saturating_difference(newest, queue.front().capture_time) >
                                   config_.fuse_after + config_.max_skew)
      queue.pop_front();
    return {};
  }

  /// The capture nearest `t` within max_skew, or null.
  template <class Capture>
  const Capture* nearest(const std::deque<Capture>& queue, SensorClock::time_point t, double& skew_ms) const {
    const Capture* best = nullptr;
    for (const Capture& c : queue) {
      const auto skew = c.capture_time > t ? saturating_difference(c.capture_time, t)
                                           : saturating_difference(t, c.capture_time);
      if (!(skew <= config_.max_skew)) continue;
      const double ms = std::chrono::duration<double, std::milli>(skew).count();
      if (best == nullptr || ms < skew_ms) best = &c, skew_ms = ms;
    }
    if (best == nullptr) skew_ms = NAN;
    return best;
  }

  std::expected<FusedCloud, std::string> fuse(const LidarCapture& scan) const {
    FusedCloud f;
    f.cloud.capture_time = scan.capture_time;
    f.lidar_points = scan.lidar_cloud.size();
    PointCloud merged;
    if (auto ok = append_transformed(scan.lidar_cloud, config_.base_T_lidar, merged); !ok)
      return std::unexpected("LiDAR scan: " + ok.error().what());
    if (const PanoramaCapture* image = nearest(images_, scan.capture_time, f.image_skew_ms)) {
      auto counts = colourise_equirect(merged, config_.base_T_camera, image->image, config_.colourise);
      if (!counts) return std::unexpected("360° image: " + counts.error().what());
      f.lidar_colours = *counts;
    }
    if (const StereoCapture* frame = nearest(stereo_, scan.capture_time, f.stereo_skew_ms)) {
      PointCloud stereo_cloud;
      if (auto ok = depth_to_cloud(frame->depth, frame->colour, config_.stereo_intrinsics, config_.stereo_min_depth_m,
                                   config_.stereo_max_depth_m, stereo_cloud);
          !ok)
        return std::unexpected("stereo frame: " + ok.error().what());
      f.stereo_points = stereo_cloud.size();
      if (auto ok = append_transformed(stereo_cloud, config_.base_T_stereo, merged); !ok)
        return std::unexpected("stereo cloud: " + ok.error().what());
    }
    if (auto ok = voxel_downsample(merged, config_.voxels, f.cloud.base_cloud); !ok)
      return std::unexpected("voxel grid: " + ok.error().what());
    f.arms = arms_at(left_, right_, scan.capture_time);
    return f;
  }

  CloudPipelineConfig config_;
  TimestampBuffer<Vec7, arm_history, SensorClock> left_, right_;
  std::deque<LidarCapture> scans_;
  std::deque<PanoramaCapture> images_;
  std::deque<StereoCapture> stereo_;
};

}  // namespace duet::perception
