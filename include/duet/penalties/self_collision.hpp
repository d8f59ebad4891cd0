#pragma once
/// @file
/// Self-collision as a penalty and as a guarantee on the joint velocities of
/// both arms (14 joints, left then right).
///
/// Penalty: for each pair closer than the influence distance di, a velocity
/// damper (Faverjon and Tournassoud) bounds the approach speed along the
/// normal, ḋ ≥ −ξ·(d − ds)/(di − ds), so the arms slow down smoothly and
/// stop at ds. The command is moved as little as possible to meet every row
/// and the joints' position limits for this tick (a least-squares
/// projection, solved by Hildreth's method), so a motion that meets them,
/// such as one moving apart, is not touched, and the projection never
/// pushes a joint past its limit.
///
/// Guarantee: on top, no pair's distance predicted one tick ahead (linearly,
/// from exact distances that are never over-estimated) goes below ds_min;
/// if one would, the damped arms' command is scaled down (direction kept),
/// and the result names the pair that limited it. Pairs without a row
/// (beyond di, or culled) are kept by a bound on how far each geometry can
/// sweep in the tick, on any path: so a large dt or a fast command cannot
/// jump a pair from beyond di to below ds_min. Where the damped arms
/// cannot keep it (the other arm approaches on its own), the result says so.
/// A collision, a failed distance query or an invalid input stops both arms.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <expected>
#include <string_view>

#include <Eigen/Core>

#include <duet/collision/collision_data.hpp>
#include <duet/collision/collision_model.hpp>
#include <duet/collision/shape_distance.hpp>
#include <duet/core/contract.hpp>
#include <duet/core/input_error.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/dual_arm.hpp>

namespace duet {

/// Validated by `SelfCollisionDamper::create`: 0 < ds_min < ds < di, all
/// finite; ξ finite and ≥ 0; sweeps ≥ 1.
struct SelfCollisionConfig {
  double influence_distance = 0.12;  ///< di [m]: rows for pairs closer than this; the culling distance too
  double stop_distance = 0.03;       ///< ds [m]: the damper stops the approach here
  double damper_gain = 0.5;          ///< ξ [m/s]: allowed approach speed at di
  double minimum_distance = 0.015;   ///< ds_min [m]: never predicted below this
  int sweeps = 30;                   ///< Hildreth sweeps over the rows and joint bounds
};

/// Which arms the damper may slow down. The other arm's velocities still
/// count in every row (it may be moving on its own) but are never changed.
enum class DampedArms { both, left, right };

enum class SelfCollisionStatus : std::uint8_t {
  ok,             ///< qd is damped (or untouched)
  collision,      ///< a pair collides or its query failed: qd is zero
  invalid_input,  ///< dt ≤ 0 or not finite, or a non-finite qd or joint position: qd is zero
};

constexpr std::string_view to_string(SelfCollisionStatus status) noexcept {
  switch (status) {
    case SelfCollisionStatus::ok: return "ok";
    case SelfCollisionStatus::collision: return "collision";
    case SelfCollisionStatus::invalid_input: return "invalid input";
  }
  return "unknown";
}

struct SelfCollisionResult {
  SelfCollisionStatus status = SelfCollisionStatus::ok;
  int rows = 0;              ///< pairs that got a damper row
  /// Rows whose pair the damped arms cannot move (zero Jacobian in their
  /// columns, e.g. the other arm against the torso): kept in the guarantee's
  /// check, counted here, never dropped silently.
  int unaffected_rows = 0;
  double scale = 1.0;        ///< the guarantee's factor on the damped arms' command, in [0, 1]
  int limiting_pair = -1;    ///< the model pair that set the scale (for haptics and logs)
  /// False when some pair is predicted below ds_min even with the damped
  /// arms stopped (the undamped arm drives it there): `unmet_pair` names it.
  bool guarantee_met = true;
  int unmet_pair = -1;
  int limited_joints = 0;    ///< damped joints held at a position-limit bound for this tick
  bool converged = true;     ///< the projection met its rows within the sweeps

