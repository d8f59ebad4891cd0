// The perception pipeline (include/duet/perception) against oracles of its
// own, written from the requirement (notes/perception_api.md) alone:
//   - the equirectangular convention in closed form (spot directions, round
//     trips, pixel centres);
//   - colouring: a camera inside a sphere painted in (longitude, latitude)
//     cells, the nearest-pixel rule on a random image and at exact spots;
//   - occlusion: densely sampled discs in front of a background, classified
//     by a closed-form ray–disc test (blocked: never painted; clear by more
//     than the z-buffer's 3 × 3 cells in angle: painted right);
//   - stereo depth to a cloud: planes in closed form;
//   - merging against p_base = R p + t;
//   - the voxel grid against a brute-force std::map;
//   - the arms at a capture time against the buffers' own typed results and
//     linear trajectories in closed form.

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <catch2/catch.hpp>

#include <duet/core/input_error.hpp>
#include <duet/perception/cloud_merge.hpp>
#include <duet/perception/cloud_sync.hpp>
#include <duet/perception/colourise.hpp>
#include <duet/perception/equirectangular.hpp>
#include <duet/perception/image.hpp>
#include <duet/perception/pinhole.hpp>
#include <duet/perception/point_cloud.hpp>
#include <duet/perception/voxel_grid.hpp>
#include <duet/time/clock.hpp>
#include <duet/time/timestamp_buffer.hpp>

#include "support/seed.hpp"

namespace Catch {
template <>
struct StringMaker<duet::perception::Rgb8> {
  static std::string convert(const duet::perception::Rgb8& c) {
    return "(" + std::to_string(int{c.r}) + ", " + std::to_string(int{c.g}) + ", " + std::to_string(int{c.b}) + ")";
  }
};
template <>
struct StringMaker<duet::perception::PointStatus> {
  static std::string convert(duet::perception::PointStatus s) { return std::string(duet::perception::to_string(s)); }
};
template <>
struct StringMaker<duet::InputErrorCode> {
  static std::string convert(duet::InputErrorCode c) { return std::string(duet::to_string(c)); }
};
template <>
struct StringMaker<duet::LookupStatus> {
  static std::string convert(duet::LookupStatus s) { return std::to_string(static_cast<int>(s)); }
};
}  // namespace Catch

namespace {

namespace dp = duet::perception;
using dp::PointCloud;
using dp::PointStatus;
using dp::Rgb8;
using duet::InputErrorCode;
constexpr double pi = std::numbers::pi;
constexpr double qnan = std::numeric_limits<double>::quiet_NaN();
constexpr double infty = std::numeric_limits<double>::infinity();

// ---------------------------------------------------------------------------
// Oracles: the equirectangular convention, written out from the requirement.

double oracle_lon(const Eigen::Vector3d& d) { return std::atan2(d.y(), d.x()); }
double oracle_lat(const Eigen::Vector3d& d) { return std::atan2(d.z(), std::hypot(d.x(), d.y())); }
double oracle_u(const Eigen::Vector3d& d, int w) { return w * (0.5 - oracle_lon(d) / (2 * pi)); }
double oracle_v(const Eigen::Vector3d& d, int h) { return h * (0.5 - oracle_lat(d) / pi); }

struct Pixel {
  int col, row;
};

Pixel oracle_pixel(const Eigen::Vector3d& d, int w, int h) {
  const int col = static_cast<int>(std::floor(oracle_u(d, w)));
  return {((col % w) + w) % w, std::clamp(static_cast<int>(std::floor(oracle_v(d, h))), 0, h - 1)};
}

/// True when d's (u, v) lies within `eps` pixels of a pixel edge, where the
/// pixel it falls in depends on rounding (float positions, another formula).
bool near_pixel_edge(const Eigen::Vector3d& d, int w, int h, double eps) {
  const double u = oracle_u(d, w), v = oracle_v(d, h);
  return std::abs(u - std::round(u)) < eps || std::abs(v - std::round(v)) < eps;
}

Eigen::Vector3d oracle_direction(double u, double v, int w, int h) {
  const double lon = 2 * pi * (0.5 - u / w), lat = pi * (0.5 - v / h);
  return {std::cos(lat) * std::cos(lon), std::cos(lat) * std::sin(lon), std::sin(lat)};
}

/// The angle between two directions (accurate at small angles, unlike acos).
double angle_between(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// ---------------------------------------------------------------------------
// Helpers.

Eigen::Vector3d random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  for (;;) {
    const Eigen::Vector3d v(n(rng), n(rng), n(rng));
    if (v.norm() > 1e-3) return v.normalized();
  }
}

Eigen::Isometry3d random_pose(std::mt19937_64& rng, double translation) {
  std::normal_distribution<double> n(0.0, 1.0);
  const Eigen::Quaterniond q = Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.toRotationMatrix();
  T.translation() = translation * Eigen::Vector3d(n(rng), n(rng), n(rng));
  return T;
}

Rgb8 random_colour(std::mt19937_64& rng) {
  std::uniform_int_distribution<int> c(0, 255);
  return {static_cast<std::uint8_t>(c(rng)), static_cast<std::uint8_t>(c(rng)), static_cast<std::uint8_t>(c(rng))};
}

dp::ImageRgb8 random_image(int w, int h, std::mt19937_64& rng) {
  dp::ImageRgb8 image;
  image.width = w;
  image.height = h;
  image.pixels.resize(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  for (auto& p : image.pixels) p = random_colour(rng);
  return image;
}

Rgb8 pixel_at(const dp::ImageRgb8& image, Pixel p) {
  return image.pixels[static_cast<std::size_t>(p.row) * static_cast<std::size_t>(image.width) +
                      static_cast<std::size_t>(p.col)];
}

/// The camera-frame direction of a base-frame point, from its float position.
Eigen::Vector3d camera_point(const Eigen::Isometry3d& base_T_camera, const Eigen::Vector3f& base_p) {
  return base_T_camera.inverse() * base_p.cast<double>();
}

/// Bitwise equality (a NaN point equals itself): "the cloud is unchanged".
bool same_cloud(const PointCloud& a, const PointCloud& b) {
  if (a.points.size() != b.points.size() || a.colours != b.colours || a.status != b.status) return false;
  return a.points.empty() ||
         std::memcmp(a.points.data(), b.points.data(), a.points.size() * sizeof(Eigen::Vector3f)) == 0;
}

/// A cloud whose colours and statuses are anything but what colouring must
/// write: every output entry must be overwritten.
void push_stale(PointCloud& cloud, const Eigen::Vector3d& p) {
  cloud.push_back(p.cast<float>(), Rgb8{1, 2, 3}, PointStatus::uncoloured);
}

struct StatusCounts {
  std::size_t painted = 0, not_in_view = 0, occluded = 0, uncoloured = 0, non_black_unpainted = 0;
};

StatusCounts count_statuses(const PointCloud& cloud) {
  StatusCounts c;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    switch (cloud.status[i]) {
      case PointStatus::painted: ++c.painted; break;
      case PointStatus::not_in_view: ++c.not_in_view; break;
      case PointStatus::occluded: ++c.occluded; break;
      case PointStatus::uncoloured: ++c.uncoloured; break;
    }
    if (cloud.status[i] != PointStatus::painted && !(cloud.colours[i] == Rgb8{})) ++c.non_black_unpainted;
  }
  return c;
}

/// The returned counts agree with the statuses; nothing is left uncoloured;
/// every point that is not painted is black.
void check_counts(const dp::ColouriseCounts& counts, const PointCloud& cloud) {
  const StatusCounts c = count_statuses(cloud);
  CHECK(counts.painted == c.painted);
  CHECK(counts.not_in_view == c.not_in_view);
  CHECK(counts.occluded == c.occluded);
  CHECK(c.uncoloured == 0);
  CHECK(c.non_black_unpainted == 0);
  CHECK(counts.painted + counts.not_in_view + counts.occluded == cloud.size());
}

/// Every painted point has the colour of the pixel its camera direction falls
/// in (points within 1e-3 px of a pixel edge skipped); returns how many were
/// checked.
std::size_t check_nearest_pixel(const PointCloud& cloud, const Eigen::Isometry3d& base_T_camera,
                                const dp::ImageRgb8& image) {
  std::size_t checked = 0, wrong = 0, first_wrong = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    if (cloud.status[i] != PointStatus::painted) continue;
    const Eigen::Vector3d d = camera_point(base_T_camera, cloud.points[i]);
    if (near_pixel_edge(d, image.width, image.height, 1e-3)) continue;
    ++checked;
    if (!(cloud.colours[i] == pixel_at(image, oracle_pixel(d, image.width, image.height)))) {
      if (wrong++ == 0) first_wrong = i;
    }
  }
  INFO("first wrong colour at point " << first_wrong);
  CHECK(wrong == 0);
  return checked;
}

}  // namespace

// ===========================================================================
// The equirectangular projection.

static_assert(noexcept(dp::equirect_project(std::declval<const Eigen::Vector3d&>(), 1, 1)));
static_assert(noexcept(dp::equirect_direction(0.0, 0.0, 1, 1)));

