#pragma once
/// @file
/// Simulated sensors cast in the Bullet scene (issue 13): a rotating
/// multi-beam LiDAR, a 360° (equirectangular) colour camera and a stereo
/// camera's registered depth and colour grids, with the surface colours
/// they see and a scheduler the episode loop polls once per simulated tick.
///
/// Frames: `base` is the robot's base = the simulator's world frame (z up,
/// metres). LiDAR frame x forward, y left, z up; the 360° camera's frame the
/// same (perception_api.md: the image's centre column looks along +x, left
/// of it is +y, the top row looks up); the stereo camera's optical frame x
/// right, y down, z forward, depth = z.
///
/// Ray casting (`SceneRayCaster`): Bullet's broadphase (btDbvtBroadphase's
/// tree, through `btBroadphaseInterface::rayTest`) picks the candidate
/// objects; the exact ray–shape intersection follows in closed form for the
/// shapes the scene and the robot are made of (box, sphere, cylinder,
/// capsule, static plane, compounds of them), and falls back to Bullet's
/// `rayTestSingle` for any other shape. Bullet's own narrowphase (a convex
/// cast) is approximate: it reports hits up to the shape's margin outside it
/// (rays passing 4 cm above the table's edge hit the table; test_sim_sensors
/// counts them) and misses ranges by up to ~1e-3 m; the closed forms are
/// exact to rounding, and several times faster. Surfaces are seen from outside only: a ray that starts
/// inside a shape passes through it (a sensor mounted inside a collider does
/// not see that collider). The broadphase's bounds are the ones of the last
/// `SimWorld::step()` (or `updateAabbs()`): poll after stepping.
///
/// The floor: the scene has no floor body, so the caster adds a plane
/// z = floor_z_m (default 0, where the robot's base stands) seen from above,
/// for the sensors only (nothing collides with it).
///
/// Determinism: the same world, configs and seeds give bit-identical
/// outputs (the noise comes from std::mt19937_64 seeded by the config, drawn
/// in ray order).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <expected>
#include <functional>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include <BulletCollision/BroadphaseCollision/btBroadphaseInterface.h>
#include <BulletCollision/CollisionDispatch/btCollisionWorld.h>
#include <BulletCollision/CollisionShapes/btBoxShape.h>
#include <BulletCollision/CollisionShapes/btCapsuleShape.h>
#include <BulletCollision/CollisionShapes/btCompoundShape.h>
#include <BulletCollision/CollisionShapes/btCylinderShape.h>
#include <BulletCollision/CollisionShapes/btSphereShape.h>
#include <BulletCollision/CollisionShapes/btStaticPlaneShape.h>

#include <duet/core/input_error.hpp>
#include <duet/perception/equirectangular.hpp>
#include <duet/perception/image.hpp>
#include <duet/perception/pinhole.hpp>
#include <duet/perception/point_cloud.hpp>

#include <sim/bullet_robot.hpp>
#include <sim/task_scene.hpp>

namespace duet::sim {

static_assert(std::is_same_v<btScalar, double>, "the simulated sensors need Bullet's double precision (duet::bullet)");

using perception::Rgb8;

// ---------------------------------------------------------------------------
// Surface colours

/// The palette. Left and right arms are blue and orange (their fingers a
/// darker shade of the same), the torso grey; the table a 5 cm checkerboard
/// of two woods in its own x–y plane; the floor a 0.5 m checkerboard of two
/// greys; anything the palette does not know is magenta (`unknown`).
struct SurfaceColours {
  Rgb8 sky{150, 200, 235};        ///< a ray that hits nothing
  Rgb8 unknown{255, 0, 255};      ///< an object the palette was not told about
  Rgb8 floor_light{170, 170, 170}, floor_dark{110, 110, 110};
  double floor_square_m = 0.5;    ///< the floor's checkerboard [m], > 0
  Rgb8 table_light{222, 184, 135}, table_dark{139, 90, 43};
  double table_square_m = 0.05;   ///< the table top's checkerboard [m], > 0
  Rgb8 torso{128, 128, 140};
  Rgb8 left_arm{40, 90, 220}, left_finger{20, 40, 120};
  Rgb8 right_arm{240, 130, 20}, right_finger{140, 70, 10};
  // The task scene's objects, by name (TaskScene::body).
  Rgb8 cup{240, 240, 230};        ///< cup1, cup2
  Rgb8 pencil{250, 210, 0};
  Rgb8 cube0{220, 30, 30}, cube1{30, 180, 60}, cube2{30, 60, 200};
  Rgb8 toy{150, 40, 160};
  Rgb8 holder{60, 60, 60};
  Rgb8 pen{20, 20, 20};
  Rgb8 sponge{190, 230, 60};
  Rgb8 cloth{90, 200, 210};       ///< cloth_<row>_<col>
  Rgb8 cloth_tab{20, 110, 120};   ///< cloth_tab_<k>
};

/// Maps a ray hit (the object and the world point) to its colour. Entries
/// are per collision object, solid or a checkerboard in the object's own x–y
/// plane (it moves with the object). Building it allocates; looking up does not.
class SurfacePalette {
 public:
  SurfacePalette() = default;
  explicit SurfacePalette(const SurfaceColours& colours) : colours_(colours) {}

  /// The task scene's bodies by name and every collider of the robot.
  [[nodiscard]] static SurfacePalette for_scene(const TaskScene& scene, const BulletRobot& robot,
                                                const SurfaceColours& colours = {}) {
    SurfacePalette p(colours);
    p.add_scene(scene);
    p.add_robot(robot);
    return p;
  }

