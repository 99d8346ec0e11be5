"""Admittance and impedance parts (``eq:dynamics_adm``, ``eq:input_imp*``) and the base types."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from paci_mujoco.control.base import Command, ControllerError, Observation
from paci_mujoco.control.impedance import ImpedanceParams, ImpedancePart
from paci_mujoco.control.modes import DriverMode
from paci_mujoco.control.parts import AdmittanceParams, AdmittancePart

DT = 1e-3


def run_part(part: AdmittancePart, forces, refs=None):
    """Feed a force sequence (held over each tick) and return x, v, a per tick."""
    n = len(forces)
    out = np.empty((n, 3))
    for k in range(n):
        xr, vr, ar = refs[k] if refs is not None else (0.0, 0.0, 0.0)
        part.update(xr, vr, ar, float(forces[k]))
        out[k] = part.x, part.v, part.a
    return out


# -- parameters --------------------------------------------------------------------------------


def test_from_omega_zeta_round_trip():
    p = AdmittanceParams.from_omega_zeta(2.0, 5.0, 0.7)
    assert p.D == pytest.approx(2 * 0.7 * 5.0 * 2.0, rel=1e-15)
    assert p.K == pytest.approx(25.0 * 2.0, rel=1e-15)
    assert p.omega == pytest.approx(5.0, rel=1e-14)
    assert p.zeta == pytest.approx(0.7, rel=1e-14)
    q = ImpedanceParams.from_omega_zeta(0.5, 15.0, 1.0)
    assert (q.M, q.D, q.K) == pytest.approx((0.5, 15.0, 112.5), rel=1e-15)
    assert AdmittanceParams(1.0, 3.0, 0.0).zeta == math.inf


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (AdmittanceParams(-1.0, 1.0, 1.0), "admittance part 3: M must be > 0, got -1.0"),
        (AdmittanceParams(0.0, 1.0, 1.0), "admittance part 3: M must be > 0, got 0.0"),
        (AdmittanceParams(1.0, -2.0, 1.0), "admittance part 3: D must be >= 0, got -2.0"),
        (AdmittanceParams(1.0, 1.0, -5.0), "admittance part 3: K must be >= 0, got -5.0"),
        (AdmittanceParams(1.0, math.nan, 1.0), "admittance part 3: D must be finite"),
    ],
)
def test_bad_admittance_parameters_name_part_and_parameter(params, message):
    with pytest.raises(ControllerError, match=message.replace("(", r"\(")):
        AdmittancePart(params, name="admittance part 3")


def test_from_omega_zeta_rejects_negative_values_and_a_zero_frequency():
    with pytest.raises(ControllerError, match="admittance part 1: omega must be > 0"):
        AdmittanceParams.from_omega_zeta(1.0, -5.0, -1.0, part="admittance part 1")
    with pytest.raises(ControllerError, match="zeta must be >= 0"):
        ImpedanceParams.from_omega_zeta(1.0, 5.0, -1.0)
    with pytest.raises(ControllerError, match="omega must be > 0, got 0.0"):
        ImpedanceParams.from_omega_zeta(1.0, 0.0, 1.0)
    with pytest.raises(ControllerError, match="M must be > 0"):
        AdmittanceParams.from_omega_zeta(-1.0, 5.0, 1.0)
    assert issubclass(ControllerError, ValueError)


# -- admittance part: exact discretization -----------------------------------------------------


def test_step_response_matches_critically_damped_closed_form():
    """Force step F from t = 0: e(t) = F/K [1 - (1 + w t) e^{-w t}], e'(t) = F/M t e^{-w t}."""
    M, w, F = 1.0, 5.0, -0.7
    part = AdmittancePart(AdmittanceParams.from_omega_zeta(M, w, 1.0), DT)
    out = run_part(part, np.full(2000, F))
    t = np.arange(2000) * DT
    K = w * w * M
    np.testing.assert_allclose(out[:, 0], F / K * (1 - (1 + w * t) * np.exp(-w * t)), atol=1e-15)
    np.testing.assert_allclose(out[:, 1], F / M * t * np.exp(-w * t), atol=1e-14)
    # a = e'' = F/M (1 - w t) e^{-w t}; at tick k the acceleration already sees f_k.
    np.testing.assert_allclose(out[:, 2], F / M * (1 - w * t) * np.exp(-w * t), atol=1e-12)


