#pragma once
/// @file
/// The dual-arm robot as one Featherstone `btMultiBody`, built from duet's
/// own model of the URDF (Debian's Bullet has no URDF importer).
///
/// Structure (one fixed base at the root link, the world origin):
/// - the base: every URDF link rigidly attached to the root (base, torso),
///   as one compound collider, classified `torso`;
/// - per arm: its base link (a fixed link), one revolute link per moving
///   joint of duet's chain, each URDF link with collision geometry that is
///   rigidly attached to a chain link (the gripper body) as a fixed link,
///   and two prismatic finger links (Bullet only, not in duet's model).
/// Joint positions are duet's q: the same axes and signs, the link frames
/// placed from the chain's own transforms (so Bullet and duet agree to
/// rounding, tests/test_bullet_robot.cpp).
///
/// Bullet's link frame is the link's centre of mass on its principal axes;
/// `link_world_pose` returns the URDF link frame (the body frame composed
/// with the constant body_T_link).
///
/// Collision shapes: the URDF's `<collision>` primitives as they are
/// (btCylinderShapeZ, btBoxShape, btSphereShape in a btCompoundShape; duet's
/// own distance model turns cylinders into capsules, Bullet keeps cylinders),
/// with a 1 mm collision margin.
///
/// Mass and inertia: the URDF carries no `<inertial>`, so each link gets
/// the mass of its primitives' volume at one uniform density, chosen so that
/// one arm's chain links (base link to bracelet) weigh 8.2 kg, the mass of a
/// Kinova Gen3 7-DoF arm; the gripper body (≈0.86 kg, a Robotiq 2F-85 weighs
/// 0.9 kg) and the fingers get the same density. Inertias are the
/// primitives' own, combined with the parallel-axis theorem.
///
/// Motors: one btMultiBodyJointMotor per arm joint, velocity targets
/// (`command_velocities`), its impulse per step bounded by the URDF effort
/// limit × the time step, with a hold term against the solver's creep
/// (BulletRobotOptions::hold_gain_per_s); Bullet joint-limit constraints on
/// request (`hard_joint_limits`). The fingers have position motors with a bounded
/// speed and force (GripperParams).
///
/// Self-collision: on (btMultiBody::setHasSelfCollision), with the pairs
/// duet's CollisionModel skips filtered out: links of one arm less than two
/// joints apart, geometry that cannot move relative to each other (root and
/// arm bases), the fingers of one gripper, and the allowed list (SRDF).

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <expected>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include <BulletCollision/CollisionShapes/btBoxShape.h>
#include <BulletCollision/CollisionShapes/btCompoundShape.h>
#include <BulletCollision/CollisionShapes/btCylinderShape.h>
#include <BulletCollision/CollisionShapes/btSphereShape.h>
#include <BulletDynamics/Featherstone/btMultiBody.h>
#include <BulletDynamics/Featherstone/btMultiBodyJointLimitConstraint.h>
#include <BulletDynamics/Featherstone/btMultiBodyJointMotor.h>
#include <BulletDynamics/Featherstone/btMultiBodyLinkCollider.h>

#include <duet/collision/collision_model.hpp>
#include <duet/driver/robot_driver.hpp>
#include <duet/model/dual_arm.hpp>
#include <duet/model/urdf.hpp>

#include <sim/sim_world.hpp>

namespace duet::sim {

/// What a collision object is, for counting collisions as the study's
/// Table 4 does. `arm_link` includes the arm base links and the gripper body.
enum class BodyPart : std::uint8_t { none, torso, arm_link, finger };

constexpr std::string_view to_string(BodyPart part) noexcept {
  switch (part) {
    case BodyPart::none: return "none";
    case BodyPart::torso: return "torso";
    case BodyPart::arm_link: return "arm_link";
    case BodyPart::finger: return "finger";
  }
  return "unknown";
}

struct PartOf {
  BodyPart part = BodyPart::none;
  Side side = Side::left;  ///< meaningless for `none` and `torso`
  std::string_view link;   ///< the URDF link name (a finger: "<side>_finger_<k>"), owned by the robot
};

/// A contact of the robot with itself: both parts are the robot's, and not
/// the two fingers of one gripper (which touch when it closes on nothing).
/// Finger against another arm or the torso counts.
constexpr bool is_self_collision(const PartOf& a, const PartOf& b) noexcept {
  if (a.part == BodyPart::none || b.part == BodyPart::none) return false;
  if (a.part == BodyPart::torso && b.part == BodyPart::torso) return false;
  if (a.part == BodyPart::finger && b.part == BodyPart::finger && a.side == b.side) return false;
  return true;
}

/// One touching pair of the world's contact manifolds (points with a
/// negative distance), either of them possibly not the robot's.
struct RobotContact {
  const btCollisionObject* a = nullptr;
  const btCollisionObject* b = nullptr;
  PartOf part_a;
  PartOf part_b;
  bool self = false;       ///< is_self_collision(part_a, part_b)
  int points = 0;          ///< penetrating points in the manifold
  double depth_m = 0.0;    ///< deepest penetration (positive) [m]
  Eigen::Vector3d position_world = Eigen::Vector3d::Zero();  ///< the deepest point, on a [m]
};

/// The Bullet-only parallel gripper of each arm: two fingers at the tool
/// frame that close along tool ±y and reach `finger_length_m` beyond it
/// along tool +z.
struct GripperParams {
  double max_opening_m = 0.085;    ///< between the finger pads [m]
  double finger_length_m = 0.055;  ///< along tool +z [m]
  double finger_width_m = 0.02;    ///< along tool x [m]
  double finger_thickness_m = 0.01;  ///< along tool y [m]
  double max_finger_speed_m_s = 0.1;  ///< per finger, so the opening changes at twice it [m/s]
  double max_force_n = 40.0;          ///< per finger [N]
  double position_gain_per_s = 40.0;  ///< finger speed = gain × position error, then bounded [1/s]
};

struct BulletRobotOptions {
  double arm_mass_kg = 8.2;  ///< one arm's chain links, base to bracelet [kg] (Kinova Gen3 7-DoF)
  /// The arm motors track the commanded velocity plus this gain times the
  /// error to the integral of the commands (as a velocity-controlled
  /// actuator's inner loop does): without it the iterative solver's
  /// residual lets gravity-loaded joints creep (≈0.03 rad/s at 10
  /// iterations). 0 gives pure velocity motors [1/s].
  double hold_gain_per_s = 100.0;
  /// The integral stays within this of the measured position, so a joint
  /// held by a contact does not wind up [rad].
  double max_hold_error_rad = 0.05;
  /// Bullet joint-limit constraints at the URDF position limits of the arm
  /// joints. Off by default: a hard stop in the simulator would hide a
  /// limit the controller overran from the logs that check it.
  bool hard_joint_limits = false;
  double collision_margin_m = 0.001;
  GripperParams gripper;
};

class BulletRobot {
 public:
  using Vec7 = Eigen::Matrix<double, 7, 1>;

