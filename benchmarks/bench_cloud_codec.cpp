// The clouds' wire codec (examples/perception/cloud_codec.hpp) against the
// reference system's plain 72-bit points (int16 mm x, y, z + 8-bit r, g, b)
// and, when built with it, Google's Draco: bits per point, encode and decode
// time (median of several runs, one thread), the largest
// position error. A plain program: each figure is one whole cloud.
//
// Input: a rotating multi-beam LiDAR's scan of a room with objects (ranges
// 0.3–10 m, 5 mm range noise), column by column (all beams of one azimuth,
// then the next: the order of a spinning sensor's packets), ring by ring,
// and shuffled; colours from textures with smooth shading, sharp edges and
// camera noise; status painted except below the camera's mount (not_in_view)
// and in the shadow of a pillar (occluded).
//
// Times: the median of the thread's CPU time and of the wall clock.
//
//   bench_cloud_codec [runs] [--no-draco]

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <functional>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <perception/cloud_codec.hpp>

#ifdef DUET_BENCH_WITH_DRACO
#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/point_cloud/point_cloud_builder.h>
#endif

using namespace duet::perception;

namespace {

struct Hit {
  double t = std::numeric_limits<double>::infinity();
  int surface = -1;
  Eigen::Vector3d p{};
};

/// Ray o + t·d against an axis-aligned box, from inside (the room) or outside (furniture).
void hit_box(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi,
             bool inside, int surface, Hit& best) {
  double t0 = -std::numeric_limits<double>::infinity(), t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-12) {
      if (o[a] < lo[a] || o[a] > hi[a]) return;
      continue;
    }
    double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  if (t0 > t1) return;
  const double t = inside ? t1 : t0;
  if (t > 0.3 && t < best.t) best = {t, surface, o + t * d};
}

void hit_cylinder(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector2d& c, double r, double z_hi,
                  int surface, Hit& best) {
  const Eigen::Vector2d oc = o.head<2>() - c, dd = d.head<2>();
  const double a = dd.squaredNorm(), b = 2 * oc.dot(dd), cc = oc.squaredNorm() - r * r;
  const double disc = b * b - 4 * a * cc;
  if (a < 1e-12 || disc < 0) return;
  const double t = (-b - std::sqrt(disc)) / (2 * a);
  const Eigen::Vector3d p = o + t * d;
  if (t > 0.3 && t < best.t && p.z() <= z_hi) best = {t, surface, p};
}

void hit_sphere(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector3d& c, double r, int surface, Hit& best) {
  const Eigen::Vector3d oc = o - c;
  const double b = oc.dot(d), cc = oc.squaredNorm() - r * r, disc = b * b - cc;
  if (disc < 0) return;
  const double t = -b - std::sqrt(disc);
  if (t > 0.3 && t < best.t) best = {t, surface, o + t * d};
}

std::uint8_t clamp8(double v) { return static_cast<std::uint8_t>(std::clamp(std::lround(v), 0L, 255L)); }

/// The texture of each surface: a base colour, smooth shading, and edges (tiles, stripes, a poster).
Rgb8 texture(int surface, const Eigen::Vector3d& p, std::mt19937_64& rng) {
  static const double base[][3] = {{180, 170, 150}, {200, 200, 205}, {90, 60, 40}, {40, 90, 160}, {160, 40, 40},
                                   {70, 140, 70}, {220, 200, 60}, {120, 120, 120}};
  const double* b = base[surface % 8];
  double shade = 0.8 + 0.2 * std::sin(0.7 * p.x() + 0.3 * p.y()) * std::cos(0.5 * p.z());
  double edge = 0;
  if (surface == 0) edge = ((static_cast<int>(std::floor(p.x() / 0.6)) + static_cast<int>(std::floor(p.y() / 0.6))) & 1) ? 30 : -30;
  if (surface == 1 && std::fmod(std::abs(p.z()), 0.5) < 0.08) edge = -60;
  if (surface == 3 && p.z() > 1.2 && p.z() < 1.8 && std::fmod(std::abs(p.x() + p.y()), 1.0) < 0.5) edge = 70;
  std::normal_distribution<double> noise(0.0, 1.5);
  return Rgb8{clamp8(b[0] * shade + edge + noise(rng)), clamp8(b[1] * shade + edge + noise(rng)),
              clamp8(b[2] * shade + edge + noise(rng))};
}

