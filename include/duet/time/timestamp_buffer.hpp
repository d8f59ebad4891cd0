#pragma once
/// @file
/// `TimestampBuffer<T, Capacity>`: the recent history of a timestamped signal
/// (joint states, poses), looked up at any time inside it, interpolated,
/// never extrapolated. Fixed capacity, allocation-free, noexcept. Every time
/// difference is overflow-safe: stamps ~292 years apart (or
/// `time_point::min()` / `max()`) read as a gap, never as "close".

#include <algorithm>
#include <array>
#include <chrono>
#include <cstddef>
#include <expected>
#include <string_view>

#include <duet/core/input_error.hpp>
#include <duet/time/clock.hpp>
#include <duet/time/interpolation.hpp>

namespace duet {

enum class InsertStatus {
  appended,               ///< newer than every sample
  reordered,              ///< older than the newest, inside the reorder window: placed in order
  replaced,               ///< a sample with the same stamp was there: the new one wins
  rejected_invalid,       ///< Interpolation<T>::valid said no (NaN, non-unit quaternion, …)
  rejected_stamp_not_finite,  ///< the stamp or the arrival time is NaN or ±inf (floating-point
                              ///< clocks); nothing was changed
  rejected_too_old,       ///< older than everything a full buffer holds
  rejected_stamp_ahead,   ///< stamped further after its arrival than max_stamp_ahead: a wrong
                          ///< clock; nothing was changed (so it cannot lock out good samples)
  rejected_clock_jump,    ///< older than the newest by more than the reorder window: the
                          ///< source's clock jumped back; nothing was changed
};

[[nodiscard]] constexpr bool accepted(InsertStatus s) noexcept {
  return s == InsertStatus::appended || s == InsertStatus::reordered || s == InsertStatus::replaced;
}

enum class LookupStatus {
  exact,          ///< a sample has exactly this stamp
  interpolated,   ///< between two samples no further apart than the gap limit
  too_old,        ///< before the oldest sample
  too_new,        ///< after the newest sample (duet does not extrapolate)
  gap_too_large,  ///< the samples around it are further apart than the gap limit
  empty,          ///< no samples yet
  not_finite,     ///< the query time is NaN or ±inf (floating-point clocks)
};

constexpr std::string_view to_string(LookupStatus s) noexcept {
  switch (s) {
    case LookupStatus::exact: return "exact";
    case LookupStatus::interpolated: return "interpolated";
    case LookupStatus::too_old: return "too_old";
    case LookupStatus::too_new: return "too_new";
    case LookupStatus::gap_too_large: return "gap_too_large";
    case LookupStatus::empty: return "empty";
    case LookupStatus::not_finite: return "not_finite";
  }
  return "unknown";
}

template <class T, class Duration>
struct Lookup {
  LookupStatus status = LookupStatus::empty;
  T value{};  ///< meaningful for exact and interpolated only
  /// Time since the newest sample at or before the query (for too_new: how
  /// stale the newest sample is), saturated at Duration::max().
  Duration age{};
  [[nodiscard]] bool found() const noexcept {
    return status == LookupStatus::exact || status == LookupStatus::interpolated;
  }
};

template <Interpolable T, std::size_t Capacity, Clock C = std::chrono::steady_clock>
class TimestampBuffer {
  static_assert(Capacity >= 2, "interpolation needs two samples");

 public:
  using time_point = typename C::time_point;
  using duration = typename C::duration;

  struct Config {
    // Defaults are rounded up to whole ticks (at least one), so they stay
    // valid on a clock coarser than a millisecond.
    /// No interpolation across a gap wider than this.
    duration max_gap = default_limit<duration>(std::chrono::milliseconds(100));
    /// Late samples up to this much older than the newest are placed in order;
    /// older ones mean the source's clock went backwards.
    duration reorder_window = default_limit<duration>(std::chrono::milliseconds(50));
    /// A sample stamped further than this after its arrival is refused. At
    /// most reorder_window: an accepted sample from slightly ahead must not
    /// make honest samples after it look like a clock jump.
    duration max_stamp_ahead = default_limit<duration>(std::chrono::milliseconds(10));
  };

  /// Checks the config: max_gap positive, 0 ≤ max_stamp_ahead ≤
  /// reorder_window, each below duration::max() / 4 (`bounded_limit`).
  [[nodiscard]] static std::expected<TimestampBuffer, InputError> create(const Config& config) noexcept {
    const auto bad = [](const char* field) { return std::unexpected(InputError{InputErrorCode::out_of_range, field}); };
    if (!bounded_limit(config.max_gap)) return bad("max_gap");
    if (!bounded_tolerance(config.reorder_window)) return bad("reorder_window");
    if (!bounded_tolerance(config.max_stamp_ahead) || !(config.max_stamp_ahead <= config.reorder_window))
      return bad("max_stamp_ahead");
    return TimestampBuffer(config);
  }

  /// The default config (valid by construction).
  TimestampBuffer() noexcept { fill_unused_slots(); }

  /// Inserts the sample stamped `stamp` that arrived at `received_at` (local
  /// clock, the same clock as the stamps). A rejected sample changes nothing.
  InsertStatus insert(time_point stamp, const T& value, time_point received_at) noexcept {
    if (!Interpolation<T>::valid(value)) return InsertStatus::rejected_invalid;
    if (!finite_time(stamp) || !finite_time(received_at)) return InsertStatus::rejected_stamp_not_finite;
    if (stamp > received_at && !within(received_at, stamp, config_.max_stamp_ahead))
      return InsertStatus::rejected_stamp_ahead;
    if (size_ == 0 || stamp > newest_stamp()) {
      push_back(stamp, value);
      return InsertStatus::appended;
    }
    if (!within(stamp, newest_stamp(), config_.reorder_window)) return InsertStatus::rejected_clock_jump;
    const std::size_t i = lower_bound(stamp);
    if (i < size_ && this->stamp(i) == stamp) {
      values_[slot(i)] = value;
      return InsertStatus::replaced;
    }
    if (i == 0 && size_ == Capacity) return InsertStatus::rejected_too_old;
    if (size_ == Capacity) {  // make room by dropping the oldest: i moves down with it
      head_ = wrap(head_ + 1);
      --size_;
      insert_at(i - 1, stamp, value);
    } else {
      insert_at(i, stamp, value);
    }
    return InsertStatus::reordered;
  }

