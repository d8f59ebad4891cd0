#pragma once
/// @file
/// The output monitor: the last check of the final joint-velocity command of
/// both arms before it goes to the driver, written apart from the stages it
/// checks (the rate limiter, the collision damper, the braking guard) and
/// from the rules of physics alone, in plain code. A violation never reaches
/// the driver: `check` reports the first one and the controller stops.
///
/// Motion model (the monitor's own state): each tick holds the command qd
/// for one period dt, so q ← q + dt·qd, and the acceleration of the tick is
/// a = (qd − qd_prev)/dt, its jerk (a − a_prev)/dt.
///
/// Rules, per joint i of each arm (tolerances from the config):
/// - velocity |qd_i| ≤ v_max_i·(1 + rel), acceleration |a_i| ≤ A_i·(1 + rel),
///   jerk |a_i − a_prev_i|/dt ≤ J_i·(1 + rel);
/// - position reserve: after this tick, at q_next = q + dt·qd, even the
///   fastest stop the acceleration limit allows (jerk ignored, so a lower
///   bound on any real stop) ends inside [q_min − abs, q_max + abs]. In this
///   motion model the fastest stop lowers the speed v by A·dt per tick, so it
///   still covers dt·Σ_{k≥1} max(0, v − k·A·dt) = dt·(K·v − A·dt·K(K+1)/2),
///   K = ⌊v/(A·dt)⌋, with A·(1 + rel), the most the acceleration check lets
///   through: about v·dt/2 less than the continuous v²/(2A), which is not a
///   lower bound here and would accuse a limiter that stops exactly.
///   Only the side the joint moves towards is checked, so a joint outside its
///   limits may stay or move back in but not further out; continuous joints
///   (infinite limits) pass;
/// - tool speed (when on): the twist J(q)·qd of each tool has |v| ≤
///   max_linear·(1 + rel) and |ω| ≤ max_angular·(1 + rel);
/// - distance: at q_next, every pair of the collision model, no culling,
///   has the exact shape distance ≥ minimum_distance − abs.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <limits>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/collision/collision_model.hpp>
#include <duet/collision/shape_distance.hpp>
#include <duet/core/contract.hpp>
#include <duet/core/input_error.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/chain.hpp>
#include <duet/model/dual_arm.hpp>
#include <duet/safety/rate_limiter.hpp>

namespace duet {

enum class MonitorViolation : std::uint8_t {
  none,
  not_finite,        ///< a NaN or infinite command entry (or a state never set by `reset`)
  velocity,          ///< [rad/s or m/s]
  acceleration,      ///< [rad/s² or m/s²]
  jerk,              ///< [rad/s³ or m/s³]
  position_reserve,  ///< the fastest stop ends beyond a position limit [rad or m]
  distance,          ///< a pair below the minimum distance after this tick [m]
  tool_speed,        ///< the tool's linear [m/s] or angular [rad/s] speed above the cap
};

constexpr std::string_view to_string(MonitorViolation violation) noexcept {
  switch (violation) {
    case MonitorViolation::none: return "none";
    case MonitorViolation::not_finite: return "not finite";
    case MonitorViolation::velocity: return "velocity";
    case MonitorViolation::acceleration: return "acceleration";
    case MonitorViolation::jerk: return "jerk";
    case MonitorViolation::position_reserve: return "position reserve";
    case MonitorViolation::distance: return "distance";
    case MonitorViolation::tool_speed: return "tool speed";
  }
  return "unknown";
}

/// The rules a command breaks by where it leads rather than by what it is:
/// the fastest stop the limits allow may still break them once the state
/// is committed, so they cannot rule out the controller's brake. A command
/// that breaks the others (not finite, velocity, acceleration, jerk) is
/// not one the robot can follow at all.
constexpr bool is_envelope_violation(MonitorViolation violation) noexcept {
  return violation == MonitorViolation::position_reserve || violation == MonitorViolation::distance ||
         violation == MonitorViolation::tool_speed;
}

struct MonitorReport {
  MonitorViolation violation = MonitorViolation::none;
  /// 0 left, 1 right, -1 both / none; for a pair, the arm that moves it
  /// (one arm against the other: -1).
  int arm = -1;
  /// The joint of that arm; the collision model's pair index (distance);
  /// 0 linear, 1 angular (tool_speed).
  int index = -1;
  double value = 0.0;  ///< what was measured [unit of the check]; for position_reserve, where the fastest stop ends
  double limit = 0.0;  ///< what it may be (without the tolerance)
  [[nodiscard]] bool ok() const noexcept { return violation == MonitorViolation::none; }
};

struct OutputMonitorConfig {
  double period_s = 0.001;          ///< control period [s]
  double minimum_distance = 0.015;  ///< ds_min [m]: no pair (self or obstacle) predicted below it after this tick
  bool tool_speed_cap = false;      ///< check the tool twist
  double max_linear_speed = 0.25;   ///< [m/s]
  double max_angular_speed = 1.0;   ///< [rad/s]
  double relative_tolerance = 1e-6; ///< on velocity/acceleration/jerk/tool-speed limits (round-off)
  double absolute_tolerance = 1e-9; ///< on positions [rad] and distances [m]
};

namespace detail {

/// The distance [rad or m] a joint at speed v ≥ 0 still covers after this
/// tick when every later tick lowers its speed by the most allowed, A·dt
/// (q ← q + dt·qd per tick): dt·Σ_{k=1..K} (v − k·A·dt), K = ⌊v/(A·dt)⌋.
inline double fastest_stop_distance(double v, double acceleration_max, double dt) noexcept {
  const double step = acceleration_max * dt;
  const double k = std::floor(v / step);
  return dt * (k * v - step * k * (k + 1.0) / 2.0);
}

}  // namespace detail

template <int N>
class OutputMonitor {
 public:
  using JointVector = Eigen::Matrix<double, N, 1>;

