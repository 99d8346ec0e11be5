"""The validation boundary, no-contact and divergence handling, log safety and damaged logs.

The expected outcomes come from the issue's list of defects: each bad input must be refused
with one line naming its key, before anything is simulated."""

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

from paci_mujoco.errors import UserError
from paci_mujoco.paths import SCENARIO_DIR
from paci_mujoco.scenario.load import README_BEGIN, README_END, key_tables, load_scenario

PACIC = SCENARIO_DIR / "table4_pacic.toml"


def _cli(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "paci_mujoco.cli.main", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)


# (override, words the one line must hold): the defects of the issue, one by one.
BAD = [
    ({"controller.gp": -1.0}, "'controller.gp' must be a number in [0, 100]"),
    ({"controller.gp": float("nan")}, "'controller.gp'"),
    ({"controller.gp": 1e30}, "'controller.gp'"),
    ({"obstacle.speed_m_s": float("inf")}, "'obstacle.speed_m_s'"),
    ({"obstacle.speed_m_s": 1e30}, "'obstacle.speed_m_s'"),
    ({"obstacle.start_gap_m": float("nan")}, "'obstacle.start_gap_m'"),
    ({"obstacle.start_gap_m": 0.25}, "start on its rail"),
    ({"plant.start_x_m": 0.2}, "'plant.start_x_m' must be on the plant's rail"),
    ({"sensor.noise_sd_V": float("inf")}, "'sensor.noise_sd_V'"),
    ({"driver.plant_pr1_00_position_gain_1_s": float("nan")},
     "'driver.plant_pr1_00_position_gain_1_s'"),
    ({"driver.obstacle_pr1_01_velocity_gain_hz": float("nan")},
     "'driver.obstacle_pr1_01_velocity_gain_hz'"),
    ({"sensor.cutoff_hz": 5000.0}, "Nyquist"),
    ({"sensor.cutoff_hz": 6000.0}, "Nyquist"),
    ({"rig.timestep_s": 0}, "'rig.timestep_s' must be a number in [1e-06, 0.01]"),
    ({"rig.timestep_s": 5e-324}, "'rig.timestep_s' must be a number in [1e-06, 0.01]"),
    ({"scenario.control_rate_hz": 5e-324}, "'scenario.control_rate_hz'"),
    ({"scenario.control_rate_hz": 0.001}, "'scenario.control_rate_hz'"),
    ({"scenario.control_rate_hz": 3000.0}, "whole number of physics steps"),
    ({"sensor.n_rays": 100000000}, "'sensor.n_rays' must be an integer in [1, 4000]"),
    ({"scenario.duration_s": 1e6}, "'scenario.duration_s'"),
    ({"scenario.duration_s": 3000.0}, "buffers"),
    ({"scenario.trials": 1.5}, "'scenario.trials' must be an integer"),
    ({"scenario.trials": True}, "'scenario.trials' must be an integer"),
    ({"scenario.seed": 1.5}, "'scenario.seed' must be an integer"),
    ({"scenario.seed": -1}, "'scenario.seed'"),
    ({"scenario.duration_s": "1"}, "'scenario.duration_s' must be a number"),
    ({"scenario.duration_s": True}, "'scenario.duration_s' must be a number"),
    ({"sensor.n_rays": 400.0}, "'sensor.n_rays' must be an integer"),
    ({"rig.plant_mass_kg": True}, "'rig.plant_mass_kg' must be a number"),
    ({"controller.M_a": True}, "M_a must be a number"),
    ({"controller.M_a": "1"}, "M_a must be a number"),
    ({"controller.omega_a": float("nan")}, "'controller.omega_a' must be a finite number"),
    ({"obstacle.start_jitter_m": 0.2}, "'obstacle.start_jitter_m'"),
    # the names the user wrote, and the closest one to a typo
    ({"controller.omega_a": -5.0}, "omega_a must be > 0, got -5.0"),
    ({"controller.omega_a": 0.0}, "omega_a must be > 0, got 0.0"),
    ({"controller.gpp": 1.0}, "unknown key 'gpp' (did you mean 'gp'?)"),
    ({"obstacle.colour": "red"}, "unknown key 'obstacle.colour' (did you mean 'color'?)"),
    ({"controler.gp": 1.0}, "(did you mean 'controller'?)"),
    ({"rig.timestep_s": 3e-4}, "is 3.33333 steps of 'rig.timestep_s' = 0.0003 s; change either"),
]


