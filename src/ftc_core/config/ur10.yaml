# A UR10 (example-robot-data's ur10_robot.urdf) carrying a 2 kg tool 15 cm out of the flange
# (UR10 payload: 10 kg) whose wrist_2_joint (joint 5) actuator fails free-swinging at 2.5 s,
# during the motion to q~.  p^d is the task point of q~ with q4 turned so that wrist_2's
# axis is vertical.
#   ftc_scenario --params-file config/ur10.yaml --out out/ur10
/**:
  ros__parameters:
    scenario:
      q0: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]             # q(0) [rad]
      q_nominal_goal: [0.8, -1.2, 1.6, -1.9, -1.0, 0.3]     # q~ before the failure [rad]
      p_desired: [0.4523, 0.8888, 0.5905]                   # p^d [m]
      t_final: 35.0
    robot:
      urdf: ur10
      tool_frame: tool0
      tool_offset: 0.15    # task point 15 cm out of the flange, on tool0's z
      tool_mass: 2.0       # a gripper and its part, at the task point: the free link's
      tool_com: [0.0, 0.0, 0.15]   # COM off wrist_2's axis gives phase 2 its coupling
    fault:
      joint: 5             # wrist_2_joint
      time: 2.5
      mode: free_swinging
    detector:
      thresholds: [0.5, 0.5, 0.5, 0.05, 0.01, 0.01]
    control:
      period: 0.01
    sim:
      dt: 0.001
      mode: lockstep
    phase1:
      duration: 5.0
    phase2:
      cycle: 1.0
      law: predictive
      driving_joint: 0     # 0: automatic (shoulder_pan_joint)
      max_velocity: 2.0    # the UR10 shoulder is rated 2.09 rad/s; the coupling grows as v^2
