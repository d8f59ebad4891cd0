// The simulated sensors (examples/sim/sim_sensors.hpp) against closed forms:
// LiDAR ranges by ray–plane and ray–sphere intersections, beam elevations and
// column azimuths from the configuration, the LiDAR frame; the 360° image's
// pixels from the equirectangular convention of perception_api.md; the stereo
// depth of a fronto-parallel plane; the scheduler's capture and release
// times at 1 ms ticks. Directions and intersections are computed here from
// the requirement, not with the header's helpers. Bullet's own rayTest is the
// oracle of the ray caster on the robot's and the scene's shapes.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <numbers>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <Eigen/Geometry>

#include <sim/bullet_robot.hpp>
#include <sim/sim_sensors.hpp>
#include <sim/sim_world.hpp>
#include <sim/task_scene.hpp>

#include "support/closed_form_distance.hpp"
#include "support/dual_arm_robot.hpp"
#include "support/seed.hpp"

namespace {

using duet::perception::Rgb8;
using duet::sim::LidarConfig;
using duet::sim::LidarScan;
using Vec3 = Eigen::Vector3d;
constexpr double pi = std::numbers::pi;
constexpr double not_a_number = std::numeric_limits<double>::quiet_NaN();

btVector3 bt(const Vec3& v) { return {v.x(), v.y(), v.z()}; }

/// A sphere (centre, radius) and the large box wall whose front face is the
/// plane x = wall_x, |y|, |z| ≤ wall_half [m].
struct Shapes {
  Vec3 sphere_c{1.5, 0.8, 0.1};
  double sphere_r = 0.4;
  double wall_x = 3.0;
  double wall_half = 5.0;
};

/// Static bodies in a SimWorld; removed before the world goes.
struct Scene {
  duet::sim::SimWorld world = *duet::sim::SimWorld::create();
  std::vector<std::unique_ptr<btCollisionShape>> shapes;
  std::vector<std::unique_ptr<btRigidBody>> bodies;
  btRigidBody* sphere = nullptr;
  btRigidBody* wall = nullptr;
  Shapes s;

  explicit Scene(const Shapes& shapes_in = {}, bool with_sphere = true, bool with_wall = true) : s(shapes_in) {
    if (with_sphere) sphere = add(std::make_unique<btSphereShape>(s.sphere_r), s.sphere_c);
    if (with_wall)
      wall = add(std::make_unique<btBoxShape>(btVector3(0.05, s.wall_half, s.wall_half)), Vec3(s.wall_x + 0.05, 0, 0));
  }
  ~Scene() {
    for (auto& b : bodies) world.world().removeRigidBody(b.get());
  }
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  btRigidBody* add(std::unique_ptr<btCollisionShape> shape, const Vec3& p, const Eigen::Matrix3d& R = Eigen::Matrix3d::Identity()) {
    btRigidBody::btRigidBodyConstructionInfo info(0.0, nullptr, shape.get());
    auto body = std::make_unique<btRigidBody>(info);
    btMatrix3x3 basis(R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2), R(2, 0), R(2, 1), R(2, 2));
    body->setWorldTransform(btTransform(basis, bt(p)));
    world.world().addRigidBody(body.get());
    shapes.push_back(std::move(shape));
    bodies.push_back(std::move(body));
    return bodies.back().get();
  }
  void move(btRigidBody* body, const Vec3& p) {
    btTransform t = body->getWorldTransform();
    t.setOrigin(bt(p));
    body->setWorldTransform(t);
    world.world().updateAabbs();
  }
};

/// The closest positive intersection of o + t·d (d unit) with the sphere, or none.
std::optional<double> ray_sphere(const Vec3& o, const Vec3& d, const Vec3& c, double r) {
  const Vec3 m = o - c;
  const double b = m.dot(d), q = m.squaredNorm() - r * r;
  const double disc = b * b - q;
  if (disc < 0.0 || q < 0.0) return std::nullopt;
  const double t = -b - std::sqrt(disc);
  if (t < 0.0) return std::nullopt;
  return t;
}
/// The front face of the wall (x = wall_x, seen from x < wall_x).
std::optional<double> ray_wall(const Vec3& o, const Vec3& d, const Shapes& s) {
  if (!(d.x() > 0.0) || o.x() > s.wall_x) return std::nullopt;
  const double t = (s.wall_x - o.x()) / d.x();
  const Vec3 p = o + t * d;
  if (std::abs(p.y()) > s.wall_half || std::abs(p.z()) > s.wall_half) return std::nullopt;
  return t;
}

enum class Hit { none, sphere, wall };
struct Expected {
  Hit what = Hit::none;
  double t = not_a_number;
};
Expected closed_form(const Vec3& o, const Vec3& d, const Shapes& s, bool sphere, bool wall, double max_range) {
  Expected e;
  if (sphere)
    if (auto t = ray_sphere(o, d, s.sphere_c, s.sphere_r); t && *t <= max_range) e = {Hit::sphere, *t};
  if (wall)
    if (auto t = ray_wall(o, d, s); t && *t <= max_range && (e.what == Hit::none || *t < e.t)) e = {Hit::wall, *t};
  return e;
}

