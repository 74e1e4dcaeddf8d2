# 5-DOF magnetic levitation stage: H-infinity loop shaping in one and two degrees of freedom.
# Paper: Kim, Han, Chang, Lee, "Tracking performance improvement of a magnetic levitation stage
# using two degrees-of-freedom H-infinity loop shaping controller"
# (../shared/papers/004_56d74e370f5b36da.txt); model data ../shared/model-data-spindle-stage.md (Case B).
name: stage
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
  sdf_eq21:
    method: loop_shaping
    description: one degree of freedom, W1 of eq. (21), W2 = I (section 4.1)
    W1: W1_eq21
    gamma_factor: 1.1
    reduce: {method: balanced_residualization, order: 10, part: implemented}
  tdf_eq21:
    method: loop_shaping_2dof
    description: two degrees of freedom, same W1 (section 4.2), reference model Mo
    W1: W1_eq21
    Mo: Mo
    rho: 1.0
    gamma_factor: 1.1
    reduce: {method: balanced_residualization, order: 10, part: implemented}
  sdf_eq25:
    method: loop_shaping
    description: one degree of freedom with the final weight of eq. (25)
    W1: W1_eq25
    gamma_factor: 1.1
    reduce: {method: balanced_residualization, order: 10, part: implemented}
    discretize: {dt: 100.0e-6}   # ASSUMED: the paper gives no sample time; 100 us, the papers' DSP range (61-95 us)
  tdf_eq25:
    method: loop_shaping_2dof
    description: the paper's final design, eqs. (25)-(26)
    W1: W1_eq25
    Mo: Mo
    rho: 1.0
    gamma_factor: 1.1
    reduce: {method: balanced_residualization, order: 10, part: implemented}
    discretize: {dt: 100.0e-6}   # ASSUMED, as sdf_eq25 (for maglev export)
  tdf_rho2:
    method: loop_shaping_2dof
    description: >
      eqs. (25)-(26) with rho = 2. The paper does not give its rho (the designer's weight on model
      matching, section 2.2). The 10-state implemented controllers settle in 20.4 ms (rho = 1) and
      18.5 ms (rho = 2), no overshoot; reducing only the shaped-plant part to 10 (16 states with W1)
      settles in 25.9 ms at rho = 1 and 24 ms at rho = 2.
    W1: W1_eq25
    Mo: Mo
    rho: 2.0
    gamma_factor: 1.1
    reduce: {method: balanced_residualization, order: 10, part: implemented}

# Fig. 8-11: a 10 um step in z. Outputs are K_s * q in volts, so 10 um is 0.2 V on output 1 (z).
simulation:
  t_final: 0.15
  reference: [0.0, 0.2, 0.0, 0.0, 0.0]
  metrics_output: 1
  controllers: [full, reduced]
  n_points: 3000

# Table 1: vary each parameter of W1 (eq. 25) and Mo (eq. 26) over the table's range, one at a time,
# and see which moves overshoot, rise and settling time of the reduced 2-DOF controller's z step.
sweeps:
  table1:
    design: tdf_eq25
    mode: one_at_a_time
    metrics_from: reduced_nominal
    parameters:
      systems.Mo.second_order.overshoot: [0.1, 0.01, 0.001, 0.0001, 0.00001]   # OS (zeta)
      systems.W1_eq25.zpk.gain: [1.2, 2.0, 3.0]
      systems.W1_eq25.zpk.poles.0: [-0.1, -0.01, -0.001, -0.0001]
      systems.W1_eq25.zpk.zeros.0: [-10.0, -50.0, -100.0]
      systems.Mo.second_order.omega_n: [100.0, 300.0, 500.0, 1000.0]
  table1_full:                 # the same study on the full-order controller (Mo's states are kept)
    design: tdf_eq25
    mode: one_at_a_time
    metrics_from: full_nominal
    parameters:
      systems.Mo.second_order.overshoot: [0.1, 0.01, 0.001, 0.0001, 0.00001]
      systems.W1_eq25.zpk.gain: [1.2, 2.0, 3.0]
      systems.W1_eq25.zpk.poles.0: [-0.1, -0.01, -0.001, -0.0001]
      systems.W1_eq25.zpk.zeros.0: [-10.0, -50.0, -100.0]
      systems.Mo.second_order.omega_n: [100.0, 300.0, 500.0, 1000.0]