  /// Validates (typed duet::InputError naming the field: sizes, finite
  /// positive period, speeds, minimum distance and velocity, acceleration
  /// and jerk limits, tolerances finite and ≥ 0, position limits not NaN with
  /// position_min < position_max, ±inf only on their own side) and keeps
  /// copies of the robot, the collision model and the limits.
  static std::expected<OutputMonitor, InputError> create(const DualArmModel<N>& robot, const CollisionModel& model,
                                                         const RateLimits<N>& left_limits,
                                                         const RateLimits<N>& right_limits,
                                                         const OutputMonitorConfig& config) {
    const auto positive = [](double value, const char* name) -> std::expected<void, InputError> {
      if (!std::isfinite(value)) return std::unexpected(InputError{InputErrorCode::not_finite, name});
      if (!(value > 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, name});
      return {};
    };
    const auto non_negative = [](double value, const char* name) -> std::expected<void, InputError> {
      if (!std::isfinite(value)) return std::unexpected(InputError{InputErrorCode::not_finite, name});
      if (!(value >= 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, name});
      return {};
    };
    for (const auto& ok : {positive(config.period_s, "config.period_s"),
                           positive(config.minimum_distance, "config.minimum_distance"),
                           positive(config.max_linear_speed, "config.max_linear_speed"),
                           positive(config.max_angular_speed, "config.max_angular_speed"),
                           non_negative(config.relative_tolerance, "config.relative_tolerance"),
                           non_negative(config.absolute_tolerance, "config.absolute_tolerance")})
      if (!ok) return std::unexpected(ok.error());
    if (auto ok = validate_limits(robot.left, left_limits, true); !ok) return std::unexpected(ok.error());
    if (auto ok = validate_limits(robot.right, right_limits, false); !ok) return std::unexpected(ok.error());
    // The model must fit the robot: its bodies and pairs index what they name.
    const auto& geometries = model.geometries();
    for (std::size_t g = 0; g < geometries.size(); ++g) {
      const CollisionGeometry& geometry = geometries[g];
      if (geometry.carrier == Carrier::root) continue;
      const Chain<N>& chain = geometry.carrier == Carrier::left ? robot.left : robot.right;
      if (geometry.body < 0 || static_cast<std::size_t>(geometry.body) >= chain.bodies().size())
        return std::unexpected(InputError{InputErrorCode::out_of_range, "model.geometries", static_cast<int>(g)});
    }
    const auto& pairs = model.pairs();
    for (std::size_t p = 0; p < pairs.size(); ++p)
      if (pairs[p].a < 0 || pairs[p].b < 0 || static_cast<std::size_t>(pairs[p].a) >= geometries.size() ||
          static_cast<std::size_t>(pairs[p].b) >= geometries.size())
        return std::unexpected(InputError{InputErrorCode::out_of_range, "model.pairs", static_cast<int>(p)});
    return OutputMonitor(robot, model, left_limits, right_limits, config);
  }

