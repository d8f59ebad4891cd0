#pragma once
/// @file
/// The resolved-rate (RRMC) step: from the current q and a target pose to a
/// joint velocity, with singularity damping, a joint-limit velocity damper
/// and direction-keeping saturation. What the controller runs every tick.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <expected>
#include <limits>
#include <tuple>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/core/contract.hpp>
#include <duet/core/input_error.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/kinematics/manipulability.hpp>
#include <duet/model/chain.hpp>
#include <duet/spatial/pose_error.hpp>
#include <duet/spatial/validation.hpp>

namespace duet {

struct ResolvedRateConfig {
  /// twist = gain · pose error [1/s].
  double linear_gain = 2.0;
  double angular_gain = 2.0;
  /// Caps on the commanded tool twist [m/s], [rad/s]; the direction is kept.
  double max_linear_speed = 0.25;
  double max_angular_speed = 1.0;
  /// Damping always present in (J Jᵀ + λ I) [m², rad² per s²].
  double damping = 1e-5;
  /// Singularity damping: below this manipulability, λ grows to
  /// damping + max_singularity_damping · (1 − w / w₀)² (Nakamura and Hanafusa).
  double manipulability_threshold = 2e-3;
  double max_singularity_damping = 1e-2;
  /// Joint-limit velocity damper (Robotics Toolbox's NEO form): within the
  /// influence distance pi [rad or m] of a limit, the velocity towards it is
  /// bounded by ξ (d − ps) / (pi − ps), so a joint stops at ps from its limit.
  double limit_influence_distance = 0.2;
  double limit_stop_distance = 0.02;
  double limit_damper_gain = 1.0;  ///< ξ [rad/s or m/s]
  /// Fraction of each joint's velocity limit the step may use.
  double velocity_scale = 1.0;
  /// Length [m] that weighs rotation against translation when the step
  /// reports how much of the commanded twist it achieved.
  double characteristic_length = 0.1;
};

/// What limited a step (bit flags).
enum class StepLimit : std::uint8_t {
  none = 0,
  twist_cap = 1 << 0,    ///< the commanded twist was capped to the tool speed limits
  singularity = 1 << 1,  ///< singularity damping was active
  joint_limit = 1 << 2,  ///< a joint's velocity was bounded by the limit damper
  saturation = 1 << 3,   ///< all joints were scaled down to respect velocity limits
};
constexpr StepLimit operator|(StepLimit a, StepLimit b) noexcept {
  return static_cast<StepLimit>(static_cast<std::uint8_t>(a) | static_cast<std::uint8_t>(b));
}
constexpr bool has(StepLimit set, StepLimit flag) noexcept {
  return (static_cast<std::uint8_t>(set) & static_cast<std::uint8_t>(flag)) != 0;
}

template <int N>
struct ResolvedRateResult {
  typename Chain<N>::JointVector qd;  ///< joint velocity command [rad/s or m/s] (dim N)
  StepLimit limited_by = StepLimit::none;
  Vector6d pose_error;          ///< target minus current, base frame [m; rad]
  Vector6d twist_commanded;     ///< after the gains and caps [m/s; rad/s]
  Vector6d twist_achieved;      ///< J q̇
  /// Share of the commanded twist that q̇ achieves, in [0, 1]: 1 when the
  /// target is being tracked, falling when limits or singularities block it.
  double achieved_ratio = 1.0;
  double manipulability = 0.0;
  int limiting_joint = -1;      ///< the joint that set the saturation, if any
};

/// Checks a `ResolvedRateConfig`: every number finite and within its range
/// (gains, caps and scales in [0, 1e6] or (0, 1e6], the stop distance ps ≥ 0
/// and the influence distance pi ≥ ps + 1e-9, so that (d − ps) / (pi − ps)
/// never divides by zero). The error names the field.
[[nodiscard]] inline std::expected<void, InputError> validate(const ResolvedRateConfig& c) noexcept {
  constexpr double big = 1e6;
  auto within = [](double value, double lo, double hi, bool lo_open, const char* field)
      -> std::expected<void, InputError> {
    if (!std::isfinite(value)) return std::unexpected(InputError{InputErrorCode::not_finite, field});
    if ((lo_open ? !(value > lo) : !(value >= lo)) || !(value <= hi))
      return std::unexpected(InputError{InputErrorCode::out_of_range, field});
    return {};
  };
  for (const auto& [value, lo, lo_open, field] : {
           std::tuple{c.linear_gain, 0.0, false, "linear_gain"},
           std::tuple{c.angular_gain, 0.0, false, "angular_gain"},
           std::tuple{c.max_linear_speed, 0.0, true, "max_linear_speed"},
           std::tuple{c.max_angular_speed, 0.0, true, "max_angular_speed"},
           std::tuple{c.damping, 0.0, true, "damping"},
           std::tuple{c.manipulability_threshold, 0.0, false, "manipulability_threshold"},
           std::tuple{c.max_singularity_damping, 0.0, false, "max_singularity_damping"},
           std::tuple{c.limit_stop_distance, 0.0, false, "limit_stop_distance"},
           std::tuple{c.limit_damper_gain, 0.0, false, "limit_damper_gain"},
           std::tuple{c.velocity_scale, 0.0, true, "velocity_scale"},
           std::tuple{c.characteristic_length, 0.0, true, "characteristic_length"}})
    if (auto ok = within(value, lo, big, lo_open, field); !ok) return ok;
  if (auto ok = within(c.limit_influence_distance, c.limit_stop_distance + 1e-9, big, false,
                       "limit_influence_distance");
      !ok)
    return ok;
  return {};
}

/// One resolved-rate step per call. Owns its workspace: allocation-free
/// after construction (at dynamic size, the form that steps into a kept
/// result), noexcept; bad input is a typed error, never motion.
///
/// Built by `create(chain, config)`, which refuses a bad config, or with the
/// default config by the constructor. It keeps a pointer to the chain, so
/// it refuses a temporary chain (deleted rvalue overloads).
template <int N>
class ResolvedRate {
 public:
  using JointVector = typename Chain<N>::JointVector;

