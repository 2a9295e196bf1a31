"""The model's inner step loop over flat arrays, compiled with Numba: `Plant.step_n`'s hot path.

The arithmetic is `Plant._step_n_python`'s and `Autopilot.update`'s, expression for expression
and in the same order, so the compiled kernel and the plain-Python step agree bit for bit
(tests/test_model_kernel.py flies both through every branch). Plain IEEE double arithmetic:
no fastmath, no reassociation, libm's sin/cos/atan2/sqrt as CPython calls them.

Why compiled: at 1 kHz per vehicle this loop was two fifths of a lockstep run (100 us of the
243 us a control tick cost with one vehicle); compiled, with the packing, 11 us, and the tuner
flies more trials for it. `Plant` packs its state into these arrays, calls `advance` for the
steps between two scheduled impulses, and unpacks (see `Plant.step_n`). The real-time plant
keeps the plain-Python step: it is paced by the clock, and Numba costs 120 MB of memory.

Layout (one row per vehicle):
- state `S[i]`: position 0:3, velocity 3:6, quaternion wxyz 6:10, body rates 10:13, thrust (N,
  after the motor lag) 13, moments (after the lag) 14:17, the rate integrator 17:20, the
  previous body rates 20:23, whether there are previous rates 23, on the ground 24;
- constants `C[i]`: target quaternion 0:4, thrust setpoint (N) 4, motor lag alpha 5, drag
  coefficient 6, external force 7:10, weight 10, 1 / mass 11, inertia 12:15, pinned 15,
  the autopilot's numbers from 16 in `Autopilot._k`'s order (22), then whether the rotors'
  moment replaces the autopilot 38 and that moment 39:42 (`Plant.set_wrench`);
- load `L`: position 0:3, velocity 3:6, on the ground 6;
- air `A`: steady wind 0:3, gust amplitude 3, the wind last used 4:7, then six (omega, phase)
  gust terms from 7 (x axis three, then y);
- `P`: dt, gravity, cable stiffness, cable damping, load drag quadratic and linear, load mass,
  1 / load mass, floor friction factor.
"""

from __future__ import annotations

import math

import numpy as np

STATE = 25
CONST = 16 + 22 + 4
AUTOPILOT_AT = 16
DIRECT_AT = 16 + 22


