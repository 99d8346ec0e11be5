"""The independent 1D reference against closed forms (its cross-check with the rig is in
test_peak_forces.py)."""

import math

import pytest

from paci_mujoco.analysis.reference_1d import Reference1D, impact_peak

BARE = dict(obstacle_mass_kg=0.3, contact_stiffness_N_m=1.0e4, contact_damping_N_s_m=0.0)


@pytest.mark.parametrize("friction_N", [0.0, 1.0])
def test_impact_on_a_rigid_plant_matches_the_spring_mass_closed_form(friction_N):
    # Energy: m v^2 / 2 = k x^2 / 2 + f x, so the peak force is k x = sqrt(f^2 + k m v^2) - f.
    ref = Reference1D(**BARE, obstacle_friction_N=friction_N, gp_N_s=0.0, dt_s=1.0e-5)
    k, m, v = BARE["contact_stiffness_N_m"], BARE["obstacle_mass_kg"], 0.3
    expected = math.sqrt(friction_N**2 + k * m * v**2) - friction_N
    out = impact_peak(ref)
    assert out.peak_force_N == pytest.approx(expected, rel=2e-3)
    assert out.contact_time_s == pytest.approx(0.100 / 0.3, abs=1e-4)


def test_with_the_ideal_sensor_the_reflectance_cancels():
    # eq:fp2: with xi = alpha g(d) and no floor or residual, f_p does not depend on alpha.
    ref = Reference1D(**BARE, floor_V=1e-9, start_gap_m=0.05)
    peaks = [impact_peak(ref, a).peak_force_N for a in (1.0, 0.5, 0.3)]
    assert max(peaks) / min(peaks) - 1 < 1e-6
    assert peaks[0] < 0.5 * impact_peak(Reference1D(**BARE, gp_N_s=0.0)).peak_force_N


def test_a_floor_makes_a_darker_paint_react_later():
    ref = Reference1D(**BARE, floor_V=0.06)
    bright, dark = impact_peak(ref, 1.0), impact_peak(ref, 0.3)
    # The plant's retreat before contact is shorter for the paint the floor hides longer.
    assert abs(dark.precontact_displacement_m) < abs(bright.precontact_displacement_m)
