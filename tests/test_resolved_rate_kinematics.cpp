// Two requirements of the resolved-rate step's kinematics, each against an
// oracle apart from the code under test:
// (a) ResolvedRate::step(at_q, …), from a KinematicsData on which
//     compute_tool_jacobian ran, gives exactly what step(q, …) gives at
//     at_q.q: every field of the result, and the same input errors. The
//     oracle is the q overload, on its own ResolvedRate, stepped through the
//     same sequence (so hidden state would show too).
// (b) manipulability(data) = sqrt(det(J Jᵀ)) = ∏ σ_i(J), accurate near
//     singularities: J = U·diag(σ)·Vᵀ with σ_min down to 1e-12, against
//     ∏ σ and against det(J Jᵀ) of the stored J in quadruple precision
//     (J's entries are doubles, so the Gram matrix in 113 bits is exact to
//     ~1e-34, and its determinant good to ~κ²·1e-34 relative).

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <Eigen/QR>
#include <Eigen/SVD>

#include <duet/ik/resolved_rate.hpp>
#include <duet/kinematics/jacobian.hpp>
#include <duet/kinematics/manipulability.hpp>
#include <duet/model/urdf.hpp>

#include "support/paths.hpp"
#include "support/random_chain.hpp"
#include "support/seed.hpp"

namespace {

__extension__ typedef __float128 Quad;

template <int N>
duet::Chain<N> gen3() {
  auto chain = duet::load_chain<N>(duet::test::robot_file("gen3.urdf"), "base_link", "tool_frame");
  REQUIRE(chain);
  return *chain;
}

template <int N>
bool same(const duet::ResolvedRateResult<N>& a, const duet::ResolvedRateResult<N>& b) {
  return a.qd.size() == b.qd.size() && (a.qd.array() == b.qd.array()).all() && a.limited_by == b.limited_by &&
         a.limiting_joint == b.limiting_joint && a.manipulability == b.manipulability &&
         (a.twist_commanded.array() == b.twist_commanded.array()).all() &&
         (a.pose_error.array() == b.pose_error.array()).all() &&
         (a.twist_achieved.array() == b.twist_achieved.array()).all() && a.achieved_ratio == b.achieved_ratio;
}

template <int N>
std::string describe(const duet::ResolvedRateResult<N>& r) {
  std::ostringstream s;
  s.precision(17);
  s << "qd " << r.qd.transpose() << " | limited_by " << static_cast<int>(r.limited_by) << " joint "
    << r.limiting_joint << " | w " << r.manipulability << " | twist " << r.twist_commanded.transpose() << " | error "
    << r.pose_error.transpose() << " | ratio " << r.achieved_ratio;
  return s.str();
}

/// A configuration of one of the kinds the step must handle: uniform in the
/// limits, at or just past a limit, stretched (q = 0), or near singular.
template <class ChainT, class Vector>
void sample_q(const ChainT& chain, std::mt19937_64& rng, int kind, Vector& q) {
  std::uniform_real_distribution<double> chance(0.0, 1.0);
  duet::detail::random_configuration(chain, rng, q);
  const int n = chain.dofs();
  switch (kind % 5) {
    case 0: break;
    case 1:  // near (and a hair beyond) the limits of some joints
      for (int i = 0; i < n; ++i)
        if (chain.joint(i).limits.has_position_limits() && chance(rng) < 0.5) {
          const double d = std::pow(10.0, std::uniform_real_distribution<double>(-6.0, -1.0)(rng));
          const double inside = chance(rng) < 0.85 ? d : -1e-4 * chance(rng);
          q[i] = chance(rng) < 0.5 ? chain.q_min()[i] + inside : chain.q_max()[i] - inside;
        }
      break;
    case 2: q.setZero(); break;  // stretched out: singular
    case 3:                      // elbow and wrist straight, within 1e-6
      for (int i : {1, 3, 5}) q[i] = 1e-6 * (2.0 * chance(rng) - 1.0);
      break;
    case 4: q[5] = 1e-8 * (2.0 * chance(rng) - 1.0); break;  // wrist singular only
  }
}

Eigen::Matrix3d random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
}

