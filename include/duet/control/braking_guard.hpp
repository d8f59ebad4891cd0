#pragma once
/// @file
/// The collision guarantee for the command actually sent, after the
/// jerk-limited limiter: "the arms can always still stop in time".
///
/// The damper's guarantee holds for the command it outputs, but the limiter
/// after it may lag behind a command that was scaled down, so the arms may
/// still be moving when the damper wanted them stopped. The guard closes
/// that gap with an invariant on the state the limiter leaves:
///
///   I(s): for every pair p,  d_p(q) − Σ_j T_j(s) · R_pj  ≥  ds_min
///
/// where T_j(s) bounds the path length joint j still travels if the limiter
/// brakes from s as fast as its limits allow (`stop_travel`), and R_pj
/// bounds how far a point of one geometry moves relative to the other per
/// unit of joint j's travel, on any path (`reach`, configuration-
/// independent). A point p moves at |ṗ| ≤ Σ_j |q̇_j|·|p − o_j| and
/// |p − o_j| ≤ R; integrating along the stop, the pair's distance falls by
/// at most Σ_j T_j·R_pj. Two geometries of one arm move only relative to
/// each other through the joints between them: the joints that carry both
/// turn them as one rigid body and count zero.
///
/// Each tick the controller asks the guard whether the limiter's candidate
/// keeps I at the next state, bounding d_p(q_next) from the distances at q
/// by the tick's own travel dt·|q̇_j|. If it does not, the arm brakes
/// instead. By induction the distance of every pair stays ≥ ds_min on the
/// path actually commanded: either I holds at the state reached, or the arms
/// are on the braking path from the last state where it held, whose whole
/// travel that state's check already covered. The bound is coarse (not
/// directional), so near an obstacle the arms must slow down to move, which
/// the damper's rows make them do before the guard has to step in.
///
/// Limitation: from a state already inside ds_min plus its stopping
/// distance (a start next to the table), every motion is refused until the
/// arm is moved apart by other means.

#include <algorithm>
#include <cmath>
#include <expected>
#include <limits>
#include <span>
#include <vector>

#include <Eigen/Core>

#include <duet/collision/collision_data.hpp>
#include <duet/collision/collision_model.hpp>
#include <duet/collision/shape_distance.hpp>
#include <duet/control/penalty.hpp>
#include <duet/core/contract.hpp>
#include <duet/core/input_error.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/model/dual_arm.hpp>
#include <duet/safety/rate_limiter.hpp>

namespace duet {

/// A bound on the path length [rad or m] a joint still travels when the
/// limiter brakes it from velocity v [/s] and acceleration a [/s²] with
/// limits A, J at period dt [s]. `brake_travel` gives how far the best
/// continuous jerk-limited stop goes each way; a stop that has to turn its
/// acceleration around overshoots rest and comes back (out the first way,
/// back past the start by the second). The limiter's ticked brake is not
/// that optimum: over 30 000 random reachable states it travelled up to
/// 1.7 times it (plus the ticks' own round-off), so the bound takes twice
/// the optimum plus two ticks at the start speed. Measured, not derived:
/// `test_braking_guard` checks it against the limiter's real brake.
inline double stop_travel(double v, double a, double A, double J, double dt) noexcept {
  const bool forward_first = v > 0.0 || (v == 0.0 && a > 0.0);
  const double ahead = detail::brake_travel(v, a, A, J), behind = detail::brake_travel(-v, -a, A, J);
  const double first = forward_first ? ahead : behind, second = forward_first ? behind : ahead;
  const double optimum = second > 0.0 ? 2.0 * first + second : first;
  return 2.0 * optimum + 2.0 * std::abs(v) * dt + (std::abs(a) + A) * dt * dt + J * dt * dt * dt;
}

struct GuardVerdict {
  bool safe = true;
  int pair = -1;        ///< the pair with the smallest margin
  double margin = std::numeric_limits<double>::infinity();  ///< its bound minus ds_min [m]
};

template <int N>
class BrakingGuard {
 public:
  using Travel = DualCommand<N>;

