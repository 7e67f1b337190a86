"""Numeric kernels: the recursive loops of the pipeline, compiled with numba.

Each kernel is a small pure function of arrays (state in, state out, nothing mutated
outside its own outputs) so that a streaming caller can run it chunk by chunk, carrying
the returned state. ``kernel.py_func`` is the same code run by the Python interpreter;
tests compare the two.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_jit = njit(cache=True, nogil=True)
# madgwick_imu_bias learns only from samples whose |acc| is this close to 1 g
_BIAS_LEARN_MAX_DEV_G = 0.1


@_jit
def madgwick_imu(q0, gyro_rads, acc, dt_s, beta):
    """Madgwick's 6-DOF gradient-descent orientation filter, one update per sample.

    q0 (4,) the orientation before the first sample; gyro_rads (n, 3) rad/s; acc (n, 3)
    any unit (only its direction is used); dt_s (n,) time since the previous sample;
    beta the gain (rad/s). Returns (n, 4): the orientation after each sample.
    A sample with zero angular rate leaves q unchanged (as the `ahrs` reference does).
    """
    return madgwick_imu_varying(q0, gyro_rads, acc, dt_s, np.full(gyro_rads.shape[0], beta))


@_jit
def madgwick_imu_varying(q0, gyro_rads, acc, dt_s, beta):
    """madgwick_imu with a gain per sample: beta (n,) rad/s."""
    n = gyro_rads.shape[0]
    return madgwick_imu_bias(q0, np.zeros(3), gyro_rads, acc, dt_s, beta, np.zeros(n))[0]


@_jit
def madgwick_imu_bias(q0, bias0_rads, gyro_rads, acc, dt_s, beta, bias_gain):
    """madgwick_imu_varying that also learns the gyroscope bias where bias_gain (n,) > 0.

    The bias estimate integrates the tilt error (measured gravity direction x predicted
    one, body frame) with gain bias_gain (rad/s^2 per unit error) while |acc| is within
    _BIAS_LEARN_MAX_DEV_G of 1 (acc in g), and is subtracted from the rate; only the
    components that are horizontal at some time are observable. A
    streaming caller passes the returned bias (3,) back as bias0_rads. Returns
    ((n, 4) orientations, (3,) the bias after the last sample, rad/s).
    """
    n = gyro_rads.shape[0]
    out = np.empty((n, 4))
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    bx, by, bz = bias0_rads[0], bias0_rads[1], bias0_rads[2]
    for i in range(n):
        gx, gy, gz = gyro_rads[i, 0], gyro_rads[i, 1], gyro_rads[i, 2]
        if gx == 0.0 and gy == 0.0 and gz == 0.0:
            out[i, 0], out[i, 1], out[i, 2], out[i, 3] = qw, qx, qy, qz
            continue
        gx -= bx
        gy -= by
        gz -= bz
        # rate of change from the gyroscope: 0.5 q * (0, w)
        dw = 0.5 * (-qx * gx - qy * gy - qz * gz)
        dx = 0.5 * (qw * gx + qy * gz - qz * gy)
        dy = 0.5 * (qw * gy - qx * gz + qz * gx)
        dz = 0.5 * (qw * gz + qx * gy - qy * gx)
        dt = dt_s[i]
        ax, ay, az = acc[i, 0], acc[i, 1], acc[i, 2]
        a_norm = math.sqrt(ax * ax + ay * ay + az * az)
        if a_norm > 0.0:
            ax /= a_norm
            ay /= a_norm
            az /= a_norm
            q_norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            w, x, y, z = qw / q_norm, qx / q_norm, qy / q_norm, qz / q_norm
            # predicted gravity direction in the body frame
            vx = 2.0 * (x * z - w * y)
            vy = 2.0 * (w * x + y * z)
            vz = 2.0 * (0.5 - x * x - y * y)
            f0, f1, f2 = vx - ax, vy - ay, vz - az
            # an objective at rounding level has no meaningful gradient direction (the
            # normalised step would be noise of full size beta)
            if f0 * f0 + f1 * f1 + f2 * f2 > 1e-24:
                # gradient J^T f of the objective
                s0 = -2.0 * y * f0 + 2.0 * x * f1
                s1 = 2.0 * z * f0 + 2.0 * w * f1 - 4.0 * x * f2
                s2 = -2.0 * w * f0 + 2.0 * z * f1 - 4.0 * y * f2
                s3 = 2.0 * x * f0 + 2.0 * y * f1
                s_norm = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3)
                if s_norm > 0.0:
                    step = beta[i] / s_norm
                    dw -= step * s0
                    dx -= step * s1
                    dy -= step * s2
                    dz -= step * s3
            k = bias_gain[i] * dt
            # only while the hand is nearly unaccelerated: the tilt error is then the
            # gyro's, not the motion's (air drawing swings the reading by tens of degrees)
            if k > 0.0 and abs(a_norm - 1.0) < _BIAS_LEARN_MAX_DEV_G:
                # a rate bias tilts the estimate away from the measurement about this axis
                bx -= k * (ay * vz - az * vy)
                by -= k * (az * vx - ax * vz)
                bz -= k * (ax * vy - ay * vx)
        qw += dw * dt
        qx += dx * dt
        qy += dy * dt
        qz += dz * dt
        q_norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw /= q_norm
        qx /= q_norm
        qy /= q_norm
        qz /= q_norm
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = qw, qx, qy, qz
    bias = np.empty(3)
    bias[0], bias[1], bias[2] = bx, by, bz
    return out, bias


@_jit
def kalman_pva(x0, p0, pos_m, pos_var_m2, acc_mps2, acc_var, dt_s, q_sigma_acc):
    """The thesis' per-axis Kalman filter: state [p, v, a], measurements [p, a].

    F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]]; Q = q_sigma_acc^2 * G G^T with
    G = [dt^2/2, dt, 1]; H = [[1, 0, 0], [0, 0, 1]]; R = diag(pos_var_m2[k], acc_var).
    An infinite position variance means no position measurement at that sample.
    x0 (3,), p0 (3, 3) are the prior at the first sample (no prediction before it).
    Returns the filtered states (n, 3), their variances diag(P) (n, 3), and the final
    (x, P).
    """
    n = pos_m.shape[0]
    xs = np.empty((n, 3))
    vs = np.empty((n, 3))
    x = x0.copy()
    P = p0.copy()
    q2 = q_sigma_acc * q_sigma_acc
    for k in range(n):
        if k > 0:
            dt = dt_s[k]
            h = 0.5 * dt * dt
            # x = F x
            x0_ = x[0] + dt * x[1] + h * x[2]
            x1_ = x[1] + dt * x[2]
            x[0] = x0_
            x[1] = x1_
            # P = F P F^T + Q
            F = np.array([[1.0, dt, h], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
            G = np.array([h, dt, 1.0])
            P = F @ P @ F.T
            for i in range(3):
                for j in range(3):
                    P[i, j] += q2 * G[i] * G[j]
        rp = pos_var_m2[k]
        if math.isinf(rp):
            # acceleration only: scalar update on state 2
            s = P[2, 2] + acc_var
            innov = acc_mps2[k] - x[2]
            K = P[:, 2] / s
            x = x + K * innov
            P = P - np.outer(K, P[2, :])
        else:
            # joint update with z = [p, a]
            s00 = P[0, 0] + rp
            s01 = P[0, 2]
            s11 = P[2, 2] + acc_var
            det = s00 * s11 - s01 * s01
            i00 = s11 / det
            i01 = -s01 / det
            i11 = s00 / det
            e0 = pos_m[k] - x[0]
            e1 = acc_mps2[k] - x[2]
            K = np.empty((3, 2))
            for r in range(3):
                K[r, 0] = P[r, 0] * i00 + P[r, 2] * i01
                K[r, 1] = P[r, 0] * i01 + P[r, 2] * i11
            for r in range(3):
                x[r] += K[r, 0] * e0 + K[r, 1] * e1
            KH = np.zeros((3, 3))
            for r in range(3):
                KH[r, 0] = K[r, 0]
                KH[r, 2] = K[r, 1]
            P = (np.eye(3) - KH) @ P
        xs[k] = x
        vs[k, 0], vs[k, 1], vs[k, 2] = P[0, 0], P[1, 1], P[2, 2]
    return xs, vs, x, P


# --- the recommended filter: per axis [p, v, b], IMU acceleration as the input --------
# Symmetric 3x3 covariances are stored as 6 numbers: p00 p01 p02 p11 p12 p22.
#
# Two motion models share one transition F = [[1, f01, f02], [0, f11, f12], [0, 0, 1]]:
# with a usable IMU, its acceleration drives the state (f01 = dt, f02 = -dt^2/2, f11 = 1,
# f12 = -dt); without one (live mode before the first alignment, or a failed one) the
# velocity decays towards zero and the bias is left alone (f01 = dt, f02 = 0,
# f11 = exp(-dt / decay), f12 = 0): coasting at full speed through a Kinect gap is worse
# for handwriting than slowing down.

@_jit
def _transition(dt, imu_ok, decay_s):
    """(f01, f02, f11, f12) of the transition for a step of dt."""
    if imu_ok:
        return dt, -0.5 * dt * dt, 1.0, -dt
    return dt, 0.0, math.exp(-dt / decay_s), 0.0


@_jit
def _predict_cov(P, dt, f01, f02, f11, f12, q_acc2, q_vel2, q_bias2):
    """F P F^T + Q in place; Q from white acceleration (q_acc2) entering as
    g = [dt^2/2, dt, 0], plus velocity and bias random walks."""
    h = 0.5 * dt * dt
    a, b, c, d, e, f = P[0], P[1], P[2], P[3], P[4], P[5]
    r00 = a + f01 * b + f02 * c
    r01 = b + f01 * d + f02 * e
    r02 = c + f01 * e + f02 * f
    r11 = f11 * d + f12 * e
    r12 = f11 * e + f12 * f
    P[0] = r00 + f01 * r01 + f02 * r02 + q_acc2 * h * h
    P[1] = f11 * r01 + f12 * r02 + q_acc2 * h * dt
    P[2] = r02
    P[3] = f11 * r11 + f12 * r12 + q_acc2 * dt * dt + q_vel2 * dt
    P[4] = r12
    P[5] = f + q_bias2 * dt


@_jit
def _predict_state(p, v, b, dt, acc_from, acc_to, imu_ok, decay_s):
    """One step of the state: IMU-driven (mean acceleration over the step), or coasting."""
    if imu_ok:
        u = 0.5 * (acc_from + acc_to) - b
        return p + dt * v + 0.5 * dt * dt * u, v + dt * u
    return p + dt * v, v * math.exp(-dt / decay_s)


@_jit
def _sym_to_full(P, M):
    M[0, 0], M[0, 1], M[0, 2] = P[0], P[1], P[2]
    M[1, 0], M[1, 1], M[1, 2] = P[1], P[3], P[4]
    M[2, 0], M[2, 1], M[2, 2] = P[2], P[4], P[5]


@_jit
def _filter_span(x, P, k_from, k_to, t_s, acc_mps2, imu_ok, pos_m, pos_var_m2, lead_s,
                 sigma_acc, qv2, sigma_bias, gate, decay_s, xs, ps, offset, nis, inflation):
    """Run the forward filter over samples k_from..k_to-1, advancing x (3, 3) and
    P (3, 6) in place; the state after sample k goes to xs[k - offset], ps[k - offset]
    (so a caller can keep the whole session or only one block of it), or nowhere where
    xs has no rows (a pass that only checkpoints).

    The frame measured at sample k was taken lead_s[k] before it (frames fall between IMU
    samples): it is compared with the state carried back that far, p - lead v + lead^2 u / 2
    with u = acc - b (at 3 m/s a 10-ms slip alone is 3 cm)."""
    nu = np.empty(3)
    S = np.empty(3)
    PH = np.empty((3, 3))
    keep = xs.shape[0] > 0
    for k in range(k_from, k_to):
        if k > 0:
            dt = t_s[k] - t_s[k - 1]
            qa2 = sigma_acc[k] * sigma_acc[k]
            f01, f02, f11, f12 = _transition(dt, imu_ok[k], decay_s)
            for j in range(3):
                x[j, 0], x[j, 1] = _predict_state(x[j, 0], x[j, 1], x[j, 2], dt,
                                                  acc_mps2[k - 1, j], acc_mps2[k, j],
                                                  imu_ok[k], decay_s)
                _predict_cov(P[j], dt, f01, f02, f11, f12, qa2, qv2,
                             sigma_bias[k] * sigma_bias[k])
        d2 = 0.0
        m = 0
        # measurement row H = [1, h1, h2] on [p, v, b]; the known acceleration's part of
        # carrying the state back is taken off the measurement instead
        lead = lead_s[k]
        h1 = -lead
        h2 = -0.5 * lead * lead if imu_ok[k] else 0.0
        for j in range(3):
            r = pos_var_m2[k, j]
            if math.isfinite(r):
                PH[j, 0] = P[j, 0] + h1 * P[j, 1] + h2 * P[j, 2]
                PH[j, 1] = P[j, 1] + h1 * P[j, 3] + h2 * P[j, 4]
                PH[j, 2] = P[j, 2] + h1 * P[j, 4] + h2 * P[j, 5]
                z = pos_m[k, j] + h2 * acc_mps2[k, j]
                nu[j] = z - (x[j, 0] + h1 * x[j, 1] + h2 * x[j, 2])
                S[j] = PH[j, 0] + h1 * PH[j, 1] + h2 * PH[j, 2] + r
                d2 += nu[j] * nu[j] / S[j]
                m += 1
        if m > 0:
            nis[k] = d2
            scale = 1.0
            if d2 > gate * gate * m:
                scale = d2 / (gate * gate * m)
                inflation[k] = scale
            for j in range(3):
                r = pos_var_m2[k, j]
                if math.isfinite(r):
                    s = S[j] + r * (scale - 1.0)
                    g0, g1, g2 = PH[j, 0], PH[j, 1], PH[j, 2]
                    k0, k1, k2 = g0 / s, g1 / s, g2 / s
                    x[j, 0] += k0 * nu[j]
                    x[j, 1] += k1 * nu[j]
                    x[j, 2] += k2 * nu[j]
                    P[j, 0] -= k0 * g0
                    P[j, 1] -= k0 * g1
                    P[j, 2] -= k0 * g2
                    P[j, 3] -= k1 * g1
                    P[j, 4] -= k1 * g2
                    P[j, 5] -= k2 * g2
        if keep:
            xs[k - offset] = x
            ps[k - offset] = P


@_jit
def kalman_pvb_filter(x0, p0, t_s, acc_mps2, imu_ok, pos_m, pos_var_m2, lead_s, sigma_acc,
                      sigma_vel, sigma_bias, gate, decay_s):
    """Forward pass of the recommended filter, three axes at once.

    Per axis the state is position, velocity and accelerometer bias; the IMU's
    acceleration (Kinect frame) drives the prediction, the Kinect position corrects it.
    A measurement whose normalised innovation (over the three axes) exceeds ``gate``
    is down-weighted by inflating its variance until it sits on the gate (a jumping
    joint pulls the track only a little). x0 (3, 3) [axis, state], p0 (3, 6);
    sigma_acc (n,) the acceleration noise per sample (it grows with the motion: scale and
    alignment errors are proportional to the acceleration); sigma_bias (n,) the
    accelerometer bias's random walk per sample; imu_ok (n,) where the IMU
    drives the prediction (elsewhere the velocity decays with time constant decay_s).
    pos_m is read only where pos_var_m2 is finite; lead_s (n,) how long before its sample
    each frame was taken (see _filter_span).
    Returns x (n, 3, 3), P (n, 3, 6) (float32), the normalised innovation squared (n,)
    (NaN where there was no measurement), the variance inflation applied (n,) and the
    final covariance (3, 6) in full precision (to continue the filter from).
    """
    n = t_s.shape[0]
    xs = np.empty((n, 3, 3))
    # float32 storage halves the largest array of a long session; the running
    # covariance P itself stays float64
    ps = np.empty((n, 3, 6), dtype=np.float32)
    nis = np.full(n, np.nan)
    inflation = np.ones(n)
    x = x0.copy()
    P = p0.copy()
    _filter_span(x, P, 0, n, t_s, acc_mps2, imu_ok, pos_m, pos_var_m2, lead_s, sigma_acc,
                 sigma_vel * sigma_vel, sigma_bias, gate, decay_s, xs, ps, 0,
                 nis, inflation)
    return xs, ps, nis, inflation, P


@_jit
def kalman_pvb_innovations(x0, p0, t_s, acc_mps2, imu_ok, pos_m, pos_var_m2, lead_s,
                           sigma_acc, sigma_vel, sigma_bias, gate, decay_s):
    """kalman_pvb_filter's normalised innovation squared (n,) alone (NaN where there was no
    measurement): the same filter, keeping none of its states (a latency scan runs it once
    per candidate delay)."""
    n = t_s.shape[0]
    nis = np.full(n, np.nan)
    x = x0.copy()
    P = p0.copy()
    _filter_span(x, P, 0, n, t_s, acc_mps2, imu_ok, pos_m, pos_var_m2, lead_s, sigma_acc,
                 sigma_vel * sigma_vel, sigma_bias, gate, decay_s, np.empty((0, 3, 3)),
                 np.empty((0, 3, 6), dtype=np.float32), 0, nis, np.ones(n))
    return nis


@_jit
def _inverse_sym(P, out):
    """Inverse of a symmetric 3x3 matrix stored as 6 numbers, into a full 3x3 array."""
    a, b, c, d, e, f = P[0], P[1], P[2], P[3], P[4], P[5]
    c00 = d * f - e * e
    c01 = c * e - b * f
    c02 = b * e - c * d
    c11 = a * f - c * c
    c12 = b * c - a * e
    c22 = a * d - b * b
    det = a * c00 + b * c01 + c * c02
    out[0, 0], out[0, 1], out[0, 2] = c00 / det, c01 / det, c02 / det
    out[1, 0], out[1, 1], out[1, 2] = c01 / det, c11 / det, c12 / det
    out[2, 0], out[2, 1], out[2, 2] = c02 / det, c12 / det, c22 / det


@_jit
def _smooth_span(xs, ps, offset, k_from, k_to, t_s, acc_mps2, imu_ok, sigma_acc, qv2,
                 sigma_bias, decay_s, x_next, P_next, var):
    """Rauch-Tung-Striebel steps back from sample k_from down to k_to (inclusive).

    xs[k - offset], ps[k - offset] hold the filtered state (3, 3) and covariance (3, 6) of
    sample k; the smoothed state replaces the filtered one in place. x_next (3, 3) and
    P_next (3, 3, 3) carry the smoothed state and covariance of the sample after the
    span in, and of k_to out (the covariance's upper triangle: it is symmetric, and the
    lower one is neither read nor kept up to date); var[k] gets the smoothed position
    variances. The predicted covariances are recomputed rather than stored.
    """
    # local copies and scratch: arrays the compiler knows are private keep this loop fast
    xn = x_next.copy()
    Ps = P_next.copy()
    Pf = np.empty((3, 3))
    Pp_inv = np.empty((3, 3))
    A = np.empty((3, 3))
    C = np.empty((3, 3))
    D = np.empty((3, 3))
    E = np.empty((3, 3))
    pp = np.empty(6)
    for k in range(k_from, k_to - 1, -1):
        i = k - offset
        dt = t_s[k + 1] - t_s[k]
        qa2 = sigma_acc[k + 1] * sigma_acc[k + 1]
        f01, f02, f11, f12 = _transition(dt, imu_ok[k + 1], decay_s)
        for j in range(3):
            for m in range(6):
                pp[m] = ps[i, j, m]
            _predict_cov(pp, dt, f01, f02, f11, f12, qa2, qv2,
                         sigma_bias[k + 1] * sigma_bias[k + 1])
            _inverse_sym(pp, Pp_inv)
            _sym_to_full(ps[i, j], Pf)
            xp0, xp1 = _predict_state(xs[i, j, 0], xs[i, j, 1], xs[i, j, 2], dt,
                                      acc_mps2[k, j], acc_mps2[k + 1, j], imu_ok[k + 1],
                                      decay_s)
            xp2 = xs[i, j, 2]
            # C = Pf F^T Pp^-1; A = Pf F^T written out for F = [[1, f01, f02],
            # [0, f11, f12], [0, 0, 1]]: leaving out the terms with F's zeros and ones
            # changes no sum (at most a zero's sign) and A takes a sixth of the work
            for r in range(3):
                A[r, 0] = Pf[r, 0] + Pf[r, 1] * f01 + Pf[r, 2] * f02
                A[r, 1] = Pf[r, 1] * f11 + Pf[r, 2] * f12
                A[r, 2] = Pf[r, 2]
            for r in range(3):
                for c in range(3):
                    C[r, c] = A[r, 0] * Pp_inv[0, c] + A[r, 1] * Pp_inv[1, c] + \
                        A[r, 2] * Pp_inv[2, c]
            d0 = xn[j, 0] - xp0
            d1 = xn[j, 1] - xp1
            d2 = xn[j, 2] - xp2
            for r in range(3):
                xn[j, r] = xs[i, j, r] + C[r, 0] * d0 + C[r, 1] * d1 + C[r, 2] * d2
                xs[i, j, r] = xn[j, r]
            # Ps = Pf + C (Ps_next - Pp) C^T
            D[0, 0] = Ps[j, 0, 0] - pp[0]
            D[0, 1] = D[1, 0] = Ps[j, 0, 1] - pp[1]
            D[0, 2] = D[2, 0] = Ps[j, 0, 2] - pp[2]
            D[1, 1] = Ps[j, 1, 1] - pp[3]
            D[1, 2] = D[2, 1] = Ps[j, 1, 2] - pp[4]
            D[2, 2] = Ps[j, 2, 2] - pp[5]
            for r in range(3):
                for c in range(3):
                    E[r, c] = C[r, 0] * D[0, c] + C[r, 1] * D[1, c] + C[r, 2] * D[2, c]
            # the upper triangle only: the step before reads no other (D above)
            for r in range(3):
                for c in range(r, 3):
                    Ps[j, r, c] = Pf[r, c] + E[r, 0] * C[c, 0] + E[r, 1] * C[c, 1] + \
                        E[r, 2] * C[c, 2]
            var[k, j] = Ps[j, 0, 0]
    x_next[:, :] = xn
    P_next[:, :, :] = Ps


@_jit
def _smoothing_start(xs_last, ps_last, var_last):
    """At the session's last sample the smoothed estimate is the filtered one."""
    Ps = np.empty((3, 3, 3))
    for j in range(3):
        _sym_to_full(ps_last[j], Ps[j])
        var_last[j] = ps_last[j, 0]
    return xs_last.copy(), Ps