/// Near, far and unreachable targets, and the pose itself.
Eigen::Isometry3d sample_target(const Eigen::Isometry3d& base_T_tool, std::mt19937_64& rng, int kind) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Isometry3d T = base_T_tool;
  switch (kind % 4) {
    case 0:
      T.translation() += 0.05 * Eigen::Vector3d(u(rng), u(rng), u(rng));
      T.linear() = Eigen::AngleAxisd(0.2 * u(rng), Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized()) * T.linear();
      break;
    case 1:  // anywhere in a 3 m cube, any orientation
      T.translation() = 1.5 * Eigen::Vector3d(u(rng), u(rng), u(rng));
      T.linear() = random_rotation(rng);
      break;
    case 2:  // out of reach by far
      T.translation() = 1e3 * Eigen::Vector3d(u(rng), u(rng), u(rng));
      T.linear() = random_rotation(rng);
      break;
    case 3: break;  // already there
  }
  return T;
}

template <int N>
void check_overloads_agree(const duet::ResolvedRateConfig& config, std::uint64_t seed_offset, int sequences) {
  using Vector = typename duet::Chain<N>::JointVector;
  const duet::Chain<N> chain = gen3<N>();
  auto by_q = *duet::ResolvedRate<N>::create(chain, config);
  auto by_data = *duet::ResolvedRate<N>::create(chain, config);
  duet::KinematicsData<N> at_q(chain);
  std::mt19937_64 rng(duet::test::seed() + seed_offset);
  std::uniform_real_distribution<double> u(-1.0, 1.0), chance(0.0, 1.0);
  int steps = 0, flags_seen = 0;
  for (int s = 0; s < sequences; ++s) {
    Vector q(chain.dofs());
    sample_q(chain, rng, s, q);
    compute_tool_jacobian(chain, at_q, q);
    const Eigen::Isometry3d target = sample_target(at_q.base_T_tool, rng, s / 5);
    duet::Vector6d twist = duet::Vector6d::Zero();
    if (chance(rng) < 0.5)
      for (int k = 0; k < 6; ++k) twist[k] = std::pow(10.0, 3.0 * u(rng) - 1.0) * u(rng);
    duet::ResolvedRateResult<N> a, b;
    for (int k = 0; k < 20; ++k, ++steps) {  // a short stretch of control ticks
      compute_tool_jacobian(chain, at_q, q);
      const auto ra = by_q.step(q, target, twist, a);
      const auto rb = by_data.step(at_q, target, twist, b);
      INFO("sequence " << s << " tick " << k << " q " << q.transpose());
      REQUIRE(ra.has_value());
      REQUIRE(rb.has_value());
      INFO("by q:    " << describe(a));
      INFO("by data: " << describe(b));
      CHECK(same(a, b));
      flags_seen |= static_cast<int>(a.limited_by);
      // kinematics() holds the tool pose and Jacobian at q in both.
      CHECK(by_q.kinematics().base_T_tool.matrix() == by_data.kinematics().base_T_tool.matrix());
      CHECK(by_q.kinematics().base_J_tool == by_data.kinematics().base_J_tool);
      CHECK(by_data.kinematics().q == q);
      q += 1e-3 * a.qd;
    }
  }
  std::printf("resolved rate (N=%d): %d ticks identical by q and by data; step limits seen 0x%x\n", N, steps,
              flags_seen);
}

bool same_error(const duet::InputError& a, const duet::InputError& b) {
  return a.code == b.code && std::strcmp(a.argument, b.argument) == 0 && a.index == b.index &&
         (a.part == nullptr) == (b.part == nullptr);
}

