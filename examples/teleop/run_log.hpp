// The run folder of duet-teleop: run.json (what ran, with which limits),
// and per episode ticks.csv (one row per controller tick), events.csv (FSM
// transitions, faults, contacts, grasps, task milestones) and result.json.
// examples/teleop/RUN_FOLDER.md documents every file and column; the
// checker (tests/teleop/check_run.cpp) reads the same folder without this
// header, so a drift between the two shows up as a failed check.
//
// Knows nothing of the controller: states and causes come in as the strings
// duet::to_string gives them, joint vectors as plain arrays.
#pragma once

#include <array>
#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <expected>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace duet::teleop {

inline constexpr int log_joints_per_arm = 7;
using LogJointVector = std::array<double, log_joints_per_arm>;

// ---------------------------------------------------------------- errors

enum class LogErrorCode : std::uint8_t {
  cannot_create_folder,  ///< create_directories failed
  folder_not_empty,      ///< the run folder exists and holds files (and replace was not asked)
  not_a_run_folder,      ///< replace asked, but the folder has no run.json: not cleared
  cannot_open_file,      ///< a file could not be opened for writing
  write_failed,          ///< a write or the final flush failed (disk full, I/O error)
  bad_name,              ///< a task name that is empty or not [A-Za-z0-9_.-]
  already_finished,      ///< finish() twice, or a row after finish()
};

constexpr std::string_view to_string(LogErrorCode code) noexcept {
  switch (code) {
    case LogErrorCode::cannot_create_folder: return "cannot create folder";
    case LogErrorCode::folder_not_empty: return "folder exists and is not empty";
    case LogErrorCode::not_a_run_folder: return "not a run folder (no run.json): refusing to clear it";
    case LogErrorCode::cannot_open_file: return "cannot open file for writing";
    case LogErrorCode::write_failed: return "write failed";
    case LogErrorCode::bad_name: return "bad name";
    case LogErrorCode::already_finished: return "episode log already finished";
  }
  return "unknown";
}

/// A logging error, with the path it is about.
struct LogError {
  LogErrorCode code;
  std::filesystem::path path;
  std::string detail;  ///< the OS's message, or what was wrong with a name

  /// "cannot open file for writing: /tmp/run/ticks.csv (Permission denied)"
  [[nodiscard]] std::string what() const {
    std::string out(to_string(code));
    out += ": ";
    out += path.string();
    if (!detail.empty()) {
      out += " (";
      out += detail;
      out += ')';
    }
    return out;
  }
};

// ---------------------------------------------------------------- run.json

/// One arm's joint limits as the controller enforces them (dim 7).
/// Infinite position limits (continuous joints) are written as JSON null.
struct ArmLimits {
  LogJointVector position_min{};  ///< [rad]
  LogJointVector position_max{};  ///< [rad]
  LogJointVector velocity{};      ///< [rad/s]
  LogJointVector acceleration{};  ///< [rad/s²]
  LogJointVector jerk{};          ///< [rad/s³]
};

/// What run.json records about the run.
struct RunInfo {
  std::string app_version;
  std::vector<std::string> command_line;  ///< argv, as given
  std::vector<std::uint64_t> seeds;
  std::string config_path;                ///< the controller's JSON config
  std::array<ArmLimits, 2> limits{};      ///< [0] left, [1] right
  double period_s = 0.001;                ///< the controller tick [s]
  /// After an injected fault starts, the affected arm must be at standstill
  /// in SAFE-STOP or IDLE within this time [s] (the checker's bound).
  double fault_reaction_s = 0.15;
  nlohmann::json extra = nlohmann::json::object();  ///< anything else (driver, operator, faults asked)
};

