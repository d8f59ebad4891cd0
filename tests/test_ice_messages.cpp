// The reference system's ZeroC-Ice messages (RoboComp VRControllerPub and
// KinovaArm) to duet's units, tested from the requirement without Ice.
// Oracles written here: the Unreal → duet frame change is a mirror of y
// (left-handed x forward / y right / z up to right-handed x forward / y left
// / z up) and mm → m; Unreal's rotation is applied with a Hamilton product
// written out by hand (R(q) v = q v q*); degrees are radians · 180/π.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <expected>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <string_view>
#include <utility>

#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "support/seed.hpp"
#include <ice/kinova_message.hpp>
#include <ice/robocomp_config.hpp>
#include <ice/vr_message.hpp>

namespace {

using duet::HandButton;
using duet::ice::ArmMessageError;
using duet::ice::EnablingHand;
using duet::ice::MessageError;
using duet::ice::VrController;
using duet::ice::VrMapping;
using duet::ice::VrPose;
using Vec7 = Eigen::Matrix<double, 7, 1>;

constexpr double nan_d = std::numeric_limits<double>::quiet_NaN();
constexpr float nan_f = std::numeric_limits<float>::quiet_NaN();
constexpr float inf_f = std::numeric_limits<float>::infinity();
constexpr double deg_per_rad = 180.0 / std::numbers::pi;

// ---- oracle: Hamilton quaternions written out, (w, x, y, z) ----
struct Quat {
  double w, x, y, z;
};
Quat hamilton(const Quat& a, const Quat& b) {
  return {a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z, a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
          a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x, a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w};
}
/// q v q* for a unit q, in the frame q is given in.
Eigen::Vector3d unreal_rotate(Quat q, const Eigen::Vector3d& v) {
  const double n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  q = {q.w / n, q.x / n, q.y / n, q.z / n};
  const Quat r = hamilton(hamilton(q, Quat{0.0, v.x(), v.y(), v.z()}), Quat{q.w, -q.x, -q.y, -q.z});
  return {r.x, r.y, r.z};
}
/// Unreal (left-handed, y right) ↔ duet (right-handed, y left).
Eigen::Vector3d mirror(const Eigen::Vector3d& v) { return {v.x(), -v.y(), v.z()}; }

Quat quat_of(const VrPose& p) {
  return {static_cast<double>(p.qrw), static_cast<double>(p.qrx), static_cast<double>(p.qry),
          static_cast<double>(p.qrz)};
}
Eigen::Vector3d position_mm(const VrPose& p) {
  return {static_cast<double>(p.x), static_cast<double>(p.y), static_cast<double>(p.z)};
}

struct Rng {
  std::mt19937_64 gen{duet::test::seed()};
  double uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(gen); }
  double normal() { return std::normal_distribution<double>(0.0, 1.0)(gen); }
  bool coin() { return std::bernoulli_distribution(0.5)(gen); }
  Eigen::Vector3d vec(double r) { return {uniform(-r, r), uniform(-r, r), uniform(-r, r)}; }
  /// A random pose within `radius_mm` per axis, a uniformly random unit quaternion.
  VrPose pose(double radius_mm = 3000.0) {
    VrPose p;
    p.x = static_cast<float>(uniform(-radius_mm, radius_mm));
    p.y = static_cast<float>(uniform(-radius_mm, radius_mm));
    p.z = static_cast<float>(uniform(-radius_mm, radius_mm));
    p.rx = static_cast<float>(uniform(-3.0, 3.0));
    p.ry = static_cast<float>(uniform(-3.0, 3.0));
    p.rz = static_cast<float>(uniform(-3.0, 3.0));
    double q[4] = {normal(), normal(), normal(), normal()};
    const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    p.qrw = static_cast<float>(q[0] / n);
    p.qrx = static_cast<float>(q[1] / n);
    p.qry = static_cast<float>(q[2] / n);
    p.qrz = static_cast<float>(q[3] / n);
    return p;
  }
  VrController controller() {
    VrController c;
    c.trigger = static_cast<float>(uniform(0.0, 1.0));
    c.grab = static_cast<float>(uniform(0.0, 1.0));
    c.x = static_cast<float>(uniform(-1.0, 1.0));
    c.y = static_cast<float>(uniform(-1.0, 1.0));
    c.thumbstick_cap_touch = static_cast<float>(uniform(0.0, 1.0));
    c.a_button = coin();
    c.a_button_cap_touch = static_cast<float>(uniform(0.0, 1.0));
    c.b_button = coin();
    c.b_button_cap_touch = static_cast<float>(uniform(0.0, 1.0));
    return c;
  }
};

