// The separation bound that culls far pairs, written from its requirement:
// `detail::separation_lower_bound(a, Ta, b, Tb)` is a LOWER BOUND on the
// true surface distance of two placed shapes (negative allowed when they
// overlap), exact for two spheres, and non-finite for a non-finite pose.
// And `compute_distances` on the dual-arm robot: a pair reported `far` is
// beyond the influence distance, and its distance is still a lower bound.
//
// The oracle is an UPPER bound on the true distance, from two sources that
// share nothing with duet: fcl::distance (exact closed forms for round
// pairs, GJK where a box is involved, which may be above the truth by up to
// ~1 mm) and alternating projections between the two convex shapes, whose
// every iterate is a pair of points, one in each shape (so |x − y| bounds
// the distance from above, and converges to it). Their minimum is the
// tightest upper bound known; a lower bound must not exceed it. Shapes that
// FCL says collide have a true distance ≤ 0.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/capsule.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/narrowphase/collision.h>
#include <fcl/narrowphase/collision_object.h>
#include <fcl/narrowphase/distance.h>

#include <duet/collision/distance.hpp>
#include <duet/ik/detail/joint_space.hpp>
#include <duet/kinematics/forward_kinematics.hpp>

#include "support/dual_arm_robot.hpp"
#include "support/seed.hpp"

namespace {

using duet::CollisionShape;
using duet::ShapeType;

const char* name(ShapeType t) {
  switch (t) {
    case ShapeType::sphere: return "sphere";
    case ShapeType::capsule: return "capsule";
    case ShapeType::box: return "box";
  }
  return "?";
}

std::shared_ptr<fcl::CollisionGeometryd> fcl_shape(const CollisionShape& s) {
  switch (s.type) {
    case ShapeType::sphere: return std::make_shared<fcl::Sphered>(s.radius);
    case ShapeType::capsule: return std::make_shared<fcl::Capsuled>(s.radius, s.length);
    case ShapeType::box: return std::make_shared<fcl::Boxd>(s.box_size.x(), s.box_size.y(), s.box_size.z());
  }
  return nullptr;
}

/// The nearest point of shape s (placed at T) to p: the Euclidean projection.
Eigen::Vector3d project(const CollisionShape& s, const Eigen::Isometry3d& T, const Eigen::Vector3d& p) {
  const Eigen::Vector3d local = T.linear().transpose() * (p - T.translation());
  Eigen::Vector3d core = Eigen::Vector3d::Zero();  // the nearest point of the shape's core (centre, segment)
  switch (s.type) {
    case ShapeType::box: {
      const Eigen::Vector3d h = s.box_size / 2.0;
      return T * local.cwiseMax(-h).cwiseMin(h);
    }
    case ShapeType::capsule: core.z() = std::clamp(local.z(), -s.length / 2.0, s.length / 2.0); break;
    case ShapeType::sphere: break;
  }
  const Eigen::Vector3d off = local - core;
  const double n = off.norm();
  if (n <= s.radius) return p;
  return T * (core + off * (s.radius / n));
}

/// An upper bound on the distance of two disjoint convex shapes: the best
/// |x − y| of alternating projections (each x in a, each y in b).
double alternating_projection_distance(const CollisionShape& a, const Eigen::Isometry3d& Ta, const CollisionShape& b,
                                       const Eigen::Isometry3d& Tb, int iterations = 3000) {
  Eigen::Vector3d y = Tb.translation();
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < iterations; ++k) {
    const Eigen::Vector3d x = project(a, Ta, y);
    y = project(b, Tb, x);
    const double d = (x - y).norm();
    if (d > best - 1e-16 && k > 50) {
      best = std::min(best, d);
      break;  // no more progress
    }
    best = std::min(best, d);
  }
  return best;
}

struct Oracle {
  bool collide = false;
  double fcl = std::numeric_limits<double>::infinity();  ///< FCL's distance (when it says no collision)
  double projections = std::numeric_limits<double>::infinity();
  /// An upper bound on the true distance.
  [[nodiscard]] double upper() const { return collide ? 0.0 : std::min(fcl, projections); }
};

