// duet-teleop's --cloud: the rig's sensors simulated in the episode's Bullet
// world (examples/sim/sim_sensors.hpp), their captures through the
// perception pipeline (examples/perception/cloud_pipeline.hpp), and what
// comes out written to the episode's folder:
//   clouds.csv          one row per fused cloud (what it holds, the skews,
//                       the arms at its capture time, its size on the wire)
//   clouds/<ms>.ply     the coloured fused clouds, at most two a second
//   cloud-above.png, cloud-side.png   the last coloured fused cloud, drawn
#pragma once

#include <chrono>
#include <cmath>
#include <cstdio>
#include <expected>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

#include "perception/cloud_codec.hpp"
#include "perception/cloud_pipeline.hpp"
#include "perception/cloud_view.hpp"
#include "perception/ply.hpp"
#include "sim/bullet_driver.hpp"
#include "sim/sim_sensors.hpp"

namespace duet::teleop {

/// The rig's sensors as the app simulates them; their extrinsics come from
/// the perception file (one source for the simulator and the pipeline).
inline sim::SimSensorsConfig rig_sensors(const perception::CloudPipelineConfig& pipeline) {
  sim::SimSensorsConfig c;
  sim::LidarConfig lidar;  // a wide-angle 32-beam LiDAR (the table is 0.65 m below it)
  lidar.beams = 32;
  lidar.elevation_min_rad = -60.0 * std::numbers::pi / 180.0;
  lidar.elevation_max_rad = 15.0 * std::numbers::pi / 180.0;
  lidar.columns = 1024;
  lidar.rate_hz = 10.0;
  lidar.latency_s = 0.02;
  lidar.range_noise_sigma_m = 0.005;
  lidar.seed = 13;
  lidar.base_T_lidar = pipeline.base_T_lidar;
  c.lidar = lidar;
  sim::PanoramaConfig panorama;  // triggered with every second scan: the same instants
  panorama.rate_hz = 5.0;
  panorama.latency_s = 0.06;
  panorama.base_T_camera = pipeline.base_T_camera;
  c.panorama = panorama;
  sim::StereoConfig stereo;  // 20 Hz: a frame at every scan's instant
  stereo.rate_hz = 20.0;
  stereo.latency_s = 0.04;
  stereo.depth_noise_per_m = 0.002;
  stereo.seed = 17;
  stereo.intrinsics = pipeline.stereo_intrinsics;
  stereo.base_T_optical = pipeline.base_T_stereo;
  c.stereo = stereo;
  return c;
}

/// The stereo camera's intrinsics the pipeline is told (the simulator's).
inline perception::PinholeIntrinsics rig_stereo_intrinsics() { return sim::StereoConfig{}.intrinsics; }

class EpisodeClouds {
 public:
  using clock = std::chrono::steady_clock;

  static std::expected<EpisodeClouds, std::string> create(sim::BulletDriver& driver,
                                                          const perception::CloudPipelineConfig& config,
                                                          const std::filesystem::path& episode_folder) {
    auto pipeline = perception::CloudPipeline::create(config);
    if (!pipeline) return std::unexpected("--cloud: " + pipeline.error());
    // A scan is fused only once its image and stereo frame can have come.
    const sim::SimSensorsConfig rig = rig_sensors(config);
    for (const double latency_s : {rig.panorama->latency_s, rig.stereo->latency_s})
      if (std::chrono::duration<double>(config.fuse_after - config.max_skew).count() < latency_s)
        return std::unexpected("--cloud: fuse_after_ms − max_skew_ms is shorter than a camera's latency (" +
                               std::to_string(latency_s * 1e3) + " ms): no image would be in time");
    auto sensors = sim::SimSensors::create(driver.world(), sim::SurfacePalette::for_scene(driver.scene(), driver.robot()),
                                           rig);
    if (!sensors) return std::unexpected("--cloud: sensors: " + sensors.error().what());
    std::error_code ec;
    std::filesystem::create_directories(episode_folder / "clouds", ec);
    if (ec) return std::unexpected("--cloud: cannot create " + (episode_folder / "clouds").string());
    std::ofstream csv(episode_folder / "clouds.csv");
    if (!csv) return std::unexpected("--cloud: cannot write " + (episode_folder / "clouds.csv").string());
    csv << "capture_s,points,lidar_points,stereo_points,painted,occluded,not_in_view,image_skew_ms,stereo_skew_ms,"
           "arms_left,arms_right,wire_bits_per_point,file\n";
    return EpisodeClouds(std::move(*pipeline), std::move(*sensors), episode_folder, std::move(csv));
  }

