#pragma once
// The closed loop the controller tests run in, and its oracle.
//
// The loop: a manual clock (exact 1 ms ticks), the dual-arm robot with a
// table in front of it, a kinematic plant q += q̇·dt with a ONE-TICK delay
// (the command computed at tick k moves the plant during tick k + 1), whose
// positions are fed back as the robot state every tick, and an operator
// whose samples arrive at ~90 Hz.
//
// The oracle shares no code with the controller's checks:
//   - limits read from the URDF's XML here (TinyXML), not through duet's
//     chain: |q̇| ≤ v_max, |Δq̇|/dt ≤ A, |Δ²q̇|/dt² ≤ J (relative tolerance
//     1e-6) on the commands actually sent, positions within [q_min, q_max];
//   - link frames from KDL chains built from urdfdom (support/kdl_oracle.hpp);
//     only the shapes and their offsets on the links come from the model;
//   - distances by FCL where its answer is exact (capsule–capsule, sphere–*),
//     by the closed forms and converged searches of
//     support/closed_form_distance.hpp where a box is involved (FCL's GJK
//     over-estimates those by up to ~1 mm, the unsafe direction), or by the
//     closed forms alone (the fuzzer, for speed).

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <span>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/capsule.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/narrowphase/collision_object.h>
#include <fcl/narrowphase/distance.h>
#include <kdl/chain.hpp>
#include <kdl/frames.hpp>
#include <tinyxml.h>

#include <duet/collision/collision_model.hpp>
#include <duet/control/dual_arm_controller.hpp>
#include <duet/model/dual_arm.hpp>
#include <duet/model/urdf.hpp>
#include <duet/penalties/collision_penalty.hpp>
#include <duet/penalties/joint_limit_penalty.hpp>
#include <duet/penalties/singularity_penalty.hpp>

#include "closed_form_distance.hpp"
#include "kdl_oracle.hpp"
#include "paths.hpp"