TEST_CASE("Equirectangular spot directions follow the convention", "[perception][equirect]") {
  const int w = 800, h = 400;
  const auto uv = [&](double x, double y, double z) { return dp::equirect_project(Eigen::Vector3d(x, y, z), w, h); };
  // Forward: the centre column, the middle row.
  CHECK(uv(1, 0, 0).u == Approx(w / 2.0).margin(1e-12));
  CHECK(uv(1, 0, 0).v == Approx(h / 2.0).margin(1e-12));
  CHECK(uv(5, 0, 0).u == Approx(w / 2.0).margin(1e-12));  // the length does not matter
  // Left (+y) is left of centre, at W/4; right at 3W/4.
  CHECK(uv(0, 1, 0).u == Approx(w / 4.0).margin(1e-9));
  CHECK(uv(0, 1, 0).v == Approx(h / 2.0).margin(1e-9));
  CHECK(uv(0, -1, 0).u == Approx(3 * w / 4.0).margin(1e-9));
  // Up is the top row, down the bottom edge.
  CHECK(uv(0, 0, 1).v == Approx(0.0).margin(1e-9));
  CHECK(uv(0.3, -0.2, 1e6).v == Approx(0.0).margin(1e-3));
  CHECK(uv(0, 0, -1).v == Approx(h).margin(1e-9));
  // 45° up: a quarter of the height.
  CHECK(uv(1, 0, 1).v == Approx(h / 4.0).margin(1e-9));
  // Back is the wrap: u = 0 (λ = π) or u = W (λ = −π, from y = −0).
  const double back = uv(-1, 0, 0).u, back_negative_zero = uv(-1, -0.0, 0).u;
  CHECK((std::abs(back) < 1e-9 || std::abs(back - w) < 1e-9));
  CHECK((std::abs(back_negative_zero) < 1e-9 || std::abs(back_negative_zero - w) < 1e-9));
  // Just right of back (y < 0) is at the right edge, just left of it at the left edge.
  CHECK(uv(-1, -1e-3, 0).u == Approx(w * (1 - 1e-3 / (2 * pi))).margin(1e-6));
  CHECK(uv(-1, 1e-3, 0).u == Approx(w * 1e-3 / (2 * pi)).margin(1e-6));
  // The inverse at the same spots.
  CHECK((dp::equirect_direction(w / 2.0, h / 2.0, w, h) - Eigen::Vector3d(1, 0, 0)).norm() < 1e-12);
  CHECK((dp::equirect_direction(w / 4.0, h / 2.0, w, h) - Eigen::Vector3d(0, 1, 0)).norm() < 1e-12);
  CHECK((dp::equirect_direction(w / 2.0, 0.0, w, h) - Eigen::Vector3d(0, 0, 1)).norm() < 1e-12);
  CHECK((dp::equirect_direction(0.0, h / 2.0, w, h) - Eigen::Vector3d(-1, 0, 0)).norm() < 1e-12);
}

TEST_CASE("Equirectangular projection matches the closed form and round-trips", "[perception][equirect]") {
  std::mt19937_64 rng(duet::test::seed());
  for (const auto& [w, h] : {std::pair{720, 360}, std::pair{1001, 333}, std::pair{8, 4}}) {
    CAPTURE(w, h);
    std::size_t bad_closed_form = 0, bad_round_trip = 0, bad_inverse = 0;
    for (int k = 0; k < 20000; ++k) {
      const double length = std::exp(std::uniform_real_distribution<double>(-3, 3)(rng));
      const Eigen::Vector3d d = random_unit(rng) * length;
      const dp::ImagePoint p = dp::equirect_project(d, w, h);
      if (std::abs(p.u - oracle_u(d, w)) > 1e-9 * w || std::abs(p.v - oracle_v(d, h)) > 1e-9 * h) ++bad_closed_form;
      if ((dp::equirect_direction(p.u, p.v, w, h) - d.normalized()).norm() > 1e-12) ++bad_round_trip;
      const double u = std::uniform_real_distribution<double>(0, w)(rng), v = std::uniform_real_distribution<double>(0, h)(rng);
      const Eigen::Vector3d e = dp::equirect_direction(u, v, w, h);
      if ((e - oracle_direction(u, v, w, h)).norm() > 1e-12 || std::abs(e.norm() - 1) > 1e-12) ++bad_inverse;
    }
    CHECK(bad_closed_form == 0);
    CHECK(bad_round_trip == 0);
    CHECK(bad_inverse == 0);
    // Every pixel centre's direction projects back to that centre (inside its pixel).
    std::size_t outside = 0;
    for (int row = 0; row < h; row += std::max(1, h / 50))
      for (int col = 0; col < w; ++col) {
        const dp::ImagePoint p = dp::equirect_project(dp::equirect_direction(col + 0.5, row + 0.5, w, h), w, h);
        if (std::abs(p.u - (col + 0.5)) > 1e-9 || std::abs(p.v - (row + 0.5)) > 1e-9) ++outside;
      }
    CHECK(outside == 0);
  }
}

// ===========================================================================
// Colouring from the 360° image.

namespace {

constexpr double checker_cell_rad = 10.0 * pi / 180.0;  // 36 × 18 cells
constexpr int checker_lon_cells = 36, checker_lat_cells = 18;

/// The colour of the (longitude, latitude) cell: distinct for every cell.
Rgb8 checker_colour(double lon, double lat) {
  int i = static_cast<int>(std::floor((lon + pi) / checker_cell_rad));
  i = ((i % checker_lon_cells) + checker_lon_cells) % checker_lon_cells;
  const int j = std::clamp(static_cast<int>(std::floor((lat + pi / 2) / checker_cell_rad)), 0, checker_lat_cells - 1);
  return {static_cast<std::uint8_t>(20 + 6 * i), static_cast<std::uint8_t>(30 + 12 * j),
          static_cast<std::uint8_t>((i + j) % 2 == 0 ? 20 : 220)};
}

/// The image of the cells, each pixel the colour of its centre's direction.
dp::ImageRgb8 checker_image(int w, int h) {
  dp::ImageRgb8 image;
  image.width = w;
  image.height = h;
  image.pixels.resize(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  for (int row = 0; row < h; ++row)
    for (int col = 0; col < w; ++col) {
      const double lon = 2 * pi * (0.5 - (col + 0.5) / w), lat = pi * (0.5 - (row + 0.5) / h);
      image.pixels[static_cast<std::size_t>(row) * static_cast<std::size_t>(w) + static_cast<std::size_t>(col)] =
          checker_colour(lon, lat);
    }
  return image;
}

/// Distance [px] from d's direction to the nearest cell edge, in u or in v.
double checker_edge_distance_px(const Eigen::Vector3d& d, int w, int h) {
  const double a = (oracle_lon(d) + pi) / checker_cell_rad, b = (oracle_lat(d) + pi / 2) / checker_cell_rad;
  const double du = std::abs(a - std::round(a)) * checker_cell_rad * w / (2 * pi);
  const double dv = std::abs(b - std::round(b)) * checker_cell_rad * h / pi;
  return std::min(du, dv);
}

}  // namespace

TEST_CASE("Colouring a sphere seen from inside matches the cells and the nearest-pixel rule", "[perception][colourise]") {
  std::mt19937_64 rng(duet::test::seed() + 1);
  const int w = 720, h = 360;
  for (int trial = 0; trial < 3; ++trial) {
    CAPTURE(trial);
    const Eigen::Isometry3d base_T_camera = random_pose(rng, 1.0);
    // In the camera frame: a sphere of 8 m, its centre 0.71 m from the camera
    // (the range changes slowly: no point hides another), scanned by a LiDAR
    // elsewhere inside it.
    const Eigen::Vector3d centre(0.4, -0.5, 0.3), lidar(-1.2, 0.8, -0.6);
    const double radius = 8.0;
    PointCloud cloud;
    const int n = 20000;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector3d dir = random_unit(rng);
      const Eigen::Vector3d lc = lidar - centre;
      const double b = dir.dot(lc), t = -b + std::sqrt(b * b - (lc.squaredNorm() - radius * radius));
      push_stale(cloud, base_T_camera * (lidar + t * dir));
    }
    // The cells: every painted point away from a cell edge has its cell's colour.
    PointCloud checked = cloud;
    const dp::ImageRgb8 cells = checker_image(w, h);
    const auto counts = dp::colourise_equirect(checked, base_T_camera, cells, dp::ColouriseConfig{});
    REQUIRE(counts);
    check_counts(*counts, checked);
    CHECK(counts->painted == static_cast<std::size_t>(n));  // everything is in plain view
    std::size_t compared = 0, wrong = 0;
    for (std::size_t i = 0; i < checked.size(); ++i) {
      if (checked.status[i] != PointStatus::painted) continue;
      const Eigen::Vector3d d = camera_point(base_T_camera, checked.points[i]);
      if (checker_edge_distance_px(d, w, h) < 1.0) continue;
      ++compared;
      if (!(checked.colours[i] == checker_colour(oracle_lon(d), oracle_lat(d)))) ++wrong;
    }
    CHECK(wrong == 0);
    CHECK(compared > static_cast<std::size_t>(n) * 3 / 4);
    // A random image: every painted point has its own pixel's colour.
    PointCloud random_painted = cloud;
    const dp::ImageRgb8 image = random_image(w, h, rng);
    const auto counts2 = dp::colourise_equirect(random_painted, base_T_camera, image, dp::ColouriseConfig{});
    REQUIRE(counts2);
    check_counts(*counts2, random_painted);
    CHECK(counts2->painted == static_cast<std::size_t>(n));
    CHECK(check_nearest_pixel(random_painted, base_T_camera, image) > static_cast<std::size_t>(n) * 9 / 10);
    // Positions are not touched.
    CHECK(random_painted.points == cloud.points);
  }
}

