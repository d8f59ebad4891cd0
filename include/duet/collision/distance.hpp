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

/// Half the width of a shape (rotation R in the root frame) along the
/// direction w, times |w| [m²]: how far its support reaches from its origin
/// along ±w/|w|, scaled so that no division is needed for it.
template <class Direction>
inline double scaled_half_width(const CollisionShape& shape, const Eigen::Matrix3d& R, const Direction& w,
                                double w_norm) noexcept {
  switch (shape.type) {
    case ShapeType::sphere: return shape.radius * w_norm;
    case ShapeType::capsule: return shape.radius * w_norm + std::abs(w.dot(R.col(2))) * shape.length / 2.0;
    case ShapeType::box:
      return shape.box_size[0] / 2.0 * std::abs(w.dot(R.col(0))) + shape.box_size[1] / 2.0 * std::abs(w.dot(R.col(1))) +
             shape.box_size[2] / 2.0 * std::abs(w.dot(R.col(2)));
  }
  return 0.0;
}

/// A cheap lower bound on the distance between two placed shapes [m]: the
/// gap between their projections onto a few axes (the line between their
/// origins, and each box's face normals). Any axis gives a lower bound; the
/// face normals are what make it tight for the long torso boxes. Along its
/// own face normal k a box is half its size k wide. A NaN in an entry the
/// shapes use gives NaN or −∞; entries they ignore (a sphere's rotation)
/// are `compute_distances`' to check.
inline double separation_lower_bound(const CollisionShape& a, const Eigen::Isometry3d& Ta, const CollisionShape& b,
                                     const Eigen::Isometry3d& Tb) noexcept {
  const Eigen::Vector3d between = Tb.translation() - Ta.translation();
  const double length = between.norm();
  double bound = -std::numeric_limits<double>::infinity();
  if (length > 1e-12)
    bound = length - (scaled_half_width(a, Ta.linear(), between, length) +
                      scaled_half_width(b, Tb.linear(), between, length)) / length;
  // A face normal is a unit vector: its scale is 1.
  if (a.type == ShapeType::box)
    for (int k = 0; k < 3; ++k) {
      const auto normal = Ta.linear().col(k);
      bound = std::max(bound, std::abs(between.dot(normal)) - a.box_size[k] / 2.0 -
                                  scaled_half_width(b, Tb.linear(), normal, 1.0));
    }
  if (b.type == ShapeType::box)
    for (int k = 0; k < 3; ++k) {
      const auto normal = Tb.linear().col(k);
      bound = std::max(bound, std::abs(between.dot(normal)) - b.box_size[k] / 2.0 -
                                  scaled_half_width(a, Ta.linear(), normal, 1.0));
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
  for (std::size_t g = 0; g < data.root_T_shape.size(); ++g)
    data.pose_finite[g] = data.root_T_shape[g].matrix().allFinite();
  // The bounds first, in a loop of their own: with no branch on a result,
  // the square roots and divisions of successive pairs overlap.
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const auto a = static_cast<std::size_t>(pairs[p].a), b = static_cast<std::size_t>(pairs[p].b);
    const double bound = detail::separation_lower_bound(model.geometries()[a].shape, data.root_T_shape[a],
                                                        model.geometries()[b].shape, data.root_T_shape[b]);
    data.pairs[p].distance = data.pose_finite[a] && data.pose_finite[b] ? bound : -std::numeric_limits<double>::infinity();
  }
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const auto a = static_cast<std::size_t>(pairs[p].a), b = static_cast<std::size_t>(pairs[p].b);
    const CollisionShape& shape_a = model.geometries()[a].shape;
    const CollisionShape& shape_b = model.geometries()[b].shape;
    PairDistance& out = data.pairs[p];
    const double lower_bound = out.distance;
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
