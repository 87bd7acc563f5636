# mpmpc on a ROS 2 Jazzy base: colcon-builds the workspace and runs the graph.
#   docker build -f docker/Dockerfile -t mpmpc .
#   docker run --rm mpmpc                      # lockstep MPC vs MPMPC, 5 processes
#   docker run --rm mpmpc mpmpc-launch --clock realtime --duration 60
#   docker run --rm -e ROS_SECURITY_ENABLE=true mpmpc    # SROS2: a keystore per container (docker/sros2)
FROM ros:jazzy-ros-base

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-numpy python3-scipy python3-numba python3-threadpoolctl python3-yaml python3-matplotlib python3-pip \
    && rm -rf /var/lib/apt/lists/*
# python-control and the MCAP writer are not packaged for Ubuntu 24.04: from pip, at the versions of the
# Python 3.12 lock (Ubuntu 24.04's Python) that CI tests; the scientific stack is Ubuntu's.
COPY requirements-py3.12.lock /tmp/
RUN grep -E '^(control|mcap|mcap-ros2-support|lz4|zstandard)==' /tmp/requirements-py3.12.lock > /tmp/pip-pins.txt \
    && pip3 install --no-cache-dir --break-system-packages --no-deps -r /tmp/pip-pins.txt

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