namespace detail {

inline nlohmann::json limit_array(const LogJointVector& v) {
  nlohmann::json out = nlohmann::json::array();
  for (double x : v) {
    if (std::isfinite(x)) out.push_back(x);
    else out.push_back(nullptr);  // JSON has no infinity: null = unbounded
  }
  return out;
}

inline std::expected<void, LogError> write_json(const std::filesystem::path& path, const nlohmann::json& j) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return std::unexpected(LogError{LogErrorCode::cannot_open_file, path, std::error_code(errno, std::generic_category()).message()});
  out << j.dump(2) << '\n';
  out.flush();
  if (!out) return std::unexpected(LogError{LogErrorCode::write_failed, path, {}});
  return {};
}

inline bool valid_name(std::string_view name) noexcept {
  if (name.empty() || name == "." || name == "..") return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-' ||
           c == '.';
  });
}

/// A fixed-capacity character buffer that rows are formatted into, then
/// handed to the stream in one write.
class RowBuffer {
 public:
  void clear() noexcept { size_ = 0; }
  void put(char c) noexcept {
    if (size_ < data_.size()) data_[size_++] = c;
    else overflow_ = true;
  }
  void put(std::string_view s) noexcept {
    const std::size_t n = std::min(s.size(), data_.size() - size_);
    char* p = data_.data() + size_;
    for (std::size_t i = 0; i < n; ++i) p[i] = s[i];  // short names: a loop beats a memmove call
    size_ += n;
    if (n < s.size()) overflow_ = true;
  }
  /// Fixed point with 12 decimals, trailing zeros dropped ("0.25", "-1.5e-12"
  /// prints "-0.000000000002"): within 5e-13 of x, which keeps finite
  /// differences at 1 kHz exact to 1e-9 /s² and 2e-6 /s³. Integer formatting
  /// (std::to_chars on the scaled value) is several times faster than the
  /// shortest round-trip form of a double. |x| ≥ 1e6 falls back to the
  /// shortest round-trip form; "nan", "inf", "-inf" for non-finite values.
  void put(double x) noexcept {
    char* const end = data_.data() + data_.size();
    char* p = data_.data() + size_;
    if (!std::isfinite(x) || std::abs(x) >= 1e6) {
      if (std::isnan(x)) return put(std::string_view("nan"));
      const auto r = std::to_chars(p, end, x);
      if (r.ec == std::errc{}) size_ = static_cast<std::size_t>(r.ptr - data_.data());
      else overflow_ = true;
      return;
    }
    if (end - p < 32) {
      overflow_ = true;
      return;
    }
    // + 0.5 and truncation: round half up, without a libm call.
    const auto n = static_cast<std::uint64_t>(std::abs(x) * 1e12 + 0.5);
    if (n == 0) {
      *p++ = '0';
      size_ = static_cast<std::size_t>(p - data_.data());
      return;
    }
    if (x < 0.0) *p++ = '-';
    constexpr std::uint64_t scale = 1'000'000'000'000ULL;  // 12 decimals
    const std::uint64_t integer = n / scale;
    const std::uint64_t frac = n - integer * scale;
    if (integer < 10) *p++ = static_cast<char>('0' + integer);
    else p = std::to_chars(p, end, integer).ptr;
    if (frac != 0) {
      *p++ = '.';
      put_six(p, static_cast<std::uint32_t>(frac / 1'000'000));
      put_six(p + 6, static_cast<std::uint32_t>(frac % 1'000'000));
      p += 12;
      while (p[-1] == '0') --p;  // frac != 0: stops before the '.'
    }
    size_ = static_cast<std::size_t>(p - data_.data());
  }
  /// A CSV field: quoted (RFC 4180) when it holds a comma, quote or newline.
  void put_field(std::string_view s) noexcept {
    if (std::none_of(s.begin(), s.end(), [](char c) { return c == ',' || c == '"' || c == '\r' || c == '\n'; })) {
      put(s);
      return;
    }
    put('"');
    for (char c : s) {
      if (c == '"') put('"');
      put(c);
    }
    put('"');
  }
  [[nodiscard]] const char* data() const noexcept { return data_.data(); }
  [[nodiscard]] std::streamsize size() const noexcept { return static_cast<std::streamsize>(size_); }
  [[nodiscard]] bool overflowed() const noexcept { return overflow_; }