template <int N>
void check_errors_agree(std::uint64_t seed_offset) {
  using Vector = typename duet::Chain<N>::JointVector;
  const duet::Chain<N> chain = gen3<N>();
  duet::ResolvedRate<N> by_q(chain), by_data(chain);
  duet::KinematicsData<N> at_q(chain);
  std::mt19937_64 rng(duet::test::seed() + seed_offset);
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  int checked = 0;
  for (int trial = 0; trial < 40; ++trial) {
    Vector q(chain.dofs());
    sample_q(chain, rng, trial, q);
    compute_tool_jacobian(chain, at_q, q);
    const Eigen::Isometry3d good_target = sample_target(at_q.base_T_tool, rng, trial);
    // A result from an earlier step, which an input error must leave alone.
    duet::ResolvedRateResult<N> a, b;
    REQUIRE(by_q.step(q, good_target, duet::Vector6d::Zero(), a));
    REQUIRE(by_data.step(at_q, good_target, duet::Vector6d::Zero(), b));
    const duet::ResolvedRateResult<N> a0 = a, b0 = b;

    auto expect_same_error = [&](const Vector& bad_q, const duet::KinematicsData<N>& data, const Eigen::Isometry3d& T,
                                 const duet::Vector6d& twist, const char* argument, const std::string& what) {
      INFO("trial " << trial << ": " << what);
      const auto ra = by_q.step(bad_q, T, twist, a);
      const auto rb = by_data.step(data, T, twist, b);
      REQUIRE_FALSE(ra.has_value());
      REQUIRE_FALSE(rb.has_value());
      INFO("by q: " << ra.error().what() << "; by data: " << rb.error().what());
      CHECK(same_error(ra.error(), rb.error()));
      CHECK(std::strcmp(rb.error().argument, argument) == 0);
      CHECK(same(a, a0));
      CHECK(same(b, b0));
      ++checked;
    };

    const int i = static_cast<int>(rng() % static_cast<std::uint64_t>(chain.dofs()));
    for (const double bad : {nan, inf, -inf, 2e6}) {  // a bad joint position in at_q.q
      duet::KinematicsData<N> bad_data = at_q;
      Vector bad_q = q;
      bad_q[i] = bad;
      bad_data.q[i] = bad;
      expect_same_error(bad_q, bad_data, good_target, duet::Vector6d::Zero(), "q",
                        "q[" + std::to_string(i) + "] = " + std::to_string(bad));
      // And from kinematics computed at that bad q.
      duet::KinematicsData<N> computed(chain);
      compute_tool_jacobian(chain, computed, bad_q);
      expect_same_error(bad_q, computed, good_target, duet::Vector6d::Zero(), "q", "computed at a bad q");
    }
    {
      Eigen::Isometry3d T = good_target;
      T.translation()[trial % 3] = nan;
      expect_same_error(q, at_q, T, duet::Vector6d::Zero(), "base_T_target", "NaN target position");
      T = good_target;
      T.linear()(trial % 3, (trial / 3) % 3) = nan;
      expect_same_error(q, at_q, T, duet::Vector6d::Zero(), "base_T_target", "NaN target rotation");
      T = good_target;
      T.linear() *= 1.01;
      expect_same_error(q, at_q, T, duet::Vector6d::Zero(), "base_T_target", "target rotation not a rotation");
      T = good_target;
      T.translation()[trial % 3] = 2e6;
      expect_same_error(q, at_q, T, duet::Vector6d::Zero(), "base_T_target", "target beyond 1e6 m");
      duet::Vector6d twist = duet::Vector6d::Zero();
      twist[trial % 6] = nan;
      expect_same_error(q, at_q, good_target, twist, "base_twist_target", "NaN target twist");
    }
  }
  std::printf("resolved rate (N=%d): %d bad inputs, the same error by q and by data\n", N, checked);
}

}  // namespace

