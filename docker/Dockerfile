# ftc on a native ROS 2 Jazzy image: colcon-builds ros2_ws and runs a node with `ros2 run`.
# Not buildable on the development machines (no Docker engine); see README "Deployment".
FROM ros:jazzy-ros-base
RUN apt-get update && apt-get install -y --no-install-recommends python3-pip python3-yaml \
      python3-matplotlib python3-numpy && rm -rf /var/lib/apt/lists/*
RUN pip3 install --break-system-packages pin==4.1.0 mcap==1.6.0
WORKDIR /ftc
COPY src ./src
COPY config ./config
RUN mkdir -p ros2_ws && ln -s ../src ros2_ws/src && . /opt/ros/jazzy/setup.sh && \
    cd ros2_ws && colcon build
ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# Offline runner (the nodes' entry points are added with the nodes issue)
CMD ["bash", "-c", ". /opt/ros/jazzy/setup.sh && . ros2_ws/install/setup.sh && ros2 run ftc_core ftc_scenario --params-file config/paper_puma600.yaml --out /tmp/out"]
