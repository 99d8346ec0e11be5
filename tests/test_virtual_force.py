"""Tests of the virtual forces, alone and fed by the sensor chain (``eq:fp``, ``eq:fp2``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from paci_mujoco.control.virtual_force import ElasticVirtualForce, ViscousVirtualForce
from paci_mujoco.sensors.chain import SensorChainParams, build_chain

DT_S = 1e-3
FS_HZ = 10_000.0
BLOCK = 10
GP_N_S = 0.8

# eq:xi for the tests: xi = XI_CONTACT_V * alpha * (d_o / (d + d_o))^n (White gives 2 V at d = 0).
N_DIFF = 2.0
D_O_M = 5e-3
XI_CONTACT_V = 2.0
D0_M = 60e-3
SPEED_M_S = 0.3  # approaching: d(t) = d0 - v t
DARK_V = 0.05
PLATE_V = 0.3
N_SAMPLES = 1960  # until d = 1.2 mm


def _tau_s() -> float:
    # DC group delay of the 5th-order, 500 Hz Butterworth at 10 kHz (see test_sensor_chain.py).
    wc = 2.0 * FS_HZ * math.tan(math.pi * 500.0 / FS_HZ)
    return 1.0 / (wc * math.sin(math.pi / 10))


def _approach(alpha: float, *, residual_V: float, facing: int = 1):
    """Feed eq:xi for d(t) = d0 - v t through a noise-free chain and the viscous force."""
    t = np.arange(N_SAMPLES) / FS_HZ
    big_d = D0_M - SPEED_M_S * t + D_O_M
    raw = PLATE_V + XI_CONTACT_V * alpha * (D_O_M / big_d) ** N_DIFF
    chain = build_chain(
        SensorChainParams(dark_V=DARK_V, residual_V=residual_V),
        plate_and_dark_V=PLATE_V + DARK_V,
        rng=None,
        ideal=residual_V == 0.0,  # no noise either way (noise_sd_V = 0)
    )
    vf = ViscousVirtualForce(GP_N_S, facing=facing, dt_s=DT_S, xi_floor_V=1e-4, derivative="ratio")
    xi = np.empty(N_SAMPLES // BLOCK)
    f = np.empty(N_SAMPLES // BLOCK)
    for k, block in enumerate(raw.reshape(-1, BLOCK)):
        xi[k] = chain.process(block)[1][-1]
        f[k] = vf.update(xi[k])
    t_tick = (np.arange(N_SAMPLES // BLOCK) * BLOCK + BLOCK - 1) / FS_HZ
    return t_tick, xi, f


# --- the viscous force alone -----------------------------------------------------------------


def test_first_update_returns_zero():
    vf = ViscousVirtualForce(GP_N_S, facing=1, dt_s=DT_S, xi_floor_V=1e-3, derivative="ratio")
    assert vf.update(1.0) == 0.0
    assert vf.xi_dot_over_xi_1_s == 0.0


@pytest.mark.parametrize("facing", [1, -1])
def test_sign_pushes_away_from_an_approaching_object(facing):
    vf = ViscousVirtualForce(GP_N_S, facing=facing, dt_s=DT_S, xi_floor_V=1e-3,
                             derivative="ratio")
    vf.update(1.0)
    f = vf.update(1.1)  # xi rising: approaching
    ratio = 0.1 / (DT_S * 1.1)
    assert vf.xi_dot_over_xi_1_s == pytest.approx(ratio, rel=1e-12)
    assert f == pytest.approx(-facing * GP_N_S * ratio, rel=1e-12)
    assert math.copysign(1.0, f) == -facing
    f = vf.update(1.0)  # xi falling: receding, pulled toward the object
    assert f == pytest.approx(facing * GP_N_S * 0.1 / (DT_S * 1.0), rel=1e-12)
    assert vf.f_p_N == f


def test_below_the_floor_the_sensor_reads_nothing():
    floor = 1e-3
    vf = ViscousVirtualForce(GP_N_S, facing=1, dt_s=DT_S, xi_floor_V=floor, derivative="ratio")
    vf.update(0.0)
    for xi in (2e-4, -3e-4, 5e-4, 0.0):  # noise around zero output
        assert vf.update(xi) == 0.0
    f = vf.update(3e-3)  # crossing the floor: the difference starts at the floor
    assert f == pytest.approx(-GP_N_S * (3e-3 - floor) / (DT_S * 3e-3), rel=1e-12)
    vf.reset()
    vf.update(2e-3)
    f = vf.update(0.0)  # the denominator never drops below the floor
    assert f == pytest.approx(GP_N_S * (2e-3 - floor) / (DT_S * floor), rel=1e-12)


def test_symmetric_saturation():
    vf = ViscousVirtualForce(GP_N_S, facing=1, dt_s=DT_S, xi_floor_V=1e-3, saturation_N=5.0,
                             derivative="ratio")
    vf.update(1.0)
    assert vf.update(2.0) == -5.0  # unclipped: -400 N
    assert vf.update(1.0) == 5.0
    assert vf.update(1.001) == pytest.approx(-GP_N_S * 0.001 / (DT_S * 1.001), rel=1e-12)


@pytest.mark.parametrize("facing", [1, -1])
def test_repelling_only_saturation_disables_contact_preservation(facing):
    vf = ViscousVirtualForce(
        GP_N_S, facing=facing, dt_s=DT_S, xi_floor_V=1e-3, saturation_N=(0.0, math.inf),
        derivative="ratio",
    )
    vf.update(1.0)
    assert vf.update(1.1) == pytest.approx(-facing * GP_N_S * 0.1 / (DT_S * 1.1), rel=1e-12)
    assert vf.update(1.0) == 0.0  # receding: the attracting part is cut
    # The ratio is what the sensor saw, before saturation.
    assert vf.xi_dot_over_xi_1_s == pytest.approx(-0.1 / DT_S, rel=1e-12)


def test_reset_forgets_the_previous_sample():
    vf = ViscousVirtualForce(GP_N_S, facing=1, dt_s=DT_S, xi_floor_V=1e-3, derivative="ratio")
    vf.update(1.0)
    vf.update(1.2)
    vf.reset()
    assert vf.update(5.0) == 0.0


def test_invalid_arguments_are_rejected():
    with pytest.raises(ValueError):
        ViscousVirtualForce(GP_N_S, facing=0, dt_s=DT_S, xi_floor_V=1e-3)
    with pytest.raises(ValueError):
        ViscousVirtualForce(GP_N_S, facing=1, dt_s=DT_S, xi_floor_V=0.0)
    with pytest.raises(ValueError):
        ViscousVirtualForce(GP_N_S, facing=1, dt_s=DT_S, xi_floor_V=1e-3, saturation_N=(1.0, 0.0))
    with pytest.raises(ValueError):
        ElasticVirtualForce(1.0, facing=2)


@pytest.mark.parametrize("facing", [1, -1])
def test_elastic_force_grows_with_the_output_and_pushes_away(facing):
    ef = ElasticVirtualForce(3.0, facing=facing)
    assert ef.update(0.5) == pytest.approx(-facing * 1.5)
    assert ef.update(1.0) == pytest.approx(-facing * 3.0)


# --- fed by the chain: reflectance independence (eq:fp2) --------------------------------------


def test_viscous_force_is_independent_of_reflectance_and_follows_eq_fp2():
    results = {alpha: _approach(alpha, residual_V=0.0) for alpha in (1.0, 0.30, 0.541)}
    t, _, f_white = results[1.0]
    settled = t >= 0.02  # 20 time constants of the filter's slowest pole (about 1 ms)

    # The noise-free chain is linear and exact in alpha, and xi stays above the floor (>= 3.5 mV
    # for alpha = 0.3 at 60 mm): alpha cancels to rounding, far tighter than 1 %.
    for alpha in (0.30, 0.541):
        np.testing.assert_allclose(results[alpha][2][settled], f_white[settled], rtol=1e-9)

    # Oracle: eq:xi through the filter, taken as a pure delay by its DC group delay tau, and the
    # backward difference of eq:fp at the control rate. A Butterworth's response matches a pure
    # delay to second order in frequency (maximal flatness), so what is left is third order,
    # about 1e-4 at the closest point (d = 1.5 mm): 1e-3 is a safe bound.
    tau = _tau_s()
    big_d = D0_M - SPEED_M_S * (t - tau) + D_O_M
    expected = -GP_N_S * (1.0 - (big_d[1:] / big_d[:-1]) ** N_DIFF) / DT_S
    np.testing.assert_allclose(f_white[1:][settled[1:]], expected[settled[1:]], rtol=1e-3)

    # eq:fp2 itself, -G_p n d_dot / (d + d_o) along the push-away axis, at the delayed midpoint
    # of the difference: the backward difference (1 - xi_prev / xi) / dt falls short of the log
    # derivative by the factor (1 - e^-D) / D, about 1 - D / 2 with D = n v dt / (d + d_o).
    big_d_mid = D0_M - SPEED_M_S * (t - tau - DT_S / 2) + D_O_M
    fp2 = -GP_N_S * N_DIFF * SPEED_M_S / big_d_mid
    half_step = N_DIFF * SPEED_M_S * DT_S / (2 * big_d_mid)
    rel = f_white / fp2 - 1.0
    assert np.all(np.abs(rel[settled]) <= 1.05 * half_step[settled] + 1e-3)
    assert np.all(f_white[settled] < 0.0)  # facing +x: pushed toward -x


def test_viscous_force_sign_flips_with_facing():
    _, _, f_plus = _approach(1.0, residual_V=0.0, facing=1)
    _, _, f_minus = _approach(1.0, residual_V=0.0, facing=-1)
    np.testing.assert_array_equal(f_minus, -f_plus)


def test_residual_weakens_the_force_for_dark_objects():
    residual = 5e-3  # V; White's signal at 60 mm is 11.8 mV, alpha = 0.3's is 3.5 mV
    alphas = (1.0, 0.541, 0.30)
    with_res = {a: _approach(a, residual_V=residual) for a in alphas}
    ideal = {a: _approach(a, residual_V=0.0) for a in alphas}
    t = with_res[1.0][0]
    far = (t >= 0.02) & (D0_M - SPEED_M_S * t > 30e-3)

    mags = [np.abs(with_res[a][2][far]) for a in alphas]
    assert np.all(mags[0] > mags[1]) and np.all(mags[1] > mags[2])
    # At the farthest settled tick (d = 54 mm) the darkest object's force is clearly weaker: by
    # eq:xi with the residual, (0.3 xi / (0.3 xi + r)) / (xi / (xi + r)) = 0.62 there.
    assert mags[2][0] / mags[0][0] < 0.7

    # The chain is linear: xi_res = xi_ideal + r, so f_res = f_ideal * xi_ideal / (xi_ideal + r).
    for a in alphas:
        _, xi_ideal, f_ideal = ideal[a]
        np.testing.assert_allclose(
            with_res[a][2][1:], f_ideal[1:] * xi_ideal[1:] / (xi_ideal[1:] + residual), rtol=1e-9
        )
    # Without the residual the ordering is gone: the forces are equal.
    for a in alphas[1:]:
        np.testing.assert_allclose(ideal[a][2][far], ideal[1.0][2][far], rtol=1e-9)


@pytest.mark.parametrize("facing", [1, -1])
def test_the_default_log_difference_is_the_backward_difference_of_ln_xi(facing):
    vf = ViscousVirtualForce(GP_N_S, facing=facing, dt_s=DT_S, xi_floor_V=1e-3)
    assert vf.derivative == "log"
    vf.update(1.0)
    assert vf.update(1.1) == pytest.approx(-facing * GP_N_S * math.log(1.1) / DT_S, rel=1e-12)
    assert vf.xi_dot_over_xi_1_s == pytest.approx(math.log(1.1) / DT_S, rel=1e-12)
    # Below the floor the sample reads as the floor: from 3 mV down to "nothing" (1 mV).
    vf.update(3e-3)
    assert vf.update(1e-6) == pytest.approx(facing * GP_N_S * math.log(3.0) / DT_S, rel=1e-12)
