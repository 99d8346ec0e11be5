"""Scenario validation and the command line as a user runs it."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from paci_mujoco.errors import UserError
from paci_mujoco.experiments.rows import SCENARIO_DIR
from paci_mujoco.scenario.load import load_scenario

SCENARIOS = sorted(SCENARIO_DIR.glob("*.toml"))


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "paci_mujoco.cli.main", *args],
                          capture_output=True,
                          text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.name for p in SCENARIOS])
def test_every_scenario_loads_and_accepts_the_documented_keys(path):
    sc = load_scenario(path, {"obstacle.color": "gray3", "obstacle.speed_m_s": -0.4,
                              "controller.gp": 0.4, "sensor.ideal": True})
    assert sc.obstacle.color == "gray3" and sc.sensor.ideal and sc.gp == 0.4


@pytest.mark.parametrize("over, words", [
    ({"obstacle.colour": "red"}, "unknown key 'obstacle.colour'"),
    ({"obstacle.color": "pink"}, "white, gray1"),
    ({"rig.obstacle_mass_kg": -1.0}, "obstacle_mass_kg"),
    ({"rig.timestep_s": 0.01}, "control period"),
    ({"obstacle.speed_m_s": "fast"}, "must be a number"),
    ({"sensor.ideal": 1}, "true or false"),
    ({"scenario.model": "missing.xml"}, "no such model file"),
    ({"scenario.situation": "e"}, "one of a, b, c, d"),
    ({"scenario.trials": 0}, r"'scenario.trials' must be an integer in \[1, "),
])
def test_bad_values_name_the_key(over, words):
    with pytest.raises(UserError, match=words):
        load_scenario(SCENARIO_DIR / "situation_c.toml", over)


def test_run_json_prints_the_documented_object():
    p = _cli("run", str(SCENARIO_DIR / "situation_c.toml"), "--trials", "2", "--json",
             "--set", "scenario.duration_s=0.45")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert set(doc) >= {"scenario", "overrides", "trials", "peak_force_mean_N", "peak_force_sd_N"}
    assert len(doc["trials"]) == 2
    assert set(doc["trials"][0]) >= {"seed", "peak_force_N", "precontact_displacement_m",
                                     "second_peak"}


def test_json_line_writes_every_non_finite_number_as_null():
    import numpy as np

    from paci_mujoco.cli.main import json_line

    doc = {"a": float("nan"), "b": [float("inf"), np.float64("nan"), np.float64(0.25), 1.5],
           "c": (-float("inf"), 2, True, None, "x"), "d": {"e": {"f": np.float64("-inf")}}}
    assert json_line(doc) == ('{"a": null, "b": [null, null, 0.25, 1.5], '
                              '"c": [null, 2, true, null, "x"], "d": {"e": {"f": null}}}')


@pytest.mark.parametrize("args", [
    ["run", "missing.toml"],
    ["run", str(SCENARIO_DIR / "situation_c.toml"), "--set", "obstacle.color=pink"],
    ["run", str(SCENARIO_DIR / "situation_c.toml"), "--set", "nonsense"],
    ["reproduce", "--jobs", "0"],
    ["nosuchcommand"],
])
def test_bad_input_gives_exit_2_and_one_line(args):
    p = _cli(*args)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "Traceback" not in p.stderr


def test_design_json_for_the_papers_choice():
    p = _cli("design", "--omega-i", "15", "--zeta-i", "1", "--json")
    d = json.loads(p.stdout)
    assert d["omega_a_min"] == pytest.approx(15 / 4) and d["omega_a_max"] == pytest.approx(7.5)
    assert d["satisfied"] and d["omega_a_min"] <= d["omega_a"] < d["omega_a_max"]


def test_a_bad_scenario_file_does_not_overwrite_an_existing_log(tmp_path: Path):
    good = tmp_path / "run.mcap"
    good.write_bytes(b"previous good log")
    p = _cli("run", str(SCENARIO_DIR / "situation_c.toml"), "--set", "obstacle.color=pink",
             "--mcap", str(good))
    assert p.returncode == 2
    assert good.read_bytes() == b"previous good log"


def test_an_interrupted_run_leaves_a_readable_log_marked_incomplete(tmp_path, monkeypatch):
    """Ctrl-C in the middle of `run --mcap`: exit 130; the log is finished, readable, marked
    incomplete, and beside the target under a name that says so."""
    from paci_mujoco.cli import main as cli
    from paci_mujoco.record.mcap_log import read_mcap
    from paci_mujoco.sim import loop as sim

    original = sim.Simulation._make_obstacle_program

    def make(self):  # the obstacle's program, made once per trial, raises at 50 ms
        program = original(self)

        def interrupt(compression_N, t):
            if t > 0.05:
                raise KeyboardInterrupt
            program(compression_N, t)

        return interrupt

    monkeypatch.setattr(sim.Simulation, "_make_obstacle_program", make)
    log = tmp_path / "run.mcap"
    log.write_bytes(b"a previous complete log")
    rc = cli.main(["run", str(SCENARIO_DIR / "situation_c.toml"), "--trials", "1",
                   "--mcap", str(log)])
    assert rc == 130
    assert log.read_bytes() == b"a previous complete log"
    r = read_mcap(tmp_path / "run.incomplete.mcap")
    assert r.meta["complete"] is False
    assert 0.04 < r.meas["t_s"][-1] < 0.06
    assert not list(tmp_path.glob("*.tmp*")) and not list(tmp_path.glob(".*"))


def test_inspect_rejects_a_file_that_is_not_a_recording(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not an mcap")
    p = _cli("inspect", str(bad))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


def test_every_scenario_key_is_documented():
    import dataclasses

    from paci_mujoco.rig.drivers import DriverGains
    from paci_mujoco.rig.model import RigParams
    from paci_mujoco.scenario.load import _SCENARIO_KEYS, ObstacleSpec, PlantSpec, SensorSpec

    text = (SCENARIO_DIR / "README.md").read_text()
    names = set(_SCENARIO_KEYS)
    for cls in (ObstacleSpec, PlantSpec, SensorSpec, RigParams, DriverGains):
        names |= {f.name for f in dataclasses.fields(cls)}
    missing = sorted(n for n in names if f"`{n}`" not in text and f".{n}`" not in text)
    assert not missing, missing
