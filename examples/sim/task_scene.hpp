#pragma once
/// @file
/// The table scene of the six tasks of the reference study, and the success
/// test of each, computed from the scene alone.
///
/// World frame = the robot's root, z up [m]. The table is a static box,
/// centre (0.75, 0, 0.725), size 0.8 × 1.2 × 0.05, top at z = 0.75. Every
/// object lies in x ∈ [0.40, 0.70], y ∈ [−0.35, 0.35] (reachable with the
/// tool pointing down); the robot's right is −y. Object positions are
/// jittered by a seeded ±1 cm in x and y.
///
/// Tasks and their objects (sizes fit a two-finger gripper opening 0.085 m):
/// - pencil:   a pencil (box 0.012 × 0.012 × 0.12) standing in cup 1 at
///             (0.55, 0.15); cup 2 at (0.55, −0.05). Cups are static open
///             cylinders (12 wall boxes and a floor), inner radius 0.03, 0.06 high.
/// - cubes:    three 0.045 m cubes: cube0 (the base) at (0.55, 0), cube1 at
///             (0.50, 0.17), cube2 at (0.50, −0.17).
/// - handover: a toy (box 0.05 × 0.20 × 0.05, lying along y: long enough
///             for two grippers side by side, one at each end, their bodies
///             6 cm apart) at (0.50, 0.20); the
///             drop zone, a marked 0.15 × 0.15 region with no body, centred
///             at (0.55, −0.25).
/// - cloth:    4 rows × 2 columns of plates (0.058 × 0.118 × 0.004 at 0.06 ×
///             0.12: a 0.238 m square; rows along y, row 0 nearest the robot), each shared edge one btHingeConstraint (axis along
///             the edge, at mid-thickness), centred at (0.55, 0). The two near
///             corners carry a tab to pinch (0.016 × 0.016 m, 0.05 high: tall
///             enough for the fingers with the gripper body clear of the
///             table; standing on the table, 4 mm
///             outside the near edge, inset along it), hinged to its corner
///             plate about the near edge line through the corner point: a
///             hand holds the tab upright while the plate turns over, as a
///             pinched cloth turns over right at the fingers. The cloth does
///             not collide with itself (the folded half comes to lie in the
///             plane of the other half: a documented simplification); the
///             hinges keep it from stretching. Success: each near corner
///             point within `cloth_tolerance` of the far corner point on its
///             side, neither held (see `cloth_corner`).
/// - write:    a pen (box 0.012 × 0.012 × 0.14, tip = its lower end) standing
///             in a static holder at (0.45, −0.28) whose floor holds the tip
///             0.01 above the table. "HI" is to be written at x ∈ [0.515,
///             0.585], y ∈ [−0.155, −0.02] (the letters are segments, see `letters`).
/// - erase:    a sponge (0.08 × 0.05 × 0.03) at (0.45, −0.28) and "HI"
///             pre-written (a seeded trace along the same letters).
///
/// Call `record_step()` after every simulation step (the pen-tip trace, the
/// sponge's swept footprint), and `set_held` from the grasp events.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>

#include <btBulletDynamicsCommon.h>

