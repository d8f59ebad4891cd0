// The round trip through the reference system's middleware, over loopback:
// the front-end's sendPoses, through IceStorm, to duet's subscriber, the
// controller's 1 kHz tick, and the moveJointsWithSpeed that tick sends, as a
// served KinovaArm component receives it. Starts its own IceBox with
// IceStorm (icebox, Debian's zeroc-icebox) on free ports, and stops it.
//
//   bench_ice_roundtrip [--seconds S]
//
// The front-end streams at 90 Hz, each frame numbered in its head pose
// (unused by the controller); the tick after a frame arrives marks its
// command with the frame's number in the idle right arm's joint 0 speed
// (0.1 mrad/s steps), and the served arm's first receipt of that mark ends
// the trip. Parts: sendPoses → subscriber (IceStorm), → the tick's command
// (the wait for the next tick and the tick), → the served arm (the link's
// period and the KinovaArm call). The controller's operator_delay (the
// interpolation behind the stream, 25 ms in the lab's configuration) comes
// on top before a pose moves the arm; it is configuration, not transport.
// Figures vary with the machine's load: compare them within one run.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <netinet/in.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include "ice/ice_link.hpp"
#include "teleop/lab.hpp"

namespace {

using clock_type = std::chrono::steady_clock;
using namespace std::chrono_literals;

int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t size = sizeof address;
  ::bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof address);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&address), &size);
  ::close(fd);
  return ntohs(address.sin_port);
}

/// IceBox with IceStorm in a folder of its own; stopped on destruction.
struct IceStormBox {
  pid_t pid = -1;
  std::filesystem::path folder;

  bool start(int port) {
    folder = std::filesystem::temp_directory_path() / ("duet-bench-icestorm-" + std::to_string(::getpid()));
    std::filesystem::remove_all(folder);
    std::filesystem::create_directories(folder / "db");
    std::ofstream(folder / "icestorm.cfg") << "IceStorm.InstanceName=IceStorm\n"
                                           << "IceStorm.TopicManager.Endpoints=tcp -h 127.0.0.1 -p " << port << "\n"
                                           << "IceStorm.Publish.Endpoints=tcp -h 127.0.0.1\n"
                                           << "IceStorm.LMDB.Path=" << (folder / "db").string() << "\n"
                                           << "IceStorm.LMDB.MapSize=16\n";
    std::ofstream(folder / "icebox.cfg") << "IceBox.Service.IceStorm=IceStormService,37:createIceStorm --Ice.Config="
                                         << (folder / "icestorm.cfg").string() << "\n";
    std::string program = "icebox", config = "--Ice.Config=" + (folder / "icebox.cfg").string();
    char* argv[] = {program.data(), config.data(), nullptr};
    return posix_spawnp(&pid, "icebox", nullptr, nullptr, argv, environ) == 0;
  }
  ~IceStormBox() {
    if (pid > 0) {
      ::kill(pid, SIGTERM);
      ::waitpid(pid, nullptr, 0);
    }
    std::filesystem::remove_all(folder);
  }
};

struct Stats {
  std::vector<double> ms;
  void add(clock_type::duration d) { ms.push_back(std::chrono::duration<double, std::milli>(d).count()); }
  void print(const char* name) const {
    if (ms.empty()) return (void)std::printf("%-34s no samples\n", name);
    std::vector<double> sorted = ms;
    std::sort(sorted.begin(), sorted.end());
    double sum = 0.0;
    for (double x : sorted) sum += x;
    const auto at = [&](double p) {
      return sorted[std::min(sorted.size() - 1, static_cast<std::size_t>(p * static_cast<double>(sorted.size())))];
    };
    std::printf("%-34s mean %7.3f ms   median %7.3f   p99 %7.3f   max %7.3f   (n = %zu)\n", name,
                sum / static_cast<double>(sorted.size()), at(0.5), at(0.99), sorted.back(), sorted.size());
  }
};

duet::ice::VrPose pose_at(double x_m, double y_m, double z_m) {
  duet::ice::VrPose p;
  p.x = static_cast<float>(1000.0 * x_m);
  p.y = static_cast<float>(-1000.0 * y_m);  // Unreal's left-handed frame
  p.z = static_cast<float>(1000.0 * z_m);
  return p;
}

}  // namespace