/// `T` is the pose of `p` if hand-local vectors land where Unreal puts them, mirrored.
void check_pose_oracle(const Eigen::Isometry3d& T, const VrPose& p, Rng& rng) {
  const Eigen::Matrix3d R = T.linear();
  CHECK(std::abs(R.determinant() - 1.0) < 1e-12);
  CHECK((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-12);
  const Eigen::Vector3d p_m = mirror(position_mm(p)) / 1000.0;
  CHECK((T.translation() - p_m).norm() < 1e-12);
  const Eigen::Vector3d vs[] = {Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(), Eigen::Vector3d::UnitZ(),
                                rng.vec(1.0), rng.vec(0.5)};
  for (const auto& v : vs) {
    const Eigen::Vector3d expected = mirror(unreal_rotate(quat_of(p), v)) + p_m;
    const Eigen::Vector3d got = T * mirror(v);
    CHECK((got - expected).norm() < 1e-9);
  }
}

void check_error(const MessageError& e, std::string_view message, std::string_view field, std::string_view what) {
  CHECK(std::string_view(e.message) == message);
  CHECK(std::string_view(e.field) == field);
  CHECK(std::string_view(e.what) == what);
}
void check_error(const ArmMessageError& e, std::string_view field, int index, std::string_view what) {
  CHECK(std::string_view(e.field) == field);
  CHECK(e.index == index);
  CHECK(std::string_view(e.what) == what);
}

float& pose_field(VrPose& p, int i) {
  float* fields[] = {&p.x, &p.y, &p.z, &p.rx, &p.ry, &p.rz, &p.qrx, &p.qry, &p.qrz, &p.qrw};
  return *fields[i];
}
constexpr const char* pose_field_names[] = {"x", "y", "z", "rx", "ry", "rz", "qrx", "qry", "qrz", "qrw"};

}  // namespace

// ======================================================================
// 1. VR poses
// ======================================================================

TEST_CASE("ice: VR poses map from Unreal's left-handed mm frame to duet's metres", "[ice]") {
  Rng rng;
  const VrMapping mapping;
  SECTION("seeded random poses agree with the mirrored Hamilton rotation") {
    for (int i = 0; i < 500; ++i) {
      const VrPose p = rng.pose();
      const auto T = duet::ice::to_vr_world_T(p, "head", mapping);
      INFO("pose " << i << ": " << p.x << " " << p.y << " " << p.z << " q " << p.qrx << " " << p.qry << " "
                   << p.qrz << " " << p.qrw);
      REQUIRE(T.has_value());
      check_pose_oracle(*T, p, rng);
      // −q is the same rotation.
      VrPose neg = p;
      neg.qrx = -p.qrx, neg.qry = -p.qry, neg.qrz = -p.qrz, neg.qrw = -p.qrw;
      const auto Tn = duet::ice::to_vr_world_T(neg, "head", mapping);
      REQUIRE(Tn.has_value());
      CHECK((Tn->matrix() - T->matrix()).cwiseAbs().maxCoeff() < 1e-12);
    }
  }
  SECTION("hand-picked: identity, Unreal yaw right, half turns") {
    VrPose p;
    p.x = 1000.0f, p.y = 500.0f, p.z = -250.0f;  // 1 m forward, 0.5 m to Unreal's right, 0.25 m down
    auto T = duet::ice::to_vr_world_T(p, "head", mapping);
    REQUIRE(T.has_value());
    CHECK((T->translation() - Eigen::Vector3d(1.0, -0.5, -0.25)).norm() < 1e-12);
    CHECK(T->linear().isApprox(Eigen::Matrix3d::Identity(), 1e-12));
    // +90° about Unreal's z (up): forward turns to Unreal's right, which is duet's −y.
    const float h = static_cast<float>(std::sqrt(0.5));
    p.qrw = h, p.qrx = 0, p.qry = 0, p.qrz = h;
    T = duet::ice::to_vr_world_T(p, "head", mapping);
    REQUIRE(T.has_value());
    CHECK((T->linear() * Eigen::Vector3d::UnitX() - Eigen::Vector3d(0, -1, 0)).norm() < 1e-6);
    CHECK((T->linear() * Eigen::Vector3d::UnitZ() - Eigen::Vector3d(0, 0, 1)).norm() < 1e-6);
    check_pose_oracle(*T, p, rng);
    for (int axis = 0; axis < 3; ++axis) {  // 180° about each axis
      p.qrw = 0, p.qrx = axis == 0 ? 1.0f : 0.0f, p.qry = axis == 1 ? 1.0f : 0.0f, p.qrz = axis == 2 ? 1.0f : 0.0f;
      T = duet::ice::to_vr_world_T(p, "head", mapping);
      REQUIRE(T.has_value());
      check_pose_oracle(*T, p, rng);
    }
  }
  SECTION("near-unit quaternions are accepted and normalised, others refused") {
    for (int i = 0; i < 200; ++i) {
      VrPose p = rng.pose();
      const double scale = rng.coin() ? 1.0 + rng.uniform(0.0, 0.9e-3) : 1.0 - rng.uniform(0.0, 0.9e-3);
      VrPose s = p;
      s.qrx = static_cast<float>(p.qrx * scale), s.qry = static_cast<float>(p.qry * scale);
      s.qrz = static_cast<float>(p.qrz * scale), s.qrw = static_cast<float>(p.qrw * scale);
      const auto T = duet::ice::to_vr_world_T(s, "left pose", mapping);
      INFO("scale " << scale);
      REQUIRE(T.has_value());
      check_pose_oracle(*T, s, rng);  // the oracle normalises

      const double bad = rng.coin() ? 1.0 + rng.uniform(1.1e-3, 0.5) : 1.0 - rng.uniform(1.1e-3, 0.5);
      s.qrx = static_cast<float>(p.qrx * bad), s.qry = static_cast<float>(p.qry * bad);
      s.qrz = static_cast<float>(p.qrz * bad), s.qrw = static_cast<float>(p.qrw * bad);
      const auto R = duet::ice::to_vr_world_T(s, "left pose", mapping);
      INFO("bad scale " << bad);
      REQUIRE_FALSE(R.has_value());
      check_error(R.error(), "left pose", "quaternion", "not a unit quaternion");
    }
    VrPose zero;
    zero.qrw = 0;
    const auto Z = duet::ice::to_vr_world_T(zero, "right pose", mapping);
    REQUIRE_FALSE(Z.has_value());
    check_error(Z.error(), "right pose", "quaternion", "not a unit quaternion");
    // The tolerance is the mapping's.
    VrMapping loose;
    loose.quaternion_norm_tolerance = 0.1;
    VrPose big;
    big.qrw = 1.05f;
    CHECK(duet::ice::to_vr_world_T(big, "head", loose).has_value());
    CHECK_FALSE(duet::ice::to_vr_world_T(big, "head", mapping).has_value());
  }
  SECTION("every field not finite is refused by name") {
    for (int f = 0; f < 10; ++f) {
      for (const float bad : {nan_f, inf_f, -inf_f}) {
        VrPose p = rng.pose();
        pose_field(p, f) = bad;
        const auto T = duet::ice::to_vr_world_T(p, "right pose", mapping);
        INFO("field " << pose_field_names[f] << " = " << bad);
        REQUIRE_FALSE(T.has_value());
        check_error(T.error(), "right pose", pose_field_names[f], "not finite");
        CHECK(T.error().text() == std::string("right pose.") + pose_field_names[f] + ": not finite");
      }
    }
  }
  SECTION("positions beyond max_position_m are out of range") {
    for (int i = 0; i < 200; ++i) {
      const Eigen::Vector3d dir = Eigen::Vector3d(rng.normal(), rng.normal(), rng.normal()).normalized();
      VrPose p = rng.pose();
      const auto place = [&](double r_mm) {
        p.x = static_cast<float>(dir.x() * r_mm), p.y = static_cast<float>(dir.y() * r_mm),
        p.z = static_cast<float>(dir.z() * r_mm);
      };
      place(rng.uniform(0.0, 9990.0));
      CHECK(duet::ice::to_vr_world_T(p, "head", mapping).has_value());
      place(rng.uniform(10010.0, 1e6));
      const auto T = duet::ice::to_vr_world_T(p, "head", mapping);
      REQUIRE_FALSE(T.has_value());
      CHECK(std::string_view(T.error().message) == "head");
      CHECK(std::string_view(T.error().what) == "out of range");
    }
    VrMapping near;
    near.max_position_m = 1.0;
    VrPose p;
    p.z = 1500.0f;
    CHECK_FALSE(duet::ice::to_vr_world_T(p, "head", near).has_value());
    p.z = 900.0f;
    CHECK(duet::ice::to_vr_world_T(p, "head", near).has_value());
  }
}

