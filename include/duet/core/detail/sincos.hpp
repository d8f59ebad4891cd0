#pragma once
/// @file
/// sin and cos of all joint angles at once, in straight-line code that the
/// compiler vectorises (SSE2 2-wide by default, AVX 4-wide with -mavx2).
/// Forward kinematics spends most of its time in libm's sin and cos
/// otherwise. Accurate to about 2e-16 for |x| < 1e5 rad; any larger angle
/// (or NaN) sends the whole array through libm instead.

#include <bit>
#include <cmath>
#include <cstdint>

namespace duet::detail {

/// s[i] = sin(x[i]), c[i] = cos(x[i]) for i < n; the arrays must not overlap
/// (__restrict, so that the loop vectorises without run-time alias checks).
inline void sincos_array(const double* __restrict x, double* __restrict s, double* __restrict c,
                         int n) noexcept {
  bool small = true;
  for (int i = 0; i < n; ++i) small &= std::abs(x[i]) < 1e5;  // false for NaN too
  if (!small) {
    for (int i = 0; i < n; ++i) {
      s[i] = std::sin(x[i]);
      c[i] = std::cos(x[i]);
    }
    return;
  }
  // x = k·π/2 + r, |r| ≤ π/4 (Cody and Waite): π/2 in three parts, the first
  // two with 33 significant bits, so k·part is exact for |k| < 2^20.
  constexpr double two_over_pi = 0.6366197723675814;
  constexpr double pi_2_hi = 1.5707963267341256;
  constexpr double pi_2_mid = 6.077100506303966e-11;
  constexpr double pi_2_lo = 2.0222662487959506e-21;
  // Adding 1.5·2^52 rounds to an integer, which then sits in the low
  // mantissa bits: its last two bits are the quadrant, negative k included.
  constexpr double round_shift = 6755399441055744.0;
  // Taylor series to r^15 and r^16: the first omitted terms are below 5e-17 on |r| ≤ π/4.
  constexpr double f2 = 1.0 / 2, f3 = 1.0 / 6, f4 = 1.0 / 24, f5 = 1.0 / 120, f6 = 1.0 / 720,
                   f7 = 1.0 / 5040, f8 = 1.0 / 40320, f9 = 1.0 / 362880, f10 = 1.0 / 3628800,
                   f11 = 1.0 / 39916800, f12 = 1.0 / 479001600, f13 = 1.0 / 6227020800,
                   f14 = 1.0 / 87178291200, f15 = 1.0 / 1307674368000,
                   f16 = 1.0 / 20922789888000;
  for (int i = 0; i < n; ++i) {
    const double shifted = x[i] * two_over_pi + round_shift;
    const double k = shifted - round_shift;
    const std::uint64_t quadrant = std::bit_cast<std::uint64_t>(shifted);
    const double r = ((x[i] - k * pi_2_hi) - k * pi_2_mid) - k * pi_2_lo;
    const double r2 = r * r;
    const double sin_r =
        r + r * r2 * (-f3 + r2 * (f5 + r2 * (-f7 + r2 * (f9 + r2 * (-f11 + r2 * (f13 - r2 * f15))))));
    const double cos_r =
        1.0 - r2 * (f2 - r2 * (f4 + r2 * (-f6 + r2 * (f8 + r2 * (-f10 + r2 * (f12 + r2 * (-f14 + r2 * f16)))))));
    // Quadrant q: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s), with bit
    // masks instead of branches so that the loop vectorises.
    const std::uint64_t swap = std::uint64_t{0} - (quadrant & 1);
    const std::uint64_t sin_bits = std::bit_cast<std::uint64_t>(sin_r);
    const std::uint64_t cos_bits = std::bit_cast<std::uint64_t>(cos_r);
    const std::uint64_t s_bits = (sin_bits & ~swap) | (cos_bits & swap);
    const std::uint64_t c_bits = (cos_bits & ~swap) | (sin_bits & swap);
    s[i] = std::bit_cast<double>(s_bits ^ ((quadrant & 2) << 62));
    c[i] = std::bit_cast<double>(c_bits ^ (((quadrant + 1) & 2) << 62));
  }
}

}  // namespace duet::detail