  /// Where a URDF link frame sits on the multibody: Bullet link index (−1:
  /// the base) and the constant pose of the URDF frame in that link's
  /// body (centre of mass) frame.
  struct LinkFrame {
    int bullet_link = -1;
    Eigen::Isometry3d body_T_link = Eigen::Isometry3d::Identity();
  };

  /// Builds the robot into `world` at joint positions q0 (grippers open,
  /// motors holding still). `allowed` (an SRDF's list) removes pairs from
  /// self-collision as duet's CollisionModel does. The world must outlive
  /// the robot.
  static std::expected<BulletRobot, std::string> create(SimWorld& world, const UrdfDescription& description,
                                                        const DualArmModel<7>& arms, const Vec7& q0_left,
                                                        const Vec7& q0_right, const AllowedCollisions& allowed = {},
                                                        const BulletRobotOptions& options = {}) {
    if (!q0_left.allFinite() || !q0_right.allFinite()) return std::unexpected(std::string("q0 is not finite"));
    if (!(options.arm_mass_kg > 0.0) || !std::isfinite(options.arm_mass_kg))
      return std::unexpected(std::string("arm_mass_kg must be positive and finite"));
    const GripperParams& g = options.gripper;
    if (!(options.hold_gain_per_s >= 0.0) || !std::isfinite(options.hold_gain_per_s) ||
        !(options.max_hold_error_rad >= 0.0) || !std::isfinite(options.max_hold_error_rad))
      return std::unexpected(std::string("hold_gain_per_s and max_hold_error_rad must be finite and not negative"));
    for (const double v : {g.max_opening_m, g.finger_length_m, g.finger_width_m, g.finger_thickness_m,
                           g.max_finger_speed_m_s, g.max_force_n, g.position_gain_per_s, options.collision_margin_m})
      if (!(v > 0.0) || !std::isfinite(v))
        return std::unexpected(std::string("gripper sizes, speed, force, gain and the margin must be positive"));
    auto state = std::make_unique<State>();
    if (auto built = state->build(world, description, arms, allowed, options); !built)
      return std::unexpected(built.error());
    BulletRobot robot(std::move(state));
    robot.set_positions(q0_left, q0_right);
    for (const Side side : {Side::left, Side::right}) robot.command_gripper(side, 0.0);
    return robot;
  }

  BulletRobot(BulletRobot&&) noexcept = default;
  BulletRobot& operator=(BulletRobot&&) noexcept = default;
  ~BulletRobot() = default;

  /// Velocity targets of the arm motors [rad/s]; a non-finite entry is 0.
  void command_velocities(const Vec7& qd_left, const Vec7& qd_right) noexcept {
    for (const Side side : {Side::left, Side::right}) {
      const Vec7& qd = side == Side::left ? qd_left : qd_right;
      Arm& arm = s_->arms[side == Side::left ? 0 : 1];
      for (int i = 0; i < 7; ++i) {
        const double v = std::isfinite(qd[i]) ? qd[i] : 0.0;
        arm.qd_target[static_cast<std::size_t>(i)] = v;
        arm.motors[static_cast<std::size_t>(i)]->setVelocityTarget(static_cast<btScalar>(v));
      }
    }
  }

  /// The gripper's target: 0 open (max_opening_m) … 1 closed; clamped, a
  /// NaN is ignored.
  void command_gripper(Side side, double closing) noexcept {
    if (std::isnan(closing)) return;
    closing = std::clamp(closing, 0.0, 1.0);
    const double half = 0.5 * (1.0 - closing) * s_->gripper.max_opening_m;
    const double erp = s_->gripper.position_gain_per_s * s_->dt;
    for (btMultiBodyJointMotor* motor : s_->arm(side).finger_motors) {
      motor->setPositionTarget(static_cast<btScalar>(half), 1);
      motor->setErp(static_cast<btScalar>(erp));
    }
  }