  /// The command was zeroed: a stop, with `status` saying why.
  [[nodiscard]] bool stopped() const noexcept { return status != SelfCollisionStatus::ok; }
};

/// The damper and the guarantee for a dual-arm model. Holds its rows, so
/// `apply` allocates nothing; one per controller.
template <int N>
class SelfCollisionDamper {
 public:
  using Command = Eigen::Matrix<double, (N == Eigen::Dynamic ? Eigen::Dynamic : 2 * N), 1>;

  /// A damper for `model` with `dofs_per_arm` joints per arm, or the config
  /// field that is wrong (NaN, out of order, non-positive).
  static std::expected<SelfCollisionDamper, InputError> create(const CollisionModel& model, int dofs_per_arm,
                                                               const SelfCollisionConfig& config = {}) {
    const auto bad = [](InputErrorCode code, const char* what) { return std::unexpected(InputError{code, what}); };
    if (dofs_per_arm <= 0 || (N != Eigen::Dynamic && dofs_per_arm != N))
      return bad(InputErrorCode::wrong_size, "dofs_per_arm");
    const SelfCollisionConfig& c = config;
    if (!std::isfinite(c.influence_distance)) return bad(InputErrorCode::not_finite, "influence_distance");
    if (!std::isfinite(c.stop_distance)) return bad(InputErrorCode::not_finite, "stop_distance");
    if (!std::isfinite(c.minimum_distance)) return bad(InputErrorCode::not_finite, "minimum_distance");
    if (!std::isfinite(c.damper_gain)) return bad(InputErrorCode::not_finite, "damper_gain");
    if (!(c.minimum_distance > 0.0)) return bad(InputErrorCode::out_of_range, "minimum_distance");
    if (!(c.stop_distance > c.minimum_distance)) return bad(InputErrorCode::out_of_range, "stop_distance");
    if (!(c.influence_distance > c.stop_distance)) return bad(InputErrorCode::out_of_range, "influence_distance");
    if (!(c.damper_gain >= 0.0)) return bad(InputErrorCode::out_of_range, "damper_gain");
    if (c.sweeps < 1) return bad(InputErrorCode::out_of_range, "sweeps");
    return SelfCollisionDamper(model, dofs_per_arm, config);
  }

  /// The collision data to pass to `compute_distances` and `apply`: it culls
  /// at this damper's influence distance, the one source of it.
  [[nodiscard]] CollisionData make_data(const CollisionModel& model) const {
    return *CollisionData::create(model, config_.influence_distance);  // validated in create
  }

