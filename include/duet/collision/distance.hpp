#pragma once
/// @file
/// One pass over the collision pairs: place every geometry from the arms'
/// link frames, skip pairs that a cheap separation bound puts beyond the
/// influence distance, and compute the exact distance, nearest points and
/// normal of the rest (shape_distance.hpp). Every distance is a lower bound
/// on the true one; a non-finite pose or result counts as a collision,
/// never as free space.

#include <algorithm>
#include <cmath>
#include <limits>

#include <duet/collision/collision_data.hpp>
#include <duet/collision/collision_model.hpp>
#include <duet/collision/shape_distance.hpp>
#include <duet/core/contract.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/dual_arm.hpp>

namespace duet {

/// Fills `data.root_T_shape` from both arms' link frames (`update_link_frames`
/// must have run on `left` and `right`).
template <int N>
void place_geometries(const CollisionModel& model, CollisionData& data, const DualArmModel<N>& robot,
                      const KinematicsData<N>& left, const KinematicsData<N>& right) noexcept {
  DUET_EXPECTS(data.built_for(model), "collision data was built for this model");
  DUET_EXPECTS(left.built_for(robot.left) && right.built_for(robot.right), "kinematics data built for each arm");
  const auto& geometries = model.geometries();
  for (std::size_t g = 0; g < geometries.size(); ++g) {
    const CollisionGeometry& geometry = geometries[g];
    const auto body = static_cast<std::size_t>(geometry.body);
    switch (geometry.carrier) {
      case Carrier::root: data.root_T_shape[g] = geometry.link_T_shape; break;
      case Carrier::left:
        data.root_T_shape[g] = robot.root_T_left_base * left.base_T_link[body] * geometry.link_T_shape;
        break;
      case Carrier::right:
        data.root_T_shape[g] = robot.root_T_right_base * right.base_T_link[body] * geometry.link_T_shape;
        break;
    }
  }
}

namespace detail {

/// Half the width of a shape (rotation R in the root frame) along the unit
/// direction u [m]: how far its support reaches from its origin along ±u.
inline double half_width(const CollisionShape& shape, const Eigen::Matrix3d& R, const Eigen::Vector3d& u) noexcept {
  switch (shape.type) {
    case ShapeType::sphere: return shape.radius;
    case ShapeType::capsule: return shape.radius + std::abs(u.dot(R.col(2))) * shape.length / 2.0;
    case ShapeType::box:
      return (shape.box_size.array() / 2.0 * (R.transpose() * u).array().abs()).sum();
  }
  return 0.0;
}

/// A cheap lower bound on the distance between two placed shapes [m]: the
/// gap between their projections onto a few axes (the line between their
/// origins, and each box's face normals). Any axis gives a lower bound; the
/// face normals are what make it tight for the long torso boxes.
inline double separation_lower_bound(const CollisionShape& a, const Eigen::Isometry3d& Ta, const CollisionShape& b,
                                     const Eigen::Isometry3d& Tb) noexcept {
  const Eigen::Vector3d between = Tb.translation() - Ta.translation();
  const double length = between.norm();
  const auto gap_along = [&](const Eigen::Vector3d& u) {
    return std::abs(between.dot(u)) - half_width(a, Ta.linear(), u) - half_width(b, Tb.linear(), u);
  };
  double bound = length > 1e-12 ? gap_along(between / length) : -std::numeric_limits<double>::infinity();
  for (int k = 0; k < 3; ++k) {
    if (a.type == ShapeType::box) bound = std::max(bound, gap_along(Ta.linear().col(k)));
    if (b.type == ShapeType::box) bound = std::max(bound, gap_along(Tb.linear().col(k)));
  }
  return bound;
}

}  // namespace detail

/// Distances of every pair of the model at the placed geometries. Pairs
/// whose separation lower bound exceeds `data.influence_distance()` are
/// `far` and cost no query. Returns true when no pair collides.
inline bool compute_distances(const CollisionModel& model, CollisionData& data) noexcept {
  DUET_EXPECTS(data.built_for(model), "collision data was built for this model");
  const auto& pairs = model.pairs();
  const double influence_distance = data.influence_distance();
  data.near_pairs = 0;
  data.colliding_pairs = 0;
  data.closest_pair = -1;
  double closest = std::numeric_limits<double>::infinity();
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const auto a = static_cast<std::size_t>(pairs[p].a), b = static_cast<std::size_t>(pairs[p].b);
    const CollisionShape& shape_a = model.geometries()[a].shape;
    const CollisionShape& shape_b = model.geometries()[b].shape;
    PairDistance& out = data.pairs[p];
    const double lower_bound =
        detail::separation_lower_bound(shape_a, data.root_T_shape[a], shape_b, data.root_T_shape[b]);
    if (!std::isfinite(lower_bound)) {
      out.status = PairStatus::query_failed;  // a NaN pose: never free
      out.distance = -std::numeric_limits<double>::infinity();
    } else if (lower_bound > influence_distance) {
      out.status = PairStatus::far;
      out.distance = lower_bound;
    } else {
      ++data.near_pairs;
      const ShapeDistance d = shape_distance(shape_a, data.root_T_shape[a], shape_b, data.root_T_shape[b]);
      out.point_a = d.point_a;
      out.point_b = d.point_b;
      out.normal = d.normal;
      const bool finite = std::isfinite(d.distance) && d.point_a.allFinite() && d.point_b.allFinite();
      out.distance = finite ? d.distance : -std::numeric_limits<double>::infinity();
      out.status = !finite ? PairStatus::query_failed
                   : d.distance <= 0.0 ? PairStatus::in_collision
                                       : PairStatus::near;
    }
    if (out.collides()) ++data.colliding_pairs;
    if (out.distance < closest) {
      closest = out.distance;
      data.closest_pair = static_cast<int>(p);
    }
  }
  return data.colliding_pairs == 0;
}

}  // namespace duet