namespace duet::sim {

enum class Task { pencil, cubes, handover, cloth, write, erase };

inline constexpr std::array<Task, 6> all_tasks{Task::pencil, Task::cubes, Task::handover,
                                               Task::cloth,  Task::write, Task::erase};

constexpr std::string_view to_string(Task task) noexcept {
  switch (task) {
    case Task::pencil: return "pencil";
    case Task::cubes: return "cubes";
    case Task::handover: return "handover";
    case Task::cloth: return "cloth";
    case Task::write: return "write";
    case Task::erase: return "erase";
  }
  return "unknown";
}

/// The task named `name` (as `to_string` spells it), or nothing.
constexpr std::optional<Task> task_from_string(std::string_view name) noexcept {
  for (const Task t : all_tasks)
    if (to_string(t) == name) return t;
  return std::nullopt;
}

/// A straight line on the table, in world x, y [m].
struct Segment2 {
  Eigen::Vector2d a;
  Eigen::Vector2d b;
};

namespace detail {
inline btScalar bs(double v) noexcept { return static_cast<btScalar>(v); }
inline btVector3 bv(double x, double y, double z) noexcept { return btVector3(bs(x), bs(y), bs(z)); }
inline btVector3 bv(const Eigen::Vector3d& p) noexcept { return bv(p.x(), p.y(), p.z()); }
inline Eigen::Vector3d ev(const btVector3& v) noexcept {
  return {static_cast<double>(v.x()), static_cast<double>(v.y()), static_cast<double>(v.z())};
}
inline Eigen::Isometry3d eigen_pose(const btTransform& t) noexcept {
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  const btMatrix3x3& R = t.getBasis();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.linear()(r, c) = static_cast<double>(R[r][c]);
  out.translation() = ev(t.getOrigin());
  return out;
}
inline btTransform bullet_pose(const Eigen::Isometry3d& p) noexcept {
  btMatrix3x3 R;
  const Eigen::Matrix3d& m = p.linear();
  R.setValue(bs(m(0, 0)), bs(m(0, 1)), bs(m(0, 2)), bs(m(1, 0)), bs(m(1, 1)), bs(m(1, 2)), bs(m(2, 0)),
             bs(m(2, 1)), bs(m(2, 2)));
  return btTransform(R, bv(p.translation()));
}
/// Distance from p to the segment [a, b].
inline double distance_to_segment(const Eigen::Vector2d& p, const Segment2& s) noexcept {
  const Eigen::Vector2d d = s.b - s.a;
  const double len2 = d.squaredNorm();
  const double t = len2 > 0.0 ? std::clamp((p - s.a).dot(d) / len2, 0.0, 1.0) : 0.0;
  return (p - (s.a + t * d)).norm();
}
}  // namespace detail

class TaskScene {
 public:
  // Geometry [m]. World = robot root frame.
  static constexpr double table_top_z = 0.75;
  static constexpr double jitter = 0.01;  ///< object positions ± this in x and y
  static constexpr double cup_inner_radius = 0.03;
  static constexpr double cup_height = 0.06;
  static constexpr double cup_floor = 0.005;
  static constexpr double pencil_length = 0.12;
  static constexpr double pencil_width = 0.012;
  static constexpr double cube_size = 0.045;
  static constexpr double toy_width = 0.05;   ///< along x [m]
  static constexpr double toy_length = 0.20;  ///< along y [m]
  static constexpr double toy_height = 0.05;  ///< along z [m]
  static constexpr double drop_zone_half = 0.075;  ///< half side of the square drop zone
  static constexpr int cloth_n = 4;               ///< rows of plates (even: the fold line is a hinge line)
  static constexpr int cloth_cols = 2;            ///< columns of plates
  static constexpr double cloth_pitch = 0.06;     ///< row pitch (x); columns at 2 × this (y)
  static constexpr double cloth_plate = 0.058;    ///< plate size along x; 2 × this + gap along y
  static constexpr double cloth_plate_y = 2 * cloth_pitch - (cloth_pitch - cloth_plate);
  static constexpr double cloth_thickness = 0.004;
  static constexpr double cloth_tab = 0.016;    ///< tab size along x [m]
  static constexpr double cloth_tab_width = 0.016;  ///< along y, the closing direction [m]
  static constexpr double cloth_tab_height = 0.05;  ///< tab height (z) [m]
  static constexpr double cloth_tab_gap = 0.004;  ///< from the near edge to the tab
  static constexpr double cloth_plate_mass = 0.004;  ///< [kg]
  static constexpr double pen_length = 0.14;
  static constexpr double pen_width = 0.012;
  static constexpr double holder_floor = 0.01;  ///< the pen's tip rests this high in its holder
  static constexpr double holder_height = 0.05;
  static constexpr double sponge_x = 0.08, sponge_y = 0.05, sponge_z = 0.03;
  /// The pen tip / sponge "touches" the table within this height [m].
  static constexpr double touch_height = 0.005;
  /// Trace points are kept at least this far apart [m].
  static constexpr double trace_spacing = 0.001;
  /// Write tolerance: a letter segment counts as written where trace points
  /// lie within `write_tolerance` of it, along ≥ `write_coverage` of its
  /// length; at most `write_stray` of the trace points lie further than
  /// `write_tolerance` from every letter.
  static constexpr double write_tolerance = 0.015;
  static constexpr double write_coverage = 0.80;
  static constexpr double write_stray = 0.20;
  /// Erase: at least this fraction of the pre-written trace is swept.
  static constexpr double erase_coverage = 0.90;
  /// Cloth: each near corner point within this distance of its far corner
  /// point (3-D) [m].
  static constexpr double cloth_tolerance = 0.03;
  /// Cubes: height error and rest speeds of a standing tower.
  static constexpr double tower_height_tolerance = 0.006;
  static constexpr double rest_speed = 0.02;          ///< [m/s]
  static constexpr double rest_angular_speed = 0.3;   ///< [rad/s]

