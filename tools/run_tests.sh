#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# Every test: set up (idempotent), then the C++ suite (GoogleTest via ctest)
# and the Python suite (pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
# The package's Release build (build/release, warnings are errors) builds the
# GoogleTest suite too: the library is compiled once for both.
FACECAP_BUILD_TESTS=ON bash tools/setup.sh

echo "== Format (clang-format, ruff)"
bash tools/check_format.sh

echo "== C++ tests (ctest)"
ctest --test-dir build/release --output-on-failure

echo "== C++ tests under AddressSanitizer and UndefinedBehaviorSanitizer"
# -O1 with line tables and Eigen's assertions on (no NDEBUG); any report fails.
cmake -S . -B build/asan -G Ninja -DCMAKE_BUILD_TYPE=None "-DCMAKE_CXX_FLAGS=-O1 -g1" \
  -DFACECAP_SANITIZE=address,undefined -DFACECAP_BUILD_TESTS=ON -DFACECAP_WARNINGS_AS_ERRORS=ON \
  -DPython_EXECUTABLE="$PWD/.venv/bin/python" >/dev/null
cmake --build build/asan -j "${CMAKE_BUILD_PARALLEL_LEVEL:-2}"
ASAN_OPTIONS=detect_leaks=1:halt_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
  ctest --test-dir build/asan --output-on-failure -j 2

echo "== Fuzz smoke run of the four readers (libFuzzer, ASan+UBSan; the long runs: docs/reliability.md)"
bash tools/fuzz.sh --seconds 10

echo "== C++ package: install, then build and run examples/ against it"
prefix="$(mktemp -d)"
trap 'rm -rf "$prefix"' EXIT
cmake --install build/release --prefix "$prefix/usr" --component devel >/dev/null
cmake -S examples -B "$prefix/build" -G Ninja -DCMAKE_PREFIX_PATH="$prefix/usr" \
  -DPython_EXECUTABLE="$PWD/.venv/bin/python" >/dev/null
cmake --build "$prefix/build"
"$prefix/build/offline_clean" data/animface/JawMoCap.c3d "$prefix/JawMoCap_cleaned.c3d"
"$prefix/build/streaming" data/animface/JawMoCap.c3d 6

echo "== Python tests (pytest, on 2 workers: pytest-xdist)"
.venv/bin/python -m pytest -q -n "${PYTEST_WORKERS:-2}"