 private:
  /// Six decimal digits of v < 1e6, zero-padded, two at a time.
  static void put_six(char* p, std::uint32_t v) noexcept {
    static constexpr char pairs[] =
        "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
        "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
        "8081828384858687888990919293949596979899";
    const std::uint32_t a = v / 10000, b = (v / 100) % 100, c = v % 100;
    // Plain stores: std::copy_n of two bytes became a memmove call each.
    p[0] = pairs[2 * a];
    p[1] = pairs[2 * a + 1];
    p[2] = pairs[2 * b];
    p[3] = pairs[2 * b + 1];
    p[4] = pairs[2 * c];
    p[5] = pairs[2 * c + 1];
  }

  std::array<char, 4096> data_{};
  std::size_t size_ = 0;
  bool overflow_ = false;
};

}  // namespace detail

// ---------------------------------------------------------------- episode

/// One row of ticks.csv: the columns in the order of the file.
struct TickRow {
  double t_s = 0.0;              ///< sim time of the tick [s]
  std::string_view status;       ///< duet::to_string(TickStatus)
  std::string_view state_l;      ///< duet::to_string(ArmState): IDLE, ACTIVE, SAFE-STOP
  std::string_view state_r;
  std::string_view cause_l;      ///< duet::to_string(FeedbackCause)
  std::string_view cause_r;
  double haptic_l = 0.0;         ///< haptic intensity [0, 1]
  double haptic_r = 0.0;
  double tick_us = 0.0;          ///< the controller's computation time of this tick [µs]
  double track_err_l_m = 0.0;    ///< tool position error to the operator's target [m]
  double track_err_r_m = 0.0;
  double min_pair_m = 0.0;       ///< smallest self-collision pair distance [m]
  double min_obstacle_m = 0.0;   ///< smallest arm–obstacle distance [m]
  double grip_cmd_l = 0.0;       ///< gripper closing command, 0 open … 1 closed
  double grip_cmd_r = 0.0;
  LogJointVector q_l{};          ///< measured joint positions (driver) [rad]
  LogJointVector q_r{};
  LogJointVector qd_l{};         ///< commanded joint velocities (sent to the driver) [rad/s]
  LogJointVector qd_r{};
};

/// The header line of ticks.csv.
inline std::string ticks_csv_header() {
  std::string h =
      "t_s,status,state_l,state_r,cause_l,cause_r,haptic_l,haptic_r,tick_us,track_err_l_m,track_err_r_m,"
      "min_pair_m,min_obstacle_m,grip_cmd_l,grip_cmd_r";
  for (std::string_view prefix : {"q_l", "q_r", "qd_l", "qd_r"})
    for (int j = 0; j < log_joints_per_arm; ++j) {
      h += ',';
      h += prefix;
      h += static_cast<char>('0' + j);
    }
  return h;
}

enum class EventKind : std::uint8_t { fsm, fault, contact, grasp, task, link };

constexpr std::string_view to_string(EventKind kind) noexcept {
  switch (kind) {
    case EventKind::fsm: return "fsm";
    case EventKind::fault: return "fault";
    case EventKind::contact: return "contact";
    case EventKind::grasp: return "grasp";
    case EventKind::task: return "task";
    case EventKind::link: return "link";
  }
  return "unknown";
}

/// How a contact counts (the study's Table 4): self (arm–arm, arm–torso),
/// environment (an arm link, not a finger or held object, against the table
/// or an object), or other (fingers on objects, objects on the table: not a
/// collision). The first word of a contact event's detail.
enum class ContactClass : std::uint8_t { self, environment, other };

constexpr std::string_view to_string(ContactClass c) noexcept {
  switch (c) {
    case ContactClass::self: return "self";
    case ContactClass::environment: return "environment";
    case ContactClass::other: return "other";
  }
  return "unknown";
}