// ======================================================================
// 2. Operator samples
// ======================================================================

TEST_CASE("ice: operator sample from three poses and two controllers", "[ice]") {
  Rng rng;
  SECTION("poses, triggers, enabling grabs and buttons for every enabling choice") {
    const EnablingHand choices[] = {EnablingHand::own, EnablingHand::left, EnablingHand::right};
    for (int i = 0; i < 300; ++i) {
      VrMapping mapping;
      mapping.left_arm_enable = choices[i % 3];
      mapping.right_arm_enable = choices[(i / 3) % 3];
      const VrPose head = rng.pose(), left = rng.pose(), right = rng.pose();
      const VrController lc = rng.controller(), rc = rng.controller();
      const auto s = duet::ice::to_operator_sample(head, left, right, lc, rc, mapping);
      INFO("case " << i << " enables " << static_cast<int>(mapping.left_arm_enable) << "/"
                   << static_cast<int>(mapping.right_arm_enable));
      REQUIRE(s.has_value());
      check_pose_oracle(s->vr_world_T_head, head, rng);
      check_pose_oracle(s->left.vr_world_T_hand, left, rng);
      check_pose_oracle(s->right.vr_world_T_hand, right, rng);
      CHECK(s->left.trigger == static_cast<double>(lc.trigger));
      CHECK(s->right.trigger == static_cast<double>(rc.trigger));
      const auto enabling = [&](EnablingHand e, const VrController& own) {
        return static_cast<double>(e == EnablingHand::own ? own.grab : e == EnablingHand::left ? lc.grab : rc.grab);
      };
      CHECK(s->left.grip == enabling(mapping.left_arm_enable, lc));
      CHECK(s->right.grip == enabling(mapping.right_arm_enable, rc));
      const auto buttons = [](const VrController& c) {
        std::uint32_t b = 0;
        if (c.a_button) b |= static_cast<std::uint32_t>(HandButton::a);
        if (c.b_button) b |= static_cast<std::uint32_t>(HandButton::b) | static_cast<std::uint32_t>(HandButton::reset);
        return b;
      };
      CHECK(s->left.buttons == buttons(lc));
      CHECK(s->right.buttons == buttons(rc));
      CHECK(s->left.tracked);
      CHECK(s->right.tracked);
      CHECK(duet::Interpolation<duet::OperatorSample>::valid(*s));
    }
  }
  SECTION("analog values: float slop clamped, farther out or not finite refused") {
    const VrMapping mapping;
    const VrPose head = rng.pose(), left = rng.pose(), right = rng.pose();
    struct Case {
      float value;
      bool ok;
      double clamped;
      const char* what;
    };
    const Case cases[] = {{0.0f, true, 0.0, ""},           {1.0f, true, 1.0, ""},
                          {1.0005f, true, 1.0, ""},        {-0.0005f, true, 0.0, ""},
                          {1.002f, false, 0, "out of range"}, {-0.002f, false, 0, "out of range"},
                          {5.0f, false, 0, "out of range"},   {nan_f, false, 0, "not finite"},
                          {inf_f, false, 0, "not finite"},    {-inf_f, false, 0, "not finite"}};
    for (const auto& c : cases) {
      for (int hand = 0; hand < 2; ++hand) {
        for (int field = 0; field < 2; ++field) {
          VrController lc = rng.controller(), rc = rng.controller();
          VrController& ctl = hand == 0 ? lc : rc;
          (field == 0 ? ctl.trigger : ctl.grab) = c.value;
          INFO("value " << c.value << " hand " << hand << " field " << field);
          // Enabled by the other hand: a bad grab is refused all the same.
          VrMapping m = mapping;
          m.left_arm_enable = EnablingHand::right;
          m.right_arm_enable = EnablingHand::left;
          for (const VrMapping& mm : {mapping, m}) {
            const auto s = duet::ice::to_operator_sample(head, left, right, lc, rc, mm);
            if (c.ok) {
              REQUIRE(s.has_value());
              const duet::HandInput& h = hand == 0 ? s->left : s->right;
              const duet::HandInput& other = hand == 0 ? s->right : s->left;
              if (field == 0) {
                CHECK(h.trigger == c.clamped);
              } else {
                CHECK((mm.left_arm_enable == EnablingHand::own ? h : other).grip == c.clamped);
              }
            } else {
              REQUIRE_FALSE(s.has_value());
              check_error(s.error(), hand == 0 ? "left controller" : "right controller", field == 0 ? "trigger" : "grab",
                          c.what);
            }
          }
        }
      }
    }
  }
  SECTION("a bad pose names its message") {
    const VrMapping mapping;
    const char* names[] = {"head", "left pose", "right pose"};
    for (int which = 0; which < 3; ++which) {
      for (int f = 0; f < 10; ++f) {
        VrPose poses[3] = {rng.pose(), rng.pose(), rng.pose()};
        pose_field(poses[which], f) = nan_f;
        const auto s = duet::ice::to_operator_sample(poses[0], poses[1], poses[2], rng.controller(),
                                                     rng.controller(), mapping);
        REQUIRE_FALSE(s.has_value());
        check_error(s.error(), names[which], pose_field_names[f], "not finite");
      }
      VrPose poses[3] = {rng.pose(), rng.pose(), rng.pose()};
      poses[which].z = 20000.0f;
      const auto s = duet::ice::to_operator_sample(poses[0], poses[1], poses[2], rng.controller(), rng.controller(),
                                                   mapping);
      REQUIRE_FALSE(s.has_value());
      CHECK(std::string_view(s.error().message) == names[which]);
      CHECK(std::string_view(s.error().what) == "out of range");
    }
  }
  SECTION("the refused sample cannot be applied") {
    const duet::OperatorSample s = duet::ice::refused_sample();
    for (const duet::HandInput* h : {&s.left, &s.right}) {
      CHECK(std::isnan(h->grip));
      CHECK(h->vr_world_T_hand.matrix().topRows<3>().array().isNaN().all());
    }
    CHECK_FALSE(duet::Interpolation<duet::OperatorSample>::valid(s));
  }
}