TEST_CASE("ResolvedRate::step from kinematics data is the step from q", "[ik][resolved_rate][kinematics]") {
  duet::ResolvedRateConfig defaults;
  // Tight caps and a high manipulability threshold: every limit of the step active.
  duet::ResolvedRateConfig tight;
  tight.max_linear_speed = 0.05;
  tight.max_angular_speed = 0.2;
  tight.manipulability_threshold = 0.2;
  tight.velocity_scale = 0.3;
  SECTION("Chain<7>, default config") { check_overloads_agree<7>(defaults, 21, 200); }
  SECTION("Chain<7>, tight config") { check_overloads_agree<7>(tight, 22, 200); }
  SECTION("Chain<Eigen::Dynamic>, default config") { check_overloads_agree<Eigen::Dynamic>(defaults, 23, 200); }
  SECTION("Chain<Eigen::Dynamic>, tight config") { check_overloads_agree<Eigen::Dynamic>(tight, 24, 200); }
}

TEST_CASE("ResolvedRate::step from kinematics data refuses bad input as the step from q does",
          "[ik][resolved_rate][kinematics]") {
  check_errors_agree<7>(25);
  check_errors_agree<Eigen::Dynamic>(26);
}

// ------------------------------------------------------------ manipulability

namespace {

/// An m × m orthogonal matrix: the Q of a random matrix's QR.
Eigen::MatrixXd random_orthogonal(int m, std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::MatrixXd A(m, m);
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < m; ++j) A(i, j) = n(rng);
  return Eigen::HouseholderQR<Eigen::MatrixXd>(A).householderQ() * Eigen::MatrixXd::Identity(m, m);
}

/// sqrt(det(G)) of the Gram matrix G of the wide one of J and Jᵀ (J Jᵀ when
/// J has more columns than rows, else Jᵀ J), G and its determinant in
/// quadruple precision (Gaussian elimination, partial pivoting).
double quad_manipulability(const Eigen::MatrixXd& J) {
  const bool wide = J.cols() >= J.rows();
  const Eigen::Index m = wide ? J.rows() : J.cols(), k = wide ? J.cols() : J.rows();
  std::vector<Quad> G(static_cast<std::size_t>(m * m));
  auto at = [&](Eigen::Index i, Eigen::Index j) -> Quad& { return G[static_cast<std::size_t>(i * m + j)]; };
  for (Eigen::Index i = 0; i < m; ++i)
    for (Eigen::Index j = 0; j < m; ++j) {
      Quad sum = 0;
      for (Eigen::Index l = 0; l < k; ++l)
        sum += static_cast<Quad>(wide ? J(i, l) : J(l, i)) * static_cast<Quad>(wide ? J(j, l) : J(l, j));
      at(i, j) = sum;
    }
  Quad det = 1;
  for (Eigen::Index c = 0; c < m; ++c) {
    Eigen::Index pivot = c;
    for (Eigen::Index r = c + 1; r < m; ++r)
      if ((at(r, c) < 0 ? -at(r, c) : at(r, c)) > (at(pivot, c) < 0 ? -at(pivot, c) : at(pivot, c))) pivot = r;
    if (at(pivot, c) == 0) return 0.0;
    if (pivot != c) {
      for (Eigen::Index j = 0; j < m; ++j) std::swap(at(c, j), at(pivot, j));
      det = -det;
    }
    det *= at(c, c);
    for (Eigen::Index r = c + 1; r < m; ++r) {
      const Quad f = at(r, c) / at(c, c);
      for (Eigen::Index j = c; j < m; ++j) at(r, j) -= f * at(c, j);
    }
  }
  return std::sqrt(static_cast<double>(det));  // det > 0: a Gram matrix of full rank
}

