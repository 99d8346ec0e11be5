"""`find_peaks(x, prominence=p)` without importing scipy.signal (most of a second).

The same peaks as ``scipy.signal.find_peaks(x, prominence=p)[0]``, by the same rules:

- a peak is a sample (or the middle of a flat run, rounded down) higher than its neighbours;
  runs touching either end of the signal are no peaks;
- its prominence is its height above the higher of the two lowest points between it and the
  nearest higher sample on each side (or the signal's end), over the whole signal (no window);
- a peak is kept when ``p <= prominence``.

Where scipy.signal is already imported, its C implementation is used; elsewhere (every
simulation and every log read: nothing else in a run needs scipy.signal) the numpy form here
saves the import. Only peaks at least ``p`` above the signal's minimum can have a prominence of
``p`` (a prominence is a height above some sample), so only those are measured: on a force
trace that is a handful instead of every noise ripple. Signals with NaN go to scipy.
`tests/test_peaks.py` holds the two to the same indices.
"""

from __future__ import annotations

import sys

import numpy as np


def local_maxima(x: np.ndarray) -> np.ndarray:
    """Indices of the local maxima (plateaus: their middle), as scipy's `_local_maxima_1d`."""
    n = x.shape[0]
    if n < 3:
        return np.zeros(0, np.intp)
    change = np.flatnonzero(x[1:] != x[:-1]) + 1  # starts of runs of equal values (but 0)
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change - 1, [n - 1]])
    inner = (starts >= 1) & (ends <= n - 2)
    s, e = starts[inner], ends[inner]
    peak = (x[s - 1] < x[s]) & (x[e + 1] < x[s])
    return ((s[peak] + e[peak]) // 2).astype(np.intp)


def prominences(x: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """Prominence of each peak, as scipy's `_peak_prominences` with no window."""
    out = np.empty(peaks.size)
    for k, p in enumerate(peaks.tolist()):
        h = x[p]
        higher = np.flatnonzero(x[:p] > h)
        lo = higher[-1] + 1 if higher.size else 0
        left_min = x[lo:p + 1].min()
        higher = np.flatnonzero(x[p:] > h)
        hi = p + higher[0] if higher.size else x.shape[0]
        right_min = x[p:hi].min()
        out[k] = h - max(left_min, right_min)
    return out


def find_peaks(x: np.ndarray, prominence: float) -> np.ndarray:
    """The indices of the peaks of `x` of at least `prominence` (see the module doc)."""
    return _find_peaks(x, prominence, allow_scipy=True)


def _find_peaks(x: np.ndarray, prominence: float, *, allow_scipy: bool) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError("find_peaks needs a 1-D signal")
    if (allow_scipy and "scipy.signal" in sys.modules) or np.isnan(x).any():
        import scipy.signal

        return scipy.signal.find_peaks(x, prominence=prominence)[0]
    peaks = local_maxima(x)
    if peaks.size == 0:
        return peaks
    # prominence <= x[peak] - min(x): the others cannot pass, and measuring them is O(n) each
    peaks = peaks[prominence <= x[peaks] - x.min()]
    return peaks[prominence <= prominences(x, peaks)]
