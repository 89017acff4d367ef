#!/usr/bin/env bash
# Set up a fresh Debian 12 machine for realim: system packages, then a virtual environment in .venv with
# realim installed (editable) at the versions in constraints.txt. Safe to run again; it only adds what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

# libusb-1.0-0: open3d's shared library links it and fails to import without it.
# chromium: the headless browser the viewer's tests take screenshots with.
# python3-rosbag (+ message packages, numpy): the genuine ROS1 library, for Debian's own python3 only; a test
#   proves the simulated bags open in it.
# postgresql: the server binaries (initdb, pg_ctl) the leaderboard's tests start a throw-away cluster with.
apt_packages=(libusb-1.0-0 chromium python3-rosbag python3-sensor-msgs python3-geometry-msgs python3-tf2-msgs
    python3-numpy postgresql)
missing=()
for pkg in "${apt_packages[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if ((${#missing[@]})); then
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    echo "setup: installing system packages: ${missing[*]}"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

python=${PYTHON:-python3.11}
command -v "$python" >/dev/null || python=python3
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv with $("$python" --version)"
    "$python" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade "pip>=24"
echo "setup: installing realim and its dependencies into .venv"
.venv/bin/python -m pip install -q -c constraints.txt -e '.[all,dev]'
echo "setup: done ($(.venv/bin/realim --version))"
