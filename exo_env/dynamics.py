r"""The compiled core: human leg, exoskeleton, straps, admittance filter and inner loop.

Model (sagittal plane, hip fixed — the paper's §1, made physical with ``exo-model`` facts; every
number is a field of :mod:`exo_env.params`)::

    wearer:      M_h(q_h) q̈_h + C_h q̇_h + G_h(q_h) = τ_h − Σ_c J_h,cᵀ F_c
    exoskeleton: M_e(q_e) q̈_e + C_e q̇_e + G_e(q_e) + b_e q̇_e + T_int = τ_act          (seed eq 1)
    straps:      F_c = k_c (p_h,c − p_e,c) + d_c (ṗ_h,c − ṗ_e,c),   T_int = −Σ_c J_e,cᵀ F_c
    admittance:  M_d Δq̈ + B_d Δq̇ + K_d Δq = ΔT_f,  ΔT = T_d − T_int, T_d = 0       (seed eq 2–4)
    reference:   q_r = q_d + Δq
    inner loop:  τ_cmd = sat(Kp (q_r − q_e) + Kv (q̇_r − q̇_e) + M_e q̈_d + C_e q̇_r + G_e)
    actuator:    τ̇_act = ω_a (τ_cmd − τ_act);  sensor: Ṫ_f = ω_s (T_int − T_f)
    wearer:      τ_h = effort · ID_h(q_int) + K_h (q_int − q_h) + B_h (q̇_int − q̇_h)
    fitness:     J̇ = ρ1 (|e_1| + |e_2|) + ρ2 (|ΔT_1| + |ΔT_2|),  e = q_d − q_e         (seed eq 24)

Joint angles: q1 is the thigh's angle from the downward vertical (flexion +), q2 the knee's
flexion, so the shank's absolute angle is q1 − q2. c = thigh or shank cuff; J_·,c its Jacobian.
T_int is the torque the wearer's load puts on the exoskeleton (the paper's sign); ΔT = −T_int is
the torque the wearer applies, so the admittance shifts the reference toward where the wearer
pushes. Passive training switches the admittance off (Δq ≡ 0, q_r = q_d).

How it is made fast:

* **Lanes.** Episodes are integrated side by side, up to :data:`LANES` of them in a *block*
  whose arrays are field-major: value f of lane l sits at ``[f * LANES + l]``. Every kernel
  loops over the lanes innermost, so that LLVM turns each line of the physics into one SIMD
  instruction for four lanes at a time. A single episode is a block of one lane: there is one
  implementation of the physics, and a lane's result does not depend on its neighbours or its
  position: the arithmetic is plain IEEE, no fast-math, so the vector loop and its scalar
  remainder round alike. (FMA contraction was tried: LLVM fused the RK4 update differently in
  the two, and J moved by an ulp with the lane's position. The tests check this.)
* **Vectorisable trigonometry.** libm's sin and cos cannot be vectorised; :func:`sincos` is a
  branch-free Taylor polynomial instead (absolute error below 3e-16). Each leg needs only sin
  and cos of q1 and q2; q1 − q2 follows by the angle-addition formulas.
* **Constants once.** The leg's inertia and gravity coefficients are computed by
  :func:`leg_coefficients` when a scenario is packed, not at every derivative.
* **Tables.** The prescribed gait and the wearer's intent (with its feed-forward torque) depend
  on time only, so they are tabulated once per scenario at the half-steps that RK4 visits
  (:func:`reference_table`) and read back; a block copies each lane's rows once per step,
  contiguously, and a step's end is the next one's start.
* **No Python, no JIT per call.** Kernels are compiled with ``cache=True`` (a fresh process
  loads them from ``__pycache__``), ``error_model="numpy"`` (a division by zero gives inf for
  the safety supervisor to catch, instead of a branch that blocks vectorisation), and
  :func:`advance_batch` spreads the blocks over threads. An environment step is one call too
  (:func:`step_kernel`): each block takes its actions, integrates, restarts and observes.

The layout constants below index the packed parameter vector (:func:`exo_env.model.pack`), the
state and the metrics. They live in this file on purpose: numba freezes globals into its cache,
and the cache is invalidated only when this file changes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# --- packed scenario parameters -------------------------------------------------------------
# wearer's leg: the coefficients of leg_coefficients (A, B, D, E, G1, G2); thigh, shank lengths
H_A, H_B, H_D, H_E, H_G1, H_G2, L1, L2 = range(0, 8)
# exoskeleton: its leg's coefficients (rotor inertia included), viscous friction per joint
E_A, E_B, E_D, E_E, E_G1, E_G2, E_B1, E_B2 = range(8, 16)
# straps: cuff distances (thigh from hip, shank from knee), stiffness, damping
S_R1, S_R2, S_K1, S_K2, S_D1, S_D2 = range(16, 22)
# inner loop gains, torque limits, actuator and sensor bandwidths (rad/s)
KP1, KP2, KV1, KV2, TAU1, TAU2, W_ACT, W_SENS = range(22, 30)
# wearer's intent
EFFORT, KH1, KH2, BH1, BH2, AMP1, AMP2, OFF1, OFF2, PHASE, CADENCE = range(30, 41)
# gait, integration, safety limits, fitness weights (gravity is in the legs' coefficients)
STRIDE, DT, N_STEPS, QMIN1, QMIN2, QMAX1, QMAX2, VMAX, RATE_MAX, RATE_WIN, SAT_MAX = range(41, 52)
RHO_E, RHO_T, J_CAP = range(52, 55)
#: gait Fourier coefficients in radians: hip a0, a1..aK, b1..bK, then the knee's
COEF = 55
N_HARM = 4
N_COEF = 1 + 2 * N_HARM
#: the time of the reference table's first row (s): the end of the warm-up walk
T_START = COEF + 2 * N_COEF
#: the state an episode starts from (N_STATE values; see :func:`initial_state`)
X_START = T_START + 1

# --- tabulated reference (per half-step) ------------------------------------------------------
# prescribed angle, velocity, acceleration; intended angle, velocity; wearer's feed-forward torque
R_QD, R_VD, R_AD, R_QI, R_VI, R_FF = 0, 2, 4, 6, 8, 10
N_REF = 12

# --- episode state ----------------------------------------------------------------------------
# wearer q_h, q̇_h; exoskeleton q_e, q̇_e; admittance Δq, Δq̇; filtered torque T_f; actuator
# torque τ_act; running cost J
X_QH, X_VH, X_QE, X_VE, X_DQ, X_DV, X_TF, X_TA = 0, 2, 4, 6, 8, 10, 12, 14
X_COST = 16
N_STATE = 17
N_PARAMS = X_START + N_STATE  # (the packed parameters end with the start state)

# --- outputs of one derivative evaluation -------------------------------------------------------
O_TINT, O_ERR, O_INNER, O_QR, O_CMD = 0, 2, 4, 6, 8
N_OUT = 10

# --- running metrics (sampled at the start of every step, left Riemann sums) ---------------------
M_SQ_T, M_SQ_E, M_SQ_INNER, M_SQ_TAU = 0, 2, 4, 6
M_MAX_ABS_T, M_MIN_T, M_MAX_T, M_MAX_ABS_E = 8, 10, 12, 14
M_J_ERR, M_J_TRQ = 16, 18
M_J = 20  # the reported fitness so far (capped, or the penalty once failed)
M_T_END = 21  # time reached (s): the horizon, or the time of failure
M_RATE = 22  # windowed mean square of the sensed torque rate, per joint (the chatter monitor)
M_MAX_RATE = 24  # its largest value so far (its square root is the peak RMS rate, N·m/s)
M_SAT = 26  # windowed share of time the actuator command is saturated, per joint (supervisor)
N_METRICS = 28

# --- the metrics as a table (exo_env.task.metric_table): name, kind, accumulator columns;
# "value" is read as it is, "sum" adds two, "rms" is √(Σ x² dt / duration), "root" is √ of a
# mean square kept as such (√ of the largest is the largest √)
def _metric_layout():
    layout = [("J", "value", (M_J,)), ("J_error", "sum", (M_J_ERR, M_J_ERR + 1)),
              ("J_torque", "sum", (M_J_TRQ, M_J_TRQ + 1)), ("stable", "status", ()),
              ("t_end", "value", (M_T_END,))]
    for j, joint in enumerate(("hip", "knee")):
        layout += [(f"peak_T_int_{joint}", "value", (M_MAX_ABS_T + j,)),
                   (f"min_T_int_{joint}", "value", (M_MIN_T + j,)),
                   (f"max_T_int_{joint}", "value", (M_MAX_T + j,)),
                   (f"rms_T_int_{joint}", "rms", (M_SQ_T + j,)),
                   (f"rms_error_{joint}", "rms", (M_SQ_E + j,)),
                   (f"peak_error_{joint}", "value", (M_MAX_ABS_E + j,)),
                   (f"rms_inner_error_{joint}", "rms", (M_SQ_INNER + j,)),
                   (f"rms_tau_e_{joint}", "rms", (M_SQ_TAU + j,)),
                   (f"peak_torque_rate_{joint}", "root", (M_MAX_RATE + j,))]
    return layout


_METRICS = _metric_layout()
METRIC_NAMES = tuple(name for name, _, _ in _METRICS)


def _where(kind, part=0):
    """(positions in the table, accumulator columns) of the metrics of one kind."""
    pairs = [(i, cols[part]) for i, (_, k, cols) in enumerate(_METRICS) if k == kind]
    return np.array([i for i, _ in pairs]), np.array([c for _, c in pairs])


_VALUE_AT, _VALUE_COL = _where("value")
_SUM_AT, _SUM_A = _where("sum", 0)
_, _SUM_B = _where("sum", 1)
_RMS_AT, _RMS_COL = _where("rms")
_ROOT_AT, _ROOT_COL = _where("root")
_STABLE = METRIC_NAMES.index("stable")

# --- trace columns (one row per step, at its start) ---------------------------------------------
T_TIME, T_QD, T_QR, T_QE, T_QH, T_QI, T_TINT, T_TAU, T_CMD, T_DQ, T_J = (
    0, 1, 3, 5, 7, 9, 11, 13, 15, 17, 19)
N_TRACE = 20

# --- episode status -------------------------------------------------------------------------------
RUNNING, FINISHED, FAILED = 0, 1, 2

# --- the environments' observation (exo_env.envs): q_e, q̇_e, q_r, T_f (2 each), sin and cos of
# the gait phase, then the parameters normalised as the action
OBS_Q, OBS_V, OBS_R, OBS_T, OBS_SIN, OBS_COS, OBS_P = 0, 2, 4, 6, 8, 9, 10

# --- blocks of lanes ------------------------------------------------------------------------------
#: Episodes per block: the unit of SIMD (four lanes per AVX2 instruction) and of threading.
LANES = 16
#: A lane's parameters: its scenario's packed vector up to the gait coefficients (which only
#: the reference table reads), then its admittance (hip 1/M_d, B_d, K_d, knee 1/M_d, B_d, K_d).
P_ADM = COEF
N_LANE_PARAMS = COEF + 6
#: Rows of a derivative: dx/dt, then the outputs (O_*).
D_OUT = N_STATE
N_DX = N_STATE + N_OUT

# --- trigonometry -------------------------------------------------------------------------------
# π/2 in two parts (fdlibm's pio2_1, pio2_1t): the first has 33 significant bits, so n · _PIO2_HI
# is exact for the quadrant counts n met here, and the reduction keeps full precision
_PIO2_HI = 1.5707963267341256e+00
_PIO2_LO = 6.0771005065061922e-11
#: Taylor coefficients of sin(r)/r and cos(r) in z = r², highest first: on |r| ≤ π/4 the first
#: neglected terms are below 5e-17.
_SIN_POLY = tuple((-1.0) ** i / math.factorial(2 * i + 1) for i in range(7, -1, -1))
_COS_POLY = tuple((-1.0) ** i / math.factorial(2 * i) for i in range(8, -1, -1))


@njit(cache=True, inline="always")
def _estrin8(z, c):
    """c[7] + c[6] z + ... + c[0] z⁷ (c highest first) by Estrin's scheme: the same sum as
    Horner's rule in three levels of independent products instead of seven in a chain."""
    z2 = z * z
    z4 = z2 * z2
    return ((c[7] + c[6] * z) + (c[5] + c[4] * z) * z2) + (
        (c[3] + c[2] * z) + (c[1] + c[0] * z) * z2) * z4


