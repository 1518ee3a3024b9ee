"""The interpretations and differences written into each report.md."""

SERVO_NOTES = """
## Interpretations and differences

- **Model.** The printed A and B are the zero-order hold at 0.2 s of two unit inertias on a spring
  of stiffness 1.25, input -1 on the motor (`pc.models.servomechanism`, matched to the printed 4
  decimals in the tests).
- **Classical preview.** The H-infinity preview controller of eqs (8)-(9) in the integral (error
  system) form, Q = 20 on the tracking error, R = 1 on the input increment, gamma = 27.36, h = 7.
  Its overshoot (12.19 % against 12.2 %) and its IAE (3.4534 against 3.4556) match the paper's to
  the printed digits: this is the paper's design.
- **IAE convention.** The paper's IAE is the sum over samples of |y - r| (the time integral times
  1/dt = 5): the time integral of our run is 0.691, its sum 3.453.
- **Times.** The paper's peak times 25 and 33 differ by exactly the 8 samples our preview and
  adaptive designs' peaks differ by (8 and 16 samples after the step). Read as sample indices,
  both fit a step at sample 17, which we use (t = 3.4 s); with that one inferred number the peak
  samples agree. The paper's settling times (34, 38, 28.5) we do not reproduce with the 2 % band
  (ours: 41, 52, 25 in samples): its settling definition is not stated and we did not fit one.
- **Adaptive control (no preview).** Theorem 3.1 with the reference model (12) equal to the
  nominal LQ loop (Q on the output, R on u, unit DC-gain feedforward); on the nominal plant the
  model error is zero and nothing adapts, so this row is the nominal LQ servo. 12.66 % / 10.14
  against 13.8 % / 10.62.
- **Adaptive preview control.** The tracking reference model (the ideal servo of Fig. 1, see
  docs/adaptive.md) with the normalized law and Gamma by the stated rule (no tuning toward the
  table). It lowers the overshoot far more than the paper's APC (0.67 % against 8.6 %) with a
  similar IAE (3.36 against 3.00). The paper does not give its Gamma; a smaller Gamma moves our
  APC toward the classical preview row (Gamma = 0.01 gives 9.8 %, docs/adaptive.md).
"""

HELICOPTER_NOTES = """
## Interpretations and differences

- **Model as printed** (`pc.models.helicopter(variant="printed")`): the appendix A matrix with
  the Table 4 numbers, ZOH at 0.5 s. Its inconsistencies: the B matrix uses `k_py` in both columns
  and `l k_yy` (the yaw motor) in the pitch-voltage column of the yaw row; Table 4 lists `k_yp`,
  which the matrix never uses; the printed yaw equation of motion has `v_y` in both input terms,
  which disagrees with the matrix; the linear model divides by `J_y = J_p + J_shaft`, consistent
  with the nonlinear inertia `J_p cos^2 + J_shaft` at theta = 0; the centrifugal term of the pitch
  equation carries the sign printed. The "physical" variant uses each Table 4 constant once
  (pitch torque `l k_pp v_p + k_py v_y`, yaw torque `k_yp v_p + l k_yy v_y`) and is reported as
  plant `linear-physical`.
- **Equilibrium.** With the printed input map, holding level flight against the gravity torque
  `m g R_c` takes v_pe = 247 V on the pitch motor (187 V with the printed equations): far beyond a
  real 24 V amplifier. The physical variant needs about -0.6 V and 30 V.
- **Weights and gamma (not printed).** The servo's weights (Q = 20 per tracking error, R = 1 per
  input increment) and the servo's margin of its printed gamma over its no-preview minimal gamma
  (27.36 / 24.59 = 1.113) applied to the helicopter's no-preview minimal gamma. No tuning to the
  tables. With these weights the printed model's pitch loop is slow (its input gain is small), so
  our theta IAE is far above the paper's; the weights it used must have been much heavier on the
  error.
- **Command.** [theta, psi] = [0.9, 0.5] from sample 10 (t = 5 s), so the preview sees it coming.
- **Nonlinear plant.** The same controllers on the equations of motion of appendix A, about the
  equilibrium voltages (beyond the paper). A run whose state leaves |x| < 20 is reported as
  diverged (the helicopter flips over in pitch).
- **IAE and times** follow the servo's conventions (sum over samples; sample indices).
- **Fitted reading (plant `fitted-raw`).** Since the paper prints neither the weights nor which
  reading of its model it simulated, `benchmarks/fit_helicopter.py` searched 14 readings of the
  input matrix x 3 discretizations (ZOH, Euler, and "raw": the continuous A, B used as the discrete
  model, as MATLAB's `ss(A, B, C, D, 0.5)` would) for the weights Q = diag(q_theta, q_psi),
  R = diag(1, r_psi) of the LQ preview design that best match the classical row: **3 free weights
  against 4 printed numbers** (theta and psi settling and IAE) and the two "-" overshoots. The
  best reading and its weights are in the choices above; the table of every reading tried is in
  docs/reproduction.md. What this shows: a raw reading of the appendix matrices with some weights
  reproduces the classical row to about 1 %, which no ZOH or Euler reading does without overshoot.
  What it does not show: that this is what the authors ran (one number more than free weights,
  after a search over 42 plants, is weak evidence), nor anything about the APC and adaptive rows,
  which were not fitted. On this plant APC runs the paper's law with Gamma by the servo's rule; the
  choices give the range of Gamma in which APC beats the classical row on all four numbers, and
  whether the rule's Gamma falls in it. The adaptive (MRAC) design cannot move on the nominal
  plant: its model error is zero. The self-tuning controller starts from the true plant and stays
  the classical design. On this plant x_3, x_4 are not rates: the raw model has
  theta(k+1) = x_3(k), so Figure 3(b) of `fitted-raw` shows them settling at the commands.
"""