@_jit
def kalman_pvb_smooth(xs, ps, t_s, acc_mps2, imu_ok, sigma_acc, sigma_vel, sigma_bias,
                      decay_s, overwrite):
    """Rauch-Tung-Striebel backward pass over kalman_pvb_filter's stored output.

    Returns smoothed states (n, 3, 3) and position variances (n, 3); with ``overwrite``
    the smoothed states replace xs in place (a caller done with the filtered states saves
    a copy). kalman_pvb_fused_smoothed gives the same without storing the session.
    """
    n = xs.shape[0]
    out = xs if overwrite else xs.copy()
    var = np.empty((n, 3))
    xn, Ps = _smoothing_start(out[n - 1], ps[n - 1], var[n - 1])
    _smooth_span(out, ps, 0, n - 2, 0, t_s, acc_mps2, imu_ok, sigma_acc,
                 sigma_vel * sigma_vel, sigma_bias, decay_s, xn, Ps, var)
    return out, var


@_jit
def kalman_pvb_fused_smoothed(x0, p0, t_s, acc_mps2, imu_ok, pos_m, pos_var_m2, lead_s,
                              sigma_acc, sigma_vel, sigma_bias, gate, decay_s, block):
    """Filter and smooth a whole session without storing it: the memory-lean offline path.

    The forward pass keeps only the state at the start of every ``block`` samples; the
    backward pass re-runs the filter over one block at a time from its checkpoint (the
    filter is deterministic, so the states are the same) and smooths back through it.
    Costs one extra forward pass; holds O(block) instead of (n, 3, 9) numbers.
    Returns smoothed position (n, 3), its variance (n, 3), and as float32 diagnostics
    the smoothed accelerometer bias (n, 3), the normalised innovation squared (n,) and
    the variance inflation (n,).
    """
    n = t_s.shape[0]
    n_blocks = (n + block - 1) // block
    x_start = np.empty((n_blocks, 3, 3))
    p_start = np.empty((n_blocks, 3, 6))
    nis = np.full(n, np.nan, dtype=np.float32)
    inflation = np.ones(n, dtype=np.float32)
    xs = np.empty((block, 3, 3))
    ps = np.empty((block, 3, 6))
    qv2 = sigma_vel * sigma_vel
    x = x0.copy()
    P = p0.copy()
    for b in range(n_blocks):
        x_start[b] = x
        p_start[b] = P
        k0 = b * block
        _filter_span(x, P, k0, min(n, k0 + block), t_s, acc_mps2, imu_ok, pos_m, pos_var_m2,
                     lead_s, sigma_acc, qv2, sigma_bias, gate, decay_s, xs[:0], ps[:0], k0,
                     nis, inflation)
    position = np.empty((n, 3))
    var = np.empty((n, 3))
    bias = np.empty((n, 3), dtype=np.float32)
    xn = np.empty((3, 3))
    Ps = np.empty((3, 3, 3))
    for b in range(n_blocks - 1, -1, -1):
        k0 = b * block
        k1 = min(n, k0 + block)
        x[:, :] = x_start[b]
        P[:, :] = p_start[b]
        _filter_span(x, P, k0, k1, t_s, acc_mps2, imu_ok, pos_m, pos_var_m2, lead_s,
                     sigma_acc, qv2, sigma_bias, gate, decay_s, xs, ps, k0, nis, inflation)
        last = k1 - 1
        if k1 == n:  # the session's end: smoothing starts from the filtered estimate
            xn, Ps = _smoothing_start(xs[last - k0], ps[last - k0], var[last])
            last -= 1
        _smooth_span(xs, ps, k0, last, k0, t_s, acc_mps2, imu_ok, sigma_acc, qv2, sigma_bias,
                     decay_s, xn, Ps, var)
        for k in range(k0, k1):
            for j in range(3):
                position[k, j] = xs[k - k0, j, 0]
                bias[k, j] = xs[k - k0, j, 2]
    return position, var, bias, nis, inflation


