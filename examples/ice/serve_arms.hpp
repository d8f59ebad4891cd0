// `duet-teleop --serve-arms`: duet's Bullet scene with both arms served as
// KinovaArm components and nothing else — no controller of duet's: whoever
// connects (the reference system's tools, a Python client, another
// duet-teleop with --driver ice) drives the arms. The world steps in real
// time; an arm without a command for `served_command_timeout_ms` stops, as
// the real arm's watchdog stops it.
#pragma once

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <expected>
#include <string>
#include <thread>
#include <vector>

#include "ice/ice_link.hpp"
#include "sim/bullet_driver.hpp"

namespace duet::ice {

inline std::atomic<bool> serve_interrupted{false};

/// Serves until `duration_s` of simulated time (0: until SIGINT or SIGTERM);
/// prints what the servers noted and, at the end, the calls served.
inline std::expected<void, std::string> serve_arms(sim::BulletDriver& simulator, const RoboCompConfig& config,
                                                   const Vec7& max_speed_left, const Vec7& max_speed_right,
                                                   double period_s, double duration_s) {
  auto servers = KinovaArmServers::serve(config, max_speed_left, max_speed_right);
  if (!servers) return std::unexpected(servers.error());
  std::signal(SIGINT, [](int) { serve_interrupted = true; });
  std::signal(SIGTERM, [](int) { serve_interrupted = true; });
  std::printf("serving the arms: left at '%s', right at '%s' (identity '%s')\n", config.left_arm_endpoints.c_str(),
              config.right_arm_endpoints.c_str(), config.arm_identity.c_str());
  std::fflush(stdout);
  std::vector<sim::CollisionEvent> collisions;
  std::vector<sim::GraspChange> grasps;
  std::vector<std::string> notes;
  DualJointState<7> state;
  (void)simulator.read_state(state);
  (*servers)->publish(state);
  const auto start = std::chrono::steady_clock::now();
  for (std::int64_t k = 1; !serve_interrupted && (duration_s <= 0.0 || static_cast<double>(k) * period_s <= duration_s);
       ++k) {
    Vec7 qd_left, qd_right;
    (*servers)->commands(std::chrono::steady_clock::now(), qd_left, qd_right);
    simulator.send_velocities(qd_left, qd_right);
    for (Side side : {Side::left, Side::right})
      simulator.send_gripper(side, GripperCommand{.closing = (*servers)->gripper(side), .active = true});
    collisions.clear();
    grasps.clear();
    simulator.step(collisions, grasps);
    (void)simulator.read_state(state);
    (*servers)->publish(state);
    notes.clear();
    (*servers)->take_notes(notes);
    for (const std::string& n : notes) std::printf("t=%.3f s: %s\n", simulator.time_s(), n.c_str());
    for (const sim::CollisionEvent& c : collisions)
      std::printf("t=%.3f s: %s collision: %s, %s\n", simulator.time_s(), c.self ? "self" : "environment",
                  c.body_a.c_str(), c.body_b.c_str());
    if (!notes.empty() || !collisions.empty()) std::fflush(stdout);
    std::this_thread::sleep_until(start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                              std::chrono::duration<double>(static_cast<double>(k) * period_s)));
  }
  std::printf("served %llu moveJointsWithSpeed calls (%llu refused) over %.1f s\n",
              static_cast<unsigned long long>((*servers)->commands_served()),
              static_cast<unsigned long long>((*servers)->commands_refused()), simulator.time_s());
  return {};
}

}  // namespace duet::ice