  /// The scene of `task` added to `world` (which must outlive it), objects
  /// jittered by `seed`.
  static TaskScene create(btDiscreteDynamicsWorld& world, Task task, std::uint64_t seed) {
    TaskScene scene(world, task);
    scene.build(seed);
    return scene;
  }

  TaskScene(TaskScene&&) noexcept = default;
  TaskScene& operator=(TaskScene&& other) noexcept {
    if (this != &other) {
      remove_all();
      s_ = std::move(other.s_);
    }
    return *this;
  }
  TaskScene(const TaskScene&) = delete;
  TaskScene& operator=(const TaskScene&) = delete;
  ~TaskScene() { remove_all(); }

  [[nodiscard]] Task task() const noexcept { return s_->task; }

  /// The named body: "table", "cup1", "cup2", "pencil", "cube0".."cube2",
  /// "toy", "holder", "pen", "sponge", "cloth_<row>_<col>" (row 0 nearest the
  /// robot, col 0 at +y), "cloth_tab_0", "cloth_tab_1" (near +y, near −y);
  /// null if the task has none.
  [[nodiscard]] btRigidBody* body(std::string_view name) const noexcept {
    for (const auto& o : s_->objects)
      if (o.name == name) return o.body.get();
    return nullptr;
  }
  /// World pose of the named body (identity if absent).
  [[nodiscard]] Eigen::Isometry3d pose(std::string_view name) const noexcept {
    const btRigidBody* b = body(name);
    return b ? detail::eigen_pose(b->getWorldTransform()) : Eigen::Isometry3d::Identity();
  }
  /// Every body of the scene, the table included.
  [[nodiscard]] std::vector<btRigidBody*> bodies() const {
    std::vector<btRigidBody*> out;
    for (const auto& o : s_->objects) out.push_back(o.body.get());
    return out;
  }
  /// The name of `object` if it is one of this scene's bodies, else "unknown".
  [[nodiscard]] std::string name_of(const btCollisionObject* object) const {
    for (const auto& o : s_->objects)
      if (o.body.get() == object) return o.name;
    return "unknown";
  }
  /// Whether `object` belongs to this scene.
  [[nodiscard]] bool contains(const btCollisionObject* object) const noexcept {
    for (const auto& o : s_->objects)
      if (o.body.get() == object) return true;
    return false;
  }
  /// Movable objects of this scene (what a gripper may take).
  [[nodiscard]] bool is_graspable(const btCollisionObject* object) const noexcept {
    for (const auto& o : s_->objects)
      if (o.body.get() == object) return !o.body->isStaticOrKinematicObject();
    return false;
  }
  /// The grasp events: held counts up on attach and down on detach (an
  /// object may be held by both grippers during a handover).
  void set_held(const btCollisionObject* object, bool held) noexcept {
    for (auto& o : s_->objects)
      if (o.body.get() == object) o.held = std::max(0, o.held + (held ? 1 : -1));
  }
  [[nodiscard]] bool held(std::string_view name) const noexcept {
    for (const auto& o : s_->objects)
      if (o.name == name) return o.held > 0;
    return false;
  }

  [[nodiscard]] Eigen::Vector2d drop_zone_center() const noexcept { return {0.55, -0.25}; }
  /// The letters "HI" in world x, y [m] (x up the letter, the text reads towards −y).
  [[nodiscard]] static std::vector<Segment2> letters() {
    return letters_of("HI");
  }
  /// Letters of `text` from {H, I, L} (for near misses in tests).
  [[nodiscard]] static std::vector<Segment2> letters_of(std::string_view text) {
    const double x0 = 0.515, x1 = 0.585, xm = 0.55;
    std::vector<Segment2> out;
    double y = -0.02;  // left edge of the next letter
    for (const char c : text) {
      if (c == 'H') {
        out.push_back({{x0, y}, {x1, y}});
        out.push_back({{x0, y - 0.06}, {x1, y - 0.06}});
        out.push_back({{xm, y}, {xm, y - 0.06}});
        y -= 0.085;
      } else if (c == 'I') {
        out.push_back({{x0, y - 0.025}, {x1, y - 0.025}});
        out.push_back({{x1, y}, {x1, y - 0.05}});
        out.push_back({{x0, y}, {x0, y - 0.05}});
        y -= 0.075;
      } else if (c == 'L') {
        out.push_back({{x0, y - 0.025}, {x1, y - 0.025}});
        out.push_back({{x0, y - 0.025}, {x0, y - 0.075}});
        y -= 0.1;
      }
    }
    return out;
  }
  /// Pen tip in the pen's body frame (its lower end).
  static Eigen::Vector3d pen_tip_in_pen() noexcept { return {0.0, 0.0, -0.5 * pen_length}; }
  [[nodiscard]] Eigen::Vector3d pen_tip() const noexcept { return pose("pen") * pen_tip_in_pen(); }

