"""The compiled sensing half of the tick (paci_mujoco.sim.compiled) against the NumPy path.

The NumPy path is the specification: every array of a run with the compiled tick must equal,
bit for bit, the same run with PACI_MUJOCO_JIT=0, for every branch the compiled code has (the
ADC's modes, clipping, the residual, no noise, both derivative forms, saturation, a plug-in
virtual force, an env's ticks). Skipped where Numba is not installed (the `fast` extra).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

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
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_compiled_tick_gives_the_numpy_paths_bits(monkeypatch, case):
    name, over = CASES[case]
    sim_on, on = _run(monkeypatch, True, name, over)
    sim_off, off = _run(monkeypatch, False, name, over)
    assert sim_on.compiled_tick, sim_on.compiled_tick_reason
    assert not sim_off.compiled_tick and compiled.ENV in sim_off.compiled_tick_reason
    _assert_same(on, off)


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
                        ("whatever", "auto")):
        monkeypatch.setenv(compiled.ENV, value)
        assert compiled.mode() == want, value
        assert compiled.enabled() == (want != "off")
    monkeypatch.delenv(compiled.ENV)
    assert compiled.mode() == "auto"
    previous = compiled.force("off")
    try:
        assert compiled.mode() == "off"
    finally:
        compiled.force(previous)
    with pytest.raises(ValueError, match="mode must be"):
        compiled.force("sometimes")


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
@given(st.lists(_floats, min_size=2, max_size=40, unique=True),
       st.lists(_floats, min_size=40, max_size=40),
       st.lists(st.one_of(_floats, st.just(math.nan), st.just(math.inf), st.just(-math.inf)),
                min_size=1, max_size=30),
       st.data())
def test_interp1_is_numpys_interp(xs, ys, points, data):
    """The compiled table look-up against np.interp: inside, outside, on the grid points."""
    k = compiled.kernels()
    xp = np.array(sorted(xs))
    fp = np.array(ys[:len(xp)])
    grid = data.draw(st.lists(st.sampled_from(list(xp)), max_size=5))
    x = np.array(points + grid, dtype=float)
    want = np.interp(x, xp, fp)
    got = np.array([k.interp1(float(v), xp, fp) for v in x])
    assert np.array_equal(got, want, equal_nan=True)
