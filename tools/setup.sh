#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# Set up facecap_pcl on Debian 12 (idempotent): system packages, a virtual
# environment in .venv, and the package with its test extras.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libpcl-dev libceres-dev libflann-dev libeigen3-dev libqhull-dev libgtest-dev
  python3-venv
  chromium chromium-driver  # the QA page tests open the pages in headless Chromium
)

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing system packages: ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# Build requirements go into the venv so that rebuilds reuse build/ (no isolation).
.venv/bin/python -m pip install -q "scikit-build-core>=0.10" "pybind11>=2.12" "ezc3d==1.7.2"
# The build directory is build/release (pyproject.toml). FACECAP_BUILD_TESTS=ON
# builds the GoogleTest suite in it too (tools/run_tests.sh), so that the
# library is compiled once for the Python package and the C++ tests.
echo "setup: building and installing facecap_pcl"
CMAKE_BUILD_PARALLEL_LEVEL=${CMAKE_BUILD_PARALLEL_LEVEL:-2} \
  .venv/bin/python -m pip install -q --no-build-isolation \
  --config-settings=cmake.define.FACECAP_BUILD_TESTS="${FACECAP_BUILD_TESTS:-OFF}" ".[test,eval,lint]"
echo "setup: done ($(.venv/bin/python -c 'import facecap_pcl; print("facecap_pcl", facecap_pcl.__version__)'))"