  /// A guard for `model` on `robot` keeping every pair at `minimum_distance`
  /// [m] (finite, > 0). Prismatic arm joints are refused: their reach
  /// depends on the configuration.
  static std::expected<BrakingGuard, InputError> create(const DualArmModel<N>& robot, const CollisionModel& model,
                                                        double minimum_distance) {
    if (!std::isfinite(minimum_distance)) return std::unexpected(InputError{InputErrorCode::not_finite, "minimum_distance"});
    if (!(minimum_distance > 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, "minimum_distance"});
    const int n = robot.left.dofs();
    if (robot.right.dofs() != n) return std::unexpected(InputError{InputErrorCode::wrong_size, "right arm"});
    for (const Chain<N>* chain : {&robot.left, &robot.right})
      for (int i = 0; i < n; ++i)
        if (chain->joint(i).type == JointType::prismatic)
          return std::unexpected(InputError{InputErrorCode::out_of_range, "prismatic joint", i});
    BrakingGuard guard;
    guard.minimum_distance_ = minimum_distance;
    guard.dofs_ = n;
    guard.reach_.setZero(static_cast<Eigen::Index>(model.pairs().size()), 2 * n);
    const auto geometry_reach = reach_of_geometries(robot, model);
    for (std::size_t p = 0; p < model.pairs().size(); ++p) {
      const auto& pair = model.pairs()[p];
      const CollisionGeometry& a = model.geometries()[static_cast<std::size_t>(pair.a)];
      const CollisionGeometry& b = model.geometries()[static_cast<std::size_t>(pair.b)];
      auto row = guard.reach_.row(static_cast<Eigen::Index>(p));
      if (a.carrier == b.carrier && a.carrier != Carrier::root && a.joint >= 0 && b.joint >= 0) {
        // One arm: the joints up to the nearer geometry's carry both rigidly
        // and keep their distance; each later joint moves only the farther
        // one relative to the nearer.
        const bool b_farther = b.joint > a.joint;
        row = geometry_reach.row(b_farther ? pair.b : pair.a);
        const int first = (a.carrier == Carrier::left ? 0 : n);
        row.segment(first, std::min(a.joint, b.joint) + 1).setZero();
      } else {
        row = geometry_reach.row(pair.a) + geometry_reach.row(pair.b);
      }
    }
    guard.margins_.resize(static_cast<Eigen::Index>(model.pairs().size()));
    guard.failed_.assign(model.pairs().size(), -1);
    return guard;
  }

  /// Whether the state reached after this tick keeps the invariant: the
  /// distances of the last `compute_distances` (at the tick's start), and
  /// each joint's travel (dim 2N, left then right) from there: this tick's
  /// dt·|q̇| plus the stop's `stop_travel` from the next state.
  [[nodiscard]] GuardVerdict check(const CollisionData& data, const Travel& travel) noexcept {
    DUET_EXPECTS(travel.size() == 2 * dofs_ && data.pairs.size() == static_cast<std::size_t>(reach_.rows()),
                 "travel per joint of both arms; distances of this guard's model");
    GuardVerdict verdict;
    failed_count_ = 0;
    margins_.noalias() = reach_ * travel;
    for (Eigen::Index p = 0; p < reach_.rows(); ++p) {
      const double margin = margin_of(data.pairs[static_cast<std::size_t>(p)], margins_[p]);
      if (!(margin >= 0.0)) failed_[static_cast<std::size_t>(failed_count_++)] = static_cast<int>(p);
      if (!(margin >= verdict.margin)) {  // NaN-safe: a NaN margin is the worst
        verdict.margin = std::isnan(margin) ? -std::numeric_limits<double>::infinity() : margin;
        verdict.pair = static_cast<int>(p);
      }
    }
    verdict.safe = verdict.margin >= 0.0;
    return verdict;
  }

  /// The pairs that the last full `check` found unsafe, in pair order.
  [[nodiscard]] std::span<const int> failed_pairs() const noexcept {
    return {failed_.data(), static_cast<std::size_t>(failed_count_)};
  }

  /// `check` on some pairs only (indices into the model's pairs): for a
  /// caller that knows the others pass, such as one that only lowered the
  /// travel since a full check (a pair's margin falls as its travel grows).
  [[nodiscard]] GuardVerdict check(const CollisionData& data, const Travel& travel,
                                   std::span<const int> pairs) const noexcept {
    DUET_EXPECTS(travel.size() == 2 * dofs_ && data.pairs.size() == static_cast<std::size_t>(reach_.rows()),
                 "travel per joint of both arms; distances of this guard's model");
    GuardVerdict verdict;
    for (const int p : pairs) {
      DUET_EXPECTS(p >= 0 && p < reach_.rows(), "a pair of this guard's model");
      const double margin = margin_of(data.pairs[static_cast<std::size_t>(p)], reach_.row(p).dot(travel));
      if (!(margin >= verdict.margin)) {
        verdict.margin = std::isnan(margin) ? -std::numeric_limits<double>::infinity() : margin;
        verdict.pair = p;
      }
    }
    verdict.safe = verdict.margin >= 0.0;
    return verdict;
  }