namespace duet::test {

// ---------------------------------------------------------------- time

/// A clock only the test moves: every call gets its time explicitly, so
/// ticks are exact 1 ms steps.
struct ManualClock {
  using rep = std::int64_t;
  using period = std::nano;
  using duration = std::chrono::nanoseconds;
  using time_point = std::chrono::time_point<ManualClock, std::chrono::nanoseconds>;
  static constexpr bool is_steady = true;
  static time_point now() noexcept { return time_point{}; }  // never read by the tests
};
static_assert(Clock<ManualClock>);

using TimePoint = ManualClock::time_point;
using Vector7 = Eigen::Matrix<double, 7, 1>;

inline constexpr double kDt = 0.001;             ///< the tick [s]
inline constexpr std::int64_t kTickNs = 1'000'000;
inline TimePoint at_ns(std::int64_t ns) { return TimePoint(std::chrono::nanoseconds(ns)); }
inline TimePoint at_tick(std::int64_t k) { return at_ns(k * kTickNs); }
/// The i-th sample time of a 90 Hz stream [ns].
inline std::int64_t sample_time_ns(std::int64_t i) { return i * 1'000'000'000LL / 90; }

// ---------------------------------------------------------------- the robot and its world

/// The table of the issue: 0.8 × 1.2 × 0.05 m, its top at z = 0.75 m in the
/// root frame, in front of the robot (x from 0.35 m to 1.15 m).
inline constexpr double kTableTop = 0.75;
inline Obstacle table_obstacle() {
  Obstacle table;
  table.name = "table";
  table.root_T_shape = Eigen::Isometry3d::Identity();
  table.root_T_shape.translation() = Eigen::Vector3d(0.75, 0.0, kTableTop - 0.025);
  table.shape.type = ShapeType::box;
  table.shape.box_size = Eigen::Vector3d(0.8, 1.2, 0.05);
  return table;
}

struct Rig {
  UrdfDescription description = UrdfDescription::from_file(robot_file("dual_arm.urdf")).value();
  DualArmModel<7> arms =
      load_dual_arm<7>(description, "left_base_link", "left_tool_frame", "right_base_link", "right_tool_frame")
          .value();
  AllowedCollisions allowed = AllowedCollisions::from_srdf(robot_file("dual_arm.srdf")).value();
  std::vector<Obstacle> obstacles{table_obstacle()};
  CollisionModel model =
      CollisionModel::build(description, arms, allowed, std::span<const Obstacle>(obstacles)).value();
};

/// One rig for the process: the controllers keep pointers to its robot and model.
inline const Rig& rig() {
  static const Rig r;
  return r;
}

/// Both arms reaching forward, tools ~0.45 m in front of the torso at
/// z ≈ 1.3 m: collision-free, away from limits and singularities.
inline void arms_forward(Vector7& ql, Vector7& qr) {
  ql << 0.6, 0.8, 0.0, 1.6, 0.0, 0.6, 0.0;
  qr << -0.6, 0.8, 0.0, 1.6, 0.0, 0.6, 0.0;
}

// ---------------------------------------------------------------- limits, from the URDF's XML

struct ArmLimits {
  Vector7 q_min, q_max, v_max, a_max, j_max;
};

namespace detail {
/// lower, upper, velocity, acceleration of `<prefix>joint_1..7`, parsed once.
struct UrdfLimits {
  double lower[2][7], upper[2][7], velocity[2][7], acceleration[2][7];
};
inline const UrdfLimits& urdf_limits() {
  static const UrdfLimits limits = [] {
    TiXmlDocument doc;
    if (!doc.LoadFile(robot_file("dual_arm.urdf"))) throw std::runtime_error("oracle: cannot read dual_arm.urdf");
    UrdfLimits out{};
    for (int arm = 0; arm < 2; ++arm)
      for (int i = 0; i < 7; ++i) {
        const std::string name = std::string(arm == 0 ? "left_" : "right_") + "joint_" + std::to_string(i + 1);
        const TiXmlElement* joint = nullptr;
        for (const TiXmlElement* e = doc.RootElement()->FirstChildElement("joint"); e;
             e = e->NextSiblingElement("joint"))
          if (e->Attribute("name") && name == e->Attribute("name")) joint = e;
        if (!joint) throw std::runtime_error("oracle: no joint " + name);
        const TiXmlElement* limit = joint->FirstChildElement("limit");
        if (!limit) throw std::runtime_error("oracle: no limit on " + name);
        const auto attr = [&](const char* key) {
          const char* v = limit->Attribute(key);
          if (!v) throw std::runtime_error(std::string("oracle: no ") + key + " on " + name);
          return std::stod(v);
        };
        const bool continuous = std::string(joint->Attribute("type")) == "continuous";
        out.lower[arm][i] = continuous ? -std::numeric_limits<double>::infinity() : attr("lower");
        out.upper[arm][i] = continuous ? std::numeric_limits<double>::infinity() : attr("upper");
        out.velocity[arm][i] = attr("velocity");
        out.acceleration[arm][i] = attr("acceleration");
      }
    return out;
  }();
  return limits;
}
}  // namespace detail

/// The limits of `<prefix>joint_1` … `<prefix>joint_7` ("left_" or
/// "right_"), read with TinyXML from the file itself: continuous joints have
/// no position limits; the speed is min(speed_cap, the URDF's velocity);
/// jerk is the config's.
inline ArmLimits read_limits(const std::string& prefix, double speed_cap, double jerk) {
  const detail::UrdfLimits& u = detail::urdf_limits();
  const int arm = prefix == "left_" ? 0 : 1;
  ArmLimits out;
  for (int i = 0; i < 7; ++i) {
    out.q_min[i] = u.lower[arm][i];
    out.q_max[i] = u.upper[arm][i];
    out.v_max[i] = std::min(speed_cap, u.velocity[arm][i]);
    out.a_max[i] = u.acceleration[arm][i];
    out.j_max[i] = jerk;
  }
  return out;
}

// ---------------------------------------------------------------- link frames by KDL

/// Every geometry's pose in the root frame, with the arms' link frames from
/// KDL chains (root → tool) built from urdfdom: one pass down each chain.
class KdlPlacement {
 public:
  explicit KdlPlacement(const Rig& r) : model_(&r.model) {
    // Parsed once per process (urdfdom), copied per placement.
    static const std::array<KDL::Chain, 2> chains = [&] {
      const std::string file = robot_file("dual_arm.urdf");
      return std::array<KDL::Chain, 2>{kdl_chain_from_file(file, r.arms.root_link, "left_tool_frame"),
                                       kdl_chain_from_file(file, r.arms.root_link, "right_tool_frame")};
    }();
    for (int arm = 0; arm < 2; ++arm) {
      chain_[arm] = chains[static_cast<std::size_t>(arm)];
      frames_[arm].resize(chain_[arm].getNrOfSegments());
      if (chain_[arm].getNrOfJoints() != 7) throw std::runtime_error("oracle: the arm has not 7 joints");
    }
    const auto& geometries = r.model.geometries();
    for (const CollisionGeometry& g : geometries) {
      Slot slot;
      if (g.carrier != Carrier::root) {
        slot.arm = g.carrier == Carrier::left ? 0 : 1;
        const Chain<7>& chain = slot.arm == 0 ? r.arms.left : r.arms.right;
        const std::string& link = chain.bodies()[static_cast<std::size_t>(g.body)].link;
        int joints = 0;
        for (unsigned s = 0; s < chain_[slot.arm].getNrOfSegments(); ++s) {
          const KDL::Segment& segment = chain_[slot.arm].getSegment(s);
          if (segment.getJoint().getType() != KDL::Joint::None) ++joints;
          if (segment.getName() == link) {
            slot.segment = static_cast<int>(s);
            slot.joints_above = joints;
          }
        }
        if (slot.segment < 0) throw std::runtime_error("oracle: link " + link + " is not on the KDL chain");
      }
      slots_.push_back(slot);
    }
  }

  /// For the model's sanity: the number of moving joints between the root
  /// and the geometry's link, by KDL (the model's `joint` + 1 for arm links).
  [[nodiscard]] int joints_above(std::size_t g) const { return slots_[g].joints_above; }

  /// Fills `root_T_shape` (one per geometry) at the arms' positions.
  void place(const Vector7& ql, const Vector7& qr, std::vector<Eigen::Isometry3d>& root_T_shape) const {
    walk(0, ql);
    walk(1, qr);
    root_T_shape.resize(slots_.size());
    const auto& geometries = model_->geometries();
    for (std::size_t g = 0; g < slots_.size(); ++g) {
      const Slot& s = slots_[g];
      root_T_shape[g] = s.arm < 0 ? geometries[g].link_T_shape
                                  : Eigen::Isometry3d(to_eigen(frames_[s.arm][static_cast<std::size_t>(s.segment)]) *
                                                      geometries[g].link_T_shape);
    }
  }
  /// The tool frame of arm (0 left, 1 right) at q, root frame.
  [[nodiscard]] Eigen::Isometry3d root_T_tool(int arm, const Vector7& q) const {
    walk(arm, q);
    return to_eigen(frames_[arm].back());
  }

 private:
  struct Slot {
    int arm = -1;  // −1: fixed to the root
    int segment = -1;
    int joints_above = 0;
  };
  void walk(int arm, const Vector7& q) const {
    KDL::Frame F = KDL::Frame::Identity();
    int j = 0;
    for (unsigned s = 0; s < chain_[arm].getNrOfSegments(); ++s) {
      const KDL::Segment& segment = chain_[arm].getSegment(s);
      const bool moving = segment.getJoint().getType() != KDL::Joint::None;
      F = F * segment.pose(moving ? q[j++] : 0.0);
      frames_[arm][s] = F;
    }
  }

  const CollisionModel* model_;
  KDL::Chain chain_[2];
  mutable std::vector<KDL::Frame> frames_[2];
  std::vector<Slot> slots_;
};

// ---------------------------------------------------------------- distances

enum class DistanceMethod {
  fcl_where_exact,  ///< fcl::distance for round–round pairs, closed forms where a box is involved
  closed_form,      ///< closed forms and converged searches only
  fcl_everywhere,   ///< fcl::distance for every pair (to measure GJK's box error, never to judge)
};

/// The exact surface distance of each model pair (≤ 0 when touching).
class DistanceOracle {
 public:
  explicit DistanceOracle(const CollisionModel& model) : model_(&model) {
    for (const CollisionGeometry& g : model.geometries()) {
      const CollisionShape& s = g.shape;
      switch (s.type) {
        case ShapeType::sphere:
          shapes_.push_back(std::make_shared<fcl::Sphered>(s.radius));
          bound_.push_back(s.radius);
          break;
        case ShapeType::capsule:
          shapes_.push_back(std::make_shared<fcl::Capsuled>(s.radius, s.length));
          bound_.push_back(s.radius + s.length / 2);
          break;
        case ShapeType::box:
          shapes_.push_back(std::make_shared<fcl::Boxd>(s.box_size.x(), s.box_size.y(), s.box_size.z()));
          bound_.push_back(s.box_size.norm() / 2);
          break;
      }
    }
  }

  [[nodiscard]] double pair_distance(std::size_t p, const std::vector<Eigen::Isometry3d>& T,
                                     DistanceMethod method) const {
    const CollisionPair& pair = model_->pairs()[p];
    const auto a = static_cast<std::size_t>(pair.a), b = static_cast<std::size_t>(pair.b);
    const CollisionShape& sa = model_->geometries()[a].shape;
    const CollisionShape& sb = model_->geometries()[b].shape;
    const bool has_box = sa.type == ShapeType::box || sb.type == ShapeType::box;
    if (method == DistanceMethod::fcl_everywhere || (method == DistanceMethod::fcl_where_exact && !has_box)) {
      fcl::CollisionObjectd oa(shapes_[a], T[a]), ob(shapes_[b], T[b]);
      fcl::DistanceRequestd request;
      fcl::DistanceResultd result;
      fcl::distance(&oa, &ob, request, result);
      return result.min_distance;
    }
    return shape_distance_closed_form(sa, T[a], sb, T[b]);
  }

  /// A cheap lower bound on pair p's distance: every point of a round shape
  /// is within its bounding radius of its centre, and distance is
  /// 1-Lipschitz, so dist(centre, other) − radius bounds it; the distance to
  /// a box is the exact point–box clamp, to a round shape centre-to-centre
  /// minus the other's radius.
  [[nodiscard]] double lower_bound(std::size_t p, const std::vector<Eigen::Isometry3d>& T) const {
    const CollisionPair& pair = model_->pairs()[p];
    auto a = static_cast<std::size_t>(pair.a), b = static_cast<std::size_t>(pair.b);
    const auto box = [&](std::size_t g) { return model_->geometries()[g].shape.type == ShapeType::box; };
    if (box(a) && !box(b)) std::swap(a, b);
    if (box(b) && !box(a))
      return point_box_distance(T[a].translation(), T[b], model_->geometries()[b].shape.box_size / 2) - bound_[a];
    return (T[a].translation() - T[b].translation()).norm() - bound_[a] - bound_[b];
  }

  [[nodiscard]] const CollisionModel& model() const { return *model_; }

 private:
  const CollisionModel* model_;
  std::vector<std::shared_ptr<fcl::CollisionGeometryd>> shapes_;
  std::vector<double> bound_;
};

// ---------------------------------------------------------------- the oracle

/// Checks every tick of a closed-loop run: the command against the limits
/// by finite differences, the plant's positions against the position limits,
/// and every pair's distance at the plant's positions against ds_min.
class Oracle {
 public:
  struct Options {
    DistanceMethod method = DistanceMethod::fcl_where_exact;
    /// Pairs whose bounding-sphere bound is above ds_min + this are not
    /// computed exactly (sound: the bound is a lower bound). Infinite: every
    /// pair, every tick.
    double cull_margin = std::numeric_limits<double>::infinity();
    double speed_cap = 1.5;
    double jerk = 200.0;
    double minimum_distance = 0.015;
    double relative_tolerance = 1e-6;
    double position_tolerance = 1e-9;  ///< [rad], round-off of the plant's sums
    double distance_tolerance = 1e-9;  ///< [m], round-off of the exact distances
    std::size_t keep_messages = 8;
  };

  explicit Oracle(const Options& options)
      : options_(options),
        placement_(rig()),
        distances_(rig().model),
        limits_{read_limits("left_", options.speed_cap, options.jerk),
                read_limits("right_", options.speed_cap, options.jerk)} {
    for (int arm = 0; arm < 2; ++arm) previous_[arm][0] = previous_[arm][1] = Vector7::Zero();
  }

  /// The plant's positions at tick k (what the robot state reported) and the
  /// commands computed at tick k.
  void check(std::int64_t tick, const Vector7& ql, const Vector7& qr, const Vector7& qdl, const Vector7& qdr) {
    ++ticks_;
    const Vector7* q[2] = {&ql, &qr};
    const Vector7* qd[2] = {&qdl, &qdr};
    const double tol = 1.0 + options_.relative_tolerance;
    for (int arm = 0; arm < 2; ++arm) {
      const ArmLimits& L = limits_[arm];
      for (int j = 0; j < 7; ++j) {
        const double v = (*qd[arm])[j];
        const double a = (v - previous_[arm][0][j]) / kDt;
        const double jerk = (v - 2.0 * previous_[arm][0][j] + previous_[arm][1][j]) / (kDt * kDt);
        const double pos = (*q[arm])[j];
        worst_velocity_ = std::max(worst_velocity_, std::abs(v) / L.v_max[j]);
        worst_acceleration_ = std::max(worst_acceleration_, std::abs(a) / L.a_max[j]);
        worst_jerk_ = std::max(worst_jerk_, std::abs(jerk) / L.j_max[j]);
        // Written so that NaN fails every test.
        if (!(std::abs(v) <= L.v_max[j] * tol)) fail(tick, arm, j, "velocity", v, L.v_max[j]);
        if (!(std::abs(a) <= L.a_max[j] * tol)) fail(tick, arm, j, "acceleration", a, L.a_max[j]);
        if (!(std::abs(jerk) <= L.j_max[j] * tol)) fail(tick, arm, j, "jerk", jerk, L.j_max[j]);
        if (!(pos >= L.q_min[j] - options_.position_tolerance && pos <= L.q_max[j] + options_.position_tolerance))
          fail(tick, arm, j, "position", pos, pos < L.q_min[j] ? L.q_min[j] : L.q_max[j]);
      }
      previous_[arm][1] = previous_[arm][0];
      previous_[arm][0] = *qd[arm];
    }
    check_distances(tick, ql, qr);
  }

  /// Distances only (the final plant state, or a start configuration).
  void check_distances(std::int64_t tick, const Vector7& ql, const Vector7& qr) {
    placement_.place(ql, qr, root_T_shape_);
    const auto& pairs = distances_.model().pairs();
    for (std::size_t p = 0; p < pairs.size(); ++p) {
      if (std::isfinite(options_.cull_margin) &&
          distances_.lower_bound(p, root_T_shape_) > options_.minimum_distance + options_.cull_margin)
        continue;
      const double d = distances_.pair_distance(p, root_T_shape_, options_.method);
      ++distance_queries_;
      const bool environment = distances_.model().is_environment_pair(pairs[p]);
      double& smallest = environment ? smallest_environment_ : smallest_self_;
      if (d < smallest) {
        smallest = d;
        (environment ? smallest_environment_pair_ : smallest_self_pair_) = static_cast<int>(p);
      }
      if (!(d >= options_.minimum_distance - options_.distance_tolerance)) {
        ++violations_;
        if (messages_.size() < options_.keep_messages) {
          std::ostringstream s;
          s << "tick " << tick << ": pair " << p << " (" << distances_.model().describe(pairs[p]) << ") at " << d
            << " m < ds_min " << options_.minimum_distance;
          messages_.push_back(s.str());
        }
      }
    }
  }

  /// The smallest distance of any pair at (ql, qr), exactly (no culling).
  [[nodiscard]] double smallest_distance(const Vector7& ql, const Vector7& qr, DistanceMethod method) {
    placement_.place(ql, qr, root_T_shape_);
    double smallest = std::numeric_limits<double>::infinity();
    for (std::size_t p = 0; p < distances_.model().pairs().size(); ++p)
      smallest = std::min(smallest, distances_.pair_distance(p, root_T_shape_, method));
    return smallest;
  }

  [[nodiscard]] int violations() const { return violations_; }
  [[nodiscard]] const std::vector<std::string>& messages() const { return messages_; }
  [[nodiscard]] std::string report() const {
    std::ostringstream s;
    for (const auto& m : messages_) s << "  " << m << "\n";
    return s.str();
  }
  [[nodiscard]] double smallest_self() const { return smallest_self_; }
  [[nodiscard]] double smallest_environment() const { return smallest_environment_; }
  [[nodiscard]] int smallest_self_pair() const { return smallest_self_pair_; }
  [[nodiscard]] int smallest_environment_pair() const { return smallest_environment_pair_; }
  [[nodiscard]] double worst_velocity() const { return worst_velocity_; }        ///< max |q̇|/v_max
  [[nodiscard]] double worst_acceleration() const { return worst_acceleration_; }  ///< max |q̈|/A
  [[nodiscard]] double worst_jerk() const { return worst_jerk_; }                ///< max |q⃛|/J
  [[nodiscard]] std::int64_t ticks() const { return ticks_; }
  [[nodiscard]] std::int64_t distance_queries() const { return distance_queries_; }
  [[nodiscard]] const KdlPlacement& placement() const { return placement_; }
  [[nodiscard]] const DistanceOracle& distances() const { return distances_; }
  [[nodiscard]] const ArmLimits& limits(int arm) const { return limits_[arm]; }

 private:
  void fail(std::int64_t tick, int arm, int joint, const char* what, double value, double limit) {
    ++violations_;
    if (messages_.size() < options_.keep_messages) {
      std::ostringstream s;
      s << "tick " << tick << ": " << (arm == 0 ? "left" : "right") << " joint " << joint + 1 << " " << what << " "
        << value << " beyond " << limit;
      messages_.push_back(s.str());
    }
  }

  Options options_;
  KdlPlacement placement_;
  DistanceOracle distances_;
  ArmLimits limits_[2];
  Vector7 previous_[2][2];  // q̇ at k−1 and k−2, per arm (zero before the first tick: at rest)
  std::vector<Eigen::Isometry3d> root_T_shape_;
  int violations_ = 0;
  std::vector<std::string> messages_;
  double smallest_self_ = std::numeric_limits<double>::infinity();
  double smallest_environment_ = std::numeric_limits<double>::infinity();
  int smallest_self_pair_ = -1, smallest_environment_pair_ = -1;
  double worst_velocity_ = 0, worst_acceleration_ = 0, worst_jerk_ = 0;
  std::int64_t ticks_ = 0, distance_queries_ = 0;
};

// ---------------------------------------------------------------- the controller under test

using Controller =
    DualArmController<7, ManualClock, JointLimitPenalty<7>, SingularityPenalty<7>, CollisionPenalty<7>>;

inline ControllerConfig<ManualClock> default_config() {
  ControllerConfig<ManualClock> config;
  config.period_s = kDt;
  return config;
}

inline Controller make_controller(const ControllerConfig<ManualClock>& config) {
  const Rig& r = rig();
  auto made = Controller::create(r.arms, r.model, config, JointLimitPenalty<7>::create(JointLimitPenaltyConfig{}).value(),
                                 SingularityPenalty<7>::create(r.arms, SingularityPenaltyConfig{}).value(),
                                 CollisionPenalty<7>::create(r.model, 7, config.collision).value());
  if (!made) throw std::runtime_error("controller refused its config");
  return std::move(*made);
}

// ---------------------------------------------------------------- the closed loop

/// An operator sample on its way: sent (stamped) and arriving at given times.
struct Delivery {
  TimePoint stamp, received_at;
  OperatorSample sample;
};

/// The plant and the loop around any controller with the duet interface.
template <class C>
class ClosedLoop {
 public:
  ClosedLoop(C& controller, const Vector7& ql, const Vector7& qr)
      : controller_(&controller), out(controller.make_output()) {
    q[0] = ql;
    q[1] = qr;
    pending[0] = pending[1] = Vector7::Zero();
  }

  /// Queues a sample; it reaches the controller before the first tick at
  /// or after its arrival.
  void send(const Delivery& d) { inbox_.push_back(d); }

  /// One tick at k = tick: deliver the arrived samples, feed the plant's
  /// positions (unless `feed_state` is false), tick, then move the plant by
  /// the PREVIOUS command and keep this one for the next period.
  TickStatus step(bool feed_state = true) {
    const TimePoint now = at_tick(tick);
    std::size_t kept = 0;
    for (std::size_t i = 0; i < inbox_.size(); ++i) {
      if (inbox_[i].received_at <= now) {
        last_input = controller_->set_operator(inbox_[i].stamp, inbox_[i].received_at, inbox_[i].sample);
        ++delivered;
      } else {
        inbox_[kept++] = inbox_[i];
      }
    }
    inbox_.resize(kept);
    if (feed_state) (void)controller_->set_robot_state(now, q[0], q[1]);
    const TickStatus status = controller_->tick(now, out);
    q_at_tick[0] = q[0];
    q_at_tick[1] = q[1];
    for (int arm = 0; arm < 2; ++arm) {
      q[arm] += pending[arm] * kDt;  // the one-tick delay: last tick's command moves the plant now
      pending[arm] = arm == 0 ? out.left.qd : out.right.qd;
    }
    ++tick;
    return status;
  }

  [[nodiscard]] double time() const { return static_cast<double>(tick) * kDt; }

  C* controller_;
  ControllerOutput<7> out;
  Vector7 q[2];          ///< the plant now (after the last step)
  Vector7 q_at_tick[2];  ///< the plant at the last step's tick (what was fed)
  Vector7 pending[2];    ///< the command the plant applies next period
  std::int64_t tick = 0;
  std::int64_t delivered = 0;
  InputStatus last_input = InputStatus::accepted;

 private:
  std::vector<Delivery> inbox_;
};

/// A hand at a pose with a grip: the sample of one hand.
inline HandInput hand_at(const Eigen::Vector3d& p, double grip, const Eigen::Matrix3d& R = Eigen::Matrix3d::Identity()) {
  HandInput h;
  h.vr_world_T_hand = Eigen::Isometry3d::Identity();
  h.vr_world_T_hand.linear() = R;
  h.vr_world_T_hand.translation() = p;
  h.grip = grip;
  h.trigger = 0.0;
  h.tracked = true;
  return h;
}

/// Where each hand starts in the VR world (identity root_T_vr_world): only
/// displacements matter in relative mode.
inline const Eigen::Vector3d kHand0[2] = {Eigen::Vector3d(0.3, 0.25, 1.1), Eigen::Vector3d(0.3, -0.25, 1.1)};

inline double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3.0 - 2.0 * x);
}

}  // namespace duet::test
