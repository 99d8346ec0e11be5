"""Smooth-transition theory of Sec. III-B/C and the design helper of Sec. VI-A.

After contact f_p = 0, so the first admittance part's deviation y = x_v - x_d moves freely
(``eq:eq_y``). With zeta_a = 1 (critical damping, assumed throughout) it is
y = (eta t + sigma) exp(-omega_a t) (``eq:sol_y``), eta = nu + omega_a sigma, where
sigma = y(0) and nu = y'(0) are the deviation and its rate at contact, and t is the time from
contact. The contact force then carries the transient f_tra (``eq:ftra``), whose extremum time
t_ex (``eq:tex``) decides whether the force overshoots on its way to the contact impedance.

Two typos in the paper, handled here:

- ``eq:dftra`` and ``eq:ddftra`` write ``(D_i omega_a - K_i)`` with the closing brace misplaced
  (``D_{\\mathrm{i}}\\omega_{\\mathrm{a} - K_{\\mathrm{i}}}``); the derivative of ``eq:ftra`` is
  exp(-omega_a t) [-omega_a A eta t + A eta + omega_a (D_i nu + K_i sigma)], A = D_i omega_a - K_i.
- the exponent of f_tra''(t_ex) is -1 - omega_a (D_i nu + K_i sigma) / (A eta) (= -omega_a t_ex),
  not -1 - (D_i nu + K_i sigma) / (omega_a A eta); its sign (``eq:ddtra_tex``) is unaffected.

On ``eq:init_fc`` / ``eq:init_fc2``: they follow from ``eq:sol_fc`` / ``eq:sol_fc2`` at t = 0 with
x(0) = x_v(0) and x'(0) = x_v'(0) only; a_c is the plant's acceleration right after contact,
x''(0+), which in general differs from x_v''(0) (were they equal, ``eq:init_fc`` would be 0).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # scipy.signal takes most of a second to import: only where it is used
    import scipy.signal


def eta(omega_a: float, sigma_m: float, nu_m_s: float) -> float:
    """eta = nu + omega_a sigma of ``eq:sol_y`` (m/s)."""
    return nu_m_s + omega_a * sigma_m


def free_response(
    t_s: ArrayLike, omega_a: float, sigma_m: float, nu_m_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y, y', y'') after contact: ``eq:sol_y``, ``eq:sol_dy``, ``eq:sol_ddy`` (zeta_a = 1)."""
    t = np.asarray(t_s, dtype=float)
    h = eta(omega_a, sigma_m, nu_m_s)
    ex = np.exp(-omega_a * t)
    y = (h * t + sigma_m) * ex
    dy = (-omega_a * h * t + nu_m_s) * ex
    ddy = (omega_a**2 * h * t - omega_a * (h + nu_m_s)) * ex
    return y, dy, ddy


def f_tra(
    t_s: ArrayLike, *, D_i: float, K_i: float, omega_a: float, sigma_m: float, nu_m_s: float
) -> np.ndarray:
    """The transient contact force of ``eq:ftra`` (N), t_s from contact.

    exp(-omega_a t) [(D_i omega_a - K_i) eta t - D_i nu - K_i sigma]; it is -D_i y' - K_i y.
    """
    t = np.asarray(t_s, dtype=float)
    h = eta(omega_a, sigma_m, nu_m_s)
    A = D_i * omega_a - K_i
    return np.exp(-omega_a * t) * (A * h * t - D_i * nu_m_s - K_i * sigma_m)


def f_tra_initial(*, D_i: float, K_i: float, sigma_m: float, nu_m_s: float) -> float:
    """f_tra(0) = -D_i nu - K_i sigma (N)."""
    return -D_i * nu_m_s - K_i * sigma_m


def f_tra_final() -> float:
    """f_tra(inf) = 0 (N)."""
    return 0.0


def df_tra(
    t_s: ArrayLike, *, D_i: float, K_i: float, omega_a: float, sigma_m: float, nu_m_s: float
) -> np.ndarray:
    """Time derivative of f_tra (``eq:dftra``, brace typo corrected), N/s."""
    t = np.asarray(t_s, dtype=float)
    h = eta(omega_a, sigma_m, nu_m_s)
    A = D_i * omega_a - K_i
    C = D_i * nu_m_s + K_i * sigma_m
    return np.exp(-omega_a * t) * (-omega_a * A * h * t + A * h + omega_a * C)


def ddf_tra(
    t_s: ArrayLike, *, D_i: float, K_i: float, omega_a: float, sigma_m: float, nu_m_s: float
) -> np.ndarray:
    """Second time derivative of f_tra (``eq:ddftra``, brace typo corrected), N/s^2."""
    t = np.asarray(t_s, dtype=float)
    h = eta(omega_a, sigma_m, nu_m_s)
    A = D_i * omega_a - K_i
    C = D_i * nu_m_s + K_i * sigma_m
    return np.exp(-omega_a * t) * (omega_a**2 * A * h * t - 2.0 * omega_a * A * h - omega_a**2 * C)