/// The LiDAR's ray (c, k) in its own frame, from the requirement: beams
/// evenly spaced from elevation_min to elevation_max, columns at azimuth
/// 2π·c/columns from +x towards +y.
Vec3 lidar_ray(const LidarConfig& c, int column, int beam) {
  const double el =
      c.beams == 1 ? c.elevation_min_rad
                   : c.elevation_min_rad + (c.elevation_max_rad - c.elevation_min_rad) * beam / (c.beams - 1);
  const double az = 2.0 * pi * column / c.columns;
  return {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
}

LidarConfig test_lidar() {
  LidarConfig c;
  c.beams = 16;
  c.columns = 900;
  c.elevation_min_rad = -15.0 * pi / 180.0;
  c.elevation_max_rad = 15.0 * pi / 180.0;
  c.min_range_m = 0.1;
  c.max_range_m = 10.0;
  c.record_hits = true;
  c.base_T_lidar = Eigen::Isometry3d::Identity();
  return c;
}

duet::sim::SurfacePalette palette_for(const Scene& scene, Rgb8 sphere, Rgb8 wall) {
  duet::sim::SurfacePalette p;
  if (scene.sphere) p.set_solid(scene.sphere, sphere);
  if (scene.wall) p.set_solid(scene.wall, wall);
  return p;
}

/// Checks a scan against the closed forms for a LiDAR at base_T_lidar.
void check_scan(const LidarScan& scan, const LidarConfig& c, const Scene& scene, bool sphere, bool wall) {
  REQUIRE(scan.lidar_cloud.consistent());
  REQUIRE(scan.ray_index.size() == scan.lidar_cloud.size());
  REQUIRE(scan.hit_objects.size() == scan.lidar_cloud.size());
  const Vec3 o = c.base_T_lidar.translation();
  std::size_t next = 0, expected_points = 0;
  double worst_range = 0.0, worst_angle = 0.0, worst_world = 0.0;
  for (int col = 0; col < c.columns; ++col)
    for (int beam = 0; beam < c.beams; ++beam) {
      const Vec3 d_lidar = lidar_ray(c, col, beam);
      const Vec3 d = c.base_T_lidar.linear() * d_lidar;
      const Expected e = closed_form(o, d, scene.s, sphere, wall, c.max_range_m);
      if (e.what == Hit::none || e.t < c.min_range_m) continue;
      ++expected_points;
      REQUIRE(next < scan.lidar_cloud.size());
      const auto ray = static_cast<std::uint32_t>(col * c.beams + beam);
      REQUIRE(scan.ray_index[next] == ray);  // column by column, beam by beam
      CHECK(scan.hit_objects[next] == (e.what == Hit::sphere ? static_cast<const btCollisionObject*>(scene.sphere)
                                                             : static_cast<const btCollisionObject*>(scene.wall)));
      CHECK(scan.lidar_cloud.status[next] == duet::perception::PointStatus::uncoloured);
      const Vec3 p = scan.lidar_cloud.points[next].cast<double>();
      worst_range = std::max(worst_range, std::abs(p.norm() - e.t));
      // Elevation and azimuth of the point in the LiDAR frame are the beam's and the column's.
      const double el = std::atan2(p.z(), std::hypot(p.x(), p.y()));
      const double az = std::atan2(p.y(), p.x());
      const double want_el = std::asin(d_lidar.z());
      double daz = std::remainder(az - 2.0 * pi * col / c.columns, 2.0 * pi);
      worst_angle = std::max({worst_angle, std::abs(el - want_el), std::abs(daz)});
      // Moved to base, the point lies on the closed-form hit.
      worst_world = std::max(worst_world, (c.base_T_lidar * p - (o + e.t * d)).norm());
      ++next;
    }
  CHECK(scan.lidar_cloud.size() == expected_points);
  CHECK(worst_range <= 1e-6);
  CHECK(worst_angle <= 1e-6);
  CHECK(worst_world <= 1e-6);
  INFO("worst range " << worst_range << " m, angle " << worst_angle << " rad, world " << worst_world << " m");
  CHECK(expected_points > 0);
}

Eigen::Isometry3d pose(const Vec3& p, double yaw, double pitch = 0.0, double roll = 0.0) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(yaw, Vec3::UnitZ()) * Eigen::AngleAxisd(pitch, Vec3::UnitY()) *
                Eigen::AngleAxisd(roll, Vec3::UnitX()))
                   .toRotationMatrix();
  T.translation() = p;
  return T;
}

/// A 360° pixel centre's direction from the convention: u = W(0.5 − λ/2π),
/// v = H(0.5 − φ/π), inverted.
Vec3 panorama_ray(int col, int row, int W, int H) {
  const double lon = 2.0 * pi * (0.5 - (col + 0.5) / W);
  const double lat = pi * (0.5 - (row + 0.5) / H);
  return {std::cos(lat) * std::cos(lon), std::cos(lat) * std::sin(lon), std::sin(lat)};
}

}  // namespace

namespace Catch {
template <>
struct StringMaker<Rgb8> {
  static std::string convert(const Rgb8& c) {
    return "rgb(" + std::to_string(c.r) + ", " + std::to_string(c.g) + ", " + std::to_string(c.b) + ")";
  }
};
}  // namespace Catch

TEST_CASE("LiDAR ranges, count, elevations and azimuths match ray-plane and ray-sphere closed forms",
          "[sim_sensors][lidar]") {
  Scene scene;
  duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
  LidarConfig c = test_lidar();
  SECTION("identity mount") {}
  SECTION("sphere behind max range") { c.max_range_m = 2.5; }
  SECTION("few beams, few columns, asymmetric elevations") {
    c.beams = 3;
    c.columns = 7;
    c.elevation_min_rad = -0.3;
    c.elevation_max_rad = 0.1;
  }
  SECTION("one beam") {
    c.beams = 1;
    c.elevation_min_rad = c.elevation_max_rad = 0.05;
  }
  auto lidar = duet::sim::Lidar::create(c);
  REQUIRE(lidar);
  LidarScan scan;
  lidar->capture(caster, 0.25, scan);
  CHECK(scan.capture_time_s == 0.25);
  check_scan(scan, c, scene, true, true);
}