  /// Sets the arm joints (velocities zero) and updates every frame and
  /// collider; the fingers keep their positions.
  void set_positions(const Vec7& q_left, const Vec7& q_right) {
    for (const Side side : {Side::left, Side::right}) {
      const Vec7& q = side == Side::left ? q_left : q_right;
      for (int i = 0; i < 7; ++i) {
        const int link = s_->arm(side).joint_links[static_cast<std::size_t>(i)];
        s_->mb->setJointPos(link, static_cast<btScalar>(q[i]));
        s_->mb->setJointVel(link, 0);
        s_->arms[side == Side::left ? 0 : 1].q_hold[static_cast<std::size_t>(i)] = q[i];
      }
    }
    s_->mb->forwardKinematics(s_->scratch_rot, s_->scratch_pos);
    s_->mb->updateCollisionObjectWorldTransforms(s_->scratch_rot, s_->scratch_pos);
  }

  /// Joint positions [rad] and velocities [rad/s] of one arm.
  [[nodiscard]] Vec7 positions(Side side) const noexcept {
    Vec7 q;
    for (int i = 0; i < 7; ++i)
      q[i] = static_cast<double>(s_->mb->getJointPos(s_->arm(side).joint_links[static_cast<std::size_t>(i)]));
    return q;
  }
  [[nodiscard]] Vec7 velocities(Side side) const noexcept {
    Vec7 qd;
    for (int i = 0; i < 7; ++i)
      qd[i] = static_cast<double>(s_->mb->getJointVel(s_->arm(side).joint_links[static_cast<std::size_t>(i)]));
    return qd;
  }
  /// Distance between the finger pads [m], 0 … max_opening_m.
  [[nodiscard]] double gripper_opening(Side side) const noexcept {
    const Arm& arm = s_->arm(side);
    return static_cast<double>(s_->mb->getJointPos(arm.fingers[0]) + s_->mb->getJointPos(arm.fingers[1]));
  }
  /// The same as a closing, 0 open … 1 closed (DualJointState's gripper field).
  [[nodiscard]] double gripper_closing(Side side) const noexcept {
    return std::clamp(1.0 - gripper_opening(side) / s_->gripper.max_opening_m, 0.0, 1.0);
  }

  /// World pose of a URDF link frame (any link on the chains, the root's
  /// links, the gripper bodies), from the multibody's current state; the
  /// identity with NaN translation for an unknown name.
  [[nodiscard]] Eigen::Isometry3d link_world_pose(std::string_view urdf_link_name) const {
    const auto frame = link_frame(urdf_link_name);
    if (!frame) {
      Eigen::Isometry3d bad = Eigen::Isometry3d::Identity();
      bad.translation().setConstant(std::nan(""));
      return bad;
    }
    return body_world_pose(frame->bullet_link) * frame->body_T_link;
  }
  /// The tool frame of one arm (its chain's tip with the chain's tool offset).
  [[nodiscard]] Eigen::Isometry3d tool_world_pose(Side side) const {
    const Arm& arm = s_->arm(side);
    return body_world_pose(arm.tool.bullet_link) * arm.tool.body_T_link;
  }
  [[nodiscard]] std::optional<LinkFrame> link_frame(std::string_view urdf_link_name) const {
    const auto it = s_->frames.find(std::string(urdf_link_name));
    if (it == s_->frames.end()) return std::nullopt;
    return it->second;
  }

  /// What `object` is on this robot (`none` for anything else, or null).
  [[nodiscard]] PartOf classify(const btCollisionObject* object) const noexcept {
    const int index = s_->link_of(object);
    if (index == State::not_ours) return {};
    return s_->links[static_cast<std::size_t>(index + 1)].part;
  }

  /// Every touching manifold of `world` (points with distance < 0, from the
  /// last collision detection, i.e. the last step), classified. Fills `out`.
  void contacts(const SimWorld& world, std::vector<RobotContact>& out) const {
    out.clear();
    const btCollisionDispatcher& dispatcher = world.dispatcher();
    for (int m = 0; m < dispatcher.getNumManifolds(); ++m) {
      const btPersistentManifold* manifold = dispatcher.getManifoldByIndexInternal(m);
      RobotContact contact;
      for (int p = 0; p < manifold->getNumContacts(); ++p) {
        const btManifoldPoint& point = manifold->getContactPoint(p);
        const double distance = static_cast<double>(point.getDistance());
        if (!(distance < 0.0)) continue;
        ++contact.points;
        if (-distance > contact.depth_m) {
          contact.depth_m = -distance;
          const btVector3& x = point.getPositionWorldOnA();
          contact.position_world = {static_cast<double>(x.x()), static_cast<double>(x.y()), static_cast<double>(x.z())};
        }
      }
      if (contact.points == 0) continue;
      contact.a = manifold->getBody0();
      contact.b = manifold->getBody1();
      contact.part_a = classify(contact.a);
      contact.part_b = classify(contact.b);
      contact.self = is_self_collision(contact.part_a, contact.part_b);
      out.push_back(contact);
    }
  }

  [[nodiscard]] btMultiBody* multibody() noexcept { return s_->mb.get(); }
  [[nodiscard]] const btMultiBody* multibody() const noexcept { return s_->mb.get(); }
  /// Bullet link index of finger 0 (tool +y side) or 1 (tool −y side).
  [[nodiscard]] int finger_link_index(Side side, int finger) const noexcept {
    return s_->arm(side).fingers[finger == 0 ? 0 : 1];
  }
  /// The link grasp constraints attach to: the gripper body (the URDF link
  /// with geometry fixed to the last arm link), else the last arm link.
  [[nodiscard]] int gripper_body_link_index(Side side) const noexcept { return s_->arm(side).gripper_body; }
  /// Bullet link index of arm joint i (0…6).
  [[nodiscard]] int joint_link_index(Side side, int joint) const noexcept {
    return s_->arm(side).joint_links[static_cast<std::size_t>(std::clamp(joint, 0, 6))];
  }
  /// The arm masses used [kg]: the chain links of one arm, and the gripper body.
  [[nodiscard]] double arm_mass_kg() const noexcept { return s_->arm_mass; }
  [[nodiscard]] double gripper_mass_kg() const noexcept { return s_->gripper_mass; }
  [[nodiscard]] double density_kg_m3() const noexcept { return s_->density; }

