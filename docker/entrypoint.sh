#!/bin/bash
# Source ROS 2 and the built workspace, then run the command (default: mpmpc-launch).
# With ROS_SECURITY_ENABLE=true: SROS2, with a keystore made in this container on first use (never in
# the image, whose layers anyone with the image can read).
set -e
. /opt/ros/jazzy/setup.bash
. /ws/install/setup.bash
if [ "${ROS_SECURITY_ENABLE:-}" = true ] && [ ! -d "$ROS_SECURITY_KEYSTORE" ]; then
    /ws/sros2/make_keystore.sh "$ROS_SECURITY_KEYSTORE" >/dev/null
fi
exec "$@"
