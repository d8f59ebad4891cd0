// TimestampBuffer against a sorted-vector reference on seeded random insert
// orders (with stamps from the future); interpolation against closed forms;
// the rules for equal stamps, bad samples, clock jumps, gaps and the ends,
// also at the ends of the clock's range; config validation.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <random>
#include <string_view>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/time/clock.hpp>
#include <duet/time/timestamp_buffer.hpp>

#include "support/seed.hpp"
#include "support/test_clocks.hpp"

namespace {

using namespace std::chrono_literals;
using Clock = duet::TestClock;
using Buffer = duet::TimestampBuffer<double, 64, Clock>;

Clock::time_point at_ms(double ms) {
  return Clock::time_point(std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double, std::milli>(ms)));
}

}  // namespace

TEST_CASE("Random insert orders match a sorted reference", "[time][buffer]") {
  std::mt19937_64 rng(duet::test::seed());
  for (int trial = 0; trial < 300; ++trial) {
    CAPTURE(trial);
    Buffer::Config config;
    config.reorder_window = 30ms;
    config.max_gap = 1s;
    config.max_stamp_ahead = 10ms;
    auto created = Buffer::create(config);
    REQUIRE(created);
    Buffer buffer = *created;
    std::map<Clock::time_point, double> reference;  // what the buffer must hold
    double clock_ms = 0;
    for (int k = 0; k < 200; ++k) {
      clock_ms += std::uniform_real_distribution<double>(0.0, 4.0)(rng);
      // Mostly in order, some late by up to 40 ms (a few past the window), some repeats.
      double stamp_ms = clock_ms - (std::uniform_real_distribution<double>(0, 1)(rng) < 0.3
                                        ? std::uniform_real_distribution<double>(0, 40)(rng) : 0.0);
      if (!reference.empty() && std::uniform_real_distribution<double>(0, 1)(rng) < 0.05)
        stamp_ms = std::chrono::duration<double, std::milli>(std::prev(reference.end())->first.time_since_epoch()).count();
      if (std::uniform_real_distribution<double>(0, 1)(rng) < 0.05)  // a clock ahead, some past the tolerance
        stamp_ms = clock_ms + std::uniform_real_distribution<double>(0, 20)(rng);
      if (std::uniform_real_distribution<double>(0, 1)(rng) < 0.01) stamp_ms = clock_ms + 60'000;  // 60 s ahead
      const auto stamp = at_ms(stamp_ms);
      const auto received = at_ms(clock_ms);
      const double value = std::uniform_real_distribution<double>(-10, 10)(rng);
      const auto status = buffer.insert(stamp, value, received);

      // The reference decision, from the rules alone.
      duet::InsertStatus expected;
      if (stamp - received > config.max_stamp_ahead) expected = duet::InsertStatus::rejected_stamp_ahead;
      else if (reference.empty() || stamp > std::prev(reference.end())->first) expected = duet::InsertStatus::appended;
      else if (std::prev(reference.end())->first - stamp > config.reorder_window) expected = duet::InsertStatus::rejected_clock_jump;
      else if (reference.contains(stamp)) expected = duet::InsertStatus::replaced;
      else if (reference.size() == 64 && stamp < reference.begin()->first) expected = duet::InsertStatus::rejected_too_old;
      else expected = duet::InsertStatus::reordered;
      REQUIRE(status == expected);
      // No lock-out: an honest sample up to 20 ms late (window 30 ms − tolerance 10 ms) always enters.
      if (stamp <= received && received - stamp <= 20ms) CHECK(duet::accepted(status));
      if (duet::accepted(status)) {
        reference[stamp] = value;
        if (reference.size() > 64) reference.erase(reference.begin());
      }
      REQUIRE(buffer.size() == reference.size());
    }
    std::size_t i = 0;
    for (const auto& [stamp, value] : reference) {
      CHECK(buffer.stamp(i) == stamp);
      CHECK(buffer.value(i) == value);
      ++i;
    }
    // Lookups against linear interpolation of the reference.
    for (int q = 0; q < 200; ++q) {
      const double lo = std::chrono::duration<double, std::milli>(reference.begin()->first.time_since_epoch()).count();
      const double hi = std::chrono::duration<double, std::milli>(std::prev(reference.end())->first.time_since_epoch()).count();
      const auto t = at_ms(std::uniform_real_distribution<double>(lo - 5, hi + 5)(rng));
      const auto found = buffer.lookup(t);
      if (t < reference.begin()->first) { CHECK(found.status == duet::LookupStatus::too_old); continue; }
      if (t > std::prev(reference.end())->first) { CHECK(found.status == duet::LookupStatus::too_new); continue; }
      const auto after = reference.lower_bound(t);
      if (after->first == t) {
        CHECK(found.status == duet::LookupStatus::exact);
        CHECK(found.value == after->second);
        continue;
      }
      const auto before = std::prev(after);
      const double s = std::chrono::duration<double>(t - before->first) / std::chrono::duration<double>(after->first - before->first);
      REQUIRE(found.status == duet::LookupStatus::interpolated);
      CHECK(found.value == Approx(before->second + s * (after->second - before->second)).margin(1e-12));
      CHECK(found.age == t - before->first);
    }
  }
}

