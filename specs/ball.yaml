# Levitated ball: structured uncertainty from physical parameters, mixed mu, D-K iteration.
# Paper: Namerikawa, Fujita, "Uncertainty structure and mu-synthesis of a magnetic suspension system"
# (../shared/papers/002_ead191a1b6f762d8.txt); notes in ../shared/model-notes.md.
name: ball
description: >
  Iron ball under an electromagnet at X = 5 mm (Table 1, eq. 5). Ki, Kx and 1/M uncertain (Table 2,
  eqs. 8, 11, 12) as real scalar blocks; unmodelled coil dynamics as an additive complex block on the
  coil admittance (eqs. 9, 13); output sensitivity performance (eq. 14); block structure (15).

  Reading of the interconnection (Fig. 8 is not in the text; maglev_cli/studies/ball_readings.py
  table): the w_i gain of eq. (13) is read as 1.28e-4, not the printed 1.28e-3. The text says w_i
  covers L in 0.782-0.936 H and R in 24.5-25.0 ohm; the additive spread of the coil admittance over
  that box equals |w_i| with gain 1.28e-4 to within 8 % up to 300 rad/s, while the printed gain is
  9-11 times that spread at every frequency (an exponent slip). Under the printed gain the published
  controller of eq. (19) is not even robustly stable (mixed mu 1.83, coil channel alone 1.43); under
  ours its mixed mu is 0.918 (complex 0.925), below 1 as the paper claims, though not its 0.9766.

plant:
  model: levitated_ball        # maglev_cli/model/plants/ball.py: eq. (5), inputs [i_add, e_coil], output x_gap
  parameters: {M: 1.04, Kx: 6.27e+3, Ki: 25.7, L: 0.859, R: 24.8}   # Table 1; R = 24.8 as in eq. (13)
  uncertain_parameters:        # Table 2: become the real scalar blocks delta_Ki, delta_Kx, delta_M
    Ki: {deviation: 11.6, source: eq. (11)}
    Kx: {deviation: 8.90e+2, source: eq. (12)}
    M: {deviation: 7.25e-2, source: eq. (8)}     # enters as 1/M

systems:
  W_i:                         # eq. (13), gain read as 1.28e-4 (see description)
    zpk: {gain: 1.28e-4, zeros: [-3.20, -900.0], poles: [-25.8, -31.4]}
  W_perf:                      # eq. (14)
    corners: {gain: 100.0, poles: [0.1]}

interconnection:
  exogenous: [w_coil, w_perf]
  control: [u]
  blocks:
    - {system: plant, input: [i_add, u], output: x}
    - {system: W_i, input: w_coil, output: i_add}     # G_EM = 1/(L s + R) + w_i Delta_i (eq. 9)
    - {system: W_perf, input: v, output: z_perf}
  sums:
    v: [x, w_perf]             # output disturbance / sensitivity channel
    e: [-v]
    z_coil: [u]                # Delta_i sees the coil voltage
  errors: [z_coil, z_perf]
  measurements: [e]

uncertainty:                   # after the three real blocks of the parameters (eq. 15)
  - {name: Delta_i, kind: complex_scalar, w: w_coil, z: z_coil, source: eq. (13)}
  - {name: Delta_perf, kind: complex_scalar, w: w_perf, z: z_perf, performance: true, source: eq. (14)}

designs:
  dk:
    method: dk_iteration
    description: D-K with the real blocks treated as complex in the D fit, mixed mu in the analysis (section 5)
    max_iterations: 4          # tries (K steps); the paper stops after 3 iterations (here the second reaches
                               # 0.72-0.76, 0.7526 on 2026-12-18; the tries after it do not improve on it)
    d_order: auto
    # No hand-tuned initial_d: the channels mix metres, volts and amperes, and with D = I the first
    # H-infinity problem is dominated by the gain from w_perf (m) to z_coil (V) (gamma 9e4, mu 1392).
    # initial_d: auto (the default, synthesis/scaling.py) detects it and scales the first K step by the
    # constant D minimizing its optimal gamma: gamma 1.69, and mixed mu 0.72-0.76 at the second iteration
    # (the search's d varies a little with its tolerance and budget; with the published controller's D at
    # its mu peak, the former hand-tuned [2.4e-4, 5.1e-3, 1.1e-2, 4.9e-6]: gamma 2.7 and 0.792), below the
    # published controller's 0.918.
    gamma_margin: 0.01
    reduce: {method: hankel_norm, order: 13}   # the paper: 30 -> 13 states by Hankel-norm approximation
    discretize: {dt: 95.0e-6}  # section 6: 95 us
  dgk:
    method: dk_iteration
    description: >
      D-G-K (issue 4, item 3): the mixed bound's D and G scalings fitted (G as a stable pair [p; q]
      per real block), K step by bisection on the level beta (synthesis/dgk.py); compared with dk
      in the summary and the report
    scalings: dg
    max_iterations: 4          # tries: the mixed mu falls until the fourth (0.539), the fifth is 1.8 % above it
    d_order: auto              # D-G-K: lowest order up to 2 with a small fit error (synthesis/dgk.py)
    # initial_d: auto (the default), the same first K step as dk
    gamma_margin: 0.01
    reduce: {method: hankel_norm, order: 13}
    discretize: {dt: 95.0e-6}

references:
  K_hat:
    description: >
      published reduced controller, eq. (19), in the convention u = K (r - y): -K_hat. With eq. (5)'s
      negative gain, +K_hat under negative feedback leaves a closed-loop pole at +258 rad/s.
    source: eq. (19)
    discretize: {dt: 95.0e-6}
    zpk:
      gain: -3.27e+10
      zeros: ["-486±885j", "-389±626j", -335.0, -79.1, -29.5, -14.7, -4.86, -2.63, -0.175, -0.114]
      poles: [-1740.0, "-949±1320j", "-472±794j", "-391±599j", -348.0, -8.16, -2.66, -0.210, -0.127, -0.0778]

# Section 6: the controller designed at X = 5 mm on the nonlinear ball (force law (2), coil
# equation (3), steady current from the force balance at each gap); 22 N step disturbance at
# X = 3.8, 5.0, 6.2 mm (Figs. 11-13), and the range of gaps over which the loop stays stable
# (the paper measured 1.3-8.7 mm; our model has no amplifier limits and is singular at 1.8 mm).
nonlinear:
  gaps: [3.8e-3, 5.0e-3, 6.2e-3]
  disturbance_force: 22.0
  t_final: 1.0
  controllers: [full, reduced]
  gap_range: true
  gap_range_method: linearization   # agrees with the simulation test (plants/ball tests), 1000x faster
  gap_max: 0.1

analysis:
  omega_min: 1.0e-3
  omega_max: 1.0e+5
  points_per_decade: 40