enum class Order { columns, rings, shuffled };

PointCloud lidar_scan(int beams, int columns, Order order, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.005);
  const Eigen::Vector3d sensor(0.4, -0.3, 1.1);
  PointCloud cloud;
  cloud.reserve(static_cast<std::size_t>(beams) * static_cast<std::size_t>(columns));
  const auto cast = [&](int b, int c) {
    const double az = 2.0 * std::numbers::pi * c / columns;
    const double el = (-30.0 + 45.0 * b / (beams - 1)) * std::numbers::pi / 180.0;
    const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    Hit hit;
    hit_box(sensor, d, Eigen::Vector3d(-7, -4.5, 0), Eigen::Vector3d(6, 5, 3.2), true, 0, hit);  // floor/walls below
    if (hit.surface == 0) {  // which face of the room: floor 0, walls 1 (or 3 for the poster wall), ceiling 7
      if (hit.p.z() > 3.19) hit.surface = 7;
      else if (hit.p.z() > 0.01) hit.surface = hit.p.x() > 5.99 ? 3 : 1;
    }
    hit_box(sensor, d, Eigen::Vector3d(1.5, 0.5, 0), Eigen::Vector3d(3.0, 1.5, 0.75), false, 2, hit);       // a table
    hit_box(sensor, d, Eigen::Vector3d(-3, -4.5, 0), Eigen::Vector3d(-1.8, -3.9, 2.0), false, 4, hit);      // a cabinet
    hit_cylinder(sensor, d, Eigen::Vector2d(-1.0, 1.2), 0.25, 3.2, 5, hit);                                 // a pillar
    hit_sphere(sensor, d, Eigen::Vector3d(2.0, 1.0, 0.95), 0.2, 6, hit);                                    // a ball on the table
    hit_box(sensor, d, Eigen::Vector3d(0.0, -0.9, 0), Eigen::Vector3d(0.8, -0.6, 0.9), false, 2, hit);      // the robot's base, 0.3–0.6 m
    if (hit.surface < 0 || hit.t > 10.0) return;
    const Eigen::Vector3d p = sensor + (hit.t + noise(rng)) * d;
    PointStatus s = PointStatus::painted;
    if (el < -25.0 * std::numbers::pi / 180.0) s = PointStatus::not_in_view;
    else if (az > 2.3 && az < 2.6 && hit.surface <= 1) s = PointStatus::occluded;
    cloud.push_back(p.cast<float>(), s == PointStatus::painted ? texture(hit.surface, hit.p, rng) : Rgb8{}, s);
  };
  if (order == Order::rings) {
    for (int b = 0; b < beams; ++b)
      for (int c = 0; c < columns; ++c) cast(b, c);
  } else {
    for (int c = 0; c < columns; ++c)
      for (int b = 0; b < beams; ++b) cast(b, c);
  }
  if (order == Order::shuffled) {
    std::vector<std::size_t> idx(cloud.size());
    for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = i;
    std::shuffle(idx.begin(), idx.end(), rng);
    PointCloud s;
    s.reserve(cloud.size());
    for (std::size_t i : idx) s.push_back(cloud.points[i], cloud.colours[i], cloud.status[i]);
    cloud = std::move(s);
  }
  return cloud;
}

/// The thread's CPU time [ms]: on a shared machine it moves far less with the load than the wall clock.
double cpu_now_ms() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return 1e3 * static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_nsec);
}

struct Ms {
  double wall, cpu;  ///< medians [ms]
};