@_jit
def _second_order_pass(b, a, x, y, z):
    """One pass of the second-order IIR filter (b, a) (a[0] == 1) down the rows of x
    (m, 3), each column its own signal, into y; z (2, 3) the delays, advanced in place.

    scipy.signal.lfilter's direct form II transposed with its operations in its order, so
    the numbers are the same; the six delays held in registers.
    """
    b0, b1, b2, a1, a2 = b[0], b[1], b[2], a[1], a[2]
    z00, z01, z02, z10, z11, z12 = z[0, 0], z[0, 1], z[0, 2], z[1, 0], z[1, 1], z[1, 2]
    for i in range(x.shape[0]):
        x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
        y0 = z00 + b0 * x0
        y1 = z01 + b0 * x1
        y2 = z02 + b0 * x2
        z00 = z10 + x0 * b1 - y0 * a1
        z01 = z11 + x1 * b1 - y1 * a1
        z02 = z12 + x2 * b1 - y2 * a1
        z10 = x0 * b2 - y0 * a2
        z11 = x1 * b2 - y1 * a2
        z12 = x2 * b2 - y2 * a2
        y[i, 0], y[i, 1], y[i, 2] = y0, y1, y2
    z[0, 0], z[0, 1], z[0, 2], z[1, 0], z[1, 1], z[1, 2] = z00, z01, z02, z10, z11, z12


