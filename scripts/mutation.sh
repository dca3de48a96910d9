#!/usr/bin/env bash
# Mutation testing of redres_core against the core tests (no ROS), with mutmut.
#
#   scripts/mutation.sh                  # mutate the work tree's redres_core, run, report
#   scripts/mutation.sh --rev HEAD       # code and tests as committed at HEAD (test files
#                                        # that HEAD does not have come from the work tree)
#   scripts/mutation.sh --jobs 1         # parallel mutant runs (default 2)
#   scripts/mutation.sh --tests "core/test_law.py core/test_model.py"  # other files under tests/
#   scripts/mutation.sh --resume [NAME..] # keep the mutants and their results, refresh the
#                                        # tests and sources (a function whose text changed
#                                        # is re-checked), re-check only NAMEs (mutmut's names or
#                                        # globs, e.g. 'redres_core.sim.*'); no NAME: only
#                                        # mutants without a result
#   scripts/mutation.sh --report         # only print the score and survivors of the last run
#
# It never touches the source tree: the package, the core tests and config/ are copied to
# out/mutation/work (git-ignored), mutmut writes its mutants under work/mutants, and the tests
# (and the `redres` subprocesses of test_cli_sim, through PYTHONPATH) import the mutated copy;
# the other packages (for `redres sim`) are copied unmutated from the same revision to
# work/lib.
# The tool lives in its own venv, out/mutation/venv (MUTMUT_VERSION below), layered over the
# project venv by a .pth file so the tests see numpy, Pinocchio and the project's pytest; the
# project venv and requirements.txt are left alone. REDRES_JIT=0: the kernels run as plain
# numpy (numba cannot compile mutmut's trampolines; the compiled kernel's equality with the
# plain one is test_cli_sim::test_compiled_and_plain_kernels_agree, skipped here).
# CPU heavy: runs under `nice -n 10`. Exit code: 0 if the score reaches MUTATION_GOAL (95 %).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
MUTMUT_VERSION=3.10.0
GOAL=${MUTATION_GOAL:-95}
BASE=$ROOT/out/mutation
TOOL=$BASE/venv
WORK=$BASE/work
PROJECT_PY=$ROOT/.venv/bin/python
# the core tests: pure redres_core, no ROS graph (test_cli_sim runs `redres sim` headless)
# (paths under tests/; the copy keeps the folders, so the files' parents[2] is the work dir)
CORE_TESTS=(core/test_law.py core/test_model.py core/test_integrator.py core/test_traj.py
            core/test_params.py core/test_first_step.py core/test_core_mutants.py
            core/test_core_mutants2.py core/test_metrics.py core/test_seed_claims.py
            core/test_verdict.py cli/test_cli_sim.py)

rev="" jobs=2 resume="" report_only=""
names=()
while [ $# -gt 0 ]; do
    case "$1" in
        --rev) rev=$2; shift 2 ;;
        --jobs) jobs=$2; shift 2 ;;
        --tests) read -r -a CORE_TESTS <<< "$2"; shift 2 ;;
        --resume) resume=1; shift ;;
        --report) report_only=1; shift ;;
        -h|--help) sed -n '2,25p' "$0"; exit 0 ;;
        -*) echo "mutation.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
        *) names+=("$1"); shift ;;
    esac
done
[ -x "$PROJECT_PY" ] || { echo "mutation.sh: no project venv at .venv (run scripts/ensure_venv.sh)" >&2; exit 2; }