 private:
  struct Primitive {
    CollisionShape shape;
    Eigen::Isometry3d link_T_shape = Eigen::Isometry3d::Identity();
    double volume() const {
      switch (shape.type) {
        case ShapeType::box: return shape.box_size.prod();
        case ShapeType::capsule: return M_PI * shape.radius * shape.radius * shape.length;  // a URDF cylinder
        case ShapeType::sphere: return 4.0 / 3.0 * M_PI * std::pow(shape.radius, 3);
      }
      return 0.0;
    }
    /// Inertia about its centre, in its own frame, for mass m [kg·m²].
    Eigen::Vector3d inertia(double m) const {
      switch (shape.type) {
        case ShapeType::box: {
          const Eigen::Vector3d s2 = shape.box_size.cwiseAbs2();
          return m / 12.0 * Eigen::Vector3d(s2.y() + s2.z(), s2.x() + s2.z(), s2.x() + s2.y());
        }
        case ShapeType::capsule: {
          const double r2 = shape.radius * shape.radius, l2 = shape.length * shape.length;
          return Eigen::Vector3d(m * (3 * r2 + l2) / 12.0, m * (3 * r2 + l2) / 12.0, m * r2 / 2.0);
        }
        case ShapeType::sphere: return Eigen::Vector3d::Constant(0.4 * m * shape.radius * shape.radius);
      }
      return Eigen::Vector3d::Zero();
    }
  };

  enum class Kind : std::uint8_t { base, fixed, revolute, prismatic };

  /// One entry per Bullet link (index + 1; 0 is the base).
  struct LinkInfo {
    std::string name;                 ///< the URDF link (a finger: its own name)
    std::vector<std::string> urdf_links;  ///< every URDF link whose geometry it carries
    PartOf part;
    Kind kind = Kind::base;
    int parent = -1;                  ///< Bullet index of the parent
    int rank = -1;                    ///< moving joints from its arm base (fingers: 7); the base: −2
    bool moves = false;               ///< false for the base and the arm base links
    Eigen::Isometry3d parent_T_link0 = Eigen::Isometry3d::Identity();  ///< URDF frames, at q = 0
    Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  ///< in the link frame
    std::vector<Primitive> primitives;  ///< in the link frame
    double mass = 0.0;
    Eigen::Vector3d inertia = Eigen::Vector3d::Zero();  ///< principal, in the body frame
    Eigen::Isometry3d link_T_body = Eigen::Isometry3d::Identity();
    double lower = -INFINITY, upper = INFINITY, effort = 0.0;
  };

  struct Arm {
    std::array<int, 7> joint_links{};
    std::array<int, 2> fingers{};
    int base = -1;
    int gripper_body = -1;
    LinkFrame tool;
    std::array<btMultiBodyJointMotor*, 7> motors{};
    std::array<btMultiBodyJointMotor*, 2> finger_motors{};
    std::array<double, 7> qd_target{};  ///< [rad/s]
    std::array<double, 7> q_hold{};     ///< the integral of qd_target [rad]
  };

  struct State {
    static constexpr int not_ours = -100;

    btMultiBodyDynamicsWorld* world = nullptr;
    int filter_id = 0;
    detail::PreStepHooks* hooks = nullptr;
    int hook_id = 0;
    double hold_gain = 0.0, max_hold_error = 0.0;
    double dt = 1e-3;
    GripperParams gripper;
    double density = 0.0, arm_mass = 0.0, gripper_mass = 0.0;
    std::vector<LinkInfo> links;  // index + 1
    std::vector<std::uint8_t> may_collide;  // (links × links)
    std::unordered_map<std::string, LinkFrame> frames;
    std::array<Arm, 2> arms;
    std::unique_ptr<btMultiBody> mb;
    std::vector<std::unique_ptr<btCollisionShape>> shapes;
    std::vector<std::unique_ptr<btMultiBodyLinkCollider>> colliders;
    std::vector<std::unique_ptr<btMultiBodyConstraint>> constraints;
    btAlignedObjectArray<btQuaternion> scratch_rot;
    btAlignedObjectArray<btVector3> scratch_pos;

    State() = default;
    State(const State&) = delete;
    State& operator=(const State&) = delete;

    ~State() {
      if (world == nullptr) return;
      for (auto& c : constraints) world->removeMultiBodyConstraint(c.get());
      for (auto& c : colliders) world->removeCollisionObject(c.get());
      if (mb) world->removeMultiBody(mb.get());
      if (filter_chain != nullptr) filter_chain->remove(filter_id);
      if (hooks != nullptr) hooks->remove(hook_id);
    }
    detail::FilterChain* filter_chain = nullptr;

    [[nodiscard]] const Arm& arm(Side side) const noexcept { return arms[side == Side::left ? 0 : 1]; }

    /// Bullet link index of one of our colliders (−1 the base), else not_ours.
    [[nodiscard]] int link_of(const btCollisionObject* object) const noexcept {
      if (object == nullptr) return not_ours;
      const btMultiBodyLinkCollider* collider = btMultiBodyLinkCollider::upcast(object);
      if (collider == nullptr || collider->m_multiBody != mb.get()) return not_ours;
      return collider->m_link;
    }