  /// Every body of `scene`, coloured by its name (see SurfaceColours); a
  /// name it does not know gets `unknown`.
  void add_scene(const TaskScene& scene) {
    const SurfaceColours& c = colours_;
    for (const btRigidBody* body : scene.bodies()) {
      const std::string name = scene.name_of(body);
      const std::string_view n = name;
      if (n == "table") {
        set_checker(body, c.table_light, c.table_dark, c.table_square_m);
        continue;
      }
      Rgb8 colour = c.unknown;
      if (n == "cup1" || n == "cup2") colour = c.cup;
      else if (n == "pencil") colour = c.pencil;
      else if (n == "cube0") colour = c.cube0;
      else if (n == "cube1") colour = c.cube1;
      else if (n == "cube2") colour = c.cube2;
      else if (n == "toy") colour = c.toy;
      else if (n == "holder") colour = c.holder;
      else if (n == "pen") colour = c.pen;
      else if (n == "sponge") colour = c.sponge;
      else if (n.starts_with("cloth_tab_")) colour = c.cloth_tab;
      else if (n.starts_with("cloth_")) colour = c.cloth;
      set_solid(body, colour);
    }
  }

  /// Every collider of the robot's multibody, by part and side.
  void add_robot(const BulletRobot& robot) {
    const btMultiBody& mb = *robot.multibody();
    for (int i = -1; i < mb.getNumLinks(); ++i) {
      const btCollisionObject* collider = i < 0 ? mb.getBaseCollider() : mb.getLink(i).m_collider;
      if (collider == nullptr) continue;
      const PartOf part = robot.classify(collider);
      const bool left = part.side == Side::left;
      switch (part.part) {
        case BodyPart::none: break;
        case BodyPart::torso: set_solid(collider, colours_.torso); break;
        case BodyPart::arm_link: set_solid(collider, left ? colours_.left_arm : colours_.right_arm); break;
        case BodyPart::finger: set_solid(collider, left ? colours_.left_finger : colours_.right_finger); break;
      }
    }
  }

  /// `object` is `colour` all over (replaces an earlier entry).
  void set_solid(const btCollisionObject* object, Rgb8 colour) { set({object, colour, colour, 0.0}); }
  /// `object` is a checkerboard of `square_m` squares in its own x–y plane:
  /// square (i, j) = (floor(x / s), floor(y / s)) is `even` when i + j is even.
  void set_checker(const btCollisionObject* object, Rgb8 even, Rgb8 odd, double square_m) {
    set({object, even, odd, square_m > 0.0 && std::isfinite(square_m) ? square_m : 0.0});
  }

  /// The colour of `object` at `point_world`; `unknown` for an object the
  /// palette does not know (or null).
  [[nodiscard]] Rgb8 colour(const btCollisionObject* object, const Eigen::Vector3d& point_world) const noexcept {
    const auto it = std::lower_bound(entries_.begin(), entries_.end(), object,
                                     [](const Entry& e, const btCollisionObject* o) { return less(e.object, o); });
    if (it == entries_.end() || it->object != object) return colours_.unknown;
    if (it->square_m <= 0.0) return it->even;
    const btVector3 local =
        object->getWorldTransform().invXform(btVector3(point_world.x(), point_world.y(), point_world.z()));
    return checker(local.x(), local.y(), it->square_m) ? it->even : it->odd;
  }
  /// The floor at `point_world` (its x, y).
  [[nodiscard]] Rgb8 floor_colour(const Eigen::Vector3d& point_world) const noexcept {
    return checker(point_world.x(), point_world.y(), colours_.floor_square_m) ? colours_.floor_light
                                                                              : colours_.floor_dark;
  }
  [[nodiscard]] Rgb8 sky() const noexcept { return colours_.sky; }
  [[nodiscard]] const SurfaceColours& colours() const noexcept { return colours_; }

 private:
  struct Entry {
    const btCollisionObject* object = nullptr;
    Rgb8 even, odd;
    double square_m = 0.0;  ///< 0: solid
  };
  static bool less(const btCollisionObject* a, const btCollisionObject* b) noexcept {
    return std::less<const btCollisionObject*>{}(a, b);
  }
  static bool checker(double x, double y, double square_m) noexcept {
    if (!(square_m > 0.0)) return true;
    const double i = std::floor(x / square_m), j = std::floor(y / square_m);
    if (!std::isfinite(i) || !std::isfinite(j)) return true;
    return std::fmod(std::abs(i + j), 2.0) < 0.5;
  }
  void set(const Entry& entry) {
    if (entry.object == nullptr) return;
    const auto it = std::lower_bound(entries_.begin(), entries_.end(), entry.object,
                                     [](const Entry& e, const btCollisionObject* o) { return less(e.object, o); });
    if (it != entries_.end() && it->object == entry.object) *it = entry;
    else entries_.insert(it, entry);
  }

