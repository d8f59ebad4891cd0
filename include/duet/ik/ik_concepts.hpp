#pragma once
/// @file
/// What a damping policy of the Levenberg–Marquardt solver must provide.

#include <concepts>

namespace duet {

/// A damping rule: the λ added to the diagonal of Jᵀ W J for a weighted
/// squared error E = ½ eᵀ W e.
///   - `lambda(E)` is const and noexcept: the solver calls it in its inner
///     loop and the control tick may too, so it may neither throw nor allocate.
///   - It returns a plain double, so that rules compose with any solver.
template <class P>
concept DampingPolicy = std::copy_constructible<P> && requires(const P policy, double E) {
  { policy.lambda(E) } noexcept -> std::convertible_to<double>;
};

/// A damping policy that adapts during a solve (Nielsen's rule). The solver
/// tells it when an attempt starts and whether each step was accepted; a
/// plain `DampingPolicy` instead gets a generic boost after rejected steps.
///   - `start(E, max_diagonal)`: max_diagonal is the largest entry of Jᵀ W J
///     at the attempt's start, the scale Nielsen's initial λ is relative to.
///   - `accepted(gain_ratio)`: the actual over the predicted decrease of E.
///   - `rejected()`: the step increased E.
template <class P>
concept AdaptiveDampingPolicy =
    DampingPolicy<P> && requires(P policy, double E, double max_diagonal, double gain_ratio) {
      { policy.start(E, max_diagonal) } noexcept;
      { policy.accepted(gain_ratio) } noexcept;
      { policy.rejected() } noexcept;
    };

}  // namespace duet