@njit(cache=True, inline="always", error_model="numpy")
def sincos(x):
    """(sin x, cos x) without branches, so that loops over lanes vectorise (libm's do not):
    x = n·π/2 + r with |r| ≤ π/4, both Taylor series in r² (:func:`_estrin8`), then the
    quadrant n mod 4 swaps and negates them. Absolute error below 3e-16 for |x| < 10⁶ (1e-9 at
    10⁷); meaningless beyond 10¹⁶ and NaN for inf or NaN — the supervisor stops a run long
    before its angles get there."""
    n = np.floor(x * (2.0 / math.pi) + 0.5)
    r = (x - n * _PIO2_HI) - n * _PIO2_LO
    z = r * r
    s = r * _estrin8(z, _SIN_POLY)
    c = _estrin8(z, _COS_POLY[:8]) * z + _COS_POLY[8]
    q = n - 4.0 * np.floor(0.25 * n)  # the quadrant, 0..3
    odd = (q == 1.0) | (q == 3.0)
    sin_x = c if odd else s
    cos_x = s if odd else c
    sin_x = -sin_x if q >= 2.0 else sin_x
    cos_x = -cos_x if (q == 1.0) | (q == 2.0) else cos_x
    return sin_x, cos_x


# --- the physics of one lane (scalars in, scalars out) -----------------------------------------
@njit(cache=True)
def leg_coefficients(m1, c1, i1, m2, c2, i2, l1, j1, j2, g):
    """The constants of a planar 2-link leg's Lagrangian (masses m, centre-of-mass distances c,
    inertias about the centre of mass i, thigh length l1, joint-space rotor inertias j, gravity
    g): with the knee-flexion convention (shank angle q1 − q2),

        M = [[A + 2B cos q2, −(B cos q2 + D)], [·, E]],  G = [G1 sin q1 + G2 sin(q1 − q2),
        −G2 sin(q1 − q2)],

    A = I1 + m1 c1² + m2 l1² + D + j1, B = m2 l1 c2, D = I2 + m2 c2², E = D + j2,
    G1 = g (m1 c1 + m2 l1), G2 = g m2 c2. Returns (A, B, D, E, G1, G2)."""
    d = i2 + m2 * c2 * c2
    return (i1 + m1 * c1 * c1 + m2 * l1 * l1 + d + j1, m2 * l1 * c2, d, d + j2,
            g * (m1 * c1 + m2 * l1), g * m2 * c2)


@njit(cache=True, inline="always")
def _leg_terms(a, b, d, e, g1, g2, s1, s2, c2, s12, v1, v2):
    """M (symmetric), C (Christoffel form: C = b sin q2 [[−q̇2, q̇2 − q̇1], [q̇1, 0]]) and G from
    the coefficients of :func:`leg_coefficients` and sin q1, sin q2, cos q2, sin(q1 − q2).
    Returns (M11, M12, M22, C11, C12, C21, C22, G1, G2)."""
    bs = b * s2
    bc = b * c2
    return (a + 2.0 * bc, -(bc + d), e, -bs * v2, bs * (v2 - v1), bs * v1, 0.0,
            g1 * s1 + g2 * s12, -g2 * s12)


@njit(cache=True)
def leg_matrices(m1, c1, i1, m2, c2, i2, l1, j1, j2, g, q1, q2, v1, v2):
    """M, C and G of a planar 2-link leg at (q, q̇) from its physical constants (see
    :func:`leg_coefficients`). Returns (M11, M12, M22, C11, C12, C21, C22, G1, G2)."""
    a, b, d, e, g1, g2 = leg_coefficients(m1, c1, i1, m2, c2, i2, l1, j1, j2, g)
    s1, co1 = sincos(q1)
    s2, co2 = sincos(q2)
    return _leg_terms(a, b, d, e, g1, g2, s1, s2, co2, s1 * co2 - co1 * s2, v1, v2)


