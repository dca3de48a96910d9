#!/usr/bin/env bash
# Set up .venv if needed, then run the test suite.
#   ./test.sh                              # the whole suite (tests/)
#   ./test.sh -k colcon -x                 # options only: still runs tests/
#   ./test.sh tests/repo/test_colcon_build.py  # a path given: runs just that
#   ./test.sh -m core                      # a folder's marker: the ROS-free core tests
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
scripts/ensure_venv.sh
# Keep DDS discovery on this machine (no multicast on the LAN); override if you need to.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Default to tests/ unless an argument names an existing file/dir (path or path::test).
has_path=""
for a in "$@"; do
    case "$a" in -*) ;; *) [ -e "${a%%::*}" ] && has_path=1 ;; esac
done
[ -n "$has_path" ] || set -- tests "$@"
rc=0
.venv/bin/python -m pytest -ra -p no:cacheprovider "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo "test.sh: pytest collected no tests (exit 5) - treated as a failure" >&2
fi
exit "$rc"