@_jit
def filtfilt_second_order(b, a, x, padlen, zi):
    """scipy.signal.filtfilt(b, a, x, axis=0, padlen=padlen) with its default odd
    extension, for a second-order filter (len(b) == len(a) == 3, a[0] == 1), x (n, 3)
    with 0 < padlen < n and zi = scipy.signal.lfilter_zi(b, a): the same numbers (see
    _second_order_pass), in C order (scipy returns a reversed view, which the stages after
    it copied twice for their kernels). scipy's lfilter loop is generic; on an hour of
    (n, 3) samples it takes ~4x as long."""
    n = x.shape[0]
    ext = np.empty((n + 2 * padlen, 3))
    ext[padlen:padlen + n] = x
    for i in range(padlen):
        for c in range(3):
            ext[padlen - 1 - i, c] = 2 * x[0, c] - x[i + 1, c]
            ext[padlen + n + i, c] = 2 * x[n - 1, c] - x[n - 2 - i, c]
    forward = np.empty_like(ext)
    z = np.empty((2, 3))
    for j in range(2):
        for c in range(3):
            z[j, c] = zi[j] * ext[0, c]
    _second_order_pass(b, a, ext, forward, z)
    backward = ext  # the extension is done with: its memory takes the second pass,
    # written back to front so that the result reads front to back
    for j in range(2):
        for c in range(3):
            z[j, c] = zi[j] * forward[-1, c]
    _second_order_pass(b, a, forward[::-1], backward[::-1], z)
    return backward[padlen:padlen + n]


