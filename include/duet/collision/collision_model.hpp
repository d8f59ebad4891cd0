#pragma once
/// @file
/// The dual-arm robot's collision geometry (the model half of Pinocchio's
/// GeometryModel/GeometryData split): one primitive per URDF `<collision>`,
/// where it sits on which arm, and the pairs worth checking.
///
/// Cylinders become capsules (sphere-capped, the same radius and length):
/// distances between capsules are smooth and cheap, and the caps cover the
/// joints where a cylinder's flat ends would leave gaps. Meshes are refused,
/// naming the link, because their distances are neither cheap nor smooth.
///
/// The environment's obstacles (a table, a wall) are geometries of the
/// same model, fixed to the root frame like the torso: every moving arm
/// geometry is paired with each of them, so the distances, the damper's rows
/// and its ds_min guarantee cover them unchanged.

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <expected>
#include <limits>
#include <set>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include <duet/model/dual_arm.hpp>
#include <duet/model/model_error.hpp>
#include <duet/model/urdf.hpp>

namespace duet {

namespace detail {
/// A fresh identity per built collision model (never 0).
inline std::uint64_t next_collision_model_id() noexcept {
  static std::atomic<std::uint64_t> counter{0};
  return counter.fetch_add(1, std::memory_order_relaxed) + 1;
}
}  // namespace detail

enum class ShapeType { sphere, capsule, box };

/// In the geometry's own frame: spheres and boxes centred on its origin,
/// capsules along its z axis from −length/2 to +length/2 (FCL's convention).
struct CollisionShape {
  ShapeType type = ShapeType::sphere;
  double radius = 0.0;                             ///< sphere, capsule [m]
  double length = 0.0;                             ///< capsule's segment [m]
  Eigen::Vector3d box_size = Eigen::Vector3d::Zero();  ///< box edge lengths [m]
};

/// Which part of the robot carries a geometry.
enum class Carrier { root, left, right };

struct CollisionGeometry {
  std::string link;                 ///< the URDF link it belongs to (an obstacle's name for an obstacle)
  Carrier carrier = Carrier::root;
  /// For an arm: the index into that chain's `bodies()`; its moving joint is
  /// `bodies()[body].joint` (−1 for the arm's fixed base).
  int body = -1;
  int joint = -1;
  /// Pose of the shape in its carrier's frame: the arm body's link frame,
  /// or the root frame for geometry fixed to the root.
  Eigen::Isometry3d link_T_shape = Eigen::Isometry3d::Identity();
  CollisionShape shape;
  bool obstacle = false;  ///< a configured obstacle of the environment, not part of the robot
};

/// A fixed obstacle of the environment, given in the robot's root frame.
/// `CollisionModel::build` validates it (a typed error naming it).
struct Obstacle {
  std::string name;                                               ///< unique; not a URDF link name
  Eigen::Isometry3d root_T_shape = Eigen::Isometry3d::Identity();  ///< the shape's pose in the robot's root frame
  CollisionShape shape;  ///< sphere, capsule or box (a mesh cannot be expressed: ShapeType has none)

  /// The half-space below the plane {x : n·x = offset}, with n the unit
  /// vector along `normal` (root frame; any length, normalised here) and
  /// `offset` the plane's signed distance from the root origin along n [m].
  /// Modelled as a box of 2·half_extent × 2·half_extent × thickness [m]
  /// whose top face (its local +z side, z along n) lies on the plane,
  /// centred under the foot of the root origin on the plane (offset·n).
  /// Distances to it are exact for any point above the face's extent; a
  /// point more than `thickness` below the plane is outside the box.
  ///
  /// A zero or non-finite normal or a non-finite offset gives an obstacle
  /// with a NaN pose, and half_extent or thickness ≤ 0 or non-finite a box
  /// with that size: `build` refuses either with a typed error naming it.
  static Obstacle plane(std::string name, const Eigen::Vector3d& normal, double offset, double half_extent = 10.0,
                        double thickness = 1.0) {
    Obstacle out;
    out.name = std::move(name);
    out.shape.type = ShapeType::box;
    out.shape.box_size = Eigen::Vector3d(2.0 * half_extent, 2.0 * half_extent, thickness);
    const double length = normal.allFinite() ? normal.stableNorm() : 0.0;  // stable: no underflow for tiny normals
    if (!(length > 0.0) || !std::isfinite(length) || !std::isfinite(offset)) {
      out.root_T_shape.matrix().setConstant(std::numeric_limits<double>::quiet_NaN());
      return out;
    }
    const Eigen::Vector3d n = normal / length;
    out.root_T_shape.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), n).toRotationMatrix();
    out.root_T_shape.translation() = (offset - thickness / 2.0) * n;  // NaN for a NaN thickness: refused anyway
    return out;
  }
};