/// J = U·diag(σ)·Vᵀ (6 × n) with the given singular values (min(6, n) of them).
Eigen::MatrixXd matrix_with_singular_values(const std::vector<double>& sigma, int n, std::mt19937_64& rng) {
  const int r = std::min(6, n);
  const Eigen::MatrixXd U = random_orthogonal(6, rng), V = random_orthogonal(n, rng);
  Eigen::MatrixXd S = Eigen::MatrixXd::Zero(6, n);
  for (int i = 0; i < r; ++i) S(i, i) = sigma[static_cast<std::size_t>(i)];
  return U * S * V.transpose();
}

struct Accuracy {
  double vs_sigma = 0.0, vs_quad = 0.0, double_det_vs_quad = 0.0, svd_vs_quad = 0.0;
};

/// Writes J into a Data of `chain` and compares manipulability with ∏ σ and
/// the quad oracle for σ_min = 1e-3 … 1e-12.
template <int N>
std::vector<Accuracy> check_manipulability(const duet::Chain<N>& chain, std::mt19937_64& rng, int trials) {
  const int n = chain.dofs();
  const int r = std::min(6, n);
  duet::KinematicsData<N> data(chain);
  std::uniform_real_distribution<double> big(0.2, 2.0), chance(0.0, 1.0);
  std::vector<Accuracy> worst(10);
  for (int e = 3; e <= 12; ++e)
    for (int trial = 0; trial < trials; ++trial) {
      std::vector<double> sigma(static_cast<std::size_t>(r));
      for (double& s : sigma) s = big(rng);
      const double sigma_min = std::pow(10.0, -e);
      sigma[static_cast<std::size_t>(trial % r)] = sigma_min;
      if (trial % 3 == 1 && r > 1)  // a second small one
        sigma[static_cast<std::size_t>((trial + 1) % r)] = std::pow(10.0, -std::uniform_real_distribution<double>(2.0, 6.0)(rng));
      double product = 1.0;
      for (const double s : sigma) product *= s;
      const Eigen::MatrixXd J = matrix_with_singular_values(sigma, n, rng);
      data.base_J_tool = J;
      const double w = duet::manipulability(data);
      const double quad = quad_manipulability(J);
      const double by_double_det =
          std::sqrt(std::abs(n >= 6 ? (J * J.transpose()).determinant() : (J.transpose() * J).determinant()));
      const Eigen::VectorXd svd = Eigen::JacobiSVD<Eigen::MatrixXd>(J).singularValues();
      const double by_svd = svd.prod();
      const double vs_sigma = std::abs(w - product) / product, vs_quad = std::abs(w - quad) / quad;
      auto& acc = worst[static_cast<std::size_t>(e - 3)];
      acc.vs_sigma = std::max(acc.vs_sigma, vs_sigma);
      acc.vs_quad = std::max(acc.vs_quad, vs_quad);
      acc.double_det_vs_quad = std::max(acc.double_det_vs_quad, std::abs(by_double_det - quad) / quad);
      acc.svd_vs_quad = std::max(acc.svd_vs_quad, std::abs(by_svd - quad) / quad);
      INFO("n " << n << " sigma_min 1e-" << e << " trial " << trial << ": manipulability " << w << ", prod sigma "
                << product << ", quad det " << quad);
      // Against the quad oracle of the stored J: the error a backward-stable
      // method reaches in double, a few ε·κ relative (κ = σ_max / σ_min),
      // which Eigen's JacobiSVD does not beat either; the determinant of
      // J Jᵀ in double is off by ε·κ², i.e. all digits, at κ = 1e8. (So
      // "relative 1e-6 at σ_min = 1e-12" is out of reach of any double
      // computation: ε·κ is 4e-4 there.)
      const double kappa = *std::max_element(sigma.begin(), sigma.end()) / *std::min_element(sigma.begin(), sigma.end());
      CHECK(vs_quad <= 1e-13 + 8.0 * std::numeric_limits<double>::epsilon() * kappa);
      // The requirement's tolerance against ∏ σ, wherever rounding J itself
      // (ε·κ relative on the smallest factor) leaves it meaningful.
      if (sigma_min >= 1e-8) CHECK(vs_sigma <= 1e-6);
      CHECK(w >= 0.0);
    }
  return worst;
}

