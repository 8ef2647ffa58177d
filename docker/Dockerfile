# ftc on a native ROS 2 Jazzy image: colcon-builds ros2_ws and runs a node with `ros2 run`.
# Build from the repository root:  docker build -f docker/Dockerfile -t ftc .
# (No Docker engine on the development machines: tests/test_deploy.py checks this file.)
FROM ros:jazzy-ros-base
RUN apt-get update && apt-get install -y --no-install-recommends \
      python3-pip python3-yaml python3-numpy python3-matplotlib \
      ros-jazzy-rosgraph-msgs ros-jazzy-diagnostic-msgs ros-jazzy-std-srvs \
    && rm -rf /var/lib/apt/lists/*
# the same versions as requirements.lock (a test keeps them equal); dask for campaign workers;
# example-robot-data (~130 MB) for robot.urdf: ur5 / ur10 / panda; foxglove-sdk for ftc_viz;
# mujoco-core for sim.integrator mujoco; numba for the phase-2 predictor's compiled loop
RUN pip3 install --break-system-packages pin==4.1.0 mcap==1.6.0 mcap-ros2-support==0.6.0 \
      dask==2026.11.0 distributed==2026.11.0 tqdm==4.70.1 example-robot-data==6.0.0 \
      foxglove-sdk==0.30.3 mujoco-core==4.1.0 numba==0.68.1 llvmlite==0.50.0
WORKDIR /ftc
COPY src ./src
# config/ is src/ftc_core/config (installed to share/ftc_core/config by colcon)
RUN ln -s src/ftc_core/config config && mkdir -p ros2_ws && ln -s ../src ros2_ws/src \
    && . /opt/ros/jazzy/setup.sh && cd ros2_ws && colcon build
COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
# one node per container; compose.yaml picks which
CMD ["ros2", "run", "ftc_sim", "ftc_sim_node", "--ros-args", "--params-file", "/ftc/config/paper_puma600.yaml"]