  /// write: the recorded pen-tip trace; erase: the pre-written trace [m].
  [[nodiscard]] const std::vector<Eigen::Vector2d>& trace() const noexcept { return s_->trace; }
  /// erase: which trace points the sponge has swept.
  [[nodiscard]] const std::vector<char>& erased() const noexcept { return s_->erased; }
  /// Append a point to the trace (tests; the write task records it itself).
  void add_trace_point(const Eigen::Vector2d& p) {
    if (s_->trace.empty() || (p - s_->trace.back()).norm() >= trace_spacing) s_->trace.push_back(p);
  }

  /// Call after every simulation step: records the pen tip (write) while it
  /// is within `touch_height` of the table top, and marks the trace points
  /// under the sponge (erase) while its bottom face lies flat within
  /// `touch_height` of the table top.
  void record_step() {
    if (s_->task == Task::write) {
      const Eigen::Vector3d tip = pen_tip();
      if (tip.z() - table_top_z <= touch_height && tip.z() - table_top_z >= -touch_height)
        add_trace_point(tip.head<2>());
    } else if (s_->task == Task::erase) {
      const Eigen::Isometry3d p = pose("sponge");
      const Eigen::Vector3d up = p.linear().col(2);
      if (std::abs(up.z()) < 0.95) return;
      const double bottom = p.translation().z() - 0.5 * sponge_z * std::abs(up.z());
      if (bottom - table_top_z > touch_height) return;
      const Eigen::Vector2d c = p.translation().head<2>();
      const Eigen::Vector2d ax = p.linear().col(0).head<2>().normalized();
      const Eigen::Vector2d ay(-ax.y(), ax.x());
      for (std::size_t i = 0; i < s_->trace.size(); ++i) {
        if (s_->erased[i]) continue;
        const Eigen::Vector2d d = s_->trace[i] - c;
        if (std::abs(d.dot(ax)) <= 0.5 * sponge_x && std::abs(d.dot(ay)) <= 0.5 * sponge_y) s_->erased[i] = 1;
      }
    }
  }

  /// The cloth's corner plates: 0 near +y, 1 near −y, 2 far +y, 3 far −y.
  [[nodiscard]] std::string corner_name(int corner) const {
    const int row = corner < 2 ? 0 : cloth_n - 1;
    const int col = (corner % 2 == 0) ? 0 : cloth_cols - 1;
    return cloth_name(row, col);
  }
  static std::string cloth_name(int row, int col) {
    return "cloth_" + std::to_string(row) + "_" + std::to_string(col);
  }
  /// The tab of near corner `corner` (0 at +y, 1 at −y): what a gripper pinches.
  static std::string cloth_tab_name(int corner) { return "cloth_tab_" + std::to_string(corner); }
  /// The cloth's corner point `corner` (numbered as `corner_name`) in the
  /// world [m]: the outer vertex of its corner plate, at mid-thickness. A
  /// material point: it follows the plate when the plate turns over.
  [[nodiscard]] Eigen::Vector3d cloth_corner(int corner) const {
    const double a = 0.5 * cloth_plate, b = 0.5 * cloth_plate_y;
    return pose(corner_name(corner)) * Eigen::Vector3d(corner < 2 ? -a : a, corner % 2 == 0 ? b : -b, 0.0);
  }

  /// Whether the task is done, from the scene alone (see `describe`).
  [[nodiscard]] bool success() const { return evaluate().ok; }
  /// Why the task is or is not done, in one line.
  [[nodiscard]] std::string describe() const { return evaluate().why; }

 private:
  struct Object {
    std::string name;
    std::unique_ptr<btCollisionShape> shape;
    std::vector<std::unique_ptr<btCollisionShape>> children;
    std::unique_ptr<btDefaultMotionState> motion;
    std::unique_ptr<btRigidBody> body;
    int held = 0;
  };
  struct State {
    btDiscreteDynamicsWorld* world = nullptr;
    Task task = Task::pencil;
    std::vector<Object> objects;
    std::vector<std::unique_ptr<btTypedConstraint>> constraints;
    std::vector<Eigen::Vector2d> trace;
    std::vector<char> erased;
  };
  struct Verdict {
    bool ok = false;
    std::string why;
  };