void print(const char* what, const std::vector<Accuracy>& worst) {
  for (std::size_t e = 0; e < worst.size(); ++e)
    std::printf("manipulability %s, sigma_min 1e-%zu: rel. error vs prod sigma %.2e, vs quad det %.2e "
                "(JacobiSVD: %.2e, det(J J^T) in double: %.2e)\n",
                what, e + 3, worst[e].vs_sigma, worst[e].vs_quad, worst[e].svd_vs_quad, worst[e].double_det_vs_quad);
}

template <int N>
void check_nan(const duet::Chain<N>& chain, std::mt19937_64& rng) {
  duet::KinematicsData<N> data(chain);
  const int n = chain.dofs();
  std::vector<double> sigma(static_cast<std::size_t>(std::min(6, n)), 1.0);
  const Eigen::MatrixXd J = matrix_with_singular_values(sigma, n, rng);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < n; ++j) {
      data.base_J_tool = J;
      data.base_J_tool(i, j) = std::numeric_limits<double>::quiet_NaN();
      INFO("n " << n << ": NaN at J(" << i << "," << j << ")");
      CHECK_FALSE(std::isfinite(duet::manipulability(data)));
    }
  // A zero row or column (an exactly singular J) does not hide a NaN elsewhere.
  for (int zero = 0; zero < std::min(6, n); ++zero)
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < n; ++j) {
        data.base_J_tool = J;
        if (n >= 6) data.base_J_tool.row(zero).setZero();
        else data.base_J_tool.col(zero).setZero();
        if (data.base_J_tool(i, j) == 0.0) continue;
        data.base_J_tool(i, j) = std::numeric_limits<double>::quiet_NaN();
        INFO("n " << n << ": zero " << (n >= 6 ? "row " : "column ") << zero << ", NaN at J(" << i << "," << j << ")");
        CHECK_FALSE(std::isfinite(duet::manipulability(data)));
      }
}

}  // namespace

TEST_CASE("manipulability is the product of J's singular values, also near singularities",
          "[kinematics][manipulability]") {
  std::mt19937_64 rng(duet::test::seed() + 31);
  {
    const auto chain = gen3<7>();
    print("Gen3 (6x7)", check_manipulability(chain, rng, 60));
    check_nan(chain, rng);
    // A singular J: zero, to round-off.
    duet::KinematicsData<7> data(chain);
    data.base_J_tool = matrix_with_singular_values({1.0, 0.8, 0.5, 1.5, 0.3, 0.0}, 7, rng);
    CHECK(duet::manipulability(data) <= 1e-14);
  }
  {
    const auto chain = gen3<Eigen::Dynamic>();
    print("Gen3 dynamic (6x7)", check_manipulability(chain, rng, 20));
    check_nan(chain, rng);
  }
  // Chains of 2 to 9 joints (J tall below 6, square at 6, wide above).
  for (int dofs = 2; dofs <= 9; ++dofs) {
    const auto random = duet::test::random_chain(rng, dofs, dofs);
    auto chain = duet::UrdfDescription::from_string(random.urdf)->chain(random.base, random.tip);
    REQUIRE(chain);
    REQUIRE(chain->dofs() == dofs);
    const std::string what = "random chain (6x" + std::to_string(dofs) + ")";
    print(what.c_str(), check_manipulability(*chain, rng, 20));
    check_nan(*chain, rng);
  }
  {  // fixed size below 6
    const auto random = duet::test::random_chain(rng, 3, 3);
    auto chain = duet::UrdfDescription::from_string(random.urdf)->chain<3>(random.base, random.tip);
    REQUIRE(chain);
    print("Chain<3> (6x3)", check_manipulability(*chain, rng, 20));
    check_nan(*chain, rng);
  }
}
