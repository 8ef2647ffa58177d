# Each ftc node in its own container on one network: DDS does the distribution, as it would
# across hosts.  Containers share ROS_DOMAIN_ID; discovery is SUBNET (the compose network),
# not LOCALHOST, because the peers are other containers.  Run: docker compose -f docker/compose.yaml up
x-ftc: &ftc
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: ftc:latest
  environment:
    ROS_DOMAIN_ID: "42"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
  networks: [ftc]

services:
  sim:
    <<: *ftc
    command: ["ros2", "run", "ftc_sim", "ftc_sim_node", "--ros-args", "--params-file",
              "/ftc/config/paper_puma600.yaml"]
  supervisor:
    <<: *ftc
    command: ["ros2", "run", "ftc_supervisor", "ftc_supervisor_node", "--ros-args",
              "--params-file", "/ftc/config/paper_puma600.yaml", "-p", "use_sim_time:=true"]
  controller:
    <<: *ftc
    command: ["ros2", "run", "ftc_controller", "ftc_controller_node", "--ros-args",
              "--params-file", "/ftc/config/paper_puma600.yaml", "-p", "use_sim_time:=true"]

networks:
  ftc: {}
