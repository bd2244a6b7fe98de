#!/usr/bin/env bash
# Build the icgrasp_msgs interfaces (Grasp.msg, PlanGrasps.srv) with colcon from the ROS 2
# wheels' rosidl generators, into install/icgrasp_msgs of this checkout, where the planner
# node finds them (or set ICGRASP_MSGS_PREFIX to another install). Run inside the venv the
# README's install made; it adds the build wheels of interfaces/requirements.txt to it.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${VIRTUAL_ENV:-}" ]; then
  echo "build_interfaces.sh: activate the venv first (. .venv/bin/activate)" >&2
  exit 2
fi
pip install -q -c constraints.txt -r interfaces/requirements.txt
# the generators find their plugins through the ament index, which the wheels put in the venv
export AMENT_PREFIX_PATH="$VIRTUAL_ENV"
colcon --log-base log/interfaces build --base-paths interfaces --build-base build/interfaces \
  --install-base install --parallel-workers 1 --event-handlers console_cohesion-
echo "icgrasp_msgs built in install/icgrasp_msgs"