  /// The default config (always valid).
  explicit ResolvedRate(const Chain<N>& chain) : ResolvedRate(chain, ResolvedRateConfig{}) {}
  explicit ResolvedRate(const Chain<N>&&) = delete;

  /// A step for `chain` (which must outlive it) with `config`, or the
  /// config's first bad field.
  [[nodiscard]] static std::expected<ResolvedRate, InputError> create(const Chain<N>& chain,
                                                                      const ResolvedRateConfig& config) {
    if (auto ok = validate(config); !ok) return std::unexpected(ok.error());
    return ResolvedRate(chain, config);
  }
  static std::expected<ResolvedRate, InputError> create(const Chain<N>&&, const ResolvedRateConfig&) = delete;

  [[nodiscard]] const ResolvedRateConfig& config() const noexcept { return config_; }
  [[nodiscard]] const Chain<N>& chain() const noexcept { return *chain_; }
  /// The kinematics of the last step: its q, tool pose and Jacobian (the
  /// rest of the Data only after a step from q).
  [[nodiscard]] const KinematicsData<N>& kinematics() const noexcept { return data_; }

  template <class Derived>
  [[nodiscard]] std::expected<ResolvedRateResult<N>, InputError> step(
      const Eigen::MatrixBase<Derived>& q, const Eigen::Isometry3d& base_T_target) noexcept {
    ResolvedRateResult<N> out;
    if (auto ok = step(q, base_T_target, out); !ok) return std::unexpected(ok.error());
    return out;
  }

  /// The same step written into `out`, which keeps its storage from call to
  /// call: with N = Eigen::Dynamic this is the form that allocates nothing
  /// once `out.qd` has its size. On an input error `out` is left as it was.
  ///
  /// Input errors: q of the wrong size, not finite or beyond
  /// `max_joint_magnitude` (q[i] names the joint); a target that is not a
  /// finite rigid pose or lies beyond `max_position_magnitude`. A step whose
  /// output came out non-finite (which a validated config and bounded input
  /// rule out, but it is checked) returns `not_finite` for "qd" with
  /// `out.qd` zeroed: never a NaN velocity reported as a success.
  template <class Derived>
  std::expected<void, InputError> step(const Eigen::MatrixBase<Derived>& q, const Eigen::Isometry3d& base_T_target,
                                       ResolvedRateResult<N>& out) noexcept {
    return step(q, base_T_target, Vector6d::Zero(), out);
  }

  /// The step towards a moving target: `base_twist_target` [m/s; rad/s],
  /// base frame, is the target's own velocity, added to the proportional
  /// twist before the caps (feed-forward), so that a target moving at v is
  /// followed without the v / gain lag. Not finite: an input error.
  template <class Derived>
  std::expected<void, InputError> step(const Eigen::MatrixBase<Derived>& q, const Eigen::Isometry3d& base_T_target,
                                       const Vector6d& base_twist_target, ResolvedRateResult<N>& out) noexcept {
    if (auto ok = validate_joint_positions(q, chain_->dofs(), "q"); !ok) return std::unexpected(ok.error());
    if (auto ok = validate_target(base_T_target, base_twist_target); !ok) return std::unexpected(ok.error());
    compute_tool_jacobian(*chain_, data_, q);
    return step_from_kinematics(base_T_target, base_twist_target, out);
  }

