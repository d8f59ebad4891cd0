// The kinematics a control tick calls allocate nothing: a counting global
// operator new, and Eigen's own malloc guard (EIGEN_RUNTIME_NO_MALLOC).
// Its own binary, because it replaces the global allocator.

// Release builds define NDEBUG, which would silence Eigen's guard (an
// eigen_assert): keep assertions on in this test.
#undef NDEBUG
#define EIGEN_RUNTIME_NO_MALLOC
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <new>
#include <random>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/duet.hpp>

#include "support/paths.hpp"
#include "support/random_chain.hpp"
#include "support/seed.hpp"

namespace {
std::atomic<long> g_allocations{0};
}

// The replaced operators pair malloc with free on purpose; g++ 12 cannot see
// that every new here is one of them.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif

void* operator new(std::size_t size) {
  ++g_allocations;
  if (void* p = std::malloc(size ? size : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return operator new(size); }
void* operator new(std::size_t size, std::align_val_t align) {
  ++g_allocations;
  const std::size_t a = static_cast<std::size_t>(align);
  if (void* p = std::aligned_alloc(a, (size + a - 1) / a * a)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size, std::align_val_t align) { return operator new(size, align); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

namespace {

/// Allocations made by `work` through operator new, with Eigen's heap
/// forbidden meanwhile (a forbidden Eigen allocation aborts the test).
template <class F>
long allocations_during(F&& work) {
  Eigen::internal::set_is_malloc_allowed(false);
  const long before = g_allocations.load();
  work();
  const long after = g_allocations.load();
  Eigen::internal::set_is_malloc_allowed(true);
  return after - before;
}

template <int N>
void run_tick_kinematics(const duet::Chain<N>& chain, duet::KinematicsData<N>& data,
                         const std::vector<typename duet::Chain<N>::JointVector>& qs, double& sink) {
  for (const auto& q : qs) {
    duet::compute_tool_jacobian(chain, data, q);
    duet::tool_jacobian_in_tool_frame(data);
    duet::update_link_frames(chain, data);
    sink += duet::manipulability(data) + data.base_T_tool.translation().x();
  }
}

}  // namespace

TEST_CASE("The allocation counter sees allocations (negative control)", "[no-alloc]") {
  CHECK(allocations_during([] { std::vector<int> v(100); (void)v; }) > 0);
}

TEST_CASE("Kinematics of a fixed-size chain allocate nothing", "[no-alloc]") {
  std::mt19937_64 rng(duet::test::seed());
  auto chain = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  duet::Gen3Data data(*chain);
  std::vector<duet::Gen3Chain::JointVector> qs;
  for (int i = 0; i < 100; ++i) qs.push_back(duet::test::random_configuration(*chain, rng));
  double sink = 0;
  CHECK(allocations_during([&] { run_tick_kinematics(*chain, data, qs, sink); }) == 0);
  CHECK(std::isfinite(sink));
}

TEST_CASE("Kinematics of a dynamic-size chain allocate nothing after Data", "[no-alloc]") {
  std::mt19937_64 rng(duet::test::seed());
  for (int c = 0; c < 20; ++c) {
    const auto random = duet::test::random_chain(rng, 2, 9);
    CAPTURE(c, random.urdf);
    auto chain = duet::UrdfDescription::from_string(random.urdf)->chain(random.base, random.tip);
    REQUIRE(chain);
    duet::DynamicData data(*chain);
    std::vector<Eigen::VectorXd> qs;
    for (int i = 0; i < 20; ++i) qs.push_back(duet::test::random_configuration(*chain, rng));
    double sink = 0;
    CHECK(allocations_during([&] { run_tick_kinematics(*chain, data, qs, sink); }) == 0);
    CHECK(std::isfinite(sink));
  }
}

TEST_CASE("IK solves and resolved-rate steps allocate nothing after construction", "[no-alloc][ik]") {
  std::mt19937_64 rng(duet::test::seed());
  auto chain = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  duet::IkConfig config;
  config.timeout = std::chrono::seconds(10);  // behaviour, not speed: a busy machine must not miss a solve
  config.joint_limit_null_space_gain = 0.5;   // the optional path too
  auto ik = duet::LevenbergMarquardt<7, duet::damping::Adaptive>::create(*chain, config).value();
  duet::IkConfig default_untimed;  // the default config but the deadline, for the same reason
  default_untimed.timeout = std::chrono::seconds(10);
  auto ik_default = duet::LevenbergMarquardt<7, duet::damping::Sugihara>::create(*chain, default_untimed).value();
  duet::ResolvedRate<7> rrmc(*chain);
  duet::Gen3Data data(*chain);
  std::vector<Eigen::Isometry3d> targets;
  std::vector<duet::Gen3Chain::JointVector> seeds;
  for (int i = 0; i < 50; ++i) {
    duet::Gen3Chain::JointVector q;
    duet::detail::random_configuration(*chain, rng, q);
    duet::forward_kinematics(*chain, data, q);
    targets.push_back(data.base_T_tool);
    duet::detail::random_configuration(*chain, rng, q);
    seeds.push_back(q);
  }
  Eigen::Isometry3d unreachable = Eigen::Isometry3d::Identity();
  unreachable.translation() << 3.0, 0.0, 0.0;
  int converged = 0;
  CHECK(allocations_during([&] {
          for (std::size_t i = 0; i < targets.size(); ++i) {
            converged += ik.solve(targets[i], seeds[i])->converged();
            converged += ik_default.solve(targets[i], seeds[i])->converged();
            auto step = rrmc.step(seeds[i], targets[i]);
            converged += step && step->qd.allFinite();
          }
          converged -= ik_default.solve(unreachable, seeds[0])->converged();
        }) == 0);
  CHECK(converged == 150);

  // The dynamic-size versions, after their constructors.
  auto dynamic = duet::load_chain(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(dynamic);
  auto dynamic_ik = duet::LevenbergMarquardt<Eigen::Dynamic>::create(*dynamic, config).value();
  duet::ResolvedRate<Eigen::Dynamic> dynamic_rrmc(*dynamic);
  std::vector<Eigen::VectorXd> dynamic_seeds(seeds.begin(), seeds.end());
  // Their results own a VectorXd, so they are solved into results that
  // keep their storage from call to call.
  duet::IkResult<Eigen::Dynamic> dynamic_solution;
  duet::ResolvedRateResult<Eigen::Dynamic> dynamic_step;
  dynamic_solution.q.resize(7);
  dynamic_step.qd.resize(7);
  int dynamic_converged = 0;
  CHECK(allocations_during([&] {
          for (std::size_t i = 0; i < targets.size(); ++i) {
            dynamic_converged += dynamic_ik.solve(targets[i], dynamic_seeds[i], dynamic_solution).has_value() &&
                                 dynamic_solution.converged();
            dynamic_converged += dynamic_rrmc.step(dynamic_seeds[i], targets[i], dynamic_step).has_value();
          }
        }) == 0);
  CHECK(dynamic_converged == 100);

  // Chains of every size up to 9 joints, where Eigen would switch from its
  // lazy small-matrix products to blocked ones that could allocate.
  for (int c = 0; c < 12; ++c) {
    const auto random = duet::test::random_chain(rng, 6, 9);
    CAPTURE(c, random.urdf);
    auto chain_c = duet::UrdfDescription::from_string(random.urdf)->chain(random.base, random.tip);
    REQUIRE(chain_c);
    auto ik_c = duet::LevenbergMarquardt<Eigen::Dynamic, duet::damping::Adaptive>::create(*chain_c, config).value();
    duet::ResolvedRate<Eigen::Dynamic> rrmc_c(*chain_c);
    duet::DynamicData data_c(*chain_c);
    const Eigen::VectorXd q_target = duet::test::random_configuration(*chain_c, rng);
    const Eigen::VectorXd q_seed = duet::test::random_configuration(*chain_c, rng);
    duet::forward_kinematics(*chain_c, data_c, q_target);
    const Eigen::Isometry3d target_c = data_c.base_T_tool;
    duet::IkResult<Eigen::Dynamic> solution_c;
    duet::ResolvedRateResult<Eigen::Dynamic> step_c;
    solution_c.q.resize(chain_c->dofs());
    step_c.qd.resize(chain_c->dofs());
    bool solved = false;
    CHECK(allocations_during([&] {
            solved = ik_c.solve(target_c, q_seed, solution_c).has_value() &&
                     rrmc_c.step(q_seed, target_c, step_c).has_value();
          }) == 0);
    CHECK(solved);
  }
}

TEST_CASE("Safety and time parts allocate nothing per tick", "[no-alloc][safety]") {
  using Clock = duet::TestClock;
  duet::DeadManFsm<Clock> fsm;
  duet::PoseCommandValidator<Clock> validator;
  duet::EnablingDevice grip;
  duet::RateLimits<14> stop_limits;  // both arms' joints, Gen3-like
  stop_limits.position_min.setConstant(-10.0);
  stop_limits.position_max.setConstant(10.0);
  stop_limits.velocity_max.setConstant(1.3963);
  stop_limits.acceleration_max.setConstant(8.6);
  stop_limits.jerk_max.setConstant(200.0);
  auto stop_limiter = duet::RateLimiter<14>::create(stop_limits, 1e-3);
  REQUIRE(stop_limiter);
  duet::StopProfile<14> stop;
  duet::TimestampBuffer<Eigen::Matrix<double, 7, 1>, 256, Clock> joints;
  duet::SpscQueue<Eigen::Matrix<double, 7, 1>, 16> queue;
  duet::LatestValue<Eigen::Isometry3d> latest;
  using V14 = Eigen::Matrix<double, 14, 1>;
  Eigen::Matrix<double, 7, 1> q = Eigen::Matrix<double, 7, 1>::Zero(), out;
  Eigen::Isometry3d target = Eigen::Isometry3d::Identity(), read;
  V14 qd = V14::Constant(0.5);
  int active_ticks = 0;
  CHECK(allocations_during([&] {
          for (int k = 0; k < 2000; ++k) {
            Clock::advance(std::chrono::milliseconds(1));
            const auto now = Clock::now();
            fsm.robot_state_received(now);
            if (k % 11 == 0) (void)fsm.heartbeat({.received_at = now, .stamp = now - std::chrono::milliseconds(2)});
            if (k == 700) (void)fsm.heartbeat({.received_at = now, .stamp = now + std::chrono::seconds(60)});  // rejected
            fsm.enable_device(grip.update(k < 20 ? 0.0 : k < 1500 ? 0.7 : 0.0));
            if (k == 1600) fsm.fault();
            if (k == 1700) fsm.clear_fault();
            target.translation().x() += 1e-4;
            (void)validator.check(now, target, now);
            if (k == 900) (void)validator.check(now - std::chrono::seconds(1), target, now);  // stamp_stale
            (void)duet::ClockOffset<Clock>{std::chrono::nanoseconds(5)}.to_local(now.time_since_epoch());
            q.array() += 1e-3;
            joints.insert(now, q, now);
            (void)joints.lookup(now - std::chrono::microseconds(1500));
            queue.try_push(q);
            queue.try_pop(out);
            latest.publish(target);
            latest.read(read);
            const auto transition = fsm.update(now, stop.finished());
            if (fsm.active()) (void)stop_limiter->limit(V14::Constant(0.5), qd);
            if (transition && transition->from == duet::ArmState::active) stop.start(*stop_limiter);
            if (!fsm.active()) (void)stop.tick(qd);
            active_ticks += fsm.active();
            (void)fsm.why_not_enabled();
          }
        }) == 0);
  CHECK(active_ticks > 1000);
}

TEST_CASE("The rate limiter and the tool speed cap allocate nothing per tick", "[no-alloc][safety][rate]") {
  const auto chain = duet::load_chain<7>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  const auto limits = duet::make_rate_limits(*chain, duet::RateLimiterConfig{});
  REQUIRE(limits);
  auto limiter = duet::RateLimiter<7>::create(*limits, 1e-3);
  REQUIRE(limiter);
  // The dynamic-size limiter allocates its vectors once, at creation.
  const auto dynamic_chain = duet::load_chain<Eigen::Dynamic>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(dynamic_chain);
  auto dynamic_limiter = duet::RateLimiter<Eigen::Dynamic>::create(*duet::make_rate_limits(*dynamic_chain, duet::RateLimiterConfig{}), 1e-3);
  REQUIRE(dynamic_limiter);
  Eigen::VectorXd dynamic_out(7), dynamic_command(7);
  duet::Gen3Data data(*chain);
  const duet::ToolSpeedCap cap = *duet::ToolSpeedCap::create(0.25, 1.0);
  using Vector7 = Eigen::Matrix<double, 7, 1>;
  Vector7 command, out;
  int limited = 0;
  CHECK(allocations_during([&] {
          (void)limiter->reset(Vector7::Zero());
          (void)dynamic_limiter->reset(Eigen::Matrix<double, 7, 1>::Zero());
          for (int k = 0; k < 5000; ++k) {
            command.setConstant(k % 1000 < 500 ? 2.0 : -2.0);  // beyond the limits, into the position limits
            if (k == 4000) command[3] = std::nan("");
            duet::compute_tool_jacobian(*chain, data, limiter->position());
            (void)cap.apply(data.base_J_tool, command);
            limited += limiter->limit(command, out).limited_by != duet::RateLimit::none;
            dynamic_command = command;
            (void)dynamic_limiter->limit(dynamic_command, dynamic_out);
          }
        }) == 0);
  CHECK(limited > 500);  // the limits were at work, not only passing commands on
  CHECK(dynamic_out.isApprox(out));
}

TEST_CASE("A self-collision pass and the damper allocate nothing", "[no-alloc][collision]") {
  const auto description = duet::UrdfDescription::from_file(duet::test::robot_file("dual_arm.urdf"));
  REQUIRE(description);
  const auto robot = duet::load_dual_arm<7>(*description, "left_base_link", "left_tool_frame", "right_base_link",
                                            "right_tool_frame");
  REQUIRE(robot);
  const auto allowed = duet::AllowedCollisions::from_srdf(duet::test::robot_file("dual_arm.srdf"));
  REQUIRE(allowed);
  const auto model = duet::CollisionModel::build(*description, *robot, *allowed);
  REQUIRE(model);
  duet::KinematicsData<7> left(robot->left), right(robot->right);
  auto damper = *duet::SelfCollisionDamper<7>::create(*model, 7);
  duet::CollisionData data = damper.make_data(*model);
  std::mt19937_64 rng(duet::test::seed());
  using Vector7 = Eigen::Matrix<double, 7, 1>;
  std::vector<Vector7> qs_left(200), qs_right(200);
  for (std::size_t i = 0; i < qs_left.size(); ++i) {
    duet::detail::random_configuration(robot->left, rng, qs_left[i]);
    duet::detail::random_configuration(robot->right, rng, qs_right[i]);
  }
  Eigen::Matrix<double, 14, 1> qd;
  int near = 0, colliding = 0, rows = 0;
  const auto pass = [&](std::size_t i) {
    duet::forward_kinematics(robot->left, left, qs_left[i]);
    duet::update_link_frames(robot->left, left);
    duet::forward_kinematics(robot->right, right, qs_right[i]);
    duet::update_link_frames(robot->right, right);
    duet::place_geometries(*model, data, *robot, left, right);
    colliding += !duet::compute_distances(*model, data);
    near += data.near_pairs;
    qd.setConstant(0.3);
    rows += damper.apply(*model, data, *robot, left, right, qd, 1e-3).rows;
    qd.setConstant(0.3);
    rows += damper.apply(*model, data, *robot, left, right, qd, 1e-3, duet::DampedArms::left).rows;
  };
  pass(0);
  CHECK(allocations_during([&] {
          for (std::size_t i = 0; i < qs_left.size(); ++i) pass(i);
        }) == 0);
  CHECK(near > 500);
  CHECK(colliding > 0);  // the penetration path ran too
  CHECK(rows > 100);
}

namespace {
/// The dual-arm controller with every duet penalty and the tool cap on, in
/// closed loop with a kinematic robot; the operator moves both hands towards
/// each other and down towards a table, so rows, the guard and the monitor
/// all work. Returns the allocations of the ticking loop (inputs included).
/// The tool cap is `max_tool_speed` [m/s]: near it, the cap's look-ahead
/// simulates the stop instead of bounding it (counted once, with a probe
/// counter since removed: about twice a tick at 0.25 m/s and at 0.05 m/s).
template <int N>
long controller_allocations(int& ticks_with_rows, int& active_ticks, double max_tool_speed) {
  const auto description = *duet::UrdfDescription::from_file(duet::test::robot_file("dual_arm.urdf"));
  const auto robot = *duet::load_dual_arm<N>(description, "left_base_link", "left_tool_frame", "right_base_link",
                                             "right_tool_frame");
  const auto allowed = *duet::AllowedCollisions::from_srdf(duet::test::robot_file("dual_arm.srdf"));
  Eigen::Isometry3d table = Eigen::Isometry3d::Identity();
  table.translation() << 0.75, 0.0, 0.725;
  const duet::Obstacle obstacles[] = {{"table", table, {duet::ShapeType::box, 0, 0, {0.8, 1.2, 0.05}}}};
  const auto model = *duet::CollisionModel::build(description, robot, allowed, obstacles);
  duet::ControllerConfig<> config;
  config.tool_speed_cap.enabled = true;
  config.tool_speed_cap.max_linear_speed = max_tool_speed;
  auto controller = duet::DualArmController<N, std::chrono::steady_clock, duet::JointLimitPenalty<N>,
                                            duet::SingularityPenalty<N>, duet::CollisionPenalty<N>>::
      create(robot, model, config, *duet::JointLimitPenalty<N>::create(), *duet::SingularityPenalty<N>::create(robot),
             *duet::CollisionPenalty<N>::create(model, robot.left.dofs()));
  REQUIRE(controller);
  auto out = controller->make_output();
  typename duet::Chain<N>::JointVector q_left(robot.left.dofs()), q_right(robot.right.dofs());
  q_left << 0.0, -0.3, 0.0, 1.2, 0.0, 0.6, 0.0;
  q_right = q_left;
  duet::OperatorSample sample;
  const auto t0 = std::chrono::steady_clock::time_point{} + std::chrono::hours(1);
  ticks_with_rows = active_ticks = 0;
  return allocations_during([&] {
    for (int k = 0; k < 4000; ++k) {
      const auto now = t0 + std::chrono::milliseconds(k);
      (void)controller->set_robot_state(now, q_left, q_right);
      if (k % 11 == 0) {
        const double s = std::clamp((k - 300) / 3000.0, 0.0, 1.0);
        sample.left.grip = sample.right.grip = k < 100 ? 0.0 : 0.7;
        sample.left.trigger = sample.right.trigger = s;
        // Both hands inwards (towards each other) and down (towards the table).
        sample.left.vr_world_T_hand.translation() << 0.1 * s, -0.4 * s, -0.3 * s;
        sample.right.vr_world_T_hand.translation() << 0.1 * s, 0.4 * s, -0.3 * s;
        (void)controller->set_operator(now, now, sample);
      }
      (void)controller->tick(now, out);
      q_left += config.period_s * out.left.qd;
      q_right += config.period_s * out.right.qd;
      active_ticks += out.left.state == duet::ArmState::active && out.right.state == duet::ArmState::active;
      ticks_with_rows += controller->template penalty<2>().last_result().rows > 0;
    }
  });
}
}  // namespace

TEST_CASE("The dual-arm controller's tick allocates nothing, fixed and dynamic size, every penalty on",
          "[no-alloc][controller]") {
  int rows = 0, active = 0;
  for (const double cap : {0.25, 0.05}) {
    INFO("tool cap " << cap << " m/s");
    CHECK(controller_allocations<7>(rows, active, cap) == 0);
    INFO("fixed: ticks with damper rows " << rows << ", both ACTIVE " << active);
    CHECK(active > 3000);  // following the operator, not stopped
    // (This scenario keeps every pair beyond di, so the damper's rows are
    // covered by "A self-collision pass and the damper allocate nothing".)
    CHECK(controller_allocations<Eigen::Dynamic>(rows, active, cap) == 0);
    INFO("dynamic: ticks with damper rows " << rows << ", both ACTIVE " << active);
    CHECK(active > 3000);
  }
}