  [[nodiscard]] Lookup<T, duration> lookup(time_point t) const noexcept {
    Lookup<T, duration> out;
    if (!finite_time(t)) {
      out.status = LookupStatus::not_finite;
      return out;
    }
    if (size_ == 0) return out;
    if (t < oldest_stamp()) {
      out.status = LookupStatus::too_old;
      return out;
    }
    if (t > newest_stamp()) {
      out.status = LookupStatus::too_new;
      out.age = saturating_difference(t, newest_stamp());
      return out;
    }
    const std::size_t i = lower_bound(t);
    const time_point after = stamp(i);
    if (after == t || i == 0) {  // i == 0 only when t is the oldest stamp (every stamp is finite)
      out.status = LookupStatus::exact;
      out.value = values_[slot(i)];
      return out;
    }
    const time_point before = stamp(i - 1);
    out.age = saturating_difference(t, before);
    if (!within(before, after, config_.max_gap)) {
      out.status = LookupStatus::gap_too_large;
      return out;
    }
    // before < t < after and the gap fits, so both differences are exact
    // (saturated only for a max_gap near duration::max()); the clamp keeps
    // s in [0, 1] whatever the rounding: never an extrapolation.
    const double s = std::clamp(std::chrono::duration<double>(saturating_difference(t, before)) /
                                    std::chrono::duration<double>(saturating_difference(after, before)),
                                0.0, 1.0);
    out.status = LookupStatus::interpolated;
    out.value = Interpolation<T>::interpolate(values_[slot(i - 1)], values_[slot(i)], s);
    return out;
  }

  [[nodiscard]] std::size_t size() const noexcept { return size_; }
  [[nodiscard]] static constexpr std::size_t capacity() noexcept { return Capacity; }
  [[nodiscard]] bool empty() const noexcept { return size_ == 0; }
  /// Stamps of the oldest and newest samples; call only when not empty.
  [[nodiscard]] time_point oldest_stamp() const noexcept { return stamp(0); }
  [[nodiscard]] time_point newest_stamp() const noexcept { return stamp(size_ - 1); }
  /// The i-th sample from the oldest (i < size()).
  [[nodiscard]] time_point stamp(std::size_t i) const noexcept { return stamps_[slot(i)]; }
  [[nodiscard]] const T& value(std::size_t i) const noexcept { return values_[slot(i)]; }
  void clear() noexcept { head_ = size_ = 0; }
  [[nodiscard]] const Config& config() const noexcept { return config_; }

 private:
  explicit TimestampBuffer(const Config& config) noexcept : config_(config) { fill_unused_slots(); }

  /// Gives every slot a defined value (Eigen's default constructors leave
  /// theirs uninitialised): copying or moving a buffer then never reads
  /// indeterminate memory, and g++ has nothing to warn about in a consumer.
  void fill_unused_slots() noexcept {
    if constexpr (requires { T::Identity(); }) values_.fill(T::Identity());
    else if constexpr (requires { T::Zero(); }) values_.fill(T::Zero());
    else values_.fill(T{});
  }

  static constexpr std::size_t wrap(std::size_t i) noexcept {
    if constexpr ((Capacity & (Capacity - 1)) == 0) return i & (Capacity - 1);
    else return i % Capacity;
  }
  /// Where the sample with logical index i (0: the oldest) sits in the ring.
  std::size_t slot(std::size_t i) const noexcept { return wrap(head_ + i); }

  /// First logical index whose stamp is not before t. Branch-free halving
  /// (the compiler emits a conditional move), since a lookup's comparisons
  /// are unpredictable.
  std::size_t lower_bound(time_point t) const noexcept {
    if (size_ == 0) return 0;
    std::size_t base = 0;
    for (std::size_t n = size_; n > 1;) {
      const std::size_t half = n / 2;
      base = stamp(base + half - 1) < t ? base + half : base;
      n -= half;
    }
    return base + (stamp(base) < t ? 1 : 0);
  }

  void push_back(time_point stamp, const T& value) noexcept {
    if (size_ == Capacity) {
      head_ = wrap(head_ + 1);
      --size_;
    }
    const std::size_t last = slot(size_);
    stamps_[last] = stamp;
    values_[last] = value;
    ++size_;
  }

  /// Inserts at logical index i, shifting the newer samples up by one.
  void insert_at(std::size_t i, time_point stamp, const T& value) noexcept {
    for (std::size_t k = size_; k > i; --k) {
      const std::size_t to = slot(k), from = slot(k - 1);
      stamps_[to] = stamps_[from];
      values_[to] = values_[from];
    }
    stamps_[slot(i)] = stamp;
    values_[slot(i)] = value;
    ++size_;
  }

  Config config_{};
  // Stamps apart from the values: the binary search then walks 8 bytes a
  // sample, not sizeof(T) + 8, and stays in the L1 cache.
  std::array<time_point, Capacity> stamps_{};
  std::array<T, Capacity> values_{};
  std::size_t head_ = 0;
  std::size_t size_ = 0;
};

}  // namespace duet
