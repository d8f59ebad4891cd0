#pragma once
/// @file
/// Exact distances between duet's primitives (sphere, capsule, box), and a
/// proof that the number returned is never above the true distance.
///
/// Each shape is a core (a point, a segment or a box) grown by a radius, so
/// the surface distance is the core distance minus both radii. The cores'
/// closest points come from closed forms: segment–segment (Ericson's
/// clamped solve), point–box (clamp in the box frame), segment–box and
/// box–box by their features. Two convex polytopes that are apart attain
/// their distance at a vertex of one against the other, or at an edge of
/// one against an edge of the other (the closest points lie in a plane that
/// separates them, where their contact sets are faces whose intersection
/// has such vertices), so a segment that does not cross the box is nearest
/// at an end or at one of the twelve edges, and two boxes that no axis of
/// the 15 separating-axis candidates keeps apart overlap.
///
/// Why not FCL: FCL 0.7's GJK stops early and over-estimates capsule–box
/// distances (1.04 mm at the right forearm against the torso, see the
/// tests): the unsafe direction for a guarantee built on them.
///
/// The proof: with u the unit vector between the closest points, every
/// pair of points x in a, y in b has |y − x| ≥ u·(y − x) ≥ min_b u·y −
/// max_a u·x, the gap between the shapes' supports along u. That gap is
/// what `distance` holds: a lower bound whatever the closest-point search
/// did, and equal to the distance (to rounding) when the points are the
/// closest ones.

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Geometry>

#include <duet/collision/collision_model.hpp>