TEST_CASE("Colouring takes the nearest pixel at exact spots, the wrap and the poles", "[perception][colourise]") {
  const int w = 8, h = 4;
  dp::ImageRgb8 image;
  image.width = w;
  image.height = h;
  for (int row = 0; row < h; ++row)
    for (int col = 0; col < w; ++col)
      image.pixels.push_back({static_cast<std::uint8_t>(10 + 30 * col), static_cast<std::uint8_t>(10 + 60 * row), 7});
  const auto colour = [&](int col, int row) { return pixel_at(image, {col, row}); };
  // Every point 2 m from the camera (no point is nearer than another: no occlusion).
  struct Spot {
    Eigen::Vector3d camera_d;
    int col, row;  // -1: any column (the poles)
  };
  const std::vector<Spot> spots = {
      {{1, 0, 0}, 4, 2},            // forward: u = 4, v = 2 exactly, floor → (4, 2)
      {{1e-3, 1, 0}, 2, 2},         // left, just inside column 2
      {{1e-3, -1, 0}, 5, 2},        // right, just before u = 6
      {{-1, 0, 0}, 0, 2},           // back: u = 0 or W, column 0
      {{-1, -0.0, 0}, 0, 2},        // back from −0: u = W wraps to column 0
      {{-1, -1e-3, 0}, 7, 2},       // just right of back: the last column
      {{-1, 1e-3, 0}, 0, 2},        // just left of back: the first column
      {{1e-3, 0, 1}, 4, 0},         // just forward of up: the top row
      {{0, 0, 1}, -1, 0},           // up: the top row
      {{0, 0, -1}, -1, h - 1},      // down: v = H is clamped to the bottom row
      {{1e-3, 0, -1}, 4, h - 1},    // just forward of down
      {{1, 0, -1e-3}, 4, 2},        // just below the horizon: row 2
      {{1, 0, 1e-3}, 4, 1},         // just above it: row 1
      {{1, 1e-3, 0}, 3, 2},         // just left of forward: column 3
  };
  for (const Eigen::Isometry3d& base_T_camera :
       {Eigen::Isometry3d(Eigen::Isometry3d::Identity()),
        Eigen::Isometry3d(Eigen::Translation3d(0.25, -0.5, 1.0) *
                          Eigen::AngleAxisd(pi / 2, Eigen::Vector3d::UnitZ()))}) {
    PointCloud cloud;
    for (const Spot& s : spots) push_stale(cloud, base_T_camera * (2.0 * s.camera_d.normalized()));
    // And every pixel centre.
    for (int row = 0; row < h; ++row)
      for (int col = 0; col < w; ++col)
        push_stale(cloud, base_T_camera * (2.0 * oracle_direction(col + 0.5, row + 0.5, w, h)));
    // Identity: the points are exact ((2, 0, 0), (−2, −0, 0), ...); the other
    // pose moves them by rounding only, so the exact spots are checked on the
    // identity and the pixel centres on both.
    const bool exact = base_T_camera.isApprox(Eigen::Isometry3d::Identity());
    const auto counts = dp::colourise_equirect(cloud, base_T_camera, image, dp::ColouriseConfig{});
    REQUIRE(counts);
    check_counts(*counts, cloud);
    REQUIRE(counts->painted == cloud.size());
    for (std::size_t i = 0; exact && i < spots.size(); ++i) {
      CAPTURE(i, spots[i].camera_d.transpose());
      if (spots[i].col >= 0) {
        CHECK(cloud.colours[i] == colour(spots[i].col, spots[i].row));
      } else {
        CHECK(cloud.colours[i].g == colour(0, spots[i].row).g);  // the row's channel
      }
    }
    for (int row = 0; row < h; ++row)
      for (int col = 0; col < w; ++col) {
        CAPTURE(col, row);
        CHECK(cloud.colours[spots.size() + static_cast<std::size_t>(row * w + col)] == colour(col, row));
      }
  }
}

namespace {

/// A disc facing the camera (its normal along `centre`), [m] in the camera frame.
struct Disc {
  Eigen::Vector3d centre;
  double radius;
  /// Half the angle of the cone from the camera that the disc fills exactly.
  [[nodiscard]] double angular_radius() const { return std::atan(radius / centre.norm()); }
};

Eigen::Vector3d lat_lon(double lat, double lon, double range) {
  return range * Eigen::Vector3d(std::cos(lat) * std::cos(lon), std::cos(lat) * std::sin(lon), std::sin(lat));
}

/// A square grid of `spacing` inside the disc, and its rim at spacing / 2.
std::vector<Eigen::Vector3d> sample_disc(const Disc& disc, double spacing) {
  std::vector<Eigen::Vector3d> out;
  const Eigen::Vector3d n = disc.centre.normalized(), e1 = n.unitOrthogonal(), e2 = n.cross(e1);
  const int m = static_cast<int>(std::ceil(disc.radius / spacing));
  for (int a = -m; a <= m; ++a)
    for (int b = -m; b <= m; ++b) {
      const double x = a * spacing, y = b * spacing;
      if (x * x + y * y <= disc.radius * disc.radius) out.push_back(disc.centre + x * e1 + y * e2);
    }
  const int rim = static_cast<int>(std::ceil(2 * pi * disc.radius / (spacing / 2)));
  for (int k = 0; k < rim; ++k) {
    const double t = 2 * pi * k / rim;
    out.push_back(disc.centre + disc.radius * (std::cos(t) * e1 + std::sin(t) * e2));
  }
  return out;
}

}  // namespace

TEST_CASE("A point behind a sampled disc is never painted, one clear of it is painted right", "[perception][colourise]") {
  std::mt19937_64 rng(duet::test::seed() + 2);
  struct Setup {
    int w, h, cell_px;
    double cell_fraction;  ///< the discs' sampling in cells (in angle, at their poleward rim); 0: 8 mm
  };
  for (const Setup& setup : {Setup{720, 360, 4, 0.0}, Setup{998, 499, 3, 0.0}, Setup{720, 360, 4, 0.5},
                             Setup{998, 499, 3, 0.5}}) {
    CAPTURE(setup.w, setup.h, setup.cell_px, setup.cell_fraction);
    const Eigen::Isometry3d base_T_camera = random_pose(rng, 2.0);
    // Three discs 2 m away: near the horizon, across the back seam (λ = ±π),
    // and at 55° of latitude (where a cell is narrower in angle).
    const std::vector<Disc> discs = {{lat_lon(0.1, 0.4, 2.0), 0.3},
                                     {lat_lon(0.2, pi, 2.0), 0.3},
                                     {lat_lon(55 * pi / 180, -1.2, 2.0), 0.3}};
    std::vector<Eigen::Vector3d> camera_points;
    const double cell_rad = setup.cell_px * 2 * pi / setup.w;
    double widest_spacing = 0.0;
    for (const Disc& disc : discs) {
      // Fixed: 8 mm, well below a cell (≥ 2.2 cm there). Else a fraction of a
      // cell's narrowest side: the longitude side at the disc's poleward rim,
      // at the disc's nearest distance (the requirement: "sampled more densely
      // than the grid's cells" and than the occluder radius, set below).
      const double poleward = std::abs(oracle_lat(disc.centre)) + disc.angular_radius();
      const double spacing = setup.cell_fraction == 0.0
                                 ? 0.008
                                 : setup.cell_fraction * cell_rad * std::cos(poleward) * disc.centre.norm();
      widest_spacing = std::max(widest_spacing, spacing);
      const auto samples = sample_disc(disc, spacing);
      camera_points.insert(camera_points.end(), samples.begin(), samples.end());
    }
    const std::size_t n_occluder = camera_points.size();
    // The background: a sphere of 6 m, its centre 0.37 m from the camera.
    const Eigen::Vector3d centre(0.3, -0.2, 0.1);
    const double radius = 6.0;
    for (int k = 0; k < 40000; ++k) {
      const Eigen::Vector3d dir = random_unit(rng);
      const double b = dir.dot(-centre), t = -b + std::sqrt(b * b - (centre.squaredNorm() - radius * radius));
      camera_points.push_back(t * dir);
    }
    PointCloud cloud;
    for (const auto& p : camera_points) push_stale(cloud, base_T_camera * p);
    dp::ColouriseConfig config;
    config.occlusion_cell_px = setup.cell_px;
    // The discs' samples are no further apart than a footprint's radius: the
    // footprints cover each disc (the requirement's "sampled more densely
    // than occluder_radius_m").
    config.occluder_radius_m = std::max(config.occluder_radius_m, widest_spacing);
    REQUIRE(dp::ColouriseConfig::create(config));
    const dp::ImageRgb8 image = random_image(setup.w, setup.h, rng);
    const auto counts = dp::colourise_equirect(cloud, base_T_camera, image, config);
    REQUIRE(counts);
    check_counts(*counts, cloud);
    CHECK(counts->not_in_view == 0);
    // Clear: further from every disc's cone than the 3 × 3 cells around a point
    // reach in angle (their diagonal, 2√2 cells, < 3 cells), plus a quarter cell.
    const double clear_margin = 3.25 * cell_rad;
    std::size_t blocked = 0, blocked_painted = 0, blocked_not_occluded = 0, clear = 0, clear_not_painted = 0;
    std::size_t occluder_not_painted = 0;
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const Eigen::Vector3d d = camera_point(base_T_camera, cloud.points[i]);
      if (i < n_occluder) {
        if (cloud.status[i] != PointStatus::painted) ++occluder_not_painted;
        continue;
      }
      bool is_blocked = false, is_clear = true;
      for (const Disc& disc : discs) {
        const double angle = angle_between(d, disc.centre);
        if (angle < disc.angular_radius() - 1e-6 && d.norm() > disc.centre.norm() + disc.radius) is_blocked = true;
        if (angle < disc.angular_radius() + clear_margin) is_clear = false;
      }
      if (is_blocked) {
        ++blocked;
        if (cloud.status[i] == PointStatus::painted) ++blocked_painted;
        if (cloud.status[i] != PointStatus::occluded) ++blocked_not_occluded;
      }
      if (is_clear) {
        ++clear;
        if (cloud.status[i] != PointStatus::painted) ++clear_not_painted;
      }
    }
    CHECK(blocked > 500);  // the test has teeth
    CHECK(blocked_painted == 0);
    CHECK(blocked_not_occluded == 0);
    CHECK(clear > 30000);
    CHECK(clear_not_painted == 0);
    CHECK(occluder_not_painted == 0);
    CHECK(check_nearest_pixel(cloud, base_T_camera, image) > 30000);
  }
}

