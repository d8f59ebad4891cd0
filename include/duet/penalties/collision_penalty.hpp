#pragma once
/// @file
/// Self-collision and configured obstacles as a `Penalty`: the velocity
/// damper of `SelfCollisionDamper` on both arms' command, damping only the
/// arms that are ACTIVE (the other arm's motion still counts in every row).
/// Obstacles are root geometries of the same collision model, so the table
/// gets the same rows, the same ds_min guarantee and the same sweep bound as
/// the torso; the feedback tells them apart.

#include <expected>

#include <duet/control/penalty.hpp>
#include <duet/penalties/self_collision.hpp>

namespace duet {

template <int N>
class CollisionPenalty {
 public:
  static std::expected<CollisionPenalty, InputError> create(const CollisionModel& model, int dofs_per_arm,
                                                            const SelfCollisionConfig& config = {}) {
    auto damper = SelfCollisionDamper<N>::create(model, dofs_per_arm, config);
    if (!damper) return std::unexpected(damper.error());
    return CollisionPenalty(std::move(*damper));
  }

  PenaltyOutcome apply(const PenaltyInput<N>& in, DualCommand<N>& qd) noexcept {
    PenaltyOutcome outcome;
    outcome.left_cause = outcome.right_cause = FeedbackCause::self_collision;
    outcome.index_is_pair = true;
    if (!in.left_active && !in.right_active) return outcome;
    const DampedArms damped = in.left_active && in.right_active ? DampedArms::both
                              : in.left_active                  ? DampedArms::left
                                                                : DampedArms::right;
    last_ = damper_.apply(in.collision_model, in.collision_data, in.robot, in.left, in.right, qd, in.dt, damped);
    if (last_.stopped()) {
      outcome.stop = true;
      return outcome;
    }
    const int pair = last_.limiting_pair >= 0 ? last_.limiting_pair : in.collision_data.closest_pair;
    if (pair >= 0) {
      const auto& model_pair = in.collision_model.pairs()[static_cast<std::size_t>(pair)];
      const FeedbackCause cause =
          in.collision_model.is_environment_pair(model_pair) ? FeedbackCause::environment : FeedbackCause::self_collision;
      outcome.left_cause = outcome.right_cause = cause;
      outcome.left_index = outcome.right_index = pair;
    }
    return outcome;
  }

  /// The damper's result of the last tick (rows, scale, limiting pair).
  [[nodiscard]] const SelfCollisionResult& last_result() const noexcept { return last_; }
  [[nodiscard]] const SelfCollisionDamper<N>& damper() const noexcept { return damper_; }

 private:
  explicit CollisionPenalty(SelfCollisionDamper<N> damper) noexcept : damper_(std::move(damper)) {}
  SelfCollisionDamper<N> damper_;
  SelfCollisionResult last_{};
};

}  // namespace duet
