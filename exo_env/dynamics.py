r"""The compiled core: human leg, exoskeleton, straps, admittance filter and inner loop.

Model (sagittal plane, hip fixed — the seed's §1, made physical with ``exo-model`` facts; every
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
T_int is the torque the wearer's load puts on the exoskeleton (the seed's sign); ΔT = −T_int is
the torque the wearer applies, so the admittance shifts the reference toward where the wearer
pushes. Passive training switches the admittance off (Δq ≡ 0, q_r = q_d).

Everything is written for numba: scalar arithmetic, no allocation in the hot path. The
prescribed gait and the wearer's intent (with its feed-forward torque) depend on time only, so
they are tabulated once per scenario at the half-steps that RK4 visits (:func:`reference_table`)
and read back, which saves most of the trigonometry. Kernels are compiled with ``cache=True``:
a fresh process loads them from ``__pycache__`` instead of compiling again.

The layout constants below index the packed parameter vector (:func:`exo_env.model.pack`), the
state and the metrics. They live in this file on purpose: numba freezes globals into its cache,
and the cache is invalidated only when this file changes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# --- packed scenario parameters -------------------------------------------------------------
# wearer: thigh mass, com, inertia; shank+foot mass, com, inertia; thigh and shank lengths
H_M1, H_C1, H_I1, H_M2, H_C2, H_I2, L1, L2 = range(0, 8)
# exoskeleton links (same), reflected rotor inertia, viscous friction per joint
E_M1, E_C1, E_I1, E_M2, E_C2, E_I2, E_JM1, E_JM2, E_B1, E_B2 = range(8, 18)
# straps: cuff distances (thigh from hip, shank from knee), stiffness, damping
S_R1, S_R2, S_K1, S_K2, S_D1, S_D2 = range(18, 24)
# inner loop gains, torque limits, actuator and sensor bandwidths (rad/s)
KP1, KP2, KV1, KV2, TAU1, TAU2, W_ACT, W_SENS = range(24, 32)
# wearer's intent
EFFORT, KH1, KH2, BH1, BH2, AMP1, AMP2, OFF1, OFF2, PHASE, CADENCE = range(32, 43)
# gait, integration, safety limits, fitness weights
STRIDE, DT, N_STEPS, G, QMIN1, QMIN2, QMAX1, QMAX2, VMAX, RATE_MAX, RATE_WIN = range(43, 54)
RHO_E, RHO_T, J_CAP = range(54, 57)
#: gait Fourier coefficients in radians: hip a0, a1..aK, b1..bK, then the knee's
COEF = 57
N_HARM = 4
N_COEF = 1 + 2 * N_HARM
N_PARAMS = COEF + 2 * N_COEF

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
M_MAX_RATE = 24  # its largest value so far, as an RMS (N·m/s)
N_METRICS = 26

# --- trace columns (one row per step, at its start) ---------------------------------------------
T_TIME, T_QD, T_QR, T_QE, T_QH, T_QI, T_TINT, T_TAU, T_CMD, T_DQ, T_J = (
    0, 1, 3, 5, 7, 9, 11, 13, 15, 17, 19)
N_TRACE = 20

# --- episode status -------------------------------------------------------------------------------
RUNNING, FINISHED, FAILED = 0, 1, 2


@njit(cache=True)
def leg_matrices(m1, c1, i1, m2, c2, i2, l1, j1, j2, g, q1, q2, v1, v2):
    """Lagrangian M (symmetric), C (Christoffel form) and G of a planar 2-link leg.

    With a = I1 + m1 c1² + m2 l1², b = m2 l1 c2, d = I2 + m2 c2² and the knee-flexion convention
    (shank angle q1 − q2):  M = [[a + 2b cos q2 + d + j1, −(b cos q2 + d)], [·, d + j2]],
    C = b sin q2 [[−q̇2, q̇2 − q̇1], [q̇1, 0]], G = g [(m1 c1 + m2 l1) sin q1 + m2 c2 sin(q1 − q2),
    −m2 c2 sin(q1 − q2)]. j1, j2 add a constant joint-space inertia (actuator rotors).
    Returns (M11, M12, M22, C11, C12, C21, C22, G1, G2).
    """
    a = i1 + m1 * c1 * c1 + m2 * l1 * l1
    b = m2 * l1 * c2
    d = i2 + m2 * c2 * c2
    cq2 = math.cos(q2)
    bs = b * math.sin(q2)
    s12 = math.sin(q1 - q2)
    m11 = a + 2.0 * b * cq2 + d + j1
    m12 = -(b * cq2 + d)
    m22 = d + j2
    g1 = g * ((m1 * c1 + m2 * l1) * math.sin(q1) + m2 * c2 * s12)
    g2 = -g * m2 * c2 * s12
    return m11, m12, m22, -bs * v2, bs * (v2 - v1), bs * v1, 0.0, g1, g2


@njit(cache=True)
def admittance_acceleration(delta_t, dq, dv, m_d, b_d, k_d):
    """The admittance law (eq 2–4): M_d Δq̈ + B_d Δq̇ + K_d Δq = ΔT, solved for Δq̈, so that
    Δq(s) = ΔT(s) / (M_d s² + B_d s + K_d)."""
    return (delta_t - b_d * dv - k_d * dq) / m_d


@njit(cache=True)
def _cuffs(q1, q2, v1, v2, l1, r1, r2):
    """Positions, velocities and Jacobians of the thigh cuff (r1 from the hip) and the shank
    cuff (r2 from the knee). Returns the thigh cuff's (x, y, ẋ, ẏ, Jx1, Jy1) — its Jacobian has
    no knee column — then the shank cuff's (x, y, ẋ, ẏ, Jx1, Jy1, Jx2, Jy2)."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 - q2), math.cos(q1 - q2)
    tjx, tjy = r1 * c1, r1 * s1
    sjx1, sjy1 = l1 * c1 + r2 * c12, l1 * s1 + r2 * s12
    sjx2, sjy2 = -r2 * c12, -r2 * s12
    return (
        r1 * s1, -r1 * c1, tjx * v1, tjy * v1, tjx, tjy,
        l1 * s1 + r2 * s12, -l1 * c1 - r2 * c12,
        sjx1 * v1 + sjx2 * v2, sjy1 * v1 + sjy2 * v2, sjx1, sjy1, sjx2, sjy2,
    )