/// One injected fault, for result.json.
struct FaultRecord {
  std::string name;              ///< heartbeat_loss, nan_pose, pose_jump, dead_man_chatter, link_loss
  std::string arm;               ///< left, right or both
  double start_s = 0.0;
  std::optional<double> end_s;   ///< none: lasted to the end of the episode
};

/// Tick timing statistics [µs].
struct TickTiming {
  double mean = 0.0;
  double p99 = 0.0;
  double max = 0.0;
};

/// What result.json records about an episode.
struct EpisodeResult {
  bool success = false;
  int self_collisions = 0;
  int env_collisions = 0;
  bool timeout = false;
  std::optional<double> completion_s;  ///< none (null) when not completed
  /// none: computed by the log from the tick_us column it wrote.
  std::optional<TickTiming> tick_us;
  std::vector<FaultRecord> faults;
  int safety_events = 0;               ///< FSM transitions into SAFE-STOP, monitor stops, …
  nlohmann::json extra = nlohmann::json::object();  ///< task-specific (trace error, tower height, …)
};

/// The logs of one episode, in `<run>/<task>-s<seed>-r<rep>/`. Rows go
/// through one fixed buffer into a buffered std::ofstream; a failed write is
/// remembered and reported by finish() with the file's path.
class EpisodeLog {
 public:
  EpisodeLog(EpisodeLog&&) noexcept = default;
  EpisodeLog& operator=(EpisodeLog&&) noexcept = default;
  EpisodeLog(const EpisodeLog&) = delete;
  EpisodeLog& operator=(const EpisodeLog&) = delete;
  ~EpisodeLog() = default;  // unfinished logs are flushed by the streams (no result.json)

  /// Opens (truncates) ticks.csv and events.csv in `folder` (created if missing).
  static std::expected<EpisodeLog, LogError> open(std::filesystem::path folder, std::string task,
                                                  std::uint64_t seed, int rep) {
    std::error_code ec;
    std::filesystem::create_directories(folder, ec);
    if (ec) return std::unexpected(LogError{LogErrorCode::cannot_create_folder, folder, ec.message()});
    EpisodeLog log(std::move(folder), std::move(task), seed, rep);
    if (auto r = log.open_stream(*log.ticks_, log.ticks_buffer_.get(), "ticks.csv"); !r)
      return std::unexpected(r.error());
    if (auto r = log.open_stream(*log.events_, log.events_buffer_.get(), "events.csv"); !r)
      return std::unexpected(r.error());
    *log.ticks_ << ticks_csv_header() << '\n';
    *log.events_ << "t_s,arm,kind,detail\n";
    log.tick_us_.reserve(1 << 16);
    return log;
  }

  /// One line of ticks.csv. No allocation beyond the tick_us record's growth.
  void tick_row(const TickRow& r) {
    if (finished_) {
      late_write_ = true;
      return;
    }
    detail::RowBuffer& b = *row_;
    b.clear();
    b.put(r.t_s);
    for (std::string_view s : {r.status, r.state_l, r.state_r, r.cause_l, r.cause_r}) {
      b.put(',');
      b.put_field(s);
    }
    for (double x : {r.haptic_l, r.haptic_r, r.tick_us, r.track_err_l_m, r.track_err_r_m, r.min_pair_m,
                     r.min_obstacle_m, r.grip_cmd_l, r.grip_cmd_r}) {
      b.put(',');
      b.put(x);
    }
    for (const LogJointVector* v : {&r.q_l, &r.q_r, &r.qd_l, &r.qd_r})
      for (double x : *v) {
        b.put(',');
        b.put(x);
      }
    b.put('\n');
    if (b.overflowed()) overflow_ = true;
    ticks_->write(b.data(), b.size());
    tick_us_.push_back(r.tick_us);
    ++rows_;
  }

