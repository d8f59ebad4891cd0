#!/usr/bin/env bash
# Installs every Debian package that duet's build, tests, examples and
# benchmarks need, and nothing else. Safe to run again: when everything is
# present it returns without touching apt.
set -euo pipefail

packages=(
  # toolchain
  g++ cmake ninja-build git pkg-config ca-certificates
  # the library's own dependencies
  libeigen3-dev liburdfdom-dev
  # tests, the peer to compare with, benchmarks
  catch2 liborocos-kdl-dev libbenchmark-dev
  # the controller tests' distance oracle (FCL), the lab configuration file (JSON)
  libfcl-dev nlohmann-json3-dev
  # the teleop app: the Bullet simulator, its command line, its plots
  libbullet-dev libcli11-dev gnuplot-nox
  # the perception pipeline: the clouds' wire codec (zstd)
  libzstd-dev
  # the reference system's middleware: ZeroC Ice 3.7 and IceStorm (duet-teleop's
  # --source ice, its KinovaArm drivers and servers, the fake front-end, the
  # loopback tests)
  libzeroc-ice-dev zeroc-ice-compilers libzeroc-icestorm3.7 zeroc-icebox python3-zeroc-ice
  # libFuzzer target: g++ 12 has no libFuzzer and clang 14 cannot compile
  # libstdc++'s <expected>, so the fuzz preset uses clang 19
  clang-19 libclang-rt-19-dev
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

echo "install-deps: installing ${missing[*]}"
as_root=()
if [ "$(id -u)" -ne 0 ]; then as_root=(sudo); fi
export DEBIAN_FRONTEND=noninteractive
"${as_root[@]}" apt-get update -q
"${as_root[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
