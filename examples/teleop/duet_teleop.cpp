// duet-teleop: both arms teleoperated in the Bullet simulator through duet's
// controller, the six bimanual tasks of the reference study, and a report.
//
//   duet-teleop                       # the six tasks, scripted operator, headless
//   duet-teleop --task cubes --reps 5 --seed 7
//   duet-teleop --source adversarial --fault nan_pose@8+0.5 --fault heartbeat_loss@12+0.3
//   duet-teleop --source replay --replay session.txt
//   duet-teleop --source ice --driver sim-ice --duration 60   # the reference system's VR front-end
//   duet-teleop --serve-arms                                  # the sim's arms as KinovaArm components
//   duet-teleop --task cubes --cloud                          # the rig's sensors and the fused clouds
//
// Prints a table beside the study's Table 4, the controller's tick timings
// and every safety event, and writes a run folder (examples/teleop/RUN_FOLDER.md).
#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "perception/perception_config.hpp"
#include "teleop/episode.hpp"
#if DUET_WITH_ICE
#include "ice/serve_arms.hpp"
#endif

namespace {

using duet::sim::Task;
using namespace duet::teleop;

// The reference study's Table 4 (17 participants): success [%],
// self-collisions and environment collisions, in the order of `all_tasks`.
struct StudyRow {
  double success_percent;
  int self_collisions, env_collisions;
};
constexpr StudyRow study_table4[] = {{76.47, 1, 2}, {76.47, 1, 0}, {94.11, 0, 0},
                                     {88.24, 1, 1}, {82.35, 1, 0}, {100.0, 0, 0}};

struct TaskTotals {
  int runs = 0, judged = 0, successes = 0, self_collisions = 0, env_collisions = 0, timeouts = 0;
  double completion_sum_s = 0.0;
};

std::string clock_text(double seconds) {
  char text[32];
  std::snprintf(text, sizeof text, "%d:%02d", static_cast<int>(seconds) / 60, static_cast<int>(seconds) % 60);
  return text;
}

std::string default_run_folder() {
  const std::time_t now = std::time(nullptr);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", std::localtime(&now));
  return std::string("runs/") + stamp;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"duet-teleop: dual-arm VR teleoperation in the Bullet simulator, through duet's controller"};
  std::string config_file = DUET_TELEOP_DEFAULT_CONFIG;
#if DUET_WITH_ICE
  std::string robocomp_file = DUET_TELEOP_DEFAULT_ROBOCOMP_CONFIG;
#else
  std::string robocomp_file;
#endif
  bool serve = false;
  std::string task_name = "all", source = "scripted", driver = "sim", replay_file, record_file;
  std::string out_dir = default_run_folder();
  std::string seed_text = "1";
  int reps = 1;
  bool realtime = false, quiet = false, no_plots = false, cloud = false;
  std::string perception_file = DUET_TELEOP_DEFAULT_PERCEPTION_CONFIG;
  double duration_s = 0.0;
  std::vector<std::string> fault_texts;
  app.add_option("--config", config_file, "the lab configuration (JSON)")->check(CLI::ExistingFile);
  app.add_option("--task", task_name, "all, or a comma-separated list of: pencil cubes handover cloth write erase");
  app.add_option("--source", source,
                 "the operator: scripted, adversarial, replay, or ice (the reference system's VR front-end over "
                 "IceStorm; needs --duration)")
      ->check(CLI::IsMember({"scripted", "adversarial", "replay", "ice"}));
  app.add_option("--replay", replay_file, "the replay file of --source replay (examples/teleop/REPLAY_FORMAT.md)");
  app.add_option("--record", record_file, "record the operator stream of each episode to this file prefix");
  app.add_option("--driver", driver,
                 "sim (the Bullet simulator), kinematic (the emulated Gen3: no physics, the task is not judged), "
                 "sim-ice (the simulator behind KinovaArm servers, driven over Ice) or ice (the KinovaArm "
                 "components of the --robocomp file: the task is not judged)")
      ->check(CLI::IsMember({"sim", "kinematic", "sim-ice", "ice"}));
  app.add_option("--robocomp", robocomp_file, "the middleware's endpoints, topics and timeouts (JSON)")
      ->check(CLI::ExistingFile);
  app.add_flag("--serve-arms", serve,
               "serve the simulator's arms as two KinovaArm components, with no controller of duet's, until "
               "--duration (or Ctrl-C)");
  app.add_option("--seed", seed_text, "the first seed (0 … 2^53); repetition r uses seed + r");
  app.add_option("--reps", reps, "repetitions per task")->check(CLI::Range(1, 1000));
  app.add_flag("--realtime", realtime, "pace the simulation at wall-clock speed (default: as fast as possible)");
  app.add_option("--fault", fault_texts,
                 "inject a fault: KIND[:left|:right]@START+DURATION (seconds of the episode); KIND one of "
                 "nan_pose, pose_jump, dead_man_chatter (both hands, or the one named), heartbeat_loss, "
                 "link_loss (the whole stream; link_loss for good: KIND@START)");
  app.add_option("--out", out_dir, "the run folder (default runs/<date-time>)");
  app.add_option("--duration", duration_s, "end each episode after this many seconds (default: at success, or "
                                          "10 s after the operator's script ends)");
  app.add_flag("--quiet", quiet, "print only the table");
  app.add_flag("--no-plots", no_plots, "skip the PNG plots");
  app.add_flag("--cloud", cloud,
               "simulate the rig's LiDAR, 360° camera and stereo camera (driver sim) and write the fused clouds "
               "to each episode's folder (clouds.csv, clouds/*.ply, cloud-above.png, cloud-side.png)");
  app.add_option("--perception", perception_file, "the rig's sensor extrinsics and the pipeline's limits (JSON)")
      ->check(CLI::ExistingFile);
  CLI11_PARSE(app, argc, argv);