# --- the tool, on demand, in its own venv ------------------------------------------------
if ! "$TOOL/bin/python" -c "import mutmut, sys; sys.exit(mutmut.__version__ != '$MUTMUT_VERSION')" 2>/dev/null; then
    echo "mutation.sh: installing mutmut==$MUTMUT_VERSION into $TOOL" >&2
    rm -rf "$TOOL"
    "$PROJECT_PY" -m venv "$TOOL"
    "$TOOL/bin/pip" install -q --disable-pip-version-check "mutmut==$MUTMUT_VERSION" >&2
    site=$("$PROJECT_PY" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
    tsite=$("$TOOL/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
    # after the tool's own packages: the project's (and their .pth files: Pinocchio, editables)
    echo "import site; site.addsitedir('$site')" > "$tsite/zz_redres_project.pth"
fi
"$TOOL/bin/python" -c "import numpy, pinocchio, hypothesis, mpmath" \
    || { echo "mutation.sh: the tool venv does not see the project's packages" >&2; exit 1; }

# --- the copy that mutmut works on --------------------------------------------------------
take() {  # take SRC DEST: a file at $rev (if it has it) or from the work tree
    mkdir -p "$(dirname "$2")"
    if [ -n "$rev" ] && git cat-file -e "$rev:$1" 2>/dev/null; then
        git show "$rev:$1" > "$2"
    elif [ -e "$1" ]; then
        cp "$1" "$2"
    fi
}
PKG=ros_ws/src/redres_core/redres_core
if [ -z "$report_only" ]; then
    if [ -z "$resume" ]; then
        rm -rf "$WORK"
        if [ -n "$rev" ]; then
            files=$(git ls-tree --name-only "$rev" "$PKG/" | grep '\.py$')
        else
            files=$(ls "$PKG"/*.py)
        fi
        for f in $files; do take "$f" "$WORK/src/redres_core/$(basename "$f")"; done
        # the other packages (not mutated) at the same revision, for the tests that import
        # them (test_cli_sim runs `redres sim` and reads its bag): ros_ws/src/<pkg>/<pkg>/
        if [ -n "$rev" ]; then
            files=$(git ls-tree -r --name-only "$rev" ros_ws/src)
        else
            files=$(cd "$ROOT" && find ros_ws/src -name '*.py' -not -path '*/__pycache__/*')
        fi
        for f in $(printf '%s\n' $files | grep -E '^ros_ws/src/[^/]+/[^/]+/.*\.py$' \
                   | grep -vE '^ros_ws/src/[^/]+/(redres_core|test|tests)/'); do
            take "$f" "$WORK/lib/${f#ros_ws/src/*/}"
        done
        for f in config/*.yaml; do take "$f" "$WORK/$f"; done
        cat > "$WORK/setup.cfg" <<'EOF'
[mutmut]
source_paths = src/redres_core
also_copy = config
pytest_add_cli_args = -p no:cacheprovider
pytest_add_cli_args_test_selection = tests/
EOF
    fi
    if [ -n "$resume" ]; then
        # refresh the sources too: mutmut regenerates a changed file's mutants and re-checks
        # only the functions whose text changed (e.g. a new `# pragma: no mutate`)
        for f in "$WORK"/src/redres_core/*.py; do
            src=$PKG/$(basename "$f")
            take "$src" "$f.new" && { cmp -s "$f.new" "$f" || mv "$f.new" "$f"; rm -f "$f.new"; }
        done
    fi
    rm -rf "$WORK/tests"
    for t in "${CORE_TESTS[@]}"; do take "tests/$t" "$WORK/tests/$t"; done
    # the tests must import the mutated copy, never the project's editable install
    cat > "$WORK/tests/conftest.py" <<'CONFTEST'
import redres_core

assert "/mutants/src/redres_core/" in redres_core.__file__, redres_core.__file__
CONFTEST
    # exists before the interpreter starts (a missing sys.path entry is cached as absent)
    mkdir -p "$WORK/mutants/src"
    echo "mutation.sh: ${rev:-work tree}: $(ls "$WORK/src/redres_core" | grep -c '\.py$') modules," \
         "tests: ${CORE_TESTS[*]}" >&2
    start=$(date +%s)
    rc=0
    (cd "$WORK" && REDRES_JIT=0 PYTHONWARNINGS=ignore PYTHONPATH="$WORK/mutants/src:$WORK/lib" \
        nice -n 10 "$TOOL/bin/mutmut" run --max-children "$jobs" ${names[@]+"${names[@]}"} \
        > "$BASE/mutmut-run.log" 2>&1) || rc=$?
    echo "mutation.sh: mutmut run exit $rc after $(( $(date +%s) - start )) s (log: out/mutation/mutmut-run.log)" >&2
    if [ "$rc" -ne 0 ]; then
        tr '\r' '\n' < "$BASE/mutmut-run.log" | tail -n 30 >&2
        exit 1
    fi
fi

# --- score and survivors -------------------------------------------------------------------
cd "$WORK"
"$TOOL/bin/python" - "$GOAL" "$TOOL/bin/mutmut" <<'EOF'
import collections, json, pathlib, subprocess, sys
from mutmut.stats import status_by_exit_code
goal, mutmut = float(sys.argv[1]), sys.argv[2]
DETECTED = ("killed", "timeout", "caught by type check", "segfault")
per_file, left = {}, []
for meta in sorted(pathlib.Path("mutants/src/redres_core").glob("*.py.meta")):
    codes = json.loads(meta.read_text()).get("exit_code_by_key", {})
    c = collections.Counter(status_by_exit_code[v] for v in codes.values())
    per_file[meta.name[:-5]] = c
    left += [(k, status_by_exit_code[v]) for k, v in sorted(codes.items())
             if status_by_exit_code[v] not in (*DETECTED, "not checked")]
tot = sum(per_file.values(), collections.Counter())
n = sum(tot.values()) - tot["not checked"]          # the score is over the checked mutants
det = sum(tot[s] for s in DETECTED)
print(f"{'module':14s} {'mutants':>7s} {'killed':>6s} {'timeout':>7s} {'survived':>8s} "
      f"{'no tests':>8s} {'other':>5s} {'score':>6s}")
for name, c in [*per_file.items(), ("total", tot)]:
    m = sum(c.values()) - c["not checked"]
    other = m - sum(c[s] for s in ("killed", "timeout", "survived", "no tests"))
    score = f"{100 * sum(c[s] for s in DETECTED) / m:5.1f}%" if m else "    -"
    print(f"{name:14s} {m:7d} {c['killed']:6d} {c['timeout']:7d} {c['survived']:8d} "
          f"{c['no tests']:8d} {other:5d} {score:>6s}")
score = 100.0 * det / n if n else 0.0
print(f"\nscore: {det} of {n} mutants detected (killed or timeout) = {score:.1f} % "
      f"(goal {goal:.0f} %)")
if tot["not checked"]:
    print(f"NOT FINISHED: {tot['not checked']} mutants not checked yet (--resume goes on)")
if left:
    print(f"\nnot detected ({len(left)}):")
    for k, status in left:
        diff = subprocess.run([mutmut, "show", k], capture_output=True, text=True).stdout
        lines = [l for l in diff.splitlines() if l[:1] in "+-" and l[:3] not in ("+++", "---")]
        print(f"  {status:9s} {k}")
        for l in lines:
            print(f"              {l.strip()[:110]}")
sys.exit(0 if score >= goal and not tot["not checked"] else 1)
EOF
