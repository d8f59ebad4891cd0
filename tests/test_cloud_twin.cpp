// Issue 13: every cloud carries its capture time, and the joint states of
// both arms at that time come from the timestamp buffer, so the digital
// twin's arms match the cloud; the buffer's typed results (too old, too new,
// gap) say when they cannot.
//
// The oracles are the simulator's own: a log of its joint positions at every
// tick (kept by the test, not the pipeline), Bullet's own world transforms of
// the arm colliders at the instant the sensors captured, and the LiDAR's own
// record of which collider each point hit. The twin is duet's forward
// kinematics at the arms the pipeline looked up. The typed results are
// checked on hand-made captures against hand-made arm histories.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <map>
#include <numbers>
#include <optional>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include <Eigen/Geometry>

#include <duet/kinematics/forward_kinematics.hpp>

#include <perception/cloud_pipeline.hpp>
#include <sim/bullet_driver.hpp>
#include <sim/sim_sensors.hpp>

#include "support/dual_arm_robot.hpp"
#include "support/seed.hpp"

namespace {

using Vec7 = Eigen::Matrix<double, 7, 1>;
using Clock = std::chrono::steady_clock;
using duet::LookupStatus;
using duet::Side;
using duet::perception::CloudPipeline;
using duet::perception::CloudPipelineConfig;
using duet::perception::FusedCloud;

const duet::test::DualArmRobot& twin_robot_model() {
  static const duet::test::DualArmRobot robot;
  return robot;
}

/// Simulated time t [s] on the pipeline's clock, as the app maps it.
Clock::time_point sim_time(double t_s) {
  return Clock::time_point{} + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(t_s));
}
double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

/// Position and rotation-angle difference of two poses [m], [rad].
std::pair<double, double> pose_difference(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return {(a.translation() - b.translation()).norm(), Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle()};
}

struct ArmsQ {
  Vec7 left = Vec7::Zero(), right = Vec7::Zero();
};
using ArmsLog = std::map<Clock::time_point, ArmsQ>;

/// The log's arms at t: the sample stamped t, or the linear interpolation of
/// the two samples around it; nothing outside the log.
std::optional<ArmsQ> log_at(const ArmsLog& log, Clock::time_point t) {
  const auto after = log.lower_bound(t);
  if (after == log.end()) return std::nullopt;
  if (after->first == t) return after->second;
  if (after == log.begin()) return std::nullopt;
  const auto before = std::prev(after);
  const double s = seconds(t - before->first) / seconds(after->first - before->first);
  return ArmsQ{before->second.left + s * (after->second.left - before->second.left),
               before->second.right + s * (after->second.right - before->second.right)};
}

/// duet's own model of both arms placed at (q_left, q_right): the digital twin.
class Twin {
 public:
  Twin() : left_(twin_robot_model().arms.left), right_(twin_robot_model().arms.right) {}

  void place(const ArmsQ& q) {
    const auto& arms = twin_robot_model().arms;
    duet::forward_kinematics(arms.left, left_, q.left);
    duet::forward_kinematics(arms.right, right_, q.right);
    duet::update_link_frames(arms.left, left_);
    duet::update_link_frames(arms.right, right_);
  }

  /// World (= root) pose of a URDF link of one arm: a body of its chain, or
  /// a link rigidly attached to one (from the URDF's fixed joints).
  [[nodiscard]] std::optional<Eigen::Isometry3d> world_T_link(Side side, const std::string& link) const {
    const auto& m = twin_robot_model();
    const duet::Chain<7>& chain = side == Side::left ? m.arms.left : m.arms.right;
    const duet::KinematicsData<7>& data = side == Side::left ? left_ : right_;
    const Eigen::Isometry3d& root_T_base = side == Side::left ? m.arms.root_T_left_base : m.arms.root_T_right_base;
    const auto bodies = chain.bodies();
    for (std::size_t b = 0; b < bodies.size(); ++b)
      if (bodies[b].link == link) return root_T_base * data.base_T_link[b];
    for (std::size_t b = bodies.size(); b-- > 0;)
      if (auto fixed = m.description.fixed_transform(bodies[b].link, link)) return root_T_base * data.base_T_link[b] * *fixed;
    return std::nullopt;
  }