// ======================================================================
// 3. Haptics
// ======================================================================

TEST_CASE("ice: haptic intensity clamped, silent means no frequency", "[ice]") {
  Rng rng;
  for (int i = 0; i < 300; ++i) {
    const double in = rng.uniform(-2.0, 3.0);
    const double f = rng.uniform(0.01, 1.0);
    const auto h = duet::ice::to_vr_haptic(in, f);
    const double expected = in < 0.0 ? 0.0 : in > 1.0 ? 1.0 : in;
    INFO("intensity " << in << " frequency " << f);
    CHECK(h.intensity == static_cast<float>(expected));
    CHECK(h.frequency == (expected == 0.0 ? 0.0f : static_cast<float>(f)));
  }
  const auto n = duet::ice::to_vr_haptic(nan_d, 0.5);
  CHECK(n.intensity == 0.0f);
  CHECK(n.frequency == 0.0f);
  const auto z = duet::ice::to_vr_haptic(0.0, 0.5);
  CHECK(z.intensity == 0.0f);
  CHECK(z.frequency == 0.0f);
  const auto one = duet::ice::to_vr_haptic(1.0, 0.5);
  CHECK(one.intensity == 1.0f);
  CHECK(one.frequency == 0.5f);
}

// ======================================================================
// 4. KinovaArm messages
// ======================================================================