namespace duet {

struct ShapeDistance {
  /// A lower bound on the surface distance [m], exact to rounding when the
  /// shapes are apart (the support gap along `normal`); ≤ 0 when they touch
  /// or overlap.
  double distance = 0.0;
  /// Nearest points on a and on b, root frame [m], and the unit normal from
  /// a to b (meaningful when `distance` > 0).
  Eigen::Vector3d point_a = Eigen::Vector3d::Zero();
  Eigen::Vector3d point_b = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitX();
};

namespace detail {

/// Closest points x on [p0, p1] and y on [q0, q1] (Ericson, Real-Time
/// Collision Detection 5.1.9): the unconstrained s, then t for it, and s
/// again for a clamped t. Exact for segments, degenerate ones included.
inline void closest_segment_segment(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1, const Eigen::Vector3d& q0,
                                    const Eigen::Vector3d& q1, Eigen::Vector3d& x, Eigen::Vector3d& y) noexcept {
  const Eigen::Vector3d u = p1 - p0, v = q1 - q0, w = p0 - q0;
  const double a = u.squaredNorm(), e = v.squaredNorm(), f = v.dot(w);
  constexpr double tiny = 1e-30;
  double s = 0.0, t = 0.0;
  if (a <= tiny && e <= tiny) {
    // two points
  } else if (a <= tiny) {
    t = std::clamp(f / e, 0.0, 1.0);
  } else {
    const double c = u.dot(w);
    if (e <= tiny) {
      s = std::clamp(-c / a, 0.0, 1.0);
    } else {
      const double b = u.dot(v), denominator = a * e - b * b;
      // Parallel (to rounding): any s works where the segments overlap; 0 is
      // one, and the clamped t below corrects it where they do not.
      s = denominator > 1e-14 * a * e ? std::clamp((b * f - c * e) / denominator, 0.0, 1.0) : 0.0;
      t = (b * s + f) / e;
      if (t < 0.0) {
        t = 0.0;
        s = std::clamp(-c / a, 0.0, 1.0);
      } else if (t > 1.0) {
        t = 1.0;
        s = std::clamp((b - c) / a, 0.0, 1.0);
      }
    }
  }
  x = p0 + s * u;
  y = q0 + t * v;
}

/// The point of the solid box [−half, half] (its own frame) nearest to x.
inline Eigen::Vector3d clamp_to_box(const Eigen::Vector3d& x, const Eigen::Vector3d& half) noexcept {
  return x.cwiseMax(-half).cwiseMin(half);
}

/// Whether segment [p0, p1] meets the solid box [−half, half] (box frame),
/// by clipping it against the three slabs; `inside` gets a common point.
inline bool segment_meets_box(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1, const Eigen::Vector3d& half,
                              Eigen::Vector3d& inside) noexcept {
  double t0 = 0.0, t1 = 1.0;
  const Eigen::Vector3d d = p1 - p0;
  for (int k = 0; k < 3; ++k) {
    if (std::abs(d[k]) < 1e-300) {
      if (std::abs(p0[k]) > half[k]) return false;
      continue;
    }
    double ta = (-half[k] - p0[k]) / d[k], tb = (half[k] - p0[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  inside = p0 + t0 * d;
  return true;
}

/// Closest points between segment [p0, p1] and the solid box [−half, half],
/// all in the box frame. Returns false when they meet (x = y, a common point).
inline bool closest_segment_box(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1, const Eigen::Vector3d& half,
                                Eigen::Vector3d& x, Eigen::Vector3d& y) noexcept {
  // Both ends beyond one face and over it (a link above the table): the
  // whole segment is over that face, its distance to the face's plane is
  // linear along it, so the nearer end is the answer.
  for (int k = 0; k < 3; ++k) {
    const int i = (k + 1) % 3, j = (k + 2) % 3;
    const bool over = std::abs(p0[i]) <= half[i] && std::abs(p0[j]) <= half[j] && std::abs(p1[i]) <= half[i] &&
                      std::abs(p1[j]) <= half[j];
    const bool beyond = (p0[k] > half[k] && p1[k] > half[k]) || (p0[k] < -half[k] && p1[k] < -half[k]);
    if (!over || !beyond) continue;
    const bool first = std::abs(p0[k]) <= std::abs(p1[k]);
    x = first ? p0 : p1;
    y = x;
    y[k] = x[k] > 0.0 ? half[k] : -half[k];
    return true;
  }
  if (segment_meets_box(p0, p1, half, x)) {
    y = x;
    return false;
  }
  // Apart: nearest at an end of the segment or against one of the edges.
  x = p0;
  y = clamp_to_box(p0, half);
  double best = (x - y).squaredNorm();
  const Eigen::Vector3d y1 = clamp_to_box(p1, half);
  if (const double d1 = (p1 - y1).squaredNorm(); d1 < best) {
    best = d1;
    x = p1;
    y = y1;
  }
  if ((p1 - p0).squaredNorm() == 0.0) return true;  // a point: its clamp is exact
  Eigen::Vector3d xs, ys;
  for (int k = 0; k < 3; ++k) {
    const int i = (k + 1) % 3, j = (k + 2) % 3;
    for (const double si : {-1.0, 1.0})
      for (const double sj : {-1.0, 1.0}) {
        Eigen::Vector3d e0, e1;
        e0[i] = e1[i] = si * half[i];
        e0[j] = e1[j] = sj * half[j];
        e0[k] = -half[k];
        e1[k] = half[k];
        closest_segment_segment(p0, p1, e0, e1, xs, ys);
        if (const double d = (xs - ys).squaredNorm(); d < best) {
          best = d;
          x = xs;
          y = ys;
        }
      }
  }
  return true;
}

/// The eight corners of a box in the root frame.
inline std::array<Eigen::Vector3d, 8> box_corners(const Eigen::Isometry3d& T, const Eigen::Vector3d& half) noexcept {
  std::array<Eigen::Vector3d, 8> out;
  for (int c = 0; c < 8; ++c)
    out[static_cast<std::size_t>(c)] =
        T * Eigen::Vector3d((c & 1 ? 1 : -1) * half.x(), (c & 2 ? 1 : -1) * half.y(), (c & 4 ? 1 : -1) * half.z());
  return out;
}

/// Separating-axis test for two boxes (Gottschalk): true when one of the 15
/// candidate axes keeps them apart. Near-zero edge cross products are
/// skipped; a face axis separates wherever one of them would.
inline bool boxes_separated(const Eigen::Isometry3d& Ta, const Eigen::Vector3d& ha, const Eigen::Isometry3d& Tb,
                            const Eigen::Vector3d& hb) noexcept {
  const Eigen::Matrix3d& A = Ta.linear();
  const Eigen::Matrix3d& B = Tb.linear();
  const Eigen::Vector3d t = Tb.translation() - Ta.translation();
  const auto apart_along = [&](const Eigen::Vector3d& L) {
    const double ra = ha.x() * std::abs(A.col(0).dot(L)) + ha.y() * std::abs(A.col(1).dot(L)) +
                      ha.z() * std::abs(A.col(2).dot(L));
    const double rb = hb.x() * std::abs(B.col(0).dot(L)) + hb.y() * std::abs(B.col(1).dot(L)) +
                      hb.z() * std::abs(B.col(2).dot(L));
    return std::abs(t.dot(L)) > ra + rb;
  };
  for (int k = 0; k < 3; ++k)
    if (apart_along(A.col(k)) || apart_along(B.col(k))) return true;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      const Eigen::Vector3d L = A.col(i).cross(B.col(j));
      if (L.squaredNorm() > 1e-20 && apart_along(L)) return true;
    }
  return false;
}

/// Closest points between two solid boxes (root frame). Returns false when
/// they overlap (x = y = a point between their centres).
inline bool closest_box_box(const Eigen::Isometry3d& Ta, const Eigen::Vector3d& ha, const Eigen::Isometry3d& Tb,
                            const Eigen::Vector3d& hb, Eigen::Vector3d& x, Eigen::Vector3d& y) noexcept {
  if (!boxes_separated(Ta, ha, Tb, hb)) {
    x = y = (Ta.translation() + Tb.translation()) / 2.0;
    return false;
  }
  double best = std::numeric_limits<double>::infinity();
  const auto corners_a = box_corners(Ta, ha), corners_b = box_corners(Tb, hb);
  // Corners of each against the other box.
  for (const Eigen::Vector3d& c : corners_a) {
    const Eigen::Vector3d on_b = Tb * clamp_to_box(Tb.inverse() * c, hb);
    if (const double d = (c - on_b).squaredNorm(); d < best) {
      best = d;
      x = c;
      y = on_b;
    }
  }
  for (const Eigen::Vector3d& c : corners_b) {
    const Eigen::Vector3d on_a = Ta * clamp_to_box(Ta.inverse() * c, ha);
    if (const double d = (c - on_a).squaredNorm(); d < best) {
      best = d;
      x = on_a;
      y = c;
    }
  }
  // Edges against edges: corners c and c | bit, for each bit c lacks.
  Eigen::Vector3d xs, ys;
  for (int ca = 0; ca < 8; ++ca)
    for (int ba = 1; ba < 8; ba <<= 1) {
      if (ca & ba) continue;
      for (int cb = 0; cb < 8; ++cb)
        for (int bb = 1; bb < 8; bb <<= 1) {
          if (cb & bb) continue;
          closest_segment_segment(corners_a[static_cast<std::size_t>(ca)], corners_a[static_cast<std::size_t>(ca | ba)],
                                  corners_b[static_cast<std::size_t>(cb)], corners_b[static_cast<std::size_t>(cb | bb)],
                                  xs, ys);
          if (const double d = (xs - ys).squaredNorm(); d < best) {
            best = d;
            x = xs;
            y = ys;
          }
        }
    }
  return true;
}

/// How far a shape reaches along the unit direction u from the origin of
/// the root frame: max over the shape of u·x [m].
inline double support(const CollisionShape& shape, const Eigen::Isometry3d& T, const Eigen::Vector3d& u) noexcept {
  const double centre = u.dot(T.translation());
  switch (shape.type) {
    case ShapeType::sphere: return centre + shape.radius;
    case ShapeType::capsule: return centre + std::abs(u.dot(T.linear().col(2))) * shape.length / 2.0 + shape.radius;
    case ShapeType::box: return centre + (shape.box_size.array() / 2.0 * (T.linear().transpose() * u).array().abs()).sum();
  }
  return std::numeric_limits<double>::infinity();
}

/// The radius a shape's core is grown by: 0 for a box.
inline double core_radius(const CollisionShape& shape) noexcept {
  return shape.type == ShapeType::box ? 0.0 : shape.radius;
}

/// The core segment of a sphere (a point) or capsule, root frame.
inline void core_segment(const CollisionShape& shape, const Eigen::Isometry3d& T, Eigen::Vector3d& p0,
                         Eigen::Vector3d& p1) noexcept {
  const Eigen::Vector3d half_axis = T.linear().col(2) * (shape.type == ShapeType::capsule ? shape.length / 2.0 : 0.0);
  p0 = T.translation() - half_axis;
  p1 = T.translation() + half_axis;
}

}  // namespace detail

/// The distance between shape a placed at root_T_a and shape b at root_T_b
/// (root frame) [m], with nearest points and normal. Allocation-free. A
/// non-finite pose gives a NaN distance: callers treat it as a failure.
[[nodiscard]] inline ShapeDistance shape_distance(const CollisionShape& a, const Eigen::Isometry3d& root_T_a,
                                    const CollisionShape& b, const Eigen::Isometry3d& root_T_b) noexcept {
  ShapeDistance out;
  // Closest points of the cores, x on a's and y on b's (root frame).
  Eigen::Vector3d x, y;
  bool apart = true;
  const bool box_a = a.type == ShapeType::box, box_b = b.type == ShapeType::box;
  if (box_a && box_b) {
    apart = detail::closest_box_box(root_T_a, a.box_size / 2.0, root_T_b, b.box_size / 2.0, x, y);
  } else if (box_a || box_b) {
    const CollisionShape& round = box_a ? b : a;
    const Eigen::Isometry3d& root_T_round = box_a ? root_T_b : root_T_a;
    const Eigen::Isometry3d& root_T_box = box_a ? root_T_a : root_T_b;
    const Eigen::Vector3d half = (box_a ? a : b).box_size / 2.0;
    Eigen::Vector3d p0, p1;
    detail::core_segment(round, root_T_round, p0, p1);
    const Eigen::Matrix3d R = root_T_box.linear();
    const Eigen::Vector3d c = root_T_box.translation();
    Eigen::Vector3d on_round, on_box;
    apart = detail::closest_segment_box(R.transpose() * (p0 - c), R.transpose() * (p1 - c), half, on_round, on_box);
    on_round = R * on_round + c;
    on_box = R * on_box + c;
    x = box_a ? on_box : on_round;
    y = box_a ? on_round : on_box;
  } else {
    Eigen::Vector3d a0, a1, b0, b1;
    detail::core_segment(a, root_T_a, a0, a1);
    detail::core_segment(b, root_T_b, b0, b1);
    detail::closest_segment_segment(a0, a1, b0, b1, x, y);
  }
  const double ra = detail::core_radius(a), rb = detail::core_radius(b);
  const Eigen::Vector3d between = y - x;
  const double core_distance = between.norm();
  if (!std::isfinite(core_distance - ra - rb)) {
    out.distance = std::numeric_limits<double>::quiet_NaN();
    return out;
  }
  if (!apart || core_distance <= 1e-12) {
    // The cores meet: the shapes overlap by at least their radii.
    out.distance = std::min(0.0, core_distance - ra - rb);
    out.point_a = x;
    out.point_b = y;
    return out;
  }
  const Eigen::Vector3d u = between / core_distance;
  out.normal = u;
  out.point_a = x + ra * u;
  out.point_b = y - rb * u;
  // The certificate: the gap between the supports along u (see the file
  // comment), never above the true distance.
  out.distance = std::min(core_distance - ra - rb,
                          -detail::support(b, root_T_b, -u) - detail::support(a, root_T_a, u));
  return out;
}

}  // namespace duet
