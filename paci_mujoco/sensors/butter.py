"""Digital Butterworth low-pass design (SOS) and its steady state, without importing scipy.signal.

``butter_lowpass_sos(N, fc, fs)`` returns what ``scipy.signal.butter(N, fc, btype="low", fs=fs,
output="sos")`` returns, and ``sosfilt_zi(sos)`` what ``scipy.signal.sosfilt_zi(sos)`` returns:
the same steps with the same floating-point operations (the analog prototype, the pre-warped
cutoff, the bilinear transform, the "nearest" pole-zero pairing of ``zpk2sos``, and one
``lfilter_zi`` solve per section), so the coefficients are bit-identical, not merely close.
``tests/test_butter.py`` holds the two to exact equality over orders 1-12 and a grid of cutoffs
and rates.

Why not call scipy: importing scipy.signal takes 0.6-1.2 s (it parses the docstrings of its
whole API at import), which was a fifth of ``paci-mujoco reproduce --quick`` and of every worker
process's start. The proximity filter's design is the only thing a simulation needed from it.

The algorithm follows scipy's ``buttap``, ``lp2lp_zpk``, ``bilinear_zpk``, ``zpk2sos``,
``_cplxreal`` and ``lfilter_zi`` (scipy 1.17, BSD-3-Clause, Copyright (c) 2001-2002 Enthought,
Inc. and 2003-2024 SciPy Developers), restricted to the digital low-pass case.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["butter_lowpass_sos", "sosfilt", "sosfilt_zi"]


def butter_lowpass_sos(order: int, cutoff_hz: float, fs_hz: float) -> np.ndarray:
    """Second-order sections of the order-``order`` digital Butterworth low-pass.

    Parameters
    ----------
    order
        Filter order, a positive integer.
    cutoff_hz
        The -3 dB frequency in Hz, in (0, fs_hz / 2).
    fs_hz
        Sampling rate in Hz.

    Returns
    -------
    numpy.ndarray
        Shape ``(ceil(order / 2), 6)``: ``[b0, b1, b2, a0, a1, a2]`` per section, the gain in
        the first, in ``scipy.signal.sosfilt``'s format.
    """
    if isinstance(order, bool) or int(order) != order or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}")
    n = int(order)
    fs_hz = float(fs_hz)
    if not (math.isfinite(fs_hz) and fs_hz > 0.0):
        raise ValueError(f"fs_hz must be finite and > 0, got {fs_hz}")
    wn = np.asarray(cutoff_hz, dtype=np.float64) / (fs_hz / 2)
    if not 0.0 < wn < 1.0:
        raise ValueError(f"cutoff_hz must be in (0, fs_hz / 2), got {cutoff_hz} at {fs_hz}")
    # Analog prototype (buttap): no zeros, poles on the unit circle, the middle one exactly real.
    m = np.arange(-n + 1, n, 2, dtype=np.float64)
    p = -np.exp(1j * np.pi * m / (2 * n))
    z = np.asarray([], dtype=np.float64)
    # Pre-warp for the bilinear transform at the normalised rate fs = 2 (iirfilter).
    fs = 2.0
    warped = 2 * fs * np.tan(np.pi * wn / fs)
    # lp2lp_zpk
    wo = float(warped)
    z = wo * z
    p = wo * p
    k = 1.0 * wo**n
    # bilinear_zpk
    fs2 = 2.0 * fs
    z_z = (fs2 + z) / (fs2 - z)
    p_z = (fs2 + p) / (fs2 - p)
    z_z = np.concatenate((z_z, -np.ones(n)))
    k_z = k * np.real(np.prod(fs2 - z) / np.prod(fs2 - p))
    return _zpk2sos_nearest(z_z, p_z, k_z)


def sosfilt_zi(sos: np.ndarray) -> np.ndarray:
    """Initial state of each section for the steady state of a unit step (``sosfilt_zi``)."""
    sos = np.asarray(sos, dtype=np.float64)
    if sos.ndim != 2 or sos.shape[1] != 6:
        raise ValueError("sos must be shape (n_sections, 6)")
    zi = np.empty((sos.shape[0], 2), dtype=sos.dtype)
    scale = 1.0
    for section in range(sos.shape[0]):
        b = sos[section, :3]
        a = sos[section, 3:]
        zi[section, ...] = scale * _lfilter_zi(b, a)
        scale *= np.sum(b) / np.sum(a)  # the section's gain at DC
    return zi


def sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.sosfilt(sos, x, zi=zi)`` for a short 1-D block: ``(y, zf)``.

    Direct form II transposed, section by section, with the operations in the order of scipy's
    compiled kernel (so the results are bit-identical). A Python loop: meant for the few samples
    after a run's last control tick, not for long signals. ``sos[:, 3]`` must be 1.
    """
    sos = np.asarray(sos, dtype=np.float64)
    if sos.ndim != 2 or sos.shape[1] != 6 or not (sos[:, 3] == 1).all():
        raise ValueError("sos must be shape (n_sections, 6) with sos[:, 3] == 1")
    z = np.array(zi, dtype=np.float64).reshape(sos.shape[0], 2).tolist()
    coef = sos.tolist()
    y = []
    for x_cur in np.asarray(x, dtype=np.float64).tolist():
        for c, st in zip(coef, z, strict=True):
            x_new = c[0] * x_cur + st[0]
            st[0] = c[1] * x_cur - c[4] * x_new + st[1]
            st[1] = c[2] * x_cur - c[5] * x_new
            x_cur = x_new
        y.append(x_cur)
    return np.asarray(y, dtype=np.float64), np.asarray(z, dtype=np.float64)


