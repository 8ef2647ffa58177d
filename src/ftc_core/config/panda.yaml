# A Franka Panda (example-robot-data's panda.urdf; fingers locked) carrying a 1 kg tool
# 15 cm past the flange (Panda payload: 3 kg) whose panda_joint6 actuator fails
# free-swinging at 2.5 s, during the motion to q~.  7 joints: q^d has one more degree of
# redundancy, and the re-plan takes the solution nearest the arm.  p^d is the task point of
# q~ with joint 5 turned so that joint 6's axis is vertical.
#   ftc_scenario --params-file config/panda.yaml --out out/panda
/**:
  ros__parameters:
    scenario:
      q0: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]    # the Panda's "ready" pose [rad]
      q_nominal_goal: [0.5, -0.4, 0.3, -2.0, 0.3, 1.8, 0.5] # q~ before the failure [rad]
      p_desired: [0.1572, 0.5397, 0.7128]                 # p^d [m]
      t_final: 35.0
    robot:
      urdf: panda
      tool_frame: panda_link8
      tool_offset: 0.15
      tool_mass: 1.0
      tool_com: [0.0, 0.0, 0.15]
    fault:
      joint: 6             # panda_joint6
      time: 2.5
      mode: free_swinging
    detector:
      thresholds: [0.5, 0.5, 0.5, 0.5, 0.05, 0.01, 0.01]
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
      driving_joint: 0     # 0: automatic (panda_joint1)
      max_velocity: 2.0    # the Panda's joint 1 is rated 2.175 rad/s
