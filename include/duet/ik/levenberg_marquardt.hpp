#pragma once
/// @file
/// Position IK: damped least squares (Levenberg–Marquardt) over a chain,
/// with joint limits, random restarts, an iteration limit and a deadline.

#include <chrono>
#include <cmath>
#include <cstdint>
#include <expected>
#include <limits>
#include <random>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include <duet/core/input_error.hpp>
#include <duet/ik/damping.hpp>
#include <duet/ik/detail/deadline.hpp>
#include <duet/ik/detail/joint_space.hpp>
#include <duet/ik/ik_concepts.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/kinematics/kinematics_data.hpp>
#include <duet/model/chain.hpp>
#include <duet/spatial/pose_error.hpp>
#include <duet/spatial/validation.hpp>

namespace duet {

struct IkConfig {
  /// Converged when both errors are at most these [m], [rad].
  double position_tolerance = 1e-6;
  double rotation_tolerance = 1e-6;
  /// Weights of the error [x y z (1/m²), rx ry rz (1/rad²)] in E = ½ eᵀ W e.
  Vector6d weights = Vector6d::Ones();
  /// Iterations per attempt, before a restart from a random configuration.
  int max_iterations_per_attempt = 50;
  /// Attempts in all (the seed, then random restarts).
  int max_attempts = 200;
  /// Wall-clock budget of one solve (≥ 0). The deadline saturates: a budget
  /// past the clock's range (nanoseconds::max()) means no deadline.
  std::chrono::nanoseconds timeout = std::chrono::milliseconds(5);
  /// Attempts for a target beyond the chain's reach (`Chain::reach`): enough
  /// to find the nearest pose, which is all there is to find.
  int attempts_when_out_of_reach = 8;
  /// Converged solutions to collect before answering with the one closest
  /// to the seed (1: the first one found).
  int solutions_to_compare = 1;
  /// Gain of a null-space motion towards mid-range of limited joints
  /// (0: off). It never changes the tool pose, only which solution is found.
  double joint_limit_null_space_gain = 0.0;
  /// Seed of the restart generator, reset at every solve: a solve depends
  /// only on its inputs, not on the solves before it.
  std::uint64_t random_seed = 20261212;
};

enum class IkStatus {
  converged,        ///< within tolerance and within limits
  iteration_limit,  ///< every attempt used its iterations without converging
  deadline,         ///< the timeout passed first
  unreachable,      ///< beyond the chain's reach, or every attempt stalled above tolerance
};

/// Checks an `IkConfig`: tolerances finite in (0, 1e6]; weights finite in
/// [0, 1e6], not all zero; iteration and attempt counts in [1, 1e6], with at
/// most 1e8 iterations in all (so no counter can overflow); a timeout ≥ 0;
/// 1 ≤ solutions_to_compare ≤ max_attempts; a null-space gain finite in
/// [0, 1e6]. The error names the field (and the weight's index).
[[nodiscard]] inline std::expected<void, InputError> validate(const IkConfig& c) noexcept {
  auto bad = [](InputErrorCode code, const char* field, int index = -1) {
    return std::unexpected(InputError{code, field, index});
  };
  for (const auto& [value, field] : {std::pair{c.position_tolerance, "position_tolerance"},
                                     std::pair{c.rotation_tolerance, "rotation_tolerance"}}) {
    if (!std::isfinite(value)) return bad(InputErrorCode::not_finite, field);
    if (!(value > 0.0 && value <= 1e6)) return bad(InputErrorCode::out_of_range, field);
  }
  bool any_weight = false;
  for (int i = 0; i < 6; ++i) {
    if (!std::isfinite(c.weights[i])) return bad(InputErrorCode::not_finite, "weights", i);
    if (!(c.weights[i] >= 0.0 && c.weights[i] <= 1e6)) return bad(InputErrorCode::out_of_range, "weights", i);
    any_weight |= c.weights[i] > 0.0;
  }
  if (!any_weight) return bad(InputErrorCode::out_of_range, "weights");
  for (const auto& [value, field] : {std::pair{c.max_iterations_per_attempt, "max_iterations_per_attempt"},
                                     std::pair{c.max_attempts, "max_attempts"},
                                     std::pair{c.attempts_when_out_of_reach, "attempts_when_out_of_reach"}})
    if (value < 1 || value > 1'000'000) return bad(InputErrorCode::out_of_range, field);
  if (static_cast<long long>(c.max_attempts) * c.max_iterations_per_attempt > 100'000'000LL)
    return bad(InputErrorCode::out_of_range, "max_attempts");
  if (c.timeout < std::chrono::nanoseconds::zero()) return bad(InputErrorCode::out_of_range, "timeout");
  if (c.solutions_to_compare < 1 || c.solutions_to_compare > c.max_attempts)
    return bad(InputErrorCode::out_of_range, "solutions_to_compare");
  if (!std::isfinite(c.joint_limit_null_space_gain))
    return bad(InputErrorCode::not_finite, "joint_limit_null_space_gain");
  if (!(c.joint_limit_null_space_gain >= 0.0 && c.joint_limit_null_space_gain <= 1e6))
    return bad(InputErrorCode::out_of_range, "joint_limit_null_space_gain");
  return {};
}

/// Checks a damping policy by what it returns: a finite λ ≥ 0 for errors
/// from 0 to 1e6 (and, for an adaptive one, after its start). Error: "damping".
template <DampingPolicy Damping>
[[nodiscard]] std::expected<void, InputError> validate_damping(const Damping& damping) noexcept {
  Damping probe = damping;
  if constexpr (AdaptiveDampingPolicy<Damping>) probe.start(1.0, 1.0);
  for (const double E : {0.0, 1.0, 1e6}) {
    const double lambda = static_cast<double>(probe.lambda(E));
    if (!std::isfinite(lambda)) return std::unexpected(InputError{InputErrorCode::not_finite, "damping"});
    if (!(lambda >= 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, "damping"});
  }
  return {};
}

template <int N>
struct IkResult {
  IkStatus status = IkStatus::iteration_limit;
  /// The solution; when not converged, the best configuration found (the
  /// nearest pose), which a controller can still use for feedback.
  typename Chain<N>::JointVector q;
  double position_error = std::numeric_limits<double>::infinity();  ///< [m]
  double rotation_error = std::numeric_limits<double>::infinity();  ///< [rad]
  int iterations = 0;  ///< over all attempts
  int restarts = 0;    ///< attempts after the first
  [[nodiscard]] bool converged() const noexcept { return status == IkStatus::converged; }
};

/// Levenberg–Marquardt IK with damping policy `Damping`. Owns its
/// workspace: after construction, `solve` allocates nothing (at dynamic
/// size, the form that solves into a kept result).
///
/// Built by `create(chain, config, damping)`, which refuses a bad config or
/// damping, or with the defaults by the constructor. It keeps a pointer to
/// the chain, so it refuses a temporary chain (deleted rvalue overloads).
///
/// Each step solves (Jᵀ W J + λ I) Δq = Jᵀ W e and keeps it only if the
/// error falls. Limited joints are projected into their limits, and a joint
/// that sits on a limit and would be pushed beyond it is frozen for that
/// step only, so the others take up the motion and the joint leaves the
/// limit as soon as the error asks for it (plain clamping, as in KDL's
/// NR_JL, traps the solver there instead).
template <int N, DampingPolicy Damping = damping::Sugihara, class Clock = std::chrono::steady_clock>
class LevenbergMarquardt {
 public:
  using JointVector = typename Chain<N>::JointVector;
  using JointMatrix = Eigen::Matrix<double, N, N>;