  static constexpr int cloth_group = 1 << 6;

  TaskScene(btDiscreteDynamicsWorld& world, Task task) : s_(std::make_unique<State>()) {
    s_->world = &world;
    s_->task = task;
  }

  void remove_all() noexcept {
    if (!s_) return;
    for (auto& c : s_->constraints) s_->world->removeConstraint(c.get());
    s_->constraints.clear();
    for (auto& o : s_->objects) s_->world->removeRigidBody(o.body.get());
    s_->objects.clear();
    s_.reset();
  }

  static std::unique_ptr<btBoxShape> box(double x, double y, double z) {
    auto shape = std::make_unique<btBoxShape>(detail::bv(0.5 * x, 0.5 * y, 0.5 * z));
    shape->setMargin(detail::bs(std::min({0.001, 0.25 * x, 0.25 * y, 0.25 * z})));
    return shape;
  }

  /// Adds a body: mass 0 is static. Returns it.
  btRigidBody& add(std::string name, std::unique_ptr<btCollisionShape> shape,
                   std::vector<std::unique_ptr<btCollisionShape>> children, double mass,
                   const Eigen::Vector3d& position, int group = 0, int mask = 0) {
    Object o;
    o.name = std::move(name);
    btVector3 inertia(0, 0, 0);
    if (mass > 0.0) shape->calculateLocalInertia(detail::bs(mass), inertia);
    btTransform start;
    start.setIdentity();
    start.setOrigin(detail::bv(position));
    o.motion = std::make_unique<btDefaultMotionState>(start);
    btRigidBody::btRigidBodyConstructionInfo info(detail::bs(mass), o.motion.get(), shape.get(), inertia);
    info.m_friction = detail::bs(0.8);
    info.m_rollingFriction = detail::bs(0.0);
    info.m_restitution = detail::bs(0.0);
    o.body = std::make_unique<btRigidBody>(info);
    o.shape = std::move(shape);
    o.children = std::move(children);
    if (group != 0) s_->world->addRigidBody(o.body.get(), group, mask);
    else s_->world->addRigidBody(o.body.get());
    s_->objects.push_back(std::move(o));
    return *s_->objects.back().body;
  }
  btRigidBody& add_box(std::string name, double x, double y, double z, double mass, const Eigen::Vector3d& p) {
    return add(std::move(name), box(x, y, z), {}, mass, p);
  }

  /// A static open cylinder (12 wall boxes and a floor) standing on the table at (x, y).
  void add_cup(std::string name, double x, double y) {
    auto compound = std::make_unique<btCompoundShape>();
    std::vector<std::unique_ptr<btCollisionShape>> children;
    const int walls = 12;
    const double wall = 0.004;
    const double r = cup_inner_radius + 0.5 * wall;
    const double side = 2.0 * r * std::tan(M_PI / walls) + wall;
    for (int i = 0; i < walls; ++i) {
      const double a = 2.0 * M_PI * i / walls;
      children.push_back(box(wall, side, cup_height));
      btTransform t(btQuaternion(btVector3(0, 0, 1), detail::bs(a)),
                    detail::bv(r * std::cos(a), r * std::sin(a), 0.5 * cup_height));
      compound->addChildShape(t, children.back().get());
    }
    children.push_back(box(2 * r, 2 * r, cup_floor));
    btTransform t;
    t.setIdentity();
    t.setOrigin(detail::bv(0, 0, 0.5 * cup_floor));
    compound->addChildShape(t, children.back().get());
    add(std::move(name), std::move(compound), std::move(children), 0.0, {x, y, table_top_z});
  }

  /// A static square tube with a floor: the pen's holder, standing at (x, y).
  void add_holder(double x, double y) {
    auto compound = std::make_unique<btCompoundShape>();
    std::vector<std::unique_ptr<btCollisionShape>> children;
    const double inner = 0.02, wall = 0.005;
    for (int i = 0; i < 4; ++i) {
      const double a = 0.5 * M_PI * i;
      children.push_back(box(wall, inner + 2 * wall, holder_height));
      const double r = 0.5 * (inner + wall);
      btTransform t(btQuaternion(btVector3(0, 0, 1), detail::bs(a)),
                    detail::bv(r * std::cos(a), r * std::sin(a), 0.5 * holder_height));
      compound->addChildShape(t, children.back().get());
    }
    children.push_back(box(inner, inner, holder_floor));
    btTransform t;
    t.setIdentity();
    t.setOrigin(detail::bv(0, 0, 0.5 * holder_floor));
    compound->addChildShape(t, children.back().get());
    add("holder", std::move(compound), std::move(children), 0.0, {x, y, table_top_z});
  }