@_jit
def rest_window_flags(acc_g, fast, window, reference_g, var_max_g2):
    """Per sample, whether the last `window` samples (fewer at the start) had no fast
    one (fast (n,) bool) and an accelerometer vector whose variance (summed over the
    axes, of acc_g (n, 3) less reference_g (3,)) stayed below var_max_g2.

    The window sums are differences of running sums, each added up sample by sample as
    numpy's cumsum does: the same numbers as the numpy version this replaced, in one pass
    instead of seven cumsums over the session.
    """
    n = acc_g.shape[0]
    running = np.zeros((2, 3))  # sums of a and of a^2 per axis since the first sample
    history = np.zeros((window, 2, 3))  # the running sums of the last window samples (a ring)
    fast_count = 0
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        slot = i % window
        count = min(i + 1, window)
        var = 0.0
        for axis in range(3):
            a = acc_g[i, axis] - reference_g[axis]
            running[0, axis] += a
            running[1, axis] += a * a
            total, total2 = running[0, axis], running[1, axis]
            if i >= window:  # less the running sums from before the window
                total -= history[slot, 0, axis]
                total2 -= history[slot, 1, axis]
            history[slot, 0, axis], history[slot, 1, axis] = running[0, axis], running[1, axis]
            mean = total / count
            var += total2 / count - mean * mean
        if fast[i]:
            fast_count += 1
        if i >= window and fast[i - window]:
            fast_count -= 1
        out[i] = fast_count == 0 and var < var_max_g2
    return out


