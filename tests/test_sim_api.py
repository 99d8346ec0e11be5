"""The stepping API of `Simulation` (start / advance / finish) and the injected parts.

The reference is `Simulation(reference_loop=True)`, the loop as it was before: a Python callback
at every physics step. Every array of the history loop must be bit-identical to it.
"""

import mujoco
import numpy as np
import pytest

from paci_mujoco.control.base import Command
from paci_mujoco.control.modes import DriverMode
from paci_mujoco.experiments.rows import SCENARIO_DIR
from paci_mujoco.scenario.load import load_scenario
from paci_mujoco.sim.loop import Simulation

SHORT = {"scenario.duration_s": 0.25}

# Mirrored situations, a multi-part chain, noise and ADC on, a hold-mode obstacle.
CASES = [
    ("situation_c.toml", {"controller.gp": 0.8}),
    ("situation_a.toml", {"controller.gp": 0.8}),
    ("table4_pacic.toml", {"obstacle.color": "gray2"}),
    ("fujiki_serial.toml", {}),
    ("table3_position_mode.toml", {"obstacle.start_gap_m": 0.03}),
    ("situation_b.toml", {}),
    ("table4_pacac.toml", {"sensor.noise_sd_V": 0.003}),
    ("baseline_sato.toml", {}),
    ("baseline_guadarrama.toml", {}),
]


def _sc(name, over=None):
    return load_scenario(SCENARIO_DIR / name, {**SHORT, **(over or {})})


def _assert_same(a, b):
    assert a.meas.keys() == b.meas.keys()
    assert a.ctrl.keys() == b.ctrl.keys()
    for k in a.meas:
        assert np.array_equal(a.meas[k], b.meas[k]), k
    for k in a.ctrl:
        assert np.array_equal(a.ctrl[k], b.ctrl[k]), k
    assert a.meta["complete"] and b.meta["complete"]


@pytest.mark.parametrize(("name", "over"), CASES)
def test_run_is_bit_identical_to_the_reference_loop(name, over):
    ref = Simulation(_sc(name, over), trial=1, reference_loop=True).run()
    new = Simulation(_sc(name, over), trial=1).run()
    _assert_same(ref, new)


def test_advancing_in_uneven_steps_gives_the_same_run():
    sc = _sc("table4_pacic.toml")
    ref = Simulation(sc, reference_loop=True).run()
    sim = Simulation(sc)
    sim.start()
    sizes = [1, 0, 7, 1, 30, 123]
    k = 0
    while not sim.done:
        n = sim.advance(sizes[k % len(sizes)])
        assert n == min(sizes[k % len(sizes)], sim.n_ticks - (sim._ticks_done - n))
        assert mujoco.get_mjcb_control() is None  # installed only while stepping
        k += 1
    assert sim.advance(5) == 0
    _assert_same(ref, sim.finish())


def test_advance_returns_fewer_ticks_at_the_end():
    sim = Simulation(_sc("situation_c.toml"))
    sim.start()
    assert sim.advance(sim.n_ticks - 3) == sim.n_ticks - 3
    assert not sim.done
    assert sim.advance(10) == 3
    assert sim.done
    assert sim.advance(10) == 0
    assert sim.finish().meta["complete"]


def test_observation_and_virtual_force_of_the_last_tick():
    sim = Simulation(_sc("situation_c.toml", {"controller.gp": 0.8}))
    assert sim.observation is None
    sim.start()
    sim.advance(120)
    obs = sim.observation
    assert obs.t_s == pytest.approx(119e-3, abs=1e-12)
    r = sim.partial_result()
    assert obs.f_p_N == sim.f_p_N == r.ctrl["f_p_N"][119]
    assert obs.xi_V == r.ctrl["xi_V"][119]
    assert obs.x_m == r.meas["plant_x_m"][1190]  # situation (c): controller frame = world


class _Recorder:
    """A controller of its own: holds the plant at a fixed position, logs what it saw."""

    n_parts = 0

    def __init__(self, x_m):
        self.x_m = x_m
        self.seen = []
        self.resets = []

    def reset(self, x0_m=0.0, v0_m_s=0.0):
        self.resets.append((x0_m, v0_m_s))

    def step(self, obs, dt_s):
        self.seen.append(obs)
        return Command(DriverMode.POSITION, self.x_m + 1e-6 * len(self.seen))

    def signals(self):
        return {}


