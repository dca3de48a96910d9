#!/usr/bin/env bash
# Make sure <repo>/.venv exists and matches requirements.txt + constraints.txt, with every
# package of ros_ws/src (each dir with a setup.py) installed editable. Idempotent: a no-op
# (well under a second) when nothing changed. All messages go to stderr.
#
#   scripts/ensure_venv.sh            # create/refresh as needed
#   REDRES_VENV_REBUILD=1 scripts/ensure_venv.sh   # force a from-scratch rebuild
#   REDRES_PYTHON=/path/to/python3.11 scripts/ensure_venv.sh
#
# Stamps (inside .venv):
#   .redres-req.sha256  hash of requirements.txt + constraints.txt + the base interpreter;
#                       a change recreates the venv from scratch.
#   .redres-pkg.sha256  hash of the package list and every package's setup.py/setup.cfg/
#                       package.xml; a change re-runs only the editable installs (a new
#                       package, entry points, deps).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
REQ="$ROOT/requirements.txt"
CON="$ROOT/constraints.txt"
# Every ament_python package of the workspace (a dir with setup.py), sorted.
PKGS=()
for d in "$ROOT"/ros_ws/src/*/; do
    if [ -f "$d/setup.py" ]; then PKGS+=("$(basename "$d")"); fi
done

log() { echo "[ensure_venv] $*" >&2; }

# pip, quiet, to stderr; drops the "Location 'file:///opt/...' is ignored" noise that this
# machine's pip.conf (extra-index-url dirs that may not exist) adds to every lookup.
vpip() {
    local rc
    set +e
    "$VENV/bin/python" -m pip --disable-pip-version-check "$@" 2>&1 |
        { grep -v "^WARNING: Location '.*' is ignored: it is neither a file nor a directory" >&2; true; }
    rc=${PIPESTATUS[0]}
    set -e
    return "$rc"
}
die() { log "ERROR: $*"; exit 1; }

# One ensure_venv at a time (run.sh and test.sh may start together).
if command -v flock >/dev/null 2>&1; then
    exec 9>"$ROOT/.venv.lock"
    flock 9
fi

find_python() {
    local cand
    for cand in "${REDRES_PYTHON:-}" python3.11 python3; do
        [ -n "$cand" ] || continue
        if command -v "$cand" >/dev/null 2>&1 &&
            "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
            command -v "$cand"
            return 0
        fi
    done
    return 1
}

# Hash of names + contents of the given files (missing ones count by name only).
hash_files() {
    local f
    for f in "$@"; do
        echo "== $f"
        if [ -f "$f" ]; then cat "$f"; fi
    done | sha256sum | cut -d' ' -f1
}

[ "${#PKGS[@]}" -gt 0 ] || die "no packages (setup.py) under $ROOT/ros_ws/src"
PY="$(find_python)" || die "Python 3.11 not found (the ros-jazzy-* wheels are cp311); set REDRES_PYTHON"
# The base interpreter's real path and version go into the stamp: a different Python
# means a different venv.
PY_ID="$("$PY" -c 'import sys, os; print(os.path.realpath(sys.executable), sys.version)')"
REQ_HASH="$( { cat "$REQ" "$CON"; echo "$PY_ID"; } | sha256sum | cut -d' ' -f1)"
PKG_FILES=()
for p in "${PKGS[@]}"; do
    for f in setup.py setup.cfg package.xml; do
        PKG_FILES+=("$ROOT/ros_ws/src/$p/$f")
    done
done
PKG_HASH="$(hash_files "${PKG_FILES[@]}")"

rebuild=""
if [ -n "${REDRES_VENV_REBUILD:-}" ]; then
    rebuild="REDRES_VENV_REBUILD is set"
elif [ ! -x "$VENV/bin/python" ]; then
    rebuild="no $VENV"
elif ! "$VENV/bin/python" -c '' 2>/dev/null; then
    rebuild="$VENV/bin/python does not run"
elif [ "$(cat "$VENV/.redres-req.sha256" 2>/dev/null)" != "$REQ_HASH" ]; then
    rebuild="requirements.txt/constraints.txt changed (or never completed)"
fi

if [ -n "$rebuild" ]; then
    log "creating $VENV with $PY ($rebuild)"
    t0=$SECONDS
    rm -rf "$VENV"
    "$PY" -m venv "$VENV"
    # Installer toolchain first (the pip/setuptools pins of requirements.txt).
    mapfile -t tool_pins < <(grep -E '^(pip|setuptools|wheel)==' "$REQ" || true)
    if [ "${#tool_pins[@]}" -gt 0 ]; then
        log "installing ${tool_pins[*]}"
        vpip install -q "${tool_pins[@]}"
    fi
    log "installing requirements.txt (constraints.txt)"
    vpip install -q -r "$REQ" -c "$CON"
    echo "$REQ_HASH" >"$VENV/.redres-req.sha256"
    rm -f "$VENV/.redres-pkg.sha256"
    log "requirements installed in $((SECONDS - t0)) s"
fi

if [ "$(cat "$VENV/.redres-pkg.sha256" 2>/dev/null)" != "$PKG_HASH" ]; then
    # A redres package that left the workspace (renamed or merged) is uninstalled first,
    # so that its console scripts and import hooks cannot shadow the new ones.
    mapfile -t stale < <("$VENV/bin/python" -m pip --disable-pip-version-check list \
        --format=freeze 2>/dev/null | sed -n 's/^\(redres[_-][A-Za-z_-]*\)[=@ ].*/\1/p' |
        tr '-' '_' | while read -r d; do
            [ -d "$ROOT/ros_ws/src/$d" ] || echo "$d"
        done)
    if [ "${#stale[@]}" -gt 0 ]; then
        log "uninstalling packages no longer in ros_ws/src: ${stale[*]}"
        vpip uninstall -q -y "${stale[@]}"
    fi
    log "installing the redres packages editable: ${PKGS[*]}"
    t0=$SECONDS
    args=()
    for p in "${PKGS[@]}"; do
        args+=(-e "$ROOT/ros_ws/src/$p")
    done
    # --use-pep517: PEP 660 editable wheels, so console scripts go to .venv/bin (the legacy
    # `setup.py develop` path would honour setup.cfg [develop] script_dir=$base/lib/<pkg>).
    # --no-build-isolation: build with the pinned setuptools already in the venv (no
    # download, deterministic). --no-deps: the deps are all in requirements.txt.
    # PYTHONWARNINGS: silence setuptools' generic "Editable installation" banner.
    PYTHONWARNINGS="ignore::UserWarning" \
        vpip install -q --use-pep517 --no-build-isolation --no-deps "${args[@]}"
    echo "$PKG_HASH" >"$VENV/.redres-pkg.sha256"
    log "redres packages installed in $((SECONDS - t0)) s"
fi

# Cheap sanity check: every console script must be in .venv/bin.
for exe in redres redres_traj redres_controller redres_sim redres_recorder; do
    [ -x "$VENV/bin/$exe" ] || die "$VENV/bin/$exe missing after install (rerun with REDRES_VENV_REBUILD=1)"
done

# Compile the numba kernels of redres_core once (cached in its __pycache__; ~10 s the
# first time, <1 s after), so no node pays for it at its first control step.
"$VENV/bin/python" -c "from redres_core import _kernels; _kernels.warmup()" \
    || die "redres_core kernels failed to compile"
