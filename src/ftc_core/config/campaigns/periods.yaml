# The paper scenario at the control rates of today's arms (a UR e-series runs at 500 Hz, a
# Franka at 1 kHz), failure time and target drawn as in robustness.yaml: the failure falls
# anywhere between control samples, and its mode must still read free-swinging.
#   ftc_campaign --spec config/campaigns/periods.yaml --out out/campaign-periods
base: ../paper_puma600.yaml
seed: 11
params:
  fault.time: {uniform: [0.8, 4.5]}        # any instant, not on the control grid
  scenario.p_desired:
    target_on_manifold:
      q_center: [0.0987, 1.2770, 0.2938, 1.5707963, 0.9103, 0.61]   # the paper's q^d
      q_spread: [0.5, 0.15, 0.15, 0.0, 0.6, 0.0]
variations:
  - name: control period 2 ms
    count: 20
    params:
      control.period: 0.002
  - name: control period 1 ms
    count: 20
    params:
      control.period: 0.001