@_jit
def integrated_velocity(t_s, acc):
    """The running sum of acc (n, 3) times the time since the previous sample (0 for the
    first), per axis: np.cumsum(acc * np.diff(t_s, prepend=t_s[0])[:, None], axis=0),
    the same additions in one pass instead of two temporaries of an hour's (n, 3). Returned
    as (3, n): each axis contiguous for np.interp (it copies a strided column)."""
    n = t_s.shape[0]
    out = np.empty((3, n))
    for i in range(n):
        dt = t_s[i] - t_s[i - 1] if i > 0 else t_s[0] - t_s[0]
        for axis in range(3):
            step = acc[i, axis] * dt
            out[axis, i] = out[axis, i - 1] + step if i > 0 else step
    return out


@_jit
def decaying_peak(values, t_s, tau_s, peak0, t0_s):
    """Per sample the largest of the values so far, each decayed by exp(-age / tau_s)
    since its own sample: how fast the hand has moved lately. A streaming caller passes
    the last output and its time back as peak0 and t0_s (0 and t_s[0] to start)."""
    n = values.shape[0]
    out = np.empty(n)
    peak, t_prev = peak0, t0_s
    for i in range(n):
        peak = max(values[i], peak * math.exp(-(t_s[i] - t_prev) / tau_s))
        t_prev = t_s[i]
        out[i] = peak
    return out