@njit(cache=True)
def _solve2(m11, m12, m22, r1, r2):
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@njit(cache=True)
def derivative(x, adm, sp, ref, active, dx, out):
    """dx/dt of one episode at the reference row ``ref`` (its time point). Writes ``dx`` and the
    outputs ``out`` (T_int, e, inner error, q_r, τ_cmd)."""
    g = sp[G]
    # reference trajectory q_r = q_d + Δq
    qr1, qr2 = ref[R_QD] + x[X_DQ], ref[R_QD + 1] + x[X_DQ + 1]
    vr1, vr2 = ref[R_VD] + x[X_DV], ref[R_VD + 1] + x[X_DV + 1]

    # --- straps: force on the exoskeleton's cuffs, from the wearer's -------------------------
    qh1, qh2, vh1, vh2 = x[X_QH], x[X_QH + 1], x[X_VH], x[X_VH + 1]
    qe1, qe2, ve1, ve2 = x[X_QE], x[X_QE + 1], x[X_VE], x[X_VE + 1]
    l1, r1, r2 = sp[L1], sp[S_R1], sp[S_R2]
    (htx, hty, htvx, htvy, htj1x, htj1y,
     hsx, hsy, hsvx, hsvy, hsj1x, hsj1y, hsj2x, hsj2y) = _cuffs(qh1, qh2, vh1, vh2, l1, r1, r2)
    (etx, ety, etvx, etvy, etj1x, etj1y,
     esx, esy, esvx, esvy, esj1x, esj1y, esj2x, esj2y) = _cuffs(qe1, qe2, ve1, ve2, l1, r1, r2)
    ftx = sp[S_K1] * (htx - etx) + sp[S_D1] * (htvx - etvx)
    fty = sp[S_K1] * (hty - ety) + sp[S_D1] * (htvy - etvy)
    fsx = sp[S_K2] * (hsx - esx) + sp[S_D2] * (hsvx - esvx)
    fsy = sp[S_K2] * (hsy - esy) + sp[S_D2] * (hsvy - esvy)
    # T_int = −Σ J_eᵀ F (load on the exoskeleton); the wearer feels −Σ J_hᵀ F
    tint1 = -(etj1x * ftx + etj1y * fty + esj1x * fsx + esj1y * fsy)
    tint2 = -(esj2x * fsx + esj2y * fsy)
    th1 = -(htj1x * ftx + htj1y * fty + hsj1x * fsx + hsj1y * fsy)
    th2 = -(hsj2x * fsx + hsj2y * fsy)

    # --- wearer ------------------------------------------------------------------------------
    hm11, hm12, hm22, hc11, hc12, hc21, hc22, hg1, hg2 = leg_matrices(
        sp[H_M1], sp[H_C1], sp[H_I1], sp[H_M2], sp[H_C2], sp[H_I2], l1, 0.0, 0.0, g,
        qh1, qh2, vh1, vh2)
    tau_h1 = ref[R_FF] + sp[KH1] * (ref[R_QI] - qh1) + sp[BH1] * (ref[R_VI] - vh1)
    tau_h2 = ref[R_FF + 1] + sp[KH2] * (ref[R_QI + 1] - qh2) + sp[BH2] * (ref[R_VI + 1] - vh2)
    ah1, ah2 = _solve2(
        hm11, hm12, hm22,
        tau_h1 + th1 - hc11 * vh1 - hc12 * vh2 - hg1,
        tau_h2 + th2 - hc21 * vh1 - hc22 * vh2 - hg2,
    )

    # --- exoskeleton and its inner position loop -----------------------------------------------
    em11, em12, em22, ec11, ec12, ec21, ec22, eg1, eg2 = leg_matrices(
        sp[E_M1], sp[E_C1], sp[E_I1], sp[E_M2], sp[E_C2], sp[E_I2], l1, sp[E_JM1], sp[E_JM2], g,
        qe1, qe2, ve1, ve2)
    ad1, ad2 = ref[R_AD], ref[R_AD + 1]
    cmd1 = (sp[KP1] * (qr1 - qe1) + sp[KV1] * (vr1 - ve1)
            + em11 * ad1 + em12 * ad2 + ec11 * vr1 + ec12 * vr2 + eg1)
    cmd2 = (sp[KP2] * (qr2 - qe2) + sp[KV2] * (vr2 - ve2)
            + em12 * ad1 + em22 * ad2 + ec21 * vr1 + ec22 * vr2 + eg2)
    cmd1 = min(max(cmd1, -sp[TAU1]), sp[TAU1])
    cmd2 = min(max(cmd2, -sp[TAU2]), sp[TAU2])
    ta1, ta2 = x[X_TA], x[X_TA + 1]
    ae1, ae2 = _solve2(
        em11, em12, em22,
        ta1 - tint1 - ec11 * ve1 - ec12 * ve2 - eg1 - sp[E_B1] * ve1,
        ta2 - tint2 - ec21 * ve1 - ec22 * ve2 - eg2 - sp[E_B2] * ve2,
    )

    # --- admittance filter (eq 2-4) on the filtered sensor torque, ΔT_f = −T_f ----------------
    if active:
        dda1 = admittance_acceleration(-x[X_TF], x[X_DQ], x[X_DV], adm[0], adm[1], adm[2])
        dda2 = admittance_acceleration(
            -x[X_TF + 1], x[X_DQ + 1], x[X_DV + 1], adm[3], adm[4], adm[5])
    else:
        dda1 = 0.0
        dda2 = 0.0

    dx[X_QH] = vh1
    dx[X_QH + 1] = vh2
    dx[X_VH] = ah1
    dx[X_VH + 1] = ah2
    dx[X_QE] = ve1
    dx[X_QE + 1] = ve2
    dx[X_VE] = ae1
    dx[X_VE + 1] = ae2
    dx[X_DQ] = x[X_DV]
    dx[X_DQ + 1] = x[X_DV + 1]
    dx[X_DV] = dda1
    dx[X_DV + 1] = dda2
    dx[X_TF] = sp[W_SENS] * (tint1 - x[X_TF])
    dx[X_TF + 1] = sp[W_SENS] * (tint2 - x[X_TF + 1])
    dx[X_TA] = sp[W_ACT] * (cmd1 - ta1)
    dx[X_TA + 1] = sp[W_ACT] * (cmd2 - ta2)
    e1, e2 = ref[R_QD] - qe1, ref[R_QD + 1] - qe2
    dx[X_COST] = sp[RHO_E] * (abs(e1) + abs(e2)) + sp[RHO_T] * (abs(tint1) + abs(tint2))

    out[O_TINT] = tint1
    out[O_TINT + 1] = tint2
    out[O_ERR] = e1
    out[O_ERR + 1] = e2
    out[O_INNER] = qr1 - qe1
    out[O_INNER + 1] = qr2 - qe2
    out[O_QR] = qr1
    out[O_QR + 1] = qr2
    out[O_CMD] = cmd1
    out[O_CMD + 1] = cmd2