def advance(steps, step0, S, C, L, A, P, lengths, tensions):
    """`steps` steps from step number `step0`; returns the step number reached."""
    dt = P[0]
    g = P[1]
    k = P[2]
    c = P[3]
    load_kq = P[4]
    load_kl = P[5]
    m_load_g = P[6] * g
    inv_m = P[7]
    friction = P[8]
    h = 0.5 * dt
    n = S.shape[0]
    gusts = A[3] > 0.0
    wx = A[0]
    wy = A[1]
    wz = A[2]
    cfx_ = np.zeros(n)
    cfy_ = np.zeros(n)
    cfz_ = np.zeros(n)
    step = step0
    for _ in range(steps):
        t_now = step * dt
        if gusts:
            amp = A[3] / 3.0
            gust = 0.0
            for j in range(3):
                gust += math.sin(A[7 + 2 * j] * t_now + A[8 + 2 * j])
            wx = A[0] + amp * gust
            gust = 0.0
            for j in range(3):
                gust += math.sin(A[13 + 2 * j] * t_now + A[14 + 2 * j])
            wy = A[1] + amp * gust
            wz = A[2]
        lx, ly, lz = L[0], L[1], L[2]
        lvx, lvy, lvz = L[3], L[4], L[5]
        # ---- cables: tension-only springs; forces accumulate on the load
        flx = 0.0
        fly = 0.0
        flz = -m_load_g
        for i in range(n):
            dx, dy, dz = lx - S[i, 0], ly - S[i, 1], lz - S[i, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            length = lengths[i]
            tension = 0.0
            if d > length:
                inv = 1.0 / d
                ux, uy, uz = dx * inv, dy * inv, dz * inv
                rate = (lvx - S[i, 3]) * ux + (lvy - S[i, 4]) * uy + (lvz - S[i, 5]) * uz
                tension = k * (d - length) + c * rate
                if tension < 0.0:
                    tension = 0.0
                fx, fy, fz = tension * ux, tension * uy, tension * uz  # on the vehicle
                flx -= fx
                fly -= fy
                flz -= fz
                cfx_[i] = fx
                cfy_[i] = fy
                cfz_[i] = fz
            else:
                cfx_[i] = 0.0
                cfy_[i] = 0.0
                cfz_[i] = 0.0
            tensions[i] = tension
        # ---- load drag and integration
        ax_, ay_, az_ = lvx - wx, lvy - wy, lvz - wz
        sp = math.sqrt(ax_ * ax_ + ay_ * ay_ + az_ * az_)
        kd = load_kq * sp + load_kl
        flx -= kd * ax_
        fly -= kd * ay_
        flz -= kd * az_
        if L[6] != 0.0 and flz <= 0.0:
            lvx *= friction
            lvy *= friction
            lvz = 0.0
            # horizontal cable pull still slides it (friction damps it)
            lvx += flx * inv_m * dt
            lvy += fly * inv_m * dt
        else:
            L[6] = 0.0
            lvx += flx * inv_m * dt
            lvy += fly * inv_m * dt
            lvz += flz * inv_m * dt
        lx += lvx * dt
        ly += lvy * dt
        lz += lvz * dt
        if lz <= 0.0:
            lz = 0.0
            if lvz < 0.0:
                lvz = 0.0
            L[6] = 1.0
        L[0], L[1], L[2] = lx, ly, lz
        L[3], L[4], L[5] = lvx, lvy, lvz
        # ---- vehicles
        for i in range(n):
            if C[i, 15] != 0.0:  # pinned: held in place
                continue
            qw, qx, qy, qz = S[i, 6], S[i, 7], S[i, 8], S[i, 9]
            airborne = S[i, 24] == 0.0
            if C[i, DIRECT_AT] == 0.0:
                m0, m1, m2 = _autopilot(dt, S, C, i, qw, qx, qy, qz, airborne)
            else:  # the rotors' moment (an external autopilot)
                m0, m1, m2 = C[i, DIRECT_AT + 1], C[i, DIRECT_AT + 2], C[i, DIRECT_AT + 3]
            a = C[i, 5]
            S[i, 13] += a * (C[i, 4] - S[i, 13])
            mo0, mo1, mo2 = S[i, 14], S[i, 15], S[i, 16]
            mo0 += a * (m0 - mo0)
            mo1 += a * (m1 - mo1)
            mo2 += a * (m2 - mo2)
            S[i, 14], S[i, 15], S[i, 16] = mo0, mo1, mo2
            # translational: thrust along body z, gravity, cable, drag, external
            t = S[i, 13]
            vx, vy, vz = S[i, 3], S[i, 4], S[i, 5]
            rx, ry, rz = vx - wx, vy - wy, vz - wz
            kd = C[i, 6] * math.sqrt(rx * rx + ry * ry + rz * rz)
            fz = (t * (1.0 - 2.0 * (qx * qx + qy * qy)) + cfz_[i] - kd * rz + C[i, 9]
                  - C[i, 10])
            if S[i, 24] != 0.0 and fz <= 0.0:
                # resting on its legs: no vertical motion, friction holds it, kept level
                S[i, 3] = 0.0
                S[i, 4] = 0.0
                S[i, 5] = 0.0
                S[i, 10] = 0.0
                S[i, 11] = 0.0
                S[i, 12] = 0.0
                yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                S[i, 6] = math.cos(yaw / 2.0)
                S[i, 7] = 0.0
                S[i, 8] = 0.0
                S[i, 9] = math.sin(yaw / 2.0)
                continue
            S[i, 24] = 0.0
            inv_mv = C[i, 11]
            vx += (t * (2.0 * (qx * qz + qw * qy)) + cfx_[i] - kd * rx + C[i, 7]) * inv_mv * dt
            vy += (t * (2.0 * (qy * qz - qw * qx)) + cfy_[i] - kd * ry + C[i, 8]) * inv_mv * dt
            vz += fz * inv_mv * dt
            S[i, 3], S[i, 4], S[i, 5] = vx, vy, vz
            px = S[i, 0] + vx * dt
            py = S[i, 1] + vy * dt
            pz = S[i, 2] + vz * dt
            if pz <= 0.0:
                pz = 0.0
                if vz < 0.0:
                    S[i, 5] = 0.0
                S[i, 24] = 1.0
            S[i, 0], S[i, 1], S[i, 2] = px, py, pz
            # rotational: Euler's equations (eq. 11), body frame
            ixx, iyy, izz = C[i, 12], C[i, 13], C[i, 14]
            p_, q_, r_ = S[i, 10], S[i, 11], S[i, 12]
            p_, q_, r_ = (p_ + dt * (mo0 - (izz - iyy) * q_ * r_) / ixx,
                          q_ + dt * (mo1 - (ixx - izz) * p_ * r_) / iyy,
                          r_ + dt * (mo2 - (iyy - ixx) * p_ * q_) / izz)
            S[i, 10], S[i, 11], S[i, 12] = p_, q_, r_
            nw = qw + h * (-qx * p_ - qy * q_ - qz * r_)
            nx = qx + h * (qw * p_ + qy * r_ - qz * q_)
            ny = qy + h * (qw * q_ - qx * r_ + qz * p_)
            nz = qz + h * (qw * r_ + qx * q_ - qy * p_)
            inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            S[i, 6], S[i, 7], S[i, 8], S[i, 9] = nw * inv, nx * inv, ny * inv, nz * inv
        step += 1
    A[4], A[5], A[6] = wx, wy, wz
    return step


def _autopilot(dt_s, S, C, i, w, x, y, z, integrate):
    """`Autopilot.update` for vehicle i over the arrays (the same expressions, in order)."""
    o = AUTOPILOT_AT
    ap0, ap1, ap2 = C[i, o], C[i, o + 1], C[i, o + 2]
    rmax0, rmax1, rmax2 = C[i, o + 3], C[i, o + 4], C[i, o + 5]
    ri0, ri1, ri2 = C[i, o + 6], C[i, o + 7], C[i, o + 8]
    lim = C[i, o + 9]
    rd0, rd1, rd2 = C[i, o + 10], C[i, o + 11], C[i, o + 12]
    rp0, rp1, rp2 = C[i, o + 13], C[i, o + 14], C[i, o + 15]
    ixx, iyy, izz = C[i, o + 16], C[i, o + 17], C[i, o + 18]
    mm0, mm1, mm2 = C[i, o + 19], C[i, o + 20], C[i, o + 21]
    sw, sx, sy, sz = C[i, 0], C[i, 1], C[i, 2], C[i, 3]
    # error quaternion qe = conj(q) * q_sp, expressed in the body frame
    ew = w * sw + x * sx + y * sy + z * sz
    ex = w * sx - x * sw - y * sz + z * sy
    ey = w * sy + x * sz - y * sw - z * sx
    ez = w * sz - x * sy + y * sx - z * sw
    if ew < 0.0:  # shortest way round
        ex, ey, ez = -ex, -ey, -ez
    r0 = _clamp(2.0 * ap0 * ex, rmax0)
    r1 = _clamp(2.0 * ap1 * ey, rmax1)
    r2 = _clamp(2.0 * ap2 * ez, rmax2)
    p, qq, r = S[i, 10], S[i, 11], S[i, 12]
    e0, e1, e2 = r0 - p, r1 - qq, r2 - r
    i0, i1, i2 = S[i, 17], S[i, 18], S[i, 19]
    if integrate:
        i0 = _clamp(i0 + ri0 * e0 * dt_s, lim)
        i1 = _clamp(i1 + ri1 * e1 * dt_s, lim)
        i2 = _clamp(i2 + ri2 * e2 * dt_s, lim)
        S[i, 17], S[i, 18], S[i, 19] = i0, i1, i2
    if S[i, 23] == 0.0 or dt_s <= 0.0:
        d0 = d1 = d2 = 0.0
    else:  # derivative on measurement: no kick on setpoint steps
        d0 = rd0 * (p - S[i, 20]) / dt_s
        d1 = rd1 * (qq - S[i, 21]) / dt_s
        d2 = rd2 * (r - S[i, 22]) / dt_s
    S[i, 20], S[i, 21], S[i, 22] = p, qq, r
    S[i, 23] = 1.0
    # gyroscopic feed-forward omega x I omega keeps the loop linear in the rate error
    m0 = _clamp(ixx * (rp0 * e0 + i0 - d0) + (izz - iyy) * qq * r, mm0)
    m1 = _clamp(iyy * (rp1 * e1 + i1 - d1) + (ixx - izz) * p * r, mm1)
    m2 = _clamp(izz * (rp2 * e2 + i2 - d2) + (iyy - ixx) * p * qq, mm2)
    return m0, m1, m2


def _clamp(v, limit):
    if v > limit:
        return limit
    if v < -limit:
        return -limit
    return v


def _compile():
    """Compile, or load what Numba cached beside this file (0.3 s; 1.7 s the first time)."""
    global advance, _autopilot, _clamp
    import numba

    jit = numba.njit(cache=True, nogil=True)
    _clamp = jit(_clamp)
    _autopilot = jit(_autopilot)
    advance = jit(advance)


_compile()
