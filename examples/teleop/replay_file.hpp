// Replay files: an operator stream as a line-based text file (the format:
// examples/teleop/REPLAY_FORMAT.md). ReplayRecorder wraps any source and
// writes what passes through; ReplaySource plays a file back. Numbers are
// written with std::to_chars's shortest round-trip form (at most 17
// significant digits) and read with std::from_chars: every number in a file
// reads back bit for bit.
#pragma once

#include <array>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <fstream>
#include <istream>
#include <ostream>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include <teleop/operator_source.hpp>

namespace duet::teleop {

inline constexpr std::string_view replay_magic = "duet-replay";
inline constexpr int replay_version = 1;
/// Tolerance on |q| − 1 of a quaternion read from a file (it is normalised).
inline constexpr double replay_quaternion_tolerance = 1e-6;

enum class ReplayErrorCode : std::uint8_t {
  cannot_open,      ///< the file cannot be opened or read
  empty,            ///< no header line before the end of the file
  bad_header,       ///< the first line is not "duet-replay <version>"
  unknown_version,  ///< a version this reader does not know
  field_count,      ///< a sample line without exactly 31 fields
  not_a_number,     ///< a field that is not a number (or not an unsigned integer, for buttons)
  not_finite,       ///< NaN, infinite, or beyond the range of a double
  bad_flag,         ///< a tracked flag that is not 0 or 1
  not_normalised,   ///< a quaternion whose norm is off 1 by more than the tolerance
  time_backwards,   ///< arrival_s or stamp_s smaller than on the line before
};

constexpr std::string_view to_string(ReplayErrorCode c) noexcept {
  switch (c) {
    case ReplayErrorCode::cannot_open: return "cannot open";
    case ReplayErrorCode::empty: return "empty";
    case ReplayErrorCode::bad_header: return "bad header";
    case ReplayErrorCode::unknown_version: return "unknown version";
    case ReplayErrorCode::field_count: return "wrong field count";
    case ReplayErrorCode::not_a_number: return "not a number";
    case ReplayErrorCode::not_finite: return "not finite";
    case ReplayErrorCode::bad_flag: return "bad flag";
    case ReplayErrorCode::not_normalised: return "quaternion not normalised";
    case ReplayErrorCode::time_backwards: return "time goes backwards";
  }
  return "unknown";
}

/// What is wrong with a replay file, and where.
struct ReplayError {
  std::string file;
  int line = 0;  ///< 1-based; 0 when the file could not be opened
  ReplayErrorCode code = ReplayErrorCode::empty;
  std::string message;

  /// "run.replay:12: field 5 (left.py): not a number: 'abc'"
  [[nodiscard]] std::string what() const {
    std::string out = file;
    out += ':';
    out += std::to_string(line);
    out += ": ";
    out += message;
    return out;
  }
};

/// One hand as a file line holds it.
struct ReplayHand {
  bool tracked = true;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  ///< [m]
  std::array<double, 4> wxyz{1.0, 0.0, 0.0, 0.0};      ///< the rotation's quaternion
  double grip = 0.0;
  double trigger = 0.0;
  std::uint32_t buttons = 0;
};

/// One file line: a sample as written, numbers exactly as in the file.
struct ReplayRecord {
  double arrival_s = 0.0;
  double stamp_s = 0.0;
  ReplayHand left;
  ReplayHand right;
  Eigen::Vector3d head_position = Eigen::Vector3d::Zero();
  std::array<double, 4> head_wxyz{1.0, 0.0, 0.0, 0.0};
};

inline constexpr std::size_t replay_field_count = 31;

/// The fields of a line, for messages.
inline constexpr std::array<std::string_view, replay_field_count> replay_field_names = {
    "arrival_s",    "stamp_s",      "left.tracked", "left.px",       "left.py",      "left.pz",  "left.qw",
    "left.qx",      "left.qy",      "left.qz",      "left.grip",     "left.trigger", "left.buttons",
    "right.tracked", "right.px",    "right.py",     "right.pz",      "right.qw",     "right.qx", "right.qy",
    "right.qz",     "right.grip",   "right.trigger", "right.buttons", "head.px",     "head.py",  "head.pz",
    "head.qw",      "head.qx",      "head.qy",      "head.qz"};

namespace detail {

inline std::array<double, 4> wxyz_of(const Eigen::Isometry3d& T) {
  const Eigen::Quaterniond q(T.linear());
  return {q.w(), q.x(), q.y(), q.z()};
}

inline Eigen::Isometry3d pose_of(const Eigen::Vector3d& p, const std::array<double, 4>& wxyz) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(wxyz[0], wxyz[1], wxyz[2], wxyz[3]).normalized().toRotationMatrix();
  T.translation() = p;
  return T;
}

inline void append(std::string& out, double x) {
  char buffer[64];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, x);  // shortest round trip
  out.append(buffer, result.ptr);
}