def test_an_injected_controller_replaces_the_scenarios():
    sc = _sc("table4_pacic.toml")
    ctl = _Recorder(0.0)
    r = Simulation(sc, controller=ctl).run()
    assert ctl.resets == [(sc.plant.start_x_m, 0.0)]
    assert len(ctl.seen) == r.ctrl["t_s"].size
    np.testing.assert_array_equal(r.ctrl["u"], 1e-6 * np.arange(1, len(ctl.seen) + 1))
    assert not any(k.startswith("part") for k in r.ctrl)  # n_parts = 0: no part channels
    assert set(r.ctrl["plant_mode"]) == {float(DriverMode.POSITION)}


class _ConstantForce:
    def __init__(self, f):
        self.f = f
        self.xi_dot_over_xi_1_s = -1.5
        self.inputs = []
        self.resets = 0

    def update(self, xi_V):
        self.inputs.append(xi_V)
        return self.f

    def reset(self):
        self.resets += 1


def test_an_injected_virtual_force_replaces_eq_fp():
    vf = _ConstantForce(0.125)
    ctl = _Recorder(0.0)
    r = Simulation(_sc("situation_c.toml"), virtual_force=vf, controller=ctl).run()
    assert vf.resets == 1
    np.testing.assert_array_equal(r.ctrl["f_p_N"], 0.125)
    np.testing.assert_array_equal(r.ctrl["xi_dot_over_xi_1_s"], -1.5)
    assert [o.f_p_N for o in ctl.seen] == [0.125] * len(ctl.seen)
    np.testing.assert_array_equal(vf.inputs, r.ctrl["xi_V"])  # it sees the filtered xi


class _FlatLaw:
    def __init__(self, v):
        self.v = v
        self.calls = 0

    def object_output_V(self, gaps_m):
        self.calls += 1
        return np.full(np.shape(gaps_m), self.v)


def test_an_injected_sensor_law_replaces_the_ray_table():
    sc = _sc("situation_c.toml", {"sensor.ideal": True})
    law = _FlatLaw(0.3)
    sim = Simulation(sc, sensor_law=law)
    r = sim.run()
    assert law.calls > 0
    p = sim.pr.params
    np.testing.assert_allclose(r.meas["xi_raw_V"], 0.3 + p.plate_V + p.dark_V, rtol=1e-12)
    # Constant light through the ideal chain: the calibrated output is the object's part.
    np.testing.assert_allclose(r.meas["xi_filt_V"], 0.3, rtol=1e-9)


class _Boom(RuntimeError):
    pass


class _Exploding(_Recorder):
    def step(self, obs, dt_s):
        if len(self.seen) == 40:
            raise _Boom("controller failed")
        return super().step(obs, dt_s)


def test_the_callback_is_removed_when_a_controller_raises_in_advance():
    assert mujoco.get_mjcb_control() is None
    sim = Simulation(_sc("situation_c.toml"), controller=_Exploding(0.0))
    sim.start()
    sim.advance(10)
    assert mujoco.get_mjcb_control() is None
    with pytest.raises(_Boom):
        sim.advance(100)
    assert mujoco.get_mjcb_control() is None
    assert sim.done
    with pytest.raises(RuntimeError, match="failed"):
        sim.advance(1)
    part = sim.finish()
    assert part.meta["complete"] is False
    assert part.ctrl["t_s"].size == 40


def test_a_callback_installed_before_is_restored():
    def other(m, d):
        pass

    sim = Simulation(_sc("situation_c.toml", {"scenario.duration_s": 0.02}))
    mujoco.set_mjcb_control(other)
    try:
        sim.run()
        assert mujoco.get_mjcb_control() is other
    finally:
        mujoco.set_mjcb_control(None)


def test_stepping_out_of_order_is_refused():
    sim = Simulation(_sc("situation_c.toml", {"scenario.duration_s": 0.02}))
    with pytest.raises(RuntimeError, match="start"):
        sim.advance(1)
    sim.start()
    with pytest.raises(RuntimeError, match="already started"):
        sim.start()
    truncated = sim.finish()  # before done: the partial result, marked incomplete
    assert truncated.meta["complete"] is False