  /// R (pairs × 2N) [m per rad]: how far any point of one geometry of a
  /// pair moves relative to the other per radian of each joint, on any path
  /// (so the pair's distance changes no faster).
  [[nodiscard]] const Eigen::MatrixXd& reach() const noexcept { return reach_; }
  [[nodiscard]] double minimum_distance() const noexcept { return minimum_distance_; }

 private:
  BrakingGuard() = default;

  /// Per geometry (rows) and joint of both arms (columns): a bound on
  /// |p − o_j| for every point p of the geometry, at every configuration.
  /// For the joint that carries it, |p − o| is constant (the body turns
  /// about an axis through o); each earlier joint adds the fixed offset
  /// between consecutive joint origins (triangle inequality).
  static Eigen::MatrixXd reach_of_geometries(const DualArmModel<N>& robot, const CollisionModel& model) {
    const int n = robot.left.dofs();
    Eigen::MatrixXd out = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(model.geometries().size()), 2 * n);
    KinematicsData<N> left(robot.left), right(robot.right);
    const typename Chain<N>::JointVector zero = Chain<N>::JointVector::Zero(n);
    forward_kinematics(robot.left, left, zero);
    update_link_frames(robot.left, left);
    forward_kinematics(robot.right, right, zero);
    update_link_frames(robot.right, right);
    for (std::size_t g = 0; g < model.geometries().size(); ++g) {
      const CollisionGeometry& geometry = model.geometries()[g];
      if (geometry.carrier == Carrier::root || geometry.joint < 0) continue;
      const bool is_left = geometry.carrier == Carrier::left;
      const Chain<N>& chain = is_left ? robot.left : robot.right;
      const KinematicsData<N>& kin = is_left ? left : right;
      const Eigen::Isometry3d base_T_shape =
          kin.base_T_link[static_cast<std::size_t>(geometry.body)] * geometry.link_T_shape;
      const Eigen::Vector3d o = kin.base_T_joint[static_cast<std::size_t>(geometry.joint)].translation();
      // The core's points suffice: a pair's distance is the distance of the
      // cores minus the radii, so it changes no more than the cores move.
      double reach = farthest_core_point(geometry.shape, base_T_shape, o);
      for (int i = geometry.joint; i >= 0; --i) {
        out(static_cast<Eigen::Index>(g), (is_left ? 0 : n) + i) = reach;
        if (i > 0) reach += chain.prev_T_joint(i).translation().norm();
      }
    }
    return out;
  }

  /// The farthest point of a shape's core (a sphere's centre, a capsule's
  /// segment, a box's corners) from o [m].
  static double farthest_core_point(const CollisionShape& shape, const Eigen::Isometry3d& T, const Eigen::Vector3d& o) {
    double farthest = 0.0;
    if (shape.type == ShapeType::box) {
      for (const auto& corner : detail::box_corners(T, shape.box_size / 2.0))
        farthest = std::max(farthest, (corner - o).norm());
      return farthest;
    }
    Eigen::Vector3d p0, p1;
    detail::core_segment(shape, T, p0, p1);
    return std::max((p0 - o).norm(), (p1 - o).norm());
  }

  /// A pair's distance less its travel bound and ds_min [m]; a colliding
  /// pair or a failed query has distance ≤ 0 (or −inf): unsafe.
  double margin_of(const PairDistance& pd, double travel_bound) const noexcept {
    return (pd.collides() ? -std::numeric_limits<double>::infinity() : pd.distance) - travel_bound -
           minimum_distance_;
  }

  Eigen::MatrixXd reach_;
  Eigen::VectorXd margins_;
  std::vector<int> failed_;  ///< the first failed_count_ entries: the last full check's unsafe pairs
  int failed_count_ = 0;
  double minimum_distance_ = 0.015;
  int dofs_ = 0;
};

}  // namespace duet
