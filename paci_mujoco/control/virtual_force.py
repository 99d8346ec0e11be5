"""Virtual forces from the proximity sensor output: the viscous one of ``eq:fp``, the elastic one.

Plain Python floats in the hot path (one update per 1 kHz control tick). Nothing here imports
MuJoCo.

Sign convention: ``facing = +1`` means the sensor looks along +x (the obstacle is on the plant's
+x side), ``facing = -1`` along -x. The returned force is the x component acting on the plant's
virtual object: an approaching object (xi rising) pushes it away from the object (toward
``-facing``), a receding one pulls it toward the object.
"""

from __future__ import annotations

import math

__all__ = ["DERIVATIVES", "ElasticVirtualForce", "ViscousVirtualForce"]

# The forms of xi_dot / xi (ViscousVirtualForce's `derivative`).
DERIVATIVES = ("log", "ratio")


def _check_facing(facing: int) -> int:
    if facing not in (1, -1):
        raise ValueError(f"facing must be +1 or -1, got {facing}")
    return int(facing)


class ViscousVirtualForce:
    """The virtual viscous force of ``eq:fp``, ``f_p = G_p xi_dot / xi``, along x.

    ``f_p_x = -facing * G_p * xi_dot / xi``, with ``xi_dot / xi`` from successive filtered
    samples at the control rate in one of two forms (``derivative``):

    - ``"log"`` (default): ``ln(xi_k / xi_{k-1}) / dt``, the backward difference of ``ln xi``.
      Its sum over any run of ticks telescopes to ``ln(xi_end / xi_start)``, so the virtual
      impulse of an approach is exactly ``G_p ln(xi_contact / xi_floor)`` whatever the noise
      does on the way.
    - ``"ratio"``: ``(xi_k - xi_{k-1}) / (dt xi_k)``. Equal to the log form to first order, but
      ``1 - 1/r <= ln r`` for every step ratio r, so noise (r scattering about 1) always removes
      impulse: with the rig's noise this form loses about a fifth of the virtual impulse.

    For the sensor model ``eq:xi`` this is ``eq:fp2``, ``-G_p n d_dot / (d + d_o)`` along the
    sensor's axis pointing away from the object: the reflectance, the LED power and the sensing
    element's gain cancel.

    Parameters
    ----------
    gp_N_s
        The scale coefficient G_p (paper: 0.8), in N s (xi_dot / xi is in 1/s).
    facing
        +1: the sensor faces +x (the obstacle is on the +x side); -1: it faces -x.
    dt_s
        Control period, s (1 ms).
    xi_floor_V
        The sensor's floor, V (> 0). A sample below it reads as the floor: the sensor sees
        "nothing" there. The force is thus ``G_p d/dt ln max(xi, xi_floor_V)``: the denominator is
        never below the floor, and noise around zero output gives no force at all (while the
        signal crosses the floor the force is continuous).
    saturation_N
        None: no limit. A number s >= 0: the force is clipped to [-s, s]. A pair (lo, hi): limits
        on the component pushing *away* from the object (``G_p xi_dot / xi``); ``(0, inf)`` keeps
        only the repelling force, which disables the "contact preservation" of Sec. VI-C.
    derivative
        ``"log"`` or ``"ratio"``, the form of xi_dot / xi (above).
    """

    def __init__(
        self,
        gp_N_s: float,
        *,
        facing: int,
        dt_s: float,
        xi_floor_V: float,
        saturation_N: float | tuple[float, float] | None = None,
        derivative: str = "log",
    ) -> None:
        self.gp_N_s = float(gp_N_s)
        self.facing = _check_facing(facing)
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        if not xi_floor_V > 0.0:
            raise ValueError(f"xi_floor_V must be > 0, got {xi_floor_V}")
        self.dt_s = float(dt_s)
        self.xi_floor_V = float(xi_floor_V)
        if saturation_N is None:
            lo, hi = -math.inf, math.inf
        elif isinstance(saturation_N, int | float):
            if not saturation_N >= 0.0:
                raise ValueError(f"saturation_N must be >= 0, got {saturation_N}")
            lo, hi = -float(saturation_N), float(saturation_N)
        else:
            lo, hi = (float(v) for v in saturation_N)
            if not lo <= hi:
                raise ValueError(f"saturation_N (lo, hi) needs lo <= hi, got {saturation_N}")
        self.saturation_N = saturation_N
        if derivative not in DERIVATIVES:
            raise ValueError(f"derivative must be one of {DERIVATIVES}, got {derivative!r}")
        self.derivative = derivative
        self._log = derivative == "log"
        self._lo_N = lo
        self._hi_N = hi
        self._prev_V: float | None = None
        self.xi_dot_over_xi_1_s = 0.0
        self.f_p_N = 0.0

    def update(self, xi_V: float) -> float:
        """Take the newest filtered sensor output and return f_p along +x, in N.

        The first call after construction or :meth:`reset` returns 0 (no previous sample).
        """
        xi = float(xi_V)
        if xi < self.xi_floor_V:
            xi = self.xi_floor_V
        prev = self._prev_V
        self._prev_V = xi
        if prev is None:
            self.xi_dot_over_xi_1_s = 0.0
            self.f_p_N = 0.0
            return 0.0
        if self._log:
            ratio = math.log(xi / prev) / self.dt_s
        else:
            ratio = (xi - prev) / (self.dt_s * xi)
        away = self.gp_N_s * ratio
        if away < self._lo_N:
            away = self._lo_N
        elif away > self._hi_N:
            away = self._hi_N
        self.xi_dot_over_xi_1_s = ratio
        self.f_p_N = -self.facing * away
        return self.f_p_N

    def reset(self) -> None:
        """Forget the previous sample."""
        self._prev_V = None
        self.xi_dot_over_xi_1_s = 0.0
        self.f_p_N = 0.0


# The stock update as the module defined it: the compiled tick (paci_mujoco.sim.compiled) does
# its arithmetic only while the class still has this one.
STOCK_VISCOUS_UPDATE = ViscousVirtualForce.update


class ElasticVirtualForce:
    """The virtual elastic force of the earlier methods: ``f_x = -facing * gain * xi``.

    A force growing with the sensor output, pushing away from the object (paper, Sec. VI-B
    mentions it as an alternative to ``eq:fp`` with a suitable sensor design). Unlike the viscous
    force it does not vanish in contact.

    Parameters
    ----------
    gain_N_per_V
        Force per volt of sensor output, N/V.
    facing
        +1: the sensor faces +x; -1: it faces -x.
    """

    def __init__(self, gain_N_per_V: float, *, facing: int) -> None:
        self.gain_N_per_V = float(gain_N_per_V)
        self.facing = _check_facing(facing)
        self.f_p_N = 0.0

    def update(self, xi_V: float) -> float:
        """Take the newest filtered sensor output (V) and return the force along +x, in N."""
        self.f_p_N = -self.facing * self.gain_N_per_V * float(xi_V)
        return self.f_p_N

    def reset(self) -> None:
        """Nothing to forget (stateless); kept for a uniform interface."""
        self.f_p_N = 0.0