@_jit
def predict_ahead(xs, t_s, acc_mps2, imu_ok, decay_s, from_index, to_index):
    """Positions at samples to_index[r] propagated with the IMU alone from the filter
    state at samples from_index[r] (<= to_index[r]; xs needs rows up to from_index only).

    Live mode with a lagging Kinect: the filter state at t - latency has seen every frame
    that has arrived by t; carrying it forward on the IMU gives a causal estimate at t.
    """
    n = to_index.shape[0]
    out = np.empty((n, 3))
    for r in range(n):
        i = to_index[r]
        j0 = from_index[r]
        for a in range(3):
            p, v, b = xs[j0, a, 0], xs[j0, a, 1], xs[j0, a, 2]
            for k in range(j0 + 1, i + 1):
                p, v = _predict_state(p, v, b, t_s[k] - t_s[k - 1], acc_mps2[k - 1, a],
                                      acc_mps2[k, a], imu_ok[k], decay_s)
            out[r, a] = p
    return out


@_jit
def earth_linear_acc(quat, acc_g, gravity_mps2):
    """Thesis eqs. 5-6 in one pass: rotate body acceleration (g) into the earth frame with
    q (body -> earth), subtract 1 g on earth z, convert to m/s^2. (n, 3)."""
    n = quat.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        w, x, y, z = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        ax, ay, az = acc_g[i, 0], acc_g[i, 1], acc_g[i, 2]
        ex = (w * w + x * x - y * y - z * z) * ax + 2 * (x * y - w * z) * ay + \
            2 * (x * z + w * y) * az
        ey = 2 * (x * y + w * z) * ax + (w * w - x * x + y * y - z * z) * ay + \
            2 * (y * z - w * x) * az
        ez = 2 * (x * z - w * y) * ax + 2 * (y * z + w * x) * ay + \
            (w * w - x * x - y * y + z * z) * az
        out[i, 0] = ex * gravity_mps2
        out[i, 1] = ey * gravity_mps2
        out[i, 2] = (ez - 1.0) * gravity_mps2
    return out


@_jit
def hysteresis(height_m, down_m, up_m):
    """Pen state: down from when height drops below down_m until it rises above up_m.
    A start between the two is pen-up: no ink until the pen is known to be down (an arm
    being raised toward an air-drawn X, 35 cm off its plane, with the thresholds at 29 and
    36 cm, was drawn as part of the X)."""
    n = height_m.shape[0]
    pen = np.empty(n, dtype=np.bool_)
    state = n > 0 and height_m[0] < down_m
    for i in range(n):
        h = height_m[i]
        if state and h > up_m:
            state = False
        elif not state and h < down_m:
            state = True
        pen[i] = state
    return pen
