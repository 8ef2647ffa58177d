"""ROS 2 adapters shared by the ftc nodes: message mapping, parameters, QoS, process runtime."""
