#!/usr/bin/env bash
# Lint the repository (settings: pyproject.toml). Run by .ci/run before the tests.
#   scripts/lint.sh               # ruff check, then mypy over every package
#   REDRES_MYPY=0 scripts/lint.sh # ruff only (a quick look while editing)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/ensure_venv.sh
.venv/bin/ruff check .
if [ "${REDRES_MYPY:-1}" != "0" ]; then
    pkgs=()
    for d in ros_ws/src/*/; do
        name="$(basename "$d")"
        [ -d "$d/$name" ] && pkgs+=("$d$name")
    done
    .venv/bin/mypy --config-file pyproject.toml "${pkgs[@]}"
fi
