"""A plug-in controller: a PD force law that holds the plant at the desired position.

It drives the plant's motor in force mode with ``u = kp (x_d - x) + kd (v_d - v) + a_d m``, the
plain "stiff hold" a researcher compares an impact-reduction law against. It ignores the
virtual force, so the obstacle hits a plant that does not retreat.

Run it from the repository's top folder with

    paci-mujoco run examples/pd_hold.toml

The scenario names it as ``class = "pd_hold:PDHold"``; the module is found because it sits next
to the scenario file.
"""

from __future__ import annotations

from paci_mujoco import Command, DriverMode, Observation


class PDHold:
    """PD hold in force mode (the Controller protocol of paci_mujoco.control.base).

    Parameters
    ----------
    kp_N_m, kd_N_s_m
        Stiffness and damping of the hold, N/m and N s/m.
    m_kg
        Plant mass for the desired acceleration's feedforward, kg (0: none).
    """

    n_parts = 0  # no admittance parts (no virtual objects to log)

    def __init__(self, kp_N_m: float = 2000.0, kd_N_s_m: float = 60.0, m_kg: float = 0.5):
        if kp_N_m < 0 or kd_N_s_m < 0 or m_kg < 0:
            raise ValueError(f"PDHold gains must be >= 0, got kp_N_m={kp_N_m}, "
                             f"kd_N_s_m={kd_N_s_m}, m_kg={m_kg}")
        self.kp, self.kd, self.m = float(kp_N_m), float(kd_N_s_m), float(m_kg)
        self.u_N = 0.0

    def reset(self, x0_m: float = 0.0, v0_m_s: float = 0.0) -> None:
        self.u_N = 0.0

    def step(self, obs: Observation, dt_s: float) -> Command:
        self.u_N = (self.kp * (obs.x_d_m - obs.x_m) + self.kd * (obs.v_d_m_s - obs.v_m_s)
                    + self.m * obs.a_d_m_s2)
        return Command(DriverMode.FORCE, self.u_N)

    def signals(self) -> dict[str, float]:
        return {"u_N": self.u_N}
