#pragma once
// The oracle for duet's distances, written from geometry and not from duet's
// code: closed forms for points and segments, the exact point–box distance
// (clamp in the box frame), and converged searches for segment–box and
// box–box. Distance to a convex set is a convex function of the point, so
// it is convex along a segment and over a box; golden-section search on a
// convex function converges to its minimum, and nested searches minimise
// over two or three parameters (the minimum over the inner parameters of a
// jointly convex function is convex in the outer one).

#include <algorithm>
#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/collision/collision_model.hpp>  // the shapes' description only

namespace duet::test {

/// Shortest distance between segments [p0, p1] and [q0, q1]: minimise
/// |p0 + s·u − q0 − t·v| over s, t in [0, 1]; clamp s, solve t for it, clamp
/// t, and solve s again for the clamped t (exact for segments).
inline double segment_segment_distance(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1,
                                       const Eigen::Vector3d& q0, const Eigen::Vector3d& q1) {
  const Eigen::Vector3d u = p1 - p0, v = q1 - q0, w = p0 - q0;
  const double a = u.dot(u), b = u.dot(v), c = v.dot(v), d = u.dot(w), e = v.dot(w);
  const double denominator = a * c - b * b;
  double s = denominator > 1e-14 * a * c ? std::clamp((b * e - c * d) / denominator, 0.0, 1.0) : 0.0;
  double t = c > 0 ? (b * s + e) / c : 0.0;
  if (t < 0.0 || t > 1.0) {
    t = std::clamp(t, 0.0, 1.0);
    s = a > 0 ? std::clamp((b * t - d) / a, 0.0, 1.0) : 0.0;
  }
  return (p0 + s * u - q0 - t * v).norm();
}

inline double point_segment_distance(const Eigen::Vector3d& x, const Eigen::Vector3d& p0, const Eigen::Vector3d& p1) {
  const Eigen::Vector3d u = p1 - p0;
  const double s = u.squaredNorm() > 0 ? std::clamp((x - p0).dot(u) / u.squaredNorm(), 0.0, 1.0) : 0.0;
  return (p0 + s * u - x).norm();
}

/// Exact distance from x to the solid box with centre and axes root_T_box
/// and half edge lengths `half` (0 inside): the part of |x_local| beyond
/// the half extents, per axis.
inline double point_box_distance(const Eigen::Vector3d& x, const Eigen::Isometry3d& root_T_box,
                                 const Eigen::Vector3d& half) {
  const Eigen::Vector3d local = root_T_box.linear().transpose() * (x - root_T_box.translation());
  return (local.cwiseAbs() - half).cwiseMax(0.0).norm();
}

/// The minimum of a convex f on [lo, hi] by golden-section search, shrunk
/// until the bracket is below 1e-13 of the range (or `iterations` run out).
/// Returns the smallest value seen, which is ≥ the true minimum and above
/// it by at most (Lipschitz constant of f) · (final bracket).
template <class F>
double minimise_convex(const F& f, double lo, double hi, int iterations = 80) {
  const double r = (std::sqrt(5.0) - 1.0) / 2.0;
  double a = lo, b = hi;
  double x1 = b - r * (b - a), x2 = a + r * (b - a);
  double f1 = f(x1), f2 = f(x2);
  double best = std::min({f(lo), f(hi), f1, f2});
  for (int i = 0; i < iterations && b - a > 1e-13 * (hi - lo); ++i) {
    if (f1 <= f2) {
      b = x2;
      x2 = x1;
      f2 = f1;
      x1 = b - r * (b - a);
      f1 = f(x1);
      best = std::min(best, f1);
    } else {
      a = x1;
      x1 = x2;
      f1 = f2;
      x2 = a + r * (b - a);
      f2 = f(x2);
      best = std::min(best, f2);
    }
  }
  return best;
}

/// Distance between segment [p0, p1] and a solid box: the convex function
/// t ↦ dist(p0 + t·(p1 − p0), box) minimised over t in [0, 1].
inline double segment_box_distance(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1,
                                   const Eigen::Isometry3d& root_T_box, const Eigen::Vector3d& half) {
  return minimise_convex([&](double t) { return point_box_distance(p0 + t * (p1 - p0), root_T_box, half); }, 0.0,
                         1.0, 120);
}

/// Distance between two solid boxes: dist(x, B) minimised over x in A by
/// three nested searches over A's local coordinates (slow; for tests only).
inline double box_box_distance(const Eigen::Isometry3d& root_T_a, const Eigen::Vector3d& half_a,
                               const Eigen::Isometry3d& root_T_b, const Eigen::Vector3d& half_b) {
  const Eigen::Isometry3d b_T_a = root_T_b.inverse() * root_T_a;
  const auto inner = [&](double x, double y) {
    return minimise_convex(
        [&](double z) { return ((b_T_a * Eigen::Vector3d(x, y, z)).cwiseAbs() - half_b).cwiseMax(0.0).norm(); },
        -half_a.z(), half_a.z(), 60);
  };
  return minimise_convex(
      [&](double x) { return minimise_convex([&](double y) { return inner(x, y); }, -half_a.y(), half_a.y(), 60); },
      -half_a.x(), half_a.x(), 60);
}

/// The surface distance between two placed shapes (≤ 0 when they touch or
/// overlap), from the forms above: a capsule is its segment grown by its
/// radius, a sphere its centre grown by its radius.
inline double shape_distance_closed_form(const CollisionShape& a, const Eigen::Isometry3d& Ta,
                                         const CollisionShape& b, const Eigen::Isometry3d& Tb) {
  if (static_cast<int>(b.type) < static_cast<int>(a.type)) return shape_distance_closed_form(b, Tb, a, Ta);
  const auto end = [](const CollisionShape& s, const Eigen::Isometry3d& T, double sign) {
    return Eigen::Vector3d(T * Eigen::Vector3d(0, 0, sign * s.length / 2));
  };
  const Eigen::Vector3d ca = Ta.translation(), cb = Tb.translation();
  switch (a.type) {
    case ShapeType::sphere:
      switch (b.type) {
        case ShapeType::sphere: return (ca - cb).norm() - a.radius - b.radius;
        case ShapeType::capsule: return point_segment_distance(ca, end(b, Tb, -1), end(b, Tb, 1)) - a.radius - b.radius;
        case ShapeType::box: return point_box_distance(ca, Tb, b.box_size / 2) - a.radius;
      }
      break;
    case ShapeType::capsule:
      if (b.type == ShapeType::capsule)
        return segment_segment_distance(end(a, Ta, -1), end(a, Ta, 1), end(b, Tb, -1), end(b, Tb, 1)) - a.radius -
               b.radius;
      return segment_box_distance(end(a, Ta, -1), end(a, Ta, 1), Tb, b.box_size / 2) - a.radius;
    case ShapeType::box: return box_box_distance(Ta, a.box_size / 2, Tb, b.box_size / 2);
  }
  return 0.0;
}

}  // namespace duet::test