  /// One line of events.csv. `arm`: left, right, both, or empty (not an arm's).
  void event(double t_s, std::string_view arm, EventKind kind, std::string_view detail) {
    if (finished_) {
      late_write_ = true;
      return;
    }
    detail::RowBuffer& b = *row_;
    b.clear();
    b.put(t_s);
    b.put(',');
    b.put_field(arm);
    b.put(',');
    b.put(to_string(kind));
    b.put(',');
    b.put_field(detail);
    b.put('\n');
    if (b.overflowed()) overflow_ = true;
    events_->write(b.data(), b.size());
  }

  // Events in the documented detail formats (RUN_FOLDER.md), which the checker parses.

  /// detail "FROM -> TO: reason", e.g. "ACTIVE -> SAFE-STOP: heartbeat timeout".
  void fsm(double t_s, std::string_view arm, std::string_view from, std::string_view to, std::string_view reason) {
    std::string d;
    d.reserve(from.size() + to.size() + reason.size() + 6);
    d.append(from).append(" -> ").append(to).append(": ").append(reason);
    event(t_s, arm, EventKind::fsm, d);
  }
  /// detail "start NAME" / "end NAME".
  void fault_start(double t_s, std::string_view arm, std::string_view name) {
    event(t_s, arm, EventKind::fault, std::string("start ").append(name));
  }
  void fault_end(double t_s, std::string_view arm, std::string_view name) {
    event(t_s, arm, EventKind::fault, std::string("end ").append(name));
  }
  /// detail "CLASS BODY_A BODY_B" (body names without spaces: URDF link or object names).
  void contact(double t_s, std::string_view arm, ContactClass c, std::string_view body_a, std::string_view body_b) {
    std::string d(to_string(c));
    d.append(" ").append(body_a).append(" ").append(body_b);
    event(t_s, arm, EventKind::contact, d);
  }

  /// Flushes and closes the CSV files, writes result.json. The first error
  /// (a failed write to any of the three files) is returned with its path.
  std::expected<void, LogError> finish(const EpisodeResult& result) {
    if (finished_) return std::unexpected(LogError{LogErrorCode::already_finished, folder_, {}});
    finished_ = true;
    const auto close = [&](std::unique_ptr<std::ofstream>& s, const char* name) -> std::expected<void, LogError> {
      s->flush();
      const bool ok = static_cast<bool>(*s);
      s->close();
      if (!ok || s->fail()) return std::unexpected(LogError{LogErrorCode::write_failed, folder_ / name, {}});
      return {};
    };
    auto ticks_ok = close(ticks_, "ticks.csv");
    auto events_ok = close(events_, "events.csv");
    if (!ticks_ok) return ticks_ok;
    if (!events_ok) return events_ok;
    if (overflow_)
      return std::unexpected(LogError{LogErrorCode::write_failed, folder_, "a row longer than 4096 characters was cut"});

    nlohmann::json j;
    j["task"] = task_;
    j["seed"] = seed_;
    j["rep"] = rep_;
    j["success"] = result.success;
    j["self_collisions"] = result.self_collisions;
    j["env_collisions"] = result.env_collisions;
    j["timeout"] = result.timeout;
    j["completion_s"] = result.completion_s ? nlohmann::json(*result.completion_s) : nlohmann::json(nullptr);
    const TickTiming t = result.tick_us ? *result.tick_us : timing();
    j["tick_us"] = {{"mean", t.mean}, {"p99", t.p99}, {"max", t.max}};
    j["ticks"] = rows_;
    nlohmann::json faults = nlohmann::json::array();
    for (const FaultRecord& f : result.faults)
      faults.push_back({{"name", f.name},
                        {"arm", f.arm},
                        {"start_s", f.start_s},
                        {"end_s", f.end_s ? nlohmann::json(*f.end_s) : nlohmann::json(nullptr)}});
    j["faults"] = std::move(faults);
    j["safety_events"] = result.safety_events;
    if (!result.extra.empty()) j["extra"] = result.extra;
    return detail::write_json(folder_ / "result.json", j);
  }

