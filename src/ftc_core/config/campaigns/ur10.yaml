# The robustness campaign of another arm: A UR10 whose wrist_2_joint fails free-swinging (config/ur10.yaml).
# One imperfection at a time, then all of them at once; failure time and target drawn as in
# robustness.yaml (the target on the failed joint's h(q) = 0 near the arm's q^d).
#   ftc_campaign --spec config/campaigns/ur10.yaml --out out/campaign-ur10
base: ../ur10.yaml
seed: 11
params:
  fault.time: {uniform: [0.8, 4.5]}        # any instant, not on the control grid
  scenario.p_desired:
    target_on_manifold:
      q_center: [0.8332, -1.2119, 1.617, -3.5466, -1.1497, 0.1508]   # the shipped scenario's q^d
      q_spread: [0.4, 0.1, 0.1, 0.0, 0.5, 0.0]
variations:
  - name: time and target
    count: 20
  - name: tool mass
    count: 20
    params:
      robot.tool_mass: {uniform: [1.0, 3.0]}
  - name: model masses 10 %
    count: 20
    params:
      model.mass_scale: {uniform: [0.9, 1.1]}
  - name: sensor noise 1e-6
    count: 20
    params:
      sim.noise_position: 1.0e-6
      sim.noise_velocity: 1.0e-5
      sim.noise_seed: {randint: [0, 1000000]}
  - name: coulomb friction on the failed joint
    count: 20
    params:
      robot.coulomb: [0, 0, 0, 0, {uniform: [0.02, 0.1]}, 0]
      # unmodelled friction reads as a lost torque: the failed joint's threshold must
      # exceed 1.5 x the largest Coulomb torque, or it trips before the failure
      detector.thresholds: [0.5, 0.5, 0.5, 0.05, 0.15, 0.01]
  - name: lab arm
    count: 20
    params:
      sim.noise_position: 1.0e-6
      sim.noise_velocity: 1.0e-5
      sim.noise_seed: {randint: [0, 1000000]}
      model.mass_scale: {uniform: [0.95, 1.05]}
      model.com_error: 0.002
      model.com_error_seed: {randint: [0, 1000000]}
      robot.viscous: {uniform: [0.0, 0.0005]}
      robot.coulomb: [0, 0, 0, 0, {uniform: [0.01, 0.04]}, 0]
      robot.tool_mass: {uniform: [1.5, 2.5]}
      detector.thresholds: [0.5, 0.5, 0.5, 0.05, 0.06, 0.01]