@njit(cache=True)
def _gait(sp, phase, omega, base):
    """Fourier gait of one joint (coefficients at sp[base:]), at ``phase`` (strides), with
    d(phase)/dt = omega / 2π. Returns angle, velocity, acceleration. The harmonics come from
    the angle-addition recurrence: one sin/cos pair per call."""
    c1, s1 = math.cos(2.0 * math.pi * phase), math.sin(2.0 * math.pi * phase)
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
def reference_table(sp, n_rows, table):
    """Fill ``table[:n_rows]`` with the reference at times j·dt/2 (j = 0..n_rows−1)."""
    half = 0.5 * sp[DT]
    stride = sp[STRIDE]
    omega_d = 2.0 * math.pi / stride
    omega_i = omega_d * sp[CADENCE]
    effort = sp[EFFORT]
    for j in range(n_rows):
        t = j * half
        row = table[j]
        phase_d = t / stride
        phase_i = t * sp[CADENCE] / stride + sp[PHASE]
        for joint in range(2):
            base = COEF + joint * N_COEF
            q, v, a = _gait(sp, phase_d, omega_d, base)
            row[R_QD + joint] = q
            row[R_VD + joint] = v
            row[R_AD + joint] = a
        qi1, vi1, ai1 = _gait(sp, phase_i, omega_i, COEF)
        qi2, vi2, ai2 = _gait(sp, phase_i, omega_i, COEF + N_COEF)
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
        m11, m12, m22, c11, c12, c21, c22, g1, g2 = leg_matrices(
            sp[H_M1], sp[H_C1], sp[H_I1], sp[H_M2], sp[H_C2], sp[H_I2], sp[L1], 0.0, 0.0, sp[G],
            qi1, qi2, vi1, vi2)
        row[R_FF] = effort * (m11 * ai1 + m12 * ai2 + c11 * vi1 + c12 * vi2 + g1)
        row[R_FF + 1] = effort * (m12 * ai1 + m22 * ai2 + c21 * vi1 + c22 * vi2 + g2)


