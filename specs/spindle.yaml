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

  zeta. The paper designs with zeta = 1e-5, and so do all four designs (issue 17). Each symmetric half's
  gamma minimization of the robust LMIs (Theorem 2), which ends in a Clarabel NumericalError with the
  default regularization at 1e-5, is retried with static_regularization_constant 1e-6, and the design
  level is raised until a design solve holds. The robust-performance mixed-mu check samples the band
  omega0 (1 +- r) that the filter's pole sweeps (its peaks sit just outside the band's ends, 0.93-0.95)
  and replaces the D,G descent's loose values at the filter's centre frequency (0.94-1.21 against a
  lower bound 0.04: the uncertainty channel has eigenvalues +-j r / zeta there) by the certified LMI
  bound on the balanced matrix (maglev_cli/mu/refine_lmi.py). check_zeta re-checks every robust design
  at the former design damping 1e-3 (constant-delta grid and RP mu at the design's gamma). Measured by
  `bench/spindle.py` (this machine at load 1.4-2.3, three runs: 99-126 s wall, CPU within 1 s of it; all
  designs pass in each, same gammas in all three; `maglev design` 119 s wall) and its
  `--beside-zeta 1e-3`, gamma at zeta = 1e-5 / RP mu upper (lower) / re-check at 1e-3 (worst grid norm,
  RP mu), beside the same designs solved at zeta = 1e-3 (gamma_opt): r0005 33.51 / 0.959 (0.959) / 31.92,
  0.968 vs 33.20 (32.87); r001 50.02 / 0.947 (0.947) / 46.29, 0.952 vs 47.89 (47.41); r003 131.2 / 0.944
  (0.943) / 117.05, 0.945 vs 118.4 (117.23). The designs at 1e-3 re-checked at 1e-5 meet RP too (r001
  0.948, r003 0.953). gamma_opt is not reported at 1e-5 (NaN): a half's regularized minimization ended
  below the level its design solves reached. At 1e-5 the result varies with where the solver stops
  (r0005 gave 33.6-34.9 in other runs, r001 58.4 and 64.4 in two runs of that design alone). The drift
  simulation of Fig. 7 uses the undamped exosystem (24).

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
      zeta: 1.0e-5    # the paper's damping; see "zeta" in the description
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
    check_zeta: 1.0e-3
  r001:
    method: robust_lmi
    r: 0.01
    check_zeta: 1.0e-3
  r003:
    method: robust_lmi
    r: 0.03
    check_zeta: 1.0e-3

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