  /// The state the next command starts from for one arm (0 left, 1 right):
  /// positions [rad or m], last sent velocity and its acceleration (zero at
  /// rest). Call it on every (re)engage; until then every check fails
  /// (not_finite: the state is NaN).
  void reset(int arm, const JointVector& q, const JointVector& qd, const JointVector& qdd) noexcept {
    DUET_EXPECTS(arm == 0 || arm == 1, "arm is 0 (left) or 1 (right)");
    Arm& a = arms_[static_cast<std::size_t>(arm)];
    DUET_EXPECTS(q.size() == a.q.size() && qd.size() == a.q.size() && qdd.size() == a.q.size(),
                 "q, qd and qdd have one entry per joint of the arm");
    a.q = q;
    a.qd = qd;
    a.qdd = qdd;
  }

  /// Checks the command about to be sent (both arms, [rad/s or m/s]). On ok,
  /// advances its own state: q ← q + dt·qd, and keeps qd and (qd − qd_prev)/dt
  /// for the next check. On a violation it changes nothing and returns the
  /// first one found, in the order not_finite, velocity, acceleration, jerk,
  /// position_reserve, tool_speed (left arm first, linear before angular),
  /// distance (the smallest offending pair). Allocation-free.
  [[nodiscard]] MonitorReport check(const JointVector& qd_left, const JointVector& qd_right) noexcept {
    const std::array<const JointVector*, 2> command{&qd_left, &qd_right};
    DUET_EXPECTS(qd_left.size() == arms_[0].q.size() && qd_right.size() == arms_[1].q.size(),
                 "each command has one entry per joint of its arm");
    const double dt = config_.period_s;
    const double rel = 1.0 + config_.relative_tolerance;
    const double abs_tol = config_.absolute_tolerance;

    // Not finite: the command, and the state reset() gave.
    for (int arm = 0; arm < 2; ++arm) {
      const Arm& a = arms_[static_cast<std::size_t>(arm)];
      const JointVector& qd = *command[static_cast<std::size_t>(arm)];
      for (int i = 0; i < a.dofs(); ++i) {
        for (const double x : {qd[i], a.q[i], a.qd[i], a.qdd[i]})
          if (!std::isfinite(x)) return report(MonitorViolation::not_finite, arm, i, x, 0.0);
      }
    }
    // Velocity.
    for (int arm = 0; arm < 2; ++arm) {
      const Arm& a = arms_[static_cast<std::size_t>(arm)];
      const JointVector& qd = *command[static_cast<std::size_t>(arm)];
      for (int i = 0; i < a.dofs(); ++i) {
        const double v = std::abs(qd[i]);
        if (!(v <= a.limits.velocity_max[i] * rel))
          return report(MonitorViolation::velocity, arm, i, v, a.limits.velocity_max[i]);
      }
    }
    // Acceleration.
    for (int arm = 0; arm < 2; ++arm) {
      const Arm& a = arms_[static_cast<std::size_t>(arm)];
      const JointVector& qd = *command[static_cast<std::size_t>(arm)];
      for (int i = 0; i < a.dofs(); ++i) {
        const double acceleration = std::abs(qd[i] - a.qd[i]) / dt;
        if (!(acceleration <= a.limits.acceleration_max[i] * rel))
          return report(MonitorViolation::acceleration, arm, i, acceleration, a.limits.acceleration_max[i]);
      }
    }
    // Jerk.
    for (int arm = 0; arm < 2; ++arm) {
      const Arm& a = arms_[static_cast<std::size_t>(arm)];
      const JointVector& qd = *command[static_cast<std::size_t>(arm)];
      for (int i = 0; i < a.dofs(); ++i) {
        const double acceleration = (qd[i] - a.qd[i]) / dt;
        const double jerk = std::abs(acceleration - a.qdd[i]) / dt;
        if (!(jerk <= a.limits.jerk_max[i] * rel))
          return report(MonitorViolation::jerk, arm, i, jerk, a.limits.jerk_max[i]);
      }
    }
    // Position reserve, at q_next = q + dt·qd (kept for the distance check).
    for (int arm = 0; arm < 2; ++arm) {
      Arm& a = arms_[static_cast<std::size_t>(arm)];
      const JointVector& qd = *command[static_cast<std::size_t>(arm)];
      for (int i = 0; i < a.dofs(); ++i) {
        a.q_next[i] = a.q[i] + dt * qd[i];
        const double stop = detail::fastest_stop_distance(std::abs(qd[i]), a.limits.acceleration_max[i] * rel, dt);
        if (qd[i] > 0.0) {
          const double end = a.q_next[i] + stop;
          if (!(end <= a.limits.position_max[i] + abs_tol))
            return report(MonitorViolation::position_reserve, arm, i, end, a.limits.position_max[i]);
        } else if (qd[i] < 0.0) {
          const double end = a.q_next[i] - stop;
          if (!(end >= a.limits.position_min[i] - abs_tol))
            return report(MonitorViolation::position_reserve, arm, i, end, a.limits.position_min[i]);
        }
      }
    }
    // Tool speed: the twist J(q)·qd, summed column by column.
    if (config_.tool_speed_cap) {
      for (int arm = 0; arm < 2; ++arm) {
        Arm& a = arms_[static_cast<std::size_t>(arm)];
        const JointVector& qd = *command[static_cast<std::size_t>(arm)];
        compute_tool_jacobian(a.chain, a.kinematics, a.q);
        Eigen::Vector3d linear = Eigen::Vector3d::Zero(), angular = Eigen::Vector3d::Zero();
        for (int i = 0; i < a.dofs(); ++i) {
          linear += a.kinematics.base_J_tool.template block<3, 1>(0, i) * qd[i];
          angular += a.kinematics.base_J_tool.template block<3, 1>(3, i) * qd[i];
        }
        const double v = linear.norm(), w = angular.norm();
        if (!(v <= config_.max_linear_speed * rel))
          return report(MonitorViolation::tool_speed, arm, 0, v, config_.max_linear_speed);
        if (!(w <= config_.max_angular_speed * rel))
          return report(MonitorViolation::tool_speed, arm, 1, w, config_.max_angular_speed);
      }
    }
    // Distance: every pair at q_next, geometries placed in the root frame.
    for (Arm& a : arms_) {
      forward_kinematics(a.chain, a.kinematics, a.q_next);
      update_link_frames(a.chain, a.kinematics);
    }
    const auto& geometries = model_.geometries();
    for (std::size_t g = 0; g < geometries.size(); ++g) {
      const CollisionGeometry& geometry = geometries[g];
      if (geometry.carrier == Carrier::root) {
        root_T_shape_[g] = geometry.link_T_shape;
      } else {
        const Arm& a = arms_[geometry.carrier == Carrier::left ? 0 : 1];
        root_T_shape_[g] =
            a.root_T_base * a.kinematics.base_T_link[static_cast<std::size_t>(geometry.body)] * geometry.link_T_shape;
      }
    }
    MonitorReport worst;
    const auto& pairs = model_.pairs();
    for (std::size_t p = 0; p < pairs.size(); ++p) {
      const auto ga = static_cast<std::size_t>(pairs[p].a), gb = static_cast<std::size_t>(pairs[p].b);
      // A cheap bound first (bounding spheres, and a box against the other
      // shape's centre): it never exceeds the true distance, so a pair clear
      // by it is clear (NaN falls through to the exact distance).
      const double apart = clearance_lower_bound(geometries[ga].shape, root_T_shape_[ga], geometries[gb].shape,
                                                 root_T_shape_[gb]);
      if (apart >= config_.minimum_distance) continue;
      const double d =
          shape_distance(geometries[ga].shape, root_T_shape_[ga], geometries[gb].shape, root_T_shape_[gb]).distance;
      if (d >= config_.minimum_distance - abs_tol) continue;
      // Offending (NaN included, and reported at once: nothing is known).
      if (worst.ok() || std::isnan(d) || d < worst.value) {
        worst = report(MonitorViolation::distance, pair_arm(geometries[ga], geometries[gb]), static_cast<int>(p), d,
                       config_.minimum_distance);
        if (std::isnan(d)) return worst;
      }
    }
    if (!worst.ok()) return worst;

    // Every check passed: advance the state.
    advance(qd_left, qd_right);
    return {};
  }