Ms median_ms(int runs, const std::function<void()>& f) {
  std::vector<double> wall, cpu;
  for (int r = 0; r < runs; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = cpu_now_ms();
    f();
    cpu.push_back(cpu_now_ms() - c0);
    wall.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(wall.begin(), wall.end());
  std::sort(cpu.begin(), cpu.end());
  return {wall[wall.size() / 2], cpu[cpu.size() / 2]};
}

double worst_error_mm(const PointCloud& a, const std::vector<Eigen::Vector3f>& b) {
  double worst = 0;
  for (std::size_t i = 0; i < a.size(); ++i) worst = std::max(worst, (a.points[i].cast<double>() - b[i].cast<double>()).norm());
  return worst * 1e3;
}

void row(const char* codec, const char* order, std::size_t n, std::size_t bytes, Ms enc, Ms dec, double err_mm) {
  std::printf("%-16s %-9s %9zu %8.2f %9.2f %9.2f %9.2f %9.2f %9.3f\n", codec, order, n,
              8.0 * static_cast<double>(bytes) / static_cast<double>(n), enc.cpu, dec.cpu, enc.wall, dec.wall, err_mm);
}

/// The reference system's format: int16 mm per axis, 8-bit colour: 9 bytes a point.
void plain72(const PointCloud& cloud, const char* order, int runs) {
  std::vector<std::uint8_t> bytes;
  std::vector<Eigen::Vector3f> back;
  std::vector<Rgb8> colours;
  const Ms enc = median_ms(runs, [&] {
    bytes.resize(9 * cloud.size());
    std::uint8_t* w = bytes.data();
    for (std::size_t i = 0; i < cloud.size(); ++i, w += 9) {
      for (int a = 0; a < 3; ++a) {
        const auto mm = static_cast<std::int16_t>(std::lround(cloud.points[i][a] * 1000.0f));
        std::memcpy(w + 2 * a, &mm, 2);
      }
      w[6] = cloud.colours[i].r, w[7] = cloud.colours[i].g, w[8] = cloud.colours[i].b;
    }
  });
  const Ms dec = median_ms(runs, [&] {
    back.resize(bytes.size() / 9);
    colours.resize(back.size());
    const std::uint8_t* r = bytes.data();
    for (std::size_t i = 0; i < back.size(); ++i, r += 9) {
      std::int16_t mm[3];
      std::memcpy(mm, r, 6);
      back[i] = Eigen::Vector3f(mm[0], mm[1], mm[2]) * 0.001f;
      colours[i] = Rgb8{r[6], r[7], r[8]};
    }
  });
  row("plain 72-bit", order, cloud.size(), bytes.size(), enc, dec, worst_error_mm(cloud, back));
}

void duet_codec(const PointCloud& cloud, const char* order, int runs, const CloudCodecConfig& config, const char* name) {
  std::vector<std::uint8_t> bytes;
  PointCloud back;
  const Ms enc = median_ms(runs, [&] {
    if (!encode_cloud(cloud, 1, config, bytes)) std::abort();
  });
  const Ms dec = median_ms(runs, [&] {
    if (!decode_cloud(bytes, back)) std::abort();
  });
  int colour_err = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    colour_err = std::max({colour_err, std::abs(cloud.colours[i].r - back.colours[i].r),
                           std::abs(cloud.colours[i].g - back.colours[i].g), std::abs(cloud.colours[i].b - back.colours[i].b)});
    if (cloud.status[i] != back.status[i]) std::abort();
  }
  row(name, order, cloud.size(), bytes.size(), enc, dec, worst_error_mm(cloud, back.points));
  if (colour_err > (config.colour_bits >= 8 ? 0 : 1 << (7 - config.colour_bits))) std::abort();
}