@njit(cache=True)
def initial_state(sp, table, x):
    """Strapped in at rest on the gait: both legs at q_d(0) with q̇_d(0), the actuators already
    holding the torque the loop would command, the sensor reading zero."""
    x[:] = 0.0
    for j in range(2):
        x[X_QH + j] = table[0, R_QD + j]
        x[X_VH + j] = table[0, R_VD + j]
        x[X_QE + j] = table[0, R_QD + j]
        x[X_VE + j] = table[0, R_VD + j]
    dx = np.empty(N_STATE)
    out = np.empty(N_OUT)
    adm = np.ones(6)
    derivative(x, adm, sp, table[0], False, dx, out)
    x[X_TA] = out[O_CMD]
    x[X_TA + 1] = out[O_CMD + 1]


@njit(cache=True)
def reset_metrics(acc):
    acc[:] = 0.0
    for j in range(2):
        acc[M_MIN_T + j] = np.inf
        acc[M_MAX_T + j] = -np.inf


@njit(cache=True)
def _unstable(x, sp, acc):
    """The safety supervisor: non-finite state, a joint beyond its angle or speed limit, or
    sustained chatter (windowed RMS of the sensed torque rate above its limit)."""
    rate_max2 = sp[RATE_MAX] * sp[RATE_MAX]
    if acc[M_RATE] > rate_max2 or acc[M_RATE + 1] > rate_max2:
        return True
    for i in range(N_STATE):
        if not math.isfinite(x[i]):
            return True
    vmax = sp[VMAX]
    for j in range(2):
        lo, hi = sp[QMIN1 + j], sp[QMAX1 + j]
        if x[X_QH + j] < lo or x[X_QH + j] > hi or x[X_QE + j] < lo or x[X_QE + j] > hi:
            return True
        if abs(x[X_VH + j]) > vmax or abs(x[X_VE + j]) > vmax:
            return True
    return False