  /// Damps qd [rad/s] (left arm's joints, then the right's) in place, from
  /// the distances of the last `compute_distances` at these link frames and
  /// for a control period of dt [s]. With `damped` = left or right, only that
  /// arm's velocities change; the other's are taken as they are. The damped
  /// joints end where q + dt·q̇ stays inside their position limits (a joint
  /// already outside may only move back in). Aborts (DUET_EXPECTS) on sizes,
  /// or data built for another model or culled closer than di.
  template <class Q>
  [[nodiscard]] SelfCollisionResult apply(const CollisionModel& model, const CollisionData& data, const DualArmModel<N>& robot,
                            const KinematicsData<N>& left, const KinematicsData<N>& right,
                            Eigen::MatrixBase<Q>& qd, double dt, DampedArms damped = DampedArms::both) noexcept {
    DUET_EXPECTS(data.built_for(model) && rows_.rows() == static_cast<Eigen::Index>(model.pairs().size()),
                 "collision data and damper built for this model");
    DUET_EXPECTS(data.influence_distance() >= config_.influence_distance,
                 "the collision data culls at the damper's influence distance (use make_data)");
    DUET_EXPECTS(robot.left.dofs() == dofs_ && robot.right.dofs() == dofs_ && qd.size() == 2 * dofs_,
                 "qd has one entry per joint of both arms");
    DUET_EXPECTS(left.built_for(robot.left) && right.built_for(robot.right), "kinematics data built for each arm");
    SelfCollisionResult result;  // the closest pair is in data.closest_pair
    const auto stop = [&](SelfCollisionStatus why) {
      qd.setZero();
      result.status = why;
      result.scale = 0.0;
      return result;
    };
    if (!(std::isfinite(dt) && dt > 0.0) || !qd.allFinite() || !left.q.allFinite() || !right.q.allFinite())
      return stop(SelfCollisionStatus::invalid_input);
    if (data.colliding_pairs > 0) return stop(SelfCollisionStatus::collision);

    // One row per pair inside di: n·(J_b(p_b) − J_a(p_a))·q̇ ≥ −ξ·(d − ds)/(di − ds).
    const double di = config_.influence_distance, ds = config_.stop_distance;
    const int first = damped == DampedArms::right ? dofs_ : 0;
    const int count = damped == DampedArms::both ? 2 * dofs_ : dofs_;
    int n_rows = 0;
    const auto& pairs = model.pairs();
    for (std::size_t p = 0; p < pairs.size(); ++p) {
      const PairDistance& pd = data.pairs[p];
      if (pd.status != PairStatus::near || pd.distance >= di) continue;
      auto row = rows_.row(n_rows);
      row.setZero();
      add_point_row(model.geometries()[static_cast<std::size_t>(pairs[p].b)], robot, left, right, pd.point_b,
                    pd.normal, 1.0, row);
      add_point_row(model.geometries()[static_cast<std::size_t>(pairs[p].a)], robot, left, right, pd.point_a,
                    pd.normal, -1.0, row);
      row_bounds_[n_rows] = -config_.damper_gain * (pd.distance - ds) / (di - ds);
      pair_of_row_[n_rows] = static_cast<int>(p);
      result.unaffected_rows += row.segment(first, count).squaredNorm() < 1e-18;
      ++n_rows;
    }
    result.rows = n_rows;

    // Position limits for this tick, for the damped joints: q + dt·q̇ in
    // [q_min, q_max], and never further out for a joint already outside.
    for (int j = first; j < first + count; ++j) {
      const bool is_left = j < dofs_;
      const Chain<N>& chain = is_left ? robot.left : robot.right;
      const int i = is_left ? j : j - dofs_;
      const double q = is_left ? left.q[i] : right.q[i];
      qd_lower_[j] = std::min(0.0, (chain.q_min()[i] - q) / dt);
      qd_upper_[j] = std::max(0.0, (chain.q_max()[i] - q) / dt);
    }

    // Hildreth: the projection of qd onto {A q̇ ≥ b, lower ≤ q̇ ≤ upper}, one
    // constraint at a time, with non-negative multipliers (signed for a
    // joint's two bounds, which cannot both hold); constraints already met
    // are never touched. Only the damped arms' columns move, so the
    // projection uses their part of a row. Each sweep ends with the bounds,
    // so they hold exactly whenever the sweeps stop.
    multipliers_.head(n_rows).setZero();
    bound_multipliers_.setZero();
    result.converged = false;
    for (int sweep = 0; sweep < config_.sweeps; ++sweep) {
      double largest_change = 0.0;
      for (int k = 0; k < n_rows; ++k) {
        const auto damped_part = rows_.row(k).segment(first, count);
        const double norm2 = damped_part.squaredNorm();
        if (norm2 < 1e-18) continue;  // a pair these joints cannot move apart or together (counted above)
        const double updated = std::max(0.0, multipliers_[k] + (row_bounds_[k] - rows_.row(k).dot(qd)) / norm2);
        const double change = updated - multipliers_[k];
        if (change != 0.0) {
          qd.segment(first, count) += change * damped_part.transpose();
          multipliers_[k] = updated;
          largest_change = std::max(largest_change, std::abs(change) * norm2);
        }
      }
      for (int j = first; j < first + count; ++j) {
        const double unbounded = qd[j] - bound_multipliers_[j];  // qd without this joint's bound
        const double bounded = std::clamp(unbounded, qd_lower_[j], qd_upper_[j]);
        largest_change = std::max(largest_change, std::abs(bounded - qd[j]));
        bound_multipliers_[j] = bounded - unbounded;
        qd[j] = bounded;
      }
      if (largest_change < 1e-12) {
        result.converged = true;
        break;
      }
    }
    for (int j = first; j < first + count; ++j) result.limited_joints += bound_multipliers_[j] != 0.0;

    // The guarantee: no pair's gap along its normal n predicted below ds_min
    // after this tick (q + dt·q̇), where only the damped arms' part of q̇ is
    // scaled by s ∈ [0, 1]. Scaling towards zero keeps the position bounds,
    // which contain zero. The prediction is a bound, not a linearisation at
    // the nearest points: a shape's reach along n is attained at an extreme
    // point of its core (a capsule's two ends, a box's corners), whose
    // motion is linear in s, plus a second-order term (see `for_each_bound`).
    const double ds_min = config_.minimum_distance;
    for (int k = 0; k < n_rows; ++k)
      for_each_bound(model, data, robot, left, right, qd, dt, first, count, pair_of_row_[k],
                     [&](double alpha, double beta) {
                       if (beta >= 0.0) return;
                       const double s = std::clamp((alpha - ds_min) / -beta, 0.0, 1.0);
                       if (s < result.scale) {
                         result.scale = s;
                         result.limiting_pair = pair_of_row_[k];
                       }
                     });
    // Pairs without a row (beyond di, or culled as far: both with a distance
    // lower bound d ≥ di) are kept by a sweep bound that holds on any path:
    // a point p of geometry g moves at |ṗ| ≤ Σ_i |q̇_i|·|p − o_i| over the
    // joints i that carry it, and |p − o_i| ≤ reach(g, i) at every
    // configuration of the tick (see `sweep`), so over the tick g moves by at
    // most F_g + s·D_g (its fixed and damped arms' parts), and the pair's
    // distance stays ≥ d − sweep_a − sweep_b.
    const auto& geometries = model.geometries();
    for (std::size_t g = 0; g < geometries.size(); ++g)
      sweep(geometries[g], data.root_T_shape[g], robot, left, right, qd, dt, first, count, sweep_fixed_[static_cast<Eigen::Index>(g)],
            sweep_damped_[static_cast<Eigen::Index>(g)]);
    const auto without_row = [&](const PairDistance& pd) {
      return pd.status == PairStatus::far || (pd.status == PairStatus::near && pd.distance >= di);
    };
    for (std::size_t p = 0; p < pairs.size(); ++p) {
      const PairDistance& pd = data.pairs[p];
      if (!without_row(pd)) continue;
      const auto a = static_cast<std::size_t>(pairs[p].a), b = static_cast<std::size_t>(pairs[p].b);
      const double room = pd.distance - ds_min - sweep_fixed_[static_cast<Eigen::Index>(a)] - sweep_fixed_[static_cast<Eigen::Index>(b)];
      const double damped_sweep = sweep_damped_[static_cast<Eigen::Index>(a)] + sweep_damped_[static_cast<Eigen::Index>(b)];
      if (damped_sweep <= room) continue;
      const double s = std::clamp(room / damped_sweep, 0.0, 1.0);
      if (s < result.scale) {
        result.scale = s;
        result.limiting_pair = static_cast<int>(p);
      }
    }
    for (std::size_t p = 0; p < pairs.size(); ++p) {
      const PairDistance& pd = data.pairs[p];
      if (!without_row(pd)) continue;
      const auto a = static_cast<std::size_t>(pairs[p].a), b = static_cast<std::size_t>(pairs[p].b);
      if (sweep_fixed_[static_cast<Eigen::Index>(a)] + sweep_fixed_[static_cast<Eigen::Index>(b)] + result.scale * (sweep_damped_[static_cast<Eigen::Index>(a)] + sweep_damped_[static_cast<Eigen::Index>(b)]) >
          pd.distance - ds_min + 1e-15) {  // rounding of s = room / sweep
        result.guarantee_met = false;
        result.unmet_pair = static_cast<int>(p);
      }
    }
    // What the damped arms cannot keep (the undamped arm's motion alone, or
    // every row at once), reported with the pair.
    for (int k = 0; k < n_rows; ++k)
      for_each_bound(model, data, robot, left, right, qd, dt, first, count, pair_of_row_[k],
                     [&](double alpha, double beta) {
                       if (alpha + beta * result.scale < ds_min - 1e-15) {
                         result.guarantee_met = false;
                         result.unmet_pair = pair_of_row_[k];
                       }
                     });
    if (result.scale < 1.0) qd.segment(first, count) *= result.scale;
    if (!qd.allFinite()) return stop(SelfCollisionStatus::invalid_input);
    return result;
  }