@pytest.mark.parametrize("over, words", BAD, ids=[next(iter(o)) + "=" + repr(next(iter(
    o.values()))) for o, _ in BAD])
def test_bad_values_are_refused_naming_the_key(over, words):
    with pytest.raises(UserError) as e:
        load_scenario(PACIC, over)
    msg = str(e.value)
    assert words in msg and "\n" not in msg, msg


def test_text_in_the_scenario_table_a_binary_file_and_a_broken_model(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('scenario = "text"\n')
    with pytest.raises(UserError, match=r"\[scenario\] must be a table"):
        load_scenario(p)
    p.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(UserError, match="not a text file"):
        load_scenario(p)
    bad = tmp_path / "broken.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    p.write_text(PACIC.read_text().replace('[scenario]\n', '[scenario]\nmodel = "broken.xml"\n'))
    with pytest.raises(UserError, match="not a usable rig model"):
        load_scenario(p)


def test_readme_key_tables_are_generated_from_the_declarations():
    text = (SCENARIO_DIR / "README.md").read_text()
    a, b = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    assert text[a:b].strip() == key_tables().strip(), \
        "regenerate with: python -m paci_mujoco.scenario.load"


@pytest.mark.parametrize("args, words", [
    (["run", str(PACIC), "--trials", "0"], "--trials must be an integer in [1, 10000]"),
    (["run", str(PACIC), "--trials", "-1"], "--trials"),
    (["run", str(PACIC), "--seed", "-1"], "--seed"),
    (["run", str(PACIC), "--mcap", "."], "--mcap '.'"),
    (["run", str(PACIC), "--mcap", "sub"], "is a folder"),
    (["run", str(PACIC), "--mcap", "/dev/null"], "not a regular file"),
    (["run", str(PACIC), "--mcap", "no/such/folder/x.mcap"], "does not exist"),
    (["run", str(PACIC), "--set", "controller.gp=nan"], "'controller.gp'"),
    (["run", str(PACIC), "--nonsense"], "unrecognized arguments"),
])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, args, words):
    (tmp_path / "sub").mkdir()
    p = _cli(*args, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], p.stderr
    assert "paci-mujoco: paci-mujoco" not in lines[0]


CALIBRATION_FILES = {
    "empty.toml": ("", "holds none of [rig], [driver], [sensor], [nir_reflectance], so it is "
                       "not a calibration file"),
    "scenario.toml": (PACIC.read_text(), "unknown table [scenario]; a calibration file holds"),
    "typo.toml": ("[rig]\nobstacle_mas_kg = 0.3\n",
                  "unknown key 'rig.obstacle_mas_kg' (did you mean 'obstacle_mass_kg'?)"),
    "negative.toml": ("[rig]\nobstacle_mass_kg = -0.3\n",
                      "'rig.obstacle_mass_kg' must be a number in [0.05, 100], got -0.3"),
    "sensor.toml": ("[rig]\nobstacle_mass_kg = 0.3\n[sensor]\nresidual_V = -1\n",
                    "'sensor.residual_V' must be"),
    "nir.toml": ("[rig]\nobstacle_mass_kg = 0.3\n[nir_reflectance]\nwhite = 1.5\n",
                 "'nir_reflectance.white' must be a reflectance in (0, 1], got 1.5"),
    "paint.toml": ("[rig]\nobstacle_mass_kg = 0.3\n[nir_reflectance]\npink = 0.5\n",
                   "unknown key 'nir_reflectance.pink'"),
    "binary.toml": ("\x00\xff", "not valid TOML"),
}


