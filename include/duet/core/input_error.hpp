#pragma once
/// @file
/// The typed error of run-time inputs (targets, joint vectors, commands).
/// Trivially copyable and allocation-free, so hot paths can return it in a
/// `std::expected` without touching the heap.

#include <string>
#include <string_view>

namespace duet {

enum class InputErrorCode {
  not_finite,       ///< a NaN or infinite entry
  not_a_rotation,   ///< a rotation that is not orthonormal with determinant +1
  wrong_size,       ///< a vector whose size is not the chain's joint count
  out_of_range,     ///< a value outside the range the call accepts
};

constexpr std::string_view to_string(InputErrorCode code) noexcept {
  switch (code) {
    case InputErrorCode::not_finite: return "not finite";
    case InputErrorCode::not_a_rotation: return "not a rotation";
    case InputErrorCode::wrong_size: return "wrong size";
    case InputErrorCode::out_of_range: return "out of range";
  }
  return "unknown";
}

struct InputError {
  InputErrorCode code;
  const char* argument;  ///< which input, e.g. "base_T_target", "q"
  int index = -1;        ///< the offending entry, where one is to blame
  /// The part of a composed config it belongs to ("limiter" in
  /// "limiter.jerk: out of range"), or null.
  const char* part = nullptr;

  /// "q[3]: not finite" (allocates: for logs and tools, not for the tick).
  [[nodiscard]] std::string what() const {
    // Appends only: g++ 12 warns (-Wrestrict, a false positive) on the
    // operator+ chain, and consumers build with -Werror.
    std::string out;
    if (part != nullptr) {
      out += part;
      out += '.';
    }
    out += argument;
    if (index >= 0) {
      out += '[';
      out += std::to_string(index);
      out += ']';
    }
    out += ": ";
    out += to_string(code);
    return out;
  }
};

}  // namespace duet