TEST_CASE("LiDAR frame: a translated and rotated base_T_lidar moves the points as the closed form says",
          "[sim_sensors][lidar]") {
  Scene scene;
  duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
  LidarConfig c = test_lidar();
  SECTION("translated") { c.base_T_lidar = pose({0.5, -0.2, 0.3}, 0.0); }
  SECTION("yawed") { c.base_T_lidar = pose({0.0, 0.0, 0.0}, 0.5); }
  SECTION("translated, yawed, pitched and rolled") { c.base_T_lidar = pose({0.4, 0.3, -0.2}, -0.7, 0.2, 0.3); }
  auto lidar = duet::sim::Lidar::create(c);
  REQUIRE(lidar);
  LidarScan scan;
  lidar->capture(caster, 0.0, scan);
  check_scan(scan, c, scene, true, true);
  CHECK(scan.base_T_lidar.isApprox(c.base_T_lidar));
}

TEST_CASE("LiDAR: no return, no point, nearer than min range, no point, the floor returns", "[sim_sensors][lidar]") {
  SECTION("nothing to hit") {
    Scene scene(Shapes{}, false, false);
    duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
    auto lidar = duet::sim::Lidar::create(test_lidar());
    LidarScan scan;
    lidar->capture(caster, 0.0, scan);
    CHECK(scan.lidar_cloud.empty());
  }
  SECTION("a sphere around the min range") {
    Shapes s;
    s.sphere_c = {0.25, 0.0, 0.0};
    s.sphere_r = 0.2;  // front at 0.05 m, inside min range 0.1
    Scene scene(s, true, false);
    duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
    const LidarConfig c = test_lidar();
    auto lidar = duet::sim::Lidar::create(c);
    LidarScan scan;
    lidar->capture(caster, 0.0, scan);
    check_scan(scan, c, scene, true, false);
  }
  SECTION("the floor plane z = −1") {
    Scene scene(Shapes{}, false, false);
    duet::sim::SceneRayCaster caster(scene.world.world(), -1.0);
    LidarConfig c = test_lidar();
    auto lidar = duet::sim::Lidar::create(c);
    LidarScan scan;
    lidar->capture(caster, 0.0, scan);
    std::size_t want = 0;
    double worst = 0.0;
    std::size_t i = 0;
    for (int col = 0; col < c.columns; ++col)
      for (int beam = 0; beam < c.beams; ++beam) {
        const Vec3 d = lidar_ray(c, col, beam);
        if (!(d.z() < 0.0) || -1.0 / d.z() > c.max_range_m) continue;
        ++want;
        if (i < scan.lidar_cloud.size()) {
          worst = std::max(worst, std::abs(double(scan.lidar_cloud.points[i].z()) + 1.0));
          CHECK(scan.hit_objects[i] == nullptr);
        }
        ++i;
      }
    CHECK(scan.lidar_cloud.size() == want);
    CHECK(worst <= 1e-6);
  }
}

TEST_CASE("LiDAR range noise: seeded, zero mean, sigma as configured, deterministic", "[sim_sensors][lidar]") {
  Scene scene;
  duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
  LidarConfig c = test_lidar();
  c.range_noise_sigma_m = 0.01;
  c.seed = duet::test::seed();
  auto a = duet::sim::Lidar::create(c), b = duet::sim::Lidar::create(c);
  LidarScan sa, sb, exact;
  a->capture(caster, 0.0, sa);
  b->capture(caster, 0.0, sb);
  REQUIRE(sa.lidar_cloud.size() == sb.lidar_cloud.size());
  CHECK(sa.lidar_cloud.points == sb.lidar_cloud.points);
  LidarConfig c0 = c;
  c0.range_noise_sigma_m = 0.0;
  duet::sim::Lidar::create(c0)->capture(caster, 0.0, exact);
  REQUIRE(exact.lidar_cloud.size() == sa.lidar_cloud.size());
  double sum = 0.0, sum2 = 0.0, worst_dir = 0.0;
  const auto n = static_cast<double>(sa.lidar_cloud.size());
  for (std::size_t i = 0; i < sa.lidar_cloud.size(); ++i) {
    const Vec3 p = sa.lidar_cloud.points[i].cast<double>(), q = exact.lidar_cloud.points[i].cast<double>();
    const double e = p.norm() - q.norm();
    sum += e;
    sum2 += e * e;
    worst_dir = std::max(worst_dir, (p.normalized() - q.normalized()).norm());  // noise along the ray only
  }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  CHECK(std::abs(mean) < 5.0 * 0.01 / std::sqrt(n));
  CHECK(sd == Approx(0.01).epsilon(0.05));
  CHECK(worst_dir < 1e-6);
  // The next scan draws new noise.
  LidarScan next;
  a->capture(caster, 0.1, next);
  CHECK(next.lidar_cloud.points != sa.lidar_cloud.points);
}