  /// A command sent although `check` refused it (the controller's brake,
  /// when the state already commits the arms past an envelope rule): the
  /// state advances as if it had passed, so that the next check measures
  /// from what the driver really got.
  void record(const JointVector& qd_left, const JointVector& qd_right) noexcept {
    DUET_EXPECTS(qd_left.size() == arms_[0].q.size() && qd_right.size() == arms_[1].q.size(),
                 "each command has one entry per joint of its arm");
    advance(qd_left, qd_right);
  }

  /// Its own integrated positions [rad or m] of one arm (0 left, 1 right).
  [[nodiscard]] const JointVector& position(int arm) const noexcept {
    DUET_EXPECTS(arm == 0 || arm == 1, "arm is 0 (left) or 1 (right)");
    return arms_[static_cast<std::size_t>(arm)].q;
  }

 private:
  /// One arm: its description, limits and kinematics buffers, and the state.
  struct Arm {
    Arm(const Chain<N>& chain_, const Eigen::Isometry3d& root_T_base_, const RateLimits<N>& limits_)
        : chain(chain_),
          root_T_base(root_T_base_),
          limits(limits_),
          kinematics(chain),
          q(chain.dofs()),
          qd(chain.dofs()),
          qdd(chain.dofs()),
          q_next(chain.dofs()) {
      q.setConstant(std::numeric_limits<double>::quiet_NaN());  // no state until reset()
      qd.setZero();
      qdd.setZero();
      q_next.setZero();
    }
    [[nodiscard]] int dofs() const noexcept { return chain.dofs(); }

