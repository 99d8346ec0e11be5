"""The history loop's sensing half as compiled code, where Numba is installed (the `fast`
extra).

A tick's sensing is some forty small NumPy operations on 10 samples: the row, the gaps, the
sensor law's table, the signal chain, the virtual force. Each costs its call, not its
arithmetic, and together they are about a third of the tick's Python time. The compiled form
(`_numba_kernels.sense_block`) does the same operations in one call, in the same order, with
the same values (tests/test_compiled_tick.py compares every array of whole runs bit for bit).

It is used when all of these hold, and the NumPy path otherwise:

- Numba imports, and ``PACI_MUJOCO_JIT`` is ``1`` (``on``, ``true``, ``yes``), or unset (auto)
  and this process has already simulated `AUTO_AFTER_TICKS` ticks (loading Numba costs a
  process 0.5-1 s once, which a single short run would not earn back); ``0`` (``off``,
  ``false``, ``no``) never;
- the sensor law is the rig's photoreflector table and the chain is the rig's
  (`SignalChain.block_plan`);
- Numba's matrix-vector products give the bits of NumPy's on this machine (one check per
  process, on the low-pass's own matrix and on the gap's weights): both go to a BLAS dgemv,
  but NumPy and SciPy ship their own BLAS builds, which could differ.

The virtual force is updated in the same call where it is the stock `ViscousVirtualForce`;
any other (a plug-in's) is called as before. The controllers, drivers and the obstacle's
program stay Python: they are the extension points.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from paci_mujoco.errors import UserError

ENV = "PACI_MUJOCO_JIT"
_OFF = ("0", "off", "false", "no")
_ON = ("1", "on", "true", "yes")
# Loading Numba and the cached kernels costs a process 0.5-1 s once; the compiled tick saves
# 25-35 us a tick on the project's VM. "auto" therefore compiles only once the process has
# simulated this many ticks (20 s of rig time: an RL run, a sweep's worker, bench), so that a
# single `run` does not pay more than it saves.
AUTO_AFTER_TICKS = 20_000
_lock = threading.Lock()
_kernels: Any = None  # the module, False when it cannot be used, None before the first try
_import_error = ""
_checked: dict[tuple, bool] = {}
_ticks_seen = 0  # ticks of the history-loop simulations built in this process so far
_forced: str | None = None  # force(): a mode that overrides the environment variable
_NO_VF = (1.0,) * 7  # the virtual force's parameters where the compiled call does not update it


def mode() -> str:
    """"on", "off" or "auto": `force()`'s mode, else ``PACI_MUJOCO_JIT`` (1/on/true/yes,
    0/off/false/no, auto or unset). Any other value is a UserError naming the variable."""
    if _forced is not None:
        return _forced
    raw = os.environ.get(ENV, "")
    value = raw.strip().lower()
    if value in _OFF:
        return "off"
    if value in _ON:
        return "on"
    if value in ("", "auto"):
        return "auto"
    raise UserError(f"{ENV}={raw!r}: must be 1, on, true or yes (compile the tick from the "
                    f"first run), 0, off, false or no (never), or auto or unset (once this "
                    f"process has simulated {AUTO_AFTER_TICKS} ticks)")


def enabled() -> bool:
    """True unless the compiled tick is off (`mode()`)."""
    return mode() != "off"


def force(value: str | None) -> str | None:
    """Set the mode for this process ("on", "off", "auto"), or None to follow the environment
    again; returns the forced mode before. `bench` forces "on": it measures the loop as a long
    run sees it."""
    global _forced
    if value not in (None, "on", "off", "auto"):
        raise ValueError(f"mode must be 'on', 'off', 'auto' or None, got {value!r}")
    previous, _forced = _forced, value
    return previous


def _wanted(n_ticks: int) -> str:
    """"" where a simulation of `n_ticks` should run compiled, else why not; counts its ticks."""
    global _ticks_seen
    m = mode()
    with _lock:
        seen = _ticks_seen
        _ticks_seen = seen + n_ticks
    if m == "off":
        return f"{ENV} is off"
    if m == "auto" and seen < AUTO_AFTER_TICKS:
        return (f"auto: compiled once this process has run {AUTO_AFTER_TICKS} ticks ({seen} so "
                f"far; {ENV}=1 compiles from the first)")
    return ""


def kernels() -> Any:
    """The compiled kernels' module, or None (Numba missing or broken)."""
    global _kernels, _import_error
    with _lock:
        if _kernels is None:
            try:
                from paci_mujoco.sim import _numba_kernels as k
            except Exception as e:  # ImportError, or a Numba that fails to load
                _kernels = False
                _import_error = f"numba is not usable ({type(e).__name__}: {e})"
            else:
                _kernels = k
        return _kernels or None


def _same_bits(k: Any, m: np.ndarray, w: np.ndarray, n: int) -> bool:
    """Numba's np.dot against NumPy's on the low-pass matrix `m` and on blocks of `n` rows
    with the gap weights `w`."""
    key = (m.tobytes(), w.tobytes(), n)
    hit = _checked.get(key)
    if hit is not None:
        return hit
    rng = np.random.default_rng(20261217)
    ok = True
    for scale in (1e-3, 1.0, 1e3):
        for _ in range(8):
            v = rng.normal(size=m.shape[1]) * scale
            rows = rng.normal(size=(n, w.shape[0])) * scale
            if not (np.array_equal(k.dot(m, v), np.dot(m, v))
                    and np.array_equal(k.dot(rows, w), np.dot(rows, w))):
                ok = False
    _checked[key] = ok
    return ok


