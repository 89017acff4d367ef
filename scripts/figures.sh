#!/usr/bin/env bash
# Regenerate the figures of docs/figures.md (docs/figures/*.svg) with one command:
#
#   scripts/figures.sh [DATASET]
#
# Without DATASET it simulates the default dataset (`realim synth canonical` defaults: 5 buildings x 2 sequences x
# 4 min, seed 0) into a temporary folder. It forecasts the default split's test set with the numpy baselines (zero,
# cv, kalman), scores them (`realim score --json`) and draws every figure with `realim plot`. The figures are built
# in a temporary folder and replace docs/figures/ only when all of them are made. The same inputs give the same
# bytes, so `git diff --stat docs/figures` after a run shows whether anything changed.
set -euo pipefail
cd "$(dirname "$0")/.."
realim=.venv/bin/realim
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export REALIM_CACHE="$work/cache"  # resampled tracks of this run only

data=${1:-}
if [[ -z "$data" ]]; then
    data="$work/sim-im"
    "$realim" synth canonical "$data" --quiet
fi
for method in zero cv kalman; do
    "$realim" predict --method "$method" --dataset "$data" -o "$work/$method.npz"
    "$realim" score "$work/$method.npz" --dataset "$data" --json "$work/$method.json" > /dev/null
done

new="$work/figures"
mkdir "$new"
# The paper's Fig. 1b: one window at a corridor junction, both forecasts, the skeletons 1 s and 3 s ahead.
"$realim" plot window "$data" --window hd_f4_seq1.1134 -p "$work/cv.npz" -p "$work/kalman.npz" --pose 1 --pose 3 \
    -o "$new/window.svg"
# The four windows the Kalman filter forecasts worst (path error over 3 s).
"$realim" plot window "$data" -p "$work/kalman.npz" -p "$work/cv.npz" --worst 4 -o "$new/worst.svg"
"$realim" plot errors "$work/zero.json" "$work/cv.json" "$work/kalman.json" -o "$new/errors.svg"
"$realim" plot errors "$work/zero.json" "$work/cv.json" "$work/kalman.json" --per-building \
    -o "$new/errors-per-building.svg"
"$realim" plot dataset "$data" -o "$new/dataset.svg"

rm -rf docs/figures
mv "$new" docs/figures
du -ch docs/figures/*.svg | tail -1