  [[nodiscard]] const SelfCollisionConfig& config() const noexcept { return config_; }

 private:
  /// Adds sign · nᵀ J(p) for a point p (root frame) on geometry g to the row.
  template <class Row>
  void add_point_row(const CollisionGeometry& g, const DualArmModel<N>& robot, const KinematicsData<N>& left,
                     const KinematicsData<N>& right, const Eigen::Vector3d& p, const Eigen::Vector3d& n,
                     double sign, Row& row) const noexcept {
    if (g.carrier == Carrier::root || g.joint < 0) return;  // does not move
    const bool is_left = g.carrier == Carrier::left;
    const Chain<N>& chain = is_left ? robot.left : robot.right;
    const KinematicsData<N>& kin = is_left ? left : right;
    const Eigen::Isometry3d& root_T_base = is_left ? robot.root_T_left_base : robot.root_T_right_base;
    const int offset = is_left ? 0 : dofs_;
    for (int i = 0; i <= g.joint; ++i) {
      const Eigen::Isometry3d& base_T_joint = kin.base_T_joint[static_cast<std::size_t>(i)];
      const Eigen::Vector3d z = root_T_base.linear() * base_T_joint.linear().col(2);
      const Eigen::Vector3d v = chain.joint(i).type == JointType::prismatic
                                    ? z
                                    : Eigen::Vector3d(z.cross(p - root_T_base * base_T_joint.translation()));
      row[offset + i] += sign * n.dot(v);
    }
  }