@njit(cache=True)
def advance(x, k, n_sub, adm, sp, table, active, acc, trace, work):
    """Integrate one episode from step ``k`` for up to ``n_sub`` RK4 steps (fewer at the horizon
    or on failure). ``acc`` collects the metrics, ``trace`` (if it has rows) the time series
    from row k on, ``work`` is scratch of shape (6, N_STATE). Returns (new k, status)."""
    dt = sp[DT]
    n_total = int(sp[N_STEPS])
    horizon = n_total * dt
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    out = work[5, :N_OUT]
    scratch = np.empty(N_OUT)
    record = trace.shape[0] > 0
    stop = min(k + n_sub, n_total)
    while k < stop:
        # RK4; the reference is tabulated at the half-steps it visits
        derivative(x, adm, sp, table[2 * k], active, k1, out)
        _sample(x, k1, out, k, dt, sp, table[2 * k], acc, trace, record)
        for i in range(N_STATE):
            xt[i] = x[i] + 0.5 * dt * k1[i]
        derivative(xt, adm, sp, table[2 * k + 1], active, k2, scratch)
        for i in range(N_STATE):
            xt[i] = x[i] + 0.5 * dt * k2[i]
        derivative(xt, adm, sp, table[2 * k + 1], active, k3, scratch)
        for i in range(N_STATE):
            xt[i] = x[i] + dt * k3[i]
        derivative(xt, adm, sp, table[2 * k + 2], active, k4, scratch)
        for i in range(N_STATE):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        k += 1
        if _unstable(x, sp, acc):
            t_fail = k * dt
            acc[M_J] = sp[J_CAP] * (2.0 - t_fail / horizon)
            acc[M_T_END] = t_fail
            return k, FAILED
        acc[M_J] = min(x[X_COST], sp[J_CAP])
        acc[M_T_END] = k * dt
    return k, (FINISHED if k >= n_total else RUNNING)


@njit(cache=True)
def _sample(x, dx, out, k, dt, sp, ref, acc, trace, record):
    """Add the state at the start of step k to the metrics (and the trace)."""
    window = dt / sp[RATE_WIN]
    for j in range(2):
        rate = dx[X_TF + j]  # the sensor's filtered torque rate (N·m/s)
        acc[M_RATE + j] += window * (rate * rate - acc[M_RATE + j])
        acc[M_MAX_RATE + j] = max(acc[M_MAX_RATE + j], math.sqrt(acc[M_RATE + j]))
        tint, err, inner, tau = out[O_TINT + j], out[O_ERR + j], out[O_INNER + j], x[X_TA + j]
        acc[M_SQ_T + j] += tint * tint * dt
        acc[M_SQ_E + j] += err * err * dt
        acc[M_SQ_INNER + j] += inner * inner * dt
        acc[M_SQ_TAU + j] += tau * tau * dt
        acc[M_MAX_ABS_T + j] = max(acc[M_MAX_ABS_T + j], abs(tint))
        acc[M_MIN_T + j] = min(acc[M_MIN_T + j], tint)
        acc[M_MAX_T + j] = max(acc[M_MAX_T + j], tint)
        acc[M_MAX_ABS_E + j] = max(acc[M_MAX_ABS_E + j], abs(err))
        acc[M_J_ERR + j] += sp[RHO_E] * abs(err) * dt
        acc[M_J_TRQ + j] += sp[RHO_T] * abs(tint) * dt
    if record:
        row = trace[k]
        row[T_TIME] = k * dt
        for j in range(2):
            row[T_QD + j] = ref[R_QD + j]
            row[T_QR + j] = out[O_QR + j]
            row[T_QE + j] = x[X_QE + j]
            row[T_QH + j] = x[X_QH + j]
            row[T_QI + j] = ref[R_QI + j]
            row[T_TINT + j] = out[O_TINT + j]
            row[T_TAU + j] = x[X_TA + j]
            row[T_CMD + j] = out[O_CMD + j]
            row[T_DQ + j] = x[X_DQ + j]
        row[T_J] = x[X_COST]


@njit(cache=True, parallel=True)
def advance_batch(x, k, status, n_sub, adm, sp, tables, scen, active, acc):
    """Advance every running episode i (scenario ``scen[i]``) by up to ``n_sub`` steps, in
    parallel over the batch. Arrays are updated in place."""
    no_trace = np.empty((0, N_TRACE))
    for i in prange(x.shape[0]):
        if status[i] == RUNNING:
            s = scen[i]
            work = np.empty((6, N_STATE))
            k[i], status[i] = advance(
                x[i], k[i], n_sub, adm[i], sp[s], tables[s], active, acc[i], no_trace, work)


@njit(cache=True, parallel=True)
def start_batch(x, k, status, sp, tables, scen, acc):
    """Put every episode i at the start of scenario ``scen[i]``."""
    for i in prange(x.shape[0]):
        s = scen[i]
        initial_state(sp[s], tables[s], x[i])
        reset_metrics(acc[i])
        k[i] = 0
        status[i] = RUNNING


@njit(cache=True)
def simulate_trace(adm, sp, table, active, trace, acc):
    """One whole episode with its time series recorded in ``trace`` (N_STEPS rows). Returns
    (steps done, status)."""
    x = np.empty(N_STATE)
    initial_state(sp, table, x)
    reset_metrics(acc)
    work = np.empty((6, N_STATE))
    return advance(x, 0, int(sp[N_STEPS]), adm, sp, table, active, acc, trace, work)
