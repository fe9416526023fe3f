#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# The house format: clang-format (.clang-format) on the C++ sources, ruff
# (pyproject.toml) on the Python ones, both pinned in the "lint" extra that
# tools/setup.sh installs. Checks by default; --fix rewrites the files.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=.venv/bin
mapfile -t cxx < <(git ls-files -- '*.cpp' '*.h' ':!:fuzz/corpus/**')
if [ "${1:-}" = "--fix" ]; then
  "$bin/clang-format" -i "${cxx[@]}"
  "$bin/ruff" format -q .
  "$bin/ruff" check -q --fix .
  exit 0
fi
"$bin/clang-format" --dry-run --Werror "${cxx[@]}"
"$bin/ruff" format --check -q .
"$bin/ruff" check -q .
echo "format: ${#cxx[@]} C++ files and the Python sources as the house format has them"
