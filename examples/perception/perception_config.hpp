// The rig's configuration file (examples/config/perception.json): each
// sensor's extrinsic `base_T_<sensor>` as a 4×4 (rows; rigid, last row
// 0 0 0 1) and the pipeline's limits, read strictly: an unknown key or a
// wrong value is an error that names it.
#pragma once

#include <chrono>
#include <expected>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "json_section.hpp"

#include "perception/cloud_pipeline.hpp"

namespace duet::perception {

/// A 4×4 of rows as a rigid pose; the error names `key`.
inline std::expected<Eigen::Isometry3d, std::string> parse_pose_4x4(const nlohmann::json& value, const std::string& key) {
  const std::string bad = key + ": not a 4×4 rigid transform (4 rows of 4 numbers, last row 0 0 0 1)";
  if (!value.is_array() || value.size() != 4) return std::unexpected(bad);
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r) {
    const nlohmann::json& row = value[static_cast<std::size_t>(r)];
    if (!row.is_array() || row.size() != 4) return std::unexpected(bad);
    for (int c = 0; c < 4; ++c) {
      const nlohmann::json& x = row[static_cast<std::size_t>(c)];
      if (!x.is_number()) return std::unexpected(bad);
      m(r, c) = x.get<double>();
    }
  }
  Eigen::Isometry3d T;
  T.matrix() = m;
  if (auto ok = validate_bounded_pose(T, "pose"); !ok)
    return std::unexpected(key + ": " + std::string(to_string(ok.error().code)) + " (" + bad + ")");
  return T;
}

/// The "perception" object over `defaults` (whose intrinsics, the
/// sensors', are kept); the error names the key ("perception.voxel_m: …").
inline std::expected<CloudPipelineConfig, std::string> parse_perception_config(const nlohmann::json& object,
                                                                               CloudPipelineConfig config) {
  if (object.is_null()) return config;
  if (!object.is_object()) return std::unexpected(std::string("perception: not an object"));
  static constexpr const char* known[] = {"base_T_lidar",    "base_T_camera",       "base_T_stereo",
                                          "voxel_m",         "max_skew_ms",         "fuse_after_ms",
                                          "min_range_m",     "min_latitude_rad",    "occlusion_cell_px",
                                          "occluder_radius_m", "occlusion_margin_m", "occlusion_relative",
                                          "stereo_min_depth_m", "stereo_max_depth_m"};
  for (const auto& [key, value] : object.items()) {
    bool ok = false;
    for (const char* k : known) ok = ok || key == k;
    if (!ok) return std::unexpected("perception." + key + ": unknown key");
  }
  for (const auto& [key, pose] : {std::pair{"base_T_lidar", &config.base_T_lidar},
                                  std::pair{"base_T_camera", &config.base_T_camera},
                                  std::pair{"base_T_stereo", &config.base_T_stereo}})
    if (object.contains(key)) {
      auto T = parse_pose_4x4(object[key], std::string("perception.") + key);
      if (!T) return std::unexpected(T.error());
      *pose = *T;
    }
  const auto number = [&](const char* key, double& out) -> std::string {
    if (!object.contains(key)) return {};
    if (!object[key].is_number()) return std::string("perception.") + key + ": not a number";
    out = object[key].get<double>();
    return {};
  };
  double max_skew_ms = static_cast<double>(config.max_skew.count());
  double fuse_after_ms = static_cast<double>(config.fuse_after.count());
  double cell = config.colourise.occlusion_cell_px;
  for (const std::string& why :
       {number("voxel_m", config.voxels.voxel_m), number("max_skew_ms", max_skew_ms),
        number("fuse_after_ms", fuse_after_ms), number("min_range_m", config.colourise.min_range_m),
        number("min_latitude_rad", config.colourise.min_latitude_rad), number("occlusion_cell_px", cell),
        number("occluder_radius_m", config.colourise.occluder_radius_m),
        number("occlusion_margin_m", config.colourise.occlusion_margin_m),
        number("occlusion_relative", config.colourise.occlusion_relative),
        number("stereo_min_depth_m", config.stereo_min_depth_m),
        number("stereo_max_depth_m", config.stereo_max_depth_m)})
    if (!why.empty()) return std::unexpected(why);
  for (const auto& [key, ms] : {std::pair{"max_skew_ms", max_skew_ms}, std::pair{"fuse_after_ms", fuse_after_ms}})
    if (!(ms >= 0.0 && ms <= 1e4 && ms == std::floor(ms)))
      return std::unexpected(std::string("perception.") + key + ": not a whole number of ms in 0 … 10000");
  if (!(cell >= 1.0 && cell <= 4096.0 && cell == std::floor(cell)))
    return std::unexpected(std::string("perception.occlusion_cell_px: not a whole number in 1 … 4096"));
  config.max_skew = std::chrono::milliseconds(static_cast<long>(max_skew_ms));
  config.fuse_after = std::chrono::milliseconds(static_cast<long>(fuse_after_ms));
  config.colourise.occlusion_cell_px = static_cast<int>(cell);
  if (auto ok = CloudPipeline::create(config); !ok) return std::unexpected("perception." + ok.error());
  return config;
}

/// A file holding {"perception": {…}}.
inline std::expected<CloudPipelineConfig, std::string> load_perception_config(const std::filesystem::path& file,
                                                                              const CloudPipelineConfig& defaults) {
  auto section = read_json_section(file, "perception");
  if (!section) return std::unexpected(section.error());
  auto config = parse_perception_config(*section, defaults);
  if (!config) return std::unexpected(file.string() + ": " + config.error());
  return config;
}

}  // namespace duet::perception