@pytest.mark.parametrize("name", CALIBRATION_FILES)
def test_a_file_that_is_no_calibration_is_refused_naming_it(tmp_path, name):
    """Before, an empty file or a scenario given as --calibration silently ran the model's
    uncalibrated defaults (5.0 N instead of 3.88 N)."""
    text, words = CALIBRATION_FILES[name]
    (tmp_path / name).write_text(text)
    p = _cli("run", "table3_position_mode", "--trials", "1", "--calibration", name, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("paci-mujoco: calibration file "), p.stderr
    assert f"{tmp_path / name}: " in lines[0] and words in lines[0], lines[0]
    assert p.stdout == ""


def test_a_partial_calibration_file_is_read_over_the_packaged_one(tmp_path):
    """A key the file leaves out keeps the package's calibrated value: a file holding only the
    mass runs exactly as the packaged file with the mass changed and the damping following it
    (c = 2 zeta sqrt(k mu), zeta = 0.04, mu the tables' reduced mass)."""
    import math
    import re
    import tomllib

    from paci_mujoco.scenario.calibration import CALIBRATION_FILE

    (tmp_path / "part.toml").write_text("[rig]\nobstacle_mass_kg = 0.3\n")
    full = CALIBRATION_FILE.read_text()
    k = tomllib.loads(full)["rig"]["contact_stiffness_N_m"]
    mu = 0.3 * 0.5 / (0.3 + 0.5)
    c = 2.0 * 0.04 * math.sqrt(k * mu)
    full, n_mass = re.subn(r"(?m)^obstacle_mass_kg = .*$", "obstacle_mass_kg = 0.3", full)
    full, n_damp = re.subn(r"(?m)^contact_damping_N_s_m = .*$", f"contact_damping_N_s_m = {c!r}",
                           full)
    assert n_mass == n_damp == 1
    (tmp_path / "full.toml").write_text(full)
    runs = [json.loads(_cli("run", "table3_position_mode", "--trials", "1", "--json",
                            "--calibration", name, cwd=tmp_path).stdout)["trials"]
            for name in ("part.toml", "full.toml")]
    assert runs[0] == runs[1]
    p = _cli("run", "table3_position_mode", "--calibration", "nofile.toml", cwd=tmp_path)
    assert p.returncode == 2
    assert p.stderr.strip() == "paci-mujoco: --calibration nofile.toml: no such calibration file"


def test_an_unknown_scenario_name_suggests_the_closest_and_the_list():
    p = _cli("run", "table4_pacik")
    assert p.returncode == 2
    assert p.stderr.strip() == (
        "paci-mujoco: table4_pacik: no such scenario file, nor a shipped scenario of that name "
        "(did you mean 'table4_pacic'?); `paci-mujoco scenarios` lists them")


def test_bare_command_prints_help_and_every_option_has_help():
    from paci_mujoco.cli.main import build_parser

    p = _cli()
    assert p.returncode == 0 and "usage: paci-mujoco" in p.stdout
    parser = build_parser()
    subs = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    missing = [f"{name} {a.dest}" for name, sp in subs.choices.items() for a in sp._actions
               if a.help is None]
    assert not missing, missing


def test_no_contact_is_null_in_json_and_said_in_words():
    """A receding obstacle (+0.3 m/s) never touches: no peak (the force sensor's start-up
    reading of the attachment's inertia is not a contact)."""
    args = ["run", str(PACIC), "--trials", "2", "--set", "obstacle.speed_m_s=0.3",
            "--set", "scenario.duration_s=0.3"]
    p = _cli(*args, "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout, parse_constant=lambda c: pytest.fail(f"JSON holds {c}"))
    assert all(t["peak_force_N"] is None and t["contact_time_s"] is None for t in doc["trials"])
    assert doc["peak_force_mean_N"] is None and doc["peak_force_sd_N"] is None
    p = _cli(*args)
    assert "no contact within duration_s" in p.stdout and " N," not in p.stdout


def test_a_diverged_run_stops_with_one_line_and_no_result(tmp_path):
    from paci_mujoco.record.mcap_log import read_mcap

    p = _cli("run", str(PACIC), "--trials", "1", "--json", "--set", "rig.timestep_s=0.0005",
             "--set", "sensor.cutoff_hz=200", "--set", "rig.contact_stiffness_N_m=1e8",
             "--mcap", str(tmp_path / "d.mcap"))
    assert p.returncode == 1 and p.stdout == "", p.stdout
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "diverged at t = " in lines[0] and "contact_compliance" in lines[0]
    # The log keeps what came before the divergence, never the rows MuJoCo made after its reset.
    r = read_mcap(tmp_path / "d.incomplete.mcap")
    t_div = r.meta["diverged_at_s"]
    assert r.meta["complete"] is False and r.meas["t_s"].size > 0
    t = r.meas["t_s"]
    assert t.max() < t_div and (t.size < 2 or bool((t[1:] > t[:-1]).all()))


def _good_log(tmp_path: Path) -> Path:
    log = tmp_path / "run.mcap"
    p = _cli("run", str(PACIC), "--trials", "1", "--set", "scenario.duration_s=0.2",
             "--mcap", str(log))
    assert p.returncode == 0, p.stderr
    return log


def test_bit_flips_anywhere_are_found_by_the_crcs(tmp_path):
    from paci_mujoco.record.mcap_log import read_mcap

    log = _good_log(tmp_path)
    read_mcap(log)
    data = log.read_bytes()
    rng = random.Random(7)
    flipped = tmp_path / "flip.mcap"
    for _ in range(12):
        d = bytearray(data)
        pos = rng.randrange(len(d))
        d[pos] ^= 1 << rng.randrange(8)
        flipped.write_bytes(bytes(d))
        with pytest.raises(UserError) as e:
            read_mcap(flipped)
        assert "\n" not in str(e.value), str(e.value)
    p = _cli("inspect", str(flipped))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "Traceback" not in p.stderr


def test_a_multi_trial_run_replaces_an_earlier_set_and_prints_every_path(tmp_path):
    for k in range(4):  # an earlier run of 4 trials, and a stale incomplete log
        (tmp_path / f"run_trial{k}.mcap").write_bytes(b"old")
    (tmp_path / "run_trial1.incomplete.mcap").write_bytes(b"old")
    p = _cli("run", str(PACIC), "--trials", "2", "--set", "scenario.duration_s=0.1",
             "--mcap", "run.mcap", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert sorted(q.name for q in tmp_path.iterdir()) == ["run_trial0.mcap", "run_trial1.mcap"]
    assert "wrote run_trial0.mcap, run_trial1.mcap" in p.stdout


def test_a_one_trial_run_leaves_files_named_like_trials_alone(tmp_path):
    """X_trialK.mcap may be the user's own (an earlier `--mcap X_trial3.mcap`): only a run of
    several trials, which writes such names itself, replaces that set."""
    for k in range(3):
        (tmp_path / f"run_trial{k}.mcap").write_bytes(b"old")
    (tmp_path / "run.incomplete.mcap").write_bytes(b"an earlier interrupted run")
    p = _cli("run", str(PACIC), "--trials", "1", "--set", "scenario.duration_s=0.05", "--mcap",
             "run.mcap", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert sorted(q.name for q in tmp_path.iterdir()) == [
        "run.mcap", "run_trial0.mcap", "run_trial1.mcap", "run_trial2.mcap"]


def test_an_interrupted_multi_trial_run_keeps_the_earlier_complete_set(tmp_path, monkeypatch):
    from paci_mujoco.cli import main as cli
    from paci_mujoco.record.mcap_log import read_mcap
    from paci_mujoco.sim import loop as sim

    for k in range(3):
        (tmp_path / f"run_trial{k}.mcap").write_bytes(b"old complete")
    original = sim.Simulation._make_obstacle_program

    def make(self):  # Ctrl-C in the middle of the second trial
        program = original(self)

        def interrupt(compression_N, t):
            if self.seed == 201 and t > 0.05:
                raise KeyboardInterrupt
            program(compression_N, t)

        return interrupt

    monkeypatch.setattr(sim.Simulation, "_make_obstacle_program", make)
    monkeypatch.chdir(tmp_path)
    rc = cli.main(["run", str(PACIC), "--trials", "3", "--set", "scenario.duration_s=0.1",
                   "--set", "scenario.seed=200", "--mcap", "run.mcap"])
    assert rc == 130
    names = sorted(q.name for q in tmp_path.iterdir())
    assert names == ["run_trial0.incomplete.mcap", "run_trial0.mcap", "run_trial1.incomplete.mcap",
                     "run_trial1.mcap", "run_trial2.mcap"], names
    assert all((tmp_path / f"run_trial{k}.mcap").read_bytes() == b"old complete"
               for k in range(3))
    assert read_mcap(tmp_path / "run_trial1.incomplete.mcap").meta["complete"] is False


def _unused_display() -> str:
    """A display number with no X server socket here (":99" is xvfb-run's default)."""
    from pathlib import Path

    n = 87
    while Path(f"/tmp/.X11-unix/X{n}").exists() or Path(f"/tmp/.X{n}-lock").exists():
        n += 1
    return f":{n}"


@pytest.mark.parametrize("display", ["", _unused_display()])
def test_viewer_without_a_reachable_display_says_so_and_goes_on(display):
    import os

    env = dict(os.environ, DISPLAY=display, WAYLAND_DISPLAY="")
    p = subprocess.run([sys.executable, "-m", "paci_mujoco.cli.main", "run", str(PACIC), "--trials",
                        "1", "--viewer", "--set", "scenario.duration_s=0.1"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--viewer" in lines[0] and "without the viewer" in lines[0]
    assert "no contact within duration_s" in p.stdout


@pytest.mark.parametrize("axis, words", [
    ('{ start = 0.0, stop = 1.0, num = 1000000000 }', "too many"),
    ('{ start = 0.0, stop = nan, num = 3 }', "finite numbers"),
    ('[0.0, nan]', "'controller.gp'"),
])
def test_sweep_sizes_and_values_are_checked_before_anything_runs(tmp_path, axis, words):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'[sweep]\nscenario = "{SCENARIO_DIR / "table3_position_mode.toml"}"\n'
                     f'[axes]\n"controller.gp" = {axis}\n')
    p = _cli("sweep", str(sweep), "--out", str(tmp_path / "t.csv"), timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], p.stderr
    assert not (tmp_path / "t.csv").exists()


def test_sweep_out_onto_a_file_that_is_not_its_table_leaves_it_untouched(tmp_path):
    png = tmp_path / "plot.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    before = png.read_bytes()
    p = _cli("sweep", str(SCENARIO_DIR / "sweeps" / "gp_color.toml"), "--out", str(png),
             "--png", str(tmp_path / "p.png"))
    assert p.returncode == 2 and "is not this sweep's results table" in p.stderr, p.stderr
    assert png.read_bytes() == before


def test_reproduce_out_is_replaced_as_one_unit_or_not_at_all(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("the previous report")
    p = _cli("reproduce", "--quick", "--out", str(out), "--jobs", "0")
    assert p.returncode == 2
    assert (out / "report.md").read_text() == "the previous report"
    (tmp_path / "afile").write_text("x")
    p = _cli("reproduce", "--quick", "--out", str(tmp_path / "afile"))
    assert p.returncode == 2 and "is a file" in p.stderr
    for given in (".", ".."):  # the working folder and those above it are never an --out
        p = _cli("reproduce", "--quick", "--out", given, cwd=out)
        assert p.returncode == 2 and "working folder" in p.stderr, p.stderr
    assert sorted(q.name for q in out.iterdir()) == ["report.md"]


def test_replaced_folder_swaps_whole_or_leaves_the_old_one(tmp_path):
    from paci_mujoco.outputs import ReplacedFolder

    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("old")
    with pytest.raises(KeyboardInterrupt), ReplacedFolder(out) as stage:
        (stage / "report.md").write_text("half")
        raise KeyboardInterrupt
    assert (out / "report.md").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with ReplacedFolder(out) as stage:
        (stage / "report.md").write_text("new")
    assert (out / "report.md").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
