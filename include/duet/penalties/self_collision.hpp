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
#include <limits>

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

struct SelfCollisionResult {
  int rows = 0;              ///< pairs that got a damper row
  double scale = 1.0;        ///< the guarantee's factor on the command, in [0, 1]
  int limiting_pair = -1;    ///< the model pair that set the scale (for haptics and logs)
  bool collision = false;    ///< a pair collides or a query failed: the command is zero
  double closest_distance = std::numeric_limits<double>::infinity();  ///< [m]
  int closest_pair = -1;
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
        rates_(static_cast<Eigen::Index>(model.pairs().size())),
        multipliers_(static_cast<Eigen::Index>(model.pairs().size())),
        pair_of_row_(static_cast<Eigen::Index>(model.pairs().size())) {}

  /// Damps qd [rad/s] (left arm's joints, then the right's) in place, from
  /// the distances of the last `compute_distances` at these link frames and
  /// for a control period of dt [s]. To move one arm only, pass the other's
  /// velocities as zero: its columns still count (as not moving).
  template <class Q>
  SelfCollisionResult apply(const CollisionModel& model, const CollisionData& data, const DualArmModel<N>& robot,
                            const KinematicsData<N>& left, const KinematicsData<N>& right,
                            Eigen::MatrixBase<Q>& qd, double dt) noexcept {
    SelfCollisionResult result;
    result.closest_pair = data.closest_pair;
    if (data.closest_pair >= 0) result.closest_distance = data.pairs[static_cast<std::size_t>(data.closest_pair)].distance;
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
    // non-negative multipliers; rows already met are never touched.
    multipliers_.head(n_rows).setZero();
    for (int sweep = 0; sweep < config_.sweeps && n_rows > 0; ++sweep) {
      double largest_change = 0.0;
      for (int k = 0; k < n_rows; ++k) {
        const double norm2 = rows_.row(k).squaredNorm();
        if (norm2 < 1e-18) continue;  // a pair the joints cannot move apart or together
        const double updated = std::max(0.0, multipliers_[k] + (bounds_[k] - rows_.row(k).dot(qd)) / norm2);
        const double change = updated - multipliers_[k];
        if (change != 0.0) {
          qd += change * rows_.row(k).transpose();
          multipliers_[k] = updated;
          largest_change = std::max(largest_change, std::abs(change) * norm2);
        }
      }
      if (largest_change < 1e-12) break;
    }

    // The guarantee, linearised over one tick: d + s·dt·ḋ ≥ ds_min.
    for (int k = 0; k < n_rows; ++k) {
      const double rate = rows_.row(k).dot(qd);
      if (rate >= 0.0) continue;
      const double d = data.pairs[static_cast<std::size_t>(pair_of_row_[k])].distance;
      const double s = std::clamp((d - config_.minimum_distance) / (-rate * dt), 0.0, 1.0);
      if (s < result.scale) {
        result.scale = s;
        result.limiting_pair = pair_of_row_[k];
      }
    }
    if (result.scale < 1.0) qd *= result.scale;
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
  Eigen::VectorXd bounds_, rates_, multipliers_;
  Eigen::VectorXi pair_of_row_;
};

}  // namespace duet