TEST_CASE("ice: KinovaArm joint readings in degrees become radians", "[ice]") {
  Rng rng;
  const auto joints = [&] {
    std::array<duet::ice::WireJoint, 7> js{};
    for (int j = 0; j < 7; ++j) {
      js[static_cast<std::size_t>(j)] = {j, static_cast<float>(rng.uniform(-360.0, 360.0)),
                                          static_cast<float>(rng.uniform(-80.0, 80.0))};
    }
    return js;
  };
  SECTION("values") {
    for (int i = 0; i < 300; ++i) {
      const auto js = joints();
      const auto r = duet::ice::to_arm_reading(js.data(), js.size());
      REQUIRE(r.has_value());
      for (std::size_t j = 0; j < 7; ++j) {
        // A first reading has no previous one: the whole turn nearest 0 (brute force).
        double q = static_cast<double>(js[j].angle_deg) / deg_per_rad;
        for (const double shift : {-2.0 * M_PI, 2.0 * M_PI})
          if (std::abs(q + shift) < std::abs(q)) q += shift;
        const double qd = static_cast<double>(js[j].velocity_deg_s) / deg_per_rad;
        const int k = static_cast<int>(j);
        CHECK(std::abs(r->q_rad[k] - q) <= 1e-14 * std::max(1.0, std::abs(q)));
        CHECK(std::abs(r->qd_rad_s[k] - qd) <= 1e-14 * std::max(1.0, std::abs(qd)));
      }
    }
    // Hand-picked: 90° is π/2, −180°/s is −π rad/s.
    auto js = joints();
    js[3].angle_deg = 90.0f;
    js[3].velocity_deg_s = -180.0f;
    const auto r = duet::ice::to_arm_reading(js.data(), js.size());
    REQUIRE(r.has_value());
    CHECK(std::abs(r->q_rad[3] - std::numbers::pi / 2) < 1e-15);
    CHECK(std::abs(r->qd_rad_s[3] + std::numbers::pi) < 1e-15);
  }
  SECTION("refusals") {
    std::array<duet::ice::WireJoint, 9> many{};
    for (int j = 0; j < 9; ++j) many[static_cast<std::size_t>(j)].id = j;
    for (const std::size_t count : {std::size_t{0}, std::size_t{1}, std::size_t{6}, std::size_t{8}, std::size_t{9}}) {
      const auto r = duet::ice::to_arm_reading(many.data(), count);
      INFO("count " << count);
      REQUIRE_FALSE(r.has_value());
      check_error(r.error(), "joints", -1, "wrong length");
    }
    for (int j = 0; j < 6; ++j) {  // swap j and j+1: j is the first out of order
      auto js = joints();
      std::swap(js[static_cast<std::size_t>(j)].id, js[static_cast<std::size_t>(j) + 1].id);
      const auto r = duet::ice::to_arm_reading(js.data(), js.size());
      REQUIRE_FALSE(r.has_value());
      check_error(r.error(), "id", j, "out of order");
    }
    {
      auto js = joints();
      for (auto& x : js) x.id += 1;  // ids 1 … 7
      const auto r = duet::ice::to_arm_reading(js.data(), js.size());
      REQUIRE_FALSE(r.has_value());
      check_error(r.error(), "id", 0, "out of order");
    }
    for (int j = 0; j < 7; ++j) {
      for (const float bad : {nan_f, inf_f, -inf_f}) {
        auto js = joints();
        js[static_cast<std::size_t>(j)].angle_deg = bad;
        auto r = duet::ice::to_arm_reading(js.data(), js.size());
        REQUIRE_FALSE(r.has_value());
        check_error(r.error(), "angle", j, "not finite");
        js = joints();
        js[static_cast<std::size_t>(j)].velocity_deg_s = bad;
        r = duet::ice::to_arm_reading(js.data(), js.size());
        REQUIRE_FALSE(r.has_value());
        check_error(r.error(), "velocity", j, "not finite");
      }
    }
  }
}