Oracle oracle(const CollisionShape& a, const Eigen::Isometry3d& Ta, const CollisionShape& b,
              const Eigen::Isometry3d& Tb) {
  Oracle o;
  fcl::CollisionObjectd oa(fcl_shape(a), Ta), ob(fcl_shape(b), Tb);
  fcl::CollisionRequestd creq;
  fcl::CollisionResultd cres;
  fcl::collide(&oa, &ob, creq, cres);
  o.collide = cres.isCollision();
  if (o.collide) return o;
  fcl::DistanceRequestd dreq;
  fcl::DistanceResultd dres;
  fcl::distance(&oa, &ob, dreq, dres);
  if (dres.min_distance >= 0.0) o.fcl = dres.min_distance;
  o.projections = alternating_projection_distance(a, Ta, b, Tb);
  return o;
}

Eigen::Matrix3d random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
}

/// A point in the 2 m cube about the origin.
Eigen::Vector3d random_point(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  return Eigen::Vector3d(u(rng), u(rng), u(rng));
}

Eigen::Vector3d random_direction(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Vector3d v(n(rng), n(rng), n(rng));
  while (v.norm() < 1e-6) v = Eigen::Vector3d(n(rng), n(rng), n(rng));
  return v.normalized();
}

/// Sizes 1 cm – 60 cm, with long thin boxes (a torso) and long capsules.
CollisionShape random_shape(ShapeType type, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> size(0.01, 0.6), chance(0.0, 1.0);
  CollisionShape s;
  s.type = type;
  switch (type) {
    case ShapeType::sphere: s.radius = size(rng) / 2.0; break;
    case ShapeType::capsule:
      s.radius = size(rng) / 2.0;
      s.length = chance(rng) < 0.3 ? std::uniform_real_distribution<double>(0.6, 1.2)(rng) : size(rng);
      if (chance(rng) < 0.2) s.radius = std::uniform_real_distribution<double>(0.005, 0.03)(rng);  // thin
      break;
    case ShapeType::box: {
      const double r = chance(rng);
      if (r < 0.2)
        s.box_size = Eigen::Vector3d(0.2, 0.3, 0.9);  // the torso
      else if (r < 0.4)                              // long and thin, in a random axis
        s.box_size = Eigen::Vector3d(std::uniform_real_distribution<double>(0.01, 0.08)(rng),
                                     std::uniform_real_distribution<double>(0.01, 0.08)(rng),
                                     std::uniform_real_distribution<double>(0.6, 1.2)(rng))
                         .eval();
      else
        s.box_size = Eigen::Vector3d(size(rng), size(rng), size(rng));
      if (r >= 0.2 && r < 0.4) std::swap(s.box_size[0], s.box_size[static_cast<int>(chance(rng) * 2.999)]);
      break;
    }
  }
  return s;
}

constexpr std::array<std::array<ShapeType, 2>, 6> kCombinations{{{ShapeType::sphere, ShapeType::sphere},
                                                                 {ShapeType::sphere, ShapeType::capsule},
                                                                 {ShapeType::sphere, ShapeType::box},
                                                                 {ShapeType::capsule, ShapeType::capsule},
                                                                 {ShapeType::capsule, ShapeType::box},
                                                                 {ShapeType::box, ShapeType::box}}};

/// Moves Tb along its offset from Ta so that the shapes are `gap` [m] apart
/// by the projections' distance (bisection on the scale of the offset):
/// near-contact poses, where a bound that is too large shows.
void place_near_contact(const CollisionShape& a, const Eigen::Isometry3d& Ta, const CollisionShape& b,
                        Eigen::Isometry3d& Tb, double gap) {
  const Eigen::Vector3d dir = (Tb.translation() - Ta.translation()).normalized();
  double lo = 0.0, hi = 4.0;  // 4 m: beyond any pair of these shapes
  for (int k = 0; k < 60; ++k) {
    const double mid = (lo + hi) / 2.0;
    Tb.translation() = Ta.translation() + mid * dir;
    if (alternating_projection_distance(a, Ta, b, Tb, 400) < gap)
      lo = mid;
    else
      hi = mid;
  }
  Tb.translation() = Ta.translation() + hi * dir;
}

}  // namespace