TEST_CASE("360° image: pixels whose centre ray hits the sphere have its colour, the sky elsewhere",
          "[sim_sensors][panorama]") {
  const Rgb8 sphere_colour{200, 10, 20}, wall_colour{10, 200, 30};
  Shapes s;
  Eigen::Isometry3d base_T_camera = Eigen::Isometry3d::Identity();
  bool wall = false;
  SECTION("a sphere ahead-left, no wall, camera at the origin") {}
  SECTION("a sphere and the wall, camera translated and yawed") {
    wall = true;
    base_T_camera = pose({0.2, -0.1, 0.15}, 0.4);
  }
  SECTION("a sphere overhead-behind, camera pitched and rolled") {
    s.sphere_c = {-0.7, -0.3, 1.2};
    base_T_camera = pose({0.1, 0.0, 0.0}, 0.0, 0.3, -0.2);
  }
  Scene scene(s, true, wall);
  duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
  duet::sim::PanoramaConfig pc;
  pc.width = 256;
  pc.height = 128;
  pc.max_range_m = 20.0;
  pc.base_T_camera = base_T_camera;
  auto camera = duet::sim::PanoramaCamera::create(pc);
  REQUIRE(camera);
  const auto palette = palette_for(scene, sphere_colour, wall_colour);
  duet::sim::Panorama out;
  camera->capture(caster, palette, 0.5, out);
  REQUIRE(out.image.consistent());
  REQUIRE(out.image.width == pc.width);
  REQUIRE(out.image.height == pc.height);
  CHECK(out.capture_time_s == 0.5);
  int sphere_px = 0, mismatches = 0;
  for (int row = 0; row < pc.height; ++row)
    for (int col = 0; col < pc.width; ++col) {
      const Vec3 d = base_T_camera.linear() * panorama_ray(col, row, pc.width, pc.height);
      const Expected e = closed_form(base_T_camera.translation(), d, scene.s, true, wall, pc.max_range_m);
      const Rgb8 want = e.what == Hit::sphere ? sphere_colour : e.what == Hit::wall ? wall_colour : palette.sky();
      sphere_px += e.what == Hit::sphere;
      if (!(out.image.at(col, row) == want)) ++mismatches;
    }
  CHECK(mismatches == 0);
  CHECK(sphere_px > 20);
}

TEST_CASE("360° image: forward is the centre column, left is left of it, up is the top row", "[sim_sensors][panorama]") {
  // Three small spheres; each covers the pixel its direction falls in.
  const int W = 512, H = 256;
  Scene scene(Shapes{}, false, false);
  btRigidBody* ahead = scene.add(std::make_unique<btSphereShape>(0.1), {2.0, 0.0, 0.0});
  btRigidBody* left = scene.add(std::make_unique<btSphereShape>(0.1), {0.0, 2.0, 0.0});
  btRigidBody* up = scene.add(std::make_unique<btSphereShape>(0.1), {0.0, 0.0, 2.0});
  duet::sim::SurfacePalette palette;
  palette.set_solid(ahead, {255, 0, 0});
  palette.set_solid(left, {0, 255, 0});
  palette.set_solid(up, {0, 0, 255});
  duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
  duet::sim::PanoramaConfig pc;
  pc.width = W;
  pc.height = H;
  pc.base_T_camera = Eigen::Isometry3d::Identity();
  auto camera = duet::sim::PanoramaCamera::create(pc);
  duet::sim::Panorama out;
  camera->capture(caster, palette, 0.0, out);
  CHECK(out.image.at(W / 2, H / 2) == Rgb8{255, 0, 0});
  CHECK(out.image.at(W / 2 - 1, H / 2 - 1) == Rgb8{255, 0, 0});
  CHECK(out.image.at(W / 4, H / 2) == Rgb8{0, 255, 0});
  CHECK(out.image.at(3 * W / 4, H / 2) == palette.sky());  // right (−y) sees nothing
  CHECK(out.image.at(0, 0) == Rgb8{0, 0, 255});
  CHECK(out.image.at(W - 1, 0) == Rgb8{0, 0, 255});
  CHECK(out.image.at(0, H - 1) == palette.sky());
}

TEST_CASE("surface colours: the table's 5 cm checkerboard, the floor, unknown objects", "[sim_sensors][colours]") {
  // A camera looking straight down on a table-like box; every pixel's colour
  // from the closed-form hit point and the checkerboard's parity.
  Scene scene(Shapes{}, false, false);
  const Vec3 table_c{0.75, 0.0, 0.725};
  btRigidBody* table = scene.add(std::make_unique<btBoxShape>(btVector3(0.4, 0.6, 0.025)), table_c);
  btRigidBody* stranger = scene.add(std::make_unique<btBoxShape>(btVector3(0.02, 0.02, 0.02)), {-3.0, 3.0, 0.5});
  duet::sim::SurfaceColours colours;
  duet::sim::SurfacePalette palette(colours);
  palette.set_checker(table, colours.table_light, colours.table_dark, 0.05);
  duet::sim::SceneRayCaster caster(scene.world.world(), 0.0);
  CHECK(palette.colour(stranger, Vec3(-3.0, 3.0, 0.52)) == colours.unknown);
  CHECK(palette.colour(nullptr, Vec3::Zero()) == colours.unknown);
  CHECK(palette.floor_colour(Vec3(0.1, 0.1, 0.0)) != palette.floor_colour(Vec3(0.6, 0.1, 0.0)));
  CHECK(colours.table_light != colours.table_dark);

  duet::sim::StereoConfig sc;
  sc.intrinsics = *duet::perception::PinholeIntrinsics::create(100.0, 100.0, 80.0, 60.0, 160, 120);
  // Optical frame 1.5 m above the table's centre, z down, x along world −y.
  sc.base_T_optical = Eigen::Isometry3d::Identity();
  sc.base_T_optical.linear() << 0, -1, 0, -1, 0, 0, 0, 0, -1;
  sc.base_T_optical.translation() = Vec3(0.75, 0.0, 2.25);
  sc.max_depth_m = 3.0;
  auto camera = duet::sim::StereoCamera::create(sc);
  REQUIRE(camera);
  duet::sim::StereoFrame frame;
  camera->capture(caster, palette, 0.0, frame);
  int checked = 0, wrong = 0, light = 0, dark = 0, floor = 0;
  const auto& K = sc.intrinsics;
  for (int row = 0; row < K.height; ++row)
    for (int col = 0; col < K.width; ++col) {
      const Vec3 d = (sc.base_T_optical.linear() * Vec3((col + 0.5 - K.cx) / K.fx, (row + 0.5 - K.cy) / K.fy, 1.0))
                         .normalized();
      const Vec3 o = sc.base_T_optical.translation();
      const double t = (0.75 - o.z()) / d.z();
      const Vec3 p = o + t * d;
      const Vec3 local = p - table_c;
      if (std::abs(local.x()) > 0.4 || std::abs(local.y()) > 0.6) {
        // Past the table's top: its side (skipped) or the floor at z = 0.
        const Vec3 low = o + (0.70 - o.z()) / d.z() * d - table_c;
        if (std::abs(low.x()) <= 0.4 && std::abs(low.y()) <= 0.6) continue;
        const double tf = -o.z() / d.z();
        CHECK(frame.colour.at(col, row) == palette.floor_colour(o + tf * d));
        ++floor;
        continue;
      }
      const double fx = local.x() / 0.05, fy = local.y() / 0.05;
      if (std::abs(fx - std::round(fx)) < 1e-6 || std::abs(fy - std::round(fy)) < 1e-6) continue;
      const bool even = (static_cast<long>(std::floor(fx)) + static_cast<long>(std::floor(fy))) % 2 == 0;
      const Rgb8 want = even ? colours.table_light : colours.table_dark;
      (even ? light : dark) += 1;
      ++checked;
      if (!(frame.colour.at(col, row) == want)) ++wrong;
    }
  CHECK(wrong == 0);
  CHECK(checked > 1000);
  CHECK(light > 100);
  CHECK(dark > 100);
  CHECK(floor > 100);
}

