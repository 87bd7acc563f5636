#!/bin/bash
# Source ROS 2 and the built workspace, then run the command (default: mpmpc-launch).
set -e
. /opt/ros/jazzy/setup.bash
. /ws/install/setup.bash
exec "$@"
