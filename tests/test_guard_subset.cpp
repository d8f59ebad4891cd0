// BrakingGuard<N>::check, full and on a subset of pairs, against a
// brute-force oracle written from the requirement (plain loops, no Eigen
// products):
//   margin_p = d_p − Σ_j R(p,j)·travel_j − minimum_distance,
//   d_p = data.pairs[p].distance, or −∞ if the pair collides;
//   verdict.margin = min_p margin_p (NaN counts as −∞), verdict.pair an
//   argmin, safe = margin ≥ 0; failed_pairs() = the pairs with margin_p < 0
//   or NaN, in pair order; the subset check the same over the listed pairs.
// And the property the controller relies on: lowering the travel
// componentwise keeps every safe pair safe, so a check of only the failed
// pairs after lowering it gives the same `safe` as a full check.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <span>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/collision/distance.hpp>
#include <duet/control/braking_guard.hpp>

#include "support/dual_arm_robot.hpp"
#include "support/seed.hpp"

namespace {

using Travel = duet::BrakingGuard<7>::Travel;
constexpr double kInf = std::numeric_limits<double>::infinity();

struct Fixture : duet::test::DualArmRobot {
  duet::CollisionData data = *duet::CollisionData::create(model, 0.1);
};

Fixture& fixture() {
  static Fixture f;
  return f;
}

/// The requirement's margin of pair p, by plain loops.
double oracle_margin(const duet::CollisionData& data, const Eigen::MatrixXd& R, const Travel& travel,
                     double minimum_distance, std::size_t p) {
  const auto& pd = data.pairs[p];
  const double d = (pd.status == duet::PairStatus::in_collision || pd.status == duet::PairStatus::query_failed)
                       ? -kInf
                       : pd.distance;
  double travelled = 0.0;
  for (Eigen::Index j = 0; j < R.cols(); ++j) travelled += R(static_cast<Eigen::Index>(p), j) * travel[j];
  const double m = d - travelled - minimum_distance;
  return std::isnan(m) ? -kInf : m;  // NaN counts as −∞
}

/// Random distances and statuses: mostly clear, some close, and unless
/// `finite_only` some colliding, failed, NaN or infinite.
void randomise(duet::CollisionData& data, std::mt19937_64& rng, bool finite_only = false) {
  std::uniform_real_distribution<double> chance(0.0, 1.0);
  for (auto& pd : data.pairs) {
    const double r = finite_only ? 0.5 * chance(rng) : chance(rng);
    pd.status = duet::PairStatus::near;
    pd.distance = std::uniform_real_distribution<double>(0.0, 0.4)(rng);
    if (r < 0.4)
      pd.status = duet::PairStatus::far, pd.distance = std::uniform_real_distribution<double>(0.1, 1.5)(rng);
    else if (r < 0.5)
      pd.distance = std::uniform_real_distribution<double>(0.0, 0.05)(rng);  // close to ds_min
    else if (r < 0.52)
      pd.status = duet::PairStatus::in_collision, pd.distance = -std::uniform_real_distribution<double>(0.0, 0.01)(rng);
    else if (r < 0.53)  // a colliding pair whose distance field says otherwise: it must still count as −∞
      pd.status = duet::PairStatus::in_collision, pd.distance = 0.5;
    else if (r < 0.54)
      pd.status = duet::PairStatus::query_failed, pd.distance = -kInf;
    else if (r < 0.545)
      pd.status = duet::PairStatus::query_failed, pd.distance = 1.0;  // failed: never free
    else if (r < 0.55)
      pd.distance = std::numeric_limits<double>::quiet_NaN();  // NaN distance on a "near" pair
    else if (r < 0.555)
      pd.status = duet::PairStatus::far, pd.distance = kInf;
  }
}

/// Non-negative travel [rad]: some joints still, some moving a lot.
Travel random_travel(std::mt19937_64& rng, double scale) {
  std::uniform_real_distribution<double> chance(0.0, 1.0);
  Travel t;
  for (int j = 0; j < t.size(); ++j) {
    const double r = chance(rng);
    t[j] = r < 0.2 ? 0.0 : r < 0.9 ? scale * chance(rng) : 10.0 * scale * chance(rng);
  }
  return t;
}

/// The margins that are too close to 0 for rounding to decide (the
/// library's sum runs in another order): such examples are skipped.
bool ambiguous(double m) { return std::isfinite(m) && std::abs(m) < 1e-12; }

/// Checks a verdict against the oracle's margins over `pairs`.
void check_verdict(const duet::GuardVerdict& v, const std::vector<double>& margins, const std::vector<int>& pairs) {
  double min = kInf;
  for (const int p : pairs) min = std::min(min, margins[static_cast<std::size_t>(p)]);
  INFO("oracle min margin " << min << "; verdict margin " << v.margin << " pair " << v.pair << " safe " << v.safe);
  CHECK(v.safe == (min >= 0.0));
  if (std::isinf(min)) {
    CHECK(v.margin == min);
  } else {
    CHECK(std::abs(v.margin - min) <= 1e-12 * std::max(1.0, std::abs(min)));
  }
  if (pairs.empty()) {
    CHECK(v.safe);
    return;
  }
  // Every margin +∞ (pairs at an infinite distance, which compute_distances
  // never reports): the verdict may keep its default pair −1.
  if (min == kInf && v.pair == -1) return;
  // An argmin, and one of the listed pairs.
  REQUIRE(std::find(pairs.begin(), pairs.end(), v.pair) != pairs.end());
  const double at = margins[static_cast<std::size_t>(v.pair)];
  if (std::isinf(min))
    CHECK(at == min);
  else
    CHECK(std::abs(at - min) <= 1e-12 * std::max(1.0, std::abs(min)));
}

}  // namespace

