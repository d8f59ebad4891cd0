// 02 — the dual-arm controller, composed with a penalty of your own.
//
//   02_dual_arm_controller dual_arm.urdf dual_arm.srdf
//
// Builds the controller from duet's penalties plus `WristSpeedPenalty`
// (below), then drives it for two seconds with a scripted operator that
// moves the left hand 10 cm forward, against a kinematic robot.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>

#include <duet/control/dual_arm_controller.hpp>
#include <duet/penalties/collision_penalty.hpp>
#include <duet/penalties/joint_limit_penalty.hpp>
#include <duet/penalties/singularity_penalty.hpp>

// A user penalty: the last joint (the wrist) at most 0.5 rad/s. Any type
// with a noexcept apply(PenaltyInput, qd) -> PenaltyOutcome will do.
struct WristSpeedPenalty {
  double max_speed = 0.5;  // [rad/s]
  duet::PenaltyOutcome apply(const duet::PenaltyInput<7>&, duet::DualCommand<7>& qd) noexcept {
    for (int j : {6, 13}) qd[j] = std::clamp(qd[j], -max_speed, max_speed);
    return {.left_index = 6, .right_index = 6};
  }
};
static_assert(duet::Penalty<WristSpeedPenalty, 7>);
static_assert(duet::Penalty<duet::CollisionPenalty<7>, 7> && duet::Penalty<duet::JointLimitPenalty<7>, 7> &&
              duet::Penalty<duet::SingularityPenalty<7>, 7>);
struct MayThrow {  // not a penalty: the tick may not throw
  duet::PenaltyOutcome apply(const duet::PenaltyInput<7>&, duet::DualCommand<7>&) { return {}; }
};
static_assert(!duet::Penalty<MayThrow, 7>);

int main(int argc, char** argv) {
  if (argc != 3) return std::cerr << "usage: " << argv[0] << " dual_arm.urdf dual_arm.srdf\n", 2;
  auto description = duet::UrdfDescription::from_file(argv[1]);
  if (!description) return std::cerr << description.error().what() << "\n", 1;
  auto robot = duet::load_dual_arm<7>(*description, "left_base_link", "left_tool_frame", "right_base_link",
                                      "right_tool_frame");
  auto allowed = duet::AllowedCollisions::from_srdf(argv[2]);
  if (!robot || !allowed) return std::cerr << "cannot load the robot\n", 1;
  Eigen::Isometry3d table = Eigen::Isometry3d::Identity();
  table.translation() << 0.75, 0.0, 0.725;
  const duet::Obstacle obstacles[] = {{"table", table, {duet::ShapeType::box, 0, 0, {0.8, 1.2, 0.05}}}};
  auto model = duet::CollisionModel::build(*description, *robot, *allowed, obstacles);
  if (!model) return std::cerr << model.error().what() << "\n", 1;

  const duet::ControllerConfig<> config;  // the defaults: 1 kHz, the Gen3's limits
  auto controller = duet::DualArmController<7, std::chrono::steady_clock, duet::JointLimitPenalty<7>,
                                            duet::SingularityPenalty<7>, duet::CollisionPenalty<7>,
                                            WristSpeedPenalty>::
      create(*robot, *model, config, *duet::JointLimitPenalty<7>::create(),
             *duet::SingularityPenalty<7>::create(*robot), *duet::CollisionPenalty<7>::create(*model, 7), {});
  if (!controller) return std::cerr << controller.error().what() << "\n", 1;

  // A kinematic robot at a comfortable pose; the operator holds both grips
  // after a release (the dead-man needs one) and moves the left hand.
  Eigen::Matrix<double, 7, 1> q_left, q_right;
  q_left << 0.0, -0.3, 0.0, 1.2, 0.0, 0.6, 0.0;  // clear of the table
  q_right = q_left;
  auto out = controller->make_output();
  const auto t0 = std::chrono::steady_clock::now();
  duet::OperatorSample sample;
  for (int k = 0; k < 2000; ++k) {
    const auto now = t0 + std::chrono::milliseconds(k);
    (void)controller->set_robot_state(now, q_left, q_right);
    if (k % 11 == 0) {  // about 90 Hz
      const double grip = k < 50 ? 0.0 : 0.7;
      sample.left.grip = sample.right.grip = grip;
      sample.left.vr_world_T_hand.translation() << 0.1 * std::min(1.0, std::max(0.0, (k - 200) / 1000.0)), 0, 0;
      (void)controller->set_operator(now, now, sample);
    }
    if (controller->tick(now, out) == duet::TickStatus::monitor_stop) std::cerr << "monitor stop\n";
    q_left += config.period_s * out.left.qd;  // the robot follows the command
    q_right += config.period_s * out.right.qd;
    if (k % 250 == 0)
      std::cout << "t=" << k << " ms  left " << duet::to_string(out.left.feedback.cause)
                << " (haptic " << out.left.feedback.intensity << ")  tick " << out.compute_time.count() << " ns\n";
  }
  return out.left.state == duet::ArmState::active ? 0 : 1;
}