TEST_CASE("Occlusion agrees with a brute-force line-of-sight search on random clutter", "[perception][colourise]") {
  // The requirement's line of sight, searched over every pair: P is occluded
  // when some point Q of the cloud (not within the radius of the camera's
  // centre: inside the camera) lies within occluder_radius_m of the ray from
  // the camera to P and is nearer along it by more than margin + relative ·
  // |P|; painted otherwise. Clutter from 30 cm of the lens (footprints wider
  // than a cell) and at every latitude (the poles, where a cell is narrow). Ranges within
  // 1e-4 m of the threshold and perpendicular distances within 1e-5 m of the
  // radius are not compared (float positions).
  std::mt19937_64 rng(duet::test::seed() + 8);
  struct Setup {
    int w, h, cell_px;
    double radius, margin, relative;
    int clutter;
  };
  for (const Setup& setup : {Setup{720, 360, 4, 0.02, 0.05, 0.02, 2000}, Setup{360, 180, 3, 0.05, 0.2, 0.05, 2000},
                             Setup{480, 240, 2, 0.01, 0.05, 0.02, 3000}}) {
    CAPTURE(setup.w, setup.h, setup.cell_px, setup.radius, setup.margin, setup.relative);
    const Eigen::Isometry3d base_T_camera = random_pose(rng, 1.5);
    dp::ColouriseConfig config;
    config.occlusion_cell_px = setup.cell_px;
    config.occluder_radius_m = setup.radius;
    config.occlusion_margin_m = setup.margin;
    config.occlusion_relative = setup.relative;
    REQUIRE(dp::ColouriseConfig::create(config));
    const double nearest_clutter = 0.3;
    PointCloud cloud;
    std::vector<Eigen::Vector3d> camera_d;  // from the float positions
    const int n = 4000 + setup.clutter;
    while (static_cast<int>(cloud.size()) < n) {
      // A background shell 5–5.1 m (no point of it hides another) and clutter nearer.
      const bool clutter = static_cast<int>(cloud.size()) >= 4000;
      const double range = clutter ? std::uniform_real_distribution<double>(nearest_clutter, 4.5)(rng)
                                   : std::uniform_real_distribution<double>(5.0, 5.1)(rng);
      const Eigen::Vector3d dir = random_unit(rng);
      const Eigen::Vector3f base_p = (base_T_camera * (range * dir)).cast<float>();
      cloud.push_back(base_p, Rgb8{1, 2, 3}, PointStatus::uncoloured);
      camera_d.push_back(camera_point(base_T_camera, base_p));
    }
    const dp::ImageRgb8 image = random_image(setup.w, setup.h, rng);
    const auto counts = dp::colourise_equirect(cloud, base_T_camera, image, config);
    REQUIRE(counts);
    check_counts(*counts, cloud);
    std::size_t borderline = 0, compared = 0, expected_occluded = 0, missed = 0, false_occlusion = 0;
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const Eigen::Vector3d& p = camera_d[i];
      const double range = p.norm(), limit = range - (setup.margin + setup.relative * range);
      const Eigen::Vector3d u = p / range;
      // Definitely occluded, or perhaps (within the float slack of a bound).
      bool occluded = false, unsure = false;
      for (std::size_t k = 0; k < cloud.size() && !occluded; ++k) {
        const double along = camera_d[k].dot(u);
        const double perp = (camera_d[k] - along * u).norm();
        if (!(along > 0.0) || camera_d[k].norm() <= setup.radius) continue;
        occluded = along < limit - 1e-4 && perp < setup.radius - 1e-5;
        unsure = unsure || (along < limit + 1e-4 && perp < setup.radius + 1e-5);
      }
      if (!occluded && unsure) {
        ++borderline;
        continue;
      }
      if (range < config.min_range_m) continue;  // not in view: checked elsewhere
      ++compared;
      expected_occluded += occluded ? 1 : 0;
      const PointStatus got = cloud.status[i];
      if (occluded && got != PointStatus::occluded) ++missed;
      if (!occluded && got != PointStatus::painted) ++false_occlusion;
    }
    INFO("compared " << compared << " (" << borderline << " borderline skipped), " << expected_occluded
                     << " occluded by the search; missed " << missed << ", false occlusions " << false_occlusion);
    CHECK(missed == 0);
    CHECK(false_occlusion == 0);
    CHECK(expected_occluded >= 100);  // the test has teeth
    CHECK(compared - expected_occluded >= 1000);
    check_nearest_pixel(cloud, base_T_camera, image);
  }
}

TEST_CASE("A hand before the lens and a ceiling over the pole hide what is behind them", "[perception][colourise]") {
  // Found by a hostile review: a plate 8 cm from the lens (nearer than the
  // camera can see) and a ceiling patch right above it (where the image's
  // cells are narrowest) must hide the points behind them.
  struct Case {
    const char* what;
    Eigen::Vector3d plate_centre, normal, behind;
    int w, h;
  };
  for (const Case& c : {Case{"hand before the lens", {0.08, 0, 0}, {1, 0, 0}, {1, 0, 0}, 512, 256},
                        Case{"ceiling over the pole", {0, 0, 0.5}, {0, 0, 1}, {-0.0593, -0.0027, 2}, 2048, 1024}}) {
    CAPTURE(c.what);
    PointCloud cloud;
    const Eigen::Vector3d e1 = c.normal.unitOrthogonal(), e2 = c.normal.cross(e1);
    for (int a = -15; a <= 15; ++a)
      for (int b = -15; b <= 15; ++b) push_stale(cloud, c.plate_centre + 0.002 * (a * e1 + b * e2));
    const std::size_t behind = cloud.size();
    push_stale(cloud, c.behind);
    std::mt19937_64 rng(duet::test::seed() + 11);
    const dp::ImageRgb8 image = random_image(c.w, c.h, rng);
    const auto counts = dp::colourise_equirect(cloud, Eigen::Isometry3d::Identity(), image, dp::ColouriseConfig{});
    REQUIRE(counts);
    CHECK(cloud.status[behind] == PointStatus::occluded);
  }
}

TEST_CASE("Points nearer than min_range or below min_latitude are not in view", "[perception][colourise]") {
  std::mt19937_64 rng(duet::test::seed() + 3);
  const int w = 720, h = 360;
  const Eigen::Isometry3d base_T_camera = random_pose(rng, 1.0);
  dp::ColouriseConfig config;
  config.min_range_m = 0.5;
  config.min_latitude_rad = -0.6;
  REQUIRE(dp::ColouriseConfig::create(config));
  // The background: 6 m around the camera.
  std::vector<Eigen::Vector3d> camera_points;
  for (int k = 0; k < 20000; ++k) camera_points.push_back(6.0 * random_unit(rng));
  // Inside min_range (in two directions, above the latitude limit) and just outside it.
  const Eigen::Vector3d near_dir = lat_lon(0.3, 0.5, 1.0), outside_dir = lat_lon(0.2, -2.0, 1.0);
  const std::size_t first_near = camera_points.size();
  for (const double r : {0.05, 0.2, 0.45, 0.49}) camera_points.push_back(r * near_dir);
  for (const double r : {0.01, 0.3}) camera_points.push_back(r * lat_lon(-0.1, 2.5, 1.0));
  camera_points.push_back(Eigen::Vector3d::Zero());  // the camera's centre itself (no direction)
  const std::size_t first_outside = camera_points.size();
  for (const double r : {0.51, 0.7}) camera_points.push_back(r * outside_dir);
  PointCloud cloud;
  for (const auto& p : camera_points) push_stale(cloud, base_T_camera * p);
  const dp::ImageRgb8 image = random_image(w, h, rng);
  const auto counts = dp::colourise_equirect(cloud, base_T_camera, image, config);
  REQUIRE(counts);
  check_counts(*counts, cloud);
  for (std::size_t i = first_near; i < first_outside; ++i) {
    CAPTURE(i);
    CHECK(cloud.status[i] == PointStatus::not_in_view);
  }
  CHECK(cloud.status[first_outside] == PointStatus::painted);       // 0.51 m: just outside min_range
  CHECK(cloud.status[first_outside + 1] == PointStatus::occluded);  // 0.7 m, right behind it
  const double margin = 3.25 * config.occlusion_cell_px * 2 * pi / w;
  std::size_t below = 0, below_wrong = 0, above = 0, above_wrong = 0;
  for (std::size_t i = 0; i < first_near; ++i) {
    const Eigen::Vector3d d = camera_point(base_T_camera, cloud.points[i]);
    const double lat = oracle_lat(d);
    if (lat < config.min_latitude_rad - 1e-6) {
      ++below;
      if (cloud.status[i] != PointStatus::not_in_view) ++below_wrong;
    } else if (lat > config.min_latitude_rad + 1e-6 && angle_between(d, outside_dir) > margin &&
               // Points the camera cannot see still block: the cone of rays their footprint covers.
               angle_between(d, near_dir) > std::asin(config.occluder_radius_m / 0.05) + margin &&
               angle_between(d, lat_lon(-0.1, 2.5, 1.0)) > std::asin(config.occluder_radius_m / 0.3) + margin) {
      ++above;
      if (cloud.status[i] != PointStatus::painted) ++above_wrong;
    }
  }
  CHECK(below > 2000);
  CHECK(below_wrong == 0);
  CHECK(above > 10000);
  CHECK(above_wrong == 0);
  check_nearest_pixel(cloud, base_T_camera, image);
}