    Chain<N> chain;
    Eigen::Isometry3d root_T_base;
    RateLimits<N> limits;
    KinematicsData<N> kinematics;
    JointVector q;       ///< position the next command starts from
    JointVector qd;      ///< last sent velocity
    JointVector qdd;     ///< its acceleration
    JointVector q_next;  ///< scratch: the position after the command being checked
  };

  void advance(const JointVector& qd_left, const JointVector& qd_right) noexcept {
    const std::array<const JointVector*, 2> command{&qd_left, &qd_right};
    const double dt = config_.period_s;
    for (int arm = 0; arm < 2; ++arm) {
      Arm& a = arms_[static_cast<std::size_t>(arm)];
      const JointVector& qd = *command[static_cast<std::size_t>(arm)];
      for (int i = 0; i < a.dofs(); ++i) {
        a.qdd[i] = (qd[i] - a.qd[i]) / dt;
        a.qd[i] = qd[i];
        a.q[i] += dt * qd[i];
      }
    }
  }

  OutputMonitor(const DualArmModel<N>& robot, const CollisionModel& model, const RateLimits<N>& left_limits,
                const RateLimits<N>& right_limits, const OutputMonitorConfig& config)
      : arms_{Arm(robot.left, robot.root_T_left_base, left_limits),
              Arm(robot.right, robot.root_T_right_base, right_limits)},
        model_(model),
        root_T_shape_(model.geometries().size(), Eigen::Isometry3d::Identity()),
        config_(config) {}