inline void append(std::string& out, std::uint32_t x) {
  char buffer[16];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, x);
  out.append(buffer, result.ptr);
}

inline void append(std::string& out, const ReplayHand& h) {
  out += h.tracked ? "  1" : "  0";
  for (int i = 0; i < 3; ++i) {
    out += ' ';
    append(out, h.position[i]);
  }
  for (double x : h.wxyz) {
    out += ' ';
    append(out, x);
  }
  out += ' ';
  append(out, h.grip);
  out += ' ';
  append(out, h.trigger);
  out += ' ';
  append(out, h.buttons);
}

}  // namespace detail

[[nodiscard]] inline ReplayRecord to_record(const TimedSample& s) {
  const auto hand = [](const HandInput& h) {
    return ReplayHand{h.tracked, h.vr_world_T_hand.translation(), detail::wxyz_of(h.vr_world_T_hand), h.grip, h.trigger,
                      h.buttons};
  };
  return ReplayRecord{s.arrival_s, s.stamp_s, hand(s.sample.left), hand(s.sample.right),
                      s.sample.vr_world_T_head.translation(), detail::wxyz_of(s.sample.vr_world_T_head)};
}

/// The sample of a record (its quaternions normalised).
[[nodiscard]] inline TimedSample to_sample(const ReplayRecord& r) {
  const auto hand = [](const ReplayHand& h) {
    HandInput out;
    out.vr_world_T_hand = detail::pose_of(h.position, h.wxyz);
    out.grip = h.grip;
    out.trigger = h.trigger;
    out.buttons = h.buttons;
    out.tracked = h.tracked;
    return out;
  };
  TimedSample s;
  s.arrival_s = r.arrival_s;
  s.stamp_s = r.stamp_s;
  s.sample.left = hand(r.left);
  s.sample.right = hand(r.right);
  s.sample.vr_world_T_head = detail::pose_of(r.head_position, r.head_wxyz);
  return s;
}

/// The header: the version line and a comment naming the fields.
inline void write_replay_header(std::ostream& out) {
  out << replay_magic << ' ' << replay_version << '\n'
      << "# arrival_s stamp_s | left, right: tracked px py pz qw qx qy qz grip trigger buttons | head: px py pz qw qx "
         "qy qz\n";
}

/// One record as one line.
inline void write_replay_record(std::ostream& out, const ReplayRecord& r) {
  std::string line;
  line.reserve(512);
  detail::append(line, r.arrival_s);
  line += ' ';
  detail::append(line, r.stamp_s);
  detail::append(line, r.left);
  detail::append(line, r.right);
  line += ' ';
  for (int i = 0; i < 3; ++i) {
    line += ' ';
    detail::append(line, r.head_position[i]);
  }
  for (double x : r.head_wxyz) {
    line += ' ';
    detail::append(line, x);
  }
  line += '\n';
  out << line;
}

/// Wraps a source: hands out what it hands out, and writes each sample to
/// `out` (the header first). Feedback goes through. Record before a
/// FaultInjector: a NaN pose is written as "nan", which no reader accepts.
class ReplayRecorder final : public OperatorSource {
 public:
  ReplayRecorder(OperatorSource& inner, std::ostream& out) : inner_(&inner), out_(&out) { write_replay_header(*out_); }