TEST_CASE("ice: KinovaArm joint speeds to and from degrees per second", "[ice]") {
  Rng rng;
  const auto random_max = [&] {
    Vec7 m;
    for (int j = 0; j < 7; ++j) m[j] = rng.uniform(0.3, 3.5);
    return m;
  };
  SECTION("to_wire_speeds is radians · 180/π in float") {
    for (int i = 0; i < 300; ++i) {
      Vec7 qd;
      for (int j = 0; j < 7; ++j) qd[j] = rng.uniform(-3.0, 3.0);
      float out[7];
      duet::ice::to_wire_speeds(qd, out);
      for (int j = 0; j < 7; ++j) {
        const double expected = qd[j] * deg_per_rad;
        CHECK(std::abs(static_cast<double>(out[j]) - expected) <= 1.2e-7 * std::abs(expected) + 1e-30);
      }
    }
    Vec7 qd = Vec7::Zero();
    qd[0] = std::numbers::pi;
    qd[1] = -std::numbers::pi / 2;
    float out[7];
    duet::ice::to_wire_speeds(qd, out);
    CHECK(out[0] == 180.0f);
    CHECK(out[1] == -90.0f);
    CHECK(out[2] == 0.0f);
  }
  SECTION("from_wire_speeds: values, round trips, limits") {
    for (int i = 0; i < 300; ++i) {
      const Vec7 max = random_max();
      float deg[7];
      for (int j = 0; j < 7; ++j) deg[j] = static_cast<float>(rng.uniform(-0.999, 0.999) * max[j] * deg_per_rad);
      const auto r = duet::ice::from_wire_speeds(deg, 7, max);
      REQUIRE(r.has_value());
      for (int j = 0; j < 7; ++j) CHECK(std::abs((*r)[j] - static_cast<double>(deg[j]) / deg_per_rad) < 1e-14);

      // Round trip of an arbitrary command within the limits, and at exactly ±max.
      Vec7 qd;
      for (int j = 0; j < 7; ++j) qd[j] = rng.uniform(-1.0, 1.0) * max[j];
      for (int k = 0; k < 3; ++k) {
        if (k == 1) qd = max;
        if (k == 2) qd = -max;
        float wire[7];
        duet::ice::to_wire_speeds(qd, wire);
        const auto back = duet::ice::from_wire_speeds(wire, 7, max);
        INFO("round trip " << k);
        REQUIRE(back.has_value());
        for (int j = 0; j < 7; ++j) CHECK(std::abs((*back)[j] - qd[j]) <= 1.2e-7 * std::abs(qd[j]));
      }
      // Beyond the limit by much more than float rounding: refused at that joint.
      const int j = static_cast<int>(rng.uniform(0.0, 7.0)) % 7;
      for (const double over : {1e-5, 1e-3, 1.0}) {
        for (const double sign : {1.0, -1.0}) {
          Vec7 cmd = max * 0.5;
          cmd[j] = sign * max[j] * (1.0 + over);
          float wire[7];
          for (int k = 0; k < 7; ++k) wire[k] = static_cast<float>(cmd[k] * deg_per_rad);
          const auto bad = duet::ice::from_wire_speeds(wire, 7, max);
          INFO("joint " << j << " over by " << over << " sign " << sign);
          REQUIRE_FALSE(bad.has_value());
          check_error(bad.error(), "jointSpeeds", j, "out of range");
        }
      }
    }
  }
  SECTION("refusals: length and finiteness") {
    const Vec7 max = Vec7::Constant(2.0);
    float many[9] = {};
    for (const std::size_t count : {std::size_t{0}, std::size_t{6}, std::size_t{8}, std::size_t{9}}) {
      const auto r = duet::ice::from_wire_speeds(many, count, max);
      REQUIRE_FALSE(r.has_value());
      check_error(r.error(), "jointSpeeds", -1, "wrong length");
    }
    for (int j = 0; j < 7; ++j) {
      for (const float bad : {nan_f, inf_f, -inf_f}) {
        float deg[7] = {};
        deg[j] = bad;
        const auto r = duet::ice::from_wire_speeds(deg, 7, max);
        REQUIRE_FALSE(r.has_value());
        check_error(r.error(), "jointSpeeds", j, "not finite");
      }
    }
  }
}

// ======================================================================
// 5. The "robocomp" configuration object
// ======================================================================

namespace {

void check_equal(const duet::ice::RoboCompConfig& a, const duet::ice::RoboCompConfig& b) {
  CHECK(a.topic_manager == b.topic_manager);
  CHECK(a.vr_topic == b.vr_topic);
  CHECK(a.subscriber_endpoints == b.subscriber_endpoints);
  CHECK(a.mapping.left_arm_enable == b.mapping.left_arm_enable);
  CHECK(a.mapping.right_arm_enable == b.mapping.right_arm_enable);
  CHECK(a.mapping.max_position_m == b.mapping.max_position_m);
  CHECK(a.mapping.quaternion_norm_tolerance == b.mapping.quaternion_norm_tolerance);
  CHECK(a.mapping.analog_tolerance == b.mapping.analog_tolerance);
  CHECK(a.min_stamp_spacing_ms == b.min_stamp_spacing_ms);
  CHECK(a.haptic_rate_hz == b.haptic_rate_hz);
  CHECK(a.haptic_frequency == b.haptic_frequency);
  CHECK(a.left_arm_proxy == b.left_arm_proxy);
  CHECK(a.right_arm_proxy == b.right_arm_proxy);
  CHECK(a.call_timeout_ms == b.call_timeout_ms);
  CHECK(a.retry_after_ms == b.retry_after_ms);
  CHECK(a.link_period_ms == b.link_period_ms);
  CHECK(a.command_stale_ms == b.command_stale_ms);
  CHECK(a.left_arm_endpoints == b.left_arm_endpoints);
  CHECK(a.right_arm_endpoints == b.right_arm_endpoints);
  CHECK(a.arm_identity == b.arm_identity);
  CHECK(a.served_command_timeout_ms == b.served_command_timeout_ms);
}

void check_reference_values(const duet::ice::RoboCompConfig& c) {
  CHECK(c.topic_manager == "IceStorm/TopicManager:default -p 9999");
  CHECK(c.vr_topic == "VRControllerPub");
  CHECK(c.left_arm_proxy == "kinovaarm:tcp -h localhost -p 10006");
  CHECK(c.right_arm_proxy == "kinovaarm:tcp -h localhost -p 10005");
  CHECK(c.mapping.left_arm_enable == EnablingHand::own);
  CHECK(c.mapping.right_arm_enable == EnablingHand::own);
  CHECK(c.mapping.max_position_m == 10.0);
  CHECK(c.mapping.quaternion_norm_tolerance == 1e-3);
  CHECK(c.mapping.analog_tolerance == 1e-3);
}

// examples/config/robocomp.json, found from this file (tests/ is beside examples/).
const std::filesystem::path robocomp_json =
    std::filesystem::path(__FILE__).parent_path().parent_path() / "examples" / "config" / "robocomp.json";

nlohmann::json example_object() {
  std::ifstream in(robocomp_json);
  return nlohmann::json::parse(in)["robocomp"];
}

bool names(const std::expected<duet::ice::RoboCompConfig, std::string>& r, const std::string& key) {
  INFO((r.has_value() ? std::string("accepted") : "error: " + r.error()));
  CHECK_FALSE(r.has_value());
  return !r.has_value() && r.error().find("robocomp." + key) != std::string::npos;
}

}  // namespace