  /// The default config and damping (always valid).
  explicit LevenbergMarquardt(const Chain<N>& chain) : LevenbergMarquardt(chain, IkConfig{}, Damping{}) {}
  explicit LevenbergMarquardt(const Chain<N>&&) = delete;

  /// A solver for `chain` (which must outlive it), or the first bad field
  /// of `config` (see `validate`) or "damping" (see `validate_damping`).
  [[nodiscard]] static std::expected<LevenbergMarquardt, InputError> create(const Chain<N>& chain,
                                                                            const IkConfig& config = {},
                                                                            const Damping& damping = {}) {
    if (auto ok = validate(config); !ok) return std::unexpected(ok.error());
    if (auto ok = validate_damping(damping); !ok) return std::unexpected(ok.error());
    return LevenbergMarquardt(chain, config, damping);
  }
  static std::expected<LevenbergMarquardt, InputError> create(const Chain<N>&&, const IkConfig& = {},
                                                              const Damping& = {}) = delete;

  [[nodiscard]] const IkConfig& config() const noexcept { return config_; }

  /// Solves for `base_T_target` (the chain's tool in its base frame) from
  /// `q_seed`. A typed error, and no solve, for a target that is not a
  /// finite rigid pose or lies beyond `max_position_magnitude`, or a seed of
  /// the wrong size, with NaN or beyond `max_joint_magnitude`.
  ///
  /// The solve starts from the seed with continuous joints wrapped into
  /// [−π, π); the answer has them within half a turn of the seed. "converged"
  /// is decided on the returned q itself: its forward kinematics is within
  /// tolerance of the target, and the reported errors are those of that q.
  template <class Derived>
  [[nodiscard]] std::expected<IkResult<N>, InputError> solve(const Eigen::Isometry3d& base_T_target,
                                                             const Eigen::MatrixBase<Derived>& q_seed) noexcept {
    IkResult<N> result;
    if (auto ok = solve(base_T_target, q_seed, result); !ok) return std::unexpected(ok.error());
    return result;
  }