  /// How far any point of geometry g (root frame pose T) can move over the
  /// tick q → q + dt·s·q̇ on any path, split into the undamped joints' part
  /// `fixed` and the damped joints' part `damped` (to be scaled by s) [m]:
  /// dt·Σ_i |q̇_i|·w_i, with w_i = 1 for a prismatic joint and, for a
  /// revolute one, reach(g, i) ≥ |p − o_i|: g's extent from the origin of
  /// its own joint (rigid in that joint's frame, so the same at every q)
  /// plus the offsets between the joint origins up to it (fixed lengths;
  /// a prismatic joint adds its largest |q| over the tick).
  template <class Q>
  void sweep(const CollisionGeometry& g, const Eigen::Isometry3d& T, const DualArmModel<N>& robot,
             const KinematicsData<N>& left, const KinematicsData<N>& right, const Eigen::MatrixBase<Q>& qd,
             double dt, int first, int count, double& fixed, double& damped) const noexcept {
    fixed = damped = 0.0;
    if (g.carrier == Carrier::root || g.joint < 0) return;  // does not move
    const bool is_left = g.carrier == Carrier::left;
    const Chain<N>& chain = is_left ? robot.left : robot.right;
    const KinematicsData<N>& kin = is_left ? left : right;
    const Eigen::Isometry3d& root_T_base = is_left ? robot.root_T_left_base : robot.root_T_right_base;
    const int offset = is_left ? 0 : dofs_;
    const Eigen::Vector3d o = root_T_base * kin.base_T_joint[static_cast<std::size_t>(g.joint)].translation();
    Eigen::Vector3d points[8];
    int n_points = 1;
    const CollisionShape& shape = g.shape;
    if (shape.type == ShapeType::box) {
      const auto corners = detail::box_corners(T, shape.box_size / 2.0);
      for (int c = 0; c < 8; ++c) points[c] = corners[static_cast<std::size_t>(c)];
      n_points = 8;
    } else {
      detail::core_segment(shape, T, points[0], points[1]);
      n_points = shape.type == ShapeType::capsule ? 2 : 1;
    }
    double reach = 0.0;  // |p − o_i| ≤ reach for every point p of g, at every q
    for (int c = 0; c < n_points; ++c) reach = std::max(reach, (points[c] - o).norm());
    reach += detail::core_radius(shape);
    for (int i = g.joint; i >= 0; --i) {
      const int j = offset + i;
      const bool prismatic = chain.joint(i).type == JointType::prismatic;
      const double part = dt * std::abs(qd[j]) * (prismatic ? 1.0 : reach);
      (j >= first && j < first + count ? damped : fixed) += part;
      // From o_i to o_{i-1}: o_i − o_{i-1} = R_{i-1}·f_i (+ q_i·z_i if prismatic).
      if (i > 0) reach += chain.prev_T_joint(i).translation().norm();
      if (prismatic) {
        const double q = is_left ? left.q[i] : right.q[i];
        reach += std::max(std::abs(q), std::abs(q + dt * qd[j]));
      }
    }
  }

