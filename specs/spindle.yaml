# AMB spindle: robust control against an uncertain unbalance frequency by LMIs with multipliers.
# Paper: Dietz, Balini, Scherer, "Robust control against disturbance model uncertainty in active
# magnetic bearings" (../shared/papers/001_7e02abfafaca1173.txt); model data in
# ../shared/model-data-spindle-stage.md (Case A).
name: spindle
description: >
  4-axis rigid rotor on two radial AMBs at 1200 rpm (eq. 2, Table 1; matrices rebuilt from the model-data
  note, maglev_cli/model/plants/spindle.py). S/KS design of Fig. 4 / eq. (21): the unbalance enters as an output
  disturbance through the uncertain filter (24)-(27), a sinusoid of frequency omega0 (1 + delta), |delta| <= r.
  Nominal H-infinity design (LMI, compared with Riccati) and robust designs by Theorem 2 for
  r = 0.005, 0.01, 0.03.

  zeta. The paper designs with zeta = 1e-5. The nominal design uses it. The robust designs solve the
  LMIs at zeta = 1e-3 (zeta omega0 = 0.13 rad/s, far below the band r omega0 = 0.63-3.8 rad/s) and are
  re-checked with the paper's zeta = 1e-5 (check_zeta: constant-delta grid and robust-performance mixed
  mu at the design's gamma); the drift simulation of Fig. 7 uses the undamped exosystem (24).
  At zeta = 1e-5 the robust LMIs (Theorem 2) can now be solved directly (issue 17: set zeta: 1.0e-5 in
  the filter below and drop check_zeta): each symmetric half's gamma minimization, which ends in a
  Clarabel NumericalError with the default regularization, is retried with static_regularization_constant
  1e-6, and the design level is raised until a design solve holds. Measured (this machine, that spec,
  `maglev design`, 114 s of CPU, 305 s wall at load 6), gamma at zeta = 1e-5 beside zeta = 1e-3 (gamma_opt
  in brackets): r0005 34.68 (-) vs 33.20 (32.87); r001 50.02 (-) vs 48.35 (47.41); r003 131.2 (-) vs
  118.4 (117.23). "-": a half's regularized minimization ended well below the level its design solves
  reached (r001: 24.5 against 50), so no gamma_opt is reported; r003 gave gamma_opt 117.5-117.9 and
  gamma 123-129 in two other runs: at 1e-5 the result varies with where the solver stops. It is not the
  default because the certificate holds (grid and
  mixed-mu lower bound pass) but the mixed-mu upper bound at the resonance is loose at 1e-5 (r001 1.86,
  r003 6.96 against lower bounds 0.93 and 0.89), so the robust-performance requirement reads "not met"
  for r001 and r003; at 1e-3 every robust design meets it.

plant:
  model: spindle_amb
  parameters:
    # Table 1 (SI units). Assumptions of the note, each also stated in maglev_cli/model/plants/spindle.py:
    # rigid symmetric rotor, centre of mass midway (l_l = l_r = l); ideal U-core magnets f = k ((I+i)/(W+g))^2
    # with one k for all; differential drive; L = 2 F1 W / I1^2 = 0.252 H [DERIVED]; bias of the non-top
    # magnets I2 = I1 sqrt(F2/F1) = 0.310 A [DERIVED] (Table 1 prints "22 (N)" for the current: a misprint);
    # gravity balanced by the bias forces; unbalance centrifugal about the geometric axis.
    m: 13.9
    J_x: 0.2326
    J_z: 0.01348
    l: 0.13
    F1: 90.9
    F2: 22.0
    I1: 0.63
    W: 5.5e-4
    R: 10.0           # [ASSUMED] no public value (note A.5): L/R = 25 ms
    speed_rpm: 1200   # the paper's G_0: 1200 rpm = 125.6637 rad/s