  void add_cloth(double cx, double cy) {
    const double x0 = cx - 0.5 * (cloth_n - 1) * cloth_pitch;
    const double y0 = cy + 0.5 * (cloth_cols - 1) * 2 * cloth_pitch;
    const double z = table_top_z + 0.5 * cloth_thickness;
    const int mask = btBroadphaseProxy::AllFilter & ~cloth_group;
    std::vector<btRigidBody*> plates;
    for (int r = 0; r < cloth_n; ++r)
      for (int c = 0; c < cloth_cols; ++c)
        plates.push_back(&add(cloth_name(r, c), box(cloth_plate, cloth_plate_y, cloth_thickness), {}, cloth_plate_mass,
                              {x0 + r * cloth_pitch, y0 - c * 2 * cloth_pitch, z}, cloth_group, mask));
    auto hinge = [&](btRigidBody& a, btRigidBody& b, const btVector3& in_a, const btVector3& in_b,
                     const btVector3& axis) {
      auto h = std::make_unique<btHingeConstraint>(a, b, in_a, in_b, axis, axis);
      s_->world->addConstraint(h.get(), true);
      s_->constraints.push_back(std::move(h));
    };
    // One hinge per shared edge, at its midpoint, axis along the edge.
    const double h = 0.5 * cloth_pitch;
    for (int r = 0; r < cloth_n; ++r)
      for (int c = 0; c < cloth_cols; ++c) {
        btRigidBody& p = *plates[static_cast<std::size_t>(r * cloth_cols + c)];
        if (r + 1 < cloth_n)
          hinge(p, *plates[static_cast<std::size_t>((r + 1) * cloth_cols + c)], detail::bv(h, 0, 0),
                detail::bv(-h, 0, 0), btVector3(0, 1, 0));
        if (c + 1 < cloth_cols)
          hinge(p, *plates[static_cast<std::size_t>(r * cloth_cols + c + 1)], detail::bv(0, -2 * h, 0),
                detail::bv(0, 2 * h, 0), btVector3(1, 0, 0));
      }
    // The tabs: on the table outside the near edge, hinged about that edge's
    // line through the corner point (see the file comment).
    const double a = 0.5 * cloth_plate, b = 0.5 * cloth_plate_y;
    for (int k = 0; k < 2; ++k) {
      const double side = k == 0 ? 1.0 : -1.0;  // +y or −y end of the near edge
      btRigidBody& plate = *plates[static_cast<std::size_t>(k == 0 ? 0 : cloth_cols - 1)];
      const Eigen::Vector3d plate_p = detail::ev(plate.getWorldTransform().getOrigin());
      const Eigen::Vector3d corner = plate_p + Eigen::Vector3d(-a, side * b, 0.0);
      const Eigen::Vector3d tab_p = corner + Eigen::Vector3d(-cloth_tab_gap - 0.5 * cloth_tab, -side * 0.5 * cloth_tab_width,
                                                             0.5 * cloth_tab_height - 0.5 * cloth_thickness);
      btRigidBody& tab =
          add(cloth_tab_name(k), box(cloth_tab, cloth_tab_width, cloth_tab_height), {}, 0.002, tab_p, cloth_group, mask);
      hinge(tab, plate, detail::bv(corner - tab_p), detail::bv(corner - plate_p), btVector3(0, 1, 0));
    }
    // Cloth in air is heavily damped; without it the hanging half swings.
    for (btRigidBody* p : plates) p->setDamping(detail::bs(0.5), detail::bs(0.9));
  }