TEST_CASE("Colouring refuses bad inputs and leaves the cloud unchanged", "[perception][colourise]") {
  std::mt19937_64 rng(duet::test::seed() + 4);
  const dp::ImageRgb8 image = random_image(64, 32, rng);
  PointCloud cloud;
  for (int k = 0; k < 20; ++k) push_stale(cloud, 3.0 * random_unit(rng));
  const Eigen::Isometry3d pose = random_pose(rng, 1.0);
  const dp::ColouriseConfig config{};
  const auto refused = [&](PointCloud c, const Eigen::Isometry3d& T, const dp::ImageRgb8& im) {
    const PointCloud before = c;
    const auto r = dp::colourise_equirect(c, T, im, config);
    CHECK(same_cloud(c, before));
    return r;
  };
  {
    PointCloud bad = cloud;
    bad.colours.pop_back();
    CHECK_FALSE(refused(bad, pose, image));
    bad = cloud;
    bad.status.push_back(PointStatus::painted);
    CHECK_FALSE(refused(bad, pose, image));
  }
  for (const float v : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    PointCloud bad = cloud;
    bad.points[13].y() = v;
    const auto r = refused(bad, pose, image);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_finite);
    CHECK(r.error().index == 13);
  }
  {
    dp::ImageRgb8 empty;
    CHECK_FALSE(refused(cloud, pose, empty));
    dp::ImageRgb8 short_image = image;
    short_image.pixels.pop_back();
    CHECK_FALSE(refused(cloud, pose, short_image));
    dp::ImageRgb8 negative = image;
    negative.width = -64;
    negative.height = -32;
    CHECK_FALSE(refused(cloud, pose, negative));
  }
  {
    Eigen::Isometry3d T = pose;
    T.translation().x() = qnan;
    auto r = refused(cloud, T, image);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_finite);
    T = pose;
    T.linear()(1, 2) = infty;
    r = refused(cloud, T, image);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_finite);
    T = pose;
    T.linear() *= 1.01;  // scaled
    r = refused(cloud, T, image);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_a_rotation);
    T = pose;
    T.linear().col(2) *= -1.0;  // a reflection
    r = refused(cloud, T, image);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_a_rotation);
  }
  // An empty cloud is fine: nothing to colour.
  PointCloud none;
  const auto counts = dp::colourise_equirect(none, pose, image, config);
  REQUIRE(counts);
  CHECK(counts->painted + counts->not_in_view + counts->occluded == 0);
}

TEST_CASE("ColouriseConfig::create validates every field", "[perception][colourise]") {
  CHECK(dp::ColouriseConfig::create(dp::ColouriseConfig{}));
  const dp::ColouriseConfig defaults{};
  CHECK(defaults.min_range_m == 0.1);
  CHECK(defaults.min_latitude_rad == -pi / 2);
  CHECK(defaults.occlusion_cell_px == 4);
  CHECK(defaults.occlusion_margin_m == 0.05);
  CHECK(defaults.occlusion_relative == 0.02);
  const auto with = [](auto edit) {
    dp::ColouriseConfig c;
    edit(c);
    return dp::ColouriseConfig::create(c).has_value();
  };
  CHECK(with([](auto& c) { c.occlusion_cell_px = 1; }));
  CHECK_FALSE(with([](auto& c) { c.occlusion_cell_px = 0; }));
  CHECK_FALSE(with([](auto& c) { c.occlusion_cell_px = -4; }));
  CHECK_FALSE(with([](auto& c) { c.min_range_m = qnan; }));
  CHECK_FALSE(with([](auto& c) { c.min_range_m = -0.1; }));
  CHECK_FALSE(with([](auto& c) { c.min_latitude_rad = qnan; }));
  CHECK_FALSE(with([](auto& c) { c.occlusion_margin_m = qnan; }));
  CHECK_FALSE(with([](auto& c) { c.occlusion_margin_m = -0.01; }));
  CHECK_FALSE(with([](auto& c) { c.occlusion_relative = qnan; }));
  CHECK_FALSE(with([](auto& c) { c.occlusion_relative = -0.01; }));
  CHECK_FALSE(with([](auto& c) { c.occlusion_margin_m = infty; }));
}

// ===========================================================================
// Stereo depth to a cloud.

TEST_CASE("Depth images of planes give points on the planes, in row-major order", "[perception][pinhole]") {
  const auto K = dp::PinholeIntrinsics::create(60.0, 62.0, 31.7, 24.1, 64, 48);
  REQUIRE(K);
  const int w = 64, h = 48;
  dp::ImageRgb8 colour;
  colour.width = w;
  colour.height = h;
  for (int row = 0; row < h; ++row)
    for (int col = 0; col < w; ++col)
      colour.pixels.push_back({static_cast<std::uint8_t>(3 * col), static_cast<std::uint8_t>(5 * row),
                               static_cast<std::uint8_t>((col + 7 * row) % 256)});
  const auto ray = [&](int col, int row) {
    return Eigen::Vector3d((col + 0.5 - 31.7) / 60.0, (row + 0.5 - 24.1) / 62.0, 1.0);
  };
  // Limits a float depth compares to exactly.
  const double min_depth = 1.875, max_depth = 2.125;
  // The planes n · p = offset: fronto-parallel (z = 2) and tilted.
  struct Plane {
    Eigen::Vector3d n;
    double offset;
  };
  for (const Plane& plane : {Plane{{0, 0, 1}, 2.0}, Plane{Eigen::Vector3d(0.2, -0.3, 1).normalized(), 2.0}}) {
    CAPTURE(plane.n.transpose());
    dp::DepthImage depth;
    depth.width = w;
    depth.height = h;
    for (int row = 0; row < h; ++row)
      for (int col = 0; col < w; ++col) depth.depth_m.push_back(static_cast<float>(plane.offset / plane.n.dot(ray(col, row))));
    // Holes and out-of-limit pixels; the limits themselves are in.
    const auto at = [&](int col, int row) -> float& { return depth.depth_m[static_cast<std::size_t>(row * w + col)]; };
    at(0, 0) = std::numeric_limits<float>::quiet_NaN();
    at(5, 3) = std::numeric_limits<float>::infinity();
    at(6, 3) = -std::numeric_limits<float>::infinity();
    at(10, 10) = 0.0f;
    at(11, 10) = -2.0f;
    at(12, 10) = 1.8f;
    at(13, 10) = 2.2f;
    at(20, 20) = 1.875f;
    at(21, 20) = 2.125f;
    for (int col = 0; col < w; ++col) at(col, 30) = std::numeric_limits<float>::quiet_NaN();  // a whole row
    // The expected cloud, in row-major order.
    PointCloud expected;
    std::vector<bool> on_plane;  // false: a pixel set by hand
    for (int row = 0; row < h; ++row)
      for (int col = 0; col < w; ++col) {
        const float z = at(col, row);
        if (!std::isfinite(z) || !(z >= min_depth && z <= max_depth)) continue;
        on_plane.push_back(row != 20 || (col != 20 && col != 21));
        expected.push_back((static_cast<double>(z) * ray(col, row)).cast<float>(), pixel_at(colour, {col, row}), PointStatus::painted);
      }
    REQUIRE(expected.size() > 1000);
    PointCloud cloud;
    push_stale(cloud, {9, 9, 9});  // replaced, not appended to
    const auto r = dp::depth_to_cloud(depth, colour, *K, min_depth, max_depth, cloud);
    REQUIRE(r);
    REQUIRE(cloud.consistent());
    REQUIRE(cloud.size() == expected.size());
    std::size_t off_plane = 0, off_point = 0, wrong_colour = 0, wrong_status = 0;
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const Eigen::Vector3d p = cloud.points[i].cast<double>();
      if (on_plane[i] && std::abs(plane.n.dot(p) - plane.offset) > 1e-5) ++off_plane;
      if ((p - expected.points[i].cast<double>()).norm() > 1e-5) ++off_point;
      if (!(cloud.colours[i] == expected.colours[i])) ++wrong_colour;
      if (cloud.status[i] != PointStatus::painted) ++wrong_status;
    }
    CHECK(off_plane == 0);
    CHECK(off_point == 0);
    CHECK(wrong_colour == 0);
    CHECK(wrong_status == 0);
    // The exact-limit pixels are in, at depth = z (not range).
    const auto has = [&](float z, const Eigen::Vector3d& r_) {
      const Eigen::Vector3f p = (static_cast<double>(z) * r_).cast<float>();
      return std::any_of(cloud.points.begin(), cloud.points.end(), [&](const Eigen::Vector3f& q) { return (q - p).norm() < 1e-5f; });
    };
    CHECK(has(1.875f, ray(20, 20)));
    CHECK(has(2.125f, ray(21, 20)));
  }
}