    int add_link(LinkInfo info) {
      links.push_back(std::move(info));
      return static_cast<int>(links.size()) - 2;
    }
    LinkInfo& info(int bullet_link) { return links[static_cast<std::size_t>(bullet_link + 1)]; }

    std::expected<void, std::string> build(SimWorld& sim_world, const UrdfDescription& description,
                                           const DualArmModel<7>& model, const AllowedCollisions& allowed,
                                           const BulletRobotOptions& options) {
      dt = sim_world.time_step_s();
      gripper = options.gripper;
      const std::string root = model.root_link;

      // The base: the root link's frame is the world's, and its body frame too.
      LinkInfo base;
      base.name = root;
      base.part = PartOf{BodyPart::torso, Side::left, {}};
      base.rank = -2;
      links.push_back(std::move(base));

      // Per arm: its base link, then one link per moving joint.
      for (const Side side : {Side::left, Side::right}) {
        Arm& arm = arms[side == Side::left ? 0 : 1];
        const Chain<7>& chain = side == Side::left ? model.left : model.right;
        const auto bodies = chain.bodies();
        LinkInfo arm_base;
        arm_base.name = chain.base_link();
        arm_base.kind = Kind::fixed;
        arm_base.parent = -1;
        arm_base.rank = -1;
        arm_base.parent_T_link0 = side == Side::left ? model.root_T_left_base : model.root_T_right_base;
        arm_base.part = PartOf{BodyPart::arm_link, side, {}};
        arm.base = add_link(std::move(arm_base));
        int previous = arm.base;
        Eigen::Isometry3d previous_joint_T_link = Eigen::Isometry3d::Identity();  // the base's aligned frame is its link frame
        for (int i = 0; i < 7; ++i) {
          const Body* mover = nullptr;
          for (const Body& body : bodies)
            if (body.joint == i) {
              mover = &body;
              break;
            }
          if (mover == nullptr) return std::unexpected("joint " + std::to_string(i) + " of the " +
                                                       std::string(to_string(side)) + " arm carries no link");
          const Joint& joint = chain.joint(i);
          if (joint.type == JointType::prismatic)
            return std::unexpected("prismatic arm joints are not supported ('" + joint.name + "')");
          LinkInfo link;
          link.name = mover->link;
          link.kind = Kind::revolute;
          link.parent = previous;
          link.rank = i;
          link.moves = true;
          link.part = PartOf{BodyPart::arm_link, side, {}};
          // parent link → this link at q = 0, from duet's aligned joint frames.
          link.parent_T_link0 = previous_joint_T_link.inverse() * chain.prev_T_joint(i) * mover->joint_T_link;
          link.axis = mover->joint_T_link.linear().transpose() * Eigen::Vector3d::UnitZ();
          link.lower = joint.limits.lower;
          link.upper = joint.limits.upper;
          link.effort = joint.limits.effort;
          previous = add_link(std::move(link));
          arm.joint_links[static_cast<std::size_t>(i)] = previous;
          previous_joint_T_link = mover->joint_T_link;
        }
        // Every chain body's frame on its Bullet link (link frame, for now: body frames come later).
        for (const Body& body : bodies) {
          const int carrier = body.joint < 0 ? arm.base : arm.joint_links[static_cast<std::size_t>(body.joint)];
          const Eigen::Isometry3d carrier_joint_T_link =
              body.joint < 0 ? Eigen::Isometry3d::Identity()
                             : mover_joint_T_link(bodies, body.joint);
          frames[body.link] = LinkFrame{carrier, carrier_joint_T_link.inverse() * body.joint_T_link};
        }
        arm.tool = frames.at(chain.tip_link());
        arm.tool.body_T_link = arm.tool.body_T_link * chain.tip_T_tool();
      }

      // Geometry: chain links carry their own, links rigid to a chain link
      // become fixed links, links rigid to the root go to the base.
      std::vector<std::string> names = description.link_names();
      std::sort(names.begin(), names.end());
      for (const std::string& name : names)
        if (auto root_T_link = description.fixed_transform(root, name); root_T_link && !frames.contains(name))
          frames[name] = LinkFrame{-1, *root_T_link};
      for (const std::string& name : names) {
        const auto link = description.urdf().getLink(name);
        std::vector<Primitive> primitives;
        for (const auto& collision : link->collision_array) {
          if (!collision || !collision->geometry) continue;
          auto shape = shape_from_urdf(*collision);  // a cylinder stays one here: see Primitive
          if (!shape) return std::unexpected("link '" + name + "': " + shape.error().why);
          primitives.push_back(Primitive{shape->shape, shape->link_T_shape});
        }
        if (primitives.empty()) continue;
        if (const auto it = frames.find(name); it != frames.end()) {
          // On a Bullet link already (frames still hold link_T_urdf here).
          LinkInfo& carrier = info(it->second.bullet_link);
          for (Primitive p : primitives) {
            p.link_T_shape = it->second.body_T_link * p.link_T_shape;
            carrier.primitives.push_back(p);
          }
          carrier.urdf_links.push_back(name);
          continue;
        }
        // Rigid to a chain link: a fixed link of its own, on the nearest body from the tip.
        bool placed = false;
        for (const Side side : {Side::left, Side::right}) {
          const Chain<7>& chain = side == Side::left ? model.left : model.right;
          const auto bodies = chain.bodies();
          for (std::size_t b = bodies.size(); b-- > 0 && !placed;) {
            const auto body_T_link = description.fixed_transform(bodies[b].link, name);
            if (!body_T_link) continue;
            const LinkFrame& body_frame = frames.at(bodies[b].link);
            LinkInfo fixed;
            fixed.name = name;
            fixed.urdf_links = {name};
            fixed.kind = Kind::fixed;
            fixed.parent = body_frame.bullet_link;
            fixed.rank = info(body_frame.bullet_link).rank;
            fixed.moves = info(body_frame.bullet_link).moves;
            fixed.part = PartOf{BodyPart::arm_link, side, {}};
            fixed.parent_T_link0 = body_frame.body_T_link * *body_T_link;
            fixed.primitives = primitives;
            const int index = add_link(std::move(fixed));
            frames[name] = LinkFrame{index, Eigen::Isometry3d::Identity()};
            placed = true;
          }
          if (placed) break;
        }
        if (!placed)
          return std::unexpected("link '" + name + "' is on neither arm and not rigidly attached to '" + root + "'");
      }

      // Grippers: the fixed link on the last arm link (if one), two fingers at the tool frame.
      for (const Side side : {Side::left, Side::right}) {
        Arm& arm = arms[side == Side::left ? 0 : 1];
        const int last = arm.joint_links[6];
        arm.gripper_body = last;
        int candidates = 0;
        for (std::size_t k = 1; k < links.size(); ++k)
          if (links[k].kind == Kind::fixed && links[k].parent == last) {
            arm.gripper_body = static_cast<int>(k) - 1;
            ++candidates;
          }
        if (candidates > 1) arm.gripper_body = last;
        // tool frame in the gripper body's link frame
        const LinkFrame tool_on_last = arm.tool;  // link frame of `last`
        const Eigen::Isometry3d gripper_T_tool =
            arm.gripper_body == last ? tool_on_last.body_T_link
                                     : info(arm.gripper_body).parent_T_link0.inverse() * tool_on_last.body_T_link;
        for (int k = 0; k < 2; ++k) {
          const double sign = k == 0 ? 1.0 : -1.0;
          LinkInfo finger;
          finger.name = std::string(to_string(side)) + "_finger_" + std::to_string(k);
          finger.urdf_links = {};
          finger.kind = Kind::prismatic;
          finger.parent = arm.gripper_body;
          finger.rank = 7;
          finger.moves = true;
          finger.part = PartOf{BodyPart::finger, side, {}};
          finger.parent_T_link0 = gripper_T_tool;
          finger.axis = Eigen::Vector3d(0, sign, 0);
          finger.lower = 0.0;
          finger.upper = 0.5 * gripper.max_opening_m;
          finger.effort = gripper.max_force_n;
          Primitive pad;
          pad.shape.type = ShapeType::box;
          pad.shape.box_size = {gripper.finger_width_m, gripper.finger_thickness_m, gripper.finger_length_m};
          pad.link_T_shape.translation() = Eigen::Vector3d(0, sign * 0.5 * gripper.finger_thickness_m,
                                                           0.5 * gripper.finger_length_m);
          finger.primitives = {pad};
          arm.fingers[static_cast<std::size_t>(k)] = add_link(std::move(finger));
        }
      }
      for (LinkInfo& l : links) {
        l.part.link = l.name;  // views into strings that no longer move
        if (l.urdf_links.empty()) l.urdf_links = {l.name};
      }

      // Mass: one density for everything, from the left arm's chain links.
      double arm_volume = 0.0;
      for (std::size_t k = 1; k < links.size(); ++k) {
        const LinkInfo& l = links[k];
        const bool chain_link = l.kind == Kind::revolute || static_cast<int>(k) - 1 == arms[0].base;
        if (chain_link && l.part.side == Side::left && l.part.part == BodyPart::arm_link)
          for (const Primitive& p : l.primitives) arm_volume += p.volume();
      }
      if (!(arm_volume > 0.0)) return std::unexpected(std::string("the left arm has no collision geometry to weigh"));
      density = options.arm_mass_kg / arm_volume;
      arm_mass = options.arm_mass_kg;
      for (LinkInfo& l : links) mass_properties(l);
      gripper_mass = info(arms[0].gripper_body).mass;

      // Body frames are known now: URDF frames in body frames.
      for (auto& [name, frame] : frames) frame.body_T_link = info(frame.bullet_link).link_T_body.inverse() * frame.body_T_link;
      for (Arm& arm : arms) arm.tool.body_T_link = info(arm.tool.bullet_link).link_T_body.inverse() * arm.tool.body_T_link;

      return assemble(sim_world, allowed, options);
    }