TEST_CASE("Lookups at the ends and across gaps never extrapolate", "[time][buffer]") {
  Buffer buffer;
  CHECK(buffer.lookup(at_ms(1)).status == duet::LookupStatus::empty);
  REQUIRE(buffer.insert(at_ms(10), 1.0, at_ms(10)) == duet::InsertStatus::appended);
  REQUIRE(buffer.insert(at_ms(20), 3.0, at_ms(20)) == duet::InsertStatus::appended);
  REQUIRE(buffer.insert(at_ms(500), 5.0, at_ms(500)) == duet::InsertStatus::appended);  // 480 ms gap
  CHECK(buffer.lookup(at_ms(9.99)).status == duet::LookupStatus::too_old);
  const auto late = buffer.lookup(at_ms(530));
  CHECK(late.status == duet::LookupStatus::too_new);
  CHECK(late.age == at_ms(30) - at_ms(0));
  CHECK(buffer.lookup(at_ms(15)).value == Approx(2.0));
  CHECK(buffer.lookup(at_ms(200)).status == duet::LookupStatus::gap_too_large);
  CHECK(buffer.lookup(at_ms(500)).status == duet::LookupStatus::exact);
}

TEST_CASE("Equal stamps replace, bad samples and clock jumps change nothing", "[time][buffer]") {
  Buffer buffer;
  REQUIRE(buffer.insert(at_ms(10), 1.0, at_ms(10)) == duet::InsertStatus::appended);
  REQUIRE(buffer.insert(at_ms(20), 2.0, at_ms(20)) == duet::InsertStatus::appended);
  CHECK(buffer.insert(at_ms(10), 7.0, at_ms(10)) == duet::InsertStatus::replaced);
  CHECK(buffer.lookup(at_ms(10)).value == 7.0);
  CHECK(buffer.insert(at_ms(30), std::numeric_limits<double>::quiet_NaN(), at_ms(30)) == duet::InsertStatus::rejected_invalid);
  CHECK(buffer.insert(at_ms(30), std::numeric_limits<double>::infinity(), at_ms(30)) == duet::InsertStatus::rejected_invalid);
  CHECK(buffer.insert(at_ms(-100), 1.0, at_ms(-100)) == duet::InsertStatus::rejected_clock_jump);  // 120 ms back
  CHECK(buffer.size() == 2);
  CHECK(buffer.newest_stamp() == at_ms(20));
}