TEST_CASE("depth_to_cloud refuses wrong sizes and bad limits, leaving the cloud unchanged", "[perception][pinhole]") {
  const int w = 16, h = 12;
  const auto K = dp::PinholeIntrinsics::create(20.0, 20.0, 8.0, 6.0, w, h);
  REQUIRE(K);
  dp::DepthImage depth;
  depth.width = w;
  depth.height = h;
  depth.depth_m.assign(static_cast<std::size_t>(w * h), 1.0f);
  dp::ImageRgb8 colour;
  colour.width = w;
  colour.height = h;
  colour.pixels.assign(static_cast<std::size_t>(w * h), Rgb8{4, 5, 6});
  PointCloud original;
  push_stale(original, {1, 2, 3});
  push_stale(original, {4, 5, 6});
  const auto call = [&](const dp::DepthImage& d, const dp::ImageRgb8& c, double lo, double hi) {
    PointCloud cloud = original;
    const auto r = dp::depth_to_cloud(d, c, *K, lo, hi, cloud);
    if (!r) CHECK(same_cloud(cloud, original));
    return r;
  };
  REQUIRE(call(depth, colour, 0.1, 10.0));
  const auto expect_code = [](const std::expected<void, duet::InputError>& r, InputErrorCode code) {
    REQUIRE_FALSE(r);
    CHECK(r.error().code == code);
  };
  {
    dp::DepthImage d = depth;
    d.width = w + 1;
    expect_code(call(d, colour, 0.1, 10.0), InputErrorCode::wrong_size);
    d = depth;
    d.height = h - 1;
    expect_code(call(d, colour, 0.1, 10.0), InputErrorCode::wrong_size);
    d = depth;
    d.depth_m.pop_back();  // the layout does not match its own size
    expect_code(call(d, colour, 0.1, 10.0), InputErrorCode::wrong_size);
    dp::ImageRgb8 c = colour;
    c.width = w - 1;
    expect_code(call(depth, c, 0.1, 10.0), InputErrorCode::wrong_size);
    c = colour;
    c.pixels.push_back({});
    expect_code(call(depth, c, 0.1, 10.0), InputErrorCode::wrong_size);
  }
  expect_code(call(depth, colour, 2.0, 1.0), InputErrorCode::out_of_range);
  expect_code(call(depth, colour, -1.0, 1.0), InputErrorCode::out_of_range);
  expect_code(call(depth, colour, qnan, 1.0), InputErrorCode::not_finite);
  expect_code(call(depth, colour, 0.1, qnan), InputErrorCode::not_finite);
  expect_code(call(depth, colour, 0.1, infty), InputErrorCode::not_finite);
  // The intrinsics' own validation.
  CHECK_FALSE(dp::PinholeIntrinsics::create(0.0, 20.0, 8.0, 6.0, w, h));
  CHECK_FALSE(dp::PinholeIntrinsics::create(20.0, -20.0, 8.0, 6.0, w, h));
  CHECK_FALSE(dp::PinholeIntrinsics::create(qnan, 20.0, 8.0, 6.0, w, h));
  CHECK_FALSE(dp::PinholeIntrinsics::create(20.0, 20.0, infty, 6.0, w, h));
  CHECK_FALSE(dp::PinholeIntrinsics::create(20.0, 20.0, 8.0, qnan, w, h));
  CHECK_FALSE(dp::PinholeIntrinsics::create(20.0, 20.0, 8.0, 6.0, 0, h));
  CHECK_FALSE(dp::PinholeIntrinsics::create(20.0, 20.0, 8.0, 6.0, w, -1));
}

// ===========================================================================
// Merging.

TEST_CASE("append_transformed appends R p + t with colours and status", "[perception][merge]") {
  std::mt19937_64 rng(duet::test::seed() + 5);
  const PointStatus statuses[] = {PointStatus::painted, PointStatus::not_in_view, PointStatus::occluded,
                                  PointStatus::uncoloured};
  for (int trial = 0; trial < 20; ++trial) {
    CAPTURE(trial);
    const Eigen::Isometry3d base_T_sensor = random_pose(rng, 2.0);
    PointCloud sensor, base;
    std::uniform_real_distribution<double> coord(-5, 5);
    std::uniform_int_distribution<int> pick(0, 3);
    for (int k = 0; k < 300; ++k)
      sensor.push_back(Eigen::Vector3d(coord(rng), coord(rng), coord(rng)).cast<float>(), random_colour(rng),
                       statuses[pick(rng)]);
    for (int k = 0; k < trial * 7; ++k)
      base.push_back(Eigen::Vector3d(coord(rng), coord(rng), coord(rng)).cast<float>(), random_colour(rng),
                     statuses[pick(rng)]);
    const PointCloud before = base;
    REQUIRE(dp::append_transformed(sensor, base_T_sensor, base));
    REQUIRE(base.consistent());
    REQUIRE(base.size() == before.size() + sensor.size());
    std::size_t moved = 0, off = 0, wrong = 0;
    for (std::size_t i = 0; i < before.size(); ++i)
      if (!(base.points[i] == before.points[i]) || !(base.colours[i] == before.colours[i]) ||
          base.status[i] != before.status[i])
        ++moved;
    for (std::size_t i = 0; i < sensor.size(); ++i) {
      const std::size_t j = before.size() + i;
      const Eigen::Vector3d expected =
          base_T_sensor.linear() * sensor.points[i].cast<double>() + base_T_sensor.translation();
      if ((base.points[j].cast<double>() - expected).norm() > 1e-5 * (1 + expected.norm())) ++off;
      if (!(base.colours[j] == sensor.colours[i]) || base.status[j] != sensor.status[i]) ++wrong;
    }
    CHECK(moved == 0);
    CHECK(off == 0);
    CHECK(wrong == 0);
  }
  // An empty sensor cloud appends nothing.
  PointCloud base, empty;
  push_stale(base, {1, 1, 1});
  REQUIRE(dp::append_transformed(empty, Eigen::Isometry3d::Identity(), base));
  CHECK(base.size() == 1);
}

TEST_CASE("append_transformed refuses bad inputs and leaves the destination unchanged", "[perception][merge]") {
  std::mt19937_64 rng(duet::test::seed() + 6);
  PointCloud sensor, base;
  for (int k = 0; k < 12; ++k) sensor.push_back((2.0 * random_unit(rng)).cast<float>(), random_colour(rng), PointStatus::painted);
  for (int k = 0; k < 5; ++k) base.push_back((2.0 * random_unit(rng)).cast<float>(), random_colour(rng), PointStatus::occluded);
  const Eigen::Isometry3d pose = random_pose(rng, 1.0);
  const auto refused = [&](const PointCloud& s, const Eigen::Isometry3d& T, const PointCloud& b) {
    PointCloud dest = b;
    const auto r = dp::append_transformed(s, T, dest);
    CHECK(same_cloud(dest, b));
    return r;
  };
  {
    PointCloud bad = sensor;
    bad.status.pop_back();
    CHECK_FALSE(refused(bad, pose, base));
    PointCloud bad_base = base;
    bad_base.colours.push_back({});
    CHECK_FALSE(refused(sensor, pose, bad_base));
  }
  for (const float v : {std::numeric_limits<float>::quiet_NaN(), -std::numeric_limits<float>::infinity()}) {
    PointCloud bad = sensor;
    bad.points[7].z() = v;
    const auto r = refused(bad, pose, base);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_finite);
    CHECK(r.error().index == 7);
  }
  {
    Eigen::Isometry3d T = pose;
    T.translation().z() = infty;
    auto r = refused(sensor, T, base);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_finite);
    T = pose;
    T.linear()(0, 0) = qnan;
    r = refused(sensor, T, base);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_finite);
    T = pose;
    T.linear() *= 0.98;
    r = refused(sensor, T, base);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_a_rotation);
    T = pose;
    T.linear().row(0) *= -1.0;
    r = refused(sensor, T, base);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_a_rotation);
  }
}

// ===========================================================================
// The voxel grid, against a brute-force map.

namespace {

using VoxelKey = std::array<long long, 3>;

struct VoxelSums {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  std::size_t n = 0, painted = 0;
  std::array<unsigned, 3> colour_sum{};
  bool occluded = false, not_in_view = false;
};

/// floor((p − origin) / voxel) per axis, in double; ascending (kx, ky, kz)
/// is std::map's order of the key.
PointCloud reference_downsample(const PointCloud& in, double voxel, const Eigen::Vector3d& origin) {
  std::map<VoxelKey, VoxelSums> grid;
  for (std::size_t i = 0; i < in.size(); ++i) {
    const Eigen::Vector3d p = in.points[i].cast<double>();
    VoxelKey key;
    for (int a = 0; a < 3; ++a) key[static_cast<std::size_t>(a)] = static_cast<long long>(std::floor((p[a] - origin[a]) / voxel));
    VoxelSums& v = grid[key];
    v.sum += p;
    ++v.n;
    switch (in.status[i]) {
      case PointStatus::painted:
        ++v.painted;
        v.colour_sum[0] += in.colours[i].r;
        v.colour_sum[1] += in.colours[i].g;
        v.colour_sum[2] += in.colours[i].b;
        break;
      case PointStatus::occluded: v.occluded = true; break;
      case PointStatus::not_in_view: v.not_in_view = true; break;
      case PointStatus::uncoloured: break;
    }
  }
  PointCloud out;
  for (const auto& [key, v] : grid) {
    const Eigen::Vector3f centroid = (v.sum / static_cast<double>(v.n)).cast<float>();
    if (v.painted > 0) {
      const auto mean = [&](unsigned s) { return static_cast<std::uint8_t>((s + v.painted / 2) / v.painted); };
      out.push_back(centroid, {mean(v.colour_sum[0]), mean(v.colour_sum[1]), mean(v.colour_sum[2])}, PointStatus::painted);
    } else {
      out.push_back(centroid, {},
                    v.occluded ? PointStatus::occluded : v.not_in_view ? PointStatus::not_in_view : PointStatus::uncoloured);
    }
  }
  return out;
}

void check_same_voxels(const PointCloud& out, const PointCloud& expected) {
  REQUIRE(out.consistent());
  REQUIRE(out.size() == expected.size());
  std::size_t off = 0, wrong_colour = 0, wrong_status = 0, first = out.size();
  for (std::size_t i = 0; i < out.size(); ++i) {
    bool bad = false;
    if ((out.points[i] - expected.points[i]).cwiseAbs().maxCoeff() > 1e-5f) { ++off; bad = true; }
    if (!(out.colours[i] == expected.colours[i])) { ++wrong_colour; bad = true; }
    if (out.status[i] != expected.status[i]) { ++wrong_status; bad = true; }
    if (bad && first == out.size()) first = i;
  }
  if (first < out.size()) {
    INFO("first mismatch at voxel " << first << ": got " << out.points[first].transpose() << " "
         << Catch::StringMaker<Rgb8>::convert(out.colours[first]) << " " << to_string(out.status[first])
         << ", expected " << expected.points[first].transpose() << " "
         << Catch::StringMaker<Rgb8>::convert(expected.colours[first]) << " " << to_string(expected.status[first]));
    CHECK(first == out.size());
  }
  CHECK(off == 0);
  CHECK(wrong_colour == 0);
  CHECK(wrong_status == 0);
}

PointStatus random_status(std::mt19937_64& rng, double p_painted) {
  const double x = std::uniform_real_distribution<double>(0, 1)(rng);
  if (x < p_painted) return PointStatus::painted;
  const double rest = (x - p_painted) / (1 - p_painted);
  return rest < 1.0 / 3 ? PointStatus::occluded : rest < 2.0 / 3 ? PointStatus::not_in_view : PointStatus::uncoloured;
}

}  // namespace