    /// q_hold += qd_target·dt, kept near q; the motor's target velocity is
    /// then qd_target + hold_gain·(q_hold − q) (Bullet's motor row:
    /// kp·erp·(q* − q)/dt + v + kd·(v* − v), with kp = kd = 1, erp = gain·dt).
    void update_hold(double step_s) noexcept {
      for (Arm& arm : arms)
        for (std::size_t i = 0; i < 7; ++i) {
          const double q = static_cast<double>(mb->getJointPos(arm.joint_links[i]));
          arm.q_hold[i] = std::clamp(arm.q_hold[i] + arm.qd_target[i] * step_s, q - max_hold_error, q + max_hold_error);
          arm.motors[i]->setPositionTarget(static_cast<btScalar>(arm.q_hold[i]), 1);
          arm.motors[i]->setErp(static_cast<btScalar>(hold_gain * step_s));
        }
    }

    static Eigen::Isometry3d mover_joint_T_link(std::span<const Body> bodies, int joint) {
      for (const Body& body : bodies)
        if (body.joint == joint) return body.joint_T_link;
      return Eigen::Isometry3d::Identity();
    }

    void mass_properties(LinkInfo& l) const {
      if (l.kind == Kind::base) return;
      double m = 0.0;
      Eigen::Vector3d c = Eigen::Vector3d::Zero();
      for (const Primitive& p : l.primitives) {
        const double mi = density * p.volume();
        m += mi;
        c += mi * p.link_T_shape.translation();
      }
      if (!(m > 0.0)) {  // a link without geometry: a small point-like mass
        l.mass = 0.01;
        l.inertia = Eigen::Vector3d::Constant(1e-6);
        l.link_T_body = Eigen::Isometry3d::Identity();
        return;
      }
      c /= m;
      Eigen::Matrix3d I = Eigen::Matrix3d::Zero();
      for (const Primitive& p : l.primitives) {
        const double mi = density * p.volume();
        const Eigen::Matrix3d R = p.link_T_shape.linear();
        const Eigen::Vector3d d = p.link_T_shape.translation() - c;
        I += R * p.inertia(mi).asDiagonal() * R.transpose() +
             mi * (d.squaredNorm() * Eigen::Matrix3d::Identity() - d * d.transpose());
      }
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(0.5 * (I + I.transpose()));
      Eigen::Matrix3d V = eig.eigenvectors();
      if (V.determinant() < 0.0) V.col(2) = -V.col(2);
      l.mass = m;
      l.inertia = eig.eigenvalues().cwiseMax(1e-9);
      l.link_T_body = Eigen::Isometry3d::Identity();
      l.link_T_body.linear() = V;
      l.link_T_body.translation() = c;
    }