TEST_CASE("ice: the robocomp configuration object", "[ice]") {
  SECTION("null or empty: the reference system's defaults") {
    for (const nlohmann::json& j : {nlohmann::json(), nlohmann::json::object()}) {
      const auto c = duet::ice::parse_robocomp_config(j);
      REQUIRE(c.has_value());
      check_reference_values(*c);
      check_equal(*c, duet::ice::RoboCompConfig{});
    }
  }
  SECTION("examples/config/robocomp.json loads and equals the defaults") {
    const auto c = duet::ice::load_robocomp_config(robocomp_json);
    INFO((c.has_value() ? std::string("ok") : c.error()));
    REQUIRE(c.has_value());
    check_reference_values(*c);
    check_equal(*c, duet::ice::RoboCompConfig{});
  }
  SECTION("values are read") {
    nlohmann::json j = {{"vr_topic", "Other"},         {"call_timeout_ms", 35},
                        {"left_arm_enable", "right"},  {"right_arm_enable", "left"},
                        {"max_position_m", 2.5},       {"haptic_frequency", 0.25}};
    const auto c = duet::ice::parse_robocomp_config(j);
    REQUIRE(c.has_value());
    CHECK(c->vr_topic == "Other");
    CHECK(c->call_timeout_ms == 35.0);
    CHECK(c->mapping.left_arm_enable == EnablingHand::right);
    CHECK(c->mapping.right_arm_enable == EnablingHand::left);
    CHECK(c->mapping.max_position_m == 2.5);
    CHECK(c->haptic_frequency == 0.25);
    CHECK(c->topic_manager == "IceStorm/TopicManager:default -p 9999");
    for (const char* e : {"own", "left", "right"}) {
      const auto d = duet::ice::parse_robocomp_config({{"left_arm_enable", e}});
      REQUIRE(d.has_value());
      CHECK(d->mapping.left_arm_enable ==
            (std::string_view(e) == "own" ? EnablingHand::own
                                          : std::string_view(e) == "left" ? EnablingHand::left : EnablingHand::right));
    }
  }
  SECTION("strict: unknown keys, wrong types, non-positive numbers, bad enables") {
    std::expected<duet::ice::RoboCompConfig, std::string> r;
    REQUIRE_NOTHROW(r = duet::ice::parse_robocomp_config({{"bogus_key", 1}}));
    CHECK(names(r, "bogus_key"));
    REQUIRE_NOTHROW(r = duet::ice::parse_robocomp_config({{"vr_topic", "x"}, {"topicmanager", "y"}}));
    CHECK(names(r, "topicmanager"));
    const nlohmann::json example = example_object();
    REQUIRE(example.is_object());
    for (const auto& [key, value] : example.items()) {
      INFO("key " << key);
      if (value.is_number()) {
        for (const nlohmann::json& bad : {nlohmann::json("20"), nlohmann::json(true), nlohmann::json::array(),
                                          nlohmann::json(0), nlohmann::json(-1.5), nlohmann::json(nan_d)}) {
          INFO("value " << bad.dump());
          const nlohmann::json j = {{key, bad}};  // one key at a time, so the error can only name it
          REQUIRE_NOTHROW(r = duet::ice::parse_robocomp_config(j));
          CHECK(names(r, key));
        }
      } else {
        REQUIRE(value.is_string());
        for (const nlohmann::json& bad : {nlohmann::json(1), nlohmann::json(false), nlohmann::json::object()}) {
          INFO("value " << bad.dump());
          const nlohmann::json j = {{key, bad}};  // one key at a time, so the error can only name it
          REQUIRE_NOTHROW(r = duet::ice::parse_robocomp_config(j));
          CHECK(names(r, key));
        }
      }
    }
    for (const char* key : {"left_arm_enable", "right_arm_enable"}) {
      for (const char* bad : {"both", "", "Own", "LEFT"}) {
        REQUIRE_NOTHROW(r = duet::ice::parse_robocomp_config({{key, bad}}));
        CHECK(names(r, key));
      }
    }
  }
}