@njit(cache=True, inline="always")
def _cuff_terms(s1, c1, s12, c12, v1, v2, l1, r1, r2):
    """Cuff kinematics from sin and cos of the thigh angle q1 and of the shank angle q1 − q2:
    see :func:`_cuffs`."""
    tjx, tjy = r1 * c1, r1 * s1
    sjx1, sjy1 = l1 * c1 + r2 * c12, l1 * s1 + r2 * s12
    sjx2, sjy2 = -r2 * c12, -r2 * s12
    return (
        r1 * s1, -r1 * c1, tjx * v1, tjy * v1, tjx, tjy,
        l1 * s1 + r2 * s12, -l1 * c1 - r2 * c12,
        sjx1 * v1 + sjx2 * v2, sjy1 * v1 + sjy2 * v2, sjx1, sjy1, sjx2, sjy2,
    )


@njit(cache=True)
def _cuffs(q1, q2, v1, v2, l1, r1, r2):
    """Positions, velocities and Jacobians of the thigh cuff (r1 from the hip) and the shank
    cuff (r2 from the knee). Returns the thigh cuff's (x, y, ẋ, ẏ, Jx1, Jy1) — its Jacobian has
    no knee column — then the shank cuff's (x, y, ẋ, ẏ, Jx1, Jy1, Jx2, Jy2)."""
    s1, c1 = sincos(q1)
    s12, c12 = sincos(q1 - q2)
    return _cuff_terms(s1, c1, s12, c12, v1, v2, l1, r1, r2)


@njit(cache=True, inline="always", error_model="numpy")
def _solve2(m11, m12, m22, r1, r2):
    """M⁻¹ r for a symmetric 2×2 M (one division: divisions are the slowest instruction)."""
    inv_det = 1.0 / (m11 * m22 - m12 * m12)
    return (m22 * r1 - m12 * r2) * inv_det, (m11 * r2 - m12 * r1) * inv_det


@njit(cache=True, inline="always", error_model="numpy")
def admittance_acceleration(delta_t, dq, dv, inv_m_d, b_d, k_d):
    """The admittance law (eq 2–4): M_d Δq̈ + B_d Δq̇ + K_d Δq = ΔT, solved for Δq̈ (with the
    inverse mass 1/M_d, kept per lane), so that Δq(s) = ΔT(s) / (M_d s² + B_d s + K_d)."""
    return (delta_t - b_d * dv - k_d * dq) * inv_m_d


# --- the kernels over a block of lanes --------------------------------------------------------
@njit(cache=True, error_model="numpy")
def derivative_lanes(x, p, ref, active, dx, n):
    """dx/dt of lanes 0..n−1 of a block: state ``x``, lane parameters ``p``, reference row
    ``ref`` (all field-major, see :data:`LANES`). Writes dx/dt and the outputs (T_int, e,
    inner error, q_r, τ_cmd) into ``dx`` (rows N_STATE + O_*)."""
    L = LANES
    for i in range(n):
        # reference trajectory q_r = q_d + Δq
        qr1 = ref[R_QD * L + i] + x[X_DQ * L + i]
        qr2 = ref[(R_QD + 1) * L + i] + x[(X_DQ + 1) * L + i]
        vr1 = ref[R_VD * L + i] + x[X_DV * L + i]
        vr2 = ref[(R_VD + 1) * L + i] + x[(X_DV + 1) * L + i]
        qh1, qh2 = x[X_QH * L + i], x[(X_QH + 1) * L + i]
        vh1, vh2 = x[X_VH * L + i], x[(X_VH + 1) * L + i]
        qe1, qe2 = x[X_QE * L + i], x[(X_QE + 1) * L + i]
        ve1, ve2 = x[X_VE * L + i], x[(X_VE + 1) * L + i]
        hs1, hc1 = sincos(qh1)
        hs2, hc2 = sincos(qh2)
        hs12, hc12 = hs1 * hc2 - hc1 * hs2, hc1 * hc2 + hs1 * hs2  # of the shank, q1 − q2
        es1, ec1 = sincos(qe1)
        es2, ec2 = sincos(qe2)
        es12, ec12 = es1 * ec2 - ec1 * es2, ec1 * ec2 + es1 * es2

        # --- straps: force on the exoskeleton's cuffs, from the wearer's -----------------------
        l1, r1, r2 = p[L1 * L + i], p[S_R1 * L + i], p[S_R2 * L + i]
        (htx, hty, htvx, htvy, htj1x, htj1y,
         hsx, hsy, hsvx, hsvy, hsj1x, hsj1y, hsj2x, hsj2y) = _cuff_terms(
            hs1, hc1, hs12, hc12, vh1, vh2, l1, r1, r2)
        (etx, ety, etvx, etvy, etj1x, etj1y,
         esx, esy, esvx, esvy, esj1x, esj1y, esj2x, esj2y) = _cuff_terms(
            es1, ec1, es12, ec12, ve1, ve2, l1, r1, r2)
        k1, k2, d1, d2 = p[S_K1 * L + i], p[S_K2 * L + i], p[S_D1 * L + i], p[S_D2 * L + i]
        ftx = k1 * (htx - etx) + d1 * (htvx - etvx)
        fty = k1 * (hty - ety) + d1 * (htvy - etvy)
        fsx = k2 * (hsx - esx) + d2 * (hsvx - esvx)
        fsy = k2 * (hsy - esy) + d2 * (hsvy - esvy)
        # T_int = −Σ J_eᵀ F (load on the exoskeleton); the wearer feels −Σ J_hᵀ F
        tint1 = -(etj1x * ftx + etj1y * fty + esj1x * fsx + esj1y * fsy)
        tint2 = -(esj2x * fsx + esj2y * fsy)
        th1 = -(htj1x * ftx + htj1y * fty + hsj1x * fsx + hsj1y * fsy)
        th2 = -(hsj2x * fsx + hsj2y * fsy)

        # --- wearer ----------------------------------------------------------------------------
        hm11, hm12, hm22, hc11, hc12_, hc21, hc22, hg1, hg2 = _leg_terms(
            p[H_A * L + i], p[H_B * L + i], p[H_D * L + i], p[H_E * L + i], p[H_G1 * L + i],
            p[H_G2 * L + i], hs1, hs2, hc2, hs12, vh1, vh2)
        tau_h1 = (ref[R_FF * L + i] + p[KH1 * L + i] * (ref[R_QI * L + i] - qh1)
                  + p[BH1 * L + i] * (ref[R_VI * L + i] - vh1))
        tau_h2 = (ref[(R_FF + 1) * L + i] + p[KH2 * L + i] * (ref[(R_QI + 1) * L + i] - qh2)
                  + p[BH2 * L + i] * (ref[(R_VI + 1) * L + i] - vh2))
        ah1, ah2 = _solve2(
            hm11, hm12, hm22,
            tau_h1 + th1 - hc11 * vh1 - hc12_ * vh2 - hg1,
            tau_h2 + th2 - hc21 * vh1 - hc22 * vh2 - hg2,
        )

        # --- exoskeleton and its inner position loop -------------------------------------------
        em11, em12, em22, ec11, ec12_, ec21, ec22, eg1, eg2 = _leg_terms(
            p[E_A * L + i], p[E_B * L + i], p[E_D * L + i], p[E_E * L + i], p[E_G1 * L + i],
            p[E_G2 * L + i], es1, es2, ec2, es12, ve1, ve2)
        ad1, ad2 = ref[R_AD * L + i], ref[(R_AD + 1) * L + i]
        cmd1 = (p[KP1 * L + i] * (qr1 - qe1) + p[KV1 * L + i] * (vr1 - ve1)
                + em11 * ad1 + em12 * ad2 + ec11 * vr1 + ec12_ * vr2 + eg1)
        cmd2 = (p[KP2 * L + i] * (qr2 - qe2) + p[KV2 * L + i] * (vr2 - ve2)
                + em12 * ad1 + em22 * ad2 + ec21 * vr1 + ec22 * vr2 + eg2)
        cmd1 = min(max(cmd1, -p[TAU1 * L + i]), p[TAU1 * L + i])
        cmd2 = min(max(cmd2, -p[TAU2 * L + i]), p[TAU2 * L + i])
        ta1, ta2 = x[X_TA * L + i], x[(X_TA + 1) * L + i]
        ae1, ae2 = _solve2(
            em11, em12, em22,
            ta1 - tint1 - ec11 * ve1 - ec12_ * ve2 - eg1 - p[E_B1 * L + i] * ve1,
            ta2 - tint2 - ec21 * ve1 - ec22 * ve2 - eg2 - p[E_B2 * L + i] * ve2,
        )

        # --- admittance filter (eq 2-4) on the filtered sensor torque, ΔT_f = −T_f -------------
        tf1, tf2 = x[X_TF * L + i], x[(X_TF + 1) * L + i]
        dv1, dv2 = x[X_DV * L + i], x[(X_DV + 1) * L + i]
        dda1 = dda2 = 0.0
        if active:
            dda1 = admittance_acceleration(
                -tf1, x[X_DQ * L + i], dv1, p[P_ADM * L + i], p[(P_ADM + 1) * L + i],
                p[(P_ADM + 2) * L + i])
            dda2 = admittance_acceleration(
                -tf2, x[(X_DQ + 1) * L + i], dv2, p[(P_ADM + 3) * L + i],
                p[(P_ADM + 4) * L + i], p[(P_ADM + 5) * L + i])

        dx[X_QH * L + i] = vh1
        dx[(X_QH + 1) * L + i] = vh2
        dx[X_VH * L + i] = ah1
        dx[(X_VH + 1) * L + i] = ah2
        dx[X_QE * L + i] = ve1
        dx[(X_QE + 1) * L + i] = ve2
        dx[X_VE * L + i] = ae1
        dx[(X_VE + 1) * L + i] = ae2
        dx[X_DQ * L + i] = dv1
        dx[(X_DQ + 1) * L + i] = dv2
        dx[X_DV * L + i] = dda1
        dx[(X_DV + 1) * L + i] = dda2
        dx[X_TF * L + i] = p[W_SENS * L + i] * (tint1 - tf1)
        dx[(X_TF + 1) * L + i] = p[W_SENS * L + i] * (tint2 - tf2)
        dx[X_TA * L + i] = p[W_ACT * L + i] * (cmd1 - ta1)
        dx[(X_TA + 1) * L + i] = p[W_ACT * L + i] * (cmd2 - ta2)
        e1, e2 = ref[R_QD * L + i] - qe1, ref[(R_QD + 1) * L + i] - qe2
        dx[X_COST * L + i] = (p[RHO_E * L + i] * (abs(e1) + abs(e2))
                              + p[RHO_T * L + i] * (abs(tint1) + abs(tint2)))

        dx[(D_OUT + O_TINT) * L + i] = tint1
        dx[(D_OUT + O_TINT + 1) * L + i] = tint2
        dx[(D_OUT + O_ERR) * L + i] = e1
        dx[(D_OUT + O_ERR + 1) * L + i] = e2
        dx[(D_OUT + O_INNER) * L + i] = qr1 - qe1
        dx[(D_OUT + O_INNER + 1) * L + i] = qr2 - qe2
        dx[(D_OUT + O_QR) * L + i] = qr1
        dx[(D_OUT + O_QR + 1) * L + i] = qr2
        dx[(D_OUT + O_CMD) * L + i] = cmd1
        dx[(D_OUT + O_CMD + 1) * L + i] = cmd2


