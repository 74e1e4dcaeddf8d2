# Small version of specs/stage.yaml for the browser test of the report (tests/test_report_browser.py; tests/data/README.md).
# 5-DOF magnetic levitation stage: H-infinity loop shaping in one and two degrees of freedom.
# Paper: Kim, Han, Chang, Lee, "Tracking performance improvement of a magnetic levitation stage
# using two degrees-of-freedom H-infinity loop shaping controller"
# (../shared/papers/004_56d74e370f5b36da.txt); model data ../shared/model-data-spindle-stage.md (Case B).
name: stage_small
description: >
  Stage supported by four magnetic bearing modules (y, z and three rotations; six actuator channels,
  sensors combined into the five coordinates). One-degree-of-freedom McFarlane-Glover and
  two-degree-of-freedom Hoyle-Limebeer loop shaping with the weights of eq. (21) and of eqs. (25)-(26),
  the implemented controllers (weights and prefilter included) reduced to 10 states, as the paper's DSP
  ran them, by closed-loop weighted balanced residualization.

plant:
  model: maglev_stage          # maglev_cli/model/plants/stage.py: eqs. (14)-(20)
  parameters:
    m: 10.0                    # ASSUMED stage mass, kg (not in the paper; model-data note B.4)
    J_xx: 0.0574               # ASSUMED inertias, kg m^2 (B.4)
    J_yy: 0.0803
    J_zz: 0.127
    a_x: 0.12                  # ASSUMED module half-spacings, m (B.4)
    a_y: 0.10
    i_b_z: 0.5                 # ASSUMED bias currents, A (B.4)
    i_b_y: 0.5
    K_amp: 1.0                 # ASSUMED amplifier gain, A/V
    K_s: 2.0e+4                # ASSUMED sensor gain, V/m (10 um -> 0.2 V)
    pole_area: 266.2e-6        # GIVEN section 3.3, m^2
    turns: 330.0               # GIVEN
    g0: 0.3e-3                 # GIVEN nominal air gap, m

systems:
  W1_eq21:                     # eq. (21): 2 (s + 20) / (s + 0.001), on every actuator channel
    zpk: {gain: 2.0, zeros: [-20.0], poles: [-0.001]}
  W1_eq25:                     # eq. (25): 2 (s + 100) / (s + 0.0001)
    zpk: {gain: 2.0, zeros: [-100.0], poles: [-0.0001]}
  Mo:                          # eq. (26) as corrected in model-notes.md: omega_n = 500, zeta = 0.9647
    second_order: {omega_n: 500.0, overshoot: 1.0e-5}   # eq. (24) gives zeta = 0.9647 for OS = 1e-5

designs:
  tdf_eq25:
    method: loop_shaping_2dof
    description: the paper's final design, eqs. (25)-(26) (small version of specs/stage.yaml)
    W1: W1_eq25
    Mo: Mo
    rho: 1.0
    gamma_factor: 1.1
    discretize: {dt: 100.0e-6}

simulation:
  t_final: 0.05
  reference: [0.0, 0.2, 0.0, 0.0, 0.0]
  metrics_output: 1
  controllers: [full, discrete]
  n_points: 600