 private:
  duet::KinematicsData<7> left_, right_;
};

// ---------------------------------------------------------------------------
// One simulated run, fed to the pipeline as the app feeds it

/// What Bullet had at an instant the sensors captured: every arm collider.
struct ColliderTruth {
  Side side = Side::left;
  std::string link;                                          ///< the URDF link it carries (PartOf::link)
  Eigen::Isometry3d world_T_link = Eigen::Isometry3d::Identity();  ///< its collider's world transform · body_T_link
  btTransform world_T_body;                                  ///< the collider's own world transform
  const btCollisionObject* collider = nullptr;
};

/// A LiDAR return on an arm link, in base (= world).
struct ArmHit {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  Side side = Side::left;
  std::string link;
  const btCollisionObject* collider = nullptr;
};

struct CloudRun {
  static constexpr double dt_s = 1e-3;
  static constexpr int ticks = 1200;  // 1.2 s: eleven scans fused (captures at 1 ms, 0.1 s, …, 1.0 s)
  static constexpr int sparse_every = 3;  // the second pipeline's arms: every third tick (captures fall between)

  std::optional<duet::sim::BulletDriver> driver;
  ArmsLog log;         ///< the simulator's joint positions at every tick, read from the robot after each step
  ArmsLog sparse_log;  ///< the log's entries at the ticks the sparse pipeline was given
  std::map<Clock::time_point, std::vector<ColliderTruth>> truth;  ///< at each instant the sensors captured
  std::map<Clock::time_point, std::vector<ArmHit>> arm_hits;      ///< per LiDAR scan, by capture time
  std::map<Clock::time_point, std::size_t> scan_points;
  std::vector<FusedCloud> fused, fused_sparse;
  std::vector<std::string> errors;
  std::vector<std::string> contacts;  ///< collisions the driver counted
  CloudPipelineConfig config;
  std::uint64_t seed = 0;
};

/// The commanded joint speeds: a sine per joint, its own frequency (1.5 to
/// 2.5 Hz) and a seeded phase; amplitudes up to 1.2 rad/s, so 20–50 ms move
/// the forearm and the wrist by centimetres, while no joint strays more than
/// 2a/ω ≤ 0.26 rad from the start, the shoulder's and the elbow's pitch 0.06
/// rad (the arms stay mostly clear of the table and of each other) [rad/s].
struct ArmMotion {
  std::array<double, 7> amplitude{0.5, 0.3, 1.0, 0.3, 1.2, 1.2, 1.2};
  std::array<double, 7> omega{}, phase_left{}, phase_right{};
  explicit ArmMotion(std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> phase(0.0, 2.0 * std::numbers::pi), freq(1.5, 2.5);
    for (std::size_t j = 0; j < 7; ++j) {
      omega[j] = 2.0 * std::numbers::pi * freq(rng);
      phase_left[j] = phase(rng);
      phase_right[j] = phase(rng);
    }
  }
  [[nodiscard]] Vec7 qd(Side side, double t_s) const {
    Vec7 v;
    for (std::size_t j = 0; j < 7; ++j)
      v[static_cast<Eigen::Index>(j)] =
          amplitude[j] * std::sin(omega[j] * t_s + (side == Side::left ? phase_left[j] : phase_right[j]));
    return v;
  }
};

std::vector<ColliderTruth> snapshot(const duet::sim::BulletRobot& robot) {
  std::vector<ColliderTruth> out;
  const btMultiBody& mb = *robot.multibody();
  for (int i = -1; i < mb.getNumLinks(); ++i) {
    const btCollisionObject* collider = i < 0 ? mb.getBaseCollider() : mb.getLink(i).m_collider;
    if (collider == nullptr) continue;
    const duet::sim::PartOf part = robot.classify(collider);
    if (part.part != duet::sim::BodyPart::arm_link) continue;
    const auto frame = robot.link_frame(part.link);
    if (!frame || frame->bullet_link != i) continue;  // checked in the test: every arm collider has its frame
    const Eigen::Isometry3d world_T_body = duet::sim::detail::eigen_pose(collider->getWorldTransform());
    out.push_back({part.side, std::string(part.link), world_T_body * frame->body_T_link, collider->getWorldTransform(),
                   collider});
  }
  return out;
}