  /// The same solve written into `result`, which keeps its storage from
  /// call to call: with N = Eigen::Dynamic this is the form that allocates
  /// nothing once `result.q` has its size. On error `result` is left as it was.
  template <class Derived>
  std::expected<void, InputError> solve(const Eigen::Isometry3d& base_T_target,
                                        const Eigen::MatrixBase<Derived>& q_seed, IkResult<N>& result) noexcept {
    if (auto ok = validate_bounded_pose(base_T_target, "base_T_target"); !ok) return std::unexpected(ok.error());
    if (auto ok = validate_joint_positions(q_seed, chain_->dofs(), "q_seed"); !ok)
      return std::unexpected(ok.error());

    // Saturating: a timeout of nanoseconds::max() means "no deadline", not "already past".
    const auto deadline = detail::saturating_deadline<Clock>(Clock::now(), config_.timeout);
    // Work near zero: a seed of many turns would cost the steps their last
    // digits (doubles near 1e6 are 1e-10 apart) and the sines their fast path.
    q_seed_wrapped_ = q_seed;
    detail::wrap_to_pi(*chain_, q_seed_wrapped_);
    rng_.seed(config_.random_seed);  // the same question always gets the same answer
    result.position_error = result.rotation_error = std::numeric_limits<double>::infinity();
    result.iterations = result.restarts = 0;
    q_best_ = q_seed_wrapped_;
    detail::clamp_to_limits(*chain_, q_best_);
    double best_E = std::numeric_limits<double>::infinity();
    double best_distance = std::numeric_limits<double>::infinity();
    int solutions = 0;
    bool every_attempt_stalled = true;
    bool out_of_time = false;

    // Out of reach for certain: look for the nearest pose, briefly.
    Eigen::Vector3d first_joint = Eigen::Vector3d::Zero();
    if (chain_->dofs() > 0) first_joint = chain_->prev_T_joint(0).translation();
    const bool out_of_reach =
        (base_T_target.translation() - first_joint).norm() > chain_->reach() + config_.position_tolerance;
    const int attempts = out_of_reach ? std::min(config_.max_attempts, config_.attempts_when_out_of_reach)
                                      : config_.max_attempts;
    for (int attempt = 0; attempt < attempts; ++attempt) {
      if (attempt == 0) {
        q_attempt_start_ = q_seed_wrapped_;
        detail::clamp_to_limits(*chain_, q_attempt_start_);
      } else {
        detail::random_configuration(*chain_, rng_, q_attempt_start_);
        ++result.restarts;
      }
      const Attempt outcome = run_attempt(base_T_target, deadline, result.iterations);
      if (outcome.converged) {
        detail::wrap_near(*chain_, q_, q_seed);
        const double distance = (q_ - q_seed).squaredNorm();
        if (solutions == 0 || distance < best_distance) {
          best_distance = distance;
          q_best_ = q_;
        }
        if (++solutions >= config_.solutions_to_compare) break;
      } else if (solutions == 0 && outcome.E < best_E) {
        best_E = outcome.E;
        q_best_ = q_;
      }
      every_attempt_stalled &= outcome.stalled;
      if (outcome.out_of_time || Clock::now() >= deadline) {
        out_of_time = true;
        break;
      }
    }
    detail::wrap_near(*chain_, q_best_, q_seed);
    result.q = q_best_;
    // The verdict and the errors from the forward kinematics of the q that
    // is returned, not of the solver's internal one: moving continuous
    // joints near the seed rounds, and nothing else may be trusted blindly.
    forward_kinematics(*chain_, trial(), q_best_);
    const Vector6d e_returned = pose_error(trial().base_T_tool, base_T_target);
    record_errors(result, trial().base_T_tool, base_T_target);
    if (solutions > 0 && !within_tolerance(e_returned)) solutions = 0;
    if (solutions > 0) result.status = IkStatus::converged;
    else if (out_of_time) result.status = IkStatus::deadline;
    else if (out_of_reach || every_attempt_stalled) result.status = IkStatus::unreachable;
    else result.status = IkStatus::iteration_limit;
    return {};
  }

