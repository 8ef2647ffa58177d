# The paper's scenario (Ramos, "Fault-Tolerant Dynamic Control for Manipulators", Section 5),
# shared by ftc_scenario and the three nodes: --ros-args --params-file config/paper_puma600.yaml
/**:
  ros__parameters:
    scenario:
      q0: [-1.57, -1.05, 1.05, 0.20, 3.00, 0.52]          # q(0) [rad]
      q_nominal_goal: [0.19, 1.07, 0.44, 1.11, 1.64, 0.70] # q~ before the failure [rad]
      p_desired: [0.594, 0.288, -0.393]                     # p^d [m]
      t_final: 35.0
    robot:
      tool_offset: 0.10    # task point on z6 (errata: p^d is out of reach without it)
      tool_mass: 0.0
      tool_com: [0.0, 0.0, 0.10]
      armature: false      # declutched joint (errata)
    fault:
      joint: 5
      time: 2.5
      mode: free_swinging
    control:
      period: 0.01
    sim:
      dt: 0.001
      mode: lockstep
    phase1:
      duration: 5.0        # T1
    phase2:
      cycle: 1.0           # T
      w1: 2.0
      w2: 1.0
      law: predictive      # or: paper (eqs. 17-23 as written; does not converge)
      driving_joint: 0     # 0: automatic (joint_1 here)