const CloudRun& cloud_run() {
  static const CloudRun run = [] {
    CloudRun r;
    r.seed = duet::test::seed();
    const auto& m = twin_robot_model();
    Vec7 q0;
    q0 << 0.0, 0.8, 0.0, 1.9, 0.0, 0.9, 0.0;  // tools ~25 cm over the cubes' table, touching nothing
    auto made = duet::sim::BulletDriver::create(m.description, m.arms, m.allowed, q0, q0, duet::sim::Task::cubes,
                                                r.seed, CloudRun::dt_s);
    REQUIRE(made);
    r.driver.emplace(std::move(*made));
    duet::sim::BulletDriver& driver = *r.driver;

    // The rig's sensors (as duet-teleop --cloud has them), at their default
    // mounts, and a pipeline told the same extrinsics.
    duet::sim::SimSensorsConfig sc;
    sc.lidar->beams = 32;
    sc.lidar->elevation_min_rad = -60.0 * std::numbers::pi / 180.0;
    sc.lidar->elevation_max_rad = 15.0 * std::numbers::pi / 180.0;
    sc.lidar->columns = 1024;
    sc.lidar->rate_hz = 10.0;
    sc.lidar->latency_s = 0.02;
    sc.lidar->range_noise_sigma_m = 0.005;
    sc.lidar->seed = r.seed;
    sc.lidar->record_hits = true;
    sc.panorama->rate_hz = 5.0;
    sc.panorama->latency_s = 0.06;
    sc.stereo->rate_hz = 20.0;
    sc.stereo->latency_s = 0.04;
    sc.stereo->depth_noise_per_m = 0.002;
    sc.stereo->seed = r.seed + 1;
    r.config.base_T_lidar = sc.lidar->base_T_lidar;
    r.config.base_T_camera = sc.panorama->base_T_camera;
    r.config.base_T_stereo = sc.stereo->base_T_optical;
    r.config.stereo_intrinsics = sc.stereo->intrinsics;
    auto sensors = duet::sim::SimSensors::create(
        driver.world(), duet::sim::SurfacePalette::for_scene(driver.scene(), driver.robot()), sc);
    REQUIRE(sensors);
    auto pipeline = CloudPipeline::create(r.config);
    auto sparse = CloudPipeline::create(r.config);
    REQUIRE(pipeline);
    REQUIRE(sparse);

    const ArmMotion motion(r.seed);
    const duet::sim::BulletRobot& robot = driver.robot();
    r.log[sim_time(driver.time_s())] = {robot.positions(Side::left), robot.positions(Side::right)};
    duet::DualJointState<7> state;
    std::vector<duet::sim::CollisionEvent> collisions;
    std::vector<duet::sim::GraspChange> grasps;
    duet::sim::LidarScan scan;
    duet::sim::Panorama panorama;
    duet::sim::StereoFrame frame;
    std::vector<std::string> errors_sparse;
    for (int k = 0; k < CloudRun::ticks; ++k) {
      const double t = static_cast<double>(k) * CloudRun::dt_s;
      REQUIRE(driver.read_state(state));
      driver.send_velocities(motion.qd(Side::left, t), motion.qd(Side::right, t));
      collisions.clear();
      grasps.clear();
      driver.step(collisions, grasps);
      for (const duet::sim::CollisionEvent& c : collisions)
        r.contacts.push_back("t=" + std::to_string(driver.time_s()) + " s: " + c.body_a + " - " + c.body_b);
      const double t_s = driver.time_s();
      // The test's own log: the simulator's joints after the step, at the world's time.
      r.log[sim_time(t_s)] = {robot.positions(Side::left), robot.positions(Side::right)};
      // As EpisodeClouds::after_step: the arms at the tick's state stamp, then the sensors at the world's time.
      pipeline->record_arms(sim_time(t), state.q_left, state.q_right);
      if (k % CloudRun::sparse_every == 0) {
        sparse->record_arms(sim_time(t), state.q_left, state.q_right);
        r.sparse_log[sim_time(t)] = r.log.at(sim_time(t));
      }
      if (sensors->poll(t_s) > 0) r.truth[sim_time(t_s)] = snapshot(robot);
      while (sensors->take_ready(t_s, scan)) {
        const Clock::time_point at = sim_time(scan.capture_time_s);
        std::vector<ArmHit>& hits = r.arm_hits[at];
        r.scan_points[at] = scan.lidar_cloud.size();
        for (std::size_t i = 0; i < scan.hit_objects.size(); ++i) {
          const duet::sim::PartOf part = robot.classify(scan.hit_objects[i]);
          if (part.part != duet::sim::BodyPart::arm_link) continue;
          hits.push_back({scan.base_T_lidar * scan.lidar_cloud.points[i].cast<double>(), part.side,
                          std::string(part.link), scan.hit_objects[i]});
        }
        pipeline->add(duet::perception::LidarCapture{at, scan.lidar_cloud});
        sparse->add(duet::perception::LidarCapture{at, scan.lidar_cloud});
      }
      while (sensors->take_ready(t_s, panorama)) {
        pipeline->add(duet::perception::PanoramaCapture{sim_time(panorama.capture_time_s), panorama.image});
        sparse->add(duet::perception::PanoramaCapture{sim_time(panorama.capture_time_s), panorama.image});
      }
      while (sensors->take_ready(t_s, frame)) {
        pipeline->add(duet::perception::StereoCapture{sim_time(frame.capture_time_s), frame.depth, frame.colour});
        sparse->add(duet::perception::StereoCapture{sim_time(frame.capture_time_s), frame.depth, frame.colour});
      }
      pipeline->poll(sim_time(t_s), r.fused, r.errors);
      sparse->poll(sim_time(t_s), r.fused_sparse, errors_sparse);
    }
    r.errors.insert(r.errors.end(), errors_sparse.begin(), errors_sparse.end());
    return r;
  }();
  return run;
}