  SurfaceColours colours_;
  std::vector<Entry> entries_;  ///< sorted by object
};

// ---------------------------------------------------------------------------
// Ray casting

/// The closest surface along a ray.
struct RayHit {
  double range_m = 0.0;                                    ///< from the ray's origin [m]
  Eigen::Vector3d point_world = Eigen::Vector3d::Zero();   ///< [m]
  const btCollisionObject* object = nullptr;               ///< null: the floor
  [[nodiscard]] bool floor() const noexcept { return object == nullptr; }
};

[[nodiscard]] inline Rgb8 surface_colour(const SurfacePalette& palette, const RayHit& hit) noexcept {
  return hit.floor() ? palette.floor_colour(hit.point_world) : palette.colour(hit.object, hit.point_world);
}

namespace detail {

/// Closed-form intersections in a shape's own frame: o + t·d, |d| = 1,
/// the entering t in [0, t_max]; nothing when o is inside the solid.
namespace ray {

inline bool box(const btVector3& o, const btVector3& d, const btVector3& half, double t_max, double& t) noexcept {
  double enter = -std::numeric_limits<double>::infinity(), exit = std::numeric_limits<double>::infinity();
  bool inside = true;
  for (int i = 0; i < 3; ++i) {
    inside = inside && std::abs(o[i]) <= half[i];
    if (d[i] == 0.0) {
      if (std::abs(o[i]) > half[i]) return false;
      continue;
    }
    const double inv = 1.0 / d[i];
    double a = (-half[i] - o[i]) * inv, b = (half[i] - o[i]) * inv;
    if (a > b) std::swap(a, b);
    enter = std::max(enter, a);
    exit = std::min(exit, b);
  }
  if (inside || enter > exit || enter < 0.0 || enter > t_max) return false;
  t = enter;
  return true;
}

inline bool sphere(const btVector3& o, const btVector3& d, double r, double t_max, double& t) noexcept {
  const double b = o.dot(d), q = o.length2() - r * r;
  if (q < 0.0 || b > 0.0) return false;  // inside, or moving away from outside
  const double disc = b * b - q;
  if (disc < 0.0) return false;
  const double s = -b - std::sqrt(disc);
  if (s < 0.0 || s > t_max) return false;
  t = s;
  return true;
}

/// The lateral surface |p⊥| = r of an infinite cylinder about `axis`, entering.
inline bool tube(const btVector3& o, const btVector3& d, int axis, double r, double& t) noexcept {
  const int a = (axis + 1) % 3, b = (axis + 2) % 3;
  const double A = d[a] * d[a] + d[b] * d[b];
  if (A == 0.0) return false;
  const double B = o[a] * d[a] + o[b] * d[b], C = o[a] * o[a] + o[b] * o[b] - r * r;
  const double disc = B * B - A * C;
  if (disc < 0.0) return false;
  t = (-B - std::sqrt(disc)) / A;
  return t >= 0.0;
}

inline bool cylinder(const btVector3& o, const btVector3& d, int axis, double r, double h, double t_max,
                     double& t) noexcept {
  const int a = (axis + 1) % 3, b = (axis + 2) % 3;
  const auto radial2 = [&](const btVector3& p) { return p[a] * p[a] + p[b] * p[b]; };
  if (std::abs(o[axis]) <= h && radial2(o) <= r * r) return false;
  double best = std::numeric_limits<double>::infinity();
  double s = 0.0;
  if (tube(o, d, axis, r, s) && std::abs(o[axis] + s * d[axis]) <= h) best = s;
  if (d[axis] != 0.0) {
    const double cap = d[axis] > 0.0 ? -h : h;  // the near cap
    s = (cap - o[axis]) / d[axis];
    if (s >= 0.0 && radial2(o + s * d) <= r * r) best = std::min(best, s);
  }
  if (!(best <= t_max)) return false;
  t = best;
  return true;
}

inline bool capsule(const btVector3& o, const btVector3& d, int axis, double r, double half_height, double t_max,
                    double& t) noexcept {
  btVector3 e(0, 0, 0);
  e[axis] = half_height;
  const double along = std::clamp(static_cast<double>(o[axis]), -half_height, half_height);
  btVector3 nearest(0, 0, 0);
  nearest[axis] = along;
  if ((o - nearest).length2() <= r * r) return false;
  double best = std::numeric_limits<double>::infinity();
  double s = 0.0;
  if (tube(o, d, axis, r, s) && std::abs(o[axis] + s * d[axis]) <= half_height) best = s;
  if (sphere(o - e, d, r, t_max, s)) best = std::min(best, s);
  if (sphere(o + e, d, r, t_max, s)) best = std::min(best, s);
  if (!(best <= t_max)) return false;
  t = best;
  return true;
}

inline bool plane(const btVector3& o, const btVector3& d, const btVector3& n, double c, double t_max,
                  double& t) noexcept {
  const double height = n.dot(o) - c, rate = n.dot(d);
  if (!(height > 0.0) || !(rate < 0.0)) return false;  // seen from its front only
  const double s = -height / rate;
  if (s > t_max) return false;
  t = s;
  return true;
}

}  // namespace ray

}  // namespace detail

/// Casts rays against a Bullet collision world (see the file comment).
/// Holds a pointer to the world, which must outlive it.
class SceneRayCaster {
 public:
  /// `floor_z_m`: the sensors' floor plane (seen from above), or none.
  explicit SceneRayCaster(btCollisionWorld& world, std::optional<double> floor_z_m = 0.0)
      : world_(&world), floor_z_m_(floor_z_m) {}

  /// Rays pass through `object` (e.g. a collider a sensor is mounted on).
  void ignore(const btCollisionObject* object) {
    if (object != nullptr && std::find(ignored_.begin(), ignored_.end(), object) == ignored_.end())
      ignored_.push_back(object);
  }
  [[nodiscard]] std::optional<double> floor_z_m() const noexcept { return floor_z_m_; }
  [[nodiscard]] btCollisionWorld& world() const noexcept { return *world_; }

  /// The closest surface along origin + s·direction, s in [0, max_range_m]
  /// (direction a unit vector, world frame); false when there is none.
  /// Allocation-free (Bullet's tree walk keeps its stack between calls).
  [[nodiscard]] bool cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double max_range_m,
                          RayHit& hit) const {
    double limit = max_range_m;
    bool floor = false;
    if (floor_z_m_ && direction.z() < 0.0 && origin.z() > *floor_z_m_) {
      const double t_floor = (*floor_z_m_ - origin.z()) / direction.z();
      if (t_floor <= limit) {
        limit = t_floor;
        floor = true;
      }
    }
    if (!(limit > 0.0)) return false;
    Callback cb(*this, origin, direction, limit);
    world_->getBroadphase()->rayTest(cb.from, cb.to, cb);
    if (cb.object == nullptr && !floor) return false;
    hit.range_m = cb.object != nullptr ? cb.best : limit;
    hit.object = cb.object;
    hit.point_world = origin + hit.range_m * direction;
    if (hit.object == nullptr) hit.point_world.z() = *floor_z_m_;  // exactly on the plane
    return true;
  }