def sensing(sim: Any) -> tuple[Callable[[int, int, bool], tuple | None] | None, str]:
    """A compiled `sense(i, due, vf_on)` for a `Simulation`'s history loop and "", or None
    and why not (the loop imports this module, so the type is not named here).

    ``sense(i, due, vf_on)`` first copies the `due` rows before row i from the sensor history
    (what `Simulation._copy_history` does after a tick's steps, deferred into the next tick's
    one call), then writes row i and the tick's block of raw, measured and filtered samples as
    the NumPy path does, advances the noise pool and the low-pass, and returns (xi,
    xi_dot / xi, f_p, floored xi, row i's force, plant position, plant velocity). With
    `vf_on` it has updated the virtual force, which must then be the stock one
    (`sense.uses_stock_virtual_force`) with a previous sample and no `update` of its own;
    without, the ratio and f_p are 0 and the caller updates it. It returns None, and copies
    nothing, where the noise pool is not the one it was made for (drawn anew): the caller
    then takes the NumPy path from there on.
    """
    why = _wanted(sim.n_ticks)
    if why:
        return None, why
    if sim.sensor_law is not sim.pr:
        return None, "the sensor law is not the rig's photoreflector table"
    max_obj = float(np.max(np.abs(sim.pr._lut_V)))
    plan = sim.chain.block_plan(sim.spt, sim._plate_V, max_obj)
    if plan is None:
        return None, "the signal chain is not the rig's"
    k = kernels()
    if k is None:
        return None, _import_error
    lp, noise, n = plan.low_pass, plan.noise, plan.n
    rows = sim._rows
    try:
        same = _same_bits(k, lp._m, sim._gap_w, n)
    except Exception as e:  # a Numba that imports but cannot compile or load
        return None, f"numba is not usable ({type(e).__name__}: {e})"
    if not same:
        return None, "Numba's BLAS products differ from NumPy's on this machine"
    from paci_mujoco.control.virtual_force import ViscousVirtualForce

    q_mode = 1 if plan.q_lsb is not None else (2 if plan.q_fs is not None else 0)
    nan = float("nan")
    vfo = sim.vf
    stock = type(vfo) is ViscousVirtualForce
    c = np.array([plan.offset_V, plan.dark_V, plan.q_inv or nan, plan.q_lsb or nan,
                  plan.q_max if plan.q_max is not None else nan,
                  plan.q_fs if plan.q_fs is not None else nan, plan.subtract_V,
                  plan.residual_V, sim._gap0])
    cols = sim.cols
    flags = np.array([n, noise is not None, q_mode, bool(plan.clip), lp._nz, cols.force_x,
                      cols.plant_q, cols.plant_v], dtype=np.int64)
    joints = np.array(sim._joint_cols or [], dtype=np.int64).reshape(-1, 3)
    m, d = sim.rig.model, sim.rig.data
    layout = np.array([(int(m.sensor_historyadr[q]), int(m.sensor_dim[q]),
                        int(m.sensor_adr[q])) for q in range(m.nsensor)], dtype=np.int64)
    nh = sim._hist_n
    if any(int(m.sensor_history[q, 0]) != nh for q in range(m.nsensor)):
        return None, "the sensors' histories differ in length"
    hist, sd, qpos, qvel = sim._hist, sim._sd, d.qpos, d.qvel
    gap_w, xp, fp = sim._gap_w, sim.pr._lut_gap, sim.pr._lut_V
    v, mat = lp._v, lp._m
    raw, meas, filt = sim.xi_raw, sim.xi_meas, sim.xi_filt
    pool = noise._pool if noise is not None else np.zeros(n)
    pool_len = pool.shape[0]
    block = k.sense_block
    try:  # load (or compile) it now, on scratch copies of the arrays it will be given
        block(rows[:n + 1].copy(), n, sd.copy(), qpos.copy(), qvel.copy(), joints, gap_w, xp,
              fp, c, flags, pool[:2 * n].copy(), 0, v.copy(), mat, np.zeros(n + 1),
              np.zeros(n + 1), np.zeros(n + 1), False, 0.0, _NO_VF, hist.copy(), layout, nh, 0)
    except Exception as e:
        return None, f"numba is not usable ({type(e).__name__}: {e})"

    def sense(i: int, due: int, vf_on: bool) -> tuple | None:
        if noise is not None:
            j = noise._next
            if noise._pool is not pool or j + n > pool_len:
                return None
        else:
            j = 0
        if vf_on:  # its parameters as they are now (a script may change them mid-run)
            prev = vfo._prev_V
            vfp = (vfo.xi_floor_V, vfo.dt_s, vfo.gp_N_s, vfo._lo_N, vfo._hi_N,
                   float(vfo.facing), 1.0 if vfo._log else 0.0)
        else:
            prev, vfp = 0.0, _NO_VF
        out = block(rows, i, sd, qpos, qvel, joints, gap_w, xp, fp, c, flags, pool, j, v, mat,
                    raw, meas, filt, vf_on, prev, vfp, hist, layout, nh, due)
        if noise is not None:
            noise._next = j + n
        if vf_on:
            vfo._prev_V = out[3]
            vfo.xi_dot_over_xi_1_s = out[1]
            vfo.f_p_N = out[2]
        return out

    sense.uses_stock_virtual_force = stock
    return sense, ""