  /// Mean, 99th percentile (nearest rank) and max of the tick_us column so far.
  [[nodiscard]] TickTiming timing() const {
    TickTiming t;
    if (tick_us_.empty()) return t;
    double sum = 0.0;
    for (double x : tick_us_) sum += x;
    t.mean = sum / static_cast<double>(tick_us_.size());
    std::vector<double> sorted = tick_us_;
    const auto rank = static_cast<std::size_t>(std::ceil(0.99 * static_cast<double>(sorted.size()))) - 1;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(rank), sorted.end());
    t.p99 = sorted[rank];
    t.max = *std::max_element(tick_us_.begin(), tick_us_.end());
    return t;
  }

  [[nodiscard]] const std::filesystem::path& folder() const noexcept { return folder_; }
  [[nodiscard]] std::size_t rows() const noexcept { return rows_; }
  /// Rows or events offered after finish() (dropped).
  [[nodiscard]] bool wrote_after_finish() const noexcept { return late_write_; }

 private:
  EpisodeLog(std::filesystem::path folder, std::string task, std::uint64_t seed, int rep)
      : folder_(std::move(folder)),
        task_(std::move(task)),
        seed_(seed),
        rep_(rep),
        ticks_(std::make_unique<std::ofstream>()),
        events_(std::make_unique<std::ofstream>()),
        ticks_buffer_(std::make_unique<char[]>(stream_buffer_size)),
        events_buffer_(std::make_unique<char[]>(stream_buffer_size)),
        row_(std::make_unique<detail::RowBuffer>()) {}

  std::expected<void, LogError> open_stream(std::ofstream& s, char* buffer, const char* name) {
    // The buffer must be installed before open() to take effect (libstdc++).
    s.rdbuf()->pubsetbuf(buffer, stream_buffer_size);
    const std::filesystem::path path = folder_ / name;
    errno = 0;
    s.open(path, std::ios::binary | std::ios::trunc);
    if (!s)
      return std::unexpected(LogError{LogErrorCode::cannot_open_file, path,
                                      errno ? std::error_code(errno, std::generic_category()).message() : ""});
    return {};
  }

  static constexpr std::streamsize stream_buffer_size = 1 << 16;

  std::filesystem::path folder_;
  std::string task_;
  std::uint64_t seed_ = 0;
  int rep_ = 0;
  // Behind pointers so the log moves without moving buffers under a stream.
  std::unique_ptr<std::ofstream> ticks_;
  std::unique_ptr<std::ofstream> events_;
  std::unique_ptr<char[]> ticks_buffer_;
  std::unique_ptr<char[]> events_buffer_;
  std::unique_ptr<detail::RowBuffer> row_;
  std::vector<double> tick_us_;
  std::size_t rows_ = 0;
  bool finished_ = false;
  bool overflow_ = false;
  bool late_write_ = false;
};

// ---------------------------------------------------------------- run