def t_ex(*, D_i: float, K_i: float, omega_a: float, sigma_m: float, nu_m_s: float) -> float:
    """Time from contact of f_tra's extremum, ``eq:tex`` (s); ``math.inf`` when
    (D_i omega_a - K_i) eta = 0 (f_tra is then a plain exponential, no extremum)."""
    den = (D_i * omega_a - K_i) * eta(omega_a, sigma_m, nu_m_s)
    if den == 0.0:
        return math.inf
    return 1.0 / omega_a + (D_i * nu_m_s + K_i * sigma_m) / den


def has_extremum_after_contact(
    *, D_i: float, K_i: float, omega_a: float, sigma_m: float, nu_m_s: float
) -> bool:
    """True when f_tra has a local maximum or minimum after contact: 0 < t_ex < inf."""
    te = t_ex(D_i=D_i, K_i=K_i, omega_a=omega_a, sigma_m=sigma_m, nu_m_s=nu_m_s)
    return 0.0 < te < math.inf


def omega_a_range(omega_i: float, zeta_i: float) -> tuple[float, float]:
    """The half-open range [omega_i/(4 zeta_i), omega_i/(2 zeta_i)) of ``eq:omega_a_condition_best``
    (rad/s): omega_a in it means no extremum of f_tra after contact, whatever the initial state
    (with sigma, nu, eta of one sign, ``fig:situations``)."""
    if not (omega_i > 0.0 and zeta_i > 0.0):
        raise ValueError(f"omega_i and zeta_i must be > 0, got {omega_i}, {zeta_i}")
    return omega_i / (4.0 * zeta_i), omega_i / (2.0 * zeta_i)


def omega_i_range(zeta_i: float, omega_a: float) -> tuple[float, float]:
    """The half-open range (2 zeta_i omega_a, 4 zeta_i omega_a] of ``eq:omega_i_condition_best``."""
    return 2.0 * zeta_i * omega_a, 4.0 * zeta_i * omega_a


def check_design(omega_i: float, zeta_i: float, omega_a: float) -> bool:
    """Whether (omega_i, zeta_i, omega_a) satisfy ``eq:omega_a_condition_best`` (zeta_a = 1)."""
    lo, hi = omega_a_range(omega_i, zeta_i)
    return lo <= omega_a < hi


def contact_force(
    t_s: ArrayLike,
    *,
    x_m: ArrayLike,
    v_m_s: ArrayLike,
    a_m_s2: ArrayLike,
    x_d_m: ArrayLike,
    v_d_m_s: ArrayLike,
    a_d_m_s2: ArrayLike,
    M_i: float,
    D_i: float,
    K_i: float,
    omega_a: float,
    sigma_m: float,
    nu_m_s: float,
    feedforward: bool = False,
) -> np.ndarray:
    """Contact force after contact for a given plant motion (x, x', x'') and desired state.

    ``feedforward=True``: ``eq:sol_fc`` (input law ``eq:input_imp``); ``False``: ``eq:sol_fc2``
    (``eq:input_imp2``, and ``eq:sol_fc3`` with M_i = m for ``eq:input_imp3``).
    """
    t = np.asarray(t_s, dtype=float)
    x, v, a = (np.asarray(q, dtype=float) for q in (x_m, v_m_s, a_m_s2))
    xd, vd, ad = (np.asarray(q, dtype=float) for q in (x_d_m, v_d_m_s, a_d_m_s2))
    h = eta(omega_a, sigma_m, nu_m_s)
    ex = np.exp(-omega_a * t)
    if feedforward:
        base = M_i * (a - ad) + D_i * (v - vd) + K_i * (x - xd)
        tra = ex * (
            -(M_i * omega_a**2 - D_i * omega_a + K_i) * h * t
            + (M_i * omega_a * (h + nu_m_s) - D_i * nu_m_s - K_i * sigma_m)
        )
        return base + tra
    base = M_i * a + D_i * (v - vd) + K_i * (x - xd)
    return base + f_tra(t, D_i=D_i, K_i=K_i, omega_a=omega_a, sigma_m=sigma_m, nu_m_s=nu_m_s)


def init_fc(
    *, M_i: float, a_c_m_s2: float, a_d0_m_s2: float, omega_a: float, sigma_m: float, nu_m_s: float
) -> float:
    """f_c(0) with feedforward, ``eq:init_fc``: M_i (a_c - x_d''(0)) + M_i omega_a (eta + nu)."""
    return M_i * (a_c_m_s2 - a_d0_m_s2) + M_i * omega_a * (eta(omega_a, sigma_m, nu_m_s) + nu_m_s)


def init_fc2(*, M_i: float, a_c_m_s2: float) -> float:
    """f_c(0) without feedforward, ``eq:init_fc2`` (``eq:init_fc3`` with M_i = m): M_i a_c."""
    return M_i * a_c_m_s2