TEST_CASE("BrakingGuard::check and failed_pairs match a brute-force oracle", "[guard][subset]") {
  Fixture& f = fixture();
  std::mt19937_64 rng(duet::test::seed() + 11);
  for (const double ds_min : {0.015, 0.05}) {
    auto guard = *duet::BrakingGuard<7>::create(f.arms, f.model, ds_min);
    const Eigen::MatrixXd& R = guard.reach();
    const std::size_t P = f.model.pairs().size();
    REQUIRE(static_cast<std::size_t>(R.rows()) == P);
    REQUIRE(R.cols() == 14);
    for (Eigen::Index p = 0; p < R.rows(); ++p)
      for (Eigen::Index j = 0; j < R.cols(); ++j) REQUIRE(R(p, j) >= 0.0);  // what monotonicity rests on
    int unsafe = 0, safe = 0, skipped = 0;
    std::vector<int> all(P);
    for (std::size_t p = 0; p < P; ++p) all[p] = static_cast<int>(p);
    for (int trial = 0; trial < 3000; ++trial) {
      randomise(f.data, rng, trial % 4 == 1);  // finite margins only: the minimum is a number
      // Few failures or many: clear every pair now and then.
      if (trial % 4 == 0)
        for (auto& pd : f.data.pairs)
          pd.status = duet::PairStatus::near, pd.distance = std::uniform_real_distribution<double>(0.3, 0.8)(rng);
      const Travel travel = random_travel(rng, std::array{0.0, 0.001, 0.01, 0.05}[static_cast<std::size_t>(trial % 4)]);
      std::vector<double> margins(P);
      bool skip = false;
      for (std::size_t p = 0; p < P; ++p) {
        margins[p] = oracle_margin(f.data, R, travel, ds_min, p);
        skip = skip || ambiguous(margins[p]);
      }
      if (skip) {
        ++skipped;
        continue;
      }
      INFO("ds_min " << ds_min << " trial " << trial);
      const duet::GuardVerdict v = guard.check(f.data, travel);
      check_verdict(v, margins, all);
      (v.safe ? safe : unsafe) += 1;

      std::vector<int> expected_failed;
      for (std::size_t p = 0; p < P; ++p)
        if (!(margins[p] >= 0.0)) expected_failed.push_back(static_cast<int>(p));
      const auto failed = guard.failed_pairs();
      CHECK(std::vector<int>(failed.begin(), failed.end()) == expected_failed);

      // Subsets: random ones, the failed ones, the passing ones, one pair, none.
      for (int s = 0; s < 4; ++s) {
        std::vector<int> subset;
        const double keep = std::uniform_real_distribution<double>(0.0, 1.0)(rng);
        for (std::size_t p = 0; p < P; ++p)
          if (std::uniform_real_distribution<double>(0.0, 1.0)(rng) < keep) subset.push_back(static_cast<int>(p));
        if (s == 1) std::shuffle(subset.begin(), subset.end(), rng);  // any order
        if (s == 2) subset = {static_cast<int>(std::uniform_int_distribution<std::size_t>(0, P - 1)(rng))};
        if (s == 3) subset.clear();
        INFO("subset " << s << " of " << subset.size() << " pairs");
        check_verdict(guard.check(f.data, travel, subset), margins, subset);
      }
      check_verdict(guard.check(f.data, travel, expected_failed), margins, expected_failed);
      std::vector<int> passing;
      for (std::size_t p = 0; p < P; ++p)
        if (margins[p] >= 0.0) passing.push_back(static_cast<int>(p));
      CHECK(guard.check(f.data, travel, passing).safe);
      // The subset check leaves the last full check's failed pairs alone.
      const auto after = guard.failed_pairs();
      CHECK(std::vector<int>(after.begin(), after.end()) == expected_failed);
    }
    std::printf("guard oracle (ds_min %.3f): %d safe, %d unsafe verdicts, %d skipped as ambiguous\n", ds_min, safe,
                unsafe, skipped);
    CHECK(safe > 300);
    CHECK(unsafe > 300);
  }
}

