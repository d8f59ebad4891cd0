#!/usr/bin/env bash
# The main job from a fresh clone: installs what is missing, builds
# duet-teleop and runs it with its defaults (the six tasks of the reference
# study in the Bullet simulator, scripted operator, headless). Arguments go
# to the app: bash scripts/run.sh --task cubes --reps 3
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake --preset release > /dev/null
cmake --build --preset release --target duet-teleop
./build/release/examples/duet-teleop "$@"