TEST_CASE("Voxel downsampling matches a brute-force map, boundaries included", "[perception][voxel]") {
  std::mt19937_64 rng(duet::test::seed() + 7);
  for (const double p_painted : {0.4, 0.05}) {
    CAPTURE(p_painted);
    // Dyadic voxel and origin: points on a 1/16 m lattice, every fourth plane
    // exactly on a voxel boundary, negative coordinates; exact in float and
    // double, so the voxel of a boundary point is not a matter of rounding.
    {
      dp::VoxelGridConfig config;
      config.voxel_m = 0.25;
      config.origin_m = Eigen::Vector3d(0.5, -1.25, 0.75);
      REQUIRE(dp::VoxelGridConfig::create(config));
      std::uniform_int_distribution<int> m(-16, 16);
      PointCloud in;
      for (int k = 0; k < 4000; ++k) {
        const Eigen::Vector3d p = config.origin_m + Eigen::Vector3d(m(rng), m(rng), m(rng)) / 16.0;
        const PointStatus s = random_status(rng, p_painted);
        // Colours of points that are not painted are junk: they must be ignored.
        in.push_back(p.cast<float>(), random_colour(rng), s);
      }
      PointCloud out;
      push_stale(out, {7, 7, 7});  // replaced
      REQUIRE(dp::voxel_downsample(in, config, out));
      check_same_voxels(out, reference_downsample(in, config.voxel_m, config.origin_m));
    }
    // A voxel that is no power of two and an odd origin: points kept 0.1 % of a
    // voxel from the boundaries (rounding of the division is then immaterial).
    {
      dp::VoxelGridConfig config;
      config.voxel_m = 0.037;
      config.origin_m = Eigen::Vector3d(0.013, -0.021, 0.4);
      REQUIRE(dp::VoxelGridConfig::create(config));
      std::uniform_int_distribution<int> k(-6, 6);
      std::uniform_real_distribution<double> f(0.001, 0.999);
      PointCloud in;
      for (int i = 0; i < 6000; ++i) {
        const Eigen::Vector3d p =
            config.origin_m + config.voxel_m * Eigen::Vector3d(k(rng) + f(rng), k(rng) + f(rng), k(rng) + f(rng));
        in.push_back(p.cast<float>(), random_colour(rng), random_status(rng, p_painted));
      }
      PointCloud out;
      REQUIRE(dp::voxel_downsample(in, config, out));
      check_same_voxels(out, reference_downsample(in, config.voxel_m, config.origin_m));
    }
  }
  // An empty cloud gives an empty one.
  PointCloud empty, out;
  push_stale(out, {1, 1, 1});
  REQUIRE(dp::voxel_downsample(empty, dp::VoxelGridConfig{}, out));
  CHECK(out.empty());
  CHECK(out.consistent());
}

TEST_CASE("Voxel colours round half up and statuses take their precedence", "[perception][voxel]") {
  dp::VoxelGridConfig config;
  config.voxel_m = 1.0;
  PointCloud in;
  // Voxel (0, 0, 0): painted 1, 2 (→ (3 + 1) / 2 = 2, not 1), 0/0/1 over three.
  // Three painted points: r 1, 2, 2 → (5 + 1) / 3 = 2; g 0, 0, 1 → (1 + 1) / 3 = 0; b 255, 255, 254 → 255.
  in.push_back({0.1f, 0.1f, 0.1f}, {1, 0, 255}, PointStatus::painted);
  in.push_back({0.2f, 0.1f, 0.1f}, {2, 0, 255}, PointStatus::painted);
  in.push_back({0.3f, 0.1f, 0.1f}, {2, 1, 254}, PointStatus::painted);
  in.push_back({0.4f, 0.1f, 0.1f}, {9, 9, 9}, PointStatus::occluded);  // does not count in the colour
  // Voxel (0, 0, 1): two painted, 1 and 2 → 2 (half up); 254, 255 → 255.
  in.push_back({0.5f, 0.5f, 1.5f}, {1, 254, 0}, PointStatus::painted);
  in.push_back({0.5f, 0.5f, 1.5f}, {2, 255, 0}, PointStatus::painted);
  // Voxel (0, 1, 0): uncoloured and not_in_view → not_in_view.
  in.push_back({0.5f, 1.5f, 0.5f}, {}, PointStatus::uncoloured);
  in.push_back({0.5f, 1.5f, 0.5f}, {}, PointStatus::not_in_view);
  // Voxel (1, 0, 0): not_in_view, occluded, uncoloured → occluded.
  in.push_back({1.5f, 0.5f, 0.5f}, {}, PointStatus::not_in_view);
  in.push_back({1.5f, 0.5f, 0.5f}, {}, PointStatus::occluded);
  in.push_back({1.5f, 0.5f, 0.5f}, {}, PointStatus::uncoloured);
  // Voxel (−1, 0, 0): uncoloured only.
  in.push_back({-0.5f, 0.5f, 0.5f}, {}, PointStatus::uncoloured);
  // Voxel (0, −1, 0): exactly on the boundary y = −1 belongs to k = −1; y = 0 to k = 0.
  in.push_back({0.5f, -1.0f, 0.5f}, {}, PointStatus::occluded);
  PointCloud out;
  REQUIRE(dp::voxel_downsample(in, config, out));
  REQUIRE(out.size() == 6);
  // Order: (−1, 0, 0), (0, −1, 0), (0, 0, 0), (0, 0, 1), (0, 1, 0), (1, 0, 0).
  CHECK(out.status[0] == PointStatus::uncoloured);
  CHECK(out.points[1].y() == -1.0f);
  CHECK(out.status[1] == PointStatus::occluded);
  CHECK(out.colours[2] == Rgb8{2, 0, 255});
  CHECK(out.status[2] == PointStatus::painted);
  CHECK(out.points[2].x() == Approx(0.25).margin(1e-6));
  CHECK(out.colours[3] == Rgb8{2, 255, 0});
  CHECK(out.status[4] == PointStatus::not_in_view);
  CHECK(out.status[5] == PointStatus::occluded);
  for (const std::size_t i : {0, 1, 4, 5}) CHECK(out.colours[i] == Rgb8{});
}

TEST_CASE("Voxel downsampling refuses bad inputs and leaves the output unchanged", "[perception][voxel]") {
  dp::VoxelGridConfig config;
  config.voxel_m = 1.0;
  PointCloud in;
  for (int k = 0; k < 10; ++k) in.push_back(Eigen::Vector3f(static_cast<float>(k), 0.5f, -0.5f), {}, PointStatus::uncoloured);
  PointCloud original;
  push_stale(original, {3, 3, 3});
  const auto refused = [&](const PointCloud& c, const dp::VoxelGridConfig& cfg) {
    PointCloud out = original;
    const auto r = dp::voxel_downsample(c, cfg, out);
    CHECK(same_cloud(out, original));
    return r;
  };
  {
    PointCloud bad = in;
    bad.colours.pop_back();
    CHECK_FALSE(refused(bad, config));
  }
  for (const float v : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    PointCloud bad = in;
    bad.points[6].x() = v;
    const auto r = refused(bad, config);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::not_finite);
    CHECK(r.error().index == 6);
  }
  // Beyond ±2^30 voxels, on either side and on any axis (exact in float).
  for (int axis = 0; axis < 3; ++axis)
    for (const float x : {std::ldexp(1.0f, 31), -std::ldexp(1.0f, 31), std::ldexp(1.0f, 40)}) {
      CAPTURE(axis, x);
      PointCloud bad = in;
      bad.points[4][axis] = x;
      const auto r = refused(bad, config);
      REQUIRE_FALSE(r);
      CHECK(r.error().code == InputErrorCode::out_of_range);
    }
  {  // The same through a small voxel: 2^31 voxels of 1 mm.
    dp::VoxelGridConfig small;
    small.voxel_m = 0.001;
    PointCloud bad = in;
    bad.points[2].y() = 2.2e6f;
    const auto r = refused(bad, small);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::out_of_range);
    bad.points[2].y() = 5.0e5f;  // 5·10^8 voxels < 2^30: fine
    PointCloud out;
    CHECK(dp::voxel_downsample(bad, small, out));
  }
  {  // Within range: 2^29 voxels.
    PointCloud ok = in;
    ok.points[4].x() = std::ldexp(1.0f, 29);
    PointCloud out;
    CHECK(dp::voxel_downsample(ok, config, out));
  }
  // The config.
  CHECK(dp::VoxelGridConfig::create(dp::VoxelGridConfig{}));
  CHECK(dp::VoxelGridConfig{}.voxel_m == 0.01);
  for (const double v : {0.0, -0.01, qnan, infty, -infty}) {
    CAPTURE(v);
    dp::VoxelGridConfig c;
    c.voxel_m = v;
    CHECK_FALSE(dp::VoxelGridConfig::create(c));
  }
  for (const double o : {qnan, infty}) {
    dp::VoxelGridConfig c;
    c.origin_m.y() = o;
    CHECK_FALSE(dp::VoxelGridConfig::create(c));
  }
}

// ===========================================================================
// The arms at the capture time.

