"""The compiled sensing half of the tick (paci_mujoco.sim.compiled) against the NumPy path.

The NumPy path is the specification: every array of a run with the compiled tick must equal,
bit for bit, the same run with PACI_MUJOCO_JIT=0, for every branch the compiled code has (the
ADC's modes, clipping, the residual, no noise, both derivative forms, saturation, a plug-in
virtual force, an env's ticks). Skipped where Numba is not installed (the `fast` extra).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

pytest.importorskip("numba", exc_type=ImportError)  # also a numba that refuses to import

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from paci_mujoco.errors import UserError  # noqa: E402
from paci_mujoco.paths import SCENARIO_DIR  # noqa: E402
from paci_mujoco.scenario.load import load_scenario  # noqa: E402
from paci_mujoco.sim import compiled  # noqa: E402
from paci_mujoco.sim.loop import Simulation  # noqa: E402

SHORT = {"scenario.duration_s": 0.8}


def _run(monkeypatch, jit: bool, name: str, over: dict, **kw):
    monkeypatch.setenv(compiled.ENV, "1" if jit else "0")
    sc = load_scenario(SCENARIO_DIR / f"{name}.toml", {**SHORT, **over})
    sim = Simulation(sc, seed=11, **kw)
    return sim, sim.run()


def _assert_same(a, b):
    for part in ("meas", "ctrl"):
        da, db = getattr(a, part), getattr(b, part)
        assert da.keys() == db.keys()
        for k in da:
            assert np.array_equal(np.asarray(da[k]), np.asarray(db[k]), equal_nan=True), (part, k)
    assert a.meta["contact_time_s"] == b.meta["contact_time_s"]


CASES = {
    "table3_white": ("table3_position_mode", {}),
    "table3_gray3": ("table3_position_mode", {"obstacle.color": "gray3"}),
    "table4_pacic": ("table4_pacic", {}),
    "fig9_pacic": ("fig9_trajectory", {"scenario.duration_s": 1.5}),
    "pacac": ("table4_pacac", {}),
    "ratio_derivative": ("table3_position_mode", {"sensor.fp_derivative": "ratio"}),
    "no_residual": ("table3_position_mode", {"sensor.residual_V": 0.0}),
    "no_noise": ("table3_position_mode", {"sensor.noise_sd_V": 0.0}),
    "ideal_sensor": ("table3_position_mode", {"sensor.ideal": True}),
    "no_adc": ("table3_position_mode", {"sensor.adc_lsb_V": None}),
    "saturated_fp": ("table3_position_mode", {"sensor.saturation_N": 5.0}),
    "detection_floor": ("table3_position_mode", {"sensor.floor_sigmas": 3.0}),
    # White at 10 V plus the plate goes over the ADC's +-10 V: the clipping branch
    "adc_clips": ("table3_position_mode", {"sensor.white_contact_V": 10.0,
                                           "obstacle.start_gap_m": 0.02, "controller.gp": 0.0}),
    # other blocks than 10 samples a tick
    "20_steps_a_tick": ("table4_pacic", {"scenario.control_rate_hz": 500.0}),
    "5_steps_a_tick": ("table4_pacic", {"scenario.control_rate_hz": 2000.0}),
    "2_steps_a_tick": ("table3_position_mode", {"rig.timestep_s": 5.0e-4}),
}
# One step a tick: here Numba's product of a 1-row block differs from NumPy's in the last bit,
# so the self-check refuses it and the NumPy path runs; the bits must match either way.
ANY_PATH = {"1_step_a_tick": ("table3_position_mode", {"rig.timestep_s": 1.0e-3,
                                                       "sensor.cutoff_hz": 200.0})}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_compiled_tick_gives_the_numpy_paths_bits(monkeypatch, case):
    name, over = CASES[case]
    sim_on, on = _run(monkeypatch, True, name, over)
    sim_off, off = _run(monkeypatch, False, name, over)
    assert sim_on.compiled_tick, sim_on.compiled_tick_reason
    assert not sim_off.compiled_tick and compiled.ENV in sim_off.compiled_tick_reason
    _assert_same(on, off)


@pytest.mark.parametrize("case", sorted(ANY_PATH))
def test_whichever_path_runs_it_gives_the_numpy_paths_bits(monkeypatch, case):
    name, over = ANY_PATH[case]
    _, on = _run(monkeypatch, True, name, over)
    _, off = _run(monkeypatch, False, name, over)
    _assert_same(on, off)


def test_the_stock_virtual_force_changed_after_construction_is_honoured(monkeypatch):
    """A script may re-tune the virtual force of a built simulation, or patch its class."""
    def tuned(jit):
        monkeypatch.setenv(compiled.ENV, "1" if jit else "0")
        sim = Simulation(load_scenario(SCENARIO_DIR / "table3_position_mode.toml", SHORT),
                         seed=4)
        sim.vf.gp_N_s *= 3.0
        sim.vf.xi_floor_V = 0.2
        return sim, sim.run()

    sim_on, on = tuned(True)
    _, off = tuned(False)
    assert sim_on.compiled_tick
    _assert_same(on, off)

    from paci_mujoco.control.virtual_force import ViscousVirtualForce

    stock = ViscousVirtualForce.update
    monkeypatch.setattr(ViscousVirtualForce, "update", lambda self, xi: 2.0 * stock(self, xi))
    sim_on, on = _run(monkeypatch, True, "table3_position_mode", {})
    _, off = _run(monkeypatch, False, "table3_position_mode", {})
    assert sim_on.compiled_tick
    _assert_same(on, off)


def test_a_virtual_force_that_raises_leaves_the_same_partial_result(monkeypatch):
    """The tick's samples count as processed before the virtual force runs (as before the
    compiled sensing): the partial results of both paths agree."""
    from paci_mujoco.control.virtual_force import ViscousVirtualForce

    stock = ViscousVirtualForce.update

    def failing(self, xi):
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls == 200:
            raise RuntimeError("virtual force failed")
        return stock(self, xi)

    monkeypatch.setattr(ViscousVirtualForce, "update", failing)
    parts = []
    for jit in (True, False):
        monkeypatch.setenv(compiled.ENV, "1" if jit else "0")
        sim = Simulation(load_scenario(SCENARIO_DIR / "table3_position_mode.toml", SHORT),
                         seed=4)
        with pytest.raises(RuntimeError, match="virtual force failed"):
            sim.run()
        parts.append(sim.partial_result())
    _assert_same(*parts)
    assert len(parts[0].meas["t_s"]) == 199 * 10 + 1


def test_a_numba_that_cannot_compile_leaves_the_numpy_path(monkeypatch):
    class Broken:
        def dot(self, *a):
            raise RuntimeError("LLVM is broken")

        sense_block = dot

    monkeypatch.setattr(compiled, "kernels", lambda: Broken())
    monkeypatch.setattr(compiled, "_checked", {})
    monkeypatch.setenv(compiled.ENV, "1")
    sim = Simulation(load_scenario(SCENARIO_DIR / "table3_position_mode.toml", SHORT))
    assert not sim.compiled_tick
    assert "numba is not usable (RuntimeError: LLVM is broken)" in sim.compiled_tick_reason
    sim.run()


def test_the_clipping_case_does_clip():
    sc = load_scenario(SCENARIO_DIR / "table3_position_mode.toml", {**SHORT,
                       **CASES["adc_clips"][1]})
    sim = Simulation(sc)
    plan = sim.chain.block_plan(sim.spt, sim._plate_V, float(np.max(np.abs(sim.pr._lut_V))))
    assert plan.clip and plan.q_max is not None
    r = sim.run()
    assert np.max(r.meas["xi_meas_V"]) >= 10.0 - sim.pr.params.plate_V - 1e-3


class _HalfForce:
    """A plug-in virtual force (not the stock class): the loop calls its update itself."""

    def __init__(self):
        self.calls = 0
        self.xi_dot_over_xi_1_s = math.nan

    def update(self, xi_V):
        self.calls += 1
        return -0.5 * xi_V

    def reset(self):
        self.calls = 0


def test_a_plug_in_virtual_force_is_called_every_tick_with_the_compiled_sensing(monkeypatch):
    vf_on, vf_off = _HalfForce(), _HalfForce()
    sim_on, on = _run(monkeypatch, True, "table3_position_mode", {}, virtual_force=vf_on)
    sim_off, off = _run(monkeypatch, False, "table3_position_mode", {}, virtual_force=vf_off)
    assert sim_on.compiled_tick
    assert vf_on.calls == vf_off.calls == sim_on.n_ticks
    _assert_same(on, off)


def test_advancing_in_pieces_keeps_the_rows_up_to_date(monkeypatch):
    """The compiled sensing copies a tick's rows from the sensor history in the next tick's
    call; `advance` still leaves every row of the ticks it ran in place."""
    monkeypatch.setenv(compiled.ENV, "1")
    sc = load_scenario(SCENARIO_DIR / "table4_pacic.toml", SHORT)
    whole = Simulation(sc, seed=3).run()
    sim = Simulation(sc, seed=3)
    sim.start()
    while not sim.done:
        sim.advance(7)
        part = sim.partial_result()
        n = len(part.meas["t_s"])
        for k in ("plant_x_m", "obstacle_x_m", "contact_force_N", "xi_filt_V"):
            assert np.array_equal(part.meas[k], whole.meas[k][:n]), k
    _assert_same(sim.finish(), whole)

    seen = []

    def chunk(s, a, b):  # a live viewer reads the rows between chunks
        part = s.partial_result()
        n = len(part.meas["t_s"])
        seen.append(n)
        assert np.array_equal(part.meas["contact_force_N"], whole.meas["contact_force_N"][:n])
        assert np.array_equal(part.meas["plant_effort_N"], whole.meas["plant_effort_N"][:n])

    sim = Simulation(sc, seed=3, on_chunk=chunk, chunk_ticks=13)
    assert sim.compiled_tick
    _assert_same(sim.run(), whole)
    assert len(seen) > 10


def test_env_ticks_with_the_compiled_sensing_match_the_numpy_path(monkeypatch):
    gym = pytest.importorskip("gymnasium")
    from paci_mujoco.env import ENV_ID  # registers the env

    def episode(jit):
        monkeypatch.setenv(compiled.ENV, "1" if jit else "0")
        env = gym.make(ENV_ID, scenario="table3_position_mode", episodes="fixed")
        obs, _ = env.reset(seed=5)
        used = env.unwrapped._sim.compiled_tick
        seen = [obs]
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape))
            seen.append(obs)
            done = term or trunc
        env.close()
        return np.array(seen), used

    on, used = episode(True)
    off, unused = episode(False)
    assert used and not unused
    assert np.array_equal(on, off)


def test_the_environment_variable_sets_the_mode(monkeypatch):
    for value, want in (("0", "off"), ("off", "off"), ("FALSE", "off"), (" no ", "off"),
                        ("1", "on"), ("On", "on"), ("yes", "on"), ("", "auto"),
                        ("AUTO", "auto")):
        monkeypatch.setenv(compiled.ENV, value)
        assert compiled.mode() == want, value
        assert compiled.enabled() == (want != "off")
    for value in ("maybe", "2", "of", "on!"):
        monkeypatch.setenv(compiled.ENV, value)
        with pytest.raises(UserError, match=f"{compiled.ENV}=.*must be 1, on"):
            compiled.mode()
    monkeypatch.delenv(compiled.ENV)
    assert compiled.mode() == "auto"
    previous = compiled.force("off")
    try:
        assert compiled.mode() == "off"
    finally:
        compiled.force(previous)
    with pytest.raises(ValueError, match="mode must be"):
        compiled.force("sometimes")


def test_a_bad_value_is_one_line_and_exit_status_2(tmp_path):
    import subprocess
    import sys

    env = {**os.environ, compiled.ENV: "sometimes"}
    p = subprocess.run([sys.executable, "-m", "paci_mujoco.cli.entry", "run", "situation_c",
                        "--trials", "1", "--set", "scenario.duration_s=0.05"],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "PACI_MUJOCO_JIT='sometimes'" in lines[0], p.stderr


def test_auto_compiles_once_the_process_has_run_enough_ticks(monkeypatch):
    """Loading Numba costs a process about a second: "auto" waits for AUTO_AFTER_TICKS."""
    monkeypatch.delenv(compiled.ENV, raising=False)
    monkeypatch.setattr(compiled, "_ticks_seen", 0)
    sc = load_scenario(SCENARIO_DIR / "table3_position_mode.toml", SHORT)
    first = Simulation(sc)
    assert not first.compiled_tick and first.compiled_tick_reason.startswith("auto")
    monkeypatch.setattr(compiled, "_ticks_seen", compiled.AUTO_AFTER_TICKS)
    later = Simulation(sc)
    assert later.compiled_tick, later.compiled_tick_reason
    _assert_same(later.run(), first.run())


_floats = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(_floats, min_size=2, max_size=40),  # repeated entries too
       st.lists(_floats, min_size=40, max_size=40),
       st.lists(st.one_of(_floats, st.just(math.nan), st.just(math.inf), st.just(-math.inf)),
                min_size=1, max_size=30),
       st.data())
def test_interp1_is_numpys_interp(xs, ys, points, data):
    """The compiled table look-up against np.interp: inside, outside, on the grid points."""
    k = compiled.kernels()
    xp = np.array(sorted(xs))
    fp = np.array(ys[:len(xp)])
    if xp[0] == xp[-1]:
        xp[-1] += 1.0  # np.interp needs an increasing table (repeats inside are allowed)
    grid = data.draw(st.lists(st.sampled_from(list(xp)), max_size=5))
    x = np.array(points + grid, dtype=float)
    want = np.interp(x, xp, fp)
    got = np.array([k.interp1(float(v), xp, fp) for v in x])
    assert np.array_equal(got, want, equal_nan=True)
