#pragma once
// Closed-form distances between segments and points: the oracle for FCL's
// capsule–capsule and capsule–sphere distances.

#include <algorithm>

#include <Eigen/Core>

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

}  // namespace duet::test