struct CollisionPair {
  int a = 0, b = 0;  ///< indices into `geometries()`, a < b
};

/// Pairs never checked, by link name: links that touch by design, or that
/// the joint limits keep apart. SRDF's `<disable_collisions>` holds them.
class AllowedCollisions {
 public:
  void allow(std::string link_a, std::string link_b) {
    if (link_b < link_a) std::swap(link_a, link_b);
    pairs_.emplace(std::move(link_a), std::move(link_b));
  }
  [[nodiscard]] bool allowed(const std::string& link_a, const std::string& link_b) const {
    return link_a < link_b ? pairs_.contains({link_a, link_b}) : pairs_.contains({link_b, link_a});
  }
  [[nodiscard]] std::size_t size() const noexcept { return pairs_.size(); }

  /// Reads the `<disable_collisions link1="…" link2="…"/>` entries of an
  /// SRDF file (the rest of the SRDF is ignored). Typed error on bad XML.
  static std::expected<AllowedCollisions, ModelError> from_srdf(const std::filesystem::path& path) {
    TiXmlDocument doc;
    if (!doc.LoadFile(path.string()))
      return std::unexpected(ModelError{std::filesystem::exists(path) ? ModelErrorCode::not_xml
                                                                      : ModelErrorCode::file_not_found,
                                        path.string(), "", doc.ErrorDesc()});
    const TiXmlElement* robot = doc.RootElement();
    if (robot == nullptr || std::string(robot->Value()) != "robot")
      return std::unexpected(ModelError{ModelErrorCode::not_urdf, path.string(), "", "no <robot> element"});
    AllowedCollisions out;
    for (const TiXmlElement* e = robot->FirstChildElement("disable_collisions"); e != nullptr;
         e = e->NextSiblingElement("disable_collisions")) {
      const char* a = e->Attribute("link1");
      const char* b = e->Attribute("link2");
      if (a == nullptr || b == nullptr)
        return std::unexpected(ModelError{ModelErrorCode::missing_attribute, path.string(),
                                          "<disable_collisions> (line " + std::to_string(e->Row()) + ")",
                                          "needs link1 and link2"});
      out.allow(a, b);
    }
    return out;
  }

 private:
  std::set<std::pair<std::string, std::string>> pairs_;
};

/// One `<collision>` of a URDF link as duet's shape, with its origin in the
/// link frame. A URDF cylinder becomes a capsule of the same radius and
/// length (the conservative stand-in FCL's distances want).
struct UrdfCollisionShape {
  Eigen::Isometry3d link_T_shape = Eigen::Isometry3d::Identity();
  CollisionShape shape;
};
struct UrdfShapeError {
  ModelErrorCode code = ModelErrorCode::invalid_geometry;
  std::string why;
};

/// The shape of `collision` (which must have a geometry): an error for a
/// mesh (unsupported_geometry) or a size that is not positive and finite
/// (invalid_geometry). The origin is not checked here.
inline std::expected<UrdfCollisionShape, UrdfShapeError> shape_from_urdf(const urdf::Collision& collision) {
  UrdfCollisionShape out;
  out.link_T_shape = detail::to_isometry(collision.origin);
  CollisionShape& s = out.shape;
  switch (collision.geometry->type) {
    case urdf::Geometry::SPHERE:
      s.type = ShapeType::sphere;
      s.radius = static_cast<const urdf::Sphere&>(*collision.geometry).radius;
      break;
    case urdf::Geometry::CYLINDER: {
      const auto& c = static_cast<const urdf::Cylinder&>(*collision.geometry);
      s.type = ShapeType::capsule;
      s.radius = c.radius;
      s.length = c.length;
      break;
    }
    case urdf::Geometry::BOX: {
      const auto& b = static_cast<const urdf::Box&>(*collision.geometry);
      s.type = ShapeType::box;
      s.box_size = {b.dim.x, b.dim.y, b.dim.z};
      break;
    }
    default:
      return std::unexpected(UrdfShapeError{ModelErrorCode::unsupported_geometry,
                                            "meshes are not supported: approximate the link with spheres, "
                                            "cylinders (capsules) or boxes"});
  }
  const bool sizes_ok = s.type == ShapeType::box ? (s.box_size.array() > 0.0).all() && s.box_size.allFinite()
                                                 : s.radius > 0.0 && std::isfinite(s.radius) && s.length >= 0.0 &&
                                                       std::isfinite(s.length);
  if (!sizes_ok) return std::unexpected(UrdfShapeError{ModelErrorCode::invalid_geometry, "sizes must be positive and finite"});
  return out;
}

