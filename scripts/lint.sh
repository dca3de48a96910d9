#!/usr/bin/env bash
# Lint the repository (settings: pyproject.toml). Run by .ci/run before the tests.
#   scripts/lint.sh               # ruff check
#   REDRES_MYPY=1 scripts/lint.sh # also mypy over every package (not yet clean: issue 9)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/ensure_venv.sh
.venv/bin/ruff check .
if [ -n "${REDRES_MYPY:-}" ]; then
    pkgs=()
    for d in ros_ws/src/*/; do
        name="$(basename "$d")"
        [ -d "$d/$name" ] && pkgs+=("$d$name")
    done
    .venv/bin/mypy --config-file pyproject.toml "${pkgs[@]}"
fi
