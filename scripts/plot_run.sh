#!/usr/bin/env bash
# scripts/plot_run.sh RUN_DIR: the PNG plots of every episode of a duet-teleop
# run (scripts/plot_run.gp, gnuplot from Debian: apt-get install gnuplot-nox).
# Writes tracking_error.png, joint_velocity.png, distances.png, haptic.png and
# fsm_timeline.png into each episode folder. Exit 1 with a message if gnuplot
# is missing, RUN_DIR is not a run folder or a plot fails.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
if [[ $# -ne 1 ]]; then
  echo "usage: $0 RUN_DIR" >&2
  exit 2
fi
run="$1"
if ! command -v gnuplot >/dev/null 2>&1; then
  echo "plot_run.sh: gnuplot is not installed (Debian: sudo apt-get install gnuplot-nox)" >&2
  exit 1
fi
if [[ ! -f "$run/run.json" || ! -f "$run/limits.csv" ]]; then
  echo "plot_run.sh: $run is not a run folder (no run.json / limits.csv)" >&2
  exit 1
fi
# VL_l0=...;VL_r6=...; from limits.csv (arm,joint,position_min,position_max,velocity,...)
limits="$(awk -F, 'NR > 1 { printf "VL_%s%d=%s;", substr($1, 1, 1), $2, $5 }' "$run/limits.csv")"
count=0
for ticks in "$run"/*/ticks.csv; do
  [[ -f "$ticks" ]] || continue
  episode="$(dirname "$ticks")"
  name="$(basename "$episode")"
  rows=$(( $(wc -l < "$ticks") - 1 ))
  step=$(( rows / 20000 + 1 ))   # at most ~20 000 points per curve
  gnuplot -e "episode='${episode//\'/\'\'}'; title='${name//\'/\'\'}'; step=${step}; ${limits}" "$here/plot_run.gp"
  count=$((count + 1))
done
if [[ $count -eq 0 ]]; then
  echo "plot_run.sh: no episode folders (*/ticks.csv) in $run" >&2
  exit 1
fi
echo "plot_run.sh: plotted $count episodes in $run"