// ---------------------------------------------------------------------------
// Hand-made histories for the typed results

CloudPipeline small_pipeline() {
  CloudPipelineConfig c;
  c.stereo_intrinsics = *duet::perception::PinholeIntrinsics::create(100.0, 100.0, 80.0, 60.0, 160, 120);
  auto p = CloudPipeline::create(c);
  REQUIRE(p);
  return std::move(*p);
}

Clock::time_point at_ms(double ms) {
  return Clock::time_point{} + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double, std::milli>(ms));
}

/// Known arms, linear in time (so an interpolation is exact to rounding) and
/// different for the two arms [rad].
ArmsQ arms_q(Clock::time_point t) {
  const double s = seconds(t.time_since_epoch());
  ArmsQ q;
  for (int j = 0; j < 7; ++j) {
    q.left[j] = 0.1 * (j + 1) + s * (0.5 + 0.1 * j);
    q.right[j] = -0.2 * (j + 1) - s * (0.3 + 0.05 * j);
  }
  return q;
}

/// The arms every millisecond from `from_ms` to `to_ms`.
void record_ms(CloudPipeline& p, int from_ms, int to_ms) {
  for (int ms = from_ms; ms <= to_ms; ++ms) {
    const ArmsQ q = arms_q(at_ms(ms));
    p.record_arms(at_ms(ms), q.left, q.right);
  }
}

/// A two-point scan captured at `t`.
duet::perception::LidarCapture tiny_scan(Clock::time_point t) {
  duet::perception::LidarCapture c;
  c.capture_time = t;
  c.lidar_cloud.push_back({1.0f, 0.0f, 0.0f});
  c.lidar_cloud.push_back({0.0f, 1.0f, 0.5f});
  return c;
}

/// The pipeline's fused clouds for scans captured at `captures`, polled at `now`.
std::vector<FusedCloud> fuse(CloudPipeline& p, const std::vector<Clock::time_point>& captures, Clock::time_point now) {
  for (const auto t : captures) p.add(tiny_scan(t));
  std::vector<FusedCloud> out;
  std::vector<std::string> errors;
  p.poll(now, out, errors);
  CHECK(errors.empty());
  REQUIRE(out.size() == captures.size());
  for (std::size_t i = 0; i < out.size(); ++i) CHECK(out[i].cloud.capture_time == captures[i]);
  return out;
}

void check_both(const FusedCloud& f, LookupStatus status) {
  CAPTURE(seconds(f.cloud.capture_time.time_since_epoch()));
  CHECK(f.arms.left.status == status);
  CHECK(f.arms.right.status == status);
  CHECK_FALSE(f.arms.left.found());
  CHECK_FALSE(f.arms.right.found());
  CHECK_FALSE(f.arms.found());
}