  /// After each world step: the arms as measured at `state_t_s` (the
  /// tick's state), the sensors' captures due at the world's time `t_s`,
  /// and every cloud that can now be fused.
  void after_step(double state_t_s, const Eigen::Matrix<double, 7, 1>& q_left,
                  const Eigen::Matrix<double, 7, 1>& q_right, double t_s, clock::time_point t0,
                  std::vector<std::string>& notes) {
    const auto at = [&](double s) {
      return t0 + std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(s));
    };
    pipeline_.record_arms(at(state_t_s), q_left, q_right);
    sensors_.poll(t_s);
    fused_.clear();
    errors_.clear();
    const auto added = [&](std::expected<void, std::string> ok) {
      if (!ok) errors_.push_back(ok.error());
    };
    while (sensors_.take_ready(t_s, scan_))
      added(pipeline_.add(perception::LidarCapture{at(scan_.capture_time_s), scan_.lidar_cloud}));
    while (sensors_.take_ready(t_s, panorama_))
      added(pipeline_.add(perception::PanoramaCapture{at(panorama_.capture_time_s), panorama_.image}));
    while (sensors_.take_ready(t_s, stereo_))
      added(pipeline_.add(perception::StereoCapture{at(stereo_.capture_time_s), stereo_.depth, stereo_.colour}));
    pipeline_.poll(at(t_s), fused_, errors_);
    for (const std::string& e : errors_) notes.push_back("cloud dropped: " + e);
    for (perception::FusedCloud& f : fused_) write(f, t0, notes);
  }

  /// Draws the last coloured cloud (none in an episode too short for one);
  /// an error text, or empty.
  std::string finish() {
    if (!last_coloured_) return {};
    const Eigen::Vector3f lo(-0.4f, -0.9f, 0.0f), hi(1.4f, 0.9f, 1.7f);
    const perception::Rgb8 background{255, 255, 255}, unpainted{255, 0, 255};
    for (const auto& [view, name] : {std::pair{perception::ViewDirection::from_above, "cloud-above.png"},
                                     std::pair{perception::ViewDirection::from_side, "cloud-side.png"}}) {
      perception::ImageRgb8 image{900, view == perception::ViewDirection::from_above ? 900 : 850, {}};
      if (!perception::draw_cloud(*last_coloured_, view, lo, hi, 2, background, unpainted, image) ||
          !perception::write_png((folder_ / name).string(), image))
        return "cannot draw " + (folder_ / name).string();
    }
    return {};
  }

  [[nodiscard]] std::size_t fused() const noexcept { return fused_count_; }

 private:
  EpisodeClouds(perception::CloudPipeline pipeline, sim::SimSensors sensors, std::filesystem::path folder,
                std::ofstream csv)
      : pipeline_(std::move(pipeline)), sensors_(std::move(sensors)), folder_(std::move(folder)), csv_(std::move(csv)) {}

  void write(const perception::FusedCloud& f, clock::time_point t0, std::vector<std::string>& notes) {
    ++fused_count_;
    const double capture_s = std::chrono::duration<double>(f.cloud.capture_time - t0).count();
    const perception::PointCloud& cloud = f.cloud.base_cloud;
    std::size_t painted = 0, occluded = 0, not_in_view = 0;
    for (perception::PointStatus s : cloud.status) {
      painted += s == perception::PointStatus::painted ? 1 : 0;
      occluded += s == perception::PointStatus::occluded ? 1 : 0;
      not_in_view += s == perception::PointStatus::not_in_view ? 1 : 0;
    }
    double bits = NAN;
    const auto stamp_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(f.cloud.capture_time.time_since_epoch());
    if (auto ok = perception::encode_cloud(cloud, stamp_ns.count(), codec_, wire_); ok && !cloud.empty())
      bits = 8.0 * static_cast<double>(wire_.size()) / static_cast<double>(cloud.size());
    else if (!ok)
      notes.push_back("cloud not encoded: " + ok.error().what());
    std::string file;
    const bool coloured = std::isfinite(f.image_skew_ms);
    if (coloured && (last_written_s_ < 0.0 || capture_s >= last_written_s_ + 0.5 - 1e-9)) {
      char name[32];
      std::snprintf(name, sizeof name, "clouds/%07.0f.ply", capture_s * 1e3);
      file = name;
      std::vector<std::string> comments = {"frame base (the robot's root, z up)",
                                           "capture_s " + std::to_string(capture_s)};
      for (const auto& [side, arm] : {std::pair{"left", &f.arms.left}, std::pair{"right", &f.arms.right}}) {
        std::string q = std::string("q_") + side + (arm->found() ? "" : " unknown");
        for (int j = 0; j < 7 && arm->found(); ++j) q += " " + std::to_string(arm->value[j]);
        comments.push_back(q);
      }
      if (!perception::write_ply((folder_ / file).string(), cloud, comments)) notes.push_back("cannot write " + file);
      last_written_s_ = capture_s;
    }
    if (coloured) last_coloured_ = cloud;
    char row[256];
    std::snprintf(row, sizeof row, "%.3f,%zu,%zu,%zu,%zu,%zu,%zu,%.3f,%.3f,%s,%s,%.2f,", capture_s, cloud.size(),
                  f.lidar_points, f.stereo_points, painted, occluded, not_in_view, f.image_skew_ms, f.stereo_skew_ms,
                  to_string(f.arms.left.status).data(), to_string(f.arms.right.status).data(), bits);
    csv_ << row << file << "\n";
  }

  perception::CloudPipeline pipeline_;
  sim::SimSensors sensors_;
  std::filesystem::path folder_;
  std::ofstream csv_;
  perception::CloudCodecConfig codec_{};
  std::vector<std::uint8_t> wire_;
  sim::LidarScan scan_;
  sim::Panorama panorama_;
  sim::StereoFrame stereo_;
  std::vector<perception::FusedCloud> fused_;
  std::vector<std::string> errors_;
  std::optional<perception::PointCloud> last_coloured_;
  double last_written_s_ = -1.0;
  std::size_t fused_count_ = 0;
};

}  // namespace duet::teleop
