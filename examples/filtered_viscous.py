"""A plug-in virtual-force law: Eq. (1)'s xi_dot / xi through a low-pass, optionally repelling only.

Eq. (1) of the paper is ``f_p = G_p xi_dot / xi``, the backward difference of successive
filtered samples. This law passes ``xi_dot / xi`` through a first-order low-pass of time
constant ``tau_s`` (a second line of defence against sensor noise, at the price of lag). With
``repel_only = true`` it keeps only the part that pushes the plant away from the object, so a
receding object never pulls the plant toward it (the "contact preservation" of Sec. VI-C is
given up).

    paci-mujoco run examples/filtered_viscous.toml

The scenario gives it as ``virtual_force = { class = "filtered_viscous:FilteredViscous", ... }``
in its ``[controller]`` table; the controller (PACIC here) is unchanged.
"""

from __future__ import annotations

import math


class FilteredViscous:
    """f_p = -facing * G * LPF(xi_dot / xi) (its positive part with ``repel_only``), xi floored
    at the detection floor.

    Parameters
    ----------
    gain_N_s
        G, N s; left out, it is the scenario's ``controller.gp`` (``gp_N_s``), so that
        ``--set controller.gp=...``, sweeps and ``paci-mujoco tune`` act on it as on Eq. (1).
    tau_s
        Time constant of the first-order low-pass on xi_dot / xi, s (0: none).
    repel_only
        Keep only the force that pushes the plant away from the object.
    facing, dt_s, xi_floor_V, gp_N_s
        Supplied by the simulation (the sensor's direction, the control period, the sensor's
        detection floor, the scenario's G_p).
    """

    def __init__(self, gain_N_s: float | None = None, tau_s: float = 0.002,
                 repel_only: bool = False, *, facing: int, dt_s: float, xi_floor_V: float,
                 gp_N_s: float = 0.0):
        gain = gp_N_s if gain_N_s is None else gain_N_s
        if gain < 0 or tau_s < 0:
            raise ValueError(f"gain_N_s and tau_s must be >= 0, got {gain}, {tau_s}")
        self.gain = float(gain)
        self.repel_only = bool(repel_only)
        self.facing = int(facing)
        self.dt = float(dt_s)
        self.floor = float(xi_floor_V)
        self.alpha = 1.0 if tau_s == 0 else 1.0 - math.exp(-self.dt / tau_s)
        self.reset()

    def reset(self) -> None:
        self._prev: float | None = None
        self.xi_dot_over_xi_1_s = 0.0  # the filtered ratio, logged by the simulation

    def update(self, xi_V: float) -> float:
        xi = max(float(xi_V), self.floor)
        prev, self._prev = self._prev, xi
        if prev is None:
            return 0.0
        ratio = math.log(xi / prev) / self.dt  # as the built-in law (its `derivative="log"`)
        if self.alpha == 1.0:  # no filter: exactly Eq. (1)'s ratio
            self.xi_dot_over_xi_1_s = ratio
        else:
            self.xi_dot_over_xi_1_s += self.alpha * (ratio - self.xi_dot_over_xi_1_s)
        away = self.xi_dot_over_xi_1_s
        if self.repel_only and away < 0.0:
            away = 0.0
        return -self.facing * self.gain * away