 private:
  struct Callback final : btBroadphaseRayCallback {
    const SceneRayCaster* caster;
    btVector3 from, to, o, d;
    double best;
    const btCollisionObject* object = nullptr;

    Callback(const SceneRayCaster& c, const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double limit)
        : caster(&c),
          from(origin.x(), origin.y(), origin.z()),
          to(from + limit * btVector3(direction.x(), direction.y(), direction.z())),
          o(from),
          d(direction.x(), direction.y(), direction.z()),
          best(limit) {
      for (int i = 0; i < 3; ++i) {
        m_rayDirectionInverse[i] = d[i] == 0.0 ? btScalar(BT_LARGE_FLOAT) : 1.0 / d[i];
        m_signs[i] = m_rayDirectionInverse[i] < 0.0;
      }
      m_lambda_max = limit;
    }

    bool process(const btBroadphaseProxy* proxy) override {
      const auto* candidate = static_cast<const btCollisionObject*>(proxy->m_clientObject);
      if (candidate == nullptr) return true;
      for (const btCollisionObject* ignored : caster->ignored_)
        if (ignored == candidate) return true;
      double t = 0.0;
      if (intersect(candidate, candidate->getCollisionShape(), candidate->getWorldTransform(), t) && t < best) {
        best = t;
        object = candidate;
      }
      return true;
    }

    /// The entering t ≤ best of `shape` at `world_T_shape`, in closed form where the shape allows.
    bool intersect(const btCollisionObject* candidate, const btCollisionShape* shape, const btTransform& world_T_shape,
                   double& t) const {
      if (shape == nullptr) return false;
      const btVector3 lo = world_T_shape.invXform(o);
      const btVector3 ld = world_T_shape.getBasis().transpose() * d;
      switch (shape->getShapeType()) {
        case BOX_SHAPE_PROXYTYPE:
          return detail::ray::box(lo, ld, static_cast<const btBoxShape*>(shape)->getHalfExtentsWithMargin(), best, t);
        case SPHERE_SHAPE_PROXYTYPE:
          return detail::ray::sphere(lo, ld, static_cast<const btSphereShape*>(shape)->getRadius(), best, t);
        case CYLINDER_SHAPE_PROXYTYPE: {
          const auto* c = static_cast<const btCylinderShape*>(shape);
          const int axis = c->getUpAxis();
          return detail::ray::cylinder(lo, ld, axis, c->getRadius(), c->getHalfExtentsWithMargin()[axis], best, t);
        }
        case CAPSULE_SHAPE_PROXYTYPE: {
          const auto* c = static_cast<const btCapsuleShape*>(shape);
          return detail::ray::capsule(lo, ld, c->getUpAxis(), c->getRadius(), c->getHalfHeight(), best, t);
        }
        case STATIC_PLANE_PROXYTYPE: {
          const auto* p = static_cast<const btStaticPlaneShape*>(shape);
          return detail::ray::plane(lo, ld, p->getPlaneNormal(), p->getPlaneConstant(), best, t);
        }
        case COMPOUND_SHAPE_PROXYTYPE: {
          const auto* compound = static_cast<const btCompoundShape*>(shape);
          bool found = false;
          double nearest = best;
          for (int i = 0; i < compound->getNumChildShapes(); ++i) {
            double s = 0.0;
            if (intersect(candidate, compound->getChildShape(i), world_T_shape * compound->getChildTransform(i), s) &&
                s < nearest) {
              nearest = s;
              found = true;
            }
          }
          if (found) t = nearest;
          return found;
        }
        default: {
          // Any other shape: Bullet's own narrowphase.
          btTransform from_t, to_t;
          from_t.setIdentity();
          to_t.setIdentity();
          from_t.setOrigin(from);
          const btVector3 end = from + best * d;
          to_t.setOrigin(end);
          btCollisionWorld::ClosestRayResultCallback single(from, end);
          btCollisionWorld::rayTestSingle(from_t, to_t, const_cast<btCollisionObject*>(candidate), shape,
                                          world_T_shape, single);
          if (!single.hasHit()) return false;
          t = single.m_closestHitFraction * best;
          return true;
        }
      }
    }
  };

  btCollisionWorld* world_;
  std::optional<double> floor_z_m_;
  std::vector<const btCollisionObject*> ignored_;
};

namespace detail {

inline std::expected<void, InputError> check_pose(const Eigen::Isometry3d& T, const char* name) {
  if (!T.matrix().allFinite()) return std::unexpected(InputError{InputErrorCode::not_finite, name});
  const Eigen::Matrix3d R = T.linear();
  if (!((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <= 1e-9) || !(R.determinant() > 0.0))
    return std::unexpected(InputError{InputErrorCode::not_a_rotation, name});
  return {};
}
/// A rate [Hz] > 0 and a latency [s] ≥ 0, both finite.
inline std::expected<void, InputError> check_timing(double rate_hz, double latency_s) {
  if (!std::isfinite(rate_hz)) return std::unexpected(InputError{InputErrorCode::not_finite, "rate_hz"});
  if (!(rate_hz > 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, "rate_hz"});
  if (!std::isfinite(latency_s)) return std::unexpected(InputError{InputErrorCode::not_finite, "latency_s"});
  if (!(latency_s >= 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, "latency_s"});
  return {};
}
inline std::expected<void, InputError> check_range(double lo, double hi, const char* name) {
  if (!std::isfinite(lo) || !std::isfinite(hi)) return std::unexpected(InputError{InputErrorCode::not_finite, name});
  if (!(lo >= 0.0) || !(lo < hi)) return std::unexpected(InputError{InputErrorCode::out_of_range, name});
  return {};
}
inline std::expected<void, InputError> check_sigma(double sigma, const char* name) {
  if (!std::isfinite(sigma)) return std::unexpected(InputError{InputErrorCode::not_finite, name});
  if (!(sigma >= 0.0)) return std::unexpected(InputError{InputErrorCode::out_of_range, name});
  return {};
}
/// x forward, y left, z up, at p, turned by `yaw_rad` about base z and then
/// pitched down by `pitch_down_rad`.
inline Eigen::Isometry3d mount(const Eigen::Vector3d& p, double yaw_rad, double pitch_down_rad = 0.0) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(pitch_down_rad, Eigen::Vector3d::UnitY()))
                   .toRotationMatrix();
  T.translation() = p;
  return T;
}
/// The optical frame (x right, y down, z forward) of a camera whose forward
/// is `mount`'s x.
inline Eigen::Isometry3d optical_mount(const Eigen::Vector3d& p, double yaw_rad, double pitch_down_rad) {
  Eigen::Matrix3d forward_R_optical;
  forward_R_optical << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  Eigen::Isometry3d T = mount(p, yaw_rad, pitch_down_rad);
  T.linear() = T.linear() * forward_R_optical;
  return T;
}

}  // namespace detail

