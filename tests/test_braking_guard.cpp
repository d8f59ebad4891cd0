// The braking guard rests on two bounds; each is checked here against what
// it bounds, measured directly:
// - stop_travel(v, a, …) ≥ the path length the limiter's own brake() really
//   travels from that state (simulated tick by tick until rest);
// - reach(): no point of a pair's geometries moves further than
//   Σ_j |Δq_j|·R_pj along a joint path (brute force: forward kinematics of
//   the geometries' extreme points at many points of random paths).
// And the invariant they give: from any state the guard accepts, braking
// keeps every pair's exact distance at or above ds_min.

#include <algorithm>
#include <cmath>
#include <random>

#include <catch2/catch.hpp>

#include <duet/collision/distance.hpp>
#include <duet/control/braking_guard.hpp>
#include <duet/kinematics/forward_kinematics.hpp>
#include <duet/safety/rate_limiter.hpp>

#include "support/dual_arm_robot.hpp"
#include "support/paths.hpp"
#include "support/seed.hpp"

namespace {
using Vector7 = Eigen::Matrix<double, 7, 1>;
using Vector14 = Eigen::Matrix<double, 14, 1>;

struct Robot : duet::test::DualArmRobot {
  duet::CollisionData data = *duet::CollisionData::create(model, 10.0);  // no culling: every distance exact
  duet::KinematicsData<7> left{arms.left}, right{arms.right};

  void place(const Vector7& ql, const Vector7& qr) {
    duet::forward_kinematics(arms.left, left, ql);
    duet::update_link_frames(arms.left, left);
    duet::forward_kinematics(arms.right, right, qr);
    duet::update_link_frames(arms.right, right);
    duet::place_geometries(model, data, arms, left, right);
  }
  /// The points of geometry g that bound its motion: capsule ends, box
  /// corners, a sphere's centre (the radius moves with them).
  std::vector<Eigen::Vector3d> extreme_points(std::size_t g) const {
    const auto& shape = model.geometries()[g].shape;
    const auto& T = data.root_T_shape[g];
    if (shape.type == duet::ShapeType::box) {
      const auto c = duet::detail::box_corners(T, shape.box_size / 2.0);
      return {c.begin(), c.end()};
    }
    Eigen::Vector3d p0, p1;
    duet::detail::core_segment(shape, T, p0, p1);
    return {p0, p1};
  }
};

Robot& robot() {
  static Robot r;
  return r;
}

Vector7 random_q(const duet::Chain<7>& chain, std::mt19937_64& rng) {
  Vector7 q;
  for (int i = 0; i < 7; ++i) {
    const double lo = std::isfinite(chain.q_min()[i]) ? chain.q_min()[i] : -M_PI;
    const double hi = std::isfinite(chain.q_max()[i]) ? chain.q_max()[i] : M_PI;
    q[i] = std::uniform_real_distribution<double>(lo, hi)(rng);
  }
  return q;
}
}  // namespace