@njit(cache=True, error_model="numpy")
def _sample_lanes(x, dx, p, acc, n):
    """Add the state at the start of the step (its derivative dx, with the outputs) of lanes
    0..n−1 to their metrics ``acc`` (field-major). The lanes are the inner loop (LLVM vectorises
    only innermost loops: with the joints inside, this ran scalar)."""
    L = LANES
    for j in range(2):
        for i in range(n):
            dt = p[DT * L + i]
            window = dt / p[RATE_WIN * L + i]
            rho_e, rho_t = p[RHO_E * L + i], p[RHO_T * L + i]
            rate = dx[(X_TF + j) * L + i]  # the sensor's filtered torque rate (N·m/s)
            ms = acc[(M_RATE + j) * L + i]
            ms += window * (rate * rate - ms)
            acc[(M_RATE + j) * L + i] = ms
            acc[(M_MAX_RATE + j) * L + i] = max(acc[(M_MAX_RATE + j) * L + i], ms)
            cmd = dx[(D_OUT + O_CMD + j) * L + i]  # (clipped to ±limit, so equal when saturated)
            saturated = 1.0 if abs(cmd) >= p[(TAU1 + j) * L + i] else 0.0
            share = acc[(M_SAT + j) * L + i]
            acc[(M_SAT + j) * L + i] = share + window * (saturated - share)
            tint = dx[(D_OUT + O_TINT + j) * L + i]
            err = dx[(D_OUT + O_ERR + j) * L + i]
            inner = dx[(D_OUT + O_INNER + j) * L + i]
            tau = x[(X_TA + j) * L + i]
            acc[(M_SQ_T + j) * L + i] += tint * tint * dt
            acc[(M_SQ_E + j) * L + i] += err * err * dt
            acc[(M_SQ_INNER + j) * L + i] += inner * inner * dt
            acc[(M_SQ_TAU + j) * L + i] += tau * tau * dt
            acc[(M_MAX_ABS_T + j) * L + i] = max(acc[(M_MAX_ABS_T + j) * L + i], abs(tint))
            acc[(M_MIN_T + j) * L + i] = min(acc[(M_MIN_T + j) * L + i], tint)
            acc[(M_MAX_T + j) * L + i] = max(acc[(M_MAX_T + j) * L + i], tint)
            acc[(M_MAX_ABS_E + j) * L + i] = max(acc[(M_MAX_ABS_E + j) * L + i], abs(err))
            acc[(M_J_ERR + j) * L + i] += rho_e * abs(err) * dt
            acc[(M_J_TRQ + j) * L + i] += rho_t * abs(tint) * dt


@njit(cache=True, error_model="numpy")
def _axpy_lanes(out, x, h, dt, k, n):
    """out = x + h · dt · k over the state of lanes 0..n−1: whole rows when the block is at
    least half full (one long loop vectorises best; the lanes beyond n hold stale values that
    nothing reads), lane by lane when it holds a few."""
    if 2 * n >= LANES:
        for j in range(N_STATE * LANES):
            out[j] = x[j] + h * dt[j] * k[j]
    else:  # (lanes outside: the inner loop has a fixed count and unrolls)
        for i in range(n):
            for f in range(N_STATE):
                j = f * LANES + i
                out[j] = x[j] + h * dt[j] * k[j]


@njit(cache=True, error_model="numpy")
def _rk4_lanes(x, dt, ref_mid, ref_end, p, active, k1, k2, k3, k4, xt, n):
    """Complete the classical RK4 step of lanes 0..n−1 whose first stage ``k1`` = f(t, x) is
    already evaluated; ``ref_mid``, ``ref_end`` hold the reference at t + dt/2 and t + dt, and
    ``dt`` (N_STATE·LANES) each lane's step, repeated along its state. Updates ``x`` in place."""
    _axpy_lanes(xt, x, 0.5, dt, k1, n)
    derivative_lanes(xt, p, ref_mid, active, k2, n)
    _axpy_lanes(xt, x, 0.5, dt, k2, n)
    derivative_lanes(xt, p, ref_mid, active, k3, n)
    _axpy_lanes(xt, x, 1.0, dt, k3, n)
    derivative_lanes(xt, p, ref_end, active, k4, n)
    if 2 * n >= LANES:
        for j in range(N_STATE * LANES):
            x[j] += dt[j] / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    else:
        for i in range(n):
            for f in range(N_STATE):
                j = f * LANES + i
                x[j] += dt[j] / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True, error_model="numpy")