  static std::expected<void, InputError> validate_limits(const Chain<N>& chain, const RateLimits<N>& limits,
                                                         bool left) {
    const Eigen::Index n = chain.dofs();
    struct Field {
      const JointVector& values;
      const char* name;
    };
    const std::array<Field, 5> fields{
        Field{limits.position_min, left ? "left_limits.position_min" : "right_limits.position_min"},
        Field{limits.position_max, left ? "left_limits.position_max" : "right_limits.position_max"},
        Field{limits.velocity_max, left ? "left_limits.velocity_max" : "right_limits.velocity_max"},
        Field{limits.acceleration_max, left ? "left_limits.acceleration_max" : "right_limits.acceleration_max"},
        Field{limits.jerk_max, left ? "left_limits.jerk_max" : "right_limits.jerk_max"}};
    for (const Field& field : fields)
      if (field.values.size() != n) return std::unexpected(InputError{InputErrorCode::wrong_size, field.name});
    constexpr double inf = std::numeric_limits<double>::infinity();
    for (int i = 0; i < static_cast<int>(n); ++i) {
      const double lower = limits.position_min[i], upper = limits.position_max[i];
      if (std::isnan(lower)) return std::unexpected(InputError{InputErrorCode::not_finite, fields[0].name, i});
      if (std::isnan(upper)) return std::unexpected(InputError{InputErrorCode::not_finite, fields[1].name, i});
      if (lower == inf) return std::unexpected(InputError{InputErrorCode::out_of_range, fields[0].name, i});
      if (upper == -inf) return std::unexpected(InputError{InputErrorCode::out_of_range, fields[1].name, i});
      if (!(lower < upper)) return std::unexpected(InputError{InputErrorCode::out_of_range, fields[0].name, i});
      for (std::size_t f = 2; f < fields.size(); ++f) {
        const double value = fields[f].values[i];
        if (!std::isfinite(value)) return std::unexpected(InputError{InputErrorCode::not_finite, fields[f].name, i});
        if (!(value > 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, fields[f].name, i});
      }
    }
    return {};
  }

  /// The arm a pair belongs to: the one both geometries share, the moving
  /// one against the root or an arm's fixed base, −1 for one arm against the
  /// other.
  static int pair_arm(const CollisionGeometry& a, const CollisionGeometry& b) noexcept {
    const auto arm_of = [](const CollisionGeometry& g) {
      if (g.carrier == Carrier::root || g.joint < 0) return -1;  // does not move
      return g.carrier == Carrier::left ? 0 : 1;
    };
    const int arm_a = arm_of(a), arm_b = arm_of(b);
    if (arm_a == arm_b) return arm_a;
    if (arm_a < 0) return arm_b;
    if (arm_b < 0) return arm_a;
    return -1;
  }

  /// The radius of a sphere about the shape's origin that holds it [m]
  /// (shapes are centred on their origin; capsules along z).
  static double bounding_radius(const CollisionShape& shape) noexcept {
    switch (shape.type) {
      case ShapeType::sphere: return shape.radius;
      case ShapeType::capsule: return shape.length / 2.0 + shape.radius;
      case ShapeType::box: return shape.box_size.norm() / 2.0;
    }
    return std::numeric_limits<double>::infinity();
  }

  /// A lower bound on the distance between two placed shapes [m]: their
  /// bounding spheres' gap, and for a box the distance from the other
  /// shape's centre to the box minus that shape's bounding radius (every
  /// point of it lies within that radius of its centre, and the distance to
  /// a convex set changes no faster than the point moves), less 1e-12 m for
  /// the rounding of that sum. A NaN stays NaN: the exact distance decides.
  static double clearance_lower_bound(const CollisionShape& a, const Eigen::Isometry3d& Ta, const CollisionShape& b,
                                      const Eigen::Isometry3d& Tb) noexcept {
    const double ra = bounding_radius(a), rb = bounding_radius(b);
    double bound = (Ta.translation() - Tb.translation()).norm() - ra - rb;
    const auto centre_to_box = [](const CollisionShape& box, const Eigen::Isometry3d& T, const Eigen::Vector3d& p) {
      const Eigen::Vector3d local = T.linear().transpose() * (p - T.translation());
      return (local.cwiseAbs() - box.box_size / 2.0).cwiseMax(0.0).norm();
    };
    if (a.type == ShapeType::box) bound = std::max(bound, centre_to_box(a, Ta, Tb.translation()) - rb - 1e-12);
    if (b.type == ShapeType::box) bound = std::max(bound, centre_to_box(b, Tb, Ta.translation()) - ra - 1e-12);
    return bound;
  }

  static MonitorReport report(MonitorViolation violation, int arm, int index, double value, double limit) noexcept {
    MonitorReport out;
    out.violation = violation;
    out.arm = arm;
    out.index = index;
    out.value = value;
    out.limit = limit;
    return out;
  }

  std::array<Arm, 2> arms_;
  CollisionModel model_;
  std::vector<Eigen::Isometry3d> root_T_shape_;  ///< per geometry, root frame, at q_next
  OutputMonitorConfig config_;
};

}  // namespace duet