systems:
  W_p:                # eq. (22): 10 (0.5 s + 2)/(s + 0.02) diag(200, 200, 350, 350)
    ss:
      A: [[-0.02, 0, 0, 0], [0, -0.02, 0, 0], [0, 0, -0.02, 0], [0, 0, 0, -0.02]]
      B: [[200, 0, 0, 0], [0, 200, 0, 0], [0, 0, 350, 0], [0, 0, 0, 350]]
      C: [[19.9, 0, 0, 0], [0, 19.9, 0, 0], [0, 0, 19.9, 0], [0, 0, 0, 19.9]]
      D: [[1000, 0, 0, 0], [0, 1000, 0, 0], [0, 0, 1750, 0], [0, 0, 0, 1750]]
    source: eq. (22)
  W_u:                # eq. (23): 1e-4 (s + 100)/(1e-5 s + 100) I_4 = 10 + 10 (100 - 1e7)/(s + 1e7)
    ss:
      A: [[-1.0e+7, 0, 0, 0], [0, -1.0e+7, 0, 0], [0, 0, -1.0e+7, 0], [0, 0, 0, -1.0e+7]]
      B: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
      C: [[-9.9999e+7, 0, 0, 0], [0, -9.9999e+7, 0, 0], [0, 0, -9.9999e+7, 0], [0, 0, 0, -9.9999e+7]]
      D: [[10, 0, 0, 0], [0, 10, 0, 0], [0, 0, 10, 0], [0, 0, 0, 10]]
    source: eq. (23)
  unbalance:          # eqs. (24)-(27): one delta for the four channels (one rotor speed)
    disturbance_filter:
      speed_rpm: 1200
      r: 0.01         # replaced per design by the design's r
      zeta: 1.0e-3    # the paper: 1e-5; see "zeta" in the description
      kappa: 0.01     # the paper: "merely a tuning variable"
      channels: 4
      time_varying: true   # the paper: "we regard the uncertainty as time-varying"
    source: eqs. (24)-(27); realization of maglev_cli/model/plants/unbalance.py (eq. 26 exactly)
  W_T:                # robust-stability weight of Fig. 8 (note A.6 [ASSUMED]): (s/3000 + 0.2)/(s/6000 + 1)
    corners: {gain: 0.2, zeros: [600.0], poles: [6000.0]}
    source: model-data note A.6

interconnection:      # Fig. 4 / eq. (21): y = G0 u + d, z1 = W_p y, z2 = W_u u, e = -y
  exogenous: ["w[4]"]
  control: ["u[4]"]
  blocks:
    - {system: plant, input: u, output: yg}
    - {system: unbalance, input: w, output: d}
    - {system: W_p, input: y, output: z_p}
    - {system: W_u, input: u, output: z_u}
  sums:
    y: [yg, d]
    e: [-y]
  errors: [z_p, z_u]
  measurements: [e]

# The real block delta_unbalance (delta / r, repeated 8 times) of the filter is added ahead of this list
# automatically. The performance block marks w -> [z_p; z_u], whose H-infinity norm is gamma; the mu
# analysis of each design tests diag(I, I/gamma) M (robust performance at gamma for constant delta).
uncertainty:
  - {name: performance, kind: complex_full, w: w, z: [z_p, z_u], performance: true, source: eq. (21)}

designs:
  nominal:
    method: hinf_lmi
    description: the paper's nominal design (hinfsyn) at zeta = 1e-5, checked against r = 0.01
    systems:
      unbalance:
        disturbance_filter: {speed_rpm: 1200, r: 0.01, zeta: 1.0e-5, kappa: 0.01, channels: 4, time_varying: true}
  r0005:
    method: robust_lmi
    r: 0.005
    check_zeta: 1.0e-5
  r001:
    method: robust_lmi
    r: 0.01
    check_zeta: 1.0e-5
  r003:
    method: robust_lmi
    r: 0.03
    check_zeta: 1.0e-5

# Figs. 5-9 for every design: sensitivity and its zoom around omega0, the gap response to an unbalance
# whose frequency drifts (eps = 0.01 mm, tau = 0.01 rad as in the paper; the paper gives no drift law, we
# take delta(t) = 0.01 sin(2 pi t / 2 s)), the small-gain test on W_T T, and the rotor-speed range 0-10000 rpm.
disturbance_study:
  filter: unbalance
  zoom: 0.06
  output: 0                  # g_r1, the paper's "displacements at location r_1"
  drift: {r: 0.01, period: 2.0, t_final: 4.0, eccentricity: 1.0e-5, tilt: 0.01}
  W_T: W_T
  speeds_rpm: [0, 10000]
  n_speeds: 41
