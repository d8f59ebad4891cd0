#pragma once
/// @file
/// A voxel grid that downsamples a cloud: one point per occupied cube, at
/// the centroid of its points, with their mean colour.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include <duet/core/input_error.hpp>
#include <duet/perception/point_cloud.hpp>

namespace duet::perception {

struct VoxelGridConfig {
  double voxel_m = 0.01;                               ///< the cube's edge [m], finite, > 0
  /// A corner: a point p is in voxel k = floor((p − origin) / voxel) per
  /// axis, in double arithmetic (so a float a rounding away from a boundary,
  /// 914.0f at 0.01 m, may fall on either side, as its decimal value does).
  Eigen::Vector3d origin_m = Eigen::Vector3d::Zero();

  [[nodiscard]] static std::expected<VoxelGridConfig, InputError> create(const VoxelGridConfig& c) noexcept {
    if (!std::isfinite(c.voxel_m)) return std::unexpected(InputError{InputErrorCode::not_finite, "voxel_m"});
    if (!(c.voxel_m > 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, "voxel_m"});
    if (!c.origin_m.allFinite()) return std::unexpected(InputError{InputErrorCode::not_finite, "origin_m"});
    return c;
  }
};

/// The largest |voxel index| per axis: keys stay exact in an int32.
inline constexpr double max_voxel_index = 1073741824.0;  // 2^30

/// One point per occupied voxel, in ascending (kx, ky, kz) order: the mean
/// of its positions; if any of its points is painted, the mean of their
/// colours (per channel (sum + n/2) / n) and painted, else black and the
/// most telling status among them (occluded, then not_in_view, then
/// uncoloured). Replaces `out` (not `in` itself); on an error `out` is
/// left as it was.
[[nodiscard]] inline std::expected<void, InputError> voxel_downsample(const PointCloud& in,
                                                                      const VoxelGridConfig& config,
                                                                      PointCloud& out) {
  if (auto ok = VoxelGridConfig::create(config); !ok) return std::unexpected(ok.error());
  if (!in.consistent()) return std::unexpected(InputError{InputErrorCode::wrong_size, "in"});
  if (&in == &out) return std::unexpected(InputError{InputErrorCode::out_of_range, "out"});
  using Key = std::array<std::int32_t, 3>;
  const std::size_t n = in.size();
  if (n > 0xffffffffu) return std::unexpected(InputError{InputErrorCode::out_of_range, "in"});
  std::vector<std::pair<Key, std::uint32_t>> keyed(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f& p = in.points[i];
    if (!p.allFinite()) return std::unexpected(InputError{InputErrorCode::not_finite, "in.points", static_cast<int>(i)});
    Key key{};
    for (int a = 0; a < 3; ++a) {
      const double k = std::floor((static_cast<double>(p[a]) - config.origin_m[a]) / config.voxel_m);
      if (!(std::abs(k) <= max_voxel_index))
        return std::unexpected(InputError{InputErrorCode::out_of_range, "in.points", static_cast<int>(i)});
      key[static_cast<std::size_t>(a)] = static_cast<std::int32_t>(k);
    }
    keyed[i] = {key, static_cast<std::uint32_t>(i)};
  }
  std::sort(keyed.begin(), keyed.end());  // by key, then by index: deterministic

  PointCloud result;
  for (std::size_t begin = 0; begin < n;) {
    std::size_t end = begin;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    std::array<std::uint64_t, 3> colour_sum{};
    std::uint64_t painted = 0;
    bool occluded = false, not_in_view = false;
    for (; end < n && keyed[end].first == keyed[begin].first; ++end) {
      const std::size_t i = keyed[end].second;
      sum += in.points[i].cast<double>();
      switch (in.status[i]) {
        case PointStatus::painted:
          ++painted;
          colour_sum[0] += in.colours[i].r;
          colour_sum[1] += in.colours[i].g;
          colour_sum[2] += in.colours[i].b;
          break;
        case PointStatus::occluded: occluded = true; break;
        case PointStatus::not_in_view: not_in_view = true; break;
        case PointStatus::uncoloured: break;
      }
    }
    const auto count = static_cast<double>(end - begin);
    Rgb8 colour{};
    PointStatus status = occluded ? PointStatus::occluded
                         : not_in_view ? PointStatus::not_in_view
                                       : PointStatus::uncoloured;
    if (painted > 0) {
      const auto mean = [&](std::uint64_t s) { return static_cast<std::uint8_t>((s + painted / 2) / painted); };
      colour = {mean(colour_sum[0]), mean(colour_sum[1]), mean(colour_sum[2])};
      status = PointStatus::painted;
    }
    result.push_back((sum / count).cast<float>(), colour, status);
    begin = end;
  }
  out = std::move(result);
  return {};
}

}  // namespace duet::perception