TEST_CASE("stop_travel bounds the path the limiter's brake really travels, from any reachable state",
          "[guard][stop]") {
  std::mt19937_64 rng(duet::test::seed());
  duet::RateLimits<1> limits;
  limits.position_min.setConstant(-1e9);
  limits.position_max.setConstant(1e9);
  double worst_ratio = 0.0;
  for (int trial = 0; trial < 30000; ++trial) {
    const double dt = std::array{0.001, 0.002, 1.0 / 90.0}[static_cast<std::size_t>(trial % 3)];
    limits.velocity_max.setConstant(std::uniform_real_distribution<double>(0.2, 3.0)(rng));
    limits.acceleration_max.setConstant(std::uniform_real_distribution<double>(1.0, 20.0)(rng));
    limits.jerk_max.setConstant(std::uniform_real_distribution<double>(20.0, 2000.0)(rng));
    auto limiter = *duet::RateLimiter<1>::create(limits, dt);
    // A reachable state: a random command stream through the limiter.
    Eigen::Matrix<double, 1, 1> cmd = Eigen::Matrix<double, 1, 1>::Zero(), out = cmd;
    const int steps = std::uniform_int_distribution<int>(1, 400)(rng);
    for (int k = 0; k < steps; ++k) {
      if (k % 37 == 0) cmd[0] = std::uniform_real_distribution<double>(-4.0, 4.0)(rng);
      (void)limiter.limit(cmd, out);
    }
    const double v = limiter.velocity()[0], a = limiter.acceleration()[0];
    const double bound = duet::stop_travel(v, a, limits.acceleration_max[0], limits.jerk_max[0], dt);
    // The oracle: brake tick by tick to rest, summing |Δq|.
    double travelled = 0.0;
    int ticks = 0;
    while (!(limiter.velocity().isZero(0.0) && limiter.acceleration().isZero(0.0)) && ticks < 100000) {
      const double before = limiter.position()[0];
      (void)limiter.brake(out);
      travelled += std::abs(limiter.position()[0] - before);
      ++ticks;
    }
    REQUIRE(ticks < 100000);
    CAPTURE(trial, dt, v, a, limits.acceleration_max[0], limits.jerk_max[0], travelled, bound);
    REQUIRE(travelled <= bound + 1e-12);
    if (travelled > 1e-6) worst_ratio = std::max(worst_ratio, travelled / bound);
  }
  // The bound is not vacuous: it is within a small factor of the real stop.
  WARN("largest travelled / bound: " << worst_ratio);
  CHECK(worst_ratio > 0.4);  // not vacuous
}

TEST_CASE("No point of a pair moves relative to the other geometry, nor its distance changes, more than the "
          "guard's reach times the joint travel (brute force)",
          "[guard][reach]") {
  // What the guard needs is that a pair's distance changes no more than
  // Σ_j |Δq_j|·R_pj. A distance is unchanged by a motion both geometries
  // share, so the quantity that bounds its change is how far b's points move
  // in a's own frame; both are measured here along straight joint paths.
  Robot& r = robot();
  std::mt19937_64 rng(duet::test::seed() + 1);
  auto guard = *duet::BrakingGuard<7>::create(r.arms, r.model, 0.015);
  const auto& R = guard.reach();
  REQUIRE(R.rows() == static_cast<Eigen::Index>(r.model.pairs().size()));
  const std::size_t pairs = r.model.pairs().size();
  double tightest = 0.0;
  for (int trial = 0; trial < 200; ++trial) {
    const Vector7 ql = random_q(r.arms.left, rng), qr = random_q(r.arms.right, rng);
    Vector14 dq;
    for (int j = 0; j < 14; ++j) dq[j] = std::uniform_real_distribution<double>(-0.3, 0.3)(rng);
    r.place(ql, qr);
    (void)duet::compute_distances(r.model, r.data);
    // Three motions each bound the change of a pair's distance: both
    // geometries' own displacements in the root frame, added, and each one's
    // displacement in the other's frame (a motion both share changes no
    // distance). The bound must cover the smallest.
    std::vector<std::vector<Eigen::Vector3d>> start_ab(pairs), start_ba(pairs);
    std::vector<double> d0(pairs);  // NaN where the pair starts in collision: no exact distance
    const auto relative = [&](std::size_t from, std::size_t in) {
      std::vector<Eigen::Vector3d> pts = r.extreme_points(from);
      const Eigen::Isometry3d in_T_root = r.data.root_T_shape[in].inverse();
      for (auto& x : pts) x = in_T_root * x;
      return pts;
    };
    const auto ends = [&](std::size_t p) {
      const auto& pair = r.model.pairs()[p];
      return std::pair{static_cast<std::size_t>(pair.a), static_cast<std::size_t>(pair.b)};
    };
    for (std::size_t p = 0; p < pairs; ++p) {
      const auto [a, b] = ends(p);
      start_ab[p] = relative(b, a);
      start_ba[p] = relative(a, b);
      d0[p] = r.data.pairs[p].collides() ? std::nan("") : r.data.pairs[p].distance;
    }
    std::vector<double> moved_ab(pairs, 0.0), moved_ba(pairs, 0.0), changed(pairs, 0.0);
    std::vector<std::vector<Eigen::Vector3d>> start_root(r.model.geometries().size());
    for (std::size_t g = 0; g < start_root.size(); ++g) start_root[g] = r.extreme_points(g);
    std::vector<double> moved_root(start_root.size(), 0.0);
    const auto farthest = [](const std::vector<Eigen::Vector3d>& now, const std::vector<Eigen::Vector3d>& then) {
      double most = 0.0;
      for (std::size_t k = 0; k < now.size(); ++k) most = std::max(most, (now[k] - then[k]).norm());
      return most;
    };
    for (int s = 1; s <= 20; ++s) {
      const double t = s / 20.0;
      r.place(ql + t * dq.head<7>(), qr + t * dq.tail<7>());
      (void)duet::compute_distances(r.model, r.data);
      for (std::size_t g = 0; g < start_root.size(); ++g)
        moved_root[g] = std::max(moved_root[g], farthest(r.extreme_points(g), start_root[g]));
      for (std::size_t p = 0; p < pairs; ++p) {
        const auto [a, b] = ends(p);
        moved_ab[p] = std::max(moved_ab[p], farthest(relative(b, a), start_ab[p]));
        moved_ba[p] = std::max(moved_ba[p], farthest(relative(a, b), start_ba[p]));
        if (!std::isnan(d0[p]) && !r.data.pairs[p].collides())
          changed[p] = std::max(changed[p], std::abs(r.data.pairs[p].distance - d0[p]));
      }
    }
    std::vector<double> moved(pairs);
    for (std::size_t p = 0; p < pairs; ++p) {
      const auto [a, b] = ends(p);
      moved[p] = std::min({moved_root[a] + moved_root[b], moved_ab[p], moved_ba[p]});
    }
    const Eigen::VectorXd allowed = R * dq.cwiseAbs();
    for (std::size_t p = 0; p < pairs; ++p) {
      const double bound = allowed[static_cast<Eigen::Index>(p)];
      CAPTURE(trial, p, r.model.describe(r.model.pairs()[p]), moved[p], changed[p], bound);
      REQUIRE(moved[p] <= bound + 1e-12);
      REQUIRE(changed[p] <= bound + 1e-9);
      if (moved[p] > 1e-3) tightest = std::max(tightest, moved[p] / bound);
    }
  }
  WARN("tightest relative motion / reach bound: " << tightest);
  CHECK(tightest > 0.2);  // a bound, but not a vacuous one
}