  /// The same step from `at_q`, a Data of this step's chain on which
  /// `compute_tool_jacobian` ran at the positions to step from (`at_q.q`):
  /// a caller that has those kinematics anyway (the controller, for its
  /// distances) saves computing them twice. Only the tool pose and the
  /// Jacobian are read; `kinematics()` then holds those.
  std::expected<void, InputError> step(const KinematicsData<N>& at_q, const Eigen::Isometry3d& base_T_target,
                                       const Vector6d& base_twist_target, ResolvedRateResult<N>& out) noexcept {
    DUET_EXPECTS(at_q.built_for(*chain_), "kinematics data built for this step's chain");
    if (auto ok = validate_joint_positions(at_q.q, chain_->dofs(), "q"); !ok) return std::unexpected(ok.error());
    if (auto ok = validate_target(base_T_target, base_twist_target); !ok) return std::unexpected(ok.error());
    data_.q = at_q.q;
    data_.base_T_tool = at_q.base_T_tool;
    data_.base_J_tool = at_q.base_J_tool;
    return step_from_kinematics(base_T_target, base_twist_target, out);
  }

 private:
  static std::expected<void, InputError> validate_target(const Eigen::Isometry3d& base_T_target,
                                                         const Vector6d& base_twist_target) noexcept {
    if (auto ok = validate_bounded_pose(base_T_target, "base_T_target"); !ok) return std::unexpected(ok.error());
    if (!base_twist_target.allFinite())
      return std::unexpected(InputError{InputErrorCode::not_finite, "base_twist_target"});
    return {};
  }

  /// The step from data_ (tool pose and Jacobian at data_.q), inputs valid.
  std::expected<void, InputError> step_from_kinematics(const Eigen::Isometry3d& base_T_target,
                                                       const Vector6d& base_twist_target,
                                                       ResolvedRateResult<N>& out) noexcept {
    const auto& q = data_.q;
    const int n = chain_->dofs();
    out.limited_by = StepLimit::none;
    out.limiting_joint = -1;
    const auto& J = data_.base_J_tool;

    // Commanded twist: proportional to the error, each half capped.
    out.pose_error = pose_error(data_.base_T_tool, base_T_target);
    out.twist_commanded.template head<3>() =
        config_.linear_gain * out.pose_error.template head<3>() + base_twist_target.template head<3>();
    out.twist_commanded.template tail<3>() =
        config_.angular_gain * out.pose_error.template tail<3>() + base_twist_target.template tail<3>();
    // Both halves are capped: no short-circuit.
    const bool linear_capped = cap(out.twist_commanded.template head<3>(), config_.max_linear_speed);
    const bool angular_capped = cap(out.twist_commanded.template tail<3>(), config_.max_angular_speed);
    if (linear_capped || angular_capped) out.limited_by = out.limited_by | StepLimit::twist_cap;

    // Singularity damping from the manipulability.
    out.manipulability = manipulability(data_);
    double lambda = config_.damping;
    if (out.manipulability < config_.manipulability_threshold) {
      const double closeness = 1.0 - out.manipulability / config_.manipulability_threshold;
      lambda += config_.max_singularity_damping * closeness * closeness;
      out.limited_by = out.limited_by | StepLimit::singularity;
    }

    // Velocity bounds: the limit damper near position limits, the velocity limits elsewhere.
    for (int i = 0; i < n; ++i) {
      const double qd_max = config_.velocity_scale * chain_->qd_max()[i];
      qd_lower_[i] = -qd_max;
      qd_upper_[i] = qd_max;
      if (!chain_->joint(i).limits.has_position_limits()) continue;
      qd_upper_[i] = std::min(qd_upper_[i], damper_bound(chain_->q_max()[i] - q[i]));
      qd_lower_[i] = std::max(qd_lower_[i], -damper_bound(q[i] - chain_->q_min()[i]));
    }

    // Damped least squares; a joint that would break its damper bound is
    // fixed at the bound and the others take up the rest of the twist.
    fixed_.setConstant(false);
    J_free_ = J;
    Vector6d twist_free = out.twist_commanded;
    out.qd.resize(n);
    for (int round = 0; round <= n; ++round) {
      solve_dls(twist_free, lambda, out.qd);
      int worst = -1;
      double worst_excess = 0.0;
      for (int i = 0; i < n; ++i) {
        if (fixed_[i]) continue;
        const double excess = std::max(out.qd[i] - qd_upper_[i], qd_lower_[i] - out.qd[i]);
        if (excess > worst_excess && is_damper_bound(i, out.qd[i])) {
          worst_excess = excess;
          worst = i;
        }
      }
      if (worst < 0) break;
      fixed_[worst] = true;
      fixed_qd_[worst] = std::clamp(out.qd[worst], qd_lower_[worst], qd_upper_[worst]);
      twist_free -= J.col(worst) * fixed_qd_[worst];
      J_free_.col(worst).setZero();
      out.limited_by = out.limited_by | StepLimit::joint_limit;
    }
    for (int i = 0; i < n; ++i)
      if (fixed_[i]) out.qd[i] = fixed_qd_[i];

    // Saturation: one factor for all joints keeps the direction of motion.
    double scale = 1.0;
    for (int i = 0; i < n; ++i) {
      const double bound = out.qd[i] > 0.0 ? qd_upper_[i] : qd_lower_[i];
      if (out.qd[i] != 0.0 && std::abs(out.qd[i]) > std::abs(bound) && bound * out.qd[i] >= 0.0) {
        const double s = std::abs(bound / out.qd[i]);
        if (s < scale) {
          scale = s;
          out.limiting_joint = i;
        }
      }
    }
    if (scale < 1.0) {
      out.qd *= scale;
      out.limited_by = out.limited_by | StepLimit::saturation;
    }

    out.twist_achieved.noalias() = J * out.qd;
    out.achieved_ratio = achieved_ratio(out.twist_commanded, out.twist_achieved);
    if (!out.qd.allFinite() || !out.twist_achieved.allFinite() || !out.twist_commanded.allFinite() ||
        !std::isfinite(out.achieved_ratio) || !std::isfinite(out.manipulability)) {
      out.qd.setZero();
      return std::unexpected(InputError{InputErrorCode::not_finite, "qd"});
    }
    return {};
  }

