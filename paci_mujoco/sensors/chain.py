"""The proximity sensor's signal chain: dark output, noise, ADC, calibration, Butterworth low-pass.

The photoreflector emulation (ray casting) gives the *optical* part of the output in volts at the
10 kHz measurement rate: the acrylic plate's own reflection plus the light reflected by the object
(the object's part is ``eq:xi``). The stages below turn it into what the real-time controller sees,
in the order the electronics applies them (dm_control's "corruptor" idea)::

    optical -> DarkCurrent -> AdditiveNoise -> Quantizer -> Calibration -> ButterworthLowPass

The simulation loop calls :meth:`SignalChain.process` once per 1 kHz control tick with the block of
the 10 newest samples and uses the last filtered sample as the controller's xi. Every stage is
cheap per call (a few numpy operations on 10 floats) so that a tick stays within about 10 us.
None of this imports MuJoCo.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from paci_mujoco.sensors.butter import butter_lowpass_sos, sosfilt, sosfilt_zi

__all__ = [
    "AdditiveNoise",
    "BlockPlan",
    "ButterworthLowPass",
    "Calibration",
    "DarkCurrent",
    "Quantizer",
    "ReferenceButterworthLowPass",
    "SensorChainParams",
    "SignalChain",
    "SignalStage",
    "build_chain",
]


class SignalStage(Protocol):
    """One stage of the chain: a block of samples (V) in, a block of the same length out."""

    def process(self, block: np.ndarray) -> np.ndarray:
        """Return the stage's output for ``block`` (shape ``(n,)``, V), advancing its state."""
        ...

    def reset(self) -> None:
        """Forget all state, as at power-on."""
        ...


class DarkCurrent:
    """Adds the phototransistor's dark output (dark current through the load resistor).

    Parameters
    ----------
    offset_V
        Output with no light at all, in V.
    """

    def __init__(self, offset_V: float) -> None:
        self.offset_V = float(offset_V)

    def process(self, block: np.ndarray) -> np.ndarray:
        return block + self.offset_V

    def reset(self) -> None:
        pass


class AdditiveNoise:
    """White Gaussian noise at the measurement rate (10 kHz), one draw per sample.

    Parameters
    ----------
    sd_V
        Standard deviation of the noise, in V (>= 0).
    rng
        The generator the noise is drawn from; equal seeds give identical outputs.

    Notes
    -----
    :meth:`reset` does not rewind ``rng``: noise is never replayed. A repeatable trial is built
    with a freshly seeded generator.
    """

    def __init__(self, sd_V: float, rng: np.random.Generator) -> None:
        if not sd_V >= 0.0:
            raise ValueError(f"sd_V must be >= 0, got {sd_V}")
        self.sd_V = float(sd_V)
        self._rng = rng
        self._pool = np.zeros(0)
        self._next = 0

    # Draws are taken from the generator in chunks: Generator.normal fills its output in
    # order, so the stream is the same as one draw per block, at a fraction of the calls.
    _CHUNK = 4096

    def process(self, block: np.ndarray) -> np.ndarray:
        n = block.shape[0]
        if self._next + n > self._pool.shape[0]:
            self.reserve(n)
        out = self._pool[self._next:self._next + n] + block
        self._next += n
        return out

    def reserve(self, n: int) -> None:
        """Draw ahead until at least `n` samples are pooled (the stream stays the same: the
        same chunks, consumed in the same order)."""
        while self._pool.shape[0] - self._next < n:
            rest = self._pool[self._next:]
            self._pool = np.concatenate([rest, self._rng.normal(0.0, self.sd_V, self._CHUNK)])
            self._next = 0

    def reset(self) -> None:
        pass


