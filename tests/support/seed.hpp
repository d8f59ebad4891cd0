#pragma once
// The seed of every randomised test: DUET_TEST_SEED from the environment, or
// a fixed default. Printed once, so a failing run can be replayed.

#include <cstdint>
#include <cstdlib>
#include <iostream>
#include <string>

namespace duet::test {

inline std::uint64_t seed() {
  static const std::uint64_t value = [] {
    const char* env = std::getenv("DUET_TEST_SEED");
    const std::uint64_t s = env ? std::strtoull(env, nullptr, 10) : 20261212ULL;
    std::cerr << "duet test seed: " << s << " (replay with DUET_TEST_SEED=" << s << ")\n";
    return s;
  }();
  return value;
}

}  // namespace duet::test