def test_reference_sensor_and_a_sensor_law_do_not_combine():
    with pytest.raises(ValueError, match="sensor_law"):
        Simulation(_sc("situation_c.toml"), reference_sensor=True, sensor_law=_FlatLaw(0.1))


def test_streaming_and_ray_logging_give_the_same_run_on_both_loops():
    """Chunks for a live viewer and the 50 Hz ray log: the same arrays, the same rays."""
    sc = _sc("table4_pacic.toml")
    seen = {True: [], False: []}
    out = {}
    for ref in (True, False):
        def on_chunk(sim, a, b, ref=ref):
            seen[ref].append((a, b, sim.partial_result().meas["xi_filt_V"].copy()))
        out[ref] = Simulation(sc, reference_loop=ref, rays_rate_hz=50.0, on_chunk=on_chunk,
                              chunk_ticks=13).run()
    _assert_same(out[True], out[False])
    for k in out[True].rays:
        assert np.array_equal(out[True].rays[k], out[False].rays[k], equal_nan=True), k
    assert [(a, b) for a, b, _ in seen[True]] == [(a, b) for a, b, _ in seen[False]]
    for (_, _, x), (_, _, y) in zip(seen[True], seen[False], strict=True):
        assert np.array_equal(x, y)


def test_the_history_loop_calls_python_once_per_tick():
    """The tick runs once per 1 kHz tick, not at every 10 kHz step, and no control callback is
    installed for it (it runs before the state's mj_step; the virtual force is updated once in
    each tick)."""
    sim = Simulation(_sc("situation_c.toml"))
    calls = []
    original = sim.vf.update

    def counting(xi):
        calls.append(sim.rig.data.time)
        assert mujoco.get_mjcb_control() is None
        return original(xi)

    sim.vf.update = counting
    sim.run()
    assert len(calls) == sim.n_ticks
    np.testing.assert_allclose(np.diff(calls), sim.period, rtol=1e-9)


def test_an_adc_that_saturates_keeps_its_clipping_and_both_loops_agree():
    """The lean tick skips the ADC's clipping only where no sample can reach full scale; here
    White at 10 V plus the plate goes over the +-10 V range."""
    sc = _sc("table3_position_mode.toml", {"sensor.white_contact_V": 10.0,
                                           "obstacle.start_gap_m": 0.02, "controller.gp": 0.0,
                                           "scenario.duration_s": 0.3})
    sim = Simulation(sc)
    cells = dict(zip(sim._kernel.__code__.co_freevars,
                     (c.cell_contents for c in sim._kernel.__closure__), strict=True))
    assert cells["clip"] is True
    new = sim.run()
    ref = Simulation(sc, reference_loop=True).run()
    _assert_same(ref, new)
    assert new.meas["xi_raw_V"].max() + sim.pr.params.dark_V > 10.0  # it did saturate


def test_the_tick_skips_mj_step1_only_where_joint_sensors_are_the_rows_state():
    """The rig's position and velocity sensors are joint sensors: their columns are qpos and
    qvel (the tick runs before mj_step). A model with any other position-stage sensor keeps the
    mj_step1 / mj_step2 split (None)."""
    from paci_mujoco.sim.loop import _joint_sensor_columns

    sim = Simulation(_sc("situation_c.toml"))
    m = sim.rig.model
    cols = _joint_sensor_columns(m)
    assert cols is not None
    for col, vel, adr in cols:
        sid = next(s for s in range(m.nsensor) if int(m.sensor_adr[s]) == col)
        jid = int(m.sensor_objid[sid])
        assert vel == (int(m.sensor_type[sid]) == int(mujoco.mjtSensor.mjSENS_JOINTVEL))
        assert adr == int(m.jnt_dofadr[jid] if vel else m.jnt_qposadr[jid])
    d = sim.rig.data
    mujoco.mj_forward(m, d)  # sensordata of this state: each joint column equals its source
    for col, vel, adr in cols:
        assert d.sensordata[col] == (d.qvel[adr] if vel else d.qpos[adr])
    other = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint name='j' type='slide'/><geom size='0.1'/>"
        "<site name='s'/></body></worldbody><sensor><jointpos joint='j'/>"
        "<framepos objtype='site' objname='s'/></sensor></mujoco>")
    assert _joint_sensor_columns(other) is None
