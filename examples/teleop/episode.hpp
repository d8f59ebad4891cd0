// One episode of the app: a task, a driver (the Bullet simulator or the
// emulated Gen3), an operator source, a fresh controller, the 1 kHz loop
// between them, and the episode's logs. The loop knows the driver only
// through `EpisodeDriver`.
//
// The loop, each millisecond of simulated time:
//   driver state → controller.set_robot_state
//   operator samples that arrived → controller.set_operator
//   controller.tick → driver.send_velocities / send_gripper → world step
//   feedback → operator; a row and the events → the logs
#pragma once

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <expected>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include "sim/bullet_driver.hpp"
#include "sim/task_scripts.hpp"
#include "teleop/episode_clouds.hpp"
#include "teleop/kinematic_driver.hpp"
#include "teleop/lab.hpp"
#include "teleop/operator_source.hpp"
#include "teleop/replay_file.hpp"
#include "teleop/run_log.hpp"
#include "ice/robocomp_config.hpp"
#if DUET_WITH_ICE
#include "ice/ice_drivers.hpp"
#endif

namespace duet::teleop {

/// The controller's computation time per tick, over one or more episodes.
class TickStatistics {
 public:
  void add(std::chrono::nanoseconds t) { us_.push_back(static_cast<float>(static_cast<double>(t.count()) * 1e-3)); }
  void merge(const TickStatistics& other) { us_.insert(us_.end(), other.us_.begin(), other.us_.end()); }
  [[nodiscard]] std::size_t count() const noexcept { return us_.size(); }
  [[nodiscard]] double mean_us() const {
    double sum = 0.0;
    for (float x : us_) sum += x;
    return us_.empty() ? 0.0 : sum / static_cast<double>(us_.size());
  }
  [[nodiscard]] double percentile_us(double p) const {
    if (us_.empty()) return 0.0;
    std::vector<float> sorted = us_;
    const auto k = static_cast<std::size_t>(std::ceil(p * static_cast<double>(sorted.size()))) - 1;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(k), sorted.end());
    return sorted[k];
  }
  [[nodiscard]] double max_us() const { return us_.empty() ? 0.0 : *std::max_element(us_.begin(), us_.end()); }

 private:
  std::vector<float> us_;
};

struct EpisodeRequest {
  sim::Task task = sim::Task::pencil;
  std::uint64_t seed = 1;
  int rep = 0;
  std::string source = "scripted";  ///< scripted, adversarial, replay, ice (the reference system's VR front-end)
  /// sim (Bullet), kinematic (the emulated Gen3: the task is not judged),
  /// sim-ice (Bullet behind KinovaArm servers, driven over Ice), ice (remote
  /// KinovaArm components: not judged)
  std::string driver = "sim";
  std::string replay_file;
  std::string record_file;  ///< a prefix: <prefix>-<task>-s<seed>.txt
  std::vector<Fault> faults;
  bool realtime = false;
  double extra_time_s = 10.0;  ///< the episode times out this long after the operator's script ends
  double success_hold_s = 0.5; ///< success must hold this long (objects at rest, nothing held)
  double duration_s = 0.0;     ///< > 0: the episode ends after this long, success or not
  ice::RoboCompConfig robocomp;  ///< the middleware's endpoints (source ice, drivers sim-ice and ice)
  /// --cloud: the rig's sensors simulated (driver sim only) and their fused
  /// clouds written to the episode's folder (teleop/episode_clouds.hpp).
  std::optional<perception::CloudPipelineConfig> cloud;
};

struct EpisodeSummary {
  bool judged = true;  ///< false: the driver cannot tell success (no physics); success and timeout are false
  bool success = false;
  int self_collisions = 0;
  int env_collisions = 0;
  bool timeout = false;
  double completion_s = 0.0;
  TickStatistics ticks;
  std::vector<std::string> safety_events;
  std::string why;  ///< the scene's account of the result
  double simulated_s = 0.0;
};