class Quantizer:
    """The ADC: rounding to the nearest code and clipping to ``[-full_scale_V, full_scale_V]``.

    Parameters
    ----------
    lsb_V
        Size of one code in V (e.g. 16 bit over +-10 V: ``20 / 65536``); None: no rounding.
    full_scale_V
        Clipping limit in V; None: no clipping.

    Notes
    -----
    Rounding is numpy's round-half-to-even on ``x / lsb_V`` (mid-tread: 0 V is a code). With
    both parts on, the output is clipped to the largest code within full scale (exactly
    ``+-full_scale_V`` when it is a whole number of codes, as for 16 bit over +-10 V).
    """

    def __init__(self, lsb_V: float | None, full_scale_V: float | None) -> None:
        if lsb_V is not None and not lsb_V > 0.0:
            raise ValueError(f"lsb_V must be > 0 or None, got {lsb_V}")
        if full_scale_V is not None and not full_scale_V > 0.0:
            raise ValueError(f"full_scale_V must be > 0 or None, got {full_scale_V}")
        self.lsb_V = None if lsb_V is None else float(lsb_V)
        self.full_scale_V = None if full_scale_V is None else float(full_scale_V)
        self._inv_lsb = None if lsb_V is None else 1.0 / self.lsb_V
        # Clipping in code units, at the largest code within full scale (the relative margin
        # only absorbs the rounding of the division, e.g. 10 V / (20 V / 65536) = 32768).
        self._max_code = (
            None
            if lsb_V is None or full_scale_V is None
            else float(np.floor(self.full_scale_V / self.lsb_V * (1.0 + 1e-12)))
        )

    def process(self, block: np.ndarray) -> np.ndarray:
        # In place after the first operation, and minimum/maximum rather than np.clip: on a
        # 10-sample block the cost is the number of numpy calls.
        if self.lsb_V is None:
            if self.full_scale_V is None:
                return block.copy()
            out = np.minimum(block, self.full_scale_V)
            np.maximum(out, -self.full_scale_V, out=out)
            return out
        out = block * self._inv_lsb
        np.rint(out, out=out)
        if self._max_code is not None:
            np.minimum(out, self._max_code, out=out)
            np.maximum(out, -self._max_code, out=out)
        out *= self.lsb_V
        return out

    def reset(self) -> None:
        pass


class Calibration:
    """Subtracts the stored no-object output (dark + plate), imperfectly.

    ``output = x - subtract_V + residual_V``.

    Parameters
    ----------
    subtract_V
        What the rig reports as the no-object output (dark output + the acrylic plate's own
        reflection), in V.
    residual_V
        The faint signal left after calibration with no object in view, in V (>= 0).

    Notes
    -----
    The paper (Sec. IV-B) explains Gray3's weaker impact reduction by exactly this residual: when
    the object's signal is very small the residual dominates xi and suppresses xi_dot / xi in
    ``eq:fp``, so a darker object is reacted to later and more weakly.
    """

    def __init__(self, subtract_V: float, residual_V: float) -> None:
        if not residual_V >= 0.0:
            raise ValueError(f"residual_V must be >= 0, got {residual_V}")
        self.subtract_V = float(subtract_V)
        self.residual_V = float(residual_V)

    def process(self, block: np.ndarray) -> np.ndarray:
        # Two operations, not one with a precomputed constant: the ideal chain then returns the
        # object's signal with only the rounding of the subtraction itself.
        out = block - self.subtract_V
        if self.residual_V:
            out += self.residual_V
        return out

    def reset(self) -> None:
        pass


def _design_sos(order: int, cutoff_hz: float, fs_hz: float) -> np.ndarray:
    if int(order) != order or order < 1:
        raise ValueError(f"order must be a positive integer, got {order}")
    if not 0.0 < cutoff_hz < 0.5 * fs_hz:
        raise ValueError(f"cutoff_hz must be in (0, fs_hz / 2), got {cutoff_hz} at {fs_hz}")
    return _designed(int(order), float(cutoff_hz), float(fs_hz)).copy()


@functools.lru_cache(maxsize=32)
def _designed(order: int, cutoff_hz: float, fs_hz: float) -> np.ndarray:
    """The design, once per process for each filter (callers get a copy).

    Bit-identical to ``scipy.signal.butter(order, cutoff_hz, btype="low", fs=fs_hz,
    output="sos")`` without importing scipy.signal (see :mod:`paci_mujoco.sensors.butter`)."""
    return butter_lowpass_sos(order, cutoff_hz, fs_hz)


@functools.lru_cache(maxsize=32)
def _zi_unit(order: int, cutoff_hz: float, fs_hz: float) -> np.ndarray:
    zi = sosfilt_zi(_designed(order, cutoff_hz, fs_hz))
    zi.setflags(write=False)
    return zi


@functools.lru_cache(maxsize=32)
def _lifted(order: int, cutoff_hz: float, fs_hz: float, block_len: int) -> tuple[int, np.ndarray]:
    """The block-lifted matrix of the cascade (read-only: it is shared), and the state size."""
    a_n, b_n, c_n, d_n = _lift(*_cascade_state_space(_designed(order, cutoff_hz, fs_hz)),
                               block_len)
    m = np.block([[a_n, b_n], [c_n, d_n]])
    m.setflags(write=False)
    return a_n.shape[0], m


