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
# The same tests again under AddressSanitizer and UndefinedBehaviorSanitizer
# (the packaging and fuzz tests, which build their own trees, run once).
cmake --preset sanitize
cmake --build --preset sanitize
ctest --preset sanitize
# The lock-free queue's two-thread stress tests under ThreadSanitizer.
cmake --preset tsan
cmake --build --preset tsan
ctest --preset tsan
