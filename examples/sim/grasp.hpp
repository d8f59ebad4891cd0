#pragma once
/// @file
/// Grasping in the simulator, simplified: a grasp is a fixed constraint.
///
/// The simplification (documented for the issue): friction grasps with two
/// rigid fingers are fragile in a game engine (the object slips, jitters or
/// is squeezed out), so a `Grasper` watches the gripper instead. While the
/// gripper is closing and BOTH fingers touch the same movable object (a
/// contact point in the world's manifolds within `contact_tolerance`), it
/// calls the caller's `attach(object)`, which glues the object rigidly to the
/// gripper at their relative pose of that instant; when the gripper opens it
/// calls `detach(object)`. Nothing else about the object changes: it keeps
/// its mass, collides with the world, and falls when released.
///
/// The attach step is generic (a callable), with two ready-made joints:
/// `RigidGraspJoint` (a btFixedConstraint to a btRigidBody, e.g. a kinematic
/// palm in a test) and `MultiBodyGraspJoint` (a btMultiBodyFixedConstraint
/// to a link of the robot's btMultiBody).

#include <memory>

#include <btBulletDynamicsCommon.h>
#include <BulletDynamics/Featherstone/btMultiBody.h>
#include <BulletDynamics/Featherstone/btMultiBodyDynamicsWorld.h>
#include <BulletDynamics/Featherstone/btMultiBodyFixedConstraint.h>
#include <BulletDynamics/Featherstone/btMultiBodyLinkCollider.h>

namespace duet::sim {

enum class GraspEvent { none, grasped, released };

/// The movable rigid body a collision object is, or null (static,
/// kinematic, multibody links and other shapes cannot be grasped).
inline btRigidBody* movable_body(const btCollisionObject* object) noexcept {
  auto* body = const_cast<btRigidBody*>(btRigidBody::upcast(object));
  if (body == nullptr || body->isStaticOrKinematicObject()) return nullptr;
  return body;
}

/// True if `finger` has a contact point with `object` within `tolerance` [m]
/// (penetration counts) in the world's current manifolds.
inline bool touches(const btCollisionWorld& world, const btCollisionObject* finger, const btCollisionObject* object,
                    double tolerance) noexcept {
  const btDispatcher* dispatcher = world.getDispatcher();
  for (int m = 0; m < dispatcher->getNumManifolds(); ++m) {
    const btPersistentManifold* manifold = const_cast<btDispatcher*>(dispatcher)->getManifoldByIndexInternal(m);
    const btCollisionObject* a = manifold->getBody0();
    const btCollisionObject* b = manifold->getBody1();
    if (!((a == finger && b == object) || (a == object && b == finger))) continue;
    for (int p = 0; p < manifold->getNumContacts(); ++p)
      if (static_cast<double>(manifold->getContactPoint(p).getDistance()) <= tolerance) return true;
  }
  return false;
}

/// One gripper's grasp logic (see the file comment). Holds at most one object.
class Grasper {
 public:
  /// A contact within this distance counts as touching [m].
  double contact_tolerance = 0.002;

  /// Call once per simulation step, after the step. `closing`: the gripper
  /// is commanded closed (trigger above half); `finger_a`, `finger_b`: the
  /// two finger collision objects (btMultiBodyLinkCollider of the robot, or
  /// any btCollisionObject); `graspable(const btCollisionObject*) -> bool`
  /// filters the candidates (e.g. TaskScene::is_graspable);
  /// `attach(btRigidBody&) -> bool` makes the joint (false: refused),
  /// `detach(btRigidBody&)` removes it.
  template <class Graspable, class Attach, class Detach>
  GraspEvent update(const btCollisionWorld& world, bool closing, const btCollisionObject* finger_a,
                    const btCollisionObject* finger_b, Graspable&& graspable, Attach&& attach, Detach&& detach) {
    if (held_ != nullptr) {
      if (closing) return GraspEvent::none;
      detach(*held_);
      held_ = nullptr;
      return GraspEvent::released;
    }
    if (!closing) return GraspEvent::none;
    // Candidates: movable objects finger_a touches; grasp one finger_b touches too.
    const btDispatcher* dispatcher = world.getDispatcher();
    for (int m = 0; m < dispatcher->getNumManifolds(); ++m) {
      const btPersistentManifold* manifold = const_cast<btDispatcher*>(dispatcher)->getManifoldByIndexInternal(m);
      const btCollisionObject* other = nullptr;
      if (manifold->getBody0() == finger_a) other = manifold->getBody1();
      else if (manifold->getBody1() == finger_a) other = manifold->getBody0();
      if (other == nullptr) continue;
      btRigidBody* body = movable_body(other);
      if (body == nullptr || !graspable(static_cast<const btCollisionObject*>(body))) continue;
      if (!touches(world, finger_a, body, contact_tolerance) || !touches(world, finger_b, body, contact_tolerance))
        continue;
      if (!attach(*body)) continue;
      held_ = body;
      return GraspEvent::grasped;
    }
    return GraspEvent::none;
  }