TEST_CASE("stereo depth is the closed-form z of a fronto-parallel plane, NaN past the max depth",
          "[sim_sensors][stereo]") {
  Shapes s;
  Scene scene(s, false, true);
  duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
  const Rgb8 wall_colour{10, 200, 30};
  const auto palette = palette_for(scene, {}, wall_colour);
  duet::sim::StereoConfig sc;
  sc.intrinsics = *duet::perception::PinholeIntrinsics::create(100.0, 110.0, 81.0, 58.5, 160, 120);
  // Optical z = world x, x = world −y, y = world −z: facing the wall.
  sc.base_T_optical = Eigen::Isometry3d::Identity();
  sc.base_T_optical.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  sc.base_T_optical.translation() = Vec3(0.4, 0.2, -0.1);
  const double want_z = s.wall_x - 0.4;
  SECTION("within range: every pixel has the plane's depth and the wall's colour") {
    sc.max_depth_m = 4.0;
    auto camera = duet::sim::StereoCamera::create(sc);
    REQUIRE(camera);
    duet::sim::StereoFrame frame;
    camera->capture(caster, palette, 1.0, frame);
    REQUIRE(frame.depth.consistent());
    REQUIRE(frame.depth.width == 160);
    REQUIRE(frame.depth.height == 120);
    REQUIRE(frame.colour.consistent());
    double worst = 0.0;
    int wrong_colour = 0;
    for (const float z : frame.depth.depth_m) worst = std::max(worst, std::abs(double(z) - want_z));
    for (const Rgb8 c : frame.colour.pixels) wrong_colour += !(c == wall_colour);
    CHECK(worst <= 1e-6);
    CHECK(wrong_colour == 0);
    // The cloud of the grid lies on the plane (x_world = wall_x).
    duet::perception::PointCloud cloud;
    REQUIRE(duet::perception::depth_to_cloud(frame.depth, frame.colour, sc.intrinsics, 0.05, 10.0, cloud));
    REQUIRE(cloud.size() == 160u * 120u);
    double worst_plane = 0.0;
    for (const auto& p : cloud.points)
      worst_plane = std::max(worst_plane, std::abs((sc.base_T_optical * p.cast<double>()).x() - s.wall_x));
    CHECK(worst_plane <= 1e-5);
  }
  SECTION("past the max depth: NaN, the colour still the wall's") {
    sc.max_depth_m = want_z - 0.01;
    auto camera = duet::sim::StereoCamera::create(sc);
    duet::sim::StereoFrame frame;
    camera->capture(caster, palette, 1.0, frame);
    for (const float z : frame.depth.depth_m) CHECK(std::isnan(z));
    CHECK(frame.colour.at(80, 60) == wall_colour);
  }
  SECTION("a sphere in front: its closed-form z; no hit at all: NaN and the sky") {
    Scene sphere_only(Shapes{}, true, false);
    duet::sim::SceneRayCaster c2(sphere_only.world.world(), std::nullopt);
    sc.max_depth_m = 4.0;
    sc.base_T_optical.translation() = Vec3(0.0, 0.8, 0.1);  // straight at the sphere's centre
    auto camera = duet::sim::StereoCamera::create(sc);
    duet::sim::StereoFrame frame;
    const auto pal = palette_for(sphere_only, {200, 10, 20}, {});
    camera->capture(c2, pal, 0.0, frame);
    const auto& K = sc.intrinsics;
    int on_sphere = 0, sky = 0;
    double worst = 0.0;
    for (int row = 0; row < K.height; ++row)
      for (int col = 0; col < K.width; ++col) {
        const Vec3 ray((col + 0.5 - K.cx) / K.fx, (row + 0.5 - K.cy) / K.fy, 1.0);
        const Vec3 d = sc.base_T_optical.linear() * ray.normalized();
        const auto t = ray_sphere(sc.base_T_optical.translation(), d, sphere_only.s.sphere_c, sphere_only.s.sphere_r);
        const float z = frame.depth.depth_m[static_cast<std::size_t>(row * K.width + col)];
        if (t) {
          ++on_sphere;
          worst = std::max(worst, std::abs(double(z) - *t * ray.normalized().z()));
          CHECK(frame.colour.at(col, row) == Rgb8{200, 10, 20});
        } else {
          ++sky;
          CHECK(std::isnan(z));
          CHECK(frame.colour.at(col, row) == pal.sky());
        }
      }
    CHECK(worst <= 1e-6);
    CHECK(on_sphere > 500);
    CHECK(sky > 500);
  }
}