void check_found(const FusedCloud& f, LookupStatus status) {
  CAPTURE(seconds(f.cloud.capture_time.time_since_epoch()));
  CHECK(f.arms.left.status == status);
  CHECK(f.arms.right.status == status);
  REQUIRE(f.arms.found());
  const ArmsQ q = arms_q(f.cloud.capture_time);
  CHECK((f.arms.left.value - q.left).cwiseAbs().maxCoeff() < 1e-12);
  CHECK((f.arms.right.value - q.right).cwiseAbs().maxCoeff() < 1e-12);
}

}  // namespace

TEST_CASE("cloud twin: the arms at each cloud's capture time are the simulator's arms at that time", "[twin]") {
  const CloudRun& r = cloud_run();
  // Contacts (the right forearm brushes the cubes' table for some seeds)
  // change how the arms move, not what the oracles compare: printed.
  for (const std::string& c : r.contacts) std::printf("cloud twin: contact at %s\n", c.c_str());
  CHECK(r.errors.empty());
  for (const std::string& e : r.errors) INFO(e);
  // Scans at 1 ms, 0.1 s, …, 1.0 s; each fused fuse_after later.
  REQUIRE(r.fused.size() == 11);
  REQUIRE(r.fused_sparse.size() == r.fused.size());
  double worst_exact = 0.0, worst_interpolated = 0.0, worst_chord = 0.0;
  int exact = 0, interpolated = 0;
  for (const auto* clouds : {&r.fused, &r.fused_sparse}) {
    const bool sparse = clouds == &r.fused_sparse;
    for (const FusedCloud& f : *clouds) {
      const Clock::time_point t = f.cloud.capture_time;
      CAPTURE(sparse, seconds(t.time_since_epoch()));
      CHECK(r.truth.contains(t));  // the capture time is an instant the sensors captured
      CHECK(f.lidar_points == r.scan_points.at(t));
      REQUIRE(f.arms.found());
      CHECK(f.arms.left.status == f.arms.right.status);
      // Every capture is at a world tick: the every-tick pipeline has that
      // tick's arms; the every-third-tick one has them exactly or between two.
      const ArmsLog& given = sparse ? r.sparse_log : r.log;
      const bool on_a_sample = given.contains(t);
      CHECK(f.arms.left.status == (on_a_sample ? LookupStatus::exact : LookupStatus::interpolated));
      const std::optional<ArmsQ> expected = log_at(given, t);
      REQUIRE(expected);
      const double d = std::max((f.arms.left.value - expected->left).cwiseAbs().maxCoeff(),
                                (f.arms.right.value - expected->right).cwiseAbs().maxCoeff());
      CHECK(d <= 1e-9);
      // And the simulator's own arms at that instant (between two given
      // samples only as near as a chord over 3 ms is: printed).
      const ArmsQ& at_tick = r.log.at(t);
      const double from_sim = std::max((f.arms.left.value - at_tick.left).cwiseAbs().maxCoeff(),
                                       (f.arms.right.value - at_tick.right).cwiseAbs().maxCoeff());
      if (on_a_sample) {
        CHECK(from_sim <= 1e-9);
        worst_exact = std::max(worst_exact, d);
        ++exact;
      } else {
        worst_interpolated = std::max(worst_interpolated, d);
        worst_chord = std::max(worst_chord, from_sim);
        ++interpolated;
      }
    }
  }
  CHECK(interpolated >= 5);  // the sparse pipeline's captures mostly fall between its samples
  std::printf("cloud twin: %zu clouds twice; %d exact (worst %.3g rad from the log), %d interpolated (worst %.3g rad "
              "from the log's interpolation, %.3g rad from the simulator's arms at the capture)\n",
              r.fused.size(), exact, worst_exact, interpolated, worst_interpolated, worst_chord);
}

