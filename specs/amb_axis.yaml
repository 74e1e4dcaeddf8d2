# One axis of an active magnetic bearing, written as a user would from the README (issue 15):
# G = ki / (m s^2 - ks), rotor mass m, negative stiffness ks, current gain ki, SI units
# (position in m, coil current in A, force in N). Not a paper spec: the numbers are a typical
# small AMB's (unstable pole at sqrt(ks/m) = 447 rad/s).
name: amb_axis
description: >
  One-axis AMB, m = 2 kg, ks = 4e5 N/m (+-10 %), ki = 50 N/A (+-10 %) as real scalar blocks;
  amplifier, eddy-current and sampling dynamics as input-multiplicative uncertainty (weight W_I: 10 %
  at low frequency, 100 % near 11500 rad/s, 200 % above; the controller runs at 100 us, Nyquist 31400
  rad/s, so the model is not trusted near it); output sensitivity performance on the position error
  (W_perf: 1 / |S| above 100 below 1 rad/s, bandwidth about 100 rad/s, peak |S| below 2).

plant:
  tf: {num: ["ki"], den: ["m", 0, "-ks"]}      # m x'' = ks x + ki i
  parameters:
    m: 2.0                                      # kg (known: weighed)
    ks: {nominal: 4.0e+5, percent: 10}          # N/m, negative stiffness of the bias flux
    ki: {nominal: 50.0, percent: 10}            # N/A, current gain
  inputs: [i]
  outputs: [x]
  units: {inputs: A, outputs: m}

systems:
  W_I:                          # input-multiplicative weight (relative error of the applied current)
    corners: {gain: 0.1, zeros: [1000.0], poles: [20000.0]}
  W_perf:                       # on S: 100 at DC, crossing 1 near 100 rad/s, 0.5 at high frequency
    corners: {gain: 100.0, zeros: [200.0], poles: [1.0]}
  W_ls:                         # loop-shaping pre-compensator (design loopshape)
    zpk: {gain: 6.0e+4, zeros: [-100.0], poles: [-1.0]}

interconnection:
  exogenous: [w_perf]
  control: [u]
  blocks:
    - {system: plant, input: u, output: x}
    - {system: W_perf, input: v, output: z_perf}
  sums:
    v: [x, w_perf]              # output disturbance / sensitivity channel (m)
    e: [-v]
  errors: [z_perf]
  measurements: [e]

uncertainty:                    # after the real blocks delta_ks, delta_ki of the parameters
  # G (1 + W_I Delta_I): wired automatically (exogenous w_Delta_I, error z_Delta_I = u)
  - {name: Delta_I, kind: input_multiplicative, weight: W_I, at: u}
  - {name: Delta_perf, kind: complex_scalar, w: w_perf, z: z_perf, performance: true}

designs:
  hinf:
    method: hinf_riccati
    description: H-infinity on the generalized plant as written (SI units, no hand scaling)
    # The channels mix metres and amperes: as written gamma is 3.3e4 (mu 304) and the design warns;
    # auto solves the constant block-scaled problem instead (synthesis/scaling.py): gamma 1.00, mixed mu
    # 0.92, within 1 % of an independent hand-scaling search (bench/scaling_amb.py)
    scale_channels: auto
    reduce: {method: balanced_truncation, order: 3}
    discretize: {dt: 100.0e-6}
  hinf_auto:
    method: hinf_riccati
    description: H-infinity on the automatically scaled channels (scale_channels auto, README "Scaling")
    scale_channels: auto
    reduce: {method: balanced_truncation, order: 3}
    discretize: {dt: 100.0e-6}
  dk:
    method: dk_iteration
    description: D-K iteration without hand-picked initial_d
    max_iterations: 6
    d_order: auto
    reduce: {method: balanced_residualization, mu_budget: 1.05}
    discretize: {dt: 100.0e-6}
  dgk:
    method: dk_iteration
    description: D-G-K (mixed-mu scalings D and G) without hand-picked initial_d
    scalings: dg
    max_iterations: 6
    d_order: auto
    reduce: {method: balanced_residualization, mu_budget: 1.05}
    discretize: {dt: 100.0e-6}
  loopshape:
    method: loop_shaping
    description: >
      McFarlane-Glover 1-DOF loop shaping; W1 = 6e4 (s + 100) / (s + 1): |G W1| crosses 1 near
      1300 rad/s (above twice the unstable pole), integral-like action below 1 rad/s. Not designed
      for the uncertainty model: mu verification shows how far it is from the RP spec (of the W1 tried,
      5e4 (s + 200), 8e4 (s + 150), 1.2e5 (s + 120) and this one, this had the lowest mu, 1.13)
    W1: W_ls
    reduce: {method: balanced_truncation, order: 2}   # the shaped-plant part (3 states); W1 re-attached
    discretize: {dt: 100.0e-6}

analysis:
  omega_min: 1.0e-1
  omega_max: 1.0e+5
  points_per_decade: 30
