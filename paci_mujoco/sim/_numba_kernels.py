"""The history loop's sensing half, compiled with Numba (imported only by `compiled.py`).

Every function here performs the floating-point operations of the NumPy path it replaces, in
the same order, so that a compiled tick gives the same bits (tests/test_compiled_tick.py):

- `interp1` is NumPy's `np.interp` for one point (numpy/_core/src/multiarray/compiled_base.c,
  `arr_interp`, without precomputed slopes, as NumPy does for fewer points than table entries);
- `sense_block` is `Simulation`'s sensing (the row from `sensordata`, qpos and qvel), the gap,
  the sensor law's table, `SignalChain.block_kernel` on its `BlockPlan`, and the viscous
  virtual force's update (`ViscousVirtualForce.update`);
- the two matrix-vector products go through `np.dot`, which Numba hands to the same BLAS
  routine (dgemv) NumPy calls; `compiled.py` checks that the two give equal bits before it
  uses this module.

Numba compiles with IEEE semantics (no fast-math, no contraction into fused multiply-adds).
The compiled code is cached beside this file (`cache=True`), so a process pays for the
compilation once per machine and later only for loading it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@numba.njit(**_JIT)
def interp1(x, xp, fp):
    """np.interp(x, xp, fp) for one float x (xp increasing, at least two entries)."""
    n = xp.shape[0]
    if math.isnan(x):
        return x
    if x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    # the j with xp[j] <= x < xp[j + 1], or n - 1 where x == xp[n - 1]
    lo, hi = 0, n - 1
    if x >= xp[hi]:
        lo = hi
    else:
        while hi - lo > 1:
            mid = (lo + hi) >> 1
            if xp[mid] <= x:
                lo = mid
            else:
                hi = mid
    j = lo
    if j == n - 1:
        return fp[j]
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    r = slope * (x - xp[j]) + fp[j]
    if math.isnan(r):
        r = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(r) and fp[j] == fp[j + 1]:
            r = fp[j]
    return r


@numba.njit(**_JIT)
def dot(a, b):
    """np.dot of a matrix and a vector (the self-check's probe)."""
    return np.dot(a, b)


@numba.njit(**_JIT)
def copy_history(hist, layout, nh, rows, i0, count):
    """`Simulation._copy_history(i0, count)`: rows i0 ... i0 + count - 1 from MuJoCo's sensor
    history `hist` (`layout`: rows of (history address, dimension, column) per sensor, each
    holding `nh` samples; the ring's cursor is the first sensor's)."""
    cursor = int(hist[layout[0, 0] + 1])
    for r in range(count):
        phys = (cursor + 1 + nh - count + r) % nh  # the slot after the newest holds the oldest
        row = rows[i0 + r]
        for q in range(layout.shape[0]):
            a, dim, col = layout[q, 0], layout[q, 1], layout[q, 2]
            base = a + 2 + nh + phys * dim
            for e in range(dim):
                row[col + e] = hist[base + e]


@numba.njit(**_JIT)
def sense_block(rows, i, sd, qpos, qvel, joints, gap_w, xp, fp, c, flags, pool, j, v, m,
                raw, meas, filt, vf_on, prev, vfp, hist, layout, nh, due):
    """One tick's sensing, in this order:

    1. the `due` rows before row i from the sensor history (the previous tick's steps,
       `copy_history`);
    2. row i of `rows` from `sensordata` (`sd`), with the joint columns from qpos and qvel
       (`joints`: rows of (column, is velocity, address));
    3. the plate-apex gaps of the tick's block of n rows (rows lo ... i) and the sensor law's
       table (`xp`, `fp`);
    4. the chain on its constants `c[:9]` = (offset, dark, q_inv, q_lsb, q_max, q_fs,
       subtract, residual, gap0) and `flags` = (n, noise, ADC mode (0 none, 1 codes, 2 full
       scale only), clip, low-pass states, force column, plant position column, plant velocity
       column): the noise pool from `j`, the low-pass state `v` and block matrix `m`; raw,
       measured and filtered samples written at rows lo ... i;
    5. where `vf_on`, the viscous virtual force's update from `prev` (the previous floored xi)
       on its parameters as they are now, `vfp` = (floor, dt, G_p, low, high, facing, log
       form).

    Returns (xi, xi_dot / xi, f_p, the floored xi, row i's force, plant position, plant
    velocity); the ratio and f_p are 0 and the floored xi NaN where the virtual force is not
    updated here (not `vf_on`)."""
    if due > 0:
        copy_history(hist, layout, nh, rows, i - due, due)
    n, nz = flags[0], flags[4]
    r = rows[i]
    r[:] = sd
    for q in range(joints.shape[0]):
        col, vel, adr = joints[q, 0], joints[q, 1], joints[q, 2]
        r[col] = qvel[adr] if vel else qpos[adr]
    lo = i - n + 1
    gap = np.dot(rows[lo:i + 1], gap_w)
    off, dark, q_inv, q_lsb, q_max, q_fs = c[0], c[1], c[2], c[3], c[4], c[5]
    sub_V, res_V, gap0 = c[6], c[7], c[8]
    has_noise, q_mode, clip = flags[1], flags[2], flags[3]
    for k in range(n):
        g = gap[k] + gap0
        x = interp1(g, xp, fp) + off
        raw[lo + k] = x
        x = x + dark
        if has_noise:
            x = pool[j + k] + x
        if q_mode == 1:
            x = np.rint(x * q_inv)
            if clip:
                if x > q_max:  # np.minimum and np.maximum: NaN stays NaN
                    x = q_max
                if x < -q_max:
                    x = -q_max
            x = x * q_lsb
        elif q_mode == 2:
            if x > q_fs:
                x = q_fs
            if x < -q_fs:
                x = -q_fs
        x = x - sub_V
        if res_V != 0.0:
            x = x + res_V
        meas[lo + k] = x
        v[nz + k] = x
    res = np.dot(m, v)
    for a in range(nz):
        v[a] = res[a]
    for k in range(n):
        filt[lo + k] = res[nz + k]
    xi = res[nz + n - 1]
    fx, pq, pv = r[flags[5]], r[flags[6]], r[flags[7]]
    if not vf_on:
        return xi, 0.0, 0.0, math.nan, fx, pq, pv
    floor, dt, gp, low, high, facing, log_form = vfp
    x = xi
    if x < floor:
        x = floor
    if log_form != 0.0:
        ratio = math.log(x / prev) / dt
    else:
        ratio = (x - prev) / (dt * x)
    away = gp * ratio
    if away < low:
        away = low
    elif away > high:
        away = high
    return xi, ratio, -facing * away, x, fx, pq, pv
