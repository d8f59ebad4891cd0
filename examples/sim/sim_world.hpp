#pragma once
/// @file
/// The simulator's physics world: a Featherstone-capable Bullet world
/// (btMultiBodyDynamicsWorld with a btDbvtBroadphase, the default collision
/// configuration and dispatcher, and a btMultiBodyConstraintSolver) that
/// advances by one fixed time step per `step()`.
///
/// Deterministic: no wall clock, no sleeping bodies, no randomised solver
/// order; the same objects added in the same order and fed the same commands
/// give bit-identical states (tests/test_bullet_robot.cpp checks it).
///
/// Precision: duet builds Bullet's double-precision variant
/// (`BT_USE_DOUBLE_PRECISION`, Debian's `*-float64` libraries, in
/// libbullet-dev too), so that the multibody's link poses match duet's
/// forward kinematics to 1e-6 m; every translation unit of one program must
/// agree on it (btScalar changes the layout of every Bullet type).
///
/// Lifetimes: whatever is added to the world (a BulletRobot, a scene's
/// bodies) removes itself on destruction and must be destroyed before the
/// world. Moving a SimWorld keeps everything added to it valid (the Bullet
/// objects live on the heap).

#include <cmath>
#include <cstdint>
#include <expected>
#include <functional>
#include <memory>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include <BulletCollision/BroadphaseCollision/btDbvtBroadphase.h>
#include <BulletCollision/CollisionDispatch/btCollisionDispatcher.h>
#include <BulletCollision/CollisionDispatch/btDefaultCollisionConfiguration.h>
#include <BulletDynamics/Featherstone/btMultiBodyConstraintSolver.h>
#include <BulletDynamics/Featherstone/btMultiBodyDynamicsWorld.h>

#include <duet/core/input_error.hpp>

namespace duet::sim {

struct SimWorldConfig {
  double time_step_s = 1e-3;                             ///< one `step()` [s]; finite, in (0, 0.1]
  Eigen::Vector3d gravity = Eigen::Vector3d(0, 0, -9.81);  ///< world frame = the robot's root, z up [m/s²]
  int solver_iterations = 10;                            ///< constraint solver iterations per step, in [1, 1000]
};

/// Decides whether two collision objects may collide (false: never tested).
using CollisionFilter = std::function<bool(const btCollisionObject*, const btCollisionObject*)>;

namespace detail {

/// The broadphase's pair filter: Bullet's group/mask test, then every
/// registered filter (a robot's self-collision rules, a scene's own).
struct FilterChain final : btOverlapFilterCallback {
  std::vector<std::pair<int, CollisionFilter>> filters;
  int next_id = 1;

  int add(CollisionFilter filter) {
    const int id = next_id++;
    filters.emplace_back(id, std::move(filter));
    return id;
  }
  void remove(int id) {
    std::erase_if(filters, [id](const auto& entry) { return entry.first == id; });
  }

  bool needBroadphaseCollision(btBroadphaseProxy* p0, btBroadphaseProxy* p1) const override {
    const bool masks = (p0->m_collisionFilterGroup & p1->m_collisionFilterMask) != 0 &&
                       (p1->m_collisionFilterGroup & p0->m_collisionFilterMask) != 0;
    if (!masks) return false;
    const auto* a = static_cast<const btCollisionObject*>(p0->m_clientObject);
    const auto* b = static_cast<const btCollisionObject*>(p1->m_clientObject);
    for (const auto& [id, filter] : filters)
      if (!filter(a, b)) return false;
    return true;
  }
};

/// Callbacks run at the start of every `step()`, in the order added.
struct PreStepHooks {
  std::vector<std::pair<int, std::function<void(double)>>> hooks;
  int next_id = 1;