  /// The extreme points of a geometry's core along the normal, with the
  /// rates n·v at them split into the damped and the fixed part [m/s].
  struct Extremes {
    int count = 0;
    bool moves = false;
    double position[8] = {};  ///< n·c ± radius [m] (for a geometry that does not move: its support)
    double rate_damped[8] = {}, rate_fixed[8] = {};
    double second_order = 0.0;  ///< the tick's second-order reach [m], see `for_each_bound`
  };

  /// Fills `out` for geometry g (root frame pose T) along n: `sign` = +1
  /// for the side whose reach along n counts (a), −1 for the other (b).
  template <class Q>
  void extremes(const CollisionGeometry& g, const Eigen::Isometry3d& T, const Eigen::Vector3d& n, double sign,
                const DualArmModel<N>& robot, const KinematicsData<N>& left, const KinematicsData<N>& right,
                const Eigen::MatrixBase<Q>& qd, double dt, int first, int count, Extremes& out) noexcept {
    const CollisionShape& shape = g.shape;
    out.moves = g.carrier != Carrier::root && g.joint >= 0;
    if (!out.moves) {
      out.count = 1;
      out.position[0] = sign > 0 ? detail::support(shape, T, n) : -detail::support(shape, T, -n);
      out.rate_damped[0] = out.rate_fixed[0] = 0.0;
      out.second_order = 0.0;
      return;
    }
    Eigen::Vector3d points[8];
    const double radius = detail::core_radius(shape);
    if (shape.type == ShapeType::box) {
      const auto corners = detail::box_corners(T, shape.box_size / 2.0);
      for (int c = 0; c < 8; ++c) points[c] = corners[static_cast<std::size_t>(c)];
      out.count = 8;
    } else {
      detail::core_segment(shape, T, points[0], points[1]);
      out.count = shape.type == ShapeType::capsule ? 2 : 1;
    }
    // Second order: under constant q̇ a point x of the body accelerates by at
    // most 3·W²·R, W = Σ|q̇_i| over the joints that move it and R its largest
    // distance to their origins (from v = Σ q̇_i z_i × (x − o_i)), R growing
    // by at most W·R·dt over the tick; the radius adds r·W²/2·dt² as the
    // body turns under n.
    const bool is_left = g.carrier == Carrier::left;
    const KinematicsData<N>& kin = is_left ? left : right;
    const Eigen::Isometry3d& root_T_base = is_left ? robot.root_T_left_base : robot.root_T_right_base;
    const int offset = is_left ? 0 : dofs_;
    double W = 0.0, R = 0.0;
    for (int i = 0; i <= g.joint; ++i) {
      W += std::abs(qd[offset + i]);
      const Eigen::Vector3d o = root_T_base * kin.base_T_joint[static_cast<std::size_t>(i)].translation();
      for (int c = 0; c < out.count; ++c) R = std::max(R, (points[c] - o).norm());
    }
    R += radius;
    // dR/dt ≤ W·R, so over the tick R grows by at most e^{W·dt} (not 1 + W·dt).
    const double grown = std::exp(dt * W);
    out.second_order = 0.5 * dt * dt * (3.0 * W * W * R * grown * grown + radius * W * W);
    for (int c = 0; c < out.count; ++c) {
      point_row_.setZero();
      add_point_row(g, robot, left, right, points[c], n, 1.0, point_row_);
      const double damped_rate = point_row_.segment(first, count).dot(qd.segment(first, count));
      out.rate_damped[c] = damped_rate;
      out.rate_fixed[c] = point_row_.dot(qd) - damped_rate;
      out.position[c] = n.dot(points[c]) + sign * radius;
    }
  }