namespace {

using Joints = Eigen::Matrix<double, 7, 1>;
using SyncClock = duet::TestClock;
using ArmBuffer = duet::TimestampBuffer<Joints, 64, SyncClock>;

SyncClock::time_point at_ms(double ms) {
  return SyncClock::time_point(
      std::chrono::duration_cast<SyncClock::duration>(std::chrono::duration<double, std::milli>(ms)));
}

/// q(t) = a + b t [rad], t [s]: linear, so the buffer's interpolation is exact.
Joints trajectory(double t_ms, double a, double b) {
  Joints q;
  for (int j = 0; j < 7; ++j) q[j] = a * (j + 1) + b * (j - 3) * t_ms / 1000.0;
  return q;
}

void fill(ArmBuffer& buffer, double from_ms, double to_ms, double step_ms, double a, double b) {
  for (double t = from_ms; t <= to_ms + 1e-9; t += step_ms)
    REQUIRE(duet::accepted(buffer.insert(at_ms(t), trajectory(t, a, b), at_ms(t))));
}

using Arms = dp::ArmsAtCapture<Joints, SyncClock::duration>;
static_assert(noexcept(dp::arms_at(std::declval<const ArmBuffer&>(), std::declval<const ArmBuffer&>(),
                                   std::declval<SyncClock::time_point>())));
static_assert(std::is_same_v<decltype(dp::arms_at(std::declval<const ArmBuffer&>(), std::declval<const ArmBuffer&>(),
                                                  std::declval<SyncClock::time_point>())),
                             Arms>);
static_assert(std::is_same_v<decltype(Arms{}.left), duet::Lookup<Joints, SyncClock::duration>>);
static_assert(noexcept(std::declval<const Arms&>().found()));
static_assert(std::is_same_v<decltype(dp::StampedCloud<SyncClock>{}.capture_time), SyncClock::time_point>);
static_assert(std::is_same_v<decltype(dp::StampedCloud<>{}.capture_time), std::chrono::steady_clock::time_point>);
static_assert(std::is_same_v<decltype(dp::StampedCloud<>{}.base_cloud), PointCloud>);

/// arms_at gives each buffer's own lookup, field by field.
void check_matches_buffers(const Arms& arms, const ArmBuffer& left, const ArmBuffer& right, SyncClock::time_point t) {
  const auto l = left.lookup(t), r = right.lookup(t);
  CHECK(arms.left.status == l.status);
  CHECK(arms.right.status == r.status);
  CHECK(arms.left.age == l.age);
  CHECK(arms.right.age == r.age);
  if (l.found()) CHECK(arms.left.value == l.value);
  if (r.found()) CHECK(arms.right.value == r.value);
  CHECK(arms.found() == (l.found() && r.found()));
}

}  // namespace

TEST_CASE("arms_at interpolates both arms at the capture time and never extrapolates", "[perception][sync]") {
  ArmBuffer left, right;  // default config: max_gap 100 ms
  fill(left, 0, 200, 10, 0.1, 0.5);     // 0, 10, ..., 200 ms
  fill(right, 5, 205, 10, -0.2, -0.3);  // 5, 15, ..., 205 ms
  using duet::LookupStatus;
  {  // Between samples of both: the linear trajectories.
    const auto t = at_ms(52.5);
    const Arms arms = dp::arms_at(left, right, t);
    CHECK(arms.left.status == LookupStatus::interpolated);
    CHECK(arms.right.status == LookupStatus::interpolated);
    CHECK(arms.found());
    CHECK((arms.left.value - trajectory(52.5, 0.1, 0.5)).cwiseAbs().maxCoeff() < 1e-12);
    CHECK((arms.right.value - trajectory(52.5, -0.2, -0.3)).cwiseAbs().maxCoeff() < 1e-12);
    CHECK(arms.left.age == at_ms(2.5) - at_ms(0));
    CHECK(arms.right.age == at_ms(7.5) - at_ms(0));
    check_matches_buffers(arms, left, right, t);
  }
  {  // On a left sample: exact there, interpolated on the right.
    const auto t = at_ms(120);
    const Arms arms = dp::arms_at(left, right, t);
    CHECK(arms.left.status == LookupStatus::exact);
    CHECK(arms.left.value == trajectory(120, 0.1, 0.5));
    CHECK(arms.right.status == LookupStatus::interpolated);
    CHECK(arms.found());
    check_matches_buffers(arms, left, right, t);
  }
  {  // Before both, after both.
    const Arms before = dp::arms_at(left, right, at_ms(-1));
    CHECK(before.left.status == LookupStatus::too_old);
    CHECK(before.right.status == LookupStatus::too_old);
    CHECK_FALSE(before.found());
    const Arms after = dp::arms_at(left, right, at_ms(230));
    CHECK(after.left.status == LookupStatus::too_new);
    CHECK(after.right.status == LookupStatus::too_new);
    CHECK(after.left.age == at_ms(30) - at_ms(0));
    CHECK(after.right.age == at_ms(25) - at_ms(0));
    CHECK_FALSE(after.found());
    check_matches_buffers(after, left, right, at_ms(230));
  }
  {  // One arm found, the other not: visible per arm.
    const Arms early = dp::arms_at(left, right, at_ms(2));  // right starts at 5 ms
    CHECK(early.left.found());
    CHECK((early.left.value - trajectory(2, 0.1, 0.5)).cwiseAbs().maxCoeff() < 1e-12);
    CHECK(early.right.status == LookupStatus::too_old);
    CHECK_FALSE(early.found());
    const Arms late = dp::arms_at(left, right, at_ms(203));  // left ends at 200 ms
    CHECK(late.left.status == LookupStatus::too_new);
    CHECK(late.right.found());
    CHECK((late.right.value - trajectory(203, -0.2, -0.3)).cwiseAbs().maxCoeff() < 1e-12);
    CHECK_FALSE(late.found());
    check_matches_buffers(late, left, right, at_ms(203));
  }
  {  // The same buffer as both arms.
    const Arms both = dp::arms_at(left, left, at_ms(33));
    CHECK(both.found());
    CHECK(both.left.value == both.right.value);
  }
}

TEST_CASE("arms_at reports a gap and an empty buffer per arm", "[perception][sync]") {
  using duet::LookupStatus;
  ArmBuffer left, right, empty;
  fill(left, 0, 400, 10, 0.3, 1.0);
  fill(right, 0, 100, 10, 0.0, 2.0);
  fill(right, 250, 400, 10, 0.0, 2.0);  // 150 ms without a sample > max_gap
  const Arms gap = dp::arms_at(left, right, at_ms(185));
  CHECK(gap.left.status == LookupStatus::interpolated);
  CHECK(gap.right.status == LookupStatus::gap_too_large);
  CHECK_FALSE(gap.found());
  check_matches_buffers(gap, left, right, at_ms(185));
  // Either side of the gap, both are found.
  CHECK(dp::arms_at(left, right, at_ms(95)).found());
  CHECK(dp::arms_at(left, right, at_ms(255)).found());
  // An empty buffer, on either side.
  const Arms no_right = dp::arms_at(left, empty, at_ms(50));
  CHECK(no_right.left.found());
  CHECK(no_right.right.status == LookupStatus::empty);
  CHECK_FALSE(no_right.found());
  const Arms no_left = dp::arms_at(empty, right, at_ms(50));
  CHECK(no_left.left.status == LookupStatus::empty);
  CHECK(no_left.right.found());
  CHECK_FALSE(no_left.found());
  CHECK_FALSE(dp::arms_at(empty, empty, at_ms(50)).found());
  // A wider gap limit bridges it: the buffers' config is what counts.
  ArmBuffer::Config config;
  config.max_gap = std::chrono::milliseconds(200);
  auto wide = ArmBuffer::create(config);
  REQUIRE(wide);
  for (std::size_t i = 0; i < right.size(); ++i) REQUIRE(duet::accepted(wide->insert(right.stamp(i), right.value(i), right.stamp(i))));
  const Arms bridged = dp::arms_at(left, *wide, at_ms(185));
  CHECK(bridged.found());
  // The right arm's two samples around 185 ms are at 100 ms and 250 ms.
  CHECK((bridged.right.value - (trajectory(100, 0.0, 2.0) + (85.0 / 150.0) * (trajectory(250, 0.0, 2.0) - trajectory(100, 0.0, 2.0))))
            .cwiseAbs()
            .maxCoeff() < 1e-12);
}

TEST_CASE("arms_at works on steady_clock buffers and a StampedCloud's capture time", "[perception][sync]") {
  using Steady = std::chrono::steady_clock;
  duet::TimestampBuffer<Joints, 16, Steady> left, right;
  const Steady::time_point t0 = Steady::now();
  for (int k = 0; k <= 10; ++k) {
    const auto t = t0 + std::chrono::milliseconds(10 * k);
    REQUIRE(duet::accepted(left.insert(t, trajectory(10.0 * k, 1.0, 1.0), t)));
    REQUIRE(duet::accepted(right.insert(t + std::chrono::milliseconds(3), trajectory(10.0 * k + 3, 2.0, -1.0), t + std::chrono::milliseconds(3))));
  }
  dp::StampedCloud<> stamped;
  stamped.capture_time = t0 + std::chrono::microseconds(41500);
  stamped.base_cloud.push_back({1, 2, 3});
  const auto arms = dp::arms_at(left, right, stamped.capture_time);
  REQUIRE(arms.found());
  CHECK((arms.left.value - trajectory(41.5, 1.0, 1.0)).cwiseAbs().maxCoeff() < 1e-9);
  CHECK((arms.right.value - trajectory(41.5, 2.0, -1.0)).cwiseAbs().maxCoeff() < 1e-9);
  CHECK(arms.left.age == std::chrono::microseconds(1500));
  CHECK(arms.right.age == std::chrono::microseconds(8500));
}
