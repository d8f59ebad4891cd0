#pragma once
/// @file
/// Everything a pass over the collision pairs writes (the data half of the
/// model/data split): the FCL shapes, where each geometry is now, the FCL
/// request and result, and one result per pair. Built once from a model,
/// so a pass allocates nothing.

#include <cstdint>
#include <memory>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>
#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/capsule.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/narrowphase/distance_request.h>
#include <fcl/narrowphase/distance_result.h>

#include <duet/collision/collision_model.hpp>

namespace duet {

enum class PairStatus : std::uint8_t {
  far,           ///< beyond the influence distance by a cheap lower bound; no query made
  near,          ///< within the influence distance: distance, points and normal are set
  in_collision,  ///< touching or overlapping (distance ≤ 0)
  query_failed,  ///< FCL threw or returned nonsense: treated as a collision, never as free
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
  /// Surface distance [m]; for `far` pairs a lower bound.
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

struct CollisionData {
  explicit CollisionData(const CollisionModel& model)
      : root_T_shape(model.geometries().size(), Eigen::Isometry3d::Identity()),
        pairs(model.pairs().size()) {
    for (const CollisionGeometry& g : model.geometries()) {
      const CollisionShape& s = g.shape;
      switch (s.type) {
        case ShapeType::sphere: shapes.push_back(std::make_shared<fcl::Sphered>(s.radius)); break;
        case ShapeType::capsule: shapes.push_back(std::make_shared<fcl::Capsuled>(s.radius, s.length)); break;
        case ShapeType::box:
          shapes.push_back(std::make_shared<fcl::Boxd>(s.box_size.x(), s.box_size.y(), s.box_size.z()));
          break;
      }
    }
    // Chosen, not defaulted: FCL's own GJK (GST_INDEP). With libccd's, the
    // default, capsule distances were off by up to 0.7 mm against closed
    // form at this tolerance; FCL's own stays within 1e-6 m (see the tests).
    // No signed distances: overlaps come back negative anyway, which is all
    // duet needs (a collision stops), and FCL 0.7's signed path for this
    // solver reads past its contact list when the contact query finds none.
    request.enable_nearest_points = true;
    request.enable_signed_distance = false;
    request.gjk_solver_type = fcl::GST_INDEP;
    request.distance_tolerance = 1e-6;
    request.rel_err = 0.0;
    request.abs_err = 0.0;
  }

  std::vector<std::shared_ptr<fcl::CollisionGeometryd>> shapes;
  std::vector<Eigen::Isometry3d> root_T_shape;  ///< per geometry, after `place_geometries`
  std::vector<PairDistance> pairs;          ///< per model pair, after `compute_distances`
  fcl::DistanceRequestd request;
  fcl::DistanceResultd result;
  int near_pairs = 0;       ///< pairs queried through FCL in the last pass
  int colliding_pairs = 0;  ///< pairs in collision or failed in the last pass
  int closest_pair = -1;    ///< the pair with the smallest distance in the last pass
};

}  // namespace duet