  std::vector<Task> tasks;
  if (task_name == "all") {
    tasks.assign(std::begin(duet::sim::all_tasks), std::end(duet::sim::all_tasks));
  } else {
    for (std::size_t start = 0; start <= task_name.size();) {  // a comma-separated list
      const std::size_t comma = std::min(task_name.find(',', start), task_name.size());
      const std::string name = task_name.substr(start, comma - start);
      const auto task = duet::sim::task_from_string(name);
      if (!task) return std::cerr << "duet-teleop: unknown task '" << name << "'\n", 2;
      tasks.push_back(*task);
      start = comma + 1;
    }
  }
  for (std::size_t i = 0; i < tasks.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (tasks[i] == tasks[j])
        return std::cerr << "duet-teleop: --task names '" << to_string(tasks[i]) << "' twice\n", 2;
  std::uint64_t seed = 0;
  {
    const char* end = seed_text.data() + seed_text.size();
    const auto [ptr, ec] = std::from_chars(seed_text.data(), end, seed);
    if (ec != std::errc{} || ptr != end || seed > (std::uint64_t{1} << 53))
      return std::cerr << "duet-teleop: --seed '" << seed_text << "': not a whole number in 0 … 2^53\n", 2;
    if (seed + static_cast<std::uint64_t>(reps - 1) > (std::uint64_t{1} << 53))
      return std::cerr << "duet-teleop: --seed " << seed_text << " --reps " << reps << ": the last seed passes 2^53\n", 2;
  }
  if (!std::isfinite(duration_s) || duration_s < 0.0 || duration_s > max_episode_s)
    return std::cerr << "duet-teleop: --duration " << duration_s << ": not a time in 0 … 3600 s\n", 2;
  std::vector<Fault> faults;
  for (const std::string& text : fault_texts) {
    auto fault = parse_fault(text);
    if (!fault) return std::cerr << "duet-teleop: --fault: " << fault.error() << "\n", 2;
    if (auto why = check_fault_window(*fault, faults); !why.empty())
      return std::cerr << "duet-teleop: --fault " << text << ": " << why << "\n", 2;
    faults.push_back(*fault);
  }
  // What can be refused is refused before the run folder exists.
  const bool needs_ice = serve || source == "ice" || driver == "sim-ice" || driver == "ice";
#if !DUET_WITH_ICE
  if (needs_ice) return std::cerr << "duet-teleop: built without ZeroC Ice (scripts/install-deps.sh installs it)\n", 2;
#endif
  duet::ice::RoboCompConfig robocomp;
  if (needs_ice) {
    auto loaded = duet::ice::load_robocomp_config(robocomp_file);
    if (!loaded) return std::cerr << "duet-teleop: --robocomp " << loaded.error() << "\n", 1;
    robocomp = *loaded;
  }
  std::optional<duet::perception::CloudPipelineConfig> cloud_config;
  if (cloud) {
    if (driver != "sim") return std::cerr << "duet-teleop: --cloud needs --driver sim (its sensors are simulated)\n", 2;
    duet::perception::CloudPipelineConfig defaults;
    defaults.stereo_intrinsics = rig_stereo_intrinsics();
    auto loaded = duet::perception::load_perception_config(perception_file, defaults);
    if (!loaded) return std::cerr << "duet-teleop: --perception " << loaded.error() << "\n", 1;
    cloud_config = *loaded;
  }
  if (source == "ice" && duration_s <= 0.0)
    return std::cerr << "duet-teleop: --source ice needs --duration (a live stream has no end of its own)\n", 2;
  if (source == "ice" && reps * static_cast<int>(tasks.size()) != 1)
    return std::cerr << "duet-teleop: --source ice runs one episode: one --task, --reps 1\n", 2;
  if (source == "replay" && replay_file.empty()) return std::cerr << "duet-teleop: --source replay needs --replay FILE\n", 2;
  if (source != "replay" && !replay_file.empty())
    return std::cerr << "duet-teleop: --replay FILE needs --source replay\n", 2;
  if (source == "replay") {
    auto replay = ReplaySource::open(replay_file);
    if (!replay) return std::cerr << "duet-teleop: " << replay.error().what() << "\n", 1;
    if (!replay->records().empty() && replay->records().back().arrival_s > max_episode_s)
      return std::cerr << "duet-teleop: " << replay_file << ": its last sample arrives at "
                       << replay->records().back().arrival_s << " s, past the " << max_episode_s
                       << " s an episode may last\n", 1;
  }
  if (!record_file.empty()) {
    const std::filesystem::path folder = std::filesystem::absolute(record_file).parent_path();
    if (!std::filesystem::is_directory(folder))
      return std::cerr << "duet-teleop: --record " << record_file << ": " << folder.string() << " is not a folder\n", 2;
  }

  if (!record_file.empty())  // a recording is never overwritten
    for (const Task task : tasks)
      for (int rep = 0; rep < reps; ++rep)
        if (const std::string path = record_path(record_file, task, seed + static_cast<std::uint64_t>(rep));
            std::filesystem::exists(path))
          return std::cerr << "duet-teleop: --record: " << path << " exists; remove it or choose another prefix\n", 2;

  auto lab = Lab::load(config_file);
  if (!lab) return std::cerr << "duet-teleop: " << lab.error() << "\n", 1;
  if (duration_s > 0.0)
    for (const Fault& f : faults)
      if (f.start_s + fault_reaction_s(*lab) > duration_s)
        return std::cerr << "duet-teleop: --fault " << to_string(f.kind) << "@" << f.start_s << ": the stop is seen only "
                         << fault_reaction_s(*lab) << " s after it starts, past --duration " << duration_s << " s\n", 2;
#if DUET_WITH_ICE
  if (serve) {
    if (tasks.size() != 1) return std::cerr << "duet-teleop: --serve-arms serves one --task's scene\n", 2;
    auto simulator = duet::sim::BulletDriver::create(*lab->description, *lab->robot, lab->allowed, lab->q_ready_left,
                                                     lab->q_ready_right, tasks[0], seed, lab->config.controller.period_s);
    if (!simulator) return std::cerr << "duet-teleop: " << simulator.error() << "\n", 1;
    auto served = duet::ice::serve_arms(*simulator, robocomp, max_speeds(*lab, 0), max_speeds(*lab, 1),
                                        lab->config.controller.period_s, duration_s);
    if (!served) return std::cerr << "duet-teleop: " << served.error() << "\n", 1;
    return 0;
  }
#endif
  // Ctrl-C or SIGTERM ends the episode as its end time would: arms on the
  // wall clock are brought to rest first, and zero speeds go to them.
  std::signal(SIGINT, [](int) { stop_requested = true; });
  std::signal(SIGTERM, [](int) { stop_requested = true; });
  auto run_log = RunLog::create(out_dir, run_info(*lab, argc, argv, seed, reps));
  if (!run_log) return std::cerr << "duet-teleop: " << run_log.error().what() << "\n", 1;

  const int episodes = static_cast<int>(tasks.size()) * reps;
  const auto wall_start = std::chrono::steady_clock::now();
  std::vector<TaskTotals> totals(tasks.size());
  TickStatistics ticks;
  std::vector<std::string> safety_events;
  int done = 0;
  double simulated_s = 0.0;
  for (std::size_t t = 0; t < tasks.size() && !stop_requested; ++t) {
    for (int rep = 0; rep < reps && !stop_requested; ++rep) {
      EpisodeRequest request{.task = tasks[t], .seed = seed + static_cast<std::uint64_t>(rep), .rep = rep,
                             .source = source, .driver = driver, .replay_file = replay_file,
                             .record_file = record_file, .faults = faults, .realtime = realtime,
                             .duration_s = duration_s, .robocomp = robocomp, .cloud = cloud_config};
      if (!quiet) {
        const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
        const double eta = done > 0 ? elapsed / done * (episodes - done) : 0.0;
        std::cerr << "[" << done + 1 << "/" << episodes << "] " << to_string(tasks[t]) << " seed " << request.seed
                  << "   elapsed " << clock_text(elapsed) << (done > 0 ? "  eta " + clock_text(eta) : "") << "\n";
      }
      auto result = run_episode(*lab, request, *run_log);
      if (!result) return std::cerr << "duet-teleop: " << result.error() << "\n", 1;
      ++done;
      TaskTotals& row = totals[t];
      ++row.runs;
      row.judged += result->judged ? 1 : 0;
      row.successes += result->success ? 1 : 0;
      row.self_collisions += result->self_collisions;
      row.env_collisions += result->env_collisions;
      row.timeouts += result->timeout ? 1 : 0;
      if (result->success) row.completion_sum_s += result->completion_s;
      ticks.merge(result->ticks);
      simulated_s += result->simulated_s;
      for (const std::string& e : result->safety_events)
        safety_events.push_back(std::string(to_string(tasks[t])) + " s" + std::to_string(request.seed) + ": " + e);
    }
  }

  std::printf("\n%-9s | %8s %5s %5s %8s %9s | %-22s\n", "task", "success", "self", "env", "timeouts",
              "time [s]", "study (Table 4)");
  std::printf("%-9s | %8s %5s %5s %8s %9s | %-22s\n", "", "[%]", "coll.", "coll.", "", "mean", "success  self  env");
  for (std::size_t t = 0; t < tasks.size(); ++t) {
    const TaskTotals& row = totals[t];
    const StudyRow& study = study_table4[static_cast<int>(tasks[t])];
    const std::string name(to_string(tasks[t]));
    if (row.judged == 0) {  // the emulated Gen3: no physics, nothing to judge
      std::printf("%-9s | %8s %5s %5s %8s %9s | %6.2f %% %5d %4d\n", name.c_str(), "n/a", "n/a", "n/a", "n/a",
                  "n/a", study.success_percent, study.self_collisions, study.env_collisions);
      continue;
    }
    const double percent = 100.0 * row.successes / row.judged;
    char mean_time[16] = "-";  // no success: no completion time
    if (row.successes > 0) std::snprintf(mean_time, sizeof mean_time, "%.1f", row.completion_sum_s / row.successes);
    std::printf("%-9s | %8.2f %5d %5d %8d %9s | %6.2f %% %5d %4d\n", name.c_str(), percent, row.self_collisions,
                row.env_collisions, row.timeouts, mean_time, study.success_percent, study.self_collisions,
                study.env_collisions);
  }
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  std::printf("\n%d episode%s, %.1f s simulated in %.1f s (%.1fx real time)\n", episodes, episodes == 1 ? "" : "s",
              simulated_s, wall_s, simulated_s / wall_s);
  std::printf("controller tick: mean %.1f us, p99 %.1f us, max %.1f us over %zu ticks\n", ticks.mean_us(),
              ticks.percentile_us(0.99), ticks.max_us(), ticks.count());
  std::printf("safety events: %zu\n", safety_events.size());
  for (const std::string& e : safety_events) std::printf("  %s\n", e.c_str());
  if (!no_plots) {
    const int plotted = make_plots(run_log->folder());
    if (plotted != 0) std::fprintf(stderr, "duet-teleop: plots: gnuplot failed (exit %d)\n", plotted);
  }
  std::printf("\nreport: %s\n", run_log->folder().c_str());
  return 0;
}