 private:
  struct Attempt {
    bool converged = false;
    bool stalled = false;
    bool out_of_time = false;
    double E = std::numeric_limits<double>::infinity();
  };

  static void record_errors(IkResult<N>& result, const Eigen::Isometry3d& base_T_tool,
                            const Eigen::Isometry3d& base_T_target) noexcept {
    const Vector6d e = pose_error(base_T_tool, base_T_target);
    result.position_error = e.template head<3>().norm();
    result.rotation_error = e.template tail<3>().norm();
  }

  bool within_tolerance(const Vector6d& e) const noexcept {
    return e.template head<3>().squaredNorm() <= config_.position_tolerance * config_.position_tolerance &&
           e.template tail<3>().squaredNorm() <= config_.rotation_tolerance * config_.rotation_tolerance;
  }

  bool near_tolerance(const Vector6d& e) const noexcept {
    constexpr double factor = 100.0;
    return e.template head<3>().norm() <= factor * config_.position_tolerance &&
           e.template tail<3>().norm() <= factor * config_.rotation_tolerance;
  }

  double weighted_error(const Vector6d& e) const noexcept {
    return 0.5 * e.dot(config_.weights.cwiseProduct(e));
  }

  /// One descent from q_attempt_start_; leaves its end point in q_ and current_.
  Attempt run_attempt(const Eigen::Isometry3d& base_T_target, typename Clock::time_point deadline,
                      int& iterations) noexcept {
    q_ = q_attempt_start_;
    compute_tool_jacobian(*chain_, current(), q_);
    Vector6d e = pose_error(current().base_T_tool, base_T_target);
    double E = weighted_error(e);
    double boost = 1.0;  // for non-adaptive policies: grows after rejected steps
    if constexpr (AdaptiveDampingPolicy<Damping>) {
      const auto& J = current().base_J_tool;
      double max_diagonal = 0.0;
      for (int i = 0; i < chain_->dofs(); ++i)
        max_diagonal = std::max(max_diagonal, J.col(i).dot(config_.weights.cwiseProduct(J.col(i))));
      damping_.start(E, max_diagonal);
    }
    Attempt outcome;
    double E_at_check = E;
    // An attempt that ends within 100 tolerances gets up to four times its
    // iterations: at a singular solution the last digits come slowly.
    int budget = config_.max_iterations_per_attempt;
    for (int it = 0; it < budget; ++it) {
      if (it == budget - 1 && budget < 4 * config_.max_iterations_per_attempt && near_tolerance(e))
        budget += config_.max_iterations_per_attempt;
      if (within_tolerance(e)) {
        outcome.converged = true;
        outcome.E = E;
        return outcome;
      }
      if (Clock::now() >= deadline) {
        outcome.out_of_time = true;
        break;
      }
      ++iterations;
      const double lambda = damping_.lambda(E) * boost;
      compute_step(e, lambda);
      q_trial_ = q_ + step_;
      detail::clamp_to_limits(*chain_, q_trial_);
      compute_tool_jacobian(*chain_, trial(), q_trial_);
      const Vector6d e_trial = pose_error(trial().base_T_tool, base_T_target);
      const double E_trial = weighted_error(e_trial);
      if (E_trial < E) {
        if constexpr (AdaptiveDampingPolicy<Damping>) {
          // Predicted decrease of the linear model: ½ Δqᵀ (λ Δq + g).
          const double predicted = 0.5 * step_.dot(lambda * step_ + gradient_);
          damping_.accepted(predicted > 0.0 ? (E - E_trial) / predicted : 0.0);
        }
        boost = 1.0;
        q_.swap(q_trial_);
        current_index_ = 1 - current_index_;
        e = e_trial;
        E = E_trial;
      } else {
        if constexpr (AdaptiveDampingPolicy<Damping>) damping_.rejected();
        else boost = std::min(boost * 4.0, 1e12);
      }
      // Stalled: less than 1 % progress over 10 iterations is a local minimum
      // (or a target out of reach); a restart is the better use of time.
      // Not so within 100 tolerances of the target: at a singular solution
      // the last digits come slowly, but they come.
      if (it % 10 == 9) {
        if (E > 0.99 * E_at_check && !near_tolerance(e)) {
          outcome.stalled = true;
          break;
        }
        E_at_check = E;
      }
    }
    outcome.converged = within_tolerance(e);
    outcome.E = E;
    return outcome;
  }