#ifdef DUET_BENCH_WITH_DRACO
/// Draco with 1 mm worst error: its grid spans the largest extent in 2^bits − 1 steps.
void draco_codec(const PointCloud& cloud, const char* order, int runs, int method, const char* name) {
  const std::size_t n = cloud.size();
  Eigen::Vector3f lo = cloud.points[0], hi = cloud.points[0];
  for (const auto& p : cloud.points) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double extent = (hi - lo).maxCoeff();
  const double step = 2.0 * 0.001 / std::sqrt(3.0) * 0.999;
  const int bits = static_cast<int>(std::ceil(std::log2(extent / step + 1.0)));
  draco::PointCloudBuilder builder;
  builder.Start(static_cast<draco::PointIndex::ValueType>(n));
  const int pos = builder.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
  const int col = builder.AddAttribute(draco::GeometryAttribute::COLOR, 3, draco::DT_UINT8);
  const int sta = builder.AddAttribute(draco::GeometryAttribute::GENERIC, 1, draco::DT_UINT8);
  builder.SetAttributeValuesForAllPoints(pos, cloud.points.data(), sizeof(Eigen::Vector3f));
  builder.SetAttributeValuesForAllPoints(col, cloud.colours.data(), sizeof(Rgb8));
  builder.SetAttributeValuesForAllPoints(sta, cloud.status.data(), 1);
  std::unique_ptr<draco::PointCloud> pc = builder.Finalize(false);
  draco::Encoder encoder;
  encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, bits);
  encoder.SetEncodingMethod(method);
  encoder.SetSpeedOptions(method == draco::POINT_CLOUD_KD_TREE_ENCODING ? 6 : 10, 10);
  draco::EncoderBuffer buffer;
  const Ms enc = median_ms(runs, [&] {
    buffer.Clear();
    if (!encoder.EncodePointCloudToBuffer(*pc, &buffer).ok()) std::abort();
  });
  std::unique_ptr<draco::PointCloud> out;
  const Ms dec = median_ms(runs, [&] {
    draco::DecoderBuffer db;
    db.Init(buffer.data(), buffer.size());
    draco::Decoder decoder;
    auto r = decoder.DecodePointCloudFromBuffer(&db);
    if (!r.ok()) std::abort();
    out = std::move(r).value();
  });
  double err = std::numeric_limits<double>::quiet_NaN();
  if (method == draco::POINT_CLOUD_SEQUENTIAL_ENCODING) {  // order kept: point i against point i
    std::vector<Eigen::Vector3f> back(n);
    const draco::PointAttribute* att = out->GetNamedAttribute(draco::GeometryAttribute::POSITION);
    for (std::size_t i = 0; i < n; ++i)
      att->GetValue(att->mapped_index(draco::PointIndex(static_cast<std::uint32_t>(i))), back[i].data());
    err = worst_error_mm(cloud, back);
  }
  row(name, order, n, buffer.size(), enc, dec, err);
}
#endif

}  // namespace

int main(int argc, char** argv) {
  const int runs = argc > 1 ? std::max(1, std::atoi(argv[1])) : 7;
  [[maybe_unused]] const bool draco = !(argc > 2 && std::string(argv[2]) == "--no-draco");
  struct Size {
    int beams, columns;
  };
  // ~50 k, 500 k, 1 M and 2 M returns (a few rays escape the 10 m range).
  const Size sizes[] = {{32, 1600}, {64, 8000}, {128, 8200}, {128, 16400}};
  CloudCodecConfig lossless;
  CloudCodecConfig colour6;
  colour6.colour_bits = 6;
  std::printf("%-16s %-9s %9s %8s %9s %9s %9s %9s %9s\n", "codec", "order", "points", "bits/pt", "enc cpu", "dec cpu",
              "enc wall", "dec wall", "err mm");
  for (const Size& s : sizes) {
    for (Order order : {Order::columns, Order::rings, Order::shuffled}) {
      const char* name = order == Order::columns ? "columns" : order == Order::rings ? "rings" : "shuffled";
      const PointCloud cloud = lidar_scan(s.beams, s.columns, order, 20261212);
      // The largest clouds half as often, but never fewer than 3 (the first call grows the buffers).
      const int r = cloud.size() > 1'500'000 ? std::min(runs, std::max(3, runs / 2)) : runs;
      plain72(cloud, name, r);
      duet_codec(cloud, name, r, *CloudCodecConfig::create(lossless), "duet rgb8");
      duet_codec(cloud, name, r, *CloudCodecConfig::create(colour6), "duet rgb6 (±2)");
#ifdef DUET_BENCH_WITH_DRACO
      if (draco) draco_codec(cloud, name, r, draco::POINT_CLOUD_SEQUENTIAL_ENCODING, "draco sequential");
      if (draco) draco_codec(cloud, name, r, draco::POINT_CLOUD_KD_TREE_ENCODING, "draco kd-tree");
#endif
    }
    std::printf("\n");
  }
}