/// What the episode loop needs of a driver: the RobotDriver concept, and
/// what a driver that owns its time has besides — a fixed step of its world
/// (reporting the collisions that began and the grasps made or released),
/// the task's scene (the operator's script is made from it) and whether the
/// scene's success test means anything (`judges_task`).
template <class D>
concept EpisodeDriver =
    RobotDriver<D> && requires(D& driver, const D& const_driver, std::vector<sim::CollisionEvent>& collisions,
                               std::vector<sim::GraspChange>& grasps) {
      driver.step(collisions, grasps);
      { const_driver.scene() } -> std::same_as<const sim::TaskScene&>;
      { const_driver.time_s() } -> std::convertible_to<double>;
      { D::judges_task } -> std::convertible_to<bool>;
    };

/// Set by SIGINT / SIGTERM (duet-teleop installs the handlers): the episode
/// ends as at its end time, arms on the wall clock brought to rest first.
inline std::atomic<bool> stop_requested{false};

/// The longest an episode may last [s] (--duration, a replay, a fault's window).
inline constexpr double max_episode_s = 3600.0;

/// The faults the app injects must be ones the controller can see, one at a
/// time: after the operator has engaged (0.3 s into a script), at least
/// 0.15 s long (past the 100 ms heartbeat timeout and many 90 Hz samples),
/// and 1 s apart. Empty when `fault` may join `earlier`, else why not.
inline std::string check_fault_window(const Fault& fault, const std::vector<Fault>& earlier) {
  constexpr double first_start_s = 1.0, shortest_s = 0.15, apart_s = 1.0;
  if (fault.start_s < first_start_s) return "starts before 1 s (the operator engages at 0.3 s)";
  if (fault.kind != FaultKind::link_loss && fault.duration_s < shortest_s) return "lasts less than 0.15 s";
  if (fault.start_s > max_episode_s || (fault.kind != FaultKind::link_loss && fault.end_s() > max_episode_s))
    return "ends after 3600 s, the longest an episode may last";
  for (const Fault& e : earlier)
    if (fault.start_s < e.end_s() + apart_s && e.start_s < fault.end_s() + apart_s)
      return "overlaps another fault (faults must be 1 s apart)";
  return {};
}

/// How long after a fault starts the affected arm is at rest [s]. A fault
/// is seen at once (NaN, a jump, a released grip) or when the heartbeat
/// times out; then the arm brakes to rest. The longest jerk-limited stop
/// from any admitted state starts at v_max while still accelerating at
/// +a_max: the acceleration ramps to 0 (a/j, gaining a²/2j of speed), then
/// to −a_max and back, v/a + 2.5·a/j in all when v ≥ a²/2j. Plus 10 ms (ten
/// ticks) of detection and command latency.
inline double fault_reaction_s(const Lab& lab) {
  double longest_stop_s = 0.0;
  for (const Chain<7>* chain : {&lab.robot->left, &lab.robot->right}) {
    auto limits = make_rate_limits(*chain, lab.config.controller.limiter);
    if (!limits) continue;
    for (int j = 0; j < 7; ++j) {
      const double v = limits->velocity_max[j], a = limits->acceleration_max[j], jerk = limits->jerk_max[j];
      longest_stop_s = std::max(longest_stop_s, v / a + 2.5 * a / jerk);
    }
  }
  return std::chrono::duration<double>(lab.config.controller.fsm.heartbeat_timeout).count() + longest_stop_s + 0.01;
}

/// What ran and the limits the controller enforces, for run.json (the
/// checker compares them with the lab's own files).
inline RunInfo run_info(const Lab& lab, int argc, char** argv, std::uint64_t seed, int reps) {
  RunInfo info;
  info.app_version = "duet-teleop 0.1";
  for (int i = 0; i < argc; ++i) info.command_line.emplace_back(argv[i]);
  for (int r = 0; r < reps; ++r) info.seeds.push_back(seed + static_cast<std::uint64_t>(r));
  info.config_path = lab.config_file.string();
  info.period_s = lab.config.controller.period_s;
  for (int arm = 0; arm < 2; ++arm) {
    auto limits = make_rate_limits(arm == 0 ? lab.robot->left : lab.robot->right, lab.config.controller.limiter);
    if (!limits) continue;
    ArmLimits& out = info.limits[static_cast<std::size_t>(arm)];
    for (int j = 0; j < 7; ++j) {
      const auto u = static_cast<std::size_t>(j);
      out.position_min[u] = limits->position_min[j];
      out.position_max[u] = limits->position_max[j];
      out.velocity[u] = limits->velocity_max[j];
      out.acceleration[u] = limits->acceleration_max[j];
      out.jerk[u] = limits->jerk_max[j];
    }
  }
  info.fault_reaction_s = fault_reaction_s(lab);
  return info;
}

