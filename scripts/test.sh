#!/usr/bin/env bash
# The whole test suite from a fresh clone: installs what is missing, then
# runs each test once, in the build it needs. Each stage builds only what it
# runs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
# Release (g++, -O2): the examples, the benchmarks with a JSON test, and the
# tests that need an optimised build: the closed-loop controller tests and
# its 10^4-episode fuzzer, the allocation counter, kinematics against KDL,
# collision, the reference Gen3, the packaging tests, the loader's libFuzzer
# run, the simulator, the task scenes, and duet-teleop episodes judged by
# the run-folder checker, the drivers' logic (emulated Gen3, Kortex), the
# simulated sensors and the clouds' synchronisation with the arms, --cloud
# episodes, the wire decoder's libFuzzer run, and the reference system's
# middleware over loopback (IceStorm, the fake front-end, served KinovaArm
# arms). (bench_ik, bench_collision, bench_controller, bench_ice_roundtrip and
# bench_cloud_codec are built by `cmake --build --preset release`, not here:
# CI runs none.)
cmake --preset release
cmake --build --preset release-ci
ctest --preset release-ci
# The unit tests of input, state and the controller under AddressSanitizer
# and UndefinedBehaviorSanitizer (clang 19): the model, IK, time, safety,
# control, configuration, perception and wire-codec tests run here only, and
# the controller's tick (kinematics, resolved-rate step, damper, distances)
# with its fuzzer. At
# -O1 -g1 to keep the build short, and with EIGEN_MALLOC_ALREADY_ALIGNED=1:
# ASan otherwise makes Eigen switch to its hand-made aligned malloc, while
# KDL, built without ASan, frees Eigen's memory with free() (a bad-free in
# KDL's LMA solver).
cmake --preset sanitize
cmake --build --preset sanitize
ctest --preset sanitize
# The lock-free queue's two-thread stress tests under ThreadSanitizer.
cmake --preset tsan
cmake --build --preset tsan
ctest --preset tsan