// ---------------------------------------------------------------------------
// Rotating multi-beam LiDAR

struct LidarConfig {
  int beams = 16;                                    ///< rows of the scan, ≥ 1
  double elevation_min_rad = -30.0 * std::numbers::pi / 180.0;  ///< beam 0 [rad], in [−π/2, π/2]
  double elevation_max_rad = 10.0 * std::numbers::pi / 180.0;   ///< beam beams−1 [rad], ≥ min (one beam: min)
  int columns = 900;                                 ///< azimuth steps per rotation, ≥ 1
  double rate_hz = 10.0;                             ///< rotations (scans) per second
  double min_range_m = 0.1;                          ///< nearer: no return [m], ≥ 0
  double max_range_m = 20.0;                         ///< further: no return [m]
  double range_noise_sigma_m = 0.0;                  ///< Gaussian, along the ray [m], ≥ 0
  std::uint64_t seed = 0;                            ///< of the noise
  double latency_s = 0.02;                           ///< capture → available [s], ≥ 0
  /// x forward, y left, z up; default: on a mast across the table, facing
  /// the robot, level (it sees the arms, the table and the scene).
  Eigen::Isometry3d base_T_lidar = detail::mount({1.6, 0.0, 1.2}, std::numbers::pi);
  bool record_hits = false;                          ///< fill LidarScan::hit_objects and ray_index (tests)

  [[nodiscard]] static std::expected<LidarConfig, InputError> create(const LidarConfig& c) {
    auto fail = [](InputErrorCode code, const char* what) {
      return std::unexpected(InputError{code, what, -1, "lidar"});
    };
    if (c.beams < 1 || c.beams > 1024) return fail(InputErrorCode::out_of_range, "beams");
    if (c.columns < 1 || c.columns > 1 << 16) return fail(InputErrorCode::out_of_range, "columns");
    if (!std::isfinite(c.elevation_min_rad) || !std::isfinite(c.elevation_max_rad))
      return fail(InputErrorCode::not_finite, "elevation_min_rad, elevation_max_rad");
    const double half_pi = 0.5 * std::numbers::pi;
    if (!(c.elevation_min_rad >= -half_pi && c.elevation_max_rad <= half_pi &&
          c.elevation_min_rad <= c.elevation_max_rad))
      return fail(InputErrorCode::out_of_range, "elevation_min_rad, elevation_max_rad");
    for (auto r : {detail::check_timing(c.rate_hz, c.latency_s), detail::check_range(c.min_range_m, c.max_range_m, "min_range_m, max_range_m"),
                   detail::check_sigma(c.range_noise_sigma_m, "range_noise_sigma_m"),
                   detail::check_pose(c.base_T_lidar, "base_T_lidar")})
      if (!r) return fail(r.error().code, r.error().argument);
    return c;
  }
};

/// One rotation.
struct LidarScan {
  double capture_time_s = std::numeric_limits<double>::quiet_NaN();  ///< every ray's [s]
  Eigen::Isometry3d base_T_lidar = Eigen::Isometry3d::Identity();
  /// The returns, in the LiDAR frame, column by column and beam by beam
  /// within a column (rays without a return left out); status `uncoloured`.
  perception::PointCloud lidar_cloud;
  /// With `record_hits`: per point, what it hit (null: the floor) and its
  /// ray, column · beams + beam. Empty otherwise.
  std::vector<const btCollisionObject*> hit_objects;
  std::vector<std::uint32_t> ray_index;
};

/// Beam k at elevation min + k·(max − min)/(beams − 1) (beam 0 lowest),
/// column c at azimuth 2π·c/columns from +x towards +y.
class Lidar {
 public:
  [[nodiscard]] static std::expected<Lidar, InputError> create(const LidarConfig& config) {
    auto checked = LidarConfig::create(config);
    if (!checked) return std::unexpected(checked.error());
    return Lidar(*checked);
  }
  [[nodiscard]] const LidarConfig& config() const noexcept { return c_; }

  /// One scan at `t_s`, every ray cast against the world as it is now. A
  /// real sweep spreads its columns over the rotation (1/rate_hz); here the
  /// whole rotation is taken at the capture time, so a moving arm is not
  /// smeared. Fills `out` (reusing its storage).
  void capture(const SceneRayCaster& caster, double t_s, LidarScan& out) {
    out.capture_time_s = t_s;
    out.base_T_lidar = c_.base_T_lidar;
    out.lidar_cloud.clear();
    out.hit_objects.clear();
    out.ray_index.clear();
    out.lidar_cloud.reserve(lidar_d_.size());
    const Eigen::Vector3d origin = c_.base_T_lidar.translation();
    RayHit hit;
    for (std::size_t i = 0; i < lidar_d_.size(); ++i) {
      if (!caster.cast(origin, base_d_[i], c_.max_range_m, hit) || hit.range_m < c_.min_range_m) continue;
      double range = hit.range_m;
      if (c_.range_noise_sigma_m > 0.0) range = std::max(0.0, range + c_.range_noise_sigma_m * normal_(rng_));
      out.lidar_cloud.push_back((range * lidar_d_[i]).cast<float>());
      if (c_.record_hits) {
        out.hit_objects.push_back(hit.object);
        out.ray_index.push_back(static_cast<std::uint32_t>(i));
      }
    }
  }

