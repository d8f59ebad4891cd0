#!/usr/bin/env bash
# The whole test suite from a fresh clone: installs what is missing,
# configures, builds and runs every CTest test of the release preset.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake --preset release
cmake --build --preset release
ctest --preset release