/// The run folder: writes run.json (and limits.csv, the same limits for
/// gnuplot and shell scripts) at creation, and opens episode logs in it.
class RunLog {
 public:
  /// Creates `folder` (and its parents). An existing non-empty folder is an
  /// error, unless `replace`: then it is cleared, but only if it holds a
  /// run.json (it looks like an earlier run), so a mistyped path never
  /// wipes anything else.
  static std::expected<RunLog, LogError> create(std::filesystem::path folder, RunInfo info, bool replace = false) {
    namespace fs = std::filesystem;
    std::error_code ec;
    if (fs::exists(folder, ec) && !fs::is_directory(folder, ec))
      return std::unexpected(LogError{LogErrorCode::cannot_create_folder, folder, "it is a file, not a folder"});
    if (fs::exists(folder, ec) && !fs::is_empty(folder, ec)) {
      if (!replace) return std::unexpected(LogError{LogErrorCode::folder_not_empty, folder, {}});
      if (!fs::exists(folder / "run.json", ec))
        return std::unexpected(LogError{LogErrorCode::not_a_run_folder, folder, {}});
      for (const fs::directory_entry& e : fs::directory_iterator(folder, ec)) {
        fs::remove_all(e.path(), ec);
        if (ec) return std::unexpected(LogError{LogErrorCode::cannot_create_folder, e.path(), ec.message()});
      }
    }
    fs::create_directories(folder, ec);
    if (ec) return std::unexpected(LogError{LogErrorCode::cannot_create_folder, folder, ec.message()});

    nlohmann::json j;
    j["app_version"] = info.app_version;
    j["command_line"] = info.command_line;
    j["seeds"] = info.seeds;
    j["config_path"] = info.config_path;
    j["period_s"] = info.period_s;
    j["fault_reaction_s"] = info.fault_reaction_s;
    j["joints_per_arm"] = log_joints_per_arm;
    nlohmann::json limits;
    for (int arm = 0; arm < 2; ++arm) {
      const ArmLimits& l = info.limits[static_cast<std::size_t>(arm)];
      limits[arm == 0 ? "left" : "right"] = {{"position_min", detail::limit_array(l.position_min)},
                                             {"position_max", detail::limit_array(l.position_max)},
                                             {"velocity", detail::limit_array(l.velocity)},
                                             {"acceleration", detail::limit_array(l.acceleration)},
                                             {"jerk", detail::limit_array(l.jerk)}};
    }
    j["limits"] = std::move(limits);
    if (!info.extra.empty()) j["extra"] = info.extra;
    if (auto r = detail::write_json(folder / "run.json", j); !r) return std::unexpected(r.error());

    // limits.csv: arm,joint,position_min,position_max,velocity,acceleration,jerk ("inf"/"-inf" unbounded).
    const fs::path csv = folder / "limits.csv";
    std::ofstream out(csv, std::ios::binary | std::ios::trunc);
    if (!out) return std::unexpected(LogError{LogErrorCode::cannot_open_file, csv, {}});
    out << "arm,joint,position_min,position_max,velocity,acceleration,jerk\n";
    detail::RowBuffer b;
    for (int arm = 0; arm < 2; ++arm) {
      const ArmLimits& l = info.limits[static_cast<std::size_t>(arm)];
      for (std::size_t k = 0; k < static_cast<std::size_t>(log_joints_per_arm); ++k) {
        b.clear();
        b.put(arm == 0 ? "left," : "right,");
        b.put(static_cast<char>('0' + k));
        for (double x : {l.position_min[k], l.position_max[k], l.velocity[k], l.acceleration[k], l.jerk[k]}) {
          b.put(',');
          b.put(x);
        }
        b.put('\n');
        out.write(b.data(), b.size());
      }
    }
    out.flush();
    if (!out) return std::unexpected(LogError{LogErrorCode::write_failed, csv, {}});
    return RunLog(std::move(folder), std::move(info));
  }

  /// The folder name of an episode: "<task>-s<seed>-r<rep>".
  static std::string episode_name(std::string_view task, std::uint64_t seed, int rep) {
    std::string name(task);
    name += "-s";
    name += std::to_string(seed);
    name += "-r";
    name += std::to_string(rep);
    return name;
  }

  /// Opens `<run>/<task>-s<seed>-r<rep>/` (ticks.csv, events.csv).
  [[nodiscard]] std::expected<EpisodeLog, LogError> episode(std::string_view task, std::uint64_t seed,
                                                            int rep) const {
    if (!detail::valid_name(task))
      return std::unexpected(LogError{LogErrorCode::bad_name, folder_ / std::string(task),
                                      "task names are non-empty [A-Za-z0-9_.-]"});
    return EpisodeLog::open(folder_ / episode_name(task, seed, rep), std::string(task), seed, rep);
  }

  [[nodiscard]] const std::filesystem::path& folder() const noexcept { return folder_; }
  [[nodiscard]] const RunInfo& info() const noexcept { return info_; }

 private:
  RunLog(std::filesystem::path folder, RunInfo info) : folder_(std::move(folder)), info_(std::move(info)) {}
  std::filesystem::path folder_;
  RunInfo info_;
};

}  // namespace duet::teleop