 private:
  explicit Lidar(const LidarConfig& c) : c_(c), rng_(c.seed) {
    const auto n = static_cast<std::size_t>(c.beams) * static_cast<std::size_t>(c.columns);
    lidar_d_.reserve(n);
    base_d_.reserve(n);
    for (int col = 0; col < c.columns; ++col) {
      const double az = 2.0 * std::numbers::pi * col / c.columns;
      for (int beam = 0; beam < c.beams; ++beam) {
        const double el = c.beams == 1 ? c.elevation_min_rad
                                       : c.elevation_min_rad +
                                             (c.elevation_max_rad - c.elevation_min_rad) * beam / (c.beams - 1);
        lidar_d_.emplace_back(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
        base_d_.push_back(c.base_T_lidar.linear() * lidar_d_.back());
      }
    }
  }

  LidarConfig c_;
  std::vector<Eigen::Vector3d> lidar_d_, base_d_;  ///< per ray: unit direction in the LiDAR frame, in base
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_;
};

// ---------------------------------------------------------------------------
// 360° camera

struct PanoramaConfig {
  int width = 512, height = 256;  ///< [px], ≥ 1
  double rate_hz = 2.0;
  double latency_s = 0.05;        ///< [s]
  double max_range_m = 20.0;      ///< further: the sky [m]
  /// x forward, y left, z up; default: on the LiDAR's mast, 10 cm above it,
  /// facing the robot (the image's centre column looks at it).
  Eigen::Isometry3d base_T_camera = detail::mount({1.6, 0.0, 1.3}, std::numbers::pi);

  [[nodiscard]] static std::expected<PanoramaConfig, InputError> create(const PanoramaConfig& c) {
    auto fail = [](InputErrorCode code, const char* what) {
      return std::unexpected(InputError{code, what, -1, "panorama"});
    };
    if (c.width < 1 || c.height < 1 || c.width > 1 << 14 || c.height > 1 << 14)
      return fail(InputErrorCode::out_of_range, "width, height");
    for (auto r : {detail::check_timing(c.rate_hz, c.latency_s), detail::check_range(0.0, c.max_range_m, "max_range_m"),
                   detail::check_pose(c.base_T_camera, "base_T_camera")})
      if (!r) return fail(r.error().code, r.error().argument);
    return c;
  }
};

struct Panorama {
  double capture_time_s = std::numeric_limits<double>::quiet_NaN();  ///< [s]
  Eigen::Isometry3d base_T_camera = Eigen::Isometry3d::Identity();
  perception::ImageRgb8 image;  ///< equirectangular, row 0 up
};

/// Each pixel centre's ray (perception::equirect_direction at col + 0.5,
/// row + 0.5) cast from the camera; its colour the surface's, the sky where
/// nothing is hit.
class PanoramaCamera {
 public:
  [[nodiscard]] static std::expected<PanoramaCamera, InputError> create(const PanoramaConfig& config) {
    auto checked = PanoramaConfig::create(config);
    if (!checked) return std::unexpected(checked.error());
    return PanoramaCamera(*checked);
  }
  [[nodiscard]] const PanoramaConfig& config() const noexcept { return c_; }

  void capture(const SceneRayCaster& caster, const SurfacePalette& palette, double t_s, Panorama& out) const {
    out.capture_time_s = t_s;
    out.base_T_camera = c_.base_T_camera;
    out.image.width = c_.width;
    out.image.height = c_.height;
    out.image.pixels.resize(base_d_.size());
    const Eigen::Vector3d origin = c_.base_T_camera.translation();
    RayHit hit;
    for (std::size_t i = 0; i < base_d_.size(); ++i)
      out.image.pixels[i] = caster.cast(origin, base_d_[i], c_.max_range_m, hit) ? surface_colour(palette, hit)
                                                                                   : palette.sky();
  }

 private:
  explicit PanoramaCamera(const PanoramaConfig& c) : c_(c) {
    base_d_.reserve(static_cast<std::size_t>(c.width) * static_cast<std::size_t>(c.height));
    for (int row = 0; row < c.height; ++row)
      for (int col = 0; col < c.width; ++col)
        base_d_.push_back(c.base_T_camera.linear() * perception::equirect_direction(col + 0.5, row + 0.5, c.width,
                                                                                     c.height));
  }
  PanoramaConfig c_;
  std::vector<Eigen::Vector3d> base_d_;  ///< per pixel, row-major: the centre's unit ray in base
};

// ---------------------------------------------------------------------------
// Stereo camera

struct StereoConfig {
  perception::PinholeIntrinsics intrinsics{100.0, 100.0, 80.0, 60.0, 160, 120};  ///< 77° × 62°
  double rate_hz = 15.0;
  double latency_s = 0.03;       ///< [s]
  double min_depth_m = 0.1;      ///< nearer: NaN depth [m]
  double max_depth_m = 4.0;      ///< further: NaN depth [m]
  double colour_range_m = 20.0;  ///< the colour image sees this far (then the sky) [m], ≥ max depth
  /// Depth noise σ = depth_noise_per_m · z² (a stereo matcher's disparity
  /// error, seen in depth) [1/m], ≥ 0.
  double depth_noise_per_m = 0.0;
  std::uint64_t seed = 0;        ///< of the noise
  /// The optical frame (x right, y down, z forward); default: on the mast,
  /// looking at the robot and 30° down at the table.
  Eigen::Isometry3d base_T_optical = detail::optical_mount({1.55, 0.0, 1.3}, std::numbers::pi, std::numbers::pi / 6.0);