TEST_CASE("cloud twin: the twin's arm links at the looked-up arms stand where Bullet's colliders were, other instants "
          "do not",
          "[twin]") {
  const CloudRun& r = cloud_run();
  REQUIRE(r.fused.size() == 11);
  Twin twin, wrong;
  double worst_link_p = 0.0, worst_link_r = 0.0, worst_point = 0.0;
  double least_fused_teeth = INFINITY, least_early_teeth = INFINITY, least_20ms = INFINITY;
  std::size_t points = 0;
  const auto offsets = {std::pair{std::chrono::duration_cast<Clock::duration>(r.config.fuse_after), &least_fused_teeth},
                        std::pair{std::chrono::duration_cast<Clock::duration>(std::chrono::milliseconds(-50)),
                                  &least_early_teeth},
                        std::pair{std::chrono::duration_cast<Clock::duration>(std::chrono::milliseconds(20)),
                                  &least_20ms}};
  for (const FusedCloud& f : r.fused) {
    const Clock::time_point t = f.cloud.capture_time;
    CAPTURE(seconds(t.time_since_epoch()));
    REQUIRE(f.arms.found());
    REQUIRE(r.truth.contains(t));
    REQUIRE(r.arm_hits.contains(t));
    const std::vector<ColliderTruth>& truth = r.truth.at(t);
    const std::vector<ArmHit>& hits = r.arm_hits.at(t);
    REQUIRE(truth.size() >= 16);  // both arms' base, seven moving links, the gripper body
    CHECK(hits.size() >= 20);
    int left = 0, right = 0;
    for (const ArmHit& h : hits) (h.side == Side::left ? left : right) += 1;
    CHECK(left > 0);
    CHECK(right > 0);

    // Every arm link of the twin at the pipeline's arms against Bullet's collider then.
    twin.place({f.arms.left.value, f.arms.right.value});
    const auto truth_of = [&](const btCollisionObject* collider) -> const ColliderTruth* {
      for (const ColliderTruth& c : truth)
        if (c.collider == collider) return &c;
      return nullptr;
    };
    for (const ColliderTruth& c : truth) {
      CAPTURE(c.link);
      const auto placed = twin.world_T_link(c.side, c.link);
      REQUIRE(placed);
      const auto [dp, dr] = pose_difference(*placed, c.world_T_link);
      CHECK(dp <= 1e-5);
      CHECK(dr <= 1e-5);
      worst_link_p = std::max(worst_link_p, dp);
      worst_link_r = std::max(worst_link_r, dr);
    }

    // Each return on an arm link: in the link's frame by the twin's pose and
    // by Bullet's, the same point.
    double worst_here = 0.0;
    for (const ArmHit& h : hits) {
      const ColliderTruth* c = truth_of(h.collider);
      REQUIRE(c != nullptr);
      // The truth is the world the LiDAR saw: the point lies in its collider's
      // bounds there (5 mm range noise, a 3 cm allowance).
      btVector3 lo, hi;
      h.collider->getCollisionShape()->getAabb(c->world_T_body, lo, hi);
      bool inside = true;
      for (int i = 0; i < 3; ++i)
        inside = inside && h.point[i] >= lo[i] - 0.03 && h.point[i] <= hi[i] + 0.03;
      CHECK(inside);
      const Eigen::Vector3d in_twin = twin.world_T_link(h.side, h.link)->inverse() * h.point;
      const Eigen::Vector3d in_bullet = c->world_T_link.inverse() * h.point;
      worst_here = std::max(worst_here, (in_twin - in_bullet).norm());
      ++points;
    }
    CHECK(worst_here <= 1e-5);
    worst_point = std::max(worst_point, worst_here);

    // The teeth: the same comparison with the arms of another instant (the
    // fuse time, 50 ms before, 20 ms after), from the simulator's log, moves
    // some returns off their links by millimetres.
    for (const auto& [offset, least] : offsets) {
      const std::optional<ArmsQ> q = log_at(r.log, t + offset);
      if (!q) continue;  // 50 ms before the first scan: before the run
      wrong.place(*q);
      double off = 0.0;
      for (const ArmHit& h : hits) {
        const ColliderTruth* c = truth_of(h.collider);
        const Eigen::Vector3d in_wrong = wrong.world_T_link(h.side, h.link)->inverse() * h.point;
        off = std::max(off, (in_wrong - c->world_T_link.inverse() * h.point).norm());
      }
      if (offset != std::chrono::milliseconds(20)) {
        CAPTURE(seconds(offset));
        CHECK(off >= 0.005);
      }
      *least = std::min(*least, off);
    }
  }
  std::printf("cloud twin: %zu arm returns; twin vs Bullet: links worst %.3g m, %.3g rad; returns in their link's "
              "frame worst %.3g m. With the arms of another instant, the least (over clouds) of the largest "
              "displacement of a return: at the fuse time %.1f mm, 50 ms before %.1f mm, 20 ms after %.1f mm\n",
              points, worst_link_p, worst_link_r, worst_point, 1e3 * least_fused_teeth, 1e3 * least_early_teeth,
              1e3 * least_20ms);
}

