# mpmpc on a ROS 2 Jazzy base: colcon-builds the workspace and runs the graph.
#   docker build -f docker/Dockerfile -t mpmpc .
#   docker run --rm mpmpc                      # lockstep MPC vs MPMPC, 5 processes
#   docker run --rm mpmpc mpmpc-launch --clock realtime --duration 60
#   docker run --rm -e ROS_SECURITY_ENABLE=true mpmpc    # SROS2: a keystore per container (docker/sros2)
FROM ros:jazzy-ros-base

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-numpy python3-scipy python3-numba python3-threadpoolctl python3-yaml python3-matplotlib python3-pip \
    && rm -rf /var/lib/apt/lists/*
# python-control and the MCAP writer are not packaged for Ubuntu 24.04.
RUN pip3 install --no-cache-dir --break-system-packages control mcap mcap-ros2-support

WORKDIR /ws
COPY ros2_ws/src src
RUN . /opt/ros/jazzy/setup.sh && colcon build --symlink-install

# The graph talks on its own domain and only on this host (the container's loopback); the valve
# commands are signed with a per-run key (safety.command_key_file) either way.
ENV ROS_DOMAIN_ID=42 \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    ROS_SECURITY_KEYSTORE=/ws/keystore \
    ROS_SECURITY_STRATEGY=Enforce
COPY docker/sros2 /ws/sros2
COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["mpmpc-launch", "--clock", "lockstep", "--controller", "both", "--duration", "200"]
