#!/usr/bin/env bash
# Lint and type-check the repository (settings: pyproject.toml). Run by .ci/run.
#   scripts/lint.sh          # ruff check, then mypy over every package of ros_ws/src
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/ensure_venv.sh
.venv/bin/ruff check .
pkgs=()
for d in ros_ws/src/*/; do
    name="$(basename "$d")"
    [ -d "$d/$name" ] && pkgs+=("$d$name")
done
.venv/bin/mypy --config-file pyproject.toml "${pkgs[@]}"