def _unstable_lanes(x, p, acc, n, failed):
    """The safety supervisor, for lanes 0..n−1 into ``failed``: a non-finite state, a joint
    beyond its angle or speed limit, sustained chatter (windowed RMS of the sensed torque rate
    above its limit) or an actuator saturated for too much of the same window. Branch-free, so
    that it vectorises."""
    L = LANES
    for i in range(n):
        rate_max2 = p[RATE_MAX * L + i] * p[RATE_MAX * L + i]
        bad = (acc[M_RATE * L + i] > rate_max2) | (acc[(M_RATE + 1) * L + i] > rate_max2)
        sat_max = p[SAT_MAX * L + i]
        bad |= (acc[M_SAT * L + i] > sat_max) | (acc[(M_SAT + 1) * L + i] > sat_max)
        zero = 0.0  # stays 0 unless a state variable is inf or NaN (0 · inf is NaN)
        for f in range(N_STATE):
            zero += 0.0 * x[f * L + i]
        bad |= zero != 0.0
        vmax = p[VMAX * L + i]
        for j in range(2):
            lo, hi = p[(QMIN1 + j) * L + i], p[(QMAX1 + j) * L + i]
            qh, qe = x[(X_QH + j) * L + i], x[(X_QE + j) * L + i]
            bad |= (qh < lo) | (qh > hi) | (qe < lo) | (qe > hi)
            bad |= (abs(x[(X_VH + j) * L + i]) > vmax) | (abs(x[(X_VE + j) * L + i]) > vmax)
        failed[i] = bad


@njit(cache=True, error_model="numpy")
def _record(trace, k, dt, x, dx, ref):
    """Row k of the trace of lane 0 (a block of one episode), at the start of step k."""
    L = LANES
    row = trace[k]
    row[T_TIME] = k * dt
    for j in range(2):
        row[T_QD + j] = ref[(R_QD + j) * L]
        row[T_QR + j] = dx[(D_OUT + O_QR + j) * L]
        row[T_QE + j] = x[(X_QE + j) * L]
        row[T_QH + j] = x[(X_QH + j) * L]
        row[T_QI + j] = ref[(R_QI + j) * L]
        row[T_TINT + j] = dx[(D_OUT + O_TINT + j) * L]
        row[T_TAU + j] = x[(X_TA + j) * L]
        row[T_CMD + j] = dx[(D_OUT + O_CMD + j) * L]
        row[T_DQ + j] = x[(X_DQ + j) * L]
    row[T_J] = x[X_COST * L]


@njit(cache=True, inline="always")
def _gather_ref(out, flat, base, offset, n):
    """Lane i of ``out`` takes the reference row at ``flat[base[i] + offset:]``."""
    for i in range(n):
        b = base[i] + offset
        for f in range(N_REF):
            out[f * LANES + i] = flat[b + f]


# --- moving episodes in and out of a block -----------------------------------------------------
@njit(cache=True)
def _put(block, lane, values, n_fields):
    for f in range(n_fields):
        block[f * LANES + lane] = values[f]


@njit(cache=True)
def _gather(block, rows, index, n_fields, n):
    """Lane i of ``block`` takes the first ``n_fields`` values of ``rows[index[i]]``."""
    for f in range(n_fields):
        for i in range(n):
            block[f * LANES + i] = rows[index[i], f]


@njit(cache=True)
def _put_admittance(p, lane, adm):
    """The admittance (M_d, B_d, K_d per joint) into a lane's parameters, the mass inverted."""
    for j in range(6):
        p[(P_ADM + j) * LANES + lane] = 1.0 / adm[j] if j % 3 == 0 else adm[j]


@njit(cache=True)
def _get(block, lane, values, n_fields):
    for f in range(n_fields):
        values[f] = block[f * LANES + lane]


@njit(cache=True)
def _move_lane(block, src, dst, n_fields):
    for f in range(n_fields):
        block[f * LANES + dst] = block[f * LANES + src]


#: Sizes of the parts of a block's workspace: state, dt along the state, lane parameters,
#: metrics, reference (3 time points), the four RK4 stages, the stage state.
_WORK_PARTS = (N_STATE, N_STATE, N_LANE_PARAMS, N_METRICS, 3 * N_REF, N_DX, N_DX, N_DX, N_DX,
               N_STATE)
WORK_SIZE = LANES * sum(_WORK_PARTS)
_WORK_ENDS = tuple(LANES * int(end) for end in np.cumsum(_WORK_PARTS))


