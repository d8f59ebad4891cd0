#pragma once
/// @file
/// Self-collision as a penalty and as a guarantee on the joint velocities of
/// both arms (14 joints, left then right).
///
/// Penalty: for each pair closer than the influence distance di, a velocity
/// damper (Faverjon and Tournassoud) bounds the approach speed along the
/// normal, ḋ ≥ −ξ·(d − ds)/(di − ds), so the arms slow down smoothly and
/// stop at ds. The command is moved as little as possible to meet every row
/// (a least-squares projection, solved by Hildreth's method), so a motion
/// that meets them, such as one moving apart, is not touched.
///
/// Guarantee: on top, no pair's distance predicted one tick ahead goes below
/// ds_min; if one would, the whole command is scaled down (direction kept),
/// and the result names the pair that limited it. A collision, or a failed
/// distance query, stops both arms.

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

#include <duet/collision/collision_data.hpp>
#include <duet/collision/collision_model.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/dual_arm.hpp>

namespace duet {

struct SelfCollisionConfig {
  double influence_distance = 0.12;  ///< di [m]: rows for pairs closer than this
  double stop_distance = 0.03;       ///< ds [m]: the damper stops the approach here
  double damper_gain = 0.5;          ///< ξ [m/s]: allowed approach speed at di
  double minimum_distance = 0.015;   ///< ds_min [m]: never predicted below this
  int sweeps = 30;                   ///< Hildreth sweeps over the rows
};

/// Which arms the damper may slow down. The other arm's velocities still
/// count in every row (it may be moving on its own) but are never changed.
enum class DampedArms { both, left, right };

struct SelfCollisionResult {
  int rows = 0;              ///< pairs that got a damper row
  double scale = 1.0;        ///< the guarantee's factor on the command, in [0, 1]
  int limiting_pair = -1;    ///< the model pair that set the scale (for haptics and logs)
  bool collision = false;    ///< a pair collides or a query failed: the command is zero
};

/// The damper and the guarantee for a dual-arm model. Holds its rows, so
/// `apply` allocates nothing; one per controller.
template <int N>
class SelfCollisionDamper {
 public:
  using Command = Eigen::Matrix<double, (N == Eigen::Dynamic ? Eigen::Dynamic : 2 * N), 1>;

  SelfCollisionDamper(const CollisionModel& model, int dofs_per_arm, SelfCollisionConfig config = {})
      : config_(config),
        dofs_(dofs_per_arm),
        rows_(static_cast<Eigen::Index>(model.pairs().size()), 2 * dofs_per_arm),
        bounds_(static_cast<Eigen::Index>(model.pairs().size())),
        multipliers_(static_cast<Eigen::Index>(model.pairs().size())),
        pair_of_row_(static_cast<Eigen::Index>(model.pairs().size())) {}

  /// Damps qd [rad/s] (left arm's joints, then the right's) in place, from
  /// the distances of the last `compute_distances` at these link frames and
  /// for a control period of dt [s]. With `damped` = left or right, only that
  /// arm's velocities change; the other's are taken as they are.
  template <class Q>
  SelfCollisionResult apply(const CollisionModel& model, const CollisionData& data, const DualArmModel<N>& robot,
                            const KinematicsData<N>& left, const KinematicsData<N>& right,
                            Eigen::MatrixBase<Q>& qd, double dt, DampedArms damped = DampedArms::both) noexcept {
    SelfCollisionResult result;  // the closest pair is in data.closest_pair
    if (data.colliding_pairs > 0 || !qd.allFinite()) {
      qd.setZero();
      result.collision = true;
      result.scale = 0.0;
      return result;
    }
    // One row per pair inside di: n·(J_b(p_b) − J_a(p_a))·q̇ ≥ −ξ·(d − ds)/(di − ds).
    const double di = config_.influence_distance, ds = config_.stop_distance;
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
      bounds_[n_rows] = -config_.damper_gain * (pd.distance - ds) / (di - ds);
      pair_of_row_[n_rows] = static_cast<int>(p);
      ++n_rows;
    }
    result.rows = n_rows;

    // Hildreth: the projection of qd onto {A q̇ ≥ b}, row by row, with
    // non-negative multipliers; rows already met are never touched. Only the
    // damped arms' columns move, so the projection uses their part of a row.
    const int first = damped == DampedArms::right ? dofs_ : 0;
    const int count = damped == DampedArms::both ? 2 * dofs_ : dofs_;
    multipliers_.head(n_rows).setZero();
    for (int sweep = 0; sweep < config_.sweeps && n_rows > 0; ++sweep) {
      double largest_change = 0.0;
      for (int k = 0; k < n_rows; ++k) {
        const auto damped_part = rows_.row(k).segment(first, count);
        const double norm2 = damped_part.squaredNorm();
        if (norm2 < 1e-18) continue;  // a pair these joints cannot move apart or together
        const double updated = std::max(0.0, multipliers_[k] + (bounds_[k] - rows_.row(k).dot(qd)) / norm2);
        const double change = updated - multipliers_[k];
        if (change != 0.0) {
          qd.segment(first, count) += change * damped_part.transpose();
          multipliers_[k] = updated;
          largest_change = std::max(largest_change, std::abs(change) * norm2);
        }
      }
      if (largest_change < 1e-12) break;
    }

    // The guarantee, linearised over one tick: d + dt·(ḋ_fixed + s·ḋ_damped)
    // ≥ ds_min, where only the damped arms' part is scaled by s.
    for (int k = 0; k < n_rows; ++k) {
      const double rate_damped = rows_.row(k).segment(first, count).dot(qd.segment(first, count));
      const double rate_fixed = rows_.row(k).dot(qd) - rate_damped;
      if (rate_damped >= 0.0) continue;
      const double d = data.pairs[static_cast<std::size_t>(pair_of_row_[k])].distance;
      const double s = std::clamp((d - config_.minimum_distance + dt * rate_fixed) / (-rate_damped * dt), 0.0, 1.0);
      if (s < result.scale) {
        result.scale = s;
        result.limiting_pair = pair_of_row_[k];
      }
    }
    if (result.scale < 1.0) qd.segment(first, count) *= result.scale;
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

  SelfCollisionConfig config_;
  int dofs_;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rows_;
  Eigen::VectorXd bounds_, multipliers_;
  Eigen::VectorXi pair_of_row_;
};

}  // namespace duet