TEST_CASE("BrakingGuard: lowering the travel keeps safe pairs safe, so checking only failed_pairs() suffices",
          "[guard][subset]") {
  Fixture& f = fixture();
  std::mt19937_64 rng(duet::test::seed() + 12);
  const double ds_min = 0.015;
  auto guard = *duet::BrakingGuard<7>::create(f.arms, f.model, ds_min);
  const Eigen::MatrixXd& R = guard.reach();
  const std::size_t P = f.model.pairs().size();
  std::uniform_real_distribution<double> chance(0.0, 1.0);
  int became_safe = 0, stayed_unsafe = 0, compared = 0;
  for (int trial = 0; trial < 1000; ++trial) {
    randomise(f.data, rng, trial % 4 == 1);
    if (trial % 2 == 0)  // only a few pairs close: the controller's usual case
      for (auto& pd : f.data.pairs)
        if (chance(rng) < 0.9) pd.status = duet::PairStatus::far, pd.distance = 0.2 + chance(rng);
    const Travel travel = random_travel(rng, std::array{0.001, 0.01, 0.05}[static_cast<std::size_t>(trial % 3)]);
    (void)guard.check(f.data, travel);
    const auto span = guard.failed_pairs();
    const std::vector<int> failed(span.begin(), span.end());

    // Lower the travel a few times, as the controller does when it scales
    // the command down: each time componentwise ≤ the one of the full check.
    Travel lowered = travel;
    for (int step = 0; step < 4; ++step) {
      for (int j = 0; j < lowered.size(); ++j) {
        const double r = chance(rng);
        lowered[j] = r < 0.3 ? lowered[j] : r < 0.4 ? 0.0 : lowered[j] * chance(rng);
      }
      bool skip = false;
      std::vector<double> margins(P);
      for (std::size_t p = 0; p < P; ++p) {
        margins[p] = oracle_margin(f.data, R, lowered, ds_min, p);
        skip = skip || ambiguous(margins[p]);
      }
      if (skip) continue;
      INFO("trial " << trial << " step " << step);
      // Every pair the full check passed still passes (oracle and guard).
      for (std::size_t p = 0; p < P; ++p)
        if (std::find(failed.begin(), failed.end(), static_cast<int>(p)) == failed.end()) {
          INFO("pair " << p << " margin " << margins[p]);
          CHECK(margins[p] >= 0.0);
        }
      const duet::GuardVerdict subset = guard.check(f.data, lowered, failed);
      check_verdict(subset, margins, failed);
      // The controller's shortcut: the subset's `safe` is the full check's.
      duet::BrakingGuard<7> other = guard;  // a full check rewrites failed_pairs(): on a copy
      const duet::GuardVerdict full = other.check(f.data, lowered);
      CHECK(subset.safe == full.safe);
      ++compared;
      if (!failed.empty()) (subset.safe ? became_safe : stayed_unsafe) += 1;
    }
  }
  std::printf("guard monotonicity: %d lowered travels compared; from an unsafe full check %d became safe, %d stayed unsafe\n", compared,
              became_safe, stayed_unsafe);
  CHECK(became_safe > 100);
  CHECK(stayed_unsafe > 100);
}

TEST_CASE("BrakingGuard: margins at exactly zero and just below", "[guard][subset]") {
  Fixture& f = fixture();
  const double ds_min = 0.015;
  auto guard = *duet::BrakingGuard<7>::create(f.arms, f.model, ds_min);
  const Travel still = Travel::Zero();
  for (auto& pd : f.data.pairs) pd.status = duet::PairStatus::far, pd.distance = 1.0;
  const int p = static_cast<int>(f.model.pairs().size() / 2);
  f.data.pairs[static_cast<std::size_t>(p)].status = duet::PairStatus::near;
  f.data.pairs[static_cast<std::size_t>(p)].distance = ds_min;  // margin exactly 0: safe
  auto v = guard.check(f.data, still);
  CHECK(v.safe);
  CHECK(v.margin == 0.0);
  CHECK(v.pair == p);
  CHECK(guard.failed_pairs().empty());
  f.data.pairs[static_cast<std::size_t>(p)].distance = std::nextafter(ds_min, 0.0);  // just below: unsafe
  v = guard.check(f.data, still);
  CHECK_FALSE(v.safe);
  CHECK(v.pair == p);
  REQUIRE(guard.failed_pairs().size() == 1);
  CHECK(guard.failed_pairs()[0] == p);
  const std::vector<int> one{p};
  CHECK_FALSE(guard.check(f.data, still, one).safe);
  // A NaN distance counts as −∞, in both checks.
  f.data.pairs[static_cast<std::size_t>(p)].distance = std::numeric_limits<double>::quiet_NaN();
  v = guard.check(f.data, still);
  CHECK_FALSE(v.safe);
  CHECK(v.margin == -kInf);
  CHECK(v.pair == p);
  v = guard.check(f.data, still, one);
  CHECK_FALSE(v.safe);
  CHECK(v.margin == -kInf);
  CHECK(v.pair == p);
}