class _LowPass:
    """Common part of the two Butterworth implementations (the state is sosfilt's ``zi``)."""

    def __init__(self, order: int, cutoff_hz: float, fs_hz: float) -> None:
        self.order = int(order)
        self.cutoff_hz = float(cutoff_hz)
        self.fs_hz = float(fs_hz)
        self.sos = _design_sos(order, cutoff_hz, fs_hz)
        # steady state for a unit input
        self._zi_unit = _zi_unit(self.order, self.cutoff_hz, self.fs_hz)
        self._zi: np.ndarray | None = None  # shape (n_sections, 2); None until the first sample

    @staticmethod
    def _sosfilt(sos: np.ndarray, block: np.ndarray, zi: np.ndarray):
        # scipy.signal's, bit for bit, without its import (blocks here are a few samples)
        return sosfilt(sos, block, zi)

    def reset(self) -> None:
        """Forget the state; the next block's first sample sets the steady state again."""
        self._zi = None

    def _start(self, block: np.ndarray) -> np.ndarray:
        # Steady state of the first input: a constant signal passes with no start-up transient.
        return self._zi_unit * block[0]


class ReferenceButterworthLowPass(_LowPass):
    """The proximity low-pass (paper, Sec. IV-A), plain form: ``scipy.signal.sosfilt`` with ``zi``.

    Slow but obvious; the reference that :class:`ButterworthLowPass` is tested against.

    Parameters
    ----------
    order
        Filter order (5 in the paper).
    cutoff_hz
        -3 dB frequency in Hz (500 in the paper).
    fs_hz
        Sampling rate of the blocks in Hz (the 10 kHz measurement rate).
    """

    def __init__(self, order: int = 5, cutoff_hz: float = 500.0, fs_hz: float = 10_000.0) -> None:
        super().__init__(order, cutoff_hz, fs_hz)

    def process(self, block: np.ndarray) -> np.ndarray:
        if block.shape[0] == 0:
            return block.astype(float)
        import scipy.signal  # the reference: scipy's own filter, whatever its import costs

        zi = self._start(block) if self._zi is None else self._zi
        out, self._zi = scipy.signal.sosfilt(self.sos, block, zi=zi)
        return out


