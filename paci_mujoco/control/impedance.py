"""Impedance control part: the force command that gives the plant a desired impedance.

The plant is assumed to be ``eq:dynamics_plant``, m x'' = u + f_c, with m known as
``m_model_kg``. Around an equilibrium (x_v, v_v, a_v) (the last admittance part's output, or the
desired trajectory) the part computes u in one of three forms:

``"feedforward"`` (``eq:input_imp``)
    u = (m/M_i - 1) f_c + m a_v - (m/M_i) [D_i (v - v_v) + K_i (x - x_v)], which yields
    ``eq:dynamics_imp``: M_i (x'' - a_v) + D_i (v - v_v) + K_i (x - x_v) = f_c.
``"no_feedforward"`` (``eq:input_imp2``)
    the same without m a_v, which yields M_i x'' + D_i (v - v_v) + K_i (x - x_v) = f_c and the
    contact force of ``eq:sol_fc2`` / ``eq:init_fc2``.
``"mi_equals_m"`` (``eq:input_imp3``)
    ``"no_feedforward"`` with M_i = m: u = -D_i (v - v_v) - K_i (x - x_v); f_c is not needed.

With a wrong model mass the gains D_i, K_i still act as given; only the effective inertia of the
closed loop changes (to M_i m_true/m_model).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

from paci_mujoco.control.base import ControllerError, check_choice, check_positive
from paci_mujoco.control.parts import MassSpringDamper

FORMS = ("feedforward", "no_feedforward", "mi_equals_m")


@dataclasses.dataclass(frozen=True, slots=True)
class ImpedanceParams(MassSpringDamper):
    """Desired inertia M_i (kg), viscosity D_i (N s/m), stiffness K_i (N/m) of ``eq:dynamics_imp``.

    ``omega`` and ``zeta`` are omega_i and zeta_i as defined under ``eq:omega_i_condition1``.
    """

    _PART: ClassVar[str] = "impedance part"
    M: float
    D: float
    K: float


class ImpedancePart:
    """The impedance control part of PACIC (``eq:input_imp``, ``eq:input_imp2``, ``eq:input_imp3``).

    Parameters
    ----------
    params : ImpedanceParams
        M_i, D_i, K_i. For ``form="mi_equals_m"``, M_i must equal ``m_model_kg``.
    m_model_kg : float
        The plant mass m the controller assumes.
    form : {"feedforward", "no_feedforward", "mi_equals_m"}
        Which input law; see the module docstring.
    name : str
        Used in error messages.
    """

    __slots__ = ("params", "m_model_kg", "form", "name", "_c_fc", "_r", "_ff", "_rD", "_rK")

    def __init__(
        self,
        params: ImpedanceParams,
        m_model_kg: float,
        form: str = "mi_equals_m",
        *,
        name: str = "impedance part",
    ) -> None:
        params.validate(name)
        m = check_positive(name, "m_model_kg", m_model_kg)
        form = check_choice(name, "form", form, FORMS)
        if form == "mi_equals_m" and not math.isclose(params.M, m, rel_tol=1e-12):
            raise ControllerError(
                f"{name}: form 'mi_equals_m' (Eq. (21)) takes M = m_model_kg; "
                f"got M={params.M}, m_model_kg={m}"
            )
        self.params = params
        self.m_model_kg = m
        self.form = form
        self.name = name
        r = 1.0 if form == "mi_equals_m" else m / params.M
        self._r = r
        self._c_fc = r - 1.0
        self._ff = m if form == "feedforward" else 0.0
        self._rD = r * params.D
        self._rK = r * params.K

    def force(
        self,
        x: float,
        v: float,
        x_v: float,
        v_v: float,
        a_v: float,
        f_c: float,
        f_v: float = 0.0,
    ) -> float:
        """The force command u in N.

        Parameters
        ----------
        x, v : float
            Plant position (m) and velocity (m/s).
        x_v, v_v, a_v : float
            Equilibrium state: the virtual object (m, m/s, m/s^2).
        f_c : float
            Measured contact force on the plant (N), along +x.
        f_v : float
            An extra virtual force (N) added to the right-hand side of ``eq:dynamics_imp``
            (the virtual elastic force of the Sato et al. baseline); 0 for PACIC.
        """
        return (
            self._c_fc * f_c
            + self._r * f_v
            + self._ff * a_v
            - self._rD * (v - v_v)
            - self._rK * (x - x_v)
        )


__all__ = ["FORMS", "ImpedanceParams", "ImpedancePart"]