  [[nodiscard]] static std::expected<StereoConfig, InputError> create(const StereoConfig& c) {
    auto fail = [](InputErrorCode code, const char* what) {
      return std::unexpected(InputError{code, what, -1, "stereo"});
    };
    const auto& K = c.intrinsics;
    if (auto k = perception::PinholeIntrinsics::create(K.fx, K.fy, K.cx, K.cy, K.width, K.height); !k)
      return fail(k.error().code, "intrinsics");
    for (auto r : {detail::check_timing(c.rate_hz, c.latency_s),
                   detail::check_range(c.min_depth_m, c.max_depth_m, "min_depth_m, max_depth_m"),
                   detail::check_sigma(c.depth_noise_per_m, "depth_noise_per_m"),
                   detail::check_pose(c.base_T_optical, "base_T_optical")})
      if (!r) return fail(r.error().code, r.error().argument);
    if (!std::isfinite(c.colour_range_m)) return fail(InputErrorCode::not_finite, "colour_range_m");
    if (!(c.colour_range_m >= c.max_depth_m)) return fail(InputErrorCode::out_of_range, "colour_range_m");
    return c;
  }
};

struct StereoFrame {
  double capture_time_s = std::numeric_limits<double>::quiet_NaN();  ///< [s]
  Eigen::Isometry3d base_T_optical = Eigen::Isometry3d::Identity();
  perception::PinholeIntrinsics intrinsics;
  perception::DepthImage depth;   ///< z [m]; NaN: no hit, or outside [min_depth_m, max_depth_m]
  perception::ImageRgb8 colour;   ///< registered with `depth`
};

/// Each pixel centre's ray (x = (col + 0.5 − cx)/fx, y = (row + 0.5 − cy)/fy,
/// z = 1, normalised) cast from the optical centre; depth = range · its z.
class StereoCamera {
 public:
  [[nodiscard]] static std::expected<StereoCamera, InputError> create(const StereoConfig& config) {
    auto checked = StereoConfig::create(config);
    if (!checked) return std::unexpected(checked.error());
    return StereoCamera(*checked);
  }
  [[nodiscard]] const StereoConfig& config() const noexcept { return c_; }

  void capture(const SceneRayCaster& caster, const SurfacePalette& palette, double t_s, StereoFrame& out) {
    const auto& K = c_.intrinsics;
    out.capture_time_s = t_s;
    out.base_T_optical = c_.base_T_optical;
    out.intrinsics = K;
    out.depth.width = out.colour.width = K.width;
    out.depth.height = out.colour.height = K.height;
    out.depth.depth_m.resize(rays_.size());
    out.colour.pixels.resize(rays_.size());
    const Eigen::Vector3d origin = c_.base_T_optical.translation();
    RayHit hit;
    for (std::size_t i = 0; i < rays_.size(); ++i) {
      const Ray& r = rays_[i];
      float depth = std::numeric_limits<float>::quiet_NaN();
      Rgb8 colour = palette.sky();
      if (caster.cast(origin, r.base_d, r.range_m, hit)) {
        colour = surface_colour(palette, hit);
        const double z = hit.range_m * r.z;
        if (z >= c_.min_depth_m && z <= c_.max_depth_m) {
          double noisy = z;
          if (c_.depth_noise_per_m > 0.0) noisy += c_.depth_noise_per_m * z * z * normal_(rng_);
          depth = static_cast<float>(noisy);
        }
      }
      out.depth.depth_m[i] = depth;
      out.colour.pixels[i] = colour;
    }
  }

 private:
  struct Ray {
    Eigen::Vector3d base_d;  ///< unit, in base
    double z = 1.0;          ///< its optical z component
    double range_m = 0.0;    ///< cast this far: the colour range, or the max depth's range if further
  };
  explicit StereoCamera(const StereoConfig& c) : c_(c), rng_(c.seed) {
    const auto& K = c.intrinsics;
    rays_.reserve(static_cast<std::size_t>(K.width) * static_cast<std::size_t>(K.height));
    for (int row = 0; row < K.height; ++row)
      for (int col = 0; col < K.width; ++col) {
        const Eigen::Vector3d d = Eigen::Vector3d((col + 0.5 - K.cx) / K.fx, (row + 0.5 - K.cy) / K.fy, 1.0).normalized();
        rays_.push_back({c.base_T_optical.linear() * d, d.z(), std::max(c.colour_range_m, c.max_depth_m / d.z())});
      }
  }
  StereoConfig c_;
  std::vector<Ray> rays_;  ///< per pixel, row-major
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_;
};

// ---------------------------------------------------------------------------
// Scheduling

/// When a sensor captures: capture k is due at k / rate_hz (k = 0, 1, …) and
/// taken at the first poll at or after it (so at 1 ms ticks a 15 Hz camera
/// captures at 0, 67, 134 ms); a capture is available from its capture time +
/// latency on. Times compare with a 1 ns tolerance (ticks are k · dt in
/// floating point). A poll that comes after several due times captures once
/// and skips the missed ones.
struct CaptureClock {
  static constexpr double tolerance_s = 1e-9;
  double rate_hz = 1.0;
  double latency_s = 0.0;
  std::int64_t next = 0;  ///< the index k of the next capture