  void build(std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> u(-jitter, jitter);
    auto at = [&](double x, double y) { return Eigen::Vector2d(x + u(rng), y + u(rng)); };
    add_box("table", 0.8, 1.2, 0.05, 0.0, {0.75, 0.0, 0.725});
    const double T = table_top_z;
    switch (s_->task) {
      case Task::pencil: {
        const Eigen::Vector2d c1 = at(0.55, 0.15), c2 = at(0.55, -0.05);
        add_cup("cup1", c1.x(), c1.y());
        add_cup("cup2", c2.x(), c2.y());
        add_box("pencil", pencil_width, pencil_width, pencil_length, 0.01,
                {c1.x(), c1.y(), T + cup_floor + 0.5 * pencil_length});
        break;
      }
      case Task::cubes: {
        const std::array<Eigen::Vector2d, 3> c{at(0.55, 0.0), at(0.50, 0.17), at(0.50, -0.17)};
        for (int i = 0; i < 3; ++i)
          add_box("cube" + std::to_string(i), cube_size, cube_size, cube_size, 0.05,
                  {c[static_cast<std::size_t>(i)].x(), c[static_cast<std::size_t>(i)].y(), T + 0.5 * cube_size});
        break;
      }
      case Task::handover: {
        const Eigen::Vector2d p = at(0.50, 0.20);
        add_box("toy", toy_width, toy_length, toy_height, 0.05, {p.x(), p.y(), T + 0.5 * toy_height});
        break;
      }
      case Task::cloth: {
        const Eigen::Vector2d p = at(0.55, 0.0);
        add_cloth(p.x(), p.y());
        break;
      }
      case Task::write: {
        const Eigen::Vector2d p = at(0.45, -0.28);
        add_holder(p.x(), p.y());
        add_box("pen", pen_width, pen_width, pen_length, 0.01, {p.x(), p.y(), T + holder_floor + 0.5 * pen_length});
        break;
      }
      case Task::erase: {
        const Eigen::Vector2d p = at(0.45, -0.28);
        add_box("sponge", sponge_x, sponge_y, sponge_z, 0.03, {p.x(), p.y(), T + 0.5 * sponge_z});
        // "HI" pre-written: points every 2 mm along the letters, ±1.5 mm across.
        std::uniform_real_distribution<double> across(-0.0015, 0.0015);
        for (const Segment2& s : letters()) {
          const Eigen::Vector2d d = s.b - s.a;
          const Eigen::Vector2d n(-d.y() / d.norm(), d.x() / d.norm());
          const int k = static_cast<int>(std::ceil(d.norm() / 0.002));
          for (int i = 0; i <= k; ++i) s_->trace.push_back(s.a + d * (double(i) / k) + n * across(rng));
        }
        s_->erased.assign(s_->trace.size(), 0);
        break;
      }
    }
    for (auto& o : s_->objects)
      if (!o.body->isStaticObject()) o.body->setSleepingThresholds(detail::bs(0.01), detail::bs(0.02));
  }

  [[nodiscard]] bool at_rest(const btRigidBody& b) const noexcept {
    return static_cast<double>(b.getLinearVelocity().length()) < rest_speed &&
           static_cast<double>(b.getAngularVelocity().length()) < rest_angular_speed;
  }

