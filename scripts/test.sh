#!/usr/bin/env bash
# The whole test suite from a fresh clone: installs what is missing,
# configures, builds and runs every CTest test of the release preset, then
# the unit tests again under the sanitizers.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake --preset release
cmake --build --preset release
ctest --preset release
# The unit tests again under AddressSanitizer and UndefinedBehaviorSanitizer.
# The preset builds only the test binaries it runs (no examples, benchmarks,
# packaging or fuzz trees: those ran above), at -O1 -g1 to keep the build
# short, and with EIGEN_MALLOC_ALREADY_ALIGNED=1: ASan otherwise makes Eigen
# switch to its hand-made aligned malloc, while KDL, built without ASan,
# frees Eigen's memory with free() (a bad-free in KDL's LMA solver).
cmake --preset sanitize
cmake --build --preset sanitize
ctest --preset sanitize
# The lock-free queue's two-thread stress tests under ThreadSanitizer.
cmake --preset tsan
cmake --build --preset tsan
ctest --preset tsan