TEST_CASE("cloud twin: a capture before the arms' history is too_old, for both arms", "[twin]") {
  SECTION("the arms recorded only from after the capture") {
    CloudPipeline p = small_pipeline();
    record_ms(p, 200, 400);
    const auto out = fuse(p, {at_ms(100), at_ms(199.5), at_ms(200), at_ms(300.25)}, at_ms(451));
    check_both(out[0], LookupStatus::too_old);
    check_both(out[1], LookupStatus::too_old);
    check_found(out[2], LookupStatus::exact);  // the oldest sample itself
    check_found(out[3], LookupStatus::interpolated);
  }
  SECTION("the history has moved past the capture (more samples than it keeps since)") {
    CloudPipeline p = small_pipeline();
    record_ms(p, 0, 3000);  // 3001 samples; the pipeline keeps about a second of them (1024 today)
    const auto out = fuse(p, {at_ms(100), at_ms(1000), at_ms(2900), at_ms(2900.5)}, at_ms(3100));
    check_both(out[0], LookupStatus::too_old);
    check_both(out[1], LookupStatus::too_old);
    check_found(out[2], LookupStatus::exact);
    check_found(out[3], LookupStatus::interpolated);
  }
}

TEST_CASE("cloud twin: a capture after the last recorded arms (the control loop stalled) is too_new, for both arms",
          "[twin]") {
  CloudPipeline p = small_pipeline();
  record_ms(p, 0, 200);  // then the loop stalls: no more arms
  const auto out = fuse(p, {at_ms(150), at_ms(200), at_ms(200.5), at_ms(300)}, at_ms(450));
  check_found(out[0], LookupStatus::exact);
  check_found(out[1], LookupStatus::exact);
  check_both(out[2], LookupStatus::too_new);  // never extrapolated, however close
  check_both(out[3], LookupStatus::too_new);
  // The age says how stale the newest arms are.
  CHECK(out[2].arms.left.age == at_ms(200.5) - at_ms(200));
  CHECK(out[3].arms.left.age == std::chrono::milliseconds(100));
  CHECK(out[3].arms.right.age == std::chrono::milliseconds(100));
}

TEST_CASE("cloud twin: a capture in a hole of the arms' history wider than its max gap is gap_too_large, for both "
          "arms",
          "[twin]") {
  // 50 ms without arms around 500 ms (a stalled loop); a 10 ms hole around 800 ms is bridged.
  CloudPipeline h = small_pipeline();
  for (int ms = 0; ms <= 1000; ++ms) {
    if ((ms > 475 && ms < 525) || (ms > 795 && ms < 805)) continue;
    const ArmsQ q = arms_q(at_ms(ms));
    h.record_arms(at_ms(ms), q.left, q.right);
  }
  const auto fused = fuse(h, {at_ms(474.5), at_ms(475), at_ms(476), at_ms(500), at_ms(524.9), at_ms(525),
                              at_ms(800), at_ms(801.5)},
                          at_ms(1000));
  check_found(fused[0], LookupStatus::interpolated);
  check_found(fused[1], LookupStatus::exact);
  check_both(fused[2], LookupStatus::gap_too_large);
  check_both(fused[3], LookupStatus::gap_too_large);
  check_both(fused[4], LookupStatus::gap_too_large);
  check_found(fused[5], LookupStatus::exact);
  check_found(fused[6], LookupStatus::interpolated);  // inside the 10 ms hole
  check_found(fused[7], LookupStatus::interpolated);
  // The age: since the sample before the hole.
  CHECK(fused[3].arms.left.age == std::chrono::milliseconds(25));
  CHECK(fused[3].arms.right.age == std::chrono::milliseconds(25));
}