def test_zoh_input_matches_scipy_lsim():
    """Underdamped part, arbitrary held force: the continuous system's response to the same
    zero-order-hold input (scipy.signal.lsim with interp=False) at every tick."""
    M, w, z = 2.0, 8.0, 0.2
    p = AdmittanceParams.from_omega_zeta(M, w, z)
    rng = np.random.default_rng(0)
    f = np.repeat(rng.normal(size=60), 25)  # changes every 25 ticks
    t = np.arange(f.size) * DT
    out = run_part(AdmittancePart(p, DT), f)
    sys = scipy.signal.lti([1.0], [p.M, p.D, p.K])
    _, y, _ = scipy.signal.lsim(sys, f, t, interp=False)
    sys_v = scipy.signal.lti([1.0, 0.0], [p.M, p.D, p.K])
    _, yv, _ = scipy.signal.lsim(sys_v, f, t, interp=False)
    scale = np.max(np.abs(y))
    np.testing.assert_allclose(out[:, 0], y, atol=1e-9 * scale)
    np.testing.assert_allclose(out[:, 1], yv, atol=1e-9 * np.max(np.abs(yv)))


def test_acceleration_matches_scipy_lsim():
    """a_k is the acceleration right after t_k, when f_k starts to act: the output of
    s^2/(M s^2 + D s + K), whose feedthrough 1/M passes the held force at once."""
    p = AdmittanceParams.from_omega_zeta(1.0, 5.0, 1.0)
    t = np.arange(3000) * DT
    f = np.sin(3.0 * t)
    out = run_part(AdmittancePart(p, DT), f)
    sys_a = scipy.signal.lti([1.0, 0.0, 0.0], [p.M, p.D, p.K])
    _, ya, _ = scipy.signal.lsim(sys_a, f, t, interp=False)
    np.testing.assert_allclose(out[:, 2], ya, atol=1e-9 * np.max(np.abs(ya)))


def test_reference_adds_exactly():
    """x_v = x_r + e: the error does not depend on the reference, whatever it does."""
    p = AdmittanceParams.from_omega_zeta(1.0, 5.0, 1.0)
    t = np.arange(1500) * DT
    refs = np.stack([0.1 * np.sin(2 * t), 0.2 * np.cos(2 * t), -0.4 * np.sin(2 * t)], axis=1)
    f = np.where(t > 0.3, -1.0, 0.0)
    moving = run_part(AdmittancePart(p, DT), f, refs)
    still = run_part(AdmittancePart(p, DT), f)
    np.testing.assert_allclose(moving - refs, still, atol=1e-15)
    # Without force the part sits exactly on its reference.
    np.testing.assert_array_equal(run_part(AdmittancePart(p, DT), np.zeros(1500), refs), refs)


def test_set_dt_rediscretizes_exactly():
    M, w, F, dt = 1.0, 5.0, 1.0, 5e-4
    part = AdmittancePart(AdmittanceParams.from_omega_zeta(M, w, 1.0), DT)
    part.set_dt(dt)
    out = run_part(part, np.full(2000, F))
    t = np.arange(2000) * dt
    np.testing.assert_allclose(out[:, 0], F / 25.0 * (1 - (1 + w * t) * np.exp(-w * t)), atol=1e-15)
    with pytest.raises(ControllerError, match="dt_s must be > 0"):
        part.set_dt(0.0)


def test_reset_sets_the_error_state():
    """A part released from (sigma, nu) moves as eq:sol_y: (eta t + sigma) e^{-w t}."""
    w, sigma, nu = 5.0, 0.01, -0.2
    part = AdmittancePart(AdmittanceParams.from_omega_zeta(1.0, w, 1.0), DT)
    part.reset(sigma, nu)
    out = run_part(part, np.zeros(1000))
    t = np.arange(1000) * DT
    np.testing.assert_allclose(
        out[:, 0], ((nu + w * sigma) * t + sigma) * np.exp(-w * t), atol=1e-15
    )


# -- impedance part --------------------------------------------------------------------------