    static btVector3 bt(const Eigen::Vector3d& v) {
      return btVector3(static_cast<btScalar>(v.x()), static_cast<btScalar>(v.y()), static_cast<btScalar>(v.z()));
    }
    static btQuaternion bt_quaternion(const Eigen::Matrix3d& R) {
      const Eigen::Quaterniond q(R);
      return btQuaternion(static_cast<btScalar>(q.x()), static_cast<btScalar>(q.y()), static_cast<btScalar>(q.z()),
                          static_cast<btScalar>(q.w()));
    }
    static btTransform bt_transform(const Eigen::Isometry3d& T) {
      return btTransform(bt_quaternion(T.linear()), bt(T.translation()));
    }

    std::expected<void, std::string> assemble(SimWorld& sim_world, const AllowedCollisions& allowed,
                                              const BulletRobotOptions& options) {
      const int n = static_cast<int>(links.size()) - 1;
      mb = std::make_unique<btMultiBody>(n, btScalar(1), btVector3(1, 1, 1), true, false);
      mb->setBaseWorldTransform(btTransform::getIdentity());
      for (int i = 0; i < n; ++i) {
        const LinkInfo& l = info(i);
        const LinkInfo& p = info(l.parent);
        // Bullet's frames are the bodies': parent body Bp, this body B; the pivot is this link's origin.
        const Eigen::Isometry3d parentBody_T_link0 = p.link_T_body.inverse() * l.parent_T_link0;
        const Eigen::Matrix3d Bp_R_B = parentBody_T_link0.linear() * l.link_T_body.linear();
        const btQuaternion rot_parent_to_this = bt_quaternion(Bp_R_B.transpose());
        const btVector3 parent_com_to_pivot = bt(parentBody_T_link0.translation());
        const btVector3 pivot_to_com = bt(l.link_T_body.linear().transpose() * l.link_T_body.translation());
        const btVector3 axis = bt(l.link_T_body.linear().transpose() * l.axis);
        const btVector3 inertia = bt(l.inertia);
        const auto mass = static_cast<btScalar>(l.mass);
        switch (l.kind) {
          case Kind::fixed:
            mb->setupFixed(i, mass, inertia, l.parent, rot_parent_to_this, parent_com_to_pivot, pivot_to_com);
            break;
          case Kind::revolute:
            mb->setupRevolute(i, mass, inertia, l.parent, rot_parent_to_this, axis, parent_com_to_pivot, pivot_to_com,
                              true);
            break;
          case Kind::prismatic:
            mb->setupPrismatic(i, mass, inertia, l.parent, rot_parent_to_this, axis, parent_com_to_pivot,
                               pivot_to_com, true);
            break;
          case Kind::base: return std::unexpected(std::string("internal: a second base"));
        }
      }
      mb->finalizeMultiDof();
      mb->setHasSelfCollision(true);
      mb->setCanSleep(false);
      for (const Arm& arm : arms)
        for (const int f : arm.fingers) mb->setJointPos(f, static_cast<btScalar>(0.5 * gripper.max_opening_m));

      // Which links may touch: duet's CollisionModel rules.
      may_collide.assign(static_cast<std::size_t>((n + 1) * (n + 1)), 0);
      for (int a = -1; a < n; ++a)
        for (int b = -1; b < n; ++b) {
          const LinkInfo& la = info(a);
          const LinkInfo& lb = info(b);
          bool ok = a != b && (la.moves || lb.moves);
          const bool same_arm = la.part.part != BodyPart::torso && lb.part.part != BodyPart::torso &&
                                la.part.side == lb.part.side;
          if (ok && same_arm && std::abs(la.rank - lb.rank) < 2) ok = false;
          if (ok && la.part.part == BodyPart::finger && lb.part.part == BodyPart::finger && same_arm) ok = false;
          if (ok) {
            bool all_allowed = true;
            for (const std::string& ua : la.urdf_links)
              for (const std::string& ub : lb.urdf_links) all_allowed = all_allowed && allowed.allowed(ua, ub);
            if (all_allowed) ok = false;
          }
          may_collide[static_cast<std::size_t>((a + 1) * (n + 1) + (b + 1))] = ok ? 1 : 0;
        }
      world = &sim_world.world();
      filter_chain = &sim_world.filter_chain();
      const State* self = this;
      filter_id = filter_chain->add([self, n](const btCollisionObject* a, const btCollisionObject* b) {
        const int la = self->link_of(a), lb = self->link_of(b);
        if (la == not_ours || lb == not_ours) return true;
        return self->may_collide[static_cast<std::size_t>((la + 1) * (n + 1) + (lb + 1))] != 0;
      });

      // The arm motors' hold term, before every step.
      hold_gain = options.hold_gain_per_s;
      max_hold_error = options.max_hold_error_rad;
      if (hold_gain > 0.0) {
        hooks = &sim_world.pre_step_hooks();
        State* mutable_self = this;
        hook_id = hooks->add([mutable_self](double step_s) { mutable_self->update_hold(step_s); });
      }

      // Colliders.
      for (int i = -1; i < n; ++i) {
        const LinkInfo& l = info(i);
        if (l.primitives.empty()) continue;
        auto compound = std::make_unique<btCompoundShape>();
        for (const Primitive& p : l.primitives) {
          std::unique_ptr<btCollisionShape> shape;
          switch (p.shape.type) {
            case ShapeType::box: shape = std::make_unique<btBoxShape>(bt(0.5 * p.shape.box_size)); break;
            case ShapeType::capsule:
              shape = std::make_unique<btCylinderShapeZ>(
                  bt(Eigen::Vector3d(p.shape.radius, p.shape.radius, 0.5 * p.shape.length)));
              break;
            case ShapeType::sphere: shape = std::make_unique<btSphereShape>(static_cast<btScalar>(p.shape.radius)); break;
          }
          shape->setMargin(static_cast<btScalar>(options.collision_margin_m));
          compound->addChildShape(bt_transform(l.link_T_body.inverse() * p.link_T_shape), shape.get());
          shapes.push_back(std::move(shape));
        }
        auto collider = std::make_unique<btMultiBodyLinkCollider>(mb.get(), i);
        collider->setCollisionShape(compound.get());
        shapes.push_back(std::move(compound));
        const bool fixed = !l.moves;
        const int group = fixed ? btBroadphaseProxy::StaticFilter : btBroadphaseProxy::DefaultFilter;
        const int mask = fixed ? (btBroadphaseProxy::AllFilter ^ btBroadphaseProxy::StaticFilter)
                               : btBroadphaseProxy::AllFilter;
        world->addCollisionObject(collider.get(), group, mask);
        if (i < 0) mb->setBaseCollider(collider.get());
        else mb->getLink(i).m_collider = collider.get();
        colliders.push_back(std::move(collider));
      }
      world->addMultiBody(mb.get());

      // Motors and limits.
      for (Arm& arm : arms) {
        for (int j = 0; j < 7; ++j) {
          const int link = arm.joint_links[static_cast<std::size_t>(j)];
          const LinkInfo& l = info(link);
          auto motor = std::make_unique<btMultiBodyJointMotor>(mb.get(), link, btScalar(0),
                                                               static_cast<btScalar>(l.effort * dt));
          arm.motors[static_cast<std::size_t>(j)] = motor.get();
          world->addMultiBodyConstraint(motor.get());
          constraints.push_back(std::move(motor));
          if (options.hard_joint_limits && std::isfinite(l.lower) && std::isfinite(l.upper)) {
            auto limit = std::make_unique<btMultiBodyJointLimitConstraint>(
                mb.get(), link, static_cast<btScalar>(l.lower), static_cast<btScalar>(l.upper));
            world->addMultiBodyConstraint(limit.get());
            constraints.push_back(std::move(limit));
          }
        }
        for (int k = 0; k < 2; ++k) {
          const int link = arm.fingers[static_cast<std::size_t>(k)];
          auto motor = std::make_unique<btMultiBodyJointMotor>(mb.get(), link, btScalar(0),
                                                               static_cast<btScalar>(gripper.max_force_n * dt));
          motor->setRhsClamp(static_cast<btScalar>(gripper.max_finger_speed_m_s));
          arm.finger_motors[static_cast<std::size_t>(k)] = motor.get();
          world->addMultiBodyConstraint(motor.get());
          constraints.push_back(std::move(motor));
          auto limit = std::make_unique<btMultiBodyJointLimitConstraint>(
              mb.get(), link, btScalar(0), static_cast<btScalar>(0.5 * gripper.max_opening_m));
          world->addMultiBodyConstraint(limit.get());
          constraints.push_back(std::move(limit));
        }
      }
      return {};
    }
  };

  explicit BulletRobot(std::unique_ptr<State> state) : s_(std::move(state)) {}

  [[nodiscard]] Eigen::Isometry3d body_world_pose(int bullet_link) const {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    if (bullet_link < 0) {
      const btTransform t = s_->mb->getBaseWorldTransform();
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) T(r, c) = static_cast<double>(t.getBasis()[r][c]);
        T(r, 3) = static_cast<double>(t.getOrigin()[r]);
      }
      return T;
    }
    const btMatrix3x3 R = s_->mb->localFrameToWorld(bullet_link, btMatrix3x3::getIdentity());
    const btVector3 p = s_->mb->localPosToWorld(bullet_link, btVector3(0, 0, 0));
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) T(r, c) = static_cast<double>(R[r][c]);
      T(r, 3) = static_cast<double>(p[r]);
    }
    return T;
  }

  std::unique_ptr<State> s_;
};

}  // namespace duet::sim