def new_workspace(n_episodes: int = 1) -> np.ndarray:
    """Scratch memory for advancing ``n_episodes`` (:func:`advance`, :func:`advance_batch`): one
    row per block. Zeroed, so that lanes a block never filled hold harmless values."""
    return np.zeros(((n_episodes + LANES - 1) // LANES, WORK_SIZE))


@njit(cache=True)
def _check_workspace(work, n_episodes):
    if work.shape[1] != WORK_SIZE or work.shape[0] < (n_episodes + LANES - 1) // LANES:
        raise ValueError("work must be new_workspace(n) for at least the n episodes advanced")


@njit(cache=True)
def _block_views(work):
    """The parts of a block workspace, in the order of _WORK_PARTS."""
    o = _WORK_ENDS
    return (work[:o[0]], work[o[0]:o[1]], work[o[1]:o[2]], work[o[2]:o[3]], work[o[3]:o[4]],
            work[o[4]:o[5]], work[o[5]:o[6]], work[o[6]:o[7]], work[o[7]:o[8]], work[o[8]:o[9]])


@njit(cache=True, error_model="numpy")
def _advance_block(episodes, x, k, status, n_sub, adm, sp, tables, scen, active, acc, trace,
                   work):
    """Advance the running episodes ``episodes`` (at most LANES of them; scenario ``scen[e]``)
    by up to ``n_sub`` RK4 steps each, as the lanes of one block, in ``work`` (a row of
    :func:`new_workspace`). ``trace`` (if it has rows) records the only episode's time
    series. Arrays are updated in place.

    A lane leaves the block when its episode fails, reaches its horizon or has done its
    ``n_sub`` steps: its results go back to the episode arrays and the last lane takes its
    place, so the block stays dense."""
    L = LANES
    # the block: views of the workspace
    bx, bdt, bp, bacc, bref, k1, k2, k3, k4, xt = _block_views(work)
    ref_start, ref_mid, ref_end = (
        bref[:N_REF * L], bref[N_REF * L:2 * N_REF * L], bref[2 * N_REF * L:])
    lane_ep = np.empty(L, np.int64)  # episode of each lane
    lane_k = np.empty(L, np.int64)  # its step
    lane_stop = np.empty(L, np.int64)  # the step it stops at (n_sub on, or its horizon)
    failed = np.zeros(L, np.bool_)

    n = 0
    lane_scen = np.empty(L, np.int64)
    for e in episodes:
        horizon = int(sp[scen[e], N_STEPS])
        stop = min(k[e] + n_sub, horizon)
        if stop <= k[e]:  # nothing to do (n_sub ≤ 0, or already at the horizon)
            if k[e] >= horizon:
                status[e] = FINISHED
            continue
        lane_ep[n] = e
        lane_scen[n] = scen[e]
        lane_k[n] = k[e]
        lane_stop[n] = stop
        n += 1
    # field by field, so that the writes into the block are contiguous
    _gather(bx, x, lane_ep, N_STATE, n)
    _gather(bp, sp, lane_scen, COEF, n)
    _gather(bacc, acc, lane_ep, N_METRICS, n)
    for i in range(n):
        _put_admittance(bp, i, adm[lane_ep[i]])
    for f in range(N_STATE):
        for i in range(n):
            bdt[f * L + i] = bp[DT * L + i]
    record = trace.shape[0] > 0
    flat = tables.reshape(-1)
    rows = tables.shape[1]
    base = np.empty(L, np.int64)
    for i in range(n):
        base[i] = (lane_scen[i] * rows + 2 * lane_k[i]) * N_REF
    _gather_ref(ref_start, flat, base, 0, n)
    while n > 0:
        # the reference at t + dt/2 and t + dt (the start is the last step's end)
        _gather_ref(ref_mid, flat, base, N_REF, n)
        _gather_ref(ref_end, flat, base, 2 * N_REF, n)
        derivative_lanes(bx, bp, ref_start, active, k1, n)
        _sample_lanes(bx, k1, bp, bacc, n)  # the metrics sample the start of the step
        if record:
            _record(trace, lane_k[0], bp[DT * L], bx, k1, ref_start)
        _rk4_lanes(bx, bdt, ref_mid, ref_end, bp, active, k1, k2, k3, k4, xt, n)
        _unstable_lanes(bx, bp, bacc, n, failed)
        leaving = False
        for i in range(n):  # the fitness so far: J (capped), or the penalty J_CAP · (2 − t/T)
            lane_k[i] += 1
            dt, cap = bp[DT * L + i], bp[J_CAP * L + i]
            t = lane_k[i] * dt
            penalty = cap * (2.0 - t / (bp[N_STEPS * L + i] * dt))  # (both: no branch)
            bacc[M_J * L + i] = penalty if failed[i] else min(bx[X_COST * L + i], cap)
            bacc[M_T_END * L + i] = t
            base[i] += 2 * N_REF
            leaving |= failed[i] | (lane_k[i] >= lane_stop[i])
        ref_start, ref_end = ref_end, ref_start  # the next step starts where this one ended
        if not leaving:
            continue
        for i in range(n - 1, -1, -1):  # from the top, so that a lane moved down is done
            if not (failed[i] or lane_k[i] >= lane_stop[i]):
                continue
            e = lane_ep[i]
            _get(bx, i, x[e], N_STATE)
            _get(bacc, i, acc[e], N_METRICS)
            k[e] = lane_k[i]
            if failed[i]:
                status[e] = FAILED
            elif lane_k[i] >= int(bp[N_STEPS * L + i]):
                status[e] = FINISHED
            last = n - 1
            if i != last:
                _move_lane(bx, last, i, N_STATE)
                _move_lane(bdt, last, i, N_STATE)
                _move_lane(bp, last, i, N_LANE_PARAMS)
                _move_lane(bacc, last, i, N_METRICS)
                for f in range(N_REF):
                    ref_start[f * L + i] = ref_start[f * L + last]
                lane_ep[i], lane_k[i], lane_stop[i] = lane_ep[last], lane_k[last], lane_stop[last]
                base[i] = base[last]
            n -= 1


@njit(cache=True)
def _gait(sp, c1, s1, omega, base):
    """Fourier gait of one joint (coefficients at sp[base:]) at the phase φ whose cos 2πφ and
    sin 2πφ are ``c1``, ``s1``, with dφ/dt = omega / 2π. Returns angle, velocity,
    acceleration. The harmonics come from the angle-addition recurrence."""
    q, v, a = sp[base], 0.0, 0.0
    ck, sk = c1, s1
    for k in range(1, N_HARM + 1):
        ak, bk = sp[base + k], sp[base + N_HARM + k]
        wk = k * omega
        q += ak * ck + bk * sk
        v += wk * (bk * ck - ak * sk)
        a -= wk * wk * (ak * ck + bk * sk)
        ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
    return q, v, a


@njit(cache=True)
def _prescribed_row(sp, t, row):
    """The prescribed gait's columns of the reference at time ``t`` into ``row``."""
    stride = sp[STRIDE]
    omega_d = 2.0 * math.pi / stride
    phase_d = t / stride
    c1, s1 = math.cos(2.0 * math.pi * phase_d), math.sin(2.0 * math.pi * phase_d)
    for joint in range(2):
        q, v, a = _gait(sp, c1, s1, omega_d, COEF + joint * N_COEF)
        row[R_QD + joint] = q
        row[R_VD + joint] = v
        row[R_AD + joint] = a


@njit(cache=True)
def _intended_row(sp, t, row):
    """The wearer's columns of the reference at time ``t`` into ``row``: the intended motion and
    the wearer's share of its inverse dynamics."""
    stride = sp[STRIDE]
    omega_i = 2.0 * math.pi / stride * sp[CADENCE]
    phase_i = t * sp[CADENCE] / stride + sp[PHASE]
    c1, s1 = math.cos(2.0 * math.pi * phase_i), math.sin(2.0 * math.pi * phase_i)
    qi1, vi1, ai1 = _gait(sp, c1, s1, omega_i, COEF)
    qi2, vi2, ai2 = _gait(sp, c1, s1, omega_i, COEF + N_COEF)
    # reshape the intended swing: amplitude about the mean, then offset
    a01, a02 = sp[COEF], sp[COEF + N_COEF]
    qi1 = a01 + sp[OFF1] + sp[AMP1] * (qi1 - a01)
    qi2 = a02 + sp[OFF2] + sp[AMP2] * (qi2 - a02)
    vi1, ai1 = sp[AMP1] * vi1, sp[AMP1] * ai1
    vi2, ai2 = sp[AMP2] * vi2, sp[AMP2] * ai2
    row[R_QI] = qi1
    row[R_QI + 1] = qi2
    row[R_VI] = vi1
    row[R_VI + 1] = vi2
    # the wearer's share of the inverse dynamics of the intended motion
    s1, c1 = sincos(qi1)
    s2, c2 = sincos(qi2)
    m11, m12, m22, c11, c12, c21, c22, g1, g2 = _leg_terms(
        sp[H_A], sp[H_B], sp[H_D], sp[H_E], sp[H_G1], sp[H_G2], s1, s2, c2,
        s1 * c2 - c1 * s2, vi1, vi2)
    effort = sp[EFFORT]
    row[R_FF] = effort * (m11 * ai1 + m12 * ai2 + c11 * vi1 + c12 * vi2 + g1)
    row[R_FF + 1] = effort * (m12 * ai1 + m22 * ai2 + c21 * vi1 + c22 * vi2 + g2)


@njit(cache=True)
def reference_table(sp, n_rows, table):
    """Fill ``table[:n_rows]`` with the reference at times t0 + j·dt/2 (j = 0..n_rows−1), t0 =
    ``sp[T_START]`` (the end of the warm-up walk; 0 for the warm-up's own table)."""
    half = 0.5 * sp[DT]
    t0 = sp[T_START]
    for j in range(n_rows):
        t = t0 + j * half
        _prescribed_row(sp, t, table[j])
        _intended_row(sp, t, table[j])


@njit(cache=True)
def intended_tables(sp, n_rows, tables):
    """The wearer's columns of :func:`reference_table` for every row i of ``sp`` (m, N_PARAMS)
    into ``tables[i]``, whose prescribed columns are left as they are: scenarios that differ
    in the wearer only share them."""
    for i in range(sp.shape[0]):
        half = 0.5 * sp[i, DT]
        t0 = sp[i, T_START]
        for j in range(n_rows):
            _intended_row(sp[i], t0 + j * half, tables[i, j])


@njit(cache=True, error_model="numpy")
def derivative(x, adm, sp, ref, active, dx, out):
    """dx/dt of one episode — state ``x``, admittance ``adm`` (6), packed parameters ``sp``,
    reference row ``ref`` — as a block of one lane. Writes ``dx`` and the outputs ``out``
    (T_int, e, inner error, q_r, τ_cmd)."""
    bx = np.empty(N_STATE * LANES)  # (only lane 0 is read or written)
    bp = np.empty(N_LANE_PARAMS * LANES)
    bref = np.empty(N_REF * LANES)
    bdx = np.empty(N_DX * LANES)
    _put(bx, 0, x, N_STATE)
    _put(bp, 0, sp, COEF)
    _put_admittance(bp, 0, adm)
    _put(bref, 0, ref, N_REF)
    derivative_lanes(bx, bp, bref, active, bdx, 1)
    _get(bdx, 0, dx, N_STATE)
    for f in range(N_OUT):
        out[f] = bdx[(D_OUT + f) * LANES]


@njit(cache=True)
def rest_state(sp, table, x):
    """Strapped in at rest on the gait at the table's first row: both legs at q_d with q̇_d,
    the straps unstretched, the actuators already holding the torque the loop would command,
    the sensor reading zero. The start of the warm-up walk (:func:`exo_env.model.pack`)."""
    x[:] = 0.0
    for j in range(2):
        x[X_QH + j] = table[0, R_QD + j]
        x[X_VH + j] = table[0, R_VD + j]
        x[X_QE + j] = table[0, R_QD + j]
        x[X_VE + j] = table[0, R_VD + j]
    dx = np.empty(N_STATE)
    out = np.empty(N_OUT)
    derivative(x, np.ones(6), sp, table[0], False, dx, out)
    x[X_TA] = out[O_CMD]
    x[X_TA + 1] = out[O_CMD + 1]


@njit(cache=True)
def initial_state(sp, table, x):
    """The state an episode starts from: where the scenario's passive warm-up walk ended
    (stored in ``sp`` at :data:`X_START` by :func:`exo_env.model.pack`; ``table`` starts at
    that time), the admittance at rest (Δq = Δq̇ = 0) and the running cost zero."""
    for f in range(N_STATE):
        x[f] = sp[X_START + f]


@njit(cache=True)
def reset_metrics(acc):
    acc[:] = 0.0
    for j in range(2):
        acc[M_MIN_T + j] = np.inf
        acc[M_MAX_T + j] = -np.inf


@njit(cache=True)
def advance(x, k, n_sub, adm, sp, table, active, acc, trace, work):
    """Integrate one episode from step ``k`` for up to ``n_sub`` RK4 steps (fewer at the horizon
    or on failure), as a block of one lane. ``acc`` collects the metrics, ``trace`` (if it has
    rows) the time series from row k on; ``work`` is scratch (:func:`new_workspace`). ``x`` and
    ``acc`` must be contiguous (they are viewed as a block of one). Returns (new k, status)."""
    _check_workspace(work, 1)
    ks = np.full(1, k, np.int64)
    status = np.full(1, RUNNING, np.int64)
    _advance_block(np.zeros(1, np.int64), x.reshape((1, N_STATE)), ks, status, n_sub,
                   adm.reshape((1, 6)), sp.reshape((1, N_PARAMS)),
                   table.reshape((1, table.shape[0], N_REF)), np.zeros(1, np.int64), active,
                   acc.reshape((1, N_METRICS)), trace, work[0])
    return ks[0], status[0]


@njit(cache=True, parallel=True)
def _advance_blocks(x, k, status, n_sub, adm, sp, tables, scen, active, acc, work):
    """:func:`advance_batch` of more than one block, the blocks spread over the threads."""
    _check_workspace(work, x.shape[0])
    n = x.shape[0]
    no_trace = np.empty((0, N_TRACE))
    for b in prange((n + LANES - 1) // LANES):
        _advance_range(b * LANES, min(n, (b + 1) * LANES), x, k, status, n_sub, adm, sp, tables,
                       scen, active, acc, no_trace, work[b])


@njit(cache=True)
def _advance_range(lo, hi, x, k, status, n_sub, adm, sp, tables, scen, active, acc, trace,
                   work):
    """Advance the running episodes among lo..hi−1 (one block)."""
    running = np.empty(hi - lo, np.int64)
    m = 0
    for e in range(lo, hi):
        if status[e] == RUNNING:
            running[m] = e
            m += 1
    if m > 0:
        _advance_block(running[:m], x, k, status, n_sub, adm, sp, tables, scen, active, acc,
                       trace, work)


def advance_batch(x, k, status, n_sub, adm, sp, tables, scen, active, acc, work):
    """Advance every running episode i (scenario ``scen[i]``) by up to ``n_sub`` steps: the
    episodes go, in index order, into blocks of LANES, and the blocks are spread over the
    threads (one block runs on this thread: no thread start-up). ``work`` is scratch
    (:func:`new_workspace` of as many episodes). Arrays are updated in place.

    The choice between the two kernels is made here, in Python, because a ``parallel=True``
    kernel must not be called from another cached one: the caller's cache entry can then lack
    numba's start-up of the threading layer, and a later process that loads it crashes
    (numba issue #8578; it happens when the caller is compiled in a process that loaded the
    parallel kernel from the cache, as two processes compiling at once do)."""
    if x.shape[0] <= LANES:
        _advance_one_block(x, k, status, n_sub, adm, sp, tables, scen, active, acc, work)
    else:
        _advance_blocks(x, k, status, n_sub, adm, sp, tables, scen, active, acc, work)


@njit(cache=True)
def _advance_one_block(x, k, status, n_sub, adm, sp, tables, scen, active, acc, work):
    """:func:`advance_batch` of at most one block, on this thread."""
    _check_workspace(work, x.shape[0])
    _advance_range(0, x.shape[0], x, k, status, n_sub, adm, sp, tables, scen, active, acc,
                   np.empty((0, N_TRACE)), work[0])


@njit(cache=True)
def _start(i, x, k, status, sp, tables, scen, acc):
    """Put episode i at the start of scenario ``scen[i]``."""
    s = scen[i]
    initial_state(sp[s], tables[s], x[i])
    reset_metrics(acc[i])
    k[i] = 0
    status[i] = RUNNING


@njit(cache=True)
def start_episodes(index, x, k, status, sp, tables, scen, acc):
    """Put every episode i in ``index`` at the start of scenario ``scen[i]``."""
    for i in index:
        _start(i, x, k, status, sp, tables, scen, acc)


@njit(cache=True)
def simulate_trace(adm, sp, table, active, trace, acc):
    """One whole episode with its time series recorded in ``trace`` (N_STEPS rows). Returns
    (steps done, status)."""
    x = np.empty(N_STATE)
    initial_state(sp, table, x)
    reset_metrics(acc)
    return advance(x, 0, int(sp[N_STEPS]), adm, sp, table, active, acc, trace,
                   np.zeros((1, WORK_SIZE)))


# --- environment steps (the kernels of exo_env.envs) ---------------------------------------------
#: rows of the step kernel's flags
F_TERMINATED, F_TRUNCATED, F_ENDED, F_STABLE = range(4)

# One compiled call per step instead of a dozen numpy ones: done with numpy, mapping the actions
# and assembling the observation took longer than the physics of a 64-episode step. They live
# here, not in envs.py, because numba's cache of a kernel is invalidated only by edits of the
# kernel's own file, not of the files whose kernels it calls.

@njit(cache=True)
def params_from_actions(a, log_lo, log_span, out):
    """out = exp(log lo + (a + 1)/2 · (log hi − log lo)) for actions ``a`` (m, d) already in
    [−1, 1]: the log-uniform map of :func:`exo_env.envs.action_to_params`."""
    m, d = a.shape
    for i in range(m):
        for j in range(d):
            out[i, j] = _param_of_action(a[i, j], log_lo[j], log_span[j])


@njit(cache=True, inline="always")
def _param_of_action(a, log_lo, log_span):
    """The one formula of the action → parameter map (the environments and action_to_params)."""
    return math.exp(log_lo + 0.5 * (a + 1.0) * log_span)


@njit(cache=True)
def first_bad_action(actions, status, lo, hi):
    """The first running episode in lo..hi−1 whose action (row of ``actions``) is not finite,
    or −1."""
    for i in range(lo, hi):
        if status[i] == RUNNING:
            for j in range(actions.shape[1]):
                if not math.isfinite(actions[i, j]):
                    return i
    return -1


@njit(cache=True)
def _set_actions_range(actions, status, log_lo, log_span, action, adm, lo, hi):
    """:func:`set_actions` for the episodes lo..hi−1, whose actions are known to be finite."""
    d = actions.shape[1]
    for i in range(lo, hi):
        if status[i] == RUNNING:
            for j in range(d):
                action[i, j] = min(max(actions[i, j], -1.0), 1.0)
        for j in range(d):
            adm[i, j] = _param_of_action(action[i, j], log_lo[j], log_span[j])
        for j in range(d, 6):  # d = 3: the same parameters at both joints (one exp each)
            adm[i, j] = adm[i, j - d]


@njit(cache=True)
def set_actions(actions, status, log_lo, log_span, action, adm):
    """Episode i, if running, takes ``actions[i]``, clipped to [−1, 1], into ``action[i]``;
    the others keep theirs. Then every episode's admittance ``adm[i]`` (hip M_d, B_d, K_d, then
    the knee's) follows from its action (the map of :func:`params_from_actions`). Returns the
    first running episode whose action is not finite, having changed nothing, or −1."""
    n = actions.shape[0]
    bad = first_bad_action(actions, status, 0, n)
    if bad < 0:
        _set_actions_range(actions, status, log_lo, log_span, action, adm, 0, n)
    return bad


@njit(cache=True)
def _box(v, high):
    """v clipped into [−high, high]; NaN becomes −high (as np.fmax, then np.fmin, do)."""
    if not v >= -high:
        return -high
    return min(v, high)


@njit(cache=True)
def _observe_range(x, k, slot, tables, phase_rate, action, high, obs, lo, hi):
    """:func:`observe` for the episodes lo..hi−1."""
    for i in range(lo, hi):
        xi, ref, o = x[i], tables[slot[i], 2 * k[i]], obs[i]
        for j in range(2):
            o[OBS_Q + j] = _box(xi[X_QE + j], high[OBS_Q + j])
            o[OBS_V + j] = _box(xi[X_VE + j], high[OBS_V + j])
            o[OBS_R + j] = _box(ref[R_QD + j] + xi[X_DQ + j], high[OBS_R + j])
            o[OBS_T + j] = _box(xi[X_TF + j], high[OBS_T + j])
        angle = 2.0 * math.pi * ((k[i] * phase_rate[i]) % 1.0)
        o[OBS_SIN] = _box(math.sin(angle), high[OBS_SIN])
        o[OBS_COS] = _box(math.cos(angle), high[OBS_COS])
        for j in range(action.shape[1]):
            o[OBS_P + j] = _box(action[i, j], high[OBS_P + j])


@njit(cache=True)
def observe(x, k, slot, tables, phase_rate, action, high, obs):
    """The observation of every episode i into ``obs[i]`` (float32), clipped into ±``high``:
    a failed run may end beyond the box, or non-finite."""
    _observe_range(x, k, slot, tables, phase_rate, action, high, obs, 0, x.shape[0])


@njit(cache=True)
def _step_range(lo, hi, actions, restart, rewards, obs, flags, log_lo, log_span, action, x, k,
                status, n_sub, adm, sp, tables, slot, acc, work, phase_rate, high, centre,
                no_trace):
    """:func:`step_kernel` of the episodes lo..hi−1 (at most LANES: one block, in ``work``, a
    row of the workspace; ``no_trace`` an empty trace). Returns how many of them ended."""
    _set_actions_range(actions, status, log_lo, log_span, action, adm, lo, hi)
    for i in range(lo, hi):
        rewards[i] = acc[i, M_J]
    _advance_range(lo, hi, x, k, status, n_sub, adm, sp, tables, slot, True, acc, no_trace,
                   work)
    n_ended = 0
    for i in range(lo, hi):
        rewards[i] -= acc[i, M_J]
        if restart[i]:
            _start(i, x, k, status, sp, tables, slot, acc)
            action[i, :] = 0.0
            adm[i, :] = centre
        failed, finished = status[i] == FAILED, status[i] == FINISHED
        flags[F_TERMINATED, i], flags[F_TRUNCATED, i] = failed, finished
        flags[F_ENDED, i], flags[F_STABLE, i] = failed or finished, not failed
        n_ended += failed or finished
    _observe_range(x, k, slot, tables, phase_rate, action, high, obs, lo, hi)
    return n_ended


@njit(cache=True, parallel=True)
def _step_blocks(actions, restart, rewards, obs, flags, log_lo, log_span, action, x, k, status,
                 n_sub, adm, sp, tables, slot, acc, work, phase_rate, high, centre):
    """:func:`step_kernel` of more than one block, the blocks spread over the threads (one
    parallel region: an array operation here would be a region of its own, numba parallelises
    it)."""
    n = x.shape[0]
    _check_workspace(work, n)
    bad = first_bad_action(actions, status, 0, n)
    if bad >= 0:
        return bad, 0
    no_trace = np.empty((0, N_TRACE))
    n_ended = 0
    for b in prange((n + LANES - 1) // LANES):
        n_ended += _step_range(b * LANES, min(n, (b + 1) * LANES), actions, restart, rewards,
                               obs, flags, log_lo, log_span, action, x, k, status, n_sub, adm,
                               sp, tables, slot, acc, work[b], phase_rate, high, centre,
                               no_trace)
    return -1, n_ended


@njit(cache=True)
def _step_one_block(actions, restart, rewards, obs, flags, log_lo, log_span, action, x, k, status,
                    n_sub, adm, sp, tables, slot, acc, work, phase_rate, high, centre):
    """:func:`step_kernel` of at most one block, on this thread."""
    n = x.shape[0]
    _check_workspace(work, n)
    bad = first_bad_action(actions, status, 0, n)
    if bad >= 0:
        return bad, 0
    return -1, _step_range(0, n, actions, restart, rewards, obs, flags, log_lo, log_span, action,
                           x, k, status, n_sub, adm, sp, tables, slot, acc, work[0], phase_rate,
                           high, centre, np.empty((0, N_TRACE)))


def step_kernel(n_episodes: int):
    """The compiled kernel of one control step of ``n_episodes`` episodes, chosen in Python for
    the reason :func:`advance_batch` gives. Called as ``kernel(actions, restart, rewards, obs,
    flags, log_lo, log_span, action, x, k, status, n_sub, adm, sp, tables, slot, acc, work,
    phase_rate, high, centre)``, it takes the actions (:func:`set_actions`), advances ``n_sub``
    integration steps (:func:`advance_batch`), writes each episode's reward −ΔJ (0 if it was not
    running) into ``rewards``, restarts the episodes flagged in ``restart`` (ended ones: they
    are not advanced; action 0, admittance ``centre``), then writes every observation
    (:func:`observe`) into ``obs`` and the rows of ``flags`` (:data:`F_TERMINATED`: failed,
    :data:`F_TRUNCATED`: at its horizon, :data:`F_ENDED`: either, :data:`F_STABLE`: not
    failed). All of it block by block, the blocks spread over the threads as in
    :func:`advance_batch`. Returns (the first running episode whose action is not finite, or
    −1 — then nothing changed; the number ended)."""
    return _step_one_block if n_episodes <= LANES else _step_blocks


@njit(cache=True)
def _metric_row(a, failed, row):
    """The metrics (METRIC_NAMES, in order) of one episode into ``row``, from its accumulators
    ``a`` and whether it ``failed``."""
    duration = max(a[M_T_END], 1e-12)
    for i in range(_VALUE_AT.shape[0]):
        row[_VALUE_AT[i]] = a[_VALUE_COL[i]]
    for i in range(_SUM_AT.shape[0]):
        row[_SUM_AT[i]] = a[_SUM_A[i]] + a[_SUM_B[i]]
    for i in range(_RMS_AT.shape[0]):
        row[_RMS_AT[i]] = math.sqrt(a[_RMS_COL[i]] / duration)
    for i in range(_ROOT_AT.shape[0]):
        row[_ROOT_AT[i]] = math.sqrt(a[_ROOT_COL[i]])
    row[_STABLE] = 0.0 if failed else 1.0


@njit(cache=True)
def metric_rows(acc, status, index, table):
    """Row r of ``table``: the metrics (METRIC_NAMES) of episode ``index[r]`` from its
    accumulators ``acc`` and ``status`` — one compiled call instead of a dozen numpy ones."""
    for r in range(index.shape[0]):
        _metric_row(acc[index[r]], status[index[r]] == FAILED, table[r])


@njit(cache=True)
def metric_columns(acc, status, mask, table):
    """Column i of ``table`` (METRIC_NAMES × episodes): the metrics of episode i where
    ``mask[i]``; the other columns are left as they are (the vector env's infos)."""
    for i in range(mask.shape[0]):
        if mask[i]:
            _metric_row(acc[i], status[i] == FAILED, table[:, i])
