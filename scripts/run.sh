#!/usr/bin/env bash
# The main job from a fresh clone: installs what is missing, builds the
# examples and runs the kinematics example on the Gen3 description.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake --preset release
cmake --build --preset release --target 01_forward_kinematics
./build/release/examples/01_forward_kinematics examples/robots/gen3.urdf "$@"