/// The replay file `--record PREFIX` writes for one episode.
inline std::string record_path(const std::string& prefix, sim::Task task, std::uint64_t seed) {
  return prefix + "-" + std::string(sim::to_string(task)) + "-s" + std::to_string(seed) + ".txt";
}

/// Runs scripts/plot_run.sh over the run folder; its exit status (-1: it
/// could not be started). No shell: the folder name is an argument as is.
inline int make_plots(const std::filesystem::path& run_folder) {
  std::string script = DUET_TELEOP_PLOT_SCRIPT, folder = run_folder.string(), bash = "bash";
  char* argv[] = {bash.data(), script.data(), folder.data(), nullptr};
  pid_t pid = 0;
  if (posix_spawnp(&pid, "bash", nullptr, nullptr, argv, environ) != 0) return -1;
  int status = 0;
  if (waitpid(pid, &status, 0) != pid) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

/// The scripted operator of the app: a VR headset on the same machine
/// (10 ± 3 ms from the tracker to the controller, inside the configured
/// 25 ms interpolation delay), tremor and dropouts as the defaults, bursts
/// of up to 4 lost samples (a 55 ms gap, inside the 60 ms the lab allows).
/// An independent drop next to a burst, or two bursts in a row, still
/// makes a longer gap now and then; past the 100 ms heartbeat timeout the
/// controller stops the arms (seed 8, at 7.9 s), as it should.
inline ScriptedOperatorConfig scripted_operator_config() {
  ScriptedOperatorConfig config;
  config.stream.latency_s = 0.010;
  config.stream.latency_jitter_s = 0.003;
  config.stream.burst_length = 4;
  return config;
}

namespace detail {

/// The tool's pose in the world (= the robot's root) by duet's FK.
inline Eigen::Isometry3d world_T_tool(const DualArmModel<7>& robot, KinematicsData<7>& data, int arm,
                                      const Vec7& q) {
  const Chain<7>& chain = arm == 0 ? robot.left : robot.right;
  forward_kinematics(chain, data, q);
  return (arm == 0 ? robot.root_T_left_base : robot.root_T_right_base) * data.base_T_tool;
}

inline std::unique_ptr<OperatorSource> make_source(const EpisodeRequest& request, const sim::TaskScene& scene,
                                                   const Eigen::Isometry3d& tool0_left,
                                                   const Eigen::Isometry3d& tool0_right, double& script_end_s,
                                                   std::string& error) {
  if (request.source == "scripted") {
    TaskScript script = sim::make_script(request.task, scene, tool0_left, tool0_right);
    script_end_s = script.duration_s;
    // The operator holds the last pose (grip held) until the episode ends.
    script.duration_s = request.duration_s > 0.0 ? request.duration_s : script.duration_s + request.extra_time_s;
    auto made = ScriptedOperator::create(script, scripted_operator_config(), request.seed);
    if (!made) return error = "scripted operator: " + made.error().what(), nullptr;
    return std::make_unique<ScriptedOperator>(std::move(*made));
  }
  if (request.source == "adversarial") {
    AdversarialConfig config;
    script_end_s = config.duration_s;
    auto made = AdversarialOperator::create(tool0_left, tool0_right, config, request.seed);
    if (!made) return error = "adversarial operator: " + made.error().what(), nullptr;
    return std::make_unique<AdversarialOperator>(std::move(*made));
  }
  if (request.source == "ice") {
#if DUET_WITH_ICE
    script_end_s = 0.0;  // a live stream: the episode lasts --duration
    auto made = ice::IceOperatorSource::subscribe(request.robocomp);
    if (!made) return error = made.error(), nullptr;
    return std::move(*made);
#else
    return error = "duet-teleop was built without ZeroC Ice (--source ice)", nullptr;
#endif
  }
  auto made = ReplaySource::open(request.replay_file);
  if (!made) return error = made.error().what(), nullptr;
  script_end_s = made->records().empty() ? 0.0 : made->records().back().arrival_s;
  return std::make_unique<ReplaySource>(std::move(*made));
}

}  // namespace detail

/// Runs one episode on `driver` (at the lab's ready pose, the request's
/// task and seed) into `<run>/<task>-s<seed>-r<rep>/`.
template <EpisodeDriver Driver>
std::expected<EpisodeSummary, std::string> run_episode_on(Driver& driver, const Lab& lab,
                                                          const EpisodeRequest& request, RunLog& run_log) {
  using clock = std::chrono::steady_clock;
  const double dt = lab.config.controller.period_s;
  auto controller = lab.make_controller();
  if (!controller) return std::unexpected(controller.error());
  KinematicsData<7> kin[2] = {KinematicsData<7>(lab.robot->left), KinematicsData<7>(lab.robot->right)};

  double script_end_s = 0.0;
  std::string error;
  DualJointState<7> state;
  // A driver on the wall clock (over a network) runs in real time, and its
  // first state may take a moment: the operator's script starts from it.
  const bool simulated_driver = driver.capabilities().simulated;
  const bool wall_clock = !simulated_driver || request.source == "ice";
  if (!simulated_driver) {
    const auto give_up = clock::now() + std::chrono::seconds(5);
    while (!driver.read_state(state))
      if (clock::now() > give_up) return std::unexpected(std::string("no joint state from the arms within 5 s"));
      else std::this_thread::sleep_for(std::chrono::milliseconds(1));
  } else {
    (void)driver.read_state(state);
  }
  std::unique_ptr<OperatorSource> base =
      detail::make_source(request, driver.scene(), detail::world_T_tool(*lab.robot, kin[0], 0, state.q_left),
                          detail::world_T_tool(*lab.robot, kin[1], 1, state.q_right), script_end_s, error);
  if (!base) return std::unexpected(error);
  if (script_end_s > max_episode_s)
    return std::unexpected("the operator's stream lasts " + std::to_string(script_end_s) + " s, longer than the " +
                           std::to_string(max_episode_s) + " s an episode may last");
  // The episode lasts until every fault's stop could be seen: it does not
  // end at success before, and a fault too late for --duration is refused.
  double faults_seen_s = 0.0;
  for (const Fault& f : request.faults) faults_seen_s = std::max(faults_seen_s, f.start_s + fault_reaction_s(lab));
  if (request.duration_s > 0.0 && faults_seen_s > request.duration_s)
    return std::unexpected("a fault starts too late for --duration: its stop is seen only at " +
                           std::to_string(faults_seen_s) + " s");
  auto log = run_log.episode(std::string(sim::to_string(request.task)), request.seed, request.rep);
  if (!log) return std::unexpected(log.error().what());
  // The recorder sees the operator's own stream; the faults come after it
  // (a replay with faults wraps the replay in the same plan).
  std::ofstream record_stream;
  std::unique_ptr<ReplayRecorder> recorder;
  OperatorSource* operator_stream = base.get();
  if (!request.record_file.empty()) {
    const std::string path = record_path(request.record_file, request.task, request.seed);
    record_stream.open(path);
    if (!record_stream) return std::unexpected("cannot write the replay file " + path);
    recorder = std::make_unique<ReplayRecorder>(*base, record_stream);
    operator_stream = recorder.get();
  }
  auto plan = FaultPlan::create(request.faults);
  if (!plan) return std::unexpected("--fault: " + plan.error().what());
  FaultInjector faults(*operator_stream, *plan);
  OperatorSource* source = &faults;

  EpisodeSummary summary;
  summary.judged = Driver::judges_task;
  auto out = controller->make_output();
  std::vector<TimedSample> arrived;
  std::vector<sim::CollisionEvent> collisions;
  std::vector<sim::GraspChange> grasps;
  ArmState previous[2] = {ArmState::idle, ArmState::idle};
  Eigen::Vector3d target_world[2] = {Eigen::Vector3d::Constant(NAN), Eigen::Vector3d::Constant(NAN)};
  std::size_t fault_events_logged = 0;
  const double end_s =
      request.duration_s > 0.0 ? request.duration_s : std::max(script_end_s + request.extra_time_s, faults_seen_s);
  double success_since = -1.0;
  const auto wall_start = clock::now();
  // Simulated drivers stamp in their own time from 0; a driver on the wall
  // clock stamps in steady_clock's, and the loop's time is then the wall's.
  const clock::time_point t0 = simulated_driver ? clock::time_point{} : wall_start;
  source->start(wall_start);
  std::vector<std::string> notes;
  OperatorSample last_sample;  // the operator's last sample, for the release at the end
  bool winding_down = false;
  double wind_down_until_s = 0.0;
  const char* sides[2] = {"left", "right"};
  std::optional<EpisodeClouds> clouds;
  if constexpr (std::is_same_v<Driver, sim::BulletDriver>) {
    if (request.cloud) {
      auto made = EpisodeClouds::create(driver, *request.cloud, log->folder());
      if (!made) return std::unexpected(made.error());
      clouds.emplace(std::move(*made));
    }
  } else if (request.cloud) {
    return std::unexpected(std::string("--cloud needs --driver sim (the sensors are simulated in its world)"));
  }

  for (std::int64_t k = 0;; ++k) {
    const double t = static_cast<double>(k) * dt;
    const clock::time_point now = t0 + std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(t));
    // A fresh state only: a stale one is never re-stamped as new (the
    // controller stops on its age). A wall-clock state measured after this
    // tick's nominal time counts as received at it: no younger than it is.
    if (driver.read_state(state))
      (void)controller->set_robot_state(simulated_driver ? now : std::min(state.stamp, now),
                                        state.q_left, state.q_right);
    arrived.clear();
    source->poll(t, arrived);
    if (!arrived.empty()) last_sample = arrived.back().sample;
    if (winding_down) {  // the operator lets go: a released sample every tick keeps the heartbeat
      arrived.clear();
      OperatorSample released = last_sample;
      released.left.grip = released.right.grip = 0.0;
      released.left.tracked = released.right.tracked = Interpolation<OperatorSample>::valid(released);
      arrived.push_back(TimedSample{t, t, released});
    }
    for (const TimedSample& s : arrived) {
      const auto at = [&](double x) {
        return t0 + std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(x));
      };
      (void)controller->set_operator(at(s.stamp_s), at(s.arrival_s), s.sample);
      for (int arm = 0; arm < 2; ++arm) {
        const HandInput& hand = arm == 0 ? s.sample.left : s.sample.right;
        if (hand.tracked) target_world[arm] = hand.vr_world_T_hand.translation();
      }
    }
    const TickStatus status = controller->tick(now, out);
    driver.send_velocities(out.left.qd, out.right.qd);
    driver.send_gripper(Side::left, out.left.gripper);
    driver.send_gripper(Side::right, out.right.gripper);
    summary.ticks.add(out.compute_time);
    if (status == TickStatus::monitor_stop)
      summary.safety_events.push_back("t=" + std::to_string(t) + " s: monitor stop: " + std::string(to_string(out.monitor.violation)) +
                                      " (arm " + std::to_string(out.monitor.arm) + ", index " +
                                      std::to_string(out.monitor.index) + ", " + std::to_string(out.monitor.value) +
                                      " against " + std::to_string(out.monitor.limit) + ")");

    collisions.clear();
    grasps.clear();
    driver.step(collisions, grasps);

    // The logs: FSM transitions, faults, contacts, grasps, the row.
    const ArmOutput<7>* arms[2] = {&out.left, &out.right};
    for (int arm = 0; arm < 2; ++arm) {
      if (arms[arm]->state == previous[arm]) continue;
      const std::string reason =
          arms[arm]->last_transition ? std::string(to_string(*arms[arm]->last_transition)) : std::string("-");
      log->fsm(t, sides[arm], to_string(previous[arm]), to_string(arms[arm]->state), reason);
      if (arms[arm]->state == ArmState::safe_stop)
        summary.safety_events.push_back("t=" + std::to_string(t) + " s: " + sides[arm] + " SAFE-STOP (" + reason + ")");
      previous[arm] = arms[arm]->state;
    }
    for (; fault_events_logged < faults.events().size(); ++fault_events_logged) {
      const FaultEvent& e = faults.events()[fault_events_logged];
      const Fault& f = faults.plan().faults[e.fault];
      const char* arm = f.left && f.right ? "both" : f.left ? "left" : "right";
      if (e.begin) log->fault_start(e.t_s, arm, to_string(e.kind));
      else log->fault_end(e.t_s, arm, to_string(e.kind));
    }
    for (const sim::CollisionEvent& c : collisions) {
      log->contact(t, to_string(c.side), c.self ? ContactClass::self : ContactClass::environment, c.body_a, c.body_b);
      (c.self ? summary.self_collisions : summary.env_collisions) += 1;
    }
    for (const sim::GraspChange& g : grasps)
      log->event(t, to_string(g.side), EventKind::grasp, (g.grasped ? "grasped " : "released ") + g.object);
    notes.clear();
    if constexpr (std::is_same_v<Driver, sim::BulletDriver>)
      if (clouds) clouds->after_step(t, state.q_left, state.q_right, driver.time_s(), t0, notes);
    source->take_notes(notes);
    if constexpr (requires { driver.take_notes(notes); }) driver.take_notes(notes);
    for (const std::string& note : notes) log->event(t, "", EventKind::link, note);

    TickRow row;
    row.t_s = t;
    row.status = to_string(status);
    row.state_l = to_string(out.left.state);
    row.state_r = to_string(out.right.state);
    row.cause_l = to_string(out.left.feedback.cause);
    row.cause_r = to_string(out.right.feedback.cause);
    row.haptic_l = out.left.feedback.intensity;
    row.haptic_r = out.right.feedback.intensity;
    row.tick_us = static_cast<double>(out.compute_time.count()) * 1e-3;
    const Vec7* qs[2] = {&state.q_left, &state.q_right};
    double* errors[2] = {&row.track_err_l_m, &row.track_err_r_m};
    for (int arm = 0; arm < 2; ++arm)
      *errors[arm] = arms[arm]->state == ArmState::active && target_world[arm].allFinite()
                         ? (detail::world_T_tool(*lab.robot, kin[arm], arm, *qs[arm]).translation() -
                            target_world[arm]).norm()
                         : std::nan("");
    row.min_pair_m = row.min_obstacle_m = std::numeric_limits<double>::infinity();
    const CollisionModel& model = *lab.collision;
    const auto& pairs = controller->collision_data().pairs;
    for (std::size_t i = 0; i < pairs.size(); ++i) {
      double& slot = model.is_environment_pair(model.pairs()[i]) ? row.min_obstacle_m : row.min_pair_m;
      slot = std::min(slot, pairs[i].distance);
    }
    row.grip_cmd_l = out.left.gripper.closing;
    row.grip_cmd_r = out.right.gripper.closing;
    for (int j = 0; j < 7; ++j) {
      const auto u = static_cast<std::size_t>(j);
      row.q_l[u] = state.q_left[j];
      row.q_r[u] = state.q_right[j];
      row.qd_l[u] = out.left.qd[j];
      row.qd_r[u] = out.right.qd[j];
    }
    log->tick_row(row);

    OperatorFeedback feedback;
    feedback.haptic[0] = out.left.feedback.intensity;
    feedback.haptic[1] = out.right.feedback.intensity;
    feedback.state[0] = out.left.state;
    feedback.state[1] = out.right.state;
    feedback.q[0] = state.q_left;
    feedback.q[1] = state.q_right;
    source->feedback(t, feedback);

    // The end: success held (nothing in a gripper), time out, or Ctrl-C.
    // Arms on the wall clock keep what they were sent after the loop: they
    // are brought to rest first (the operator released), never left moving.
    const bool at_rest = out.left.qd.isZero(0.0) && out.right.qd.isZero(0.0) && out.left.state != ArmState::active &&
                         out.right.state != ArmState::active;
    if (winding_down) {
      if (at_rest || t >= wind_down_until_s) break;
    } else {
      bool finished = false;
      if (Driver::judges_task && k % 10 == 0) {
        const bool ok = driver.scene().success();
        if (!ok) success_since = -1.0;
        else if (success_since < 0.0) success_since = t;
        if (ok && t - success_since >= request.success_hold_s && t >= faults_seen_s) {
          summary.success = true;
          summary.completion_s = success_since;
          finished = true;
        }
      }
      if (!finished && (t >= end_s || stop_requested.load())) {
        summary.timeout = Driver::judges_task && request.duration_s <= 0.0 && !stop_requested.load();
        finished = true;
      }
      if (finished && (simulated_driver || at_rest)) break;
      if (finished) {
        winding_down = true;
        wind_down_until_s = t + fault_reaction_s(lab) + 0.5;
        log->event(t, "both", EventKind::link, "the episode ends: the operator released, the arms brought to rest");
      }
    }
    if (request.realtime || wall_clock)
      std::this_thread::sleep_until(wall_start + std::chrono::duration_cast<clock::duration>(
                                                     std::chrono::duration<double>(t + dt)));
  }
  summary.why = Driver::judges_task ? driver.scene().describe() : "not judged (the emulated Gen3 has no physics)";
  summary.simulated_s = driver.time_s();
  const char* verdict = summary.success ? "success: " : summary.timeout ? "timeout: " : "end: ";
  log->event(summary.success ? summary.completion_s : driver.time_s(), "both", EventKind::task, verdict + summary.why);

  EpisodeResult result;
  result.success = summary.success;
  result.self_collisions = summary.self_collisions;
  result.env_collisions = summary.env_collisions;
  result.timeout = summary.timeout;
  if (summary.success) result.completion_s = summary.completion_s;
  for (const Fault& f : request.faults)
    result.faults.push_back({std::string(to_string(f.kind)), f.left && f.right ? "both" : f.left ? "left" : "right",
                             f.start_s, f.kind == FaultKind::link_loss ? std::optional<double>{} : f.end_s()});
  result.safety_events = static_cast<int>(summary.safety_events.size());
  result.extra["why"] = summary.why;
  result.extra["judged"] = summary.judged;
  if (clouds) {
    result.extra["clouds_fused"] = clouds->fused();
    if (const std::string why = clouds->finish(); !why.empty()) return std::unexpected("--cloud: " + why);
  }
  if (auto finished = log->finish(result); !finished) return std::unexpected(finished.error().what());
  return summary;
}