  /// Calls f(α, β) for every pair of extreme points of model pair p, where
  /// the gap after the tick is at least α + β·s: the bound is
  ///   min_b (n·c_b − r_b + dt·n·v(c_b)) − max_a (n·c_a + r_a + dt·n·v(c_a)) − second order,
  /// exact in the points' first-order motion (the reach of a core along a
  /// direction is a maximum over its extreme points) and conservative in
  /// the rest; the second-order term uses the unscaled q̇, an upper bound.
  template <class Q, class F>
  void for_each_bound(const CollisionModel& model, const CollisionData& data, const DualArmModel<N>& robot,
                      const KinematicsData<N>& left, const KinematicsData<N>& right, const Eigen::MatrixBase<Q>& qd,
                      double dt, int first, int count, int p, const F& f) noexcept {
    const CollisionPair& pair = model.pairs()[static_cast<std::size_t>(p)];
    const PairDistance& pd = data.pairs[static_cast<std::size_t>(p)];
    const auto a = static_cast<std::size_t>(pair.a), b = static_cast<std::size_t>(pair.b);
    extremes(model.geometries()[a], data.root_T_shape[a], pd.normal, 1.0, robot, left, right, qd, dt, first, count,
             extremes_a_);
    extremes(model.geometries()[b], data.root_T_shape[b], pd.normal, -1.0, robot, left, right, qd, dt, first, count,
             extremes_b_);
    const double second_order = extremes_a_.second_order + extremes_b_.second_order;
    for (int ia = 0; ia < extremes_a_.count; ++ia)
      for (int ib = 0; ib < extremes_b_.count; ++ib) {
        const double alpha = extremes_b_.position[ib] - extremes_a_.position[ia] +
                             dt * (extremes_b_.rate_fixed[ib] - extremes_a_.rate_fixed[ia]) - second_order;
        const double beta = dt * (extremes_b_.rate_damped[ib] - extremes_a_.rate_damped[ia]);
        f(alpha, beta);
      }
  }

  SelfCollisionDamper(const CollisionModel& model, int dofs_per_arm, const SelfCollisionConfig& config)
      : config_(config),
        dofs_(dofs_per_arm),
        rows_(static_cast<Eigen::Index>(model.pairs().size()), 2 * dofs_per_arm),
        row_bounds_(static_cast<Eigen::Index>(model.pairs().size())),
        multipliers_(static_cast<Eigen::Index>(model.pairs().size())),
        qd_lower_(2 * dofs_per_arm),
        qd_upper_(2 * dofs_per_arm),
        bound_multipliers_(2 * dofs_per_arm),
        point_row_(2 * dofs_per_arm),
        sweep_fixed_(static_cast<Eigen::Index>(model.geometries().size())),
        sweep_damped_(static_cast<Eigen::Index>(model.geometries().size())),
        pair_of_row_(static_cast<Eigen::Index>(model.pairs().size())) {}

  SelfCollisionConfig config_;
  int dofs_;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rows_;
  Eigen::VectorXd row_bounds_, multipliers_;
  Eigen::VectorXd qd_lower_, qd_upper_, bound_multipliers_;  ///< per joint of both arms [rad/s]
  Eigen::RowVectorXd point_row_;  ///< scratch: nᵀ J at one point (dim 2N)
  Eigen::VectorXd sweep_fixed_, sweep_damped_;  ///< per geometry: the tick's sweep bound [m], see `sweep`
  Extremes extremes_a_, extremes_b_;
  Eigen::VectorXi pair_of_row_;
};

}  // namespace duet
