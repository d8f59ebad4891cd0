#pragma once
/// @file
/// Lock-free hand-over between exactly one producer thread (a driver, the VR
/// receiver) and one consumer thread (the control loop): a bounded FIFO, and
/// a latest-value slot for streams where only the newest sample matters.

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <new>
#include <type_traits>

namespace duet {

/// Bounded single-producer single-consumer FIFO. `try_push` fails when full
/// (the producer decides what to drop), `try_pop` when empty. Wait-free,
/// allocation-free; head and tail live on separate cache lines.
template <class T, std::size_t Capacity>
class SpscQueue {
  static_assert(Capacity >= 2 && (Capacity & (Capacity - 1)) == 0, "Capacity is a power of two");
  // T is copied in and out: its copy must neither throw nor allocate (plain
  // structs, fixed-size Eigen types; Eigen does not declare its copies noexcept).
  static_assert(std::is_copy_assignable_v<T>);

 public:
  /// Producer only.
  bool try_push(const T& value) noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    if (tail - head_cache_ == Capacity) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (tail - head_cache_ == Capacity) return false;
    }
    slots_[tail & (Capacity - 1)] = value;
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }

  /// Consumer only.
  bool try_pop(T& out) noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head == tail_cache_) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (head == tail_cache_) return false;
    }
    out = slots_[head & (Capacity - 1)];
    head_.store(head + 1, std::memory_order_release);
    return true;
  }

  /// Approximate when the other side is running.
  [[nodiscard]] std::size_t size() const noexcept {
    return tail_.load(std::memory_order_acquire) - head_.load(std::memory_order_acquire);
  }
  [[nodiscard]] static constexpr std::size_t capacity() noexcept { return Capacity; }

 private:
  static constexpr std::size_t line = 64;
  alignas(line) std::atomic<std::size_t> head_{0};  // next slot to read (consumer writes)
  alignas(line) std::size_t tail_cache_ = 0;        // consumer's copy of tail_
  alignas(line) std::atomic<std::size_t> tail_{0};  // next slot to write (producer writes)
  alignas(line) std::size_t head_cache_ = 0;        // producer's copy of head_
  alignas(line) std::array<T, Capacity> slots_{};
};

/// Latest-value mode: a triple buffer. The producer publishes whenever it
/// likes; the consumer reads the newest complete value, never a torn one,
/// and learns whether it is new. Neither side ever waits.
template <class T>
class LatestValue {
  // T is copied in and out: its copy must neither throw nor allocate (plain
  // structs, fixed-size Eigen types; Eigen does not declare its copies noexcept).
  static_assert(std::is_copy_assignable_v<T>);

 public:
  /// Producer only.
  void publish(const T& value) noexcept {
    buffers_[write_] = value;
    // Swap the written buffer into the middle and mark it fresh.
    const std::uint8_t previous = middle_.exchange(static_cast<std::uint8_t>(write_ | fresh), std::memory_order_acq_rel);
    write_ = previous & index_mask;
  }

  /// Consumer only: true and `out` set if a value was published since the
  /// last read; false (and `out` untouched) otherwise.
  bool read(T& out) noexcept {
    if ((middle_.load(std::memory_order_relaxed) & fresh) == 0) return false;
    const std::uint8_t previous = middle_.exchange(read_, std::memory_order_acq_rel);
    read_ = previous & index_mask;
    out = buffers_[read_];
    return true;
  }

 private:
  static constexpr std::uint8_t index_mask = 0x3;
  static constexpr std::uint8_t fresh = 0x4;
  std::array<T, 3> buffers_{};
  std::uint8_t write_ = 0;                // producer's buffer
  alignas(64) std::atomic<std::uint8_t> middle_{1};  // the buffer in between, plus the fresh bit
  alignas(64) std::uint8_t read_ = 2;     // consumer's buffer
};

}  // namespace duet