TEST_CASE("stereo depth noise grows with depth squared, seeded", "[sim_sensors][stereo]") {
  Scene scene(Shapes{}, false, true);
  duet::sim::SceneRayCaster caster(scene.world.world(), std::nullopt);
  duet::sim::StereoConfig sc;
  sc.base_T_optical.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  sc.max_depth_m = 4.0;
  sc.depth_noise_per_m = 0.002;  // σ = 0.002 · z² [m]
  sc.seed = duet::test::seed();
  for (const double x : {1.0, 2.0}) {
    sc.base_T_optical.translation() = Vec3(x, 0.0, 0.0);
    const double z = 3.0 - x;
    auto camera = duet::sim::StereoCamera::create(sc);
    auto twin = duet::sim::StereoCamera::create(sc);
    duet::sim::StereoFrame a, b;
    camera->capture(caster, duet::sim::SurfacePalette{}, 0.0, a);
    twin->capture(caster, duet::sim::SurfacePalette{}, 0.0, b);
    CHECK(std::equal(a.depth.depth_m.begin(), a.depth.depth_m.end(), b.depth.depth_m.begin()));
    double sum = 0.0, sum2 = 0.0;
    for (const float v : a.depth.depth_m) {
      sum += double(v) - z;
      sum2 += (double(v) - z) * (double(v) - z);
    }
    const auto n = static_cast<double>(a.depth.depth_m.size());
    const double sd = std::sqrt(sum2 / n - (sum / n) * (sum / n));
    CHECK(sd == Approx(0.002 * z * z).epsilon(0.05));
  }
}

TEST_CASE("scheduler: captures at the rate, each available exactly at capture + latency, not before",
          "[sim_sensors][timing]") {
  Scene scene;
  duet::sim::SimSensorsConfig config;
  config.floor_z_m = std::nullopt;
  config.lidar = test_lidar();
  config.lidar->beams = 4;
  config.lidar->columns = 90;
  config.lidar->rate_hz = 10.0;
  config.lidar->latency_s = 0.02;
  config.panorama = duet::sim::PanoramaConfig{};
  config.panorama->width = 64;
  config.panorama->height = 32;
  config.panorama->rate_hz = 2.0;
  config.panorama->latency_s = 0.05;
  config.stereo = duet::sim::StereoConfig{};
  config.stereo->intrinsics = *duet::perception::PinholeIntrinsics::create(20.0, 20.0, 16.0, 12.0, 32, 24);
  config.stereo->rate_hz = 15.0;
  config.stereo->latency_s = 0.1;  // longer than the period: two frames in flight
  auto sensors = duet::sim::SimSensors::create(scene.world.world(), palette_for(scene, {1, 2, 3}, {4, 5, 6}), config);
  REQUIRE(sensors);

  // Ticks of 1 ms as the episode loop has them: t = i · 1 ms.
  struct Seen {
    double capture, taken;
  };
  std::vector<Seen> lidar, panorama, stereo;
  LidarScan scan;
  duet::sim::Panorama image;
  duet::sim::StereoFrame frame;
  std::size_t sphere_points_at_0_3 = 0;
  const int ticks = 1000;
  for (int i = 0; i <= ticks; ++i) {
    const double t = i * 1e-3;
    if (i == 250) scene.move(scene.sphere, {1.5, -0.8, 0.1});  // between the captures at 0.2 and 0.3
    sensors->poll(t);
    while (sensors->take_ready(t, scan)) {
      lidar.push_back({scan.capture_time_s, t});
      if (std::abs(scan.capture_time_s - 0.3) < 1e-9)
        for (const auto* o : scan.hit_objects) sphere_points_at_0_3 += o == scene.sphere;
      // The sphere moved to −y at 0.25 s: the scan taken at 0.3 s sees it there.
      if (std::abs(scan.capture_time_s - 0.3) < 1e-9)
        for (std::size_t k = 0; k < scan.lidar_cloud.size(); ++k)
          if (scan.hit_objects[k] == scene.sphere) CHECK(scan.lidar_cloud.points[k].y() < 0.0f);
    }
    while (sensors->take_ready(t, image)) panorama.push_back({image.capture_time_s, t});
    while (sensors->take_ready(t, frame)) stereo.push_back({frame.capture_time_s, t});
  }
  CHECK(sphere_points_at_0_3 > 0);
  // Capture k at the first tick at or after k / rate; available at the first
  // tick at or after capture + latency; nothing left over but what is not yet due.
  auto check = [&](const std::vector<Seen>& seen, double rate, double latency) {
    const double tick = 1e-3;
    int k = 0;
    for (; k / rate + latency <= ticks * tick + 1e-9; ++k) {
      INFO("capture " << k << " at rate " << rate);
      REQUIRE(static_cast<std::size_t>(k) < seen.size());
      const double want_capture = std::ceil(k / rate / tick - 1e-6) * tick;
      CHECK(seen[static_cast<std::size_t>(k)].capture == Approx(want_capture).margin(1e-12));
      const double want_taken = std::ceil((want_capture + latency) / tick - 1e-6) * tick;
      CHECK(seen[static_cast<std::size_t>(k)].taken == Approx(want_taken).margin(1e-12));
      CHECK(seen[static_cast<std::size_t>(k)].taken >= seen[static_cast<std::size_t>(k)].capture + latency - 1e-9);
    }
    CHECK(seen.size() == static_cast<std::size_t>(k));
  };
  check(lidar, 10.0, 0.02);
  check(panorama, 2.0, 0.05);
  check(stereo, 15.0, 0.1);
  // Not before: one tick before the release nothing is handed out.
  auto again = duet::sim::SimSensors::create(scene.world.world(), duet::sim::SurfacePalette{}, config);
  again->poll(0.0);
  CHECK_FALSE(again->take_ready(0.019, scan));
  CHECK(again->take_ready(0.020, scan));
  CHECK_FALSE(again->take_ready(0.049, image));
  CHECK(again->take_ready(0.050, image));
  CHECK_FALSE(again->take_ready(0.0999, frame));
  CHECK(again->take_ready(0.1, frame));
}

