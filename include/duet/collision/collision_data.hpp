#pragma once
/// @file
/// Everything a pass over the collision pairs writes (the data half of the
/// model/data split): where each geometry is now and one result per pair,
/// with the influence distance the pass culls at. Built once from a model,
/// so a pass allocates nothing.

#include <cmath>
#include <cstdint>
#include <expected>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>

#include <duet/collision/collision_model.hpp>
#include <duet/core/input_error.hpp>

namespace duet {

enum class PairStatus : std::uint8_t {
  far,           ///< beyond the influence distance by a cheap lower bound; no query made
  near,          ///< within the influence distance: distance, points and normal are set
  in_collision,  ///< touching or overlapping (distance ≤ 0)
  query_failed,  ///< a non-finite pose or result: treated as a collision, never as free
};

constexpr std::string_view to_string(PairStatus status) noexcept {
  switch (status) {
    case PairStatus::far: return "far";
    case PairStatus::near: return "near";
    case PairStatus::in_collision: return "in collision";
    case PairStatus::query_failed: return "query failed";
  }
  return "unknown";
}

struct PairDistance {
  PairStatus status = PairStatus::far;
  /// A lower bound on the surface distance [m]: for `near` pairs exact to
  /// rounding (see shape_distance.hpp), for `far` pairs a cheap bound.
  double distance = 0.0;
  /// Nearest points on a and on b, root frame [m], and the unit normal from
  /// a to b: the distance grows when b moves along it (set for `near`).
  Eigen::Vector3d point_a = Eigen::Vector3d::Zero();
  Eigen::Vector3d point_b = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitX();

  [[nodiscard]] bool collides() const noexcept {
    return status == PairStatus::in_collision || status == PairStatus::query_failed;
  }
};

class CollisionData {
 public:
  /// A Data for `model` that culls pairs farther than `influence_distance`
  /// [m] (finite, ≥ 0; 0 gives distances only for touching pairs). A
  /// damper makes its own with `SelfCollisionDamper::make_data`, so its
  /// rows and the culling share one influence distance.
  static std::expected<CollisionData, InputError> create(const CollisionModel& model, double influence_distance) {
    if (!std::isfinite(influence_distance))
      return std::unexpected(InputError{InputErrorCode::not_finite, "influence_distance"});
    if (influence_distance < 0.0) return std::unexpected(InputError{InputErrorCode::out_of_range, "influence_distance"});
    return CollisionData(model, influence_distance);
  }

  /// True if this Data was built for `model` (or a copy) and still has its
  /// sizes: every pass checks it (DUET_EXPECTS) before it writes.
  [[nodiscard]] bool built_for(const CollisionModel& model) const noexcept {
    return model_id_ == model.id() && root_T_shape.size() == model.geometries().size() &&
           pose_finite.size() == model.geometries().size() && pairs.size() == model.pairs().size();
  }
  /// Pairs whose lower bound is beyond this [m] are `far` and cost no query.
  [[nodiscard]] double influence_distance() const noexcept { return influence_distance_; }

  std::vector<Eigen::Isometry3d> root_T_shape;  ///< per geometry, after `place_geometries`
  std::vector<PairDistance> pairs;              ///< per model pair, after `compute_distances`
  int near_pairs = 0;       ///< pairs whose exact distance was computed in the last pass
  int colliding_pairs = 0;  ///< pairs in collision or failed in the last pass
  int closest_pair = -1;    ///< the pair with the smallest distance in the last pass
  /// Per geometry, whether its pose was finite in the last pass (a shape
  /// ignores some entries, a sphere its whole rotation: a NaN there still
  /// fails its pairs).
  std::vector<unsigned char> pose_finite;

 private:
  CollisionData(const CollisionModel& model, double influence_distance)
      : root_T_shape(model.geometries().size(), Eigen::Isometry3d::Identity()),
        pairs(model.pairs().size()),
        pose_finite(model.geometries().size(), 1),
        model_id_(model.id()),
        influence_distance_(influence_distance) {}

  std::uint64_t model_id_;
  double influence_distance_;
};

}  // namespace duet