/// The geometries of a dual-arm robot and the pairs to check: each arm
/// against the other and against the root's geometry (torso, base, the
/// environment's obstacles), and each arm against its own links two or more
/// joints away. Not checked: pairs that cannot move relative to each other
/// (so no obstacle against the torso or another obstacle), links one joint
/// apart (they touch at the joint by design), and the allowed list.
class CollisionModel {
 public:
  /// One geometry per URDF `<collision>` (links in name order), then one
  /// per obstacle (in the given order, on `Carrier::root` with
  /// `obstacle = true`, `link` = its name, `link_T_shape` = its pose). The
  /// pairs among the robot's geometries come first, exactly as without
  /// obstacles; then, per obstacle, its pairs with the robot's geometries.
  /// The allowed list applies to obstacles by name (a base link against
  /// the table, say). A bad obstacle is `invalid_geometry` with the element
  /// "obstacle '<name>'": an empty, duplicate or URDF link name, a
  /// non-finite pose or one whose linear part is not a rotation
  /// (max |RᵀR − I| > 1e-9, det ≤ 0, or a last row other than 0 0 0 1),
  /// a size that is not positive and finite (sphere and capsule radius,
  /// capsule length, box edges), or a shape type that is none of the three.
  template <int N>
  static std::expected<CollisionModel, ModelError> build(const UrdfDescription& description,
                                                         const DualArmModel<N>& robot,
                                                         const AllowedCollisions& allowed = {},
                                                         std::span<const Obstacle> obstacles = {}) {
    CollisionModel model;
    const urdf::ModelInterface& urdf = description.urdf();
    std::vector<std::string> names = description.link_names();
    std::sort(names.begin(), names.end());  // a stable order, whatever urdfdom's map does
    for (const std::string& name : names) {
      const auto link = urdf.getLink(name);
      for (const auto& collision : link->collision_array) {
        if (!collision || !collision->geometry) continue;
        const std::string where = "link '" + name + "' <collision>";
        CollisionGeometry g;
        g.link = name;
        auto shape = shape_from_urdf(*collision);
        if (!shape) return std::unexpected(ModelError{shape.error().code, description.source(), where, shape.error().why});
        g.link_T_shape = shape->link_T_shape;
        g.shape = shape->shape;
        if (!g.link_T_shape.matrix().allFinite())
          return std::unexpected(ModelError{ModelErrorCode::invalid_geometry, description.source(), where,
                                            "the origin must be finite"});
        if (!place(description, robot, g))
          return std::unexpected(ModelError{ModelErrorCode::not_a_chain, description.source(), where,
                                            "the link is on neither arm's chain and not rigidly attached to '" +
                                                robot.root_link + "'"});
        model.geometries_.push_back(std::move(g));
      }
    }
    const std::size_t robot_geometries = model.geometries_.size();
    for (std::size_t k = 0; k < obstacles.size(); ++k) {
      const Obstacle& obstacle = obstacles[k];
      if (auto bad = check_obstacle(obstacle, k, names, obstacles.first(k)); !bad.empty())
        return std::unexpected(
            ModelError{ModelErrorCode::invalid_geometry, "", "obstacle '" + obstacle.name + "'", std::move(bad)});
      CollisionGeometry g;
      g.link = obstacle.name;
      g.carrier = Carrier::root;
      g.link_T_shape = obstacle.root_T_shape;
      g.shape = obstacle.shape;
      g.obstacle = true;
      model.geometries_.push_back(std::move(g));
    }
    model.obstacles_ = obstacles.size();
    model.id_ = detail::next_collision_model_id();
    for (std::size_t a = 0; a < robot_geometries; ++a)
      for (std::size_t b = a + 1; b < robot_geometries; ++b)
        if (model.worth_checking(model.geometries_[a], model.geometries_[b], allowed))
          model.pairs_.push_back({static_cast<int>(a), static_cast<int>(b)});
    for (std::size_t b = robot_geometries; b < model.geometries_.size(); ++b)
      for (std::size_t a = 0; a < b; ++a)
        if (model.worth_checking(model.geometries_[a], model.geometries_[b], allowed))
          model.pairs_.push_back({static_cast<int>(a), static_cast<int>(b)});
    return model;
  }

  [[nodiscard]] const std::vector<CollisionGeometry>& geometries() const noexcept { return geometries_; }
  /// Unique per `build`, shared by copies: a `CollisionData` remembers the
  /// model it was built for (see `CollisionData::built_for`).
  [[nodiscard]] std::uint64_t id() const noexcept { return id_; }
  [[nodiscard]] const std::vector<CollisionPair>& pairs() const noexcept { return pairs_; }
  /// True if either side of the pair is an obstacle of the environment.
  [[nodiscard]] bool is_environment_pair(const CollisionPair& pair) const noexcept {
    return geometries_[static_cast<std::size_t>(pair.a)].obstacle ||
           geometries_[static_cast<std::size_t>(pair.b)].obstacle;
  }
  /// The obstacles given to `build`: the last geometries.
  [[nodiscard]] std::size_t obstacle_count() const noexcept { return obstacles_; }
  /// "left_forearm_link ↔ right_bracelet_link", for logs.
  [[nodiscard]] std::string describe(const CollisionPair& pair) const {
    return geometries_[static_cast<std::size_t>(pair.a)].link + " <-> " +
           geometries_[static_cast<std::size_t>(pair.b)].link;
  }