def _cascade_state_space(
    sos: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """One-sample state-space form of an SOS cascade, in the coordinates of sosfilt's ``zi``.

    Each section is direct form II transposed (as in ``sosfilt``): with state (z0, z1),
    ``y = b0 x + z0``, ``z0' = b1 x - a1 y + z1``, ``z1' = b2 x - a2 y``. The state vector is
    ``zi.ravel()`` (section by section), so both implementations share one state.
    """
    a = np.zeros((0, 0))
    b = np.zeros(0)
    c = np.zeros(0)
    d = 1.0
    for b0, b1, b2, a0, a1, a2 in sos:
        b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        a_k = np.array([[-a1, 1.0], [-a2, 0.0]])
        b_k = np.array([b1 - a1 * b0, b2 - a2 * b0])
        c_k = np.array([1.0, 0.0])
        n = a.shape[0]
        # Series connection: this section's input is the cascade's output so far, C z + D x.
        a_new = np.zeros((n + 2, n + 2))
        a_new[:n, :n] = a
        a_new[n:, :n] = np.outer(b_k, c)
        a_new[n:, n:] = a_k
        a, b = a_new, np.concatenate([b, b_k * d])
        c, d = np.concatenate([b0 * c, c_k]), b0 * d
    return a, b, c, d


def _lift(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact n-sample update: ``z+ = A_n z + B_n u``, ``y = C_n z + D_n u`` for a block ``u``."""
    nz = a.shape[0]
    powers = [np.eye(nz)]
    for _ in range(n):
        powers.append(a @ powers[-1])
    a_n = powers[n]
    b_n = np.column_stack([powers[n - 1 - j] @ b for j in range(n)])
    c_n = np.vstack([c @ powers[i] for i in range(n)])
    markov = [d] + [c @ powers[k] @ b for k in range(n - 1)]  # impulse response h[0..n-1]
    d_n = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            d_n[i, j] = markov[i - j]
    return a_n, b_n, c_n, d_n


class ButterworthLowPass(_LowPass):
    """The proximity low-pass (paper, Sec. IV-A), fast block form.

    Identical results to :class:`ReferenceButterworthLowPass` (up to rounding); for blocks of
    ``block_len`` samples one call is one small matrix-vector product: the cascade's state-space
    form lifted to the block, ``[z+; y] = [[A^n, B_n], [C_n, D_n]] [z; u]``. Blocks of any other
    length go through ``sosfilt`` with the same state.

    Parameters
    ----------
    order
        Filter order (5 in the paper).
    cutoff_hz
        -3 dB frequency in Hz (500 in the paper).
    fs_hz
        Sampling rate of the blocks in Hz (the 10 kHz measurement rate).
    block_len
        Samples per call in the fast path (10: 10 kHz measurement over 1 kHz control).
    """

    def __init__(
        self,
        order: int = 5,
        cutoff_hz: float = 500.0,
        fs_hz: float = 10_000.0,
        *,
        block_len: int = 10,
    ) -> None:
        super().__init__(order, cutoff_hz, fs_hz)
        if int(block_len) != block_len or block_len < 1:
            raise ValueError(f"block_len must be a positive integer, got {block_len}")
        self.block_len = int(block_len)
        self._nz, self._m = _lifted(self.order, self.cutoff_hz, self.fs_hz, self.block_len)
        self._v = np.zeros(self._nz + self.block_len)  # [state; input block]

    def reset(self) -> None:
        super().reset()
        self._v[:] = 0.0

    def process(self, block: np.ndarray) -> np.ndarray:
        nz = self._nz
        if self._zi is None:
            if block.shape[0] == 0:
                return block.astype(float)
            self._zi = self._start(block)
            self._v[:nz] = self._zi.ravel()
        if block.shape[0] != self.block_len:
            out, zf = self._sosfilt(self.sos, block, zi=self._v[:nz].reshape(-1, 2))
            self._v[:nz] = zf.ravel()
            return out
        v = self._v
        v[nz:] = block
        res = np.dot(self._m, v)  # np.dot: less call overhead than @ on a 20x20 product
        v[:nz] = res[:nz]
        return res[nz:]

    @property
    def state(self) -> np.ndarray:
        """The filter state in sosfilt's ``zi`` layout, shape ``(n_sections, 2)`` (a copy)."""
        return self._v[: self._nz].reshape(-1, 2).copy()


_LOW_PASS_TYPES = (ReferenceButterworthLowPass, ButterworthLowPass)


class SignalChain:
    """Stages applied in order; the first low-pass stage splits "measured" from "filtered".

    Parameters
    ----------
    stages
        The stages in the order the electronics applies them.
    """

    def __init__(self, stages: Sequence[SignalStage]) -> None:
        self.stages = tuple(stages)
        split = next(
            (i for i, s in enumerate(self.stages) if isinstance(s, _LOW_PASS_TYPES)),
            len(self.stages),
        )
        self._before = tuple(s.process for s in self.stages[:split])
        self._after = tuple(s.process for s in self.stages[split:])

    def process(self, raw_block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run one block through the chain.

        Parameters
        ----------
        raw_block
            Shape ``(n,)``, V: the optical output (plate + object reflection) at the measurement
            rate, oldest first.

        Returns
        -------
        measured_block, filtered_block
            Shape ``(n,)``, V: the output before the low-pass (after calibration) and after it.
            Without a low-pass stage both are the same array.
        """
        x = np.asarray(raw_block, dtype=float)
        for process in self._before:
            x = process(x)
        measured = x
        for process in self._after:
            x = process(x)
        return measured, x

    def reset(self) -> None:
        """Reset every stage."""
        for stage in self.stages:
            stage.reset()

    def block_plan(self, block_len: int, offset_V: float,
                   max_obj_V: float | None = None) -> BlockPlan | None:
        """The rig's chain (dark -> [noise] -> [ADC] -> calibration -> block low-pass of
        `block_len`) as the constants of its per-tick arithmetic, or None for any other chain.
        `block_kernel` and the simulation's compiled tick (paci_mujoco.sim.compiled) both run
        from it, so the two cannot disagree on what the chain is.

        `max_obj_V` bounds |obj| (the tabulated law's largest output; None: no bound). With the
        noise drawn ahead, the ADC's clipping is then skipped where no sample can reach full
        scale: clipping a value below the limit leaves it unchanged, so the output is the same.
        """
        st, k = self.stages, 0

        def take(cls):
            nonlocal k
            if k < len(st) and type(st[k]) is cls:
                k += 1
                return st[k - 1]
            return None

        dark, noise, quant = take(DarkCurrent), take(AdditiveNoise), take(Quantizer)
        cal, lp = take(Calibration), take(ButterworthLowPass)
        if None in (dark, cal, lp) or k != len(st) or lp.block_len != block_len:
            return None
        off, dark_V = float(offset_V), dark.offset_V
        q_lsb = q_inv = q_max = q_fs = None
        if quant is not None:
            q_lsb, q_inv, q_max, q_fs = quant.lsb_V, quant._inv_lsb, quant._max_code, \
                quant.full_scale_V
        clip = q_max is not None
        if clip and max_obj_V is not None:
            pool = noise._pool[noise._next:] if noise is not None else np.zeros(1)
            bound = (abs(max_obj_V) + abs(off) + abs(dark_V) + float(np.max(np.abs(pool)))) \
                * q_inv * (1.0 + 1e-9) + 1.0
            clip = not bound < q_max
        return BlockPlan(n=int(block_len), offset_V=off, dark_V=dark_V, noise=noise,
                         q_lsb=q_lsb, q_inv=q_inv, q_max=q_max, q_fs=q_fs, clip=clip,
                         subtract_V=cal.subtract_V, residual_V=cal.residual_V, low_pass=lp)

    def block_kernel(self, block_len: int, offset_V: float, max_obj_V: float | None = None):
        """A lean form of `process` for the simulation's 1 kHz tick, or None.

        For the rig's chain (`block_plan`), returns ``kernel(obj, raw_out, meas_out, filt_out)
        -> float``: the same floating-point operations as ``raw = obj + offset_V`` followed by
        `process(raw)`, in the same order, on the same stage state, but written into the
        caller's arrays (views of `block_len` samples) with no temporaries and no per-stage
        calls. It returns the last filtered sample. It may be used only once the low-pass has
        its state (after the first `process`); blocks of any other length go through `process`.
        """
        plan = self.block_plan(block_len, offset_V, max_obj_V)
        if plan is None:
            return None
        n, lp, noise = plan.n, plan.low_pass, plan.noise
        nz = lp._nz
        x = np.empty(n)
        v, m = lp._v, lp._m  # the filter's own state vector and block matrix (updated in place)
        vz, vu = v[:nz], v[nz:]
        res = np.empty(nz + n)
        rz, ry = res[:nz], res[nz:]
        add, mul, sub, dot, copyto = np.add, np.multiply, np.subtract, np.dot, np.copyto
        rint, minimum, maximum = np.rint, np.minimum, np.maximum
        off, dark_V, sub_V, res_V = plan.offset_V, plan.dark_V, plan.subtract_V, plan.residual_V
        q_lsb, q_inv, q_max, q_fs = plan.q_lsb, plan.q_inv, plan.q_max, plan.q_fs
        clip = plan.clip
        pool = noise._pool if noise is not None else None
        pool_end = pool.shape[0] - n if noise is not None else 0

        def kernel(obj, raw, meas, filt) -> float:
            nonlocal clip, pool, pool_end
            add(obj, off, out=raw)  # the optical output: object + plate
            add(raw, dark_V, out=x)  # DarkCurrent
            if noise is not None:  # AdditiveNoise
                j = noise._next
                if j > pool_end or noise._pool is not pool:
                    if j + n > noise._pool.shape[0]:
                        noise.reserve(n)
                        j = noise._next
                    if noise._pool is not pool:  # drawn anew: the clipping bound is void
                        clip = q_max is not None
                    pool = noise._pool
                    pool_end = pool.shape[0] - n
                add(pool[j:j + n], x, out=x)
                noise._next = j + n
            if q_lsb is not None:  # Quantizer
                mul(x, q_inv, out=x)
                rint(x, out=x)
                if clip:
                    minimum(x, q_max, out=x)
                    maximum(x, -q_max, out=x)
                mul(x, q_lsb, out=x)
            elif q_fs is not None:
                minimum(x, q_fs, out=x)
                maximum(x, -q_fs, out=x)
            sub(x, sub_V, out=meas)  # Calibration
            if res_V:
                add(meas, res_V, out=meas)
            copyto(vu, meas)  # ButterworthLowPass, lifted block form
            dot(m, v, out=res)
            copyto(vz, rz)
            copyto(filt, ry)
            return float(ry[n - 1])

        return kernel


@dataclass(frozen=True)
class BlockPlan:
    """The rig's signal chain as constants (`SignalChain.block_plan`): per sample,
    ``raw = obj + offset_V``, ``x = raw + dark_V``, ``x = noise + x`` (the noise stage's pool,
    if any), the ADC (``rint(x * q_inv)``, clipped to +-q_max where `clip`, times q_lsb; or,
    without codes, clipped to +-q_fs), ``meas = x - subtract_V`` (``+ residual_V`` where not
    zero), then the low-pass's lifted block product on its own state."""

    n: int
    offset_V: float
    dark_V: float
    noise: AdditiveNoise | None
    q_lsb: float | None
    q_inv: float | None
    q_max: float | None
    q_fs: float | None
    clip: bool
    subtract_V: float
    residual_V: float
    low_pass: ButterworthLowPass


@dataclass(frozen=True, kw_only=True)
class SensorChainParams:
    """Parameters of the signal chain (the defaults are the ideal sensor).

    Attributes
    ----------
    dark_V
        Phototransistor dark output, V.
    noise_sd_V
        Standard deviation of the white noise at the measurement rate, V.
    adc_lsb_V
        ADC code size, V; None: no quantisation.
    adc_full_scale_V
        ADC clipping limit (symmetric), V; used only with quantisation.
    residual_V
        Offset left after calibration with no object in view, V (paper, Sec. IV-B).
    filter_order, cutoff_hz, fs_hz
        The Butterworth low-pass (paper, Sec. IV-A) and the measurement rate.
    """

    dark_V: float = 0.0
    noise_sd_V: float = 0.0
    adc_lsb_V: float | None = None
    adc_full_scale_V: float = 10.0
    residual_V: float = 0.0
    filter_order: int = 5
    cutoff_hz: float = 500.0
    fs_hz: float = 10_000.0

    def __post_init__(self) -> None:
        for name in ("dark_V", "noise_sd_V", "adc_full_scale_V", "residual_V"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if self.noise_sd_V < 0.0:
            raise ValueError(f"noise_sd_V must be >= 0, got {self.noise_sd_V}")
        if self.residual_V < 0.0:
            raise ValueError(f"residual_V must be >= 0, got {self.residual_V}")
        if self.adc_lsb_V is not None and not self.adc_lsb_V > 0.0:
            raise ValueError(f"adc_lsb_V must be > 0 or None, got {self.adc_lsb_V}")
        if not self.adc_full_scale_V > 0.0:
            raise ValueError(f"adc_full_scale_V must be > 0, got {self.adc_full_scale_V}")
        _design_sos(self.filter_order, self.cutoff_hz, self.fs_hz)  # validates the filter


def build_chain(
    params: SensorChainParams,
    *,
    plate_and_dark_V: float,
    rng: np.random.Generator | None,
    ideal: bool,
    fast_filter: bool = True,
    block_len: int = 10,
) -> SignalChain:
    """The chain of the rig: dark -> noise -> ADC -> calibration -> Butterworth low-pass.

    Parameters
    ----------
    params
        The chain's parameters.
    plate_and_dark_V
        The no-object output the calibration subtracts (dark output + plate reflection), V.
    rng
        Noise generator; needed only when noise is on.
    ideal
        True: no noise, no residual, no quantisation (the dark output, the exact calibration
        subtraction and the low-pass stay).
    fast_filter
        True: :class:`ButterworthLowPass`; False: :class:`ReferenceButterworthLowPass`.
    block_len
        Samples per call the fast filter is built for.

    Returns
    -------
    SignalChain
    """
    stages: list[SignalStage] = [DarkCurrent(params.dark_V)]
    if not ideal and params.noise_sd_V > 0.0:
        if rng is None:
            raise ValueError("noise_sd_V > 0 needs an rng")
        stages.append(AdditiveNoise(params.noise_sd_V, rng))
    if not ideal and params.adc_lsb_V is not None:
        stages.append(Quantizer(params.adc_lsb_V, params.adc_full_scale_V))
    stages.append(Calibration(plate_and_dark_V, 0.0 if ideal else params.residual_V))
    if fast_filter:
        lp: SignalStage = ButterworthLowPass(
            params.filter_order, params.cutoff_hz, params.fs_hz, block_len=block_len
        )
    else:
        lp = ReferenceButterworthLowPass(params.filter_order, params.cutoff_hz, params.fs_hz)
    stages.append(lp)
    return SignalChain(stages)