TEST_CASE("Rotations are interpolated by slerp and only unit quaternions enter", "[time][buffer]") {
  duet::TimestampBuffer<Eigen::Quaterniond, 8, Clock> rotations;
  const Eigen::Vector3d axis = Eigen::Vector3d(1, -2, 0.5).normalized();
  REQUIRE(duet::accepted(rotations.insert(at_ms(0), Eigen::Quaterniond(Eigen::AngleAxisd(0.2, axis)), at_ms(0))));
  REQUIRE(duet::accepted(rotations.insert(at_ms(10), Eigen::Quaterniond(Eigen::AngleAxisd(1.4, axis)), at_ms(10))));
  for (double ms : {1.0, 2.5, 5.0, 9.0}) {
    const auto found = rotations.lookup(at_ms(ms));
    REQUIRE(found.status == duet::LookupStatus::interpolated);
    // About a fixed axis, slerp turns the angle linearly.
    const Eigen::Quaterniond expected(Eigen::AngleAxisd(0.2 + (1.4 - 0.2) * ms / 10.0, axis));
    CHECK(found.value.angularDistance(expected) < 1e-12);
  }
  CHECK(rotations.insert(at_ms(20), Eigen::Quaterniond(1.0, 0.1, 0.0, 0.0), at_ms(20)) == duet::InsertStatus::rejected_invalid);
  CHECK(rotations.insert(at_ms(20), Eigen::Quaterniond(std::nan(""), 0, 0, 0), at_ms(20)) == duet::InsertStatus::rejected_invalid);

  duet::TimestampBuffer<Eigen::Isometry3d, 8, Clock> poses;
  Eigen::Isometry3d a = Eigen::Isometry3d::Identity(), b = Eigen::Isometry3d::Identity();
  b.translation() << 1.0, 2.0, -1.0;
  b.linear() = Eigen::AngleAxisd(0.8, axis).toRotationMatrix();
  REQUIRE(duet::accepted(poses.insert(at_ms(0), a, at_ms(0))));
  REQUIRE(duet::accepted(poses.insert(at_ms(4), b, at_ms(4))));
  const auto mid = poses.lookup(at_ms(1));
  REQUIRE(mid.found());
  CHECK(mid.value.translation().isApprox(Eigen::Vector3d(0.25, 0.5, -0.25), 1e-12));
  CHECK(Eigen::AngleAxisd(mid.value.linear()).angle() == Approx(0.2));
  Eigen::Isometry3d sheared = b;
  sheared.linear()(0, 1) += 0.01;
  CHECK(poses.insert(at_ms(8), sheared, at_ms(8)) == duet::InsertStatus::rejected_invalid);

  duet::TimestampBuffer<Eigen::Matrix<double, 7, 1>, 16, Clock> joints;
  Eigen::Matrix<double, 7, 1> q0 = Eigen::Matrix<double, 7, 1>::Zero(), q1 = Eigen::Matrix<double, 7, 1>::LinSpaced(1, 7);
  REQUIRE(duet::accepted(joints.insert(at_ms(0), q0, at_ms(0))));
  REQUIRE(duet::accepted(joints.insert(at_ms(2), q1, at_ms(2))));
  CHECK(joints.lookup(at_ms(0.5)).value.isApprox(0.25 * q1));
  q1[3] = std::nan("");
  CHECK(joints.insert(at_ms(4), q1, at_ms(4)) == duet::InsertStatus::rejected_invalid);
}