  ResolvedRate(const Chain<N>& chain, const ResolvedRateConfig& config)
      : chain_(&chain),
        config_(config),
        data_(chain),
        J_free_(6, chain.dofs()),
        qd_lower_(chain.dofs()),
        qd_upper_(chain.dofs()),
        fixed_qd_(chain.dofs()),
        fixed_(chain.dofs()) {
    // Every buffer holds a value, so that moving the step (out of create) copies no indeterminate ones.
    J_free_.setZero();
    qd_lower_.setZero();
    qd_upper_.setZero();
    fixed_qd_.setZero();
    fixed_.setConstant(false);
    JJt_.setIdentity();
    ldlt_.compute(JJt_);
  }

  /// Scales v down to norm `limit`; true if it had to.
  template <class V>
  static bool cap(V&& v, double limit) noexcept {
    const double norm = v.norm();
    if (norm <= limit) return false;
    v *= limit / norm;
    return true;
  }

  /// Largest velocity towards a limit at distance d.
  double damper_bound(double d) const noexcept {
    const double pi = config_.limit_influence_distance;
    const double ps = config_.limit_stop_distance;
    if (d >= pi) return std::numeric_limits<double>::infinity();
    return config_.limit_damper_gain * (d - ps) / (pi - ps);
  }

  /// True if the bound that q̇_i breaks is the damper's (near a limit),
  /// not the plain velocity limit, which saturation handles.
  bool is_damper_bound(int i, double qd) const noexcept {
    const double qd_max = config_.velocity_scale * chain_->qd_max()[i];
    return qd > 0.0 ? qd_upper_[i] < qd_max : qd_lower_[i] > -qd_max;
  }

  /// q̇ = J_freeᵀ (J_free J_freeᵀ + λ I)⁻¹ t: the 6 × 6 form, cheaper than N × N.
  void solve_dls(const Vector6d& twist, double lambda, JointVector& qd) noexcept {
    JJt_.noalias() = J_free_.lazyProduct(J_free_.transpose());  // coefficient-wise: no heap at dynamic size
    JJt_.diagonal().array() += lambda;
    ldlt_.compute(JJt_);
    const Vector6d y = ldlt_.solve(twist);
    qd.noalias() = J_free_.transpose() * y;
  }

  double achieved_ratio(const Vector6d& commanded, const Vector6d& achieved) const noexcept {
    const double L2 = config_.characteristic_length * config_.characteristic_length;
    auto weighted_dot = [L2](const Vector6d& a, const Vector6d& b) {
      return a.template head<3>().dot(b.template head<3>()) + L2 * a.template tail<3>().dot(b.template tail<3>());
    };
    const double norm2 = weighted_dot(commanded, commanded);
    if (norm2 < 1e-18) return 1.0;
    return std::clamp(weighted_dot(commanded, achieved) / norm2, 0.0, 1.0);
  }

  const Chain<N>* chain_;
  ResolvedRateConfig config_;
  KinematicsData<N> data_;
  typename KinematicsData<N>::Jacobian J_free_;
  JointVector qd_lower_;
  JointVector qd_upper_;
  JointVector fixed_qd_;
  Eigen::Matrix<bool, N, 1> fixed_;
  Eigen::Matrix<double, 6, 6> JJt_;
  Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt_;
};

}  // namespace duet