TEST_CASE("separation_lower_bound never exceeds the true distance, for every pair of shape types",
          "[collision][separation_bound]") {
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> chance(0.0, 1.0), offset(0.0, 1.5);
  for (const auto& [ta, tb] : kCombinations) {
    int separated = 0, overlapping = 0;
    double worst_excess = -std::numeric_limits<double>::infinity();  // max of bound − upper
    double worst_gjk_over = 0.0;                                      // FCL above the projections
    double tightest_gap = std::numeric_limits<double>::infinity();   // min of upper − bound (separated)
    int gjk_over_1mm = 0;  // poses where FCL is above the projections' distance by more than 1 mm
    for (int trial = 0; trial < 1000; ++trial) {
      const CollisionShape a = random_shape(ta, rng), b = random_shape(tb, rng);
      Eigen::Isometry3d Ta = Eigen::Isometry3d::Identity(), Tb = Eigen::Isometry3d::Identity();
      Ta.linear() = random_rotation(rng);
      Ta.translation() = random_point(rng);
      const double mode = chance(rng);
      if (mode < 0.15) {
        Tb.linear() = Ta.linear();  // aligned: face to face, axis parallel, where the bound is tight
      } else if (mode < 0.25) {     // aligned up to a small tilt
        Tb.linear() = Eigen::AngleAxisd(1e-3 * chance(rng), random_direction(rng)).toRotationMatrix() * Ta.linear();
      } else {
        Tb.linear() = random_rotation(rng);
      }
      Eigen::Vector3d dir = random_direction(rng);
      if (mode < 0.25 && chance(rng) < 0.7)  // along one of a's axes (a face normal, a capsule's axis)
        dir = Ta.linear().col(static_cast<int>(chance(rng) * 2.999)) * (chance(rng) < 0.5 ? -1.0 : 1.0);
      Tb.translation() = Ta.translation() + offset(rng) * dir;
      if (chance(rng) < 0.3)
        place_near_contact(a, Ta, b, Tb, std::pow(10.0, std::uniform_real_distribution<double>(-6.0, -1.0)(rng)));

      const double bound = duet::detail::separation_lower_bound(a, Ta, b, Tb);
      const Oracle o = oracle(a, Ta, b, Tb);
      INFO(name(ta) << "–" << name(tb) << " trial " << trial << " bound " << bound << " fcl " << o.fcl
                    << " projections " << o.projections << " collide " << o.collide);
      INFO("a: r " << a.radius << " l " << a.length << " box " << a.box_size.transpose() << " at\n"
                   << Ta.matrix() << "\nb: r " << b.radius << " l " << b.length << " box " << b.box_size.transpose()
                   << " at\n"
                   << Tb.matrix());
      REQUIRE(!std::isnan(bound));
      if (o.collide) {
        ++overlapping;
        CHECK(bound <= 1e-9);
      } else {
        ++separated;
        CHECK(bound <= o.upper() + 1e-9);
        tightest_gap = std::min(tightest_gap, o.upper() - bound);
        if (std::isfinite(o.fcl) && std::isfinite(o.projections))
          worst_gjk_over = std::max(worst_gjk_over, o.fcl - o.projections);
        if (std::isfinite(o.fcl) && o.fcl - o.projections > 1e-3) ++gjk_over_1mm;
      }
      worst_excess = std::max(worst_excess, bound - o.upper());
    }
    std::printf("separation bound %s-%s: %d separated, %d overlapping; max(bound - upper) = %.3e m, "
                "min(upper - bound) separated = %.3e m; FCL above projections by <= %.3e m (by > 1 mm %d times)\n",
                name(ta), name(tb), separated, overlapping, worst_excess, tightest_gap, worst_gjk_over, gjk_over_1mm);
    CHECK(separated > 500);
    CHECK(overlapping > 50);
  }
}

TEST_CASE("separation_lower_bound is the exact distance for two spheres", "[collision][separation_bound]") {
  std::mt19937_64 rng(duet::test::seed() + 1);
  std::uniform_real_distribution<double> radius(0.005, 0.3), offset(1e-3, 1.5);
  double worst = 0.0;
  for (int trial = 0; trial < 5000; ++trial) {
    CollisionShape a{ShapeType::sphere, radius(rng), 0.0, Eigen::Vector3d::Zero()};
    CollisionShape b{ShapeType::sphere, radius(rng), 0.0, Eigen::Vector3d::Zero()};
    Eigen::Isometry3d Ta = Eigen::Isometry3d::Identity(), Tb = Eigen::Isometry3d::Identity();
    Ta.linear() = random_rotation(rng);
    Tb.linear() = random_rotation(rng);
    Ta.translation() = random_point(rng);
    Tb.translation() = Ta.translation() + offset(rng) * random_direction(rng);
    const double exact = (Tb.translation() - Ta.translation()).norm() - a.radius - b.radius;  // signed
    const double bound = duet::detail::separation_lower_bound(a, Ta, b, Tb);
    INFO("trial " << trial << " exact " << exact << " bound " << bound);
    CHECK(std::abs(bound - exact) <= 1e-12);
    worst = std::max(worst, std::abs(bound - exact));
    if (exact > 0.0) {  // and FCL agrees on the exact distance
      const Oracle o = oracle(a, Ta, b, Tb);
      CHECK(std::abs(o.fcl - exact) <= 1e-9);
    }
  }
  std::printf("separation bound sphere-sphere: |bound - exact| <= %.3e m\n", worst);
}