// What the reference system's own Kinova components send (Kortex's actuator
// positions in [0, 360) degrees, ids sometimes left 0, speeds in rad/s for the
// 2024 C++ component): the oracle is a search over whole turns for the angle
// nearest the previous reading, and the closed forms of the units.
TEST_CASE("KinovaArm readings: 0 … 360 degrees unwrap to the nearest turn, unset ids, units", "[ice]") {
  namespace ice = duet::ice;
  std::mt19937_64 rng(duet::test::seed() + 77);
  std::uniform_real_distribution<double> previous_deg(-700.0, 700.0), step_deg(-170.0, 170.0);
  for (int trial = 0; trial < 2000; ++trial) {
    Eigen::Matrix<double, 7, 1> previous;
    std::array<ice::WireJoint, 7> wire{};
    Eigen::Matrix<double, 7, 1> truth;
    for (int j = 0; j < 7; ++j) {
      previous[j] = previous_deg(rng) * std::numbers::pi / 180.0;
      truth[j] = previous[j] + step_deg(rng) * std::numbers::pi / 180.0;  // within half a turn of the last
      double reported = std::fmod(truth[j] * 180.0 / std::numbers::pi, 360.0);
      if (reported < 0.0) reported += 360.0;  // as Kortex reports it
      wire[static_cast<std::size_t>(j)] = {j, static_cast<float>(reported), 0.0f};
    }
    auto reading = ice::to_arm_reading(wire.data(), wire.size(), ice::AngleUnit::deg, &previous);
    REQUIRE(reading);
    for (int j = 0; j < 7; ++j) {
      // Brute force: of every whole-turn shift of the reported angle, the one nearest the previous reading.
      const double reported = std::numbers::pi / 180.0 * static_cast<double>(wire[static_cast<std::size_t>(j)].angle_deg);
      double best = reported;
      for (int k = -5; k <= 5; ++k) {
        const double candidate = reported + 2.0 * std::numbers::pi * k;
        if (std::abs(candidate - previous[j]) < std::abs(best - previous[j])) best = candidate;
      }
      CHECK(reading->q_rad[j] == Approx(best).margin(1e-12));
      CHECK(reading->q_rad[j] == Approx(truth[j]).margin(1e-5));  // float degrees on the wire
    }
  }
  // The first reading has no previous one: −20° reported as 340° is −20°, not 340°.
  std::array<ice::WireJoint, 7> first{};
  for (int j = 0; j < 7; ++j) first[static_cast<std::size_t>(j)] = {j, 340.0f, 0.0f};
  auto reading = ice::to_arm_reading(first.data(), first.size());
  REQUIRE(reading);
  CHECK(reading->q_rad[1] == Approx(-20.0 * std::numbers::pi / 180.0).margin(1e-6));
  // Ids all 0 (the Python component never sets them): taken in order; ids mixed up are refused.
  for (auto& w : first) w.id = 0;
  CHECK(ice::to_arm_reading(first.data(), first.size()).has_value());
  first[3].id = 2;
  CHECK(!ice::to_arm_reading(first.data(), first.size()).has_value());
  // Radians on the wire: taken as they are.
  std::array<ice::WireJoint, 7> rad{};
  for (int j = 0; j < 7; ++j) rad[static_cast<std::size_t>(j)] = {j, 0.5f, -0.25f};
  reading = ice::to_arm_reading(rad.data(), rad.size(), ice::AngleUnit::rad);
  REQUIRE(reading);
  CHECK(reading->q_rad[0] == Approx(0.5).margin(1e-7));
  CHECK(reading->qd_rad_s[0] == Approx(-0.25).margin(1e-7));
  // Speeds out in rad/s, back in rad/s; 0.1 rad/s is 5.7296 deg/s.
  const Eigen::Matrix<double, 7, 1> qd = Eigen::Matrix<double, 7, 1>::Constant(0.1);
  std::array<float, 7> out{};
  ice::to_wire_speeds(qd, out.data(), ice::AngleUnit::rad);
  CHECK(out[0] == Approx(0.1f));
  ice::to_wire_speeds(qd, out.data(), ice::AngleUnit::deg);
  CHECK(out[0] == Approx(5.729578f));
  auto back = ice::from_wire_speeds(out.data(), out.size(), Eigen::Matrix<double, 7, 1>::Constant(1.0), ice::AngleUnit::deg);
  REQUIRE(back);
  CHECK((*back)[0] == Approx(0.1).margin(1e-7));
  // The config reads the units ("deg" / "rad", "deg/s" / "rad/s"); the default is deg and rad/s.
  const auto c = duet::ice::parse_robocomp_config(nlohmann::json::object());
  REQUIRE(c);
  CHECK(c->units.angles == ice::AngleUnit::deg);
  CHECK(c->units.speeds == ice::AngleUnit::rad);
  const auto d = duet::ice::parse_robocomp_config({{"arm_speed_unit", "deg/s"}, {"arm_angle_unit", "rad"}});
  REQUIRE(d);
  CHECK(d->units.speeds == ice::AngleUnit::deg);
  CHECK(d->units.angles == ice::AngleUnit::rad);
  CHECK(!duet::ice::parse_robocomp_config({{"arm_speed_unit", "deg"}}).has_value());
}
