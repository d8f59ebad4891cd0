// stop_tool_speed_bound against what it bounds, measured directly: from
// reachable limiter states of the Gen3 arm, the limiter's own brake is run
// tick by tick to rest, and the tool's motion between ticks (forward
// kinematics at consecutive positions: the chord is never longer than the
// arc) must never be faster than the bound, linear or angular. (The bound's
// allowance for the columns growing while the arm stops is there by
// derivation; these states do not need it: with it zeroed, they still pass.)

#include <algorithm>
#include <array>
#include <cmath>
#include <random>

#include <catch2/catch.hpp>

#include <duet/control/stop_tool_speed.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/safety/rate_limiter.hpp>

#include "support/dual_arm_robot.hpp"
#include "support/seed.hpp"

namespace {
using Vector7 = Eigen::Matrix<double, 7, 1>;
}  // namespace

TEST_CASE("stop_tool_speed_bound: the tool never moves faster than the bound at any tick of the limiter's brake "
          "(forward kinematics, tick to tick)",
          "[tool-cap][stop]") {
  static const duet::test::DualArmRobot robot;
  const duet::Chain<7>& chain = robot.arms.left;
  const Vector7 reach_from = duet::reach_from_joints(chain);
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  duet::KinematicsData<7> start(chain), before(chain), after(chain);
  double worst_linear = 0.0, worst_angular = 0.0;  // measured / bound, the largest
  int tight = 0;  // states whose bound is below 0.5 m/s (where a cap would use it)
  for (int trial = 0; trial < 2000; ++trial) {
    duet::RateLimiterConfig config;
    config.speed_cap = std::array{1.5, 1.0, 0.6}[static_cast<std::size_t>(trial % 3)];
    config.jerk = std::array{200.0, 100.0, 400.0}[static_cast<std::size_t>(trial / 3 % 3)];
    const double dt = 0.001;
    auto limiter = *duet::RateLimiter<7>::create(*duet::make_rate_limits(chain, config), dt);
    Vector7 q;
    for (int i = 0; i < 7; ++i) {
      const double lo = std::isfinite(chain.q_min()[i]) ? chain.q_min()[i] : -M_PI;
      const double hi = std::isfinite(chain.q_max()[i]) ? chain.q_max()[i] : M_PI;
      q[i] = lo + (hi - lo) * u(rng);
    }
    REQUIRE(limiter.reset(q));
    // A reachable state: a random command stream through the limiter, slow
    // on some joints and fast on others (contributions that cancel).
    Vector7 cmd, out;
    const int steps = std::uniform_int_distribution<int>(1, 300)(rng);
    const double scale = 0.05 + 1.5 * u(rng) * u(rng);
    for (int k = 0; k < steps; ++k) {
      if (k % 37 == 0)
        for (int i = 0; i < 7; ++i) cmd[i] = scale * (2.0 * u(rng) - 1.0);
      (void)limiter.limit(cmd, out);
    }
    // J at the tick's start: one period before the limiter's position.
    duet::compute_tool_jacobian(chain, start, (limiter.position() - dt * limiter.velocity()).eval());
    const duet::ToolSpeedBound bound = duet::stop_tool_speed_bound(chain, reach_from, start.base_J_tool, limiter, dt);
    if (bound.linear < 0.5) ++tight;
    // The oracle: brake to rest, tick by tick.
    duet::forward_kinematics(chain, before, limiter.position());
    int ticks = 0;
    double fastest = 0.0, fastest_turn = 0.0;
    while (!(limiter.velocity().isZero(0.0) && limiter.acceleration().isZero(0.0)) && ticks < 100000) {
      (void)limiter.brake(out);
      duet::forward_kinematics(chain, after, limiter.position());
      fastest = std::max(fastest, (after.base_T_tool.translation() - before.base_T_tool.translation()).norm() / dt);
      const Eigen::AngleAxisd turn(before.base_T_tool.linear().transpose() * after.base_T_tool.linear());
      fastest_turn = std::max(fastest_turn, std::abs(turn.angle()) / dt);
      std::swap(before, after);
      ++ticks;
    }
    REQUIRE(ticks < 100000);
    CAPTURE(trial, steps, scale, bound.linear, bound.angular, fastest, fastest_turn, ticks);
    REQUIRE(fastest <= bound.linear * (1.0 + 1e-9) + 1e-12);
    REQUIRE(fastest_turn <= bound.angular * (1.0 + 1e-9) + 1e-9);
    if (fastest > 1e-3) worst_linear = std::max(worst_linear, fastest / bound.linear);
    if (fastest_turn > 1e-3) worst_angular = std::max(worst_angular, fastest_turn / bound.angular);
  }
  WARN("largest measured / bound: linear " << worst_linear << ", angular " << worst_angular << "; states with a bound under 0.5 m/s: " << tight);
  // Not vacuous: some stops come within a small factor of it, and it is
  // tight enough to pass slow states without a simulated stop.
  CHECK(worst_linear > 0.2);
  CHECK(worst_angular > 0.2);
  CHECK(tight > 100);
}