namespace {

/// Whether a shape's bound reads rotation entry (row, col): a sphere reads
/// none, a capsule its axis (column 2), a box all three columns.
bool uses_rotation_entry(const CollisionShape& s, int col) {
  return s.type == ShapeType::box || (s.type == ShapeType::capsule && col == 2);
}

/// Counts the NaN poses (each of the 12 entries of either pose, among the
/// entries the shape NaN'd reads) that give a finite bound.
struct NanCount {
  int used = 0, used_finite = 0;
  std::string used_example;
};

NanCount count_finite_bounds_with_nan(ShapeType ta, ShapeType tb, std::mt19937_64& rng) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  NanCount c;
  for (int trial = 0; trial < 20; ++trial) {
    const CollisionShape a = random_shape(ta, rng), b = random_shape(tb, rng);
    Eigen::Isometry3d Ta = Eigen::Isometry3d::Identity(), Tb = Eigen::Isometry3d::Identity();
    Ta.linear() = random_rotation(rng);
    Tb.linear() = random_rotation(rng);
    Ta.translation() = random_point(rng);
    // Far apart and near: a NaN must not pass as "far", nor as anything finite.
    Tb.translation() = Ta.translation() + (trial % 2 == 0 ? 3.0 : 0.05) * random_direction(rng);
    for (int side = 0; side < 2; ++side)
      for (int entry = 0; entry < 12; ++entry) {  // 9 rotation entries (row-major), 3 translation entries
        Eigen::Isometry3d A = Ta, B = Tb;
        Eigen::Isometry3d& T = side == 0 ? A : B;
        if (entry < 9)
          T.linear()(entry / 3, entry % 3) = nan;
        else
          T.translation()[entry - 9] = nan;
        const double bound = duet::detail::separation_lower_bound(a, A, b, B);
        if (entry < 9 && !uses_rotation_entry(side == 0 ? a : b, entry % 3)) continue;  // compute_distances' to check
        const bool finite = std::isfinite(bound) || bound > 0.0;  // +inf counts as finite here: "free"
        c.used += 1;
        if (!finite) continue;
        c.used_finite += 1;
        std::ostringstream s;
        s << "NaN in " << (side == 0 ? "Ta" : "Tb") << (entry < 9 ? " rotation(" : " translation(")
          << (entry < 9 ? entry / 3 : entry - 9);
        if (entry < 9) s << ", " << entry % 3;
        s << ") gives " << bound << " (trial " << trial << ")";
        c.used_example = s.str();
      }
  }
  return c;
}

/// Both arms' link frames at a random configuration.
void random_link_frames(const duet::test::DualArmRobot& robot, std::mt19937_64& rng, duet::KinematicsData<7>& left,
                        duet::KinematicsData<7>& right) {
  Eigen::Matrix<double, 7, 1> ql, qr;
  duet::detail::random_configuration(robot.arms.left, rng, ql);
  duet::detail::random_configuration(robot.arms.right, rng, qr);
  duet::forward_kinematics(robot.arms.left, left, ql);
  duet::update_link_frames(robot.arms.left, left);
  duet::forward_kinematics(robot.arms.right, right, qr);
  duet::update_link_frames(robot.arms.right, right);
}

}  // namespace

TEST_CASE("separation_lower_bound is non-finite for a NaN in any pose entry the shapes read",
          "[collision][separation_bound]") {
  std::mt19937_64 rng(duet::test::seed() + 2);
  for (const auto& [ta, tb] : kCombinations) {
    const NanCount c = count_finite_bounds_with_nan(ta, tb, rng);
    INFO(name(ta) << "–" << name(tb) << ": " << c.used_finite << " of " << c.used
                  << " NaN poses gave a finite bound, e.g. " << c.used_example);
    CHECK(c.used_finite == 0);
  }
}

// A NaN in an entry a shape ignores (a sphere's rotation) leaves the bound
// finite: compute_distances checks whole poses (the next test case).