  [[nodiscard]] Verdict evaluate() const {
    std::ostringstream why;
    why.precision(3);
    const double T = table_top_z;
    switch (s_->task) {
      case Task::pencil: {
        const Eigen::Isometry3d cup = pose("cup2");
        const Eigen::Vector3d base = pose("pencil") * Eigen::Vector3d(0, 0, -0.5 * pencil_length);
        const double radial = (base.head<2>() - cup.translation().head<2>()).norm();
        const double height = base.z() - T;
        const bool ok = radial <= cup_inner_radius && height <= cup_height && height >= -0.005;
        why << (ok ? "pencil in cup 2" : "pencil not in cup 2") << ": base " << radial * 100
            << " cm from its axis (inner radius " << cup_inner_radius * 100 << "), " << height * 100
            << " cm above the table (rim " << cup_height * 100 << ")";
        return {ok, why.str()};
      }
      case Task::cubes: {
        std::array<const Object*, 3> c{find("cube0"), find("cube1"), find("cube2")};
        std::sort(c.begin(), c.end(), [](const Object* a, const Object* b) {
          return a->body->getWorldTransform().getOrigin().z() < b->body->getWorldTransform().getOrigin().z();
        });
        bool ok = true;
        for (int i = 0; i < 3; ++i) {
          const Object& o = *c[static_cast<std::size_t>(i)];
          const Eigen::Vector3d p = detail::ev(o.body->getWorldTransform().getOrigin());
          const double want = (0.5 + i) * cube_size;
          const double dz = p.z() - T - want;
          if (std::abs(dz) > tower_height_tolerance) {
            ok = false;
            why << o.name << " at " << (p.z() - T) * 100 << " cm, not " << want * 100 << "; ";
          }
          if (i > 0) {
            const Eigen::Vector3d q = detail::ev(c[static_cast<std::size_t>(i - 1)]->body->getWorldTransform().getOrigin());
            const double off = (p - q).head<2>().norm();
            if (off > 0.5 * cube_size) {
              ok = false;
              why << o.name << " off its support by " << off * 100 << " cm; ";
            }
          }
          if (!at_rest(*o.body)) {
            ok = false;
            why << o.name << " moving; ";
          }
          if (o.held > 0) {
            ok = false;
            why << o.name << " held; ";
          }
        }
        if (ok) why << "the tower of three cubes stands";
        return {ok, why.str()};
      }
      case Task::handover: {
        const Object& toy = *find("toy");
        const Eigen::Vector3d p = detail::ev(toy.body->getWorldTransform().getOrigin());
        const Eigen::Vector2d d = p.head<2>() - drop_zone_center();
        const bool inside = std::abs(d.x()) <= drop_zone_half && std::abs(d.y()) <= drop_zone_half;
        const bool on_table = p.z() - T <= 0.5 * toy_height + 0.01;
        const bool rest = at_rest(*toy.body);
        const bool ok = inside && on_table && rest && toy.held == 0;
        why << (ok ? "toy in the drop zone" : "toy not in the drop zone") << ": offset (" << d.x() * 100 << ", "
            << d.y() * 100 << ") cm of ±" << drop_zone_half * 100 << ", " << (p.z() - T) * 100
            << " cm high" << (rest ? "" : ", moving") << (toy.held ? ", held" : "");
        return {ok, why.str()};
      }
      case Task::cloth: {
        // The near corner points laid onto the far ones, and let go.
        const double d0 = (cloth_corner(0) - cloth_corner(2)).norm();
        const double d1 = (cloth_corner(1) - cloth_corner(3)).norm();
        bool held_any = false;
        for (const auto& o : s_->objects) held_any |= o.held > 0 && o.name.starts_with("cloth");
        const bool ok = d0 <= cloth_tolerance && d1 <= cloth_tolerance && !held_any;
        why << (ok ? "cloth folded" : "cloth not folded") << ": corner points " << d0 * 100 << " and " << d1 * 100
            << " cm from the far corners (≤ " << cloth_tolerance * 100 << ")" << (held_any ? ", held" : "");
        return {ok, why.str()};
      }
      case Task::write: {
        const auto segs = letters();
        const auto& tr = s_->trace;
        bool ok = !tr.empty();
        std::size_t stray = 0;
        for (const auto& p : tr) {
          double best = 1e9;
          for (const auto& s : segs) best = std::min(best, detail::distance_to_segment(p, s));
          if (best > write_tolerance) ++stray;
        }
        const double stray_fraction = tr.empty() ? 1.0 : double(stray) / double(tr.size());
        ok &= stray_fraction <= write_stray;
        double worst = 1.0;
        for (const auto& s : segs) {
          const int k = 100;
          int covered = 0;
          for (int i = 0; i <= k; ++i) {
            const Eigen::Vector2d q = s.a + (s.b - s.a) * (double(i) / k);
            for (const auto& p : tr)
              if ((p - q).norm() <= write_tolerance) {
                ++covered;
                break;
              }
          }
          worst = std::min(worst, double(covered) / (k + 1));
        }
        ok &= worst >= write_coverage;
        why << (ok ? "\"HI\" written" : "\"HI\" not written") << ": " << tr.size() << " trace points, "
            << stray_fraction * 100 << " % stray (≤ " << write_stray * 100 << "), least covered letter stroke "
            << worst * 100 << " % (≥ " << write_coverage * 100 << ")";
        return {ok, why.str()};
      }
      case Task::erase: {
        const auto n = static_cast<double>(s_->erased.size());
        const auto done = static_cast<double>(std::count(s_->erased.begin(), s_->erased.end(), char{1}));
        const double fraction = n > 0 ? done / n : 0.0;
        const bool ok = fraction >= erase_coverage;
        why << (ok ? "\"HI\" erased" : "\"HI\" not erased") << ": " << fraction * 100 << " % of the trace swept (≥ "
            << erase_coverage * 100 << ")";
        return {ok, why.str()};
      }
    }
    return {false, "unknown task"};
  }

  [[nodiscard]] const Object* find(std::string_view name) const noexcept {
    for (const auto& o : s_->objects)
      if (o.name == name) return &o;
    return nullptr;
  }

  std::unique_ptr<State> s_;
};

}  // namespace duet::sim