/// The joint speed limits of an arm (0 left, 1 right) as the controller enforces them [rad/s].
inline Vec7 max_speeds(const Lab& lab, int arm) {
  auto limits = make_rate_limits(arm == 0 ? lab.robot->left : lab.robot->right, lab.config.controller.limiter);
  return limits ? Vec7(limits->velocity_max) : Vec7::Zero();
}

/// Runs one episode of `request` on the driver it names.
inline std::expected<EpisodeSummary, std::string> run_episode(const Lab& lab, const EpisodeRequest& request,
                                                              RunLog& run_log) {
  const double dt = lab.config.controller.period_s;
  if (request.driver == "kinematic") {
    auto driver = KinematicTaskDriver::create(lab.q_ready_left, lab.q_ready_right, request.task, request.seed, dt);
    if (!driver) return std::unexpected(driver.error());
    return run_episode_on(*driver, lab, request, run_log);
  }
  if (request.driver == "ice") {
#if DUET_WITH_ICE
    auto driver = ice::RemoteArmsDriver::create(request.robocomp, request.task, request.seed, dt);
    if (!driver) return std::unexpected(driver.error());
    return run_episode_on(*driver, lab, request, run_log);
#else
    return std::unexpected(std::string("duet-teleop was built without ZeroC Ice (--driver ice)"));
#endif
  }
  if (request.driver != "sim" && request.driver != "sim-ice")
    return std::unexpected("unknown driver '" + request.driver + "' (sim, kinematic, sim-ice or ice)");
  auto driver = sim::BulletDriver::create(*lab.description, *lab.robot, lab.allowed, lab.q_ready_left,
                                          lab.q_ready_right, request.task, request.seed, dt);
  if (!driver) return std::unexpected(driver.error());
  if (request.driver == "sim-ice") {
#if DUET_WITH_ICE
    auto served = ice::SimOverIceDriver::create(std::move(*driver), request.robocomp, max_speeds(lab, 0),
                                                max_speeds(lab, 1), dt);
    if (!served) return std::unexpected(served.error());
    return run_episode_on(*served, lab, request, run_log);
#else
    return std::unexpected(std::string("duet-teleop was built without ZeroC Ice (--driver sim-ice)"));
#endif
  }
  return run_episode_on(*driver, lab, request, run_log);
}

}  // namespace duet::teleop