TEST_CASE("compute_distances: a NaN pose counts as a collision, never as free", "[collision][separation_bound]") {
  static duet::test::DualArmRobot robot;
  duet::KinematicsData<7> left(robot.arms.left), right(robot.arms.right);
  std::mt19937_64 rng(duet::test::seed() + 4);
  const auto& geometries = robot.model.geometries();
  const auto& pairs = robot.model.pairs();
  auto data = *duet::CollisionData::create(robot.model, 0.05);
  random_link_frames(robot, rng, left, right);
  int free_with_nan = 0, checked = 0;
  std::string example;
  for (std::size_t g = 0; g < geometries.size(); ++g)
    for (int entry = 0; entry < 12; ++entry) {
      duet::place_geometries(robot.model, data, robot.arms, left, right);
      if (entry < 9)
        data.root_T_shape[g].linear()(entry / 3, entry % 3) = std::numeric_limits<double>::quiet_NaN();
      else
        data.root_T_shape[g].translation()[entry - 9] = std::numeric_limits<double>::quiet_NaN();
      CHECK_FALSE(duet::compute_distances(robot.model, data));
      for (std::size_t p = 0; p < pairs.size(); ++p) {
        if (static_cast<std::size_t>(pairs[p].a) != g && static_cast<std::size_t>(pairs[p].b) != g) continue;
        ++checked;
        if (data.pairs[p].collides()) continue;
        ++free_with_nan;
        std::ostringstream s;
        s << robot.model.describe(pairs[p]) << " (" << name(geometries[g].shape.type) << " " << geometries[g].link
          << " with NaN in " << (entry < 9 ? "rotation entry " : "translation entry ")
          << (entry < 9 ? entry : entry - 9) << "): " << duet::to_string(data.pairs[p].status) << ", distance "
          << data.pairs[p].distance;
        example = s.str();
      }
    }
  INFO(free_with_nan << " of " << checked << " pairs with a NaN pose were not counted as colliding, e.g. " << example);
  CHECK(checked > 1000);
  CHECK(free_with_nan == 0);
}

TEST_CASE("compute_distances: far pairs are beyond the influence distance and their distance a lower bound",
          "[collision][separation_bound]") {
  static duet::test::DualArmRobot robot;
  duet::KinematicsData<7> left(robot.arms.left), right(robot.arms.right);
  std::mt19937_64 rng(duet::test::seed() + 3);
  const auto& geometries = robot.model.geometries();
  const auto& pairs = robot.model.pairs();
  std::vector<std::shared_ptr<fcl::CollisionGeometryd>> shapes;
  for (const auto& g : geometries) shapes.push_back(fcl_shape(g.shape));
  int far = 0, near = 0;
  double worst_far_excess = -std::numeric_limits<double>::infinity();
  double worst_near_excess = -std::numeric_limits<double>::infinity();
  for (const double influence : {0.0, 0.02, 0.05, 0.1, 0.3}) {
    auto data = *duet::CollisionData::create(robot.model, influence);
    for (int trial = 0; trial < 60; ++trial) {
      random_link_frames(robot, rng, left, right);
      duet::place_geometries(robot.model, data, robot.arms, left, right);
      (void)duet::compute_distances(robot.model, data);
      for (std::size_t p = 0; p < pairs.size(); ++p) {
        const auto a = static_cast<std::size_t>(pairs[p].a), b = static_cast<std::size_t>(pairs[p].b);
        const auto& pd = data.pairs[p];
        const Oracle o = oracle(geometries[a].shape, data.root_T_shape[a], geometries[b].shape, data.root_T_shape[b]);
        INFO("influence " << influence << " trial " << trial << " pair " << robot.model.describe(pairs[p]) << " status "
                          << duet::to_string(pd.status) << " distance " << pd.distance << " fcl " << o.fcl
                          << " projections " << o.projections << " collide " << o.collide);
        CHECK(!std::isnan(pd.distance));
        if (pd.status == duet::PairStatus::far) {
          ++far;
          CHECK(pd.distance > influence);
          CHECK(pd.distance <= o.upper() + 1e-9);
          CHECK_FALSE(o.collide);
          worst_far_excess = std::max(worst_far_excess, pd.distance - o.upper());
        } else if (pd.status == duet::PairStatus::near) {
          ++near;
          CHECK(pd.distance <= o.upper() + 1e-6);  // exact to rounding: never above the truth
          worst_near_excess = std::max(worst_near_excess, pd.distance - o.upper());
        } else {
          CHECK(pd.distance <= 1e-9);
        }
      }
    }
  }
  std::printf("compute_distances: %d far, %d near pairs; far: max(distance - upper) = %.3e m; "
              "near: max(distance - upper) = %.3e m\n",
              far, near, worst_far_excess, worst_near_excess);
  CHECK(far > 1000);
  CHECK(near > 100);
}
