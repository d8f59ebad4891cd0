#pragma once
/// @file
/// Damping policies of the Levenberg–Marquardt solver. E = ½ eᵀ W e is the
/// weighted squared pose error [m², rad²]; each returns the λ of
/// (Jᵀ W J + λ I) Δq = Jᵀ W e.

#include <algorithm>
#include <cmath>

#include <duet/ik/ik_concepts.hpp>

namespace duet::damping {

/// Wampler (1986): a constant λ. Robust near singularities, slow (linear)
/// convergence close to the solution.
struct Wampler {
  double lambda_constant = 1e-5;
  [[nodiscard]] double lambda(double /*E*/) const noexcept { return lambda_constant; }
};

/// Chan and Lawrence (1988): λ proportional to the error, so it vanishes at
/// the solution and the method turns into Gauss–Newton (quadratic
/// convergence); it can stall at singular solutions.
struct Chan {
  double scale = 1.0;
  [[nodiscard]] double lambda(double E) const noexcept { return scale * E; }
};

/// Sugihara (2011): the error plus a small constant w̄, which keeps the
/// system regular at singular solutions while keeping fast convergence.
/// w̄ ≈ 1e-3 suits arms of about 1 m.
struct Sugihara {
  double bias = 1e-6;
  [[nodiscard]] double lambda(double E) const noexcept { return E + bias; }
};

/// Nielsen (1999): λ starts at τ · max diag(Jᵀ W J) and follows the gain
/// ratio ρ of each step: shrunk by max(1/3, 1 − (2ρ − 1)³) on success,
/// multiplied by a growing ν on failure.
struct Adaptive {
  double tau = 1e-3;
  double current = 1e-3;
  double nu = 2.0;

  [[nodiscard]] double lambda(double /*E*/) const noexcept { return current; }
  void start(double /*E*/, double max_diagonal) noexcept {
    current = tau * std::max(max_diagonal, 1e-12);
    nu = 2.0;
  }
  void accepted(double gain_ratio) noexcept {
    const double t = 2.0 * gain_ratio - 1.0;
    current *= std::max(1.0 / 3.0, 1.0 - t * t * t);
    current = std::max(current, 1e-15);
    nu = 2.0;
  }
  void rejected() noexcept {
    current = std::min(current * nu, 1e12);
    nu = std::min(nu * 2.0, 1e6);
  }
};

static_assert(DampingPolicy<Wampler> && DampingPolicy<Chan> && DampingPolicy<Sugihara>);
static_assert(AdaptiveDampingPolicy<Adaptive> && !AdaptiveDampingPolicy<Sugihara>);

}  // namespace duet::damping
