#!/usr/bin/env bash
# Lint and type-check everything: ruff check, ruff format --check, mypy --strict over the package (realim.converters,
# realim.leaderboard and realim.schemas included), the tests and the benchmarks. CI runs it after the tests.
#
# The editable install maps converters/ and leaderboard/ to realim.converters / realim.leaderboard through an import
# hook that mypy cannot see; mypy therefore checks a tree of links laid out as the installed package is.
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/ruff check .
.venv/bin/ruff format --check .

tree=$(mktemp -d)
trap 'rm -rf "$tree"' EXIT
mkdir "$tree/realim"
for entry in realim/*; do ln -s "$PWD/$entry" "$tree/realim/"; done
ln -s "$PWD/converters" "$tree/realim/converters"
ln -s "$PWD/leaderboard" "$tree/realim/leaderboard"
ln -s "$PWD/schemas" "$tree/realim/schemas"
ln -s "$PWD/tests" "$tree/tests"
ln -s "$PWD/benchmarks" "$tree/benchmarks"
cp pyproject.toml "$tree/"
mypy="$PWD/.venv/bin/mypy"
(cd "$tree" && "$mypy" --config-file pyproject.toml -p realim -p benchmarks)
# the tests are no package: they import their shared helpers (shared_data, raw_recordings) as top-level modules
(cd "$tree/tests" && MYPYPATH="$tree" "$mypy" --config-file ../pyproject.toml --explicit-package-bases .)