  void poll(double t_s, std::vector<TimedSample>& arrived) override {
    const std::size_t first = arrived.size();
    inner_->poll(t_s, arrived);
    for (std::size_t i = first; i < arrived.size(); ++i) write_replay_record(*out_, to_record(arrived[i]));
    recorded_ += arrived.size() - first;
  }
  void feedback(double t_s, const OperatorFeedback& fb) override {
    OperatorSource::feedback(t_s, fb);
    inner_->feedback(t_s, fb);
  }
  [[nodiscard]] bool finished(double t_s) const override { return inner_->finished(t_s); }
  void start(std::chrono::steady_clock::time_point episode_start) override { inner_->start(episode_start); }
  void take_notes(std::vector<std::string>& notes) override { inner_->take_notes(notes); }

  [[nodiscard]] std::size_t recorded() const noexcept { return recorded_; }
  /// False once a write failed.
  [[nodiscard]] bool ok() const { return out_->good(); }

 private:
  OperatorSource* inner_;
  std::ostream* out_;
  std::size_t recorded_ = 0;
};

/// Plays a replay file: each sample at its recorded arrival time. Ignores
/// feedback (stores it).
class ReplaySource final : public OperatorSource {
 public:
  [[nodiscard]] static std::expected<ReplaySource, ReplayError> open(const std::string& path) {
    std::ifstream in(path);
    if (!in) return std::unexpected(ReplayError{path, 0, ReplayErrorCode::cannot_open, "cannot open the file"});
    return parse(in, path);
  }

  /// Reads a whole replay from `in`; `name` is the file named in errors.
  [[nodiscard]] static std::expected<ReplaySource, ReplayError> parse(std::istream& in, const std::string& name) {
    std::vector<ReplayRecord> records;
    std::string line;
    int number = 0;
    bool header = false;
    const auto fail = [&](ReplayErrorCode code, std::string message) {
      return std::unexpected(ReplayError{name, number, code, std::move(message)});
    };
    std::vector<std::string_view> fields;
    while (std::getline(in, line)) {
      ++number;
      if (!line.empty() && line.back() == '\r') line.pop_back();
      split(line, fields);
      if (fields.empty() || fields.front().front() == '#') continue;
      if (!header) {
        if (fields.front() != replay_magic || fields.size() != 2)
          return fail(ReplayErrorCode::bad_header, "expected the header '" + std::string(replay_magic) + " " +
                                                       std::to_string(replay_version) + "', found '" + line + "'");
        int version = 0;
        const auto [ptr, ec] = std::from_chars(fields[1].data(), fields[1].data() + fields[1].size(), version);
        if (ec != std::errc{} || ptr != fields[1].data() + fields[1].size())
          return fail(ReplayErrorCode::bad_header, "the version '" + std::string(fields[1]) + "' is not an integer");
        if (version != replay_version)
          return fail(ReplayErrorCode::unknown_version, "unknown version " + std::to_string(version) +
                                                            " (this reader knows " + std::to_string(replay_version) + ")");
        header = true;
        continue;
      }
      auto record = parse_fields(fields);
      if (!record) return fail(record.error().first, std::move(record.error().second));
      if (!records.empty()) {
        if (record->arrival_s < records.back().arrival_s)
          return fail(ReplayErrorCode::time_backwards, "arrival_s goes backwards (" + std::string(fields[0]) +
                                                           " after the line before's larger value)");
        if (record->stamp_s < records.back().stamp_s)
          return fail(ReplayErrorCode::time_backwards, "stamp_s goes backwards (" + std::string(fields[1]) +
                                                           " after the line before's larger value)");
      }
      records.push_back(*record);
    }
    if (in.bad()) return fail(ReplayErrorCode::cannot_open, "read error");
    if (!header) {
      ++number;
      return fail(ReplayErrorCode::empty, "end of file before the header '" + std::string(replay_magic) + " " +
                                              std::to_string(replay_version) + "'");
    }
    return ReplaySource(std::move(records));
  }