 private:
  /// Finds the carrier of g.link: a body of either arm or a link rigidly
  /// attached to one (a gripper beside the tool frame), else the root.
  template <int N>
  static bool place(const UrdfDescription& description, const DualArmModel<N>& robot, CollisionGeometry& g) {
    for (const bool exact : {true, false})
      for (const Carrier carrier : {Carrier::left, Carrier::right}) {
        const Chain<N>& chain = carrier == Carrier::left ? robot.left : robot.right;
        const auto bodies = chain.bodies();
        for (std::size_t b = bodies.size(); b-- > 0;) {  // from the tip: the nearest rigid parent
          Eigen::Isometry3d body_T_link = Eigen::Isometry3d::Identity();
          if (!exact) {
            const auto rigid = description.fixed_transform(bodies[b].link, g.link);
            if (!rigid) continue;
            body_T_link = *rigid;
          } else if (bodies[b].link != g.link) {
            continue;
          }
          g.carrier = carrier;
          g.body = static_cast<int>(b);
          g.joint = bodies[b].joint;
          g.link_T_shape = body_T_link * g.link_T_shape;
          return true;
        }
      }
    const auto root_T_link = description.fixed_transform(robot.root_link, g.link);
    if (!root_T_link) return false;
    g.carrier = Carrier::root;
    g.link_T_shape = *root_T_link * g.link_T_shape;  // root geometry is placed in the root frame
    return true;
  }

  /// What is wrong with obstacle k (empty if nothing): `links` are the
  /// URDF's link names, sorted; `before` the obstacles ahead of it.
  static std::string check_obstacle(const Obstacle& obstacle, std::size_t k, const std::vector<std::string>& links,
                                    std::span<const Obstacle> before) {
    if (obstacle.name.empty()) return "obstacle " + std::to_string(k) + " has an empty name";
    for (const Obstacle& other : before)
      if (other.name == obstacle.name) return "the name is not unique (an obstacle before it has it too)";
    if (std::binary_search(links.begin(), links.end(), obstacle.name))
      return "the name is a link of the URDF: obstacles need names of their own";
    const Eigen::Matrix4d& T = obstacle.root_T_shape.matrix();
    if (!T.allFinite()) return "the pose must be finite (from Obstacle::plane: a zero or non-finite normal or offset)";
    const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
    if (!((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <= 1e-9) || !(R.determinant() > 0.0))
      return "the pose's linear part must be a rotation (orthonormal, determinant +1)";
    if (T.row(3) != Eigen::RowVector4d(0, 0, 0, 1)) return "the pose's last row must be 0 0 0 1";
    const CollisionShape& s = obstacle.shape;
    const auto positive = [](double x) { return x > 0.0 && std::isfinite(x); };
    switch (s.type) {
      case ShapeType::sphere:
        if (!positive(s.radius)) return "the sphere's radius must be positive and finite";
        return {};
      case ShapeType::capsule:
        if (!positive(s.radius) || !positive(s.length))
          return "the capsule's radius and length must be positive and finite";
        return {};
      case ShapeType::box:
        if (!positive(s.box_size.x()) || !positive(s.box_size.y()) || !positive(s.box_size.z()))
          return "the box's edge lengths must be positive and finite (from Obstacle::plane: half_extent and "
                 "thickness)";
        return {};
    }
    return "the shape must be a sphere, a capsule or a box";
  }

  static bool worth_checking(const CollisionGeometry& a, const CollisionGeometry& b,
                             const AllowedCollisions& allowed) {
    if (a.link == b.link || allowed.allowed(a.link, b.link)) return false;
    const bool a_moves = a.carrier != Carrier::root && a.joint >= 0;
    const bool b_moves = b.carrier != Carrier::root && b.joint >= 0;
    if (!a_moves && !b_moves) return false;  // both fixed to the root
    if (a.carrier == b.carrier) return std::abs(a.joint - b.joint) >= 2;  // one arm: two joints apart
    // An arm's fixed base link counts as the root's for the other arm.
    return true;
  }

  std::vector<CollisionGeometry> geometries_;
  std::vector<CollisionPair> pairs_;
  std::size_t obstacles_ = 0;
  std::uint64_t id_ = 0;
};

}  // namespace duet
