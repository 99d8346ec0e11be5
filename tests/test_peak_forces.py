"""CI on measured peak forces against the paper (DESIGN.md Sec. 2): calibration rows within 5 %,
prediction rows within 25 %, one trial per condition. Rows this model does not reproduce are
strict xfails that say why, so the day they pass the suite says so."""

import pytest

from paci_mujoco.experiments import SCENARIO_DIR, paper_rows, run_rows, summarize
from paci_mujoco.materials import COLOR_NAMES

ROWS = {r.id: r for r in paper_rows(include_extensions=False)}
TOLERANCE = {"calibration": 0.05, "prediction": 0.25}
# Measured deviations and why (README, Results): the emulated sensor's reaction starts tens of
# mm away, so darker paints, seen later, react for a shorter time and land softer, the opposite
# of the paper's trend; and at -0.4 m/s the reduction is stronger than the paper's.
# docs/studies/residual_study.md: Gray3 flips only with a residual of 13-15 % of White's
# contact output or more, above the range of the one independent (Munsell) estimate.
NOT_REPRODUCED = {
    "table3/gray3": "sim 3.3 N vs paper 5.97 N: darker paints land softer here (reversed trend)",
    "table4/combined/-0.4": "sim 3.3 N vs paper 4.53 N (-27 %): stronger reduction at -0.4 m/s",
}


@pytest.fixture(scope="module")
def summary():
    rows = list(ROWS.values())
    return {e["id"]: e for e in summarize(rows, run_rows(rows, trials=1, jobs=2))["rows"]}


def _params():
    for row_id, row in ROWS.items():
        marks = [pytest.mark.xfail(strict=True, reason=NOT_REPRODUCED[row_id])] \
            if row_id in NOT_REPRODUCED else []
        yield pytest.param(row_id, id=f"{row.role}:{row_id}", marks=marks)


@pytest.mark.slow
@pytest.mark.parametrize("row_id", list(_params()))
def test_peak_force_within_tolerance_of_the_paper(summary, row_id):
    e = summary[row_id]
    assert all(e["contact"]), f"{row_id}: no contact"
    assert abs(e["sim_mean_N"] / e["paper_N"] - 1) < TOLERANCE[ROWS[row_id].role], e


@pytest.mark.slow
@pytest.mark.slow
def test_the_baseline_agrees_with_the_independent_1d_reference(summary):
    # Same calibrated numbers, no shared code (ideal servos, eq:xi, a different integrator).
    from paci_mujoco.analysis.reference_1d import Reference1D, impact_peak

    ref = impact_peak(Reference1D.from_calibration(gp_N_s=0.0)).peak_force_N
    assert summary["table3/none"]["sim_mean_N"] == pytest.approx(ref, rel=0.03)


@pytest.mark.xfail(strict=True, reason="reversed trend: darker paints land softer here")
def test_gray3_has_the_weakest_reduction(summary):
    peaks = {c: summary[f"table3/{c}"]["sim_mean_N"] for c in COLOR_NAMES}
    assert max(peaks, key=peaks.get) == "gray3"


@pytest.mark.slow
def test_fig9_with_the_sensor_the_force_rises_without_a_second_peak(summary):
    assert summary["fig9/combined"]["second_peak"] == [False]
    assert summary["fig9/contact"]["sim_mean_N"] > 4 * summary["fig9/combined"]["sim_mean_N"]


def test_scenarios_for_every_row_exist():
    for row in paper_rows():
        assert (SCENARIO_DIR / row.scenario).is_file(), row.scenario