STATES = np.random.default_rng(1).normal(size=(20, 6))  # x, v, x_v, v_v, a_v, f_c


@pytest.mark.parametrize("m_model", [0.5, 0.4])
def test_closed_loop_equations(m_model):
    """With the plant m x'' = u + f_c (eq:dynamics_plant, true mass 0.5 kg):
    feedforward gives eq:dynamics_imp, no_feedforward drops the a_v term, mi_equals_m is the
    latter with M_i = m; a model error scales only the inertia, by m_true/m_model."""
    m_true = 0.5
    ff = ImpedancePart(ImpedanceParams(1.2, 7.0, 90.0), m_model, "feedforward")
    nf = ImpedancePart(ImpedanceParams(1.2, 7.0, 90.0), m_model, "no_feedforward")
    eq = ImpedancePart(ImpedanceParams(m_model, 7.0, 90.0), m_model, "mi_equals_m")
    inertia = 1.2 * m_true / m_model
    for x, v, xv, vv, av, fc in STATES:
        acc = (ff.force(x, v, xv, vv, av, fc) + fc) / m_true
        np.testing.assert_allclose(
            inertia * acc - 1.2 * av + 7.0 * (v - vv) + 90.0 * (x - xv), fc, atol=1e-12
        )
        acc = (nf.force(x, v, xv, vv, av, fc) + fc) / m_true
        np.testing.assert_allclose(inertia * acc + 7.0 * (v - vv) + 90.0 * (x - xv), fc, atol=1e-12)
        acc = (eq.force(x, v, xv, vv, av, fc) + fc) / m_true
        np.testing.assert_allclose(m_true * acc + 7.0 * (v - vv) + 90.0 * (x - xv), fc, atol=1e-12)


def test_mi_equals_m_is_eq_input_imp3():
    imp = ImpedancePart(ImpedanceParams.from_omega_zeta(0.5, 15.0, 1.0), 0.5, "mi_equals_m")
    # u = -D_i (v - v_v) - K_i (x - x_v), no f_c, no a_v.
    assert imp.force(0.01, 0.2, 0.0, 0.1, 9.0, 5.0) == pytest.approx(
        -15.0 * 0.1 - 112.5 * 0.01, rel=1e-15
    )


def test_virtual_force_enters_like_contact_force():
    """f_v is added to the right-hand side of eq:dynamics_imp (Sato et al. baseline)."""
    m = 0.5
    imp = ImpedancePart(ImpedanceParams(1.0, 4.0, 50.0), m, "feedforward")
    x, v, xv, vv, av, fc, fv = 0.01, -0.1, 0.0, 0.05, 0.3, -1.0, 0.7
    acc = (imp.force(x, v, xv, vv, av, fc, fv) + fc) / m
    assert 1.0 * (acc - av) + 4.0 * (v - vv) + 50.0 * (x - xv) == pytest.approx(fc + fv, rel=1e-12)


def test_bad_impedance_parameters():
    with pytest.raises(ControllerError, match="impedance part: unknown form 'bogus'"):
        ImpedancePart(ImpedanceParams(0.5, 1.0, 1.0), 0.5, "bogus")
    with pytest.raises(ControllerError, match="impedance part: m_model_kg must be > 0"):
        ImpedancePart(ImpedanceParams(0.5, 1.0, 1.0), -0.5, "feedforward")
    with pytest.raises(ControllerError, match="impedance part: D must be >= 0, got -1.0"):
        ImpedancePart(ImpedanceParams(0.5, -1.0, 1.0), 0.5)
    with pytest.raises(ControllerError, match="takes M = m_model_kg"):
        ImpedancePart(ImpedanceParams(1.0, 1.0, 1.0), 0.5, "mi_equals_m")


# -- base types --------------------------------------------------------------------------------


def test_observation_and_command_are_frozen():
    obs = Observation(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)
    cmd = Command(DriverMode.FORCE, 1.0)
    with pytest.raises(AttributeError):  # a NamedTuple's fields cannot be set
        obs.x_m = 1.0  # type: ignore[misc]
    with pytest.raises(AttributeError):  # Command too
        cmd.value = 2.0  # type: ignore[misc]
    assert not hasattr(obs, "__dict__")  # slots