def transfer_functions(
    M_a: float, D_a: float, K_a: float, M_i: float, D_i: float, K_i: float
) -> tuple[scipy.signal.lti, scipy.signal.lti]:
    """X/F_p and X/F_c of ``eq:Laplace_X_final``: 1/(M_a s^2 + D_a s + K_a) and
    1/(M_i s^2 + D_i s + K_i)."""
    import scipy.signal

    return (
        scipy.signal.lti([1.0], [M_a, D_a, K_a]),
        scipy.signal.lti([1.0], [M_i, D_i, K_i]),
    )


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """A recommended admittance part for smooth transition (Sec. VI-A, step 2).

    ``margin`` is the fraction of the admissible interval [omega_a_min, omega_a_max) that must lie
    between omega_a and each end: with w = omega_a_max - omega_a_min,
    omega_a_min + margin w <= omega_a <= omega_a_max - margin w (and omega_a < omega_a_max).
    ``relative_position`` is (omega_a - omega_a_min) / w; ``satisfied`` says whether omega_a meets
    ``eq:omega_a_condition_best`` with that margin. M_i = m_kg (``eq:input_imp3``) for D_i, K_i.
    """

    m_kg: float
    omega_i: float
    zeta_i: float
    omega_a_min: float
    omega_a_max: float
    omega_a: float
    zeta_a: float
    margin: float
    M_a: float
    D_a: float
    K_a: float
    D_i: float
    K_i: float
    relative_position: float
    satisfied: bool

    def as_dict(self) -> dict:
        """Plain dict (for JSON) with keys "omega_i", "zeta_i", "omega_a_min", "omega_a_max",
        "omega_a", "zeta_a", "margin", "satisfied", and the other fields."""
        return dataclasses.asdict(self)


def _check(name: str, value: float, lo: float, lo_open: bool) -> float:
    v = float(value)
    if not math.isfinite(v) or v < lo or (lo_open and v == lo):
        rel = ">" if lo_open else ">="
        raise ValueError(f"design: {name} must be finite and {rel} {lo}, got {value}")
    return v


def design_admittance(
    m_kg: float,
    omega_i: float,
    zeta_i: float,
    margin: float = 0.2,
    M_a: float = 1.0,
    *,
    omega_a: float | None = None,
) -> DesignResult:
    """Design the admittance part so that ``eq:omega_a_condition_best`` holds with a margin.

    Parameters
    ----------
    m_kg : float
        Plant mass (M_i = m, ``eq:input_imp3``); sets D_i, K_i in the result.
    omega_i, zeta_i : float
        Contact impedance, designed first (Sec. VI-A, step 1).
    margin : float
        In [0, 0.5): the fraction of the admissible interval kept on each side (see
        `DesignResult`).
    M_a : float
        Admittance inertia; D_a = 2 omega_a M_a (zeta_a = 1), K_a = omega_a^2 M_a.
    omega_a : float, optional
        A candidate to check; by default the middle of the interval, 3 omega_i / (8 zeta_i),
        which has the largest margin.
    """
    m_kg = _check("m_kg", m_kg, 0.0, True)
    omega_i = _check("omega_i", omega_i, 0.0, True)
    zeta_i = _check("zeta_i", zeta_i, 0.0, True)
    margin = _check("margin", margin, 0.0, False)
    if margin >= 0.5:
        raise ValueError(f"design: margin must be < 0.5, got {margin}")
    M_a = _check("M_a", M_a, 0.0, True)
    lo, hi = omega_a_range(omega_i, zeta_i)
    w = hi - lo
    wa = 0.5 * (lo + hi) if omega_a is None else _check("omega_a", omega_a, 0.0, True)
    rel = (wa - lo) / w
    # Compare with a little slack so that e.g. omega_a = 5, omega_i = 15 (rel 1/3) passes
    # margin = 1/3 despite rounding.
    eps = 1e-12
    satisfied = check_design(omega_i, zeta_i, wa) and margin - eps <= rel <= 1.0 - margin + eps
    return DesignResult(
        m_kg=m_kg,
        omega_i=omega_i,
        zeta_i=zeta_i,
        omega_a_min=lo,
        omega_a_max=hi,
        omega_a=wa,
        zeta_a=1.0,
        margin=margin,
        M_a=M_a,
        D_a=2.0 * wa * M_a,
        K_a=wa * wa * M_a,
        D_i=2.0 * zeta_i * omega_i * m_kg,
        K_i=omega_i * omega_i * m_kg,
        relative_position=rel,
        satisfied=bool(satisfied),
    )


__all__ = [
    "DesignResult",
    "check_design",
    "contact_force",
    "ddf_tra",
    "design_admittance",
    "df_tra",
    "eta",
    "f_tra",
    "f_tra_final",
    "f_tra_initial",
    "free_response",
    "has_extremum_after_contact",
    "init_fc",
    "init_fc2",
    "omega_a_range",
    "omega_i_range",
    "t_ex",
    "transfer_functions",
]