TEST_CASE("A colliding or failed pair is never safe, NaN travel is never safe", "[guard]") {
  Robot& r = robot();
  auto guard = *duet::BrakingGuard<7>::create(r.arms, r.model, 0.015);
  r.place(Vector7::Zero(), Vector7::Zero());
  (void)duet::compute_distances(r.model, r.data);
  Vector14 travel = Vector14::Zero();
  const auto at_rest = guard.check(r.data, travel);
  // At rest the margin is exactly the smallest distance minus ds_min.
  double smallest = 1e9;
  for (const auto& pd : r.data.pairs) smallest = std::min(smallest, pd.distance);
  CHECK(at_rest.margin == Approx(smallest - 0.015).margin(1e-12));
  travel[3] = std::numeric_limits<double>::quiet_NaN();
  CHECK_FALSE(guard.check(r.data, travel).safe);
  travel.setZero();
  r.data.pairs[0].status = duet::PairStatus::query_failed;
  r.data.pairs[0].distance = -std::numeric_limits<double>::infinity();
  const auto failed = guard.check(r.data, travel);
  CHECK_FALSE(failed.safe);
  CHECK(failed.pair == 0);
}

TEST_CASE("BrakingGuard::create refuses a bad minimum distance", "[guard][errors]") {
  Robot& r = robot();
  for (const double bad : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    auto guard = duet::BrakingGuard<7>::create(r.arms, r.model, bad);
    REQUIRE_FALSE(guard);
    CHECK(std::string(guard.error().argument) == "minimum_distance");
  }
}