  [[nodiscard]] double next_time_s() const noexcept { return static_cast<double>(next) / rate_hz; }
  [[nodiscard]] bool due(double t_s) const noexcept { return t_s >= next_time_s() - tolerance_s; }
  /// Call after capturing at t_s: the next k whose time is after t_s.
  void captured(double t_s) noexcept {
    next = std::max(next + 1, static_cast<std::int64_t>(std::floor(t_s * rate_hz)));
    while (due(t_s)) ++next;
  }
  [[nodiscard]] bool available(double capture_time_s, double t_s) const noexcept {
    return t_s >= capture_time_s + latency_s - tolerance_s;
  }
};

namespace detail {

/// Captures in flight, oldest first; the storage handed back by `take` is
/// reused by later captures (no allocation once warm).
template <class Capture>
class DelayLine {
 public:
  Capture& start() {
    if (spare_.empty()) pending_.emplace_back();
    else {
      pending_.push_back(std::move(spare_.back()));
      spare_.pop_back();
    }
    return pending_.back();
  }
  bool take(const CaptureClock& clock, double t_s, Capture& out) {
    if (pending_.empty() || !clock.available(pending_.front().capture_time_s, t_s)) return false;
    std::swap(out, pending_.front());
    spare_.push_back(std::move(pending_.front()));
    pending_.pop_front();
    return true;
  }
  [[nodiscard]] std::size_t in_flight() const noexcept { return pending_.size(); }

 private:
  std::deque<Capture> pending_;
  std::vector<Capture> spare_;
};

}  // namespace detail

/// Which sensors there are (std::nullopt: none) and the sensors' floor.
struct SimSensorsConfig {
  std::optional<LidarConfig> lidar = LidarConfig{};
  std::optional<PanoramaConfig> panorama = PanoramaConfig{};
  std::optional<StereoConfig> stereo = StereoConfig{};
  std::optional<double> floor_z_m = 0.0;  ///< the floor plane the sensors see [m], or none
};

/// The sensors and their schedule. The episode loop, after each world step
/// at simulated time t:
///
///     sensors.poll(t);                              // captures what is due, now
///     while (sensors.take_ready(t, scan)) use(scan);   // what has become available
///     while (sensors.take_ready(t, image)) …;  while (sensors.take_ready(t, frame)) …;
///
/// Holds a pointer to the world (which must outlive it). Movable.
class SimSensors {
 public:
  [[nodiscard]] static std::expected<SimSensors, InputError> create(btCollisionWorld& world, SurfacePalette palette,
                                                                    const SimSensorsConfig& config) {
    if (config.floor_z_m && !std::isfinite(*config.floor_z_m))
      return std::unexpected(InputError{InputErrorCode::not_finite, "floor_z_m"});
    SimSensors s(world, std::move(palette), config.floor_z_m);
    if (config.lidar) {
      auto l = Lidar::create(*config.lidar);
      if (!l) return std::unexpected(l.error());
      s.lidar_.emplace(std::move(*l));
      s.lidar_clock_ = {config.lidar->rate_hz, config.lidar->latency_s, 0};
    }
    if (config.panorama) {
      auto p = PanoramaCamera::create(*config.panorama);
      if (!p) return std::unexpected(p.error());
      s.panorama_.emplace(std::move(*p));
      s.panorama_clock_ = {config.panorama->rate_hz, config.panorama->latency_s, 0};
    }
    if (config.stereo) {
      auto st = StereoCamera::create(*config.stereo);
      if (!st) return std::unexpected(st.error());
      s.stereo_.emplace(std::move(*st));
      s.stereo_clock_ = {config.stereo->rate_hz, config.stereo->latency_s, 0};
    }
    return s;
  }

  /// Captures every sensor that is due at t_s (casting against the world as
  /// it is now); returns how many captured.
  int poll(double t_s) {
    int n = 0;
    if (lidar_ && lidar_clock_.due(t_s)) {
      lidar_->capture(caster_, t_s, lidar_line_.start());
      lidar_clock_.captured(t_s);
      ++n;
    }
    if (panorama_ && panorama_clock_.due(t_s)) {
      panorama_->capture(caster_, palette_, t_s, panorama_line_.start());
      panorama_clock_.captured(t_s);
      ++n;
    }
    if (stereo_ && stereo_clock_.due(t_s)) {
      stereo_->capture(caster_, palette_, t_s, stereo_line_.start());
      stereo_clock_.captured(t_s);
      ++n;
    }
    return n;
  }

  /// The oldest capture available at t_s (capture time + latency ≤ t_s),
  /// swapped into `out` (whose old storage is reused); false if none.
  bool take_ready(double t_s, LidarScan& out) { return lidar_line_.take(lidar_clock_, t_s, out); }
  bool take_ready(double t_s, Panorama& out) { return panorama_line_.take(panorama_clock_, t_s, out); }
  bool take_ready(double t_s, StereoFrame& out) { return stereo_line_.take(stereo_clock_, t_s, out); }

  /// Rays pass through `object` (a collider a sensor sits in).
  void ignore(const btCollisionObject* object) { caster_.ignore(object); }

  [[nodiscard]] const SceneRayCaster& caster() const noexcept { return caster_; }
  [[nodiscard]] const SurfacePalette& palette() const noexcept { return palette_; }
  [[nodiscard]] Lidar* lidar() noexcept { return lidar_ ? &*lidar_ : nullptr; }
  [[nodiscard]] const PanoramaCamera* panorama() const noexcept { return panorama_ ? &*panorama_ : nullptr; }
  [[nodiscard]] StereoCamera* stereo() noexcept { return stereo_ ? &*stereo_ : nullptr; }

 private:
  SimSensors(btCollisionWorld& world, SurfacePalette palette, std::optional<double> floor_z_m)
      : caster_(world, floor_z_m), palette_(std::move(palette)) {}

  SceneRayCaster caster_;
  SurfacePalette palette_;
  std::optional<Lidar> lidar_;
  std::optional<PanoramaCamera> panorama_;
  std::optional<StereoCamera> stereo_;
  CaptureClock lidar_clock_, panorama_clock_, stereo_clock_;
  detail::DelayLine<LidarScan> lidar_line_;
  detail::DelayLine<Panorama> panorama_line_;
  detail::DelayLine<StereoFrame> stereo_line_;
};

}  // namespace duet::sim