TEST_CASE("configs are validated", "[sim_sensors]") {
  LidarConfig c = test_lidar();
  CHECK(duet::sim::Lidar::create(c));
  auto bad = [](LidarConfig x) { return !duet::sim::Lidar::create(x).has_value(); };
  LidarConfig x = c;
  x.beams = 0;
  CHECK(bad(x));
  x = c;
  x.columns = 0;
  CHECK(bad(x));
  x = c;
  x.elevation_max_rad = x.elevation_min_rad - 0.1;
  CHECK(bad(x));
  x = c;
  x.elevation_max_rad = 2.0;
  CHECK(bad(x));
  x = c;
  x.min_range_m = x.max_range_m + 1;
  CHECK(bad(x));
  x = c;
  x.rate_hz = 0.0;
  CHECK(bad(x));
  x = c;
  x.latency_s = -0.1;
  CHECK(bad(x));
  x = c;
  x.range_noise_sigma_m = not_a_number;
  CHECK(bad(x));
  x = c;
  x.base_T_lidar.linear() *= 2.0;
  CHECK(bad(x));
  duet::sim::PanoramaConfig p;
  CHECK(duet::sim::PanoramaCamera::create(p));
  p.width = 0;
  CHECK_FALSE(duet::sim::PanoramaCamera::create(p));
  duet::sim::StereoConfig s;
  CHECK(duet::sim::StereoCamera::create(s));
  s.max_depth_m = not_a_number;
  CHECK_FALSE(duet::sim::StereoCamera::create(s));
}

namespace {

using Vec7 = Eigen::Matrix<double, 7, 1>;
const duet::test::DualArmRobot& robot_model() {
  static const duet::test::DualArmRobot robot;
  return robot;
}
/// The robot, arms forward over the table, and the cubes scene.
struct RobotScene {
  duet::sim::SimWorld world = *duet::sim::SimWorld::create();
  duet::sim::BulletRobot robot;
  duet::sim::TaskScene scene;
  RobotScene()
      : robot(*duet::sim::BulletRobot::create(world, robot_model().description, robot_model().arms, q_ready(),
                                              q_ready(), robot_model().allowed)),
        scene(duet::sim::TaskScene::create(world.world(), duet::sim::Task::cubes, duet::test::seed())) {
    world.world().updateAabbs();
  }
  static Vec7 q_ready() {
    Vec7 q;
    q << 0.0, 0.4, 0.0, 1.6, 0.0, 1.1, 0.0;
    return q;
  }
};

}  // namespace

TEST_CASE("surface colours: the arms are told apart, the scene's objects have their palette", "[sim_sensors][colours]") {
  RobotScene rs;
  const auto palette = duet::sim::SurfacePalette::for_scene(rs.scene, rs.robot);
  const btMultiBody& mb = *rs.robot.multibody();
  std::vector<Rgb8> left, right;
  for (int i = -1; i < mb.getNumLinks(); ++i) {
    const btCollisionObject* o = i < 0 ? mb.getBaseCollider() : mb.getLink(i).m_collider;
    if (o == nullptr) continue;
    const auto part = rs.robot.classify(o);
    const Rgb8 c = palette.colour(o, Vec3::Zero());
    CHECK(c != palette.colours().unknown);
    if (part.part == duet::sim::BodyPart::arm_link || part.part == duet::sim::BodyPart::finger)
      (part.side == duet::Side::left ? left : right).push_back(c);
  }
  REQUIRE(!left.empty());
  REQUIRE(!right.empty());
  for (const Rgb8 l : left)
    for (const Rgb8 r : right) CHECK(l != r);
  for (const char* name : {"cube0", "cube1", "cube2", "table"})
    CHECK(palette.colour(rs.scene.body(name), rs.scene.pose(name).translation()) != palette.colours().unknown);
  CHECK(palette.colour(rs.scene.body("cube0"), Vec3::Zero()) != palette.colour(rs.scene.body("cube1"), Vec3::Zero()));
  // The table top: two points 5 cm apart along x are on squares of different colours.
  const btRigidBody* table = rs.scene.body("table");
  CHECK(palette.colour(table, {0.625, 0.025, 0.75}) != palette.colour(table, {0.675, 0.025, 0.75}));
  CHECK(palette.colour(table, {0.625, 0.025, 0.75}) == palette.colour(table, {0.725, 0.025, 0.75}));
}

