// TimestampBuffer against a sorted-vector reference on seeded random insert
// orders; interpolation against closed forms; the rules for equal stamps,
// bad samples, clock jumps, gaps and the ends.

#include <algorithm>
#include <chrono>
#include <map>
#include <random>
#include <vector>

#include <catch2/catch.hpp>

#include <duet/time/clock.hpp>
#include <duet/time/timestamp_buffer.hpp>

#include "support/seed.hpp"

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
    Buffer buffer(config);
    std::map<Clock::time_point, double> reference;  // what the buffer must hold
    double clock_ms = 0;
    for (int k = 0; k < 200; ++k) {
      clock_ms += std::uniform_real_distribution<double>(0.0, 4.0)(rng);
      // Mostly in order, some late by up to 40 ms (a few past the window), some repeats.
      double stamp_ms = clock_ms - (std::uniform_real_distribution<double>(0, 1)(rng) < 0.3
                                        ? std::uniform_real_distribution<double>(0, 40)(rng) : 0.0);
      if (!reference.empty() && std::uniform_real_distribution<double>(0, 1)(rng) < 0.05)
        stamp_ms = std::chrono::duration<double, std::milli>(std::prev(reference.end())->first.time_since_epoch()).count();
      const auto stamp = at_ms(stamp_ms);
      const double value = std::uniform_real_distribution<double>(-10, 10)(rng);
      const auto status = buffer.insert(stamp, value);

      // The reference decision, from the rules alone.
      duet::InsertStatus expected;
      if (reference.empty() || stamp > std::prev(reference.end())->first) expected = duet::InsertStatus::appended;
      else if (std::prev(reference.end())->first - stamp > config.reorder_window) expected = duet::InsertStatus::rejected_clock_jump;
      else if (reference.contains(stamp)) expected = duet::InsertStatus::replaced;
      else if (reference.size() == 64 && stamp < reference.begin()->first) expected = duet::InsertStatus::rejected_too_old;
      else expected = duet::InsertStatus::reordered;
      REQUIRE(status == expected);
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
  REQUIRE(buffer.insert(at_ms(10), 1.0) == duet::InsertStatus::appended);
  REQUIRE(buffer.insert(at_ms(20), 3.0) == duet::InsertStatus::appended);
  REQUIRE(buffer.insert(at_ms(500), 5.0) == duet::InsertStatus::appended);  // 480 ms gap
  CHECK(buffer.lookup(at_ms(9.99)).status == duet::LookupStatus::too_old);
  const auto late = buffer.lookup(at_ms(530));
  CHECK(late.status == duet::LookupStatus::too_new);
  CHECK(late.age == at_ms(30) - at_ms(0));
  CHECK(buffer.lookup(at_ms(15)).value == Approx(2.0));
  CHECK(buffer.lookup(at_ms(200)).status == duet::LookupStatus::gap_too_large);
  CHECK(buffer.lookup(at_ms(500)).status == duet::LookupStatus::exact);
}

TEST_CASE("Equal stamps replace; bad samples and clock jumps change nothing", "[time][buffer]") {
  Buffer buffer;
  REQUIRE(buffer.insert(at_ms(10), 1.0) == duet::InsertStatus::appended);
  REQUIRE(buffer.insert(at_ms(20), 2.0) == duet::InsertStatus::appended);
  CHECK(buffer.insert(at_ms(10), 7.0) == duet::InsertStatus::replaced);
  CHECK(buffer.lookup(at_ms(10)).value == 7.0);
  CHECK(buffer.insert(at_ms(30), std::numeric_limits<double>::quiet_NaN()) == duet::InsertStatus::rejected_invalid);
  CHECK(buffer.insert(at_ms(30), std::numeric_limits<double>::infinity()) == duet::InsertStatus::rejected_invalid);
  CHECK(buffer.insert(at_ms(-100), 1.0) == duet::InsertStatus::rejected_clock_jump);  // 120 ms back
  CHECK(buffer.size() == 2);
  CHECK(buffer.newest_stamp() == at_ms(20));
}

TEST_CASE("Rotations are interpolated by slerp and only unit quaternions enter", "[time][buffer]") {
  duet::TimestampBuffer<Eigen::Quaterniond, 8, Clock> rotations;
  const Eigen::Vector3d axis = Eigen::Vector3d(1, -2, 0.5).normalized();
  REQUIRE(duet::accepted(rotations.insert(at_ms(0), Eigen::Quaterniond(Eigen::AngleAxisd(0.2, axis)))));
  REQUIRE(duet::accepted(rotations.insert(at_ms(10), Eigen::Quaterniond(Eigen::AngleAxisd(1.4, axis)))));
  for (double ms : {1.0, 2.5, 5.0, 9.0}) {
    const auto found = rotations.lookup(at_ms(ms));
    REQUIRE(found.status == duet::LookupStatus::interpolated);
    // About a fixed axis, slerp turns the angle linearly.
    const Eigen::Quaterniond expected(Eigen::AngleAxisd(0.2 + (1.4 - 0.2) * ms / 10.0, axis));
    CHECK(found.value.angularDistance(expected) < 1e-12);
  }
  CHECK(rotations.insert(at_ms(20), Eigen::Quaterniond(1.0, 0.1, 0.0, 0.0)) == duet::InsertStatus::rejected_invalid);
  CHECK(rotations.insert(at_ms(20), Eigen::Quaterniond(std::nan(""), 0, 0, 0)) == duet::InsertStatus::rejected_invalid);

  duet::TimestampBuffer<Eigen::Isometry3d, 8, Clock> poses;
  Eigen::Isometry3d a = Eigen::Isometry3d::Identity(), b = Eigen::Isometry3d::Identity();
  b.translation() << 1.0, 2.0, -1.0;
  b.linear() = Eigen::AngleAxisd(0.8, axis).toRotationMatrix();
  REQUIRE(duet::accepted(poses.insert(at_ms(0), a)));
  REQUIRE(duet::accepted(poses.insert(at_ms(4), b)));
  const auto mid = poses.lookup(at_ms(1));
  REQUIRE(mid.found());
  CHECK(mid.value.translation().isApprox(Eigen::Vector3d(0.25, 0.5, -0.25), 1e-12));
  CHECK(Eigen::AngleAxisd(mid.value.linear()).angle() == Approx(0.2));
  Eigen::Isometry3d sheared = b;
  sheared.linear()(0, 1) += 0.01;
  CHECK(poses.insert(at_ms(8), sheared) == duet::InsertStatus::rejected_invalid);

  duet::TimestampBuffer<Eigen::Matrix<double, 7, 1>, 16, Clock> joints;
  Eigen::Matrix<double, 7, 1> q0 = Eigen::Matrix<double, 7, 1>::Zero(), q1 = Eigen::Matrix<double, 7, 1>::LinSpaced(1, 7);
  REQUIRE(duet::accepted(joints.insert(at_ms(0), q0)));
  REQUIRE(duet::accepted(joints.insert(at_ms(2), q1)));
  CHECK(joints.lookup(at_ms(0.5)).value.isApprox(0.25 * q1));
  q1[3] = std::nan("");
  CHECK(joints.insert(at_ms(4), q1) == duet::InsertStatus::rejected_invalid);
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