int main(int argc, char** argv) {
  double seconds = 20.0;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--seconds" && i + 1 < argc) seconds = std::clamp(std::atof(argv[++i]), 1.0, 600.0);
    else return std::fprintf(stderr, "usage: bench_ice_roundtrip [--seconds S]\n"), 2;
  }
  auto lab = duet::teleop::Lab::load(DUET_BENCH_LAB_CONFIG);
  if (!lab) return std::fprintf(stderr, "bench_ice_roundtrip: %s\n", lab.error().c_str()), 1;
  auto controller = lab->make_controller();
  if (!controller) return std::fprintf(stderr, "bench_ice_roundtrip: %s\n", controller.error().c_str()), 1;

  duet::ice::RoboCompConfig config;
  const int storm_port = free_port(), left_port = free_port(), right_port = free_port();
  config.topic_manager = "IceStorm/TopicManager:tcp -h 127.0.0.1 -p " + std::to_string(storm_port);
  config.left_arm_endpoints = "tcp -h 127.0.0.1 -p " + std::to_string(left_port);
  config.right_arm_endpoints = "tcp -h 127.0.0.1 -p " + std::to_string(right_port);
  IceStormBox box;
  if (!box.start(storm_port)) return std::fprintf(stderr, "bench_ice_roundtrip: cannot start icebox\n"), 1;
  std::unique_ptr<duet::ice::FrontEndPublisher> front_end;
  for (int attempt = 0; attempt < 100 && !front_end; ++attempt) {  // until IceStorm listens
    std::this_thread::sleep_for(100ms);
    if (auto made = duet::ice::FrontEndPublisher::connect(config)) front_end = std::move(*made);
  }
  if (!front_end) return std::fprintf(stderr, "bench_ice_roundtrip: IceStorm did not start\n"), 1;
  const duet::ice::Vec7 max_speed = duet::ice::Vec7::Constant(10.0);
  auto servers = duet::ice::KinovaArmServers::serve(config, max_speed, max_speed);
  if (!servers) return std::fprintf(stderr, "bench_ice_roundtrip: %s\n", servers.error().c_str()), 1;
  duet::DualJointState<7> ready;
  ready.q_left = lab->q_ready_left;
  ready.q_right = lab->q_ready_right;
  (*servers)->publish(ready);  // the arms stay at rest: the first command that moves them is timed
  auto link = duet::ice::KinovaArmLink::open(config, config.arm_identity + ":" + config.left_arm_endpoints,
                                             config.arm_identity + ":" + config.right_arm_endpoints);
  if (!link) return std::fprintf(stderr, "bench_ice_roundtrip: %s\n", link.error().c_str()), 1;
  auto source = duet::ice::IceOperatorSource::subscribe(config);
  if (!source) return std::fprintf(stderr, "bench_ice_roundtrip: %s\n", source.error().c_str()), 1;
  if (!front_end->wait_for_subscribers(1, 5s)) return std::fprintf(stderr, "bench_ice_roundtrip: no subscriber\n"), 1;

  // The front-end: 90 Hz, grip released for 0.3 s then held in the middle,
  // the hands still; frame n carries n in the head's height (+n mm).
  constexpr int max_frames = 1 << 16;
  std::vector<std::atomic<std::int64_t>> sent_ns(max_frames);
  std::atomic<bool> stop{false};
  std::thread publisher([&] {
    const auto start = clock_type::now();
    duet::ice::VrController grip;
    for (int frame = 0; !stop && frame < max_frames; ++frame) {
      const double t = frame / 90.0;
      grip.grab = t < 0.3 ? 0.0f : 0.7f;
      std::this_thread::sleep_until(start + std::chrono::duration_cast<clock_type::duration>(
                                                std::chrono::duration<double>(t)));
      front_end->send_controllers(grip, grip);
      sent_ns[static_cast<std::size_t>(frame)] = clock_type::now().time_since_epoch().count();
      front_end->send_poses(pose_at(0, 0, 1.0 + 0.001 * frame), pose_at(0.5, 0.25, 1.0), pose_at(0.5, -0.25, 1.0));
    }
  });

  Stats ice_storm_hop, tick_wait, kinova_hop, end_to_end;
  auto out = controller->make_output();
  std::vector<duet::teleop::TimedSample> arrived;
  duet::DualJointState<7> state;
  struct Trip {
    clock_type::time_point sent, received, commanded;
  };
  std::vector<Trip> trips(max_frames);
  int marked = -1;  // the frame whose mark the right arm's command carries
  constexpr double mark_rad_s = 1e-4;
  const auto start = clock_type::now();
  source.value()->start(start);
  const auto frame_of = [](const duet::OperatorSample& s) {
    return static_cast<int>(std::lround((s.vr_world_T_head.translation().z() - 1.0) * 1000.0));
  };
  for (std::int64_t k = 1; k <= static_cast<std::int64_t>(seconds * 1000.0); ++k) {
    const auto now = start + std::chrono::milliseconds(k);
    std::this_thread::sleep_until(now);
    if ((*link)->read(state)) (void)controller->set_robot_state(std::min(state.stamp, now), state.q_left, state.q_right);
    arrived.clear();
    (*source)->poll(std::chrono::duration<double>(now - start).count(), arrived);
    int newest = -1;
    for (const auto& s : arrived) {
      const auto at = start + std::chrono::duration_cast<clock_type::duration>(std::chrono::duration<double>(s.arrival_s));
      const auto stamp = start + std::chrono::duration_cast<clock_type::duration>(std::chrono::duration<double>(s.stamp_s));
      (void)controller->set_operator(stamp, at, s.sample);
      const int frame = frame_of(s.sample);
      if (frame < 0 || frame >= max_frames) continue;
      trips[static_cast<std::size_t>(frame)].sent =
          clock_type::time_point(clock_type::duration(sent_ns[static_cast<std::size_t>(frame)].load()));
      trips[static_cast<std::size_t>(frame)].received = at;
      newest = frame;
    }
    (void)controller->tick(now, out);
    if (newest >= 0) {
      marked = newest;
      trips[static_cast<std::size_t>(marked)].commanded = clock_type::now();
    }
    duet::ice::Vec7 right = out.right.qd;
    if (marked >= 0) right[0] = mark_rad_s * (marked % 1000 + 1);
    (*link)->send(out.left.qd, right);
    // The served arms integrate what they are sent, as an arm would.
    duet::ice::Vec7 qd_left, qd_right;
    (*servers)->commands(clock_type::now(), qd_left, qd_right);
    ready.q_left += 1e-3 * qd_left;
    ready.stamp = now;
    (*servers)->publish(ready);
    // A mark the served arm has: that frame's trip ends at its first receipt.
    duet::ice::Vec7 served_qd;
    clock_type::time_point served_at;
    if ((*servers)->last_command(duet::Side::right, served_qd, served_at)) {
      const int mark = static_cast<int>(std::lround(served_qd[0] / mark_rad_s)) - 1;
      if (mark >= 0 && marked >= 0 && mark == marked % 1000 && trips[static_cast<std::size_t>(marked)].sent != clock_type::time_point{}) {
        Trip& trip = trips[static_cast<std::size_t>(marked)];
        ice_storm_hop.add(trip.received - trip.sent);
        tick_wait.add(trip.commanded - trip.received);
        kinova_hop.add(served_at - trip.commanded);
        end_to_end.add(served_at - trip.sent);
        trip.sent = {};  // counted once
      }
    }
  }
  stop = true;
  publisher.join();
  std::printf("bench_ice_roundtrip: %.0f s over loopback (IceStorm in icebox, 1 kHz controller; operator_delay %.0f ms "
              "comes on top before a pose moves the arm)\n",
              seconds, std::chrono::duration<double, std::milli>(lab->config.controller.operator_delay).count());
  ice_storm_hop.print("sendPoses -> subscriber (IceStorm)");
  tick_wait.print("subscriber -> tick's command");
  kinova_hop.print("tick's command -> served arm");
  end_to_end.print("sendPoses -> moveJointsWithSpeed");
  return end_to_end.ms.size() > 10 ? 0 : 1;
}