TEST_CASE("the ray caster agrees with Bullet's rayTest on the robot's and the scene's shapes", "[sim_sensors][oracle]") {
  RobotScene rs;
  duet::sim::SceneRayCaster caster(rs.world.world(), std::nullopt);
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  // Bullet's convex cast reports hits up to a shape's margin outside it:
  // a disagreement where Bullet's point lies more than 1 mm off its box is
  // Bullet's (point_box_distance, the exact distance to the solid box).
  auto off_its_box = [](const btCollisionWorld::ClosestRayResultCallback& cb) {
    const btCollisionShape* shape = cb.m_collisionObject->getCollisionShape();
    if (shape->getShapeType() != BOX_SHAPE_PROXYTYPE) return false;
    const btVector3 h = static_cast<const btBoxShape*>(shape)->getHalfExtentsWithMargin();
    const btTransform& t = cb.m_collisionObject->getWorldTransform();
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) T(r, c) = t.getBasis()[r][c];
      T(r, 3) = t.getOrigin()[r];
    }
    const Vec3 p(cb.m_hitPointWorld.x(), cb.m_hitPointWorld.y(), cb.m_hitPointWorld.z());
    return duet::test::point_box_distance(p, T, Vec3(h.x(), h.y(), h.z())) > 1e-3;
  };
  int both = 0, agree = 0, only_ours = 0, only_bullet = 0, bullet_off = 0;
  double worst = 0.0;
  for (int i = 0; i < 20000; ++i) {
    // From points around the workspace towards random targets near the arms and the table.
    const Vec3 o(1.4 + 0.3 * u(rng), 0.8 * u(rng), 1.3 + 0.3 * u(rng));
    const Vec3 target(0.3 + 0.4 * u(rng), 0.6 * u(rng), 0.9 + 0.3 * u(rng));
    const Vec3 d = (target - o).normalized();
    const double range = 4.0;
    duet::sim::RayHit hit;
    const bool ours = caster.cast(o, d, range, hit);
    btCollisionWorld::ClosestRayResultCallback cb(bt(o), bt(o + range * d));
    rs.world.world().rayTest(bt(o), bt(o + range * d), cb);
    if (ours && cb.hasHit()) {
      ++both;
      const double r = (Vec3(cb.m_hitPointWorld.x(), cb.m_hitPointWorld.y(), cb.m_hitPointWorld.z()) - o).norm();
      if (hit.object == cb.m_collisionObject && std::abs(hit.range_m - r) < 2e-3) ++agree;
      else if (off_its_box(cb)) ++bullet_off;
      else worst = std::max(worst, std::abs(hit.range_m - r));
    } else if (ours) {
      ++only_ours;
    } else if (cb.hasHit()) {
      if (off_its_box(cb)) ++bullet_off;
      else ++only_bullet;
    }
  }
  std::printf("caster vs Bullet rayTest: %d both (%d agree within 2 mm), %d only ours, %d only Bullet, "
              "%d Bullet's hits off its box, worst other %.3g m\n",
              both, agree, only_ours, only_bullet, bullet_off, worst);
  CHECK(both > 5000);
  CHECK(agree + bullet_off >= both - 0.002 * both);
  CHECK(only_ours + only_bullet <= 0.002 * both);
}

TEST_CASE("the LiDAR and the 360° camera see both arms, timing (printed)", "[sim_sensors][timing]") {
  RobotScene rs;
  duet::sim::SimSensorsConfig config;  // the defaults: 16 × 900 at 10 Hz, 512 × 256 at 2 Hz, 160 × 120 at 15 Hz
  config.lidar->record_hits = true;  // the default mounts: a mast across the table, facing the robot
  auto sensors = duet::sim::SimSensors::create(rs.world.world(), duet::sim::SurfacePalette::for_scene(rs.scene, rs.robot),
                                               config);
  REQUIRE(sensors);
  LidarScan scan;
  sensors->lidar()->capture(sensors->caster(), 0.0, scan);
  int left = 0, right = 0, table = 0;
  for (const auto* o : scan.hit_objects) {
    const auto part = rs.robot.classify(o);
    if (part.part == duet::sim::BodyPart::arm_link || part.part == duet::sim::BodyPart::finger)
      (part.side == duet::Side::left ? left : right) += 1;
    table += o == rs.scene.body("table");
  }
  CHECK(left > 10);
  CHECK(right > 10);
  CHECK(table > 100);
  duet::sim::Panorama image;
  sensors->panorama()->capture(sensors->caster(), sensors->palette(), 0.0, image);
  int left_px = 0, right_px = 0;
  const auto& pal = sensors->palette();
  for (const Rgb8 c : image.image.pixels) {
    left_px += c == pal.colours().left_arm || c == pal.colours().left_finger;
    right_px += c == pal.colours().right_arm || c == pal.colours().right_finger;
  }
  CHECK(left_px > 100);
  CHECK(right_px > 100);
  // Mean and worst of repeated captures.
  duet::sim::StereoFrame frame;
  const auto ms = [](auto a, auto b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
  struct Cost {
    double mean = 0.0, worst = 0.0;
  };
  auto cost = [&](auto&& capture) {
    Cost c;
    const int n = 5;
    for (int i = 0; i < n; ++i) {
      const auto a = std::chrono::steady_clock::now();
      capture();
      const double t = ms(a, std::chrono::steady_clock::now());
      c.mean += t / n;
      c.worst = std::max(c.worst, t);
    }
    return c;
  };
  const Cost lidar_ms = cost([&] { sensors->lidar()->capture(sensors->caster(), 0.0, scan); });
  const Cost image_ms = cost([&] { sensors->panorama()->capture(sensors->caster(), sensors->palette(), 0.0, image); });
  const Cost stereo_ms = cost([&] { sensors->stereo()->capture(sensors->caster(), sensors->palette(), 0.0, frame); });
  std::printf("robot + cubes scene, mean (worst) of 5: LiDAR 16 x 900 %.2f (%.2f) ms = %.2f M rays/s, "
              "360 image 512 x 256 %.2f (%.2f) ms = %.2f M rays/s, stereo 160 x 120 %.2f (%.2f) ms = %.2f M rays/s\n",
              lidar_ms.mean, lidar_ms.worst, 14400.0 / lidar_ms.mean * 1e-3, image_ms.mean, image_ms.worst,
              131072.0 / image_ms.mean * 1e-3, stereo_ms.mean, stereo_ms.worst, 19200.0 / stereo_ms.mean * 1e-3);
  // A 10 s episode: 100 scans, 20 images, 150 stereo frames.
  std::printf("sensors' cost in a 10 s episode: %.2f s\n",
              (100.0 * lidar_ms.mean + 20.0 * image_ms.mean + 150.0 * stereo_ms.mean) * 1e-3);
}
