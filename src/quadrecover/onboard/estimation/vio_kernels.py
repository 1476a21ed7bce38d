"""Compiled numeric core of the visual-inertial EKF (``vio.py``, whose docstring states the model).

The filter's laws, each written once, as numba kernels: the nominal IMU propagation of one
sample and of a range of buffered rows (re-propagation), the lazy covariance propagation, the
VO residual and Jacobian, the gated Kalman update and the injection of the error state.
``VisualInertialEkf`` keeps the bookkeeping (queue, gating decisions, counters, events) and
calls these on its arrays:

- ``rows`` (N, 20), the ring buffer of the nominal state, one IMU sample a row, columns ``ROW``;
- ``x`` (14,), the nominal quantities that are not per row: biases, scale, VO frame (``EST``);
- ``P`` (22, 22), the error-state covariance (slots ``IP`` … ``IPWV`` of ``vio``);
- ``c``, constants made once from the parameters (``CONST``); ``qpv``, the cached p-v block
  of the process noise (``QPV``).

Same numbers as the pure-Python filter they replace, bit for bit (the golden flights fly
through this filter): the scalar maths keeps its order of operations (numba without
fast-math does not reorder or fuse them); the matrix products and the inverse go to the same
BLAS/LAPACK routines as numpy's ``@`` and ``inv`` (numba's ``@`` and ``solve(S, I)``), with
operands laid out as numpy had them (a gemv reads a C- and an F-ordered matrix in another
order); and squares ``x ** 2`` of the old code, which CPython takes with ``pow`` (not always
``x * x`` to the last bit), are computed by the caller in Python and passed in.
``tests/onboard/test_vio_compiled.py`` replays streams recorded with the pure-Python filter.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...geometry import q_mul_k
from ...statevec import slot_view, slots
from ...vehicle import G
from ..control._quat import rotate

# The error state δx: where its blocks start (vio.IP … vio.IPWV are their slices) and its size.
ERR = slots(
    "vio error state",
    p=3,  # m, position
    v=3,  # m/s, velocity
    th=3,  # rad, attitude (local rotation vector)
    b_g=3,  # rad/s, gyro bias
    b_a=3,  # m/s², accelerometer bias
    lam=1,  # scale λ
    phi=3,  # rad, VO frame attitude
    p_wv=3,  # m, VO origin
)
E_P, E_V, E_TH, E_BG, E_BA, E_LAM, E_PHI, E_PWV, N_ERR = ERR

# A row of the ring buffer: the nominal state at the time of an IMU sample and that sample.
ROW = slots(
    "vio row",
    t=1,  # s, time of the IMU sample
    p_W=3,  # m, body position in W
    v_W=3,  # m/s, body velocity in W
    q_WB=4,  # [w, x, y, z], body attitude
    gyro=3,  # rad/s, raw (biased) gyro sample
    acc=3,  # m/s², raw (biased) specific force
    a_W=3,  # m/s², world acceleration R (ã − b_a) + g at t, the trapezoid's left end
)
R_T, R_P, R_V, R_Q, R_G, R_A, R_AW, R_SIZE = ROW

# The nominal quantities kept once, not per row.
EST = slots(
    "vio estimate",
    b_g=3,  # rad/s, gyro bias
    b_a=3,  # m/s², accelerometer bias
    scale=1,  # VO units per metre, λ
    q_WV=4,  # [w, x, y, z], VO frame in W
    p_WV=3,  # m, VO origin in W
)
X_BG, X_BA, X_LAM, X_QWV, X_PWV, X_SIZE = EST

# Constants of the parameters (made once by the filter).
CONST = slots(
    "vio constants",
    p_BS=3,  # m, sensor position in B
    q_BS=4,  # sensor rotation
    R_SB=(3, 3),  # rotation of q_BS, transposed
    skew_p_BS=(3, 3),  # [p_BS]×
    lever=1,  # 1 if p_BS is not zero
    rot_var=1,  # rad², VO rotation noise variance
    chi2_position=1,  # gate of a position-only VO measurement
    chi2_pose=1,  # gate of a pose VO measurement
    q_rate=N_ERR,  # diagonal process-noise rates (the scale's entry is passed per call)
    acc_var=1,  # (m/s²)²/Hz, white acceleration
    cov_steps=1,  # IMU samples merged into one covariance step
)
(
    C_PBS,
    C_QBS,
    C_RSB,
    C_SKEW,
    C_LEVER,
    C_ROT_VAR,
    C_CHI2_P,
    C_CHI2_POSE,
    C_QRATE,
    C_ACC_VAR,
    C_STEPS,
    C_SIZE,
) = CONST

# Cache of the p, v block of the white-acceleration noise, for the step length it was made for.
QPV = slots("vio q_pv cache", dt=1, q=(6, 6))
Q_DT, Q_Q, Q_SIZE = QPV


# ---------------------------------------------------------------------------------------
# Small float maths
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def q_mul_exp(qw, qx, qy, qz, rx, ry, rz):
    """Normalised q ⊗ Exp(r) for floats (r a rotation vector in the frame of q's right side)."""
    ang = math.sqrt(rx * rx + ry * ry + rz * rz)
    if ang < 1e-12:
        dw, s = 1.0, 0.5
    else:
        dw, s = math.cos(0.5 * ang), math.sin(0.5 * ang) / ang
    dx, dy, dz = rx * s, ry * s, rz * s
    nw = qw * dw - qx * dx - qy * dy - qz * dz
    nx = qw * dx + qx * dw + qy * dz - qz * dy
    ny = qw * dy - qx * dz + qy * dw + qz * dx
    nz = qw * dz + qx * dy - qy * dx + qz * dw
    n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return nw * n, nx * n, ny * n, nz * n


@njit(cache=True)
def rot_rows(w, x, y, z):
    """Rows of the rotation matrix of the unit quaternion [w, x, y, z], as float tuples."""
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


@njit(cache=True)
def _rot(w, x, y, z):
    """The same rotation matrix as a (3, 3) array (as ``geometry.q_to_rot``)."""
    (a, b, c), (d, e, f), (g, h, i) = rot_rows(w, x, y, z)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = a, b, c
    R[1, 0], R[1, 1], R[1, 2] = d, e, f
    R[2, 0], R[2, 1], R[2, 2] = g, h, i
    return R


@njit(cache=True)
def world_acc(w, x, y, z, ax, ay, az):
    """R(q) a + g for floats (specific force a in the body frame)."""
    rx, ry, rz = rotate((w, x, y, z), (ax, ay, az))
    return rx, ry, rz - G


# ---------------------------------------------------------------------------------------
# Nominal state
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def propagate_row(src, dst, t1, g1x, g1y, g1z, a1x, a1y, a1z, x):
    """One IMU step of the nominal state, trapezoidal in the measured rates and forces.

    Writes into the row ``dst`` the state at ``t1`` propagated from the row ``src`` with the
    raw sample (``g1`` rad/s, ``a1`` m/s²) at ``t1`` and the biases of ``x``."""
    dt = t1 - src[R_T]
    qw, qx, qy, qz = src[R_Q], src[R_Q + 1], src[R_Q + 2], src[R_Q + 3]
    vx, vy, vz = src[R_V], src[R_V + 1], src[R_V + 2]
    # (22) zeroth-order quaternion integration with the mean bias-corrected rate
    wx = (0.5 * (src[R_G] + g1x) - x[X_BG]) * dt
    wy = (0.5 * (src[R_G + 1] + g1y) - x[X_BG + 1]) * dt
    wz = (0.5 * (src[R_G + 2] + g1z) - x[X_BG + 2]) * dt
    nw, nx, ny, nz = q_mul_exp(qw, qx, qy, qz, wx, wy, wz)
    aw1x, aw1y, aw1z = world_acc(nw, nx, ny, nz, a1x - x[X_BA], a1y - x[X_BA + 1], a1z - x[X_BA + 2])
    # (1) ṗ = v, v̇ = R (ã − b_a) + g, trapezoidal
    nvx = vx + 0.5 * (src[R_AW] + aw1x) * dt
    nvy = vy + 0.5 * (src[R_AW + 1] + aw1y) * dt
    nvz = vz + 0.5 * (src[R_AW + 2] + aw1z) * dt
    dst[R_P] = src[R_P] + 0.5 * (vx + nvx) * dt
    dst[R_P + 1] = src[R_P + 1] + 0.5 * (vy + nvy) * dt
    dst[R_P + 2] = src[R_P + 2] + 0.5 * (vz + nvz) * dt
    dst[R_T] = t1
    dst[R_V], dst[R_V + 1], dst[R_V + 2] = nvx, nvy, nvz
    dst[R_Q], dst[R_Q + 1], dst[R_Q + 2], dst[R_Q + 3] = nw, nx, ny, nz
    dst[R_G], dst[R_G + 1], dst[R_G + 2] = g1x, g1y, g1z
    dst[R_A], dst[R_A + 1], dst[R_A + 2] = a1x, a1y, a1z
    dst[R_AW], dst[R_AW + 1], dst[R_AW + 2] = aw1x, aw1y, aw1z


@njit(cache=True)
def imu_step(rows, seq, t, gx, gy, gz, ax, ay, az, x):
    """Append the sample at ``t`` as row ``seq + 1`` (ring buffer of ``len(rows)``).

    Returns the time since row ``seq`` and whether the new position and velocity are finite."""
    N = rows.shape[0]
    src = rows[seq % N]
    gap = t - src[R_T]
    dst = rows[(seq + 1) % N]
    propagate_row(src, dst, t, gx, gy, gz, ax, ay, az, x)
    s = dst[R_P] + dst[R_P + 1] + dst[R_P + 2] + dst[R_V] + dst[R_V + 1] + dst[R_V + 2]
    return gap, math.isfinite(s)


@njit(cache=True)
def repropagate(rows, k_from, k_to, x):
    """Recompute rows k_from+1 .. k_to from row k_from with their samples and the biases of ``x``."""
    N = rows.shape[0]
    for k in range(k_from + 1, k_to + 1):
        dst = rows[k % N]
        propagate_row(
            rows[(k - 1) % N],
            dst,
            dst[R_T],
            dst[R_G],
            dst[R_G + 1],
            dst[R_G + 2],
            dst[R_A],
            dst[R_A + 1],
            dst[R_A + 2],
            x,
        )


@njit(cache=True)
def row_at(rows, seq, count, t):
    """Sequence number of the buffered row nearest ``t`` (clamped to the ``count`` rows up to ``seq``)."""
    N = rows.shape[0]
    k = seq
    oldest = seq - count + 1
    while k > oldest and rows[k % N, R_T] > t:
        k -= 1
    if k < seq and rows[(k + 1) % N, R_T] - t < t - rows[k % N, R_T]:
        k += 1
    return k


@njit(cache=True)
def inject(rows, k, x, dx):
    """Add the error-state estimate ``dx`` to the nominal state at row k and to ``x``."""
    row = rows[k % rows.shape[0]]
    th = (dx[E_TH], dx[E_TH + 1], dx[E_TH + 2])
    qw, qx, qy, qz = q_mul_exp(row[R_Q], row[R_Q + 1], row[R_Q + 2], row[R_Q + 3], th[0], th[1], th[2])
    for i in range(3):
        x[X_BG + i] = x[X_BG + i] + dx[E_BG + i]
        x[X_BA + i] = x[X_BA + i] + dx[E_BA + i]
    aw = world_acc(qw, qx, qy, qz, row[R_A] - x[X_BA], row[R_A + 1] - x[X_BA + 1], row[R_A + 2] - x[X_BA + 2])
    for i in range(3):
        row[R_P + i] = row[R_P + i] + dx[E_P + i]
        row[R_V + i] = row[R_V + i] + dx[E_V + i]
        row[R_AW + i] = aw[i]
    row[R_Q], row[R_Q + 1], row[R_Q + 2], row[R_Q + 3] = qw, qx, qy, qz
    x[X_LAM] += dx[E_LAM]
    phi = (dx[E_PHI], dx[E_PHI + 1], dx[E_PHI + 2])
    w, vx, vy, vz = q_mul_exp(x[X_QWV], x[X_QWV + 1], x[X_QWV + 2], x[X_QWV + 3], phi[0], phi[1], phi[2])
    x[X_QWV], x[X_QWV + 1], x[X_QWV + 2], x[X_QWV + 3] = w, vx, vy, vz
    for i in range(3):
        x[X_PWV + i] = x[X_PWV + i] + dx[E_PWV + i]


# ---------------------------------------------------------------------------------------
# Covariance
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def propagate_cov(rows, P, p_seq, k_to, x, c, qpv, scale_var):
    """Propagate P from row ``p_seq`` to row ``k_to`` in steps of ``covariance_steps`` samples.

    Only the rows of p, v, θ of the transition F differ from the identity (F = [A; 0 I]
    with A = [Φ Γ 0] on p, v, θ, b_g, b_a), so F P Fᵀ is assembled from A and blocks of P.
    ``scale_var`` is the scale's random-walk rate (σ_λ λ)², taken by the caller."""
    N = rows.shape[0]
    steps = int(c[C_STEPS])
    sa2 = c[C_ACC_VAR]
    bgx, bgy, bgz = x[X_BG], x[X_BG + 1], x[X_BG + 2]
    bax, bay, baz = x[X_BA], x[X_BA + 1], x[X_BA + 2]
    A = np.zeros((9, 15))
    k = p_seq
    while k < k_to:
        j = min(k + steps, k_to)
        dt = rows[j % N, R_T] - rows[k % N, R_T]
        # mean bias-corrected rate and force over the step; attitude at its middle
        gx = gy = gz = ax = ay = az = 0.0
        for i in range(k + 1, j + 1):
            ri = rows[i % N]
            gx += ri[R_G]
            gy += ri[R_G + 1]
            gz += ri[R_G + 2]
            ax += ri[R_A]
            ay += ri[R_A + 1]
            az += ri[R_A + 2]
        m = 1.0 / (j - k)
        wx, wy, wz = (gx * m - bgx) * dt, (gy * m - bgy) * dt, (gz * m - bgz) * dt
        ax, ay, az = ax * m - bax, ay * m - bay, az * m - baz
        mid = rows[((k + j) // 2) % N]
        R = rot_rows(mid[R_Q], mid[R_Q + 1], mid[R_Q + 2], mid[R_Q + 3])
        eq = q_mul_exp(1.0, 0.0, 0.0, 0.0, -wx, -wy, -wz)
        Th = rot_rows(eq[0], eq[1], eq[2], eq[3])  # Exp(−ω dt) = Exp(ω dt)ᵀ
        h2 = -0.5 * dt * dt
        g = -dt
        # error-state transition over dt: rows p, v, θ of F, columns p, v, θ, b_g, b_a
        for i in range(3):
            r = R[i]
            ra = (r[1] * az - r[2] * ay, r[2] * ax - r[0] * az, r[0] * ay - r[1] * ax)  # R [a]×
            A[i, i] = 1.0
            A[i, 3 + i] = dt
            A[3 + i, 3 + i] = 1.0
            for n in range(3):
                A[i, 6 + n] = h2 * ra[n]
                A[i, 12 + n] = h2 * r[n]
                A[3 + i, 6 + n] = g * ra[n]
                A[3 + i, 12 + n] = g * r[n]
                A[6 + i, 6 + n] = Th[i][n]
            A[6 + i, 9 + i] = g
        T = A @ np.ascontiguousarray(P[0:15, :])  # rows p, v, θ of F P
        for i in range(9):
            for n in range(9, N_ERR):
                P[i, n] = T[i, n]
                P[n, i] = T[i, n]
        TA = np.ascontiguousarray(T[:, 0:15]) @ A.T
        for i in range(9):
            for n in range(9):
                P[i, n] = TA[i, n]
        # discrete process noise: white acceleration on p, v (with the p-v cross term),
        # white rate on θ, random walks on the biases, scale and alignment
        for i in range(N_ERR):
            q = scale_var if i == E_LAM else c[C_QRATE + i]
            P[i, i] = P[i, i] + q * dt
        if abs(dt - qpv[Q_DT]) > 1e-9:  # p, v block of the white acceleration; dt rarely changes
            qpv[Q_DT] = dt
            blk = ((dt**3.0 / 3.0, dt * dt / 2.0), (dt * dt / 2.0, dt))  # ** 3.0: pow, as CPython's dt**3
            for a in range(2):
                for b in range(2):
                    for i in range(3):
                        for n in range(3):
                            qpv[Q_Q + (3 * a + i) * 6 + 3 * b + n] = sa2 * (
                                blk[a][b] * (1.0 if i == n else 0.0)
                            )
        for i in range(6):
            for n in range(6):
                P[i, n] = P[i, n] + qpv[Q_Q + i * 6 + n]
        k = j


# ---------------------------------------------------------------------------------------
# Measurement update
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def vision_rows(row, x, c, late, mx, my, mz, has_q, mqw, mqx, mqy, mqz, pos_var):
    """Residual, Jacobian (m, 22), noise variances and gate of a VO measurement at ``row``.

    The models of ``vio.vision_prediction`` (a test checks they agree):
    p_V = λ R_WVᵀ (p_W + R_WB p_BS − p_WV), q_VS = q_WV⁻¹ ⊗ q_WB ⊗ q_BS, residual of the
    rotation Log(q̂_VS⁻¹ ⊗ q̃_VS). ``pos_var`` is the position noise (λ σ_p)², in VO units."""
    L = x[X_LAM]
    qw, qx, qy, qz = row[R_Q], row[R_Q + 1], row[R_Q + 2], row[R_Q + 3]
    px, py, pz = row[R_P], row[R_P + 1], row[R_P + 2]
    if late > 0.0:  # measurement older than the covariance row: move p back by v·Δt
        px, py, pz = px - row[R_V] * late, py - row[R_V + 1] * late, pz - row[R_V + 2] * late
    vw, vx, vy, vz = x[X_QWV], x[X_QWV + 1], x[X_QWV + 2], x[X_QWV + 3]
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = rot_rows(vw, -vx, -vy, -vz)  # R_VW
    ux, uy, uz = px - x[X_PWV], py - x[X_PWV + 1], pz - x[X_PWV + 2]
    lever = c[C_LEVER] != 0.0
    if lever:
        lv = _rot(qw, qx, qy, qz) @ slot_view(c, C_PBS, 3)
        ux, uy, uz = ux + lv[0], uy + lv[1], uz + lv[2]
    w0 = c00 * ux + c01 * uy + c02 * uz
    w1 = c10 * ux + c11 * uy + c12 * uz
    w2 = c20 * ux + c21 * uy + c22 * uz
    m = 6 if has_q else 3
    H = np.zeros((m, N_ERR))
    Rv = np.empty(m)
    r = np.empty(m)
    R_VW = ((c00, c01, c02), (c10, c11, c12), (c20, c21, c22))
    for i in range(3):
        for n in range(3):
            H[i, E_P + n] = L * R_VW[i][n]
            H[i, E_PWV + n] = -L * R_VW[i][n]
    H[0, E_LAM], H[1, E_LAM], H[2, E_LAM] = w0, w1, w2
    H[0, E_PHI + 1], H[0, E_PHI + 2] = -L * w2, L * w1  # λ [w]×
    H[1, E_PHI], H[1, E_PHI + 2] = L * w2, -L * w0
    H[2, E_PHI], H[2, E_PHI + 1] = -L * w1, L * w0
    r[0], r[1], r[2] = mx - L * w0, my - L * w1, mz - L * w2
    Rv[0] = Rv[1] = Rv[2] = pos_var
    if has_q:
        # q̂_VS = q_WV⁻¹ ⊗ q_WB ⊗ q_BS; residual Log(q̂_VS⁻¹ ⊗ q̃_VS)
        q_hat = q_mul_k(
            q_mul_k((vw, -vx, -vy, -vz), (qw, qx, qy, qz)),
            (c[C_QBS], c[C_QBS + 1], c[C_QBS + 2], c[C_QBS + 3]),
        )
        n = 1.0 / math.sqrt(mqw * mqw + mqx * mqx + mqy * mqy + mqz * mqz)
        ew, ex, ey, ez = q_mul_k(
            (q_hat[0], -q_hat[1], -q_hat[2], -q_hat[3]), (mqw * n, mqx * n, mqy * n, mqz * n)
        )
        if ew < 0.0:  # the short way
            ew, ex, ey, ez = -ew, -ex, -ey, -ez
        nv = math.sqrt(ex * ex + ey * ey + ez * ez)
        f = 2.0 if nv < 1e-12 else 2.0 * math.atan2(nv, ew) / nv
        r[3], r[4], r[5] = f * ex, f * ey, f * ez
        D = rot_rows(q_hat[0], q_hat[1], q_hat[2], q_hat[3])  # R_VS; −R_SV = −R_VSᵀ
        for i in range(3):
            for n in range(3):
                H[3 + i, E_TH + n] = c[C_RSB + 3 * i + n]  # R_SB
                H[3 + i, E_PHI + n] = -D[n][i]
            Rv[3 + i] = c[C_ROT_VAR]
    if lever:
        A_VW = np.empty((3, 3))
        for i in range(3):
            for n in range(3):
                A_VW[i, n] = R_VW[i][n]
        Hth = -L * (A_VW @ _rot(qw, qx, qy, qz) @ slot_view(c, C_SKEW, (3, 3)))
        for i in range(3):
            for n in range(3):
                H[i, E_TH + n] = Hth[i, n]
    return r, H, Rv, c[C_CHI2_POSE] if has_q else c[C_CHI2_P]


@njit(cache=True)
def kalman_update(P, r, H, R, chi2):
    """Gated EKF update. Returns ``(accepted, d², δx, P⁺)`` (δx empty and P⁺ = P if rejected).

    d² = rᵀ S⁻¹ r with S = H P Hᵀ + R; the update is rejected (P unchanged) when
    d² > ``chi2`` or S is not invertible. P⁺ = P − K (P Hᵀ)ᵀ, symmetrised: with the optimal
    gain this equals the Joseph form (I − KH) P (I − KH)ᵀ + K R Kᵀ, at a third of the cost."""
    PHt = P @ H.T
    S = H @ PHt + R
    none = np.empty(0)
    if not np.all(np.isfinite(S)):  # numpy's inverse gives NaN here, and the gate rejects it
        return False, math.nan, none, P
    try:
        # numpy's inv is gesv on the identity; C order as numpy returns it (the gemv below)
        S_inv = np.ascontiguousarray(np.linalg.solve(S, np.eye(S.shape[0])))
    except Exception:  # singular
        return False, math.inf, none, P
    d2 = (r @ S_inv) @ r
    if not d2 <= chi2:  # also catches NaN
        return False, d2, none, P
    K = PHt @ S_inv
    dx = K @ r
    P_new = P - K @ PHt.T
    P_new = 0.5 * (P_new + P_new.T)
    return True, d2, dx, P_new


@njit(cache=True)
def innovation_d2(P, r, H, R):
    """d² = rᵀ S⁻¹ r of a measurement (S = H P Hᵀ + R), inf if S is singular, NaN if not finite."""
    S = H @ (P @ H.T) + R
    if not np.all(np.isfinite(S)):
        return math.nan
    try:
        return r @ np.linalg.solve(S, r)
    except Exception:  # singular
        return math.inf


@njit(cache=True)
def vision_update(rows, k, P, x, c, late, mx, my, mz, has_q, mqw, mqx, mqy, mqz, pos_var):
    """VO measurement alone at row k: rows, gate, update of P (in place) and injection.

    Returns ``(accepted, d², gate)``."""
    r, H, Rv, chi2 = vision_rows(
        rows[k % rows.shape[0]], x, c, late, mx, my, mz, has_q, mqw, mqx, mqy, mqz, pos_var
    )
    ok, d2, dx, P_new = kalman_update(P, r, H, np.diag(Rv), chi2)
    if ok:
        P[:, :] = P_new
        inject(rows, k, x, dx)
    return ok, d2, chi2


@njit(cache=True)
def _max(a, b, c):
    """max(a, b, c) as CPython takes it (the first of the largest; a NaN is never larger)."""
    m = a
    if b > m:
        m = b
    if c > m:
        m = c
    return m


@njit(cache=True)
def covariance_health(P):
    """The numbers the health check of the filter reads from P.

    Returns whether the diagonal sums to a finite number (a NaN or inf anywhere on it does
    not), the largest position and velocity variances, whether P_λλ > 0, and then the largest
    velocity variance given the scale (the Schur complement P_vv − P_vλ P_λv / P_λλ)."""
    tr = 0.0
    for i in range(N_ERR):
        tr += P[i, i]
    pos_var = _max(P[0, 0], P[1, 1], P[2, 2])
    vel_var = _max(P[3, 3], P[4, 4], P[5, 5])
    s = P[E_LAM, E_LAM]
    cond = math.nan
    if s > 0.0:
        cond = _max(
            P[3, 3] - P[3, E_LAM] * P[3, E_LAM] / s,
            P[4, 4] - P[4, E_LAM] * P[4, E_LAM] / s,
            P[5, 5] - P[5, E_LAM] * P[5, E_LAM] / s,
        )
    return math.isfinite(tr), pos_var, vel_var, s > 0.0, cond
