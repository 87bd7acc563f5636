# mpmpc on a ROS 2 Jazzy base: colcon-builds the workspace and runs the graph.
#   docker build -f docker/Dockerfile -t mpmpc .
#   docker run --rm mpmpc                      # lockstep MPC vs MPMPC, 5 processes
#   docker run --rm mpmpc mpmpc-launch --clock realtime --duration 60
FROM ros:jazzy-ros-base

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-numpy python3-scipy python3-numba python3-threadpoolctl python3-yaml python3-matplotlib python3-pip \
    && rm -rf /var/lib/apt/lists/*
# python-control and the MCAP writer are not packaged for Ubuntu 24.04.
RUN pip3 install --no-cache-dir --break-system-packages control mcap mcap-ros2-support

WORKDIR /ws
COPY ros2_ws/src src
RUN . /opt/ros/jazzy/setup.sh && colcon build --symlink-install

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["mpmpc-launch", "--clock", "lockstep", "--controller", "both", "--duration", "200"]