  /// step_ = (Jᵀ W J + λ I)⁻¹ Jᵀ W e, with joints frozen that sit on a limit
  /// and would be pushed past it; plus the optional null-space term.
  void compute_step(const Vector6d& e, double lambda) noexcept {
    const auto& J = current().base_J_tool;
    const int n = chain_->dofs();
    // Into a buffer, and a coefficient-wise product: at dynamic size Eigen
    // would otherwise make a temporary and a blocked product, both on the heap.
    weighted_J_.noalias() = config_.weights.asDiagonal() * J;
    gradient_.noalias() = weighted_J_.transpose() * e;
    hessian_.noalias() = J.transpose().lazyProduct(weighted_J_);
    hessian_.diagonal().array() += lambda;
    llt_.compute(hessian_);
    step_ = llt_.solve(gradient_);

    bool any_frozen = false;
    for (int i = 0; i < n; ++i) {
      const bool at_upper = q_[i] >= chain_->q_max()[i] && step_[i] > 0.0;
      const bool at_lower = q_[i] <= chain_->q_min()[i] && step_[i] < 0.0;
      frozen_[i] = at_upper || at_lower;
      any_frozen |= frozen_[i];
    }
    if (any_frozen) {
      for (int i = 0; i < n; ++i) {
        if (!frozen_[i]) continue;
        hessian_.row(i).setZero();
        hessian_.col(i).setZero();
        hessian_(i, i) = 1.0;
        gradient_[i] = 0.0;
      }
      llt_.compute(hessian_);
      step_ = llt_.solve(gradient_);
    }

    // Off for the last digits: its second-order pose error would fight them.
    if (config_.joint_limit_null_space_gain > 0.0 && !near_tolerance(e)) add_null_space_motion();
  }

