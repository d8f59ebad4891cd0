#pragma once
/// @file
/// How samples of a type are checked and interpolated, for TimestampBuffer.
/// Specialise `duet::Interpolation<T>` for a type of your own.

#include <cmath>
#include <concepts>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/spatial/validation.hpp>

namespace duet {

/// Primary template: no interpolation known for T.
template <class T>
struct Interpolation;

/// A sample type the buffer can hold:
///   - `valid(x)` rejects samples that must never enter (NaN, a non-unit
///     quaternion): a bad sample is refused at insert, not found at lookup;
///   - `interpolate(a, b, s)` for s in [0, 1] gives a at 0 and b at 1.
/// Both are noexcept, since lookups run in the control tick.
template <class T>
concept Interpolable = std::default_initializable<T> && std::copyable<T> &&
                       requires(const T& a, const T& b, double s) {
                         { Interpolation<T>::valid(a) } noexcept -> std::convertible_to<bool>;
                         { Interpolation<T>::interpolate(a, b, s) } noexcept -> std::convertible_to<T>;
                       };

template <>
struct Interpolation<double> {
  static bool valid(double x) noexcept { return std::isfinite(x); }
  static double interpolate(double a, double b, double s) noexcept { return a + s * (b - a); }
};

/// Fixed-size Eigen vectors (joint states, positions): linear.
template <int Rows>
struct Interpolation<Eigen::Matrix<double, Rows, 1>> {
  static_assert(Rows != Eigen::Dynamic, "TimestampBuffer holds fixed-size vectors: a dynamic one would allocate");
  using V = Eigen::Matrix<double, Rows, 1>;
  static bool valid(const V& x) noexcept { return x.allFinite(); }
  static V interpolate(const V& a, const V& b, double s) noexcept { return a + s * (b - a); }
};

/// Rotations: slerp; only finite unit quaternions enter.
template <>
struct Interpolation<Eigen::Quaterniond> {
  static bool valid(const Eigen::Quaterniond& x) noexcept {
    return x.coeffs().allFinite() && std::abs(x.squaredNorm() - 1.0) < 2.0 * rotation_tolerance;
  }
  /// Slerp of the normalised ends, normalised again: the inputs are unit
  /// only to the tolerance, and the result must pass `valid` (and give an
  /// orthonormal matrix) whatever s.
  static Eigen::Quaterniond interpolate(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b,
                                        double s) noexcept {
    return a.normalized().slerp(s, b.normalized()).normalized();
  }
};

/// Poses: linear in translation, slerp in rotation. The rotation is rebuilt
/// from normalised quaternions, so an interpolated pose is orthonormal to
/// rounding and passes `valid` even when the ends were sheared up to the
/// tolerance.
template <>
struct Interpolation<Eigen::Isometry3d> {
  static bool valid(const Eigen::Isometry3d& x) noexcept { return validate_pose(x, "sample").has_value(); }
  static Eigen::Isometry3d interpolate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b,
                                       double s) noexcept {
    Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
    out.translation() = a.translation() + s * (b.translation() - a.translation());
    const Eigen::Quaterniond qa = Eigen::Quaterniond(Eigen::Matrix3d(a.linear())).normalized();
    const Eigen::Quaterniond qb = Eigen::Quaterniond(Eigen::Matrix3d(b.linear())).normalized();
    out.linear() = qa.slerp(s, qb).normalized().toRotationMatrix();
    return out;
  }
};

}  // namespace duet
