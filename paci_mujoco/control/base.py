"""What every controller takes and returns: one observation in, one driver command out.

Controllers are plain Python (numbers in, numbers out) so that the same objects run in the MuJoCo
loop, in unit tests against closed forms, and on hardware. All quantities are SI and along the
stage's +x axis.
"""

from __future__ import annotations

import math
import numbers
import sys
from typing import NamedTuple, Protocol, runtime_checkable

from paci_mujoco.control.modes import DriverMode


class ControllerError(ValueError):
    """A controller was declared with bad parameters.

    The message names the part and the parameter, e.g.
    ``"admittance part 0: M must be > 0, got -1.0"``.
    """


class Observation(NamedTuple):
    """What the controller sees at one control tick (immutable; a NamedTuple because the loop
    builds one every tick and a frozen dataclass costs four times as much to construct).

    Attributes
    ----------
    t_s : float
        Time of the tick.
    x_m, v_m_s : float
        Plant position and velocity along +x.
    f_c_N : float
        Contact force on the plant along +x (negative when an obstacle on the +x side pushes).
    f_p_N : float
        Virtual force on the plant along +x, already computed by the sensor stage (``eq:fp``).
    xi_V : float
        Filtered proximity sensor output, for the virtual-elastic-force baselines.
    x_d_m, v_d_m_s, a_d_m_s2 : float
        Desired state from the trajectory planner.
    contact : bool
        The rig's contact flag, for the switching baselines.
    """

    t_s: float
    x_m: float
    v_m_s: float
    f_c_N: float
    f_p_N: float
    xi_V: float
    x_d_m: float
    v_d_m_s: float
    a_d_m_s2: float
    contact: bool


class Command(NamedTuple):
    """What the motor driver is told: a mode and a value (N for FORCE, m for POSITION, m/s for
    VELOCITY). Immutable; a NamedTuple, as `Observation`, because every tick builds one (a
    frozen dataclass costs three times as much)."""

    mode: DriverMode
    value: float


@runtime_checkable
class Controller(Protocol):
    """The interface the simulation loop relies on.

    ``n_parts`` is the number of admittance parts; ``signals()`` holds ``"part{i}_x_m"``,
    ``"part{i}_v_m_s"`` and ``"part{i}_a_m_s2"`` for each of them, plus controller-specific
    extras.
    """

    n_parts: int

    def reset(self, x0_m: float = 0.0, v0_m_s: float = 0.0) -> None:
        """Forget the past; the virtual objects start at the plant state (x0_m, v0_m_s)."""
        ...

    def step(self, obs: Observation, dt_s: float) -> Command:
        """One control tick of length ``dt_s``; the command is held until the next tick."""
        ...

    def signals(self) -> dict[str, float]:
        """Internal states of the last tick, for logging."""
        ...


def check_finite(part: str, name: str, value: float) -> float:
    """Return ``float(value)``; raise ControllerError naming ``part`` and ``name`` if not finite."""
    # A number, never a bool or text ("1"), however float() would read it.
    if isinstance(value, bool | str | bytes) or not isinstance(value, numbers.Real):
        raise ControllerError(f"{part}: {name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ControllerError(f"{part}: {name} must be finite, got {v}")
    if v != 0.0 and abs(v) < sys.float_info.min:  # a subnormal: no parameter is that small
        raise ControllerError(f"{part}: {name} must be 0 or at least {sys.float_info.min:.3g} "
                              f"in size, got {v!r}")
    return v + 0.0  # -0.0 is 0


def check_positive(part: str, name: str, value: float) -> float:
    """Return ``float(value)``; raise ControllerError unless it is finite and > 0."""
    v = check_finite(part, name, value)
    if v <= 0.0:
        raise ControllerError(f"{part}: {name} must be > 0, got {v}")
    return v


def check_nonnegative(part: str, name: str, value: float) -> float:
    """Return ``float(value)``; raise ControllerError unless it is finite and >= 0."""
    v = check_finite(part, name, value)
    if v < 0.0:
        raise ControllerError(f"{part}: {name} must be >= 0, got {v}")
    return v


def check_choice(part: str, name: str, value: object, allowed: tuple[str, ...]) -> str:
    """Return ``value``; raise ControllerError unless it is one of ``allowed``."""
    if value not in allowed:
        raise ControllerError(f"{part}: unknown {name} {value!r}; allowed: {', '.join(allowed)}")
    return str(value)
