// The SPSC queue and the latest-value slot under two threads: no loss, no
// reordering, no torn value. Built again under ThreadSanitizer (tsan preset).

#include <atomic>
#include <cstdint>
#include <thread>

#include <catch2/catch.hpp>

#include <duet/time/spsc_queue.hpp>

namespace {
/// A value whose fields must agree: a torn read shows as a mismatch.
struct Sample {
  std::uint64_t sequence = 0;
  std::uint64_t check = ~std::uint64_t{0};
  double payload[6] = {};
};
Sample make(std::uint64_t n) {
  Sample s;
  s.sequence = n;
  s.check = ~n;
  for (double& p : s.payload) p = static_cast<double>(n);
  return s;
}
bool consistent(const Sample& s) {
  if (s.check != ~s.sequence) return false;
  for (double p : s.payload)
    if (p != static_cast<double>(s.sequence)) return false;
  return true;
}
}  // namespace

TEST_CASE("SPSC queue: one producer, one consumer, nothing lost or reordered", "[spsc]") {
  constexpr std::uint64_t count = 200000;
  duet::SpscQueue<Sample, 64> queue;
  std::thread producer([&] {
    for (std::uint64_t n = 1; n <= count;)
      if (queue.try_push(make(n))) ++n;
      else std::this_thread::yield();
  });
  std::uint64_t expected = 1;
  bool in_order = true, intact = true;
  while (expected <= count) {
    Sample s;
    if (!queue.try_pop(s)) {
      std::this_thread::yield();
      continue;
    }
    in_order &= s.sequence == expected;
    intact &= consistent(s);
    ++expected;
  }
  producer.join();
  CHECK(in_order);
  CHECK(intact);
  Sample none;
  CHECK_FALSE(queue.try_pop(none));
}

TEST_CASE("SPSC queue refuses when full and when empty", "[spsc]") {
  duet::SpscQueue<int, 4> queue;
  int out = 0;
  CHECK_FALSE(queue.try_pop(out));
  for (int i = 0; i < 4; ++i) CHECK(queue.try_push(i));
  CHECK_FALSE(queue.try_push(99));
  for (int i = 0; i < 4; ++i) {
    REQUIRE(queue.try_pop(out));
    CHECK(out == i);
  }
  CHECK_FALSE(queue.try_pop(out));
}

TEST_CASE("Latest value: the consumer sees only whole, newer values", "[spsc][latest]") {
  constexpr std::uint64_t count = 200000;
  duet::LatestValue<Sample> slot;
  std::atomic<bool> done{false};
  std::thread producer([&] {
    for (std::uint64_t n = 1; n <= count; ++n) slot.publish(make(n));
    done.store(true, std::memory_order_release);
  });
  std::uint64_t last = 0, reads = 0;
  bool increasing = true, intact = true;
  Sample s;
  for (;;) {
    // Read `done` first: everything published before it is visible after.
    const bool finished = done.load(std::memory_order_acquire);
    if (slot.read(s)) {
      ++reads;
      increasing &= s.sequence > last;
      intact &= consistent(s);
      last = s.sequence;
      continue;
    }
    if (finished) break;
  }
  producer.join();
  CHECK(increasing);
  CHECK(intact);
  CHECK(last == count);  // the newest value is never lost
  CHECK(reads > 0);
  CHECK_FALSE(slot.read(s));  // nothing new since
}