  [[nodiscard]] btRigidBody* held() const noexcept { return held_; }

 private:
  btRigidBody* held_ = nullptr;
};

/// A fixed joint from a carrier btRigidBody (a kinematic palm) to the held
/// object, at their relative pose when attached. Added to the world with
/// collisions between the two disabled.
class RigidGraspJoint {
 public:
  void attach(btDiscreteDynamicsWorld& world, btRigidBody& carrier, btRigidBody& object) {
    detach(world);
    const btTransform carrier_T_object = carrier.getWorldTransform().inverse() * object.getWorldTransform();
    btTransform identity;
    identity.setIdentity();
    joint_ = std::make_unique<btFixedConstraint>(carrier, object, carrier_T_object, identity);
    object.setActivationState(DISABLE_DEACTIVATION);
    world.addConstraint(joint_.get(), true);
  }
  void detach(btDiscreteDynamicsWorld& world) {
    if (!joint_) return;
    btRigidBody& object = joint_->getRigidBodyB();
    world.removeConstraint(joint_.get());
    joint_.reset();
    object.forceActivationState(ACTIVE_TAG);
    object.activate(true);
  }
  [[nodiscard]] bool attached() const noexcept { return joint_ != nullptr; }

 private:
  std::unique_ptr<btFixedConstraint> joint_;
};

/// A fixed joint from a link of a btMultiBody (the robot's gripper body,
/// `BulletRobot::gripper_body_link_index`) to the held object, at their
/// relative pose when attached.
class MultiBodyGraspJoint {
 public:
  /// `max_impulse` bounds the joint's impulse per step [N·s] (the grip's strength).
  void attach(btMultiBodyDynamicsWorld& world, btMultiBody& multibody, int link, btRigidBody& object,
              double max_impulse = 10.0) {
    detach(world);
    const btTransform world_T_link = multibody.getLink(link).m_collider != nullptr
                                         ? multibody.getLink(link).m_collider->getWorldTransform()
                                         : multibody.getLink(link).m_cachedWorldTransform;
    const btTransform link_T_object = world_T_link.inverse() * object.getWorldTransform();
    // frameInB = identity, so the joint holds world_R_link · link_R_object = world_R_object.
    joint_ = std::make_unique<btMultiBodyFixedConstraint>(&multibody, link, &object, link_T_object.getOrigin(),
                                                          btVector3(0, 0, 0), link_T_object.getBasis(),
                                                          btMatrix3x3::getIdentity());
    joint_->setMaxAppliedImpulse(static_cast<btScalar>(max_impulse));
    object.setActivationState(DISABLE_DEACTIVATION);
    object_ = &object;
    world.addMultiBodyConstraint(joint_.get());
  }
  void detach(btMultiBodyDynamicsWorld& world) {
    if (!joint_) return;
    world.removeMultiBodyConstraint(joint_.get());
    joint_.reset();
    object_->forceActivationState(ACTIVE_TAG);
    object_->activate(true);
    object_ = nullptr;
  }
  [[nodiscard]] bool attached() const noexcept { return joint_ != nullptr; }

 private:
  std::unique_ptr<btMultiBodyFixedConstraint> joint_;
  btRigidBody* object_ = nullptr;
};

}  // namespace duet::sim
