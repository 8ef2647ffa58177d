#!/usr/bin/env bash
set -e
source /opt/ros/jazzy/setup.bash
source /ftc/ros2_ws/install/setup.bash
exec "$@"
