#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# Every test: set up (idempotent), then the C++ suite (GoogleTest via ctest)
# and the Python suite (pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh

echo "== C++ tests (ctest)"
cmake -S . -B build/cpp-tests -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DFACECAP_BUILD_TESTS=ON -DFACECAP_WARNINGS_AS_ERRORS=ON \
  -DPython_EXECUTABLE="$PWD/.venv/bin/python" >/dev/null
cmake --build build/cpp-tests -j "${CMAKE_BUILD_PARALLEL_LEVEL:-2}"
ctest --test-dir build/cpp-tests --output-on-failure

echo "== Python tests (pytest)"
.venv/bin/python -m pytest -q
