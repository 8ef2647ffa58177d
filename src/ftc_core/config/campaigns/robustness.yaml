# The robustness campaign (README "Campaigns"): the paper scenario varied 17 ways, 20 draws
# each: one imperfection at a time, then two arms with all of them at once.  Run: ftc_campaign --spec config/campaigns/robustness.yaml --out out/campaign
# Draws: a fixed value, {uniform: [a, b]}, {normal: [mu, sigma]}, {choice: [...]},
# {randint: [a, b]} (both ends included), optional round: N; a per-joint vector is a list of
# values and draws, or one draw for every element; {target_on_manifold: ...} draws
# scenario.p_desired as f(q) for a q near q_center moved onto the failed joint's h(q) = 0.
base: ../paper_puma600.yaml
seed: 11
params:                       # every variation: failure time and target drawn
  fault.time: {uniform: [0.8, 4.5]}        # any instant, not on the 10 ms control grid
  scenario.p_desired:
    target_on_manifold:
      q_center: [0.0987, 1.2770, 0.2938, 1.5707963, 0.9103, 0.61]   # the paper's q^d
      q_spread: [0.5, 0.15, 0.15, 0.0, 0.6, 0.0]
variations:
  - name: time and target
    count: 20
  - name: tool mass
    count: 20
    params:
      robot.tool_mass: {uniform: [0.1, 1.0], round: 2}
  - name: model masses 10 %
    count: 20
    params:
      model.mass_scale: {uniform: [0.9, 1.1], round: 3}
  - name: sensor noise 1e-6
    count: 20
    params:
      sim.noise_position: 1.0e-6
      sim.noise_velocity: 1.0e-5
      sim.noise_seed: {randint: [0, 1000000]}
  - name: other joint
    count: 20
    params:
      fault.joint: {choice: [1, 2, 3, 4, 6]}
  - name: viscous friction q5
    count: 20
    params:
      robot.viscous: [0, 0, 0, 0, {uniform: [1.0e-5, 1.0e-4], round: 6}, 0]
  # the harder levels (issue 10)
  - name: encoder noise 1e-5
    count: 20
    params:
      sim.noise_position: 1.0e-5
      sim.noise_velocity: 1.0e-4
      sim.noise_seed: {randint: [0, 1000000]}
  - name: model masses 20 %
    count: 20
    params:
      model.mass_scale: {uniform: [0.8, 1.2], round: 3}
  - name: coulomb friction q5
    count: 20
    params:
      robot.viscous: [0, 0, 0, 0, {uniform: [1.0e-5, 1.0e-4], round: 6}, 0]
      robot.coulomb: [0, 0, 0, 0, {uniform: [0.005, 0.02], round: 4}, 0]
      # unmodelled friction reads as a lost torque: joint 5's threshold must exceed the
      # largest Coulomb torque (1.5 x 0.02 N m), or it trips before the failure (20 of 20)
      detector.thresholds: [0.05, 0.05, 0.05, 0.01, 0.03, 1.0e-3]
  - name: failure in motion 0.5-6 s
    count: 20
    params:
      fault.time: {uniform: [0.5, 6.0]}
  - name: quantized encoder 2^18
    count: 20
    params:
      sim.quantization: 2.3968449810713143e-05      # 2 pi / 2^18; qdot by differencing
  - name: model COM 1 cm
    count: 20
    params:
      model.com_error: 0.01
      model.com_error_seed: {randint: [0, 1000000]}
  - name: model masses 20 % and COM 1 cm
    count: 20
    params:
      model.mass_scale: {uniform: [0.8, 1.2], round: 3}
      model.com_error: 0.01
      model.com_error_seed: {randint: [0, 1000000]}
  # each failed joint on its own constraint manifold (issue 10): the wrist joints the PUMA
  # can recover in principle
  - name: joint 4 on its manifold
    count: 20
    params:
      fault.joint: 4
      scenario.p_desired:
        target_on_manifold:
          q_center: [0.0987, 1.2770, 0.2938, 1.5707963, 0.9103, 0.61]
          q_spread: [0.5, 0.15, 0.15, 0.3, 0.6, 0.3]
          joint: 4
  - name: joint 6, payload 5 cm off its axis
    count: 20
    params:
      fault.joint: 6
      robot.tool_mass: 0.5
      robot.tool_com: [0.05, 0.0, 0.10]       # off joint 6's axis: coupling authority
      scenario.p_desired:
        target_on_manifold:
          q_center: [0.0987, 1.2770, 0.2938, 1.5707963, 0.9103, 0.61]
          q_spread: [0.5, 0.15, 0.15, 0.0, 0.6, 0.6]
          joint: 6
  # every imperfection at once: an arm in good repair, and a worn one.  Joint 5's threshold
  # is 1.5x the largest Coulomb torque drawn (friction reads as a lost torque)
  - name: lab arm
    count: 20
    params:
      sim.noise_position: 1.0e-6
      sim.noise_velocity: 1.0e-5
      sim.noise_seed: {randint: [0, 1000000]}
      model.mass_scale: {uniform: [0.95, 1.05]}
      model.com_error: 0.002
      model.com_error_seed: {randint: [0, 1000000]}
      robot.viscous: [{uniform: [0.0, 5.0e-5]}, {uniform: [0.0, 5.0e-5]}, {uniform: [0.0, 5.0e-5]},
                      {uniform: [0.0, 5.0e-5]}, {uniform: [0.0, 5.0e-5]}, {uniform: [0.0, 5.0e-5]}]
      robot.coulomb: [0, 0, 0, 0, {uniform: [0.001, 0.004]}, 0]
      robot.tool_mass: {uniform: [0.0, 0.5]}
      detector.thresholds: [0.05, 0.05, 0.05, 0.01, 0.006, 1.0e-3]
  - name: worn arm
    count: 20
    params:
      sim.noise_position: 1.0e-5
      sim.noise_velocity: 1.0e-4
      sim.noise_seed: {randint: [0, 1000000]}
      model.mass_scale: {uniform: [0.9, 1.1]}
      model.com_error: 0.005
      model.com_error_seed: {randint: [0, 1000000]}
      robot.viscous: [{uniform: [2.0e-5, 1.0e-4]}, {uniform: [2.0e-5, 1.0e-4]},
                      {uniform: [2.0e-5, 1.0e-4]}, {uniform: [2.0e-5, 1.0e-4]},
                      {uniform: [2.0e-5, 1.0e-4]}, {uniform: [2.0e-5, 1.0e-4]}]
      robot.coulomb: [0, 0, 0, 0, {uniform: [0.004, 0.010]}, 0]
      detector.thresholds: [0.05, 0.05, 0.05, 0.01, 0.015, 1.0e-3]