  void poll(double t_s, std::vector<TimedSample>& arrived) override {
    while (next_ < records_.size() && records_[next_].arrival_s <= t_s) arrived.push_back(to_sample(records_[next_++]));
  }
  [[nodiscard]] bool finished(double) const override { return next_ == records_.size(); }

  /// The file's lines, numbers exactly as written.
  [[nodiscard]] const std::vector<ReplayRecord>& records() const noexcept { return records_; }

 private:
  explicit ReplaySource(std::vector<ReplayRecord> records) : records_(std::move(records)) {}

  static void split(std::string_view line, std::vector<std::string_view>& out) {
    out.clear();
    std::size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
      const std::size_t start = i;
      while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
      if (i > start) out.push_back(line.substr(start, i - start));
    }
  }

  using FieldError = std::pair<ReplayErrorCode, std::string>;

  static std::string where(std::size_t i, std::string_view text) {
    return "field " + std::to_string(i + 1) + " (" + std::string(replay_field_names[i]) + ") '" + std::string(text) + "'";
  }

  static std::expected<ReplayRecord, FieldError> parse_fields(const std::vector<std::string_view>& f) {
    if (f.size() != replay_field_count)
      return std::unexpected(FieldError{ReplayErrorCode::field_count, "expected " + std::to_string(replay_field_count) +
                                                                          " fields, found " + std::to_string(f.size())});
    std::size_t i = 0;
    std::expected<void, FieldError> status;
    const auto real = [&](double& out) {
      if (!status) return;
      const std::string_view text = f[i];
      const auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), out);
      if (ec == std::errc::result_out_of_range)
        status = std::unexpected(FieldError{ReplayErrorCode::not_finite, where(i, text) + ": out of the range of a double"});
      else if (ec != std::errc{} || ptr != text.data() + text.size())
        status = std::unexpected(FieldError{ReplayErrorCode::not_a_number, where(i, text) + ": not a number"});
      else if (!std::isfinite(out))
        status = std::unexpected(FieldError{ReplayErrorCode::not_finite, where(i, text) + ": not finite"});
      ++i;
    };
    const auto quaternion = [&](std::array<double, 4>& q) {
      const std::size_t first = i;
      for (double& x : q) real(x);
      if (!status) return;
      const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
      if (!(std::abs(norm - 1.0) <= replay_quaternion_tolerance))
        status = std::unexpected(FieldError{
            ReplayErrorCode::not_normalised, "fields " + std::to_string(first + 1) + "-" + std::to_string(first + 4) +
                                                 " (" + std::string(replay_field_names[first]) + " …): the quaternion's norm is " +
                                                 std::to_string(norm) + ", not 1 within 1e-6"});
    };
    const auto hand = [&](ReplayHand& h) {
      if (status) {
        if (f[i] == "0" || f[i] == "1")
          h.tracked = f[i] == "1";
        else
          status = std::unexpected(FieldError{ReplayErrorCode::bad_flag, where(i, f[i]) + ": the tracked flag is 0 or 1"});
        ++i;
      }
      for (int k = 0; k < 3; ++k) real(h.position[k]);
      quaternion(h.wxyz);
      real(h.grip);
      real(h.trigger);
      if (status) {
        const std::string_view text = f[i];
        const auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), h.buttons);
        if (ec != std::errc{} || ptr != text.data() + text.size())
          status = std::unexpected(
              FieldError{ReplayErrorCode::not_a_number, where(i, text) + ": not an unsigned 32-bit integer"});
        ++i;
      }
    };
    ReplayRecord r;
    real(r.arrival_s);
    real(r.stamp_s);
    hand(r.left);
    hand(r.right);
    for (int k = 0; k < 3; ++k) real(r.head_position[k]);
    quaternion(r.head_wxyz);
    if (!status) return std::unexpected(std::move(status.error()));
    return r;
  }

  std::vector<ReplayRecord> records_;
  std::size_t next_ = 0;
};

}  // namespace duet::teleop