TEST_CASE("A remote clock offset maps PTP stamps to local time", "[time][clock]") {
  using Offset = duet::ClockOffset<Clock>;
  Clock::set(at_ms(1000));
  const auto remote_now = std::chrono::nanoseconds(std::chrono::seconds(1'700'000'000));
  const Offset offset = Offset::measure(remote_now, Clock::now());
  CHECK(offset.to_local(remote_now) == at_ms(1000));
  CHECK(offset.to_local(remote_now - std::chrono::milliseconds(3)) == at_ms(997));
  Clock::advance(5ms);
  CHECK(Clock::now() == at_ms(1005));
}

TEST_CASE("A stamp from the future is refused and locks out nothing", "[time][buffer]") {
  Buffer buffer;  // tolerance 10 ms, reorder window 50 ms
  REQUIRE(buffer.insert(at_ms(1000), 1.0, at_ms(1000)) == duet::InsertStatus::appended);
  CHECK(buffer.insert(at_ms(61'000), 2.0, at_ms(1001)) == duet::InsertStatus::rejected_stamp_ahead);  // 60 s ahead
  CHECK(buffer.insert(at_ms(1002), 3.0, at_ms(1002)) == duet::InsertStatus::appended);  // honest ones enter
  CHECK(buffer.insert(at_ms(1013), 4.0, at_ms(1003)) == duet::InsertStatus::appended);  // 10 ms ahead: tolerated
  CHECK(buffer.insert(at_ms(1004), 5.0, at_ms(1004)) == duet::InsertStatus::reordered);  // and does not lock out
  CHECK(buffer.size() == 4);
}

TEST_CASE("Stamps at the ends of the clock's range: no overflow, no extrapolation", "[time][buffer]") {
  using TP = Clock::time_point;
  const TP lo = TP::min() + 1s, hi = TP::max() - 1s;  // ~292 years apart
  Buffer buffer;
  REQUIRE(buffer.insert(lo, 0.0, lo) == duet::InsertStatus::appended);
  REQUIRE(buffer.insert(hi, 1.0, hi) == duet::InsertStatus::appended);
  for (TP t : {TP(0s), lo + 1s, hi - 1s, TP(-1s)}) {
    const auto r = buffer.lookup(t);
    CHECK(r.status == duet::LookupStatus::gap_too_large);
    CHECK(r.age > 0s);  // saturated or exact, never wrapped negative
  }
  CHECK(buffer.lookup(TP::max()).status == duet::LookupStatus::too_new);
  CHECK(buffer.lookup(TP::max()).age == 1s);
  CHECK(buffer.lookup(TP::min()).status == duet::LookupStatus::too_old);
  // Going back ~292 years is a clock jump, not a reorder.
  duet::TimestampBuffer<double, 8, Clock> jumps;
  REQUIRE(jumps.insert(hi, 1.0, hi) == duet::InsertStatus::appended);
  CHECK(jumps.insert(lo, 0.0, hi) == duet::InsertStatus::rejected_clock_jump);
  CHECK(jumps.size() == 1);
  // A lookup far from both neighbours with a max_gap that allows it: see
  // "limits that could saturate are refused" below (max_gap < duration::max() / 4).
}

TEST_CASE("TimestampBuffer::create refuses bad configs", "[time][buffer][config]") {
  CHECK(Buffer::create(Buffer::Config{}).has_value());
  const auto refused = [](Buffer::Config c, const char* field) {
    const auto b = Buffer::create(c);
    REQUIRE_FALSE(b.has_value());
    CHECK(std::string_view(b.error().argument) == field);
  };
  Buffer::Config c;
  c.max_gap = 0ms;
  refused(c, "max_gap");
  c = {};
  c.reorder_window = -1ms;
  refused(c, "reorder_window");
  c = {};
  c.max_stamp_ahead = -1ms;
  refused(c, "max_stamp_ahead");
  c = {};
  c.max_stamp_ahead = c.reorder_window + 1ms;  // an accepted early sample would lock out honest ones
  refused(c, "max_stamp_ahead");
}

TEST_CASE("Time differences saturate instead of overflowing", "[time][clock]") {
  using TP = Clock::time_point;
  using D = Clock::duration;
  CHECK(duet::saturating_difference(TP::max(), TP::min()) == D::max());
  CHECK(duet::saturating_difference(TP::min(), TP::max()) == D::min());
  CHECK(duet::saturating_difference(TP::max(), TP(-1ns)) == D::max());
  CHECK(duet::saturating_difference(TP::min(), TP(1ns)) == D::min());
  CHECK(duet::saturating_difference(TP(5ms), TP(-3ms)) == 8ms);  // exact where it fits
  CHECK(duet::saturating_difference(TP::max(), TP(0ns)) == D::max());
  CHECK_FALSE(duet::within(TP::min(), TP::max(), 100ms));  // 292 years apart: not within
  CHECK_FALSE(duet::within(TP(1s), TP(0s), 100ms));        // backwards: never within
  CHECK(duet::within(TP(0s), TP(100ms), 100ms));
  CHECK_FALSE(duet::within(TP(0s), TP(100ms + 1ns), 100ms));
  // A floating-point clock: NaN and infinite durations are neither positive nor non-negative.
  using Seconds = std::chrono::duration<double>;
  CHECK(duet::positive_duration(Seconds(0.1)));
  CHECK_FALSE(duet::positive_duration(Seconds(0.0)));
  CHECK(duet::non_negative_duration(Seconds(0.0)));
  CHECK_FALSE(duet::positive_duration(Seconds(std::nan(""))));
  CHECK_FALSE(duet::non_negative_duration(Seconds(std::nan(""))));
  CHECK_FALSE(duet::positive_duration(Seconds(std::numeric_limits<double>::infinity())));
}

// ---------------------------------------------------------------------------
// Regressions from the hostile review (review_fsm.md D3, D4, D7, D9, D10).
// ---------------------------------------------------------------------------

namespace {
using duet::test::SecondsClock;
using duet::test::CoarseClock;
__extension__ typedef __int128 i128;
}  // namespace

TEST_CASE("A non-finite stamp is refused at insert and at lookup, and locks nothing out", "[time][buffer]") {
  using TP = SecondsClock::time_point;
  using D = SecondsClock::duration;
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()}) {
    CAPTURE(bad);
    duet::TimestampBuffer<double, 8, SecondsClock> buffer;
    CHECK(buffer.insert(TP(D(bad)), 0.0, TP(D(1.0))) == duet::InsertStatus::rejected_stamp_not_finite);
    CHECK(buffer.insert(TP(D(1.0)), 0.0, TP(D(bad))) == duet::InsertStatus::rejected_stamp_not_finite);
    CHECK(buffer.lookup(TP(D(bad))).status == duet::LookupStatus::not_finite);  // empty or not
    CHECK(buffer.empty());
    int rejected = 0;
    for (int i = 1; i <= 1000; ++i) {
      const TP t(D(1.0 + i * 0.01));
      rejected += !duet::accepted(buffer.insert(t, 1.0, t));
    }
    CHECK(rejected == 0);
    CHECK(buffer.lookup(TP(D(bad))).status == duet::LookupStatus::not_finite);
    CHECK(buffer.lookup(TP(D(10.995))).found());
  }
}

TEST_CASE("ClockOffset saturates instead of overflowing", "[time][clock]") {
  using Offset = duet::ClockOffset<Clock>;
  using TP = Clock::time_point;
  const i128 lo = std::numeric_limits<std::int64_t>::min(), hi = std::numeric_limits<std::int64_t>::max();
  const auto clamp = [&](i128 v) { return static_cast<std::int64_t>(std::clamp(v, lo, hi)); };
  CHECK(Offset{1ns}.to_local(std::chrono::nanoseconds::min()) == TP::min());
  CHECK(Offset{-1ns}.to_local(std::chrono::nanoseconds::max()) == TP::max());
  const duet::ClockOffset<Clock, std::chrono::microseconds> micro{0ns};
  CHECK(micro.to_local(std::chrono::microseconds(std::numeric_limits<std::int64_t>::max() / 100)) == TP::max());
  CHECK(micro.to_local(std::chrono::microseconds(-std::numeric_limits<std::int64_t>::max() / 100)) == TP::min());
  CHECK(micro.to_local(std::chrono::microseconds(5)) == TP(5us));
  CHECK(Offset::measure(std::chrono::nanoseconds::max(), TP(-1ns)).remote_minus_local == std::chrono::nanoseconds::max());
  CHECK(Offset::measure(std::chrono::nanoseconds::min(), TP(1ns)).remote_minus_local == std::chrono::nanoseconds::min());
  const duet::ClockOffset<Clock, std::chrono::duration<double>> seconds{0ns};
  CHECK(seconds.to_local(std::chrono::duration<double>(1e300)) == TP::max());
  CHECK(seconds.to_local(std::chrono::duration<double>(-1e300)) == TP::min());
  CHECK(seconds.to_local(std::chrono::duration<double>(std::nan(""))) == TP::min());  // unknown: reads as stale
  CHECK(seconds.to_local(std::chrono::duration<double>(1.5)) == TP(1500ms));
  // Random stamps and offsets near the ends: the exact result, clamped to the clock's range.
  std::mt19937_64 rng(duet::test::seed());
  for (int k = 0; k < 100000; ++k) {
    const auto a = static_cast<std::int64_t>(rng()), b = static_cast<std::int64_t>(rng() >> (rng() % 64));
    const std::int64_t offset = k % 2 ? b : -b;
    CHECK(Offset{std::chrono::nanoseconds(offset)}.to_local(std::chrono::nanoseconds(a)).time_since_epoch().count() ==
          clamp(i128(a) - offset));
    CHECK(Offset::measure(std::chrono::nanoseconds(a), TP(std::chrono::nanoseconds(offset))).remote_minus_local.count() ==
          clamp(i128(a) - offset));
    const auto us = static_cast<std::int64_t>(rng()) >> (rng() % 20);
    CHECK(micro.to_local(std::chrono::microseconds(us)).time_since_epoch().count() == clamp(i128(us) * 1000));
  }
}

TEST_CASE("TimestampBuffer: limits that could saturate are refused, far-apart stamps interpolate exactly",
          "[time][buffer][config]") {
  for (auto big : {Clock::duration::max(), Clock::duration::max() / 4}) {
    Buffer::Config c;
    c.max_gap = big;
    CHECK_FALSE(Buffer::create(c).has_value());
  }
  // Stamps ~146 years apart (the largest gap create() admits is below duration::max() / 4).
  using TP = Clock::time_point;
  Buffer::Config wide;
  wide.max_gap = Clock::duration::max() / 4 - Clock::duration(1);
  auto open = Buffer::create(wide);
  REQUIRE(open);
  const TP lo = TP(-(Clock::duration::max() / 8)), hi = TP(Clock::duration::max() / 8);
  REQUIRE(open->insert(lo, 0.0, lo) == duet::InsertStatus::appended);
  REQUIRE(open->insert(hi, 1.0, hi) == duet::InsertStatus::appended);
  const auto mid = open->lookup(TP(0s));
  REQUIRE(mid.found());
  CHECK(mid.value == Approx(0.5).margin(1e-12));
  // time_point::min() and max(): a gap whatever the limit.
  duet::TimestampBuffer<double, 4, Clock> ends;
  REQUIRE(duet::accepted(ends.insert(TP::min(), 0.0, TP::min())));
  REQUIRE(duet::accepted(ends.insert(TP::max(), 1.0, TP::max())));
  CHECK(ends.lookup(TP(0s)).status == duet::LookupStatus::gap_too_large);
  duet::TimestampBuffer<double, 4, CoarseClock> coarse;
  CHECK(coarse.config().max_gap > CoarseClock::duration::zero());
  CHECK(duet::TimestampBuffer<double, 4, CoarseClock>::create(coarse.config()).has_value());
}

TEST_CASE("Interpolated poses and rotations between valid samples are valid", "[time][buffer]") {
  std::mt19937_64 rng(duet::test::seed());
  std::uniform_real_distribution<double> u(-1, 1);
  int tried = 0, invalid_poses = 0, invalid_rotations = 0;
  for (int k = 0; k < 20000; ++k) {
    Eigen::Isometry3d a = Eigen::Isometry3d::Identity(), c = Eigen::Isometry3d::Identity();
    a.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    c.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    a.linear() *= 1.0 + 4.9e-7 * (k % 2 ? 1 : -1);  // still within validate_pose's tolerance
    c.linear() *= 1.0 + 4.9e-7 * (k % 3 ? 1 : -1);
    a.translation() << u(rng), u(rng), u(rng);
    if (!duet::validate_pose(a, "a") || !duet::validate_pose(c, "c")) continue;
    duet::TimestampBuffer<Eigen::Isometry3d, 4, Clock> poses;
    REQUIRE(duet::accepted(poses.insert(at_ms(0), a, at_ms(0))));
    REQUIRE(duet::accepted(poses.insert(at_ms(10), c, at_ms(10))));
    const auto found = poses.lookup(Clock::time_point(std::chrono::nanoseconds(1 + k % 9'999'999)));
    REQUIRE(found.found());
    ++tried;
    invalid_poses += !duet::validate_pose(found.value, "interpolated").has_value();
    duet::TimestampBuffer<Eigen::Quaterniond, 4, Clock> rotations;
    Eigen::Quaterniond qa = Eigen::Quaterniond(a.linear()).normalized(), qc = Eigen::Quaterniond(c.linear()).normalized();
    qa.coeffs() *= 1.0 + 4.9e-7;  // unit within the buffer's tolerance (|q|² − 1 < 2e-6)
    qc.coeffs() *= 1.0 - 4.9e-7;
    REQUIRE(duet::accepted(rotations.insert(at_ms(0), qa, at_ms(0))));
    REQUIRE(duet::accepted(rotations.insert(at_ms(10), qc, at_ms(10))));
    const auto q = rotations.lookup(at_ms(3.7));
    REQUIRE(q.found());
    invalid_rotations += !duet::Interpolation<Eigen::Quaterniond>::valid(q.value);
  }
  INFO(tried << " lookups");
  CHECK(invalid_poses == 0);
  CHECK(invalid_rotations == 0);
}
