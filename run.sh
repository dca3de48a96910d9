#!/usr/bin/env bash
# Quick start: set up .venv if needed, then run the linear scenario on the ROS graph.
#   ./run.sh [extra `redres launch` arguments]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
scripts/ensure_venv.sh
# Keep DDS discovery on this machine (no multicast on the LAN); override if you need to.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
exec .venv/bin/redres launch config/linear.yaml "$@"