  int add(std::function<void(double)> hook) {
    const int id = next_id++;
    hooks.emplace_back(id, std::move(hook));
    return id;
  }
  void remove(int id) {
    std::erase_if(hooks, [id](const auto& entry) { return entry.first == id; });
  }
};

/// Everything Bullet needs, on the heap; members are destroyed in reverse
/// order, so the world goes first and the filter it uses last but one.
struct WorldCore {
  SimWorldConfig config;
  std::unique_ptr<btDefaultCollisionConfiguration> collision_configuration =
      std::make_unique<btDefaultCollisionConfiguration>();
  std::unique_ptr<btCollisionDispatcher> dispatcher =
      std::make_unique<btCollisionDispatcher>(collision_configuration.get());
  std::unique_ptr<btDbvtBroadphase> broadphase = std::make_unique<btDbvtBroadphase>();
  std::unique_ptr<btMultiBodyConstraintSolver> solver = std::make_unique<btMultiBodyConstraintSolver>();
  std::unique_ptr<FilterChain> filter = std::make_unique<FilterChain>();
  std::unique_ptr<PreStepHooks> pre_step = std::make_unique<PreStepHooks>();
  std::unique_ptr<btMultiBodyDynamicsWorld> world = std::make_unique<btMultiBodyDynamicsWorld>(
      dispatcher.get(), broadphase.get(), solver.get(), collision_configuration.get());
  std::int64_t steps = 0;
};

}  // namespace detail

class SimWorld {
 public:
  /// A world with `config`; `InputError` names the bad field.
  static std::expected<SimWorld, InputError> create(const SimWorldConfig& config = {}) {
    if (!std::isfinite(config.time_step_s)) return std::unexpected(InputError{InputErrorCode::not_finite, "time_step_s"});
    if (!(config.time_step_s > 0.0 && config.time_step_s <= 0.1))
      return std::unexpected(InputError{InputErrorCode::out_of_range, "time_step_s"});
    if (!config.gravity.allFinite()) return std::unexpected(InputError{InputErrorCode::not_finite, "gravity"});
    if (config.solver_iterations < 1 || config.solver_iterations > 1000)
      return std::unexpected(InputError{InputErrorCode::out_of_range, "solver_iterations"});
    return SimWorld(config);
  }

  /// Advances exactly one fixed step of `time_step_s` (Bullet's variable
  /// step with no substeps: one internal step of exactly that length).
  /// Runs the pre-step hooks first (with the step length [s]).
  void step() {
    for (const auto& [id, hook] : core_->pre_step->hooks) hook(core_->config.time_step_s);
    const auto dt = static_cast<btScalar>(core_->config.time_step_s);
    core_->world->stepSimulation(dt, 0, dt);
    ++core_->steps;
  }

  /// Steps taken since creation, and the simulated time they make [s].
  [[nodiscard]] std::int64_t steps() const noexcept { return core_->steps; }
  [[nodiscard]] double time_s() const noexcept {
    return static_cast<double>(core_->steps) * core_->config.time_step_s;
  }
  [[nodiscard]] double time_step_s() const noexcept { return core_->config.time_step_s; }
  [[nodiscard]] const SimWorldConfig& config() const noexcept { return core_->config; }

  [[nodiscard]] btMultiBodyDynamicsWorld& world() noexcept { return *core_->world; }
  [[nodiscard]] const btMultiBodyDynamicsWorld& world() const noexcept { return *core_->world; }
  [[nodiscard]] btCollisionDispatcher& dispatcher() noexcept { return *core_->dispatcher; }
  [[nodiscard]] const btCollisionDispatcher& dispatcher() const noexcept { return *core_->dispatcher; }

  /// Adds a pair filter (kept until removed); returns its id. Register it
  /// before adding the objects it concerns: pairs already found stay.
  int add_collision_filter(CollisionFilter filter) { return core_->filter->add(std::move(filter)); }
  void remove_collision_filter(int id) { core_->filter->remove(id); }
  /// Adds a callback run at the start of every step (motor targets that
  /// follow the state, say); returns its id.
  int add_pre_step(std::function<void(double)> hook) { return core_->pre_step->add(std::move(hook)); }
  void remove_pre_step(int id) { core_->pre_step->remove(id); }
  [[nodiscard]] detail::PreStepHooks& pre_step_hooks() noexcept { return *core_->pre_step; }

  /// The filters themselves (heap-allocated: stays valid when the SimWorld moves).
  [[nodiscard]] detail::FilterChain& filter_chain() noexcept { return *core_->filter; }

 private:
  explicit SimWorld(const SimWorldConfig& config) : core_(std::make_unique<detail::WorldCore>()) {
    core_->config = config;
    const Eigen::Vector3d& g = config.gravity;
    core_->world->setGravity(btVector3(static_cast<btScalar>(g.x()), static_cast<btScalar>(g.y()),
                                       static_cast<btScalar>(g.z())));
    core_->world->getSolverInfo().m_numIterations = config.solver_iterations;
    core_->broadphase->getOverlappingPairCache()->setOverlapFilterCallback(core_->filter.get());
  }

  std::unique_ptr<detail::WorldCore> core_;
};

}  // namespace duet::sim