def _lfilter_zi(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    while a.shape[0] > 1 and a[0] == 0.0:
        a = a[1:]
    if a.shape[0] < 1:
        raise ValueError("There must be at least one nonzero `a` coefficient.")
    if a[0] != 1.0:
        b = b / a[0]
        a = a / a[0]
    n = max(a.shape[0], b.shape[0])
    if a.shape[0] < n:
        a = np.concatenate((a, np.zeros(n - a.shape[0], dtype=a.dtype)))
    elif b.shape[0] < n:
        b = np.concatenate((b, np.zeros(n - b.shape[0], dtype=b.dtype)))
    # scipy.linalg.companion(a): first row -a[1:] / a[0], ones on the subdiagonal
    comp = np.zeros((n - 1, n - 1), dtype=np.result_type(a.dtype, np.float64))
    comp[0] = -a[1:] / (1.0 * a[0])
    comp[list(range(1, n - 1)), list(range(0, n - 2))] = 1
    i_minus_a = np.eye(n - 1) - comp.T
    i_minus_a = np.asarray(i_minus_a, dtype=np.result_type(a, b))
    rhs = b[1:] - a[1:] * b[0]
    return np.linalg.solve(i_minus_a, rhs)


def _poly(roots) -> np.ndarray:
    roots = np.atleast_1d(np.asarray(roots))
    if roots.shape[0] == 0:
        return np.asarray(1.0, dtype=np.real(roots).dtype)
    a = np.ones((1,), dtype=roots.dtype)
    one = np.ones_like(roots[0])
    for r in roots:
        a = np.convolve(a, np.stack((one, -r)), mode="full")
    if np.iscomplexobj(a):
        c = np.asarray(roots, dtype=np.complex128)
        if np.all(np.sort(np.imag(c)) == np.sort(np.imag(np.conj(c)))):
            a = np.asarray(np.real(a), copy=True)
    return a


def _single_zpksos(z, p, k) -> np.ndarray:
    sos = np.zeros(6)
    z = np.asarray(z)
    p = np.asarray(p)
    k = np.asarray(k, dtype=np.result_type(np.real(z), np.real(p), k))
    b = np.multiply(np.atleast_1d(k), _poly(z))
    a = np.atleast_1d(_poly(p))
    sos[3 - len(b):3] = b
    sos[6 - len(a):6] = a
    return sos


def _cplxreal(z) -> tuple[np.ndarray, np.ndarray]:
    z = np.atleast_1d(z)
    if z.size == 0:
        return z, z
    tol = 100 * np.finfo((1.0 * z).dtype).eps
    z = z[np.lexsort((abs(z.imag), z.real))]
    real_indices = abs(z.imag) <= tol * abs(z)
    zr = z[real_indices].real
    if len(zr) == len(z):
        return np.array([]), zr
    z = z[~real_indices]
    zp = z[z.imag > 0]
    zn = z[z.imag < 0]
    if len(zp) != len(zn):
        raise ValueError("Array contains complex value with no matching conjugate.")
    same_real = np.diff(zp.real) <= tol * abs(zp[:-1])
    diffs = np.diff(np.concatenate(([0], same_real, [0])))
    run_starts = np.nonzero(diffs > 0)[0]
    run_stops = np.nonzero(diffs < 0)[0]
    for i in range(len(run_starts)):
        start = run_starts[i]
        stop = run_stops[i] + 1
        for chunk in (zp[start:stop], zn[start:stop]):
            chunk[...] = chunk[np.lexsort([abs(chunk.imag)])]
    if any(abs(zp - zn.conj()) > tol * abs(zn)):
        raise ValueError("Array contains complex value with no matching conjugate.")
    zc = (zp + zn.conj()) / 2
    return zc, zr


def _nearest_idx(fro: np.ndarray, to, which: str) -> int:
    order = np.argsort(np.abs(fro - to))
    if which == "any":
        return order[0]
    mask = np.isreal(fro[order])
    if which == "complex":
        mask = ~mask
    return order[np.nonzero(mask)[0][0]]


def _idx_worst(p: np.ndarray) -> int:
    return np.argmin(np.abs(1 - np.abs(p)))  # digital: the pole closest to the unit circle


def _zpk2sos_nearest(z: np.ndarray, p: np.ndarray, k) -> np.ndarray:
    """``zpk2sos(z, p, k)`` for a digital system with the default ``pairing="nearest"``."""
    z, p = np.asarray(z), np.asarray(p)
    k = np.asarray(k)
    p = np.concatenate((p, np.zeros(max(len(z) - len(p), 0))))
    z = np.concatenate((z, np.zeros(max(len(p) - len(z), 0))))
    n_sections = (max(len(p), len(z)) + 1) // 2
    if len(p) % 2 == 1:
        p = np.concatenate((p, [0.0]))
        z = np.concatenate((z, [0.0]))
    z = np.concatenate(_cplxreal(z))
    p = np.concatenate(_cplxreal(p))
    k = k.real
    sos = np.zeros((n_sections, 6))
    for si in range(n_sections - 1, -1, -1):  # the "worst" poles go last
        p1_idx = _idx_worst(p)
        p1 = p[p1_idx]
        p = np.delete(p, p1_idx)
        if np.isreal(p1) and np.isreal(p).sum() == 0:
            z1_idx = _nearest_idx(z, p1, "real")
            z1 = z[z1_idx]
            z = np.delete(z, z1_idx)
            sos[si] = _single_zpksos([z1, 0], [p1, 0], 1)
        elif (len(p) + 1 == len(z) and not np.isreal(p1)
              and np.isreal(p).sum() == 1 and np.isreal(z).sum() == 1):
            z1_idx = _nearest_idx(z, p1, "complex")
            z1 = z[z1_idx]
            z = np.delete(z, z1_idx)
            sos[si] = _single_zpksos([z1, z1.conj()], [p1, p1.conj()], 1)
        else:
            if np.isreal(p1):
                prealidx = np.flatnonzero(np.isreal(p))
                p2_idx = prealidx[_idx_worst(p[prealidx])]
                p2 = p[p2_idx]
                p = np.delete(p, p2_idx)
            else:
                p2 = p1.conj()
            if len(z) > 0:
                z1_idx = _nearest_idx(z, p1, "any")
                z1 = z[z1_idx]
                z = np.delete(z, z1_idx)
                if not np.isreal(z1):
                    sos[si] = _single_zpksos([z1, z1.conj()], [p1, p2], 1)
                elif len(z) > 0:
                    z2_idx = _nearest_idx(z, p1, "real")
                    z2 = z[z2_idx]
                    z = np.delete(z, z2_idx)
                    sos[si] = _single_zpksos([z1, z2], [p1, p2], 1)
                else:
                    sos[si] = _single_zpksos([z1], [p1, p2], 1)
            else:
                sos[si] = _single_zpksos([], [p1, p2], 1)
    if len(p) or len(z):
        raise AssertionError("zpk2sos: poles or zeros left unpaired")
    sos[0][:3] *= k
    return sos