  /// step_ += N v with v = −k ∇h, h = Σ ((q − mid) / range)² over the free
  /// limited joints, and N = I − J⁺ J for the damped pseudo-inverse
  /// J⁺ = (JᵀWJ + λI)⁻¹ JᵀW of this step (its factorisation is reused).
  void add_null_space_motion() noexcept {
    const auto& J = current().base_J_tool;
    for (int i = 0; i < chain_->dofs(); ++i) {
      null_motion_[i] = 0.0;
      if (!chain_->joint(i).limits.has_position_limits() || frozen_[i]) continue;
      const double range = chain_->q_max()[i] - chain_->q_min()[i];
      const double mid = 0.5 * (chain_->q_max()[i] + chain_->q_min()[i]);
      null_motion_[i] = -config_.joint_limit_null_space_gain * 2.0 * (q_[i] - mid) / (range * range);
    }
    const Vector6d Jv = J * null_motion_;
    null_gradient_.noalias() = J.transpose() * config_.weights.cwiseProduct(Jv);
    for (int i = 0; i < chain_->dofs(); ++i)
      if (frozen_[i]) null_gradient_[i] = 0.0;
    llt_.solveInPlace(null_gradient_);  // in place: no temporary at dynamic size
    step_ += null_motion_ - null_gradient_;
  }

  LevenbergMarquardt(const Chain<N>& chain, const IkConfig& config, const Damping& damping)
      : chain_(&chain),
        config_(config),
        damping_(damping),
        data_{KinematicsData<N>(chain), KinematicsData<N>(chain)},
        q_(chain.dofs()),
        q_trial_(chain.dofs()),
        q_best_(chain.dofs()),
        q_attempt_start_(chain.dofs()),
        q_seed_wrapped_(chain.dofs()),
        gradient_(chain.dofs()),
        step_(chain.dofs()),
        null_motion_(chain.dofs()),
        null_gradient_(chain.dofs()),
        frozen_(chain.dofs()),
        weighted_J_(6, chain.dofs()),
        hessian_(chain.dofs(), chain.dofs()),
        llt_(chain.dofs()),
        rng_(config.random_seed) {
    // Eigen leaves an uncomputed LLT's status indeterminate, and moving the
    // solver out of create() copies it: factor once so every member holds a value.
    frozen_.setConstant(false);
    hessian_.setIdentity();
    llt_.compute(hessian_);
  }


  KinematicsData<N>& current() noexcept { return data_[current_index_]; }
  KinematicsData<N>& trial() noexcept { return data_[1 - current_index_]; }

  const Chain<N>* chain_;
  IkConfig config_;
  Damping damping_;
  // Kinematics at the accepted point and at the trial point; accepting a
  // step swaps the pointers, not the buffers.
  // (An index, not pointers, so that the solver can be moved.)
  KinematicsData<N> data_[2];
  int current_index_ = 0;
  JointVector q_;
  JointVector q_trial_;
  JointVector q_best_;
  JointVector q_attempt_start_;
  JointVector q_seed_wrapped_;  ///< the seed with continuous joints in [−π, π)
  JointVector gradient_;
  JointVector step_;
  JointVector null_motion_;
  JointVector null_gradient_;
  Eigen::Matrix<bool, N, 1> frozen_;
  typename KinematicsData<N>::Jacobian weighted_J_;  ///< W J (6 × N)
  JointMatrix hessian_;
  Eigen::LLT<JointMatrix> llt_;
  std::mt19937_64 rng_;
};

}  // namespace duet
