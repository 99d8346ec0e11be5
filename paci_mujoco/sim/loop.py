"""The loop: MuJoCo physics at 10 kHz, a 1 kHz control tick inside the tick's first step.

A tick runs between the two halves of its first physics step: `mj_step1` (positions,
velocities, their sensors; the point where MuJoCo calls its control callback) and `mj_step2`
(actuation, acceleration, contact, integration). The tick is the photoreflector's output for the
samples since the last tick, the signal chain, the virtual force, the obstacle's driver program,
the controller, and the plant's driver command, which then holds until the next tick. The
tick's other steps run with no Python in the loop. Every sensor has a history of
`steps_per_tick` samples (MuJoCo's `nsample`), which MuJoCo fills at every step; one copy after
the tick's steps moves those rows (the 10 kHz measurement) out of it. `mj_step1` + `mj_step2`
is `mj_step` split at the control callback (the same operations in the same order), so this
is the control callback's loop without MuJoCo's process-global callback: a simulation owns no
global state, and any number of them may exist, step in alternation or run in threads.

The split costs a Python call and a cache's worth of work per tick. Where the model's only
position- and velocity-stage sensors are joint sensors (the rig's; `_joint_sensor_columns`),
the tick runs before the state's `mj_step` instead: its sensor row is `sensordata` with the
joint columns taken from qpos and qvel, exactly what `mj_step1` would have written there, and
`mj_step` then does what `mj_step1` + `mj_step2` do. The values are the same, bit for bit
(tests/test_sim_api.py against the reference loop). The ray log, which needs the state's
kinematics, runs `mj_kinematics` first on the ticks it casts.

`reference_loop=True` runs the plain form, the oracle the history loop is tested against:
MuJoCo's control callback at every step (inside `mj_step`), which copies the sensor row and
runs the tick every `steps_per_tick`-th call: the same arrays, bit for bit. MuJoCo has one
control callback per process, so the loop installs one dispatcher (`_CallbackDispatch`) while
any reference-loop simulation steps; it serves the simulation that owns the `MjData` it is
called with (the binding passes the very object given to `mj_step`) and leaves the steps of
every other `MjData` to the callback installed before, if any. MuJoCo's warning handler, also
one per process, is routed the same way, to the divergence guard of the thread that steps.

The force sensor is an acceleration-stage sensor: at the tick (step i) it still holds the
value computed for the state of step i-1 (the history holds each state's own value). The
recorded force is that of each row's state; the controller sees the force 0.1 ms late, as a
real sampled force sensor would be.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np

from paci_mujoco._version import __version__
from paci_mujoco.control.base import Command, Controller, Observation
from paci_mujoco.control.modes import DriverMode
from paci_mujoco.control.trajectory import Constant, MinimumJerk
from paci_mujoco.rig.drivers import MotorDriver
from paci_mujoco.rig.materials import obstacle_paint
from paci_mujoco.rig.model import Rig
from paci_mujoco.scenario.build import build_controller_from_spec, build_virtual_force_from_spec
from paci_mujoco.scenario.calibration import load_calibration
from paci_mujoco.scenario.load import Scenario
from paci_mujoco.sensors.chain import SensorChainParams, build_chain
from paci_mujoco.sensors.photoreflector import Photoreflector
from paci_mujoco.sim.divergence import DivergenceGuard
from paci_mujoco.sim.result import SimResult

try:  # what np.interp calls for real input after its checks
    from numpy._core.multiarray import interp as _C_INTERP
except ImportError:  # another numpy layout: np.interp itself
    _C_INTERP = None


# A delayed obstacle start (`Simulation(obstacle_start_s=...)`) reaches its speed along a
# minimum-jerk ramp this long: at 0.5 m/s the stage's acceleration then shows on the force
# sensor as 0.1 N, under the 0.3 N contact threshold.
OBSTACLE_RAMP_S = 0.05


class VirtualForce(Protocol):
    """What the loop needs of a virtual force (`ViscousVirtualForce` is the scenario's)."""

    xi_dot_over_xi_1_s: float

    def update(self, xi_V: float) -> float:
        """The newest filtered sensor output in; f_p on the plant along +x, N, out."""
        ...

    def reset(self) -> None:
        ...


class SensorLaw(Protocol):
    """The photoreflector's object output against the plate-apex gap (the ray-cast table's
    interface): gaps in m, shape (T,), to volts, shape (T,)."""

    def object_output_V(self, gaps_m: np.ndarray) -> np.ndarray:
        ...


@contextlib.contextmanager
def control_callback(callback: Callable[[mujoco.MjModel, mujoco.MjData], None]) -> Iterator[None]:
    """Install `callback` as MuJoCo's control callback for the block; always remove it.

    MuJoCo's callback is one per process: this is for a single-threaded caller of its own.
    The loop itself uses `_DISPATCH`, which serves several simulations at once."""
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(callback)
    try:
        yield
    finally:
        mujoco.set_mjcb_control(previous)


def _joint_sensor_columns(m: mujoco.MjModel) -> tuple[tuple[int, bool, int], ...] | None:
    """(column, is velocity, qpos or qvel address) of each joint position and velocity sensor,
    when every other sensor is an acceleration-stage one; else None.

    With such a model the tick needs no `mj_step1` before it: the state's position and
    velocity sensors are exact copies of qpos and qvel (jointpos and jointvel without noise or
    cutoff), and the acceleration-stage sensors still hold the previous step's values, as they
    do after `mj_step1`. The tick then runs before the state's `mj_step`, which does what
    `mj_step1` + `mj_step2` do, in the same order (MuJoCo's own split), so every value is the
    same, bit for bit, and a Python call less per tick."""
    out = []
    joint_types = (int(mujoco.mjtSensor.mjSENS_JOINTPOS), int(mujoco.mjtSensor.mjSENS_JOINTVEL))
    for sid in range(m.nsensor):
        typ, stage = int(m.sensor_type[sid]), int(m.sensor_needstage[sid])
        if stage == int(mujoco.mjtStage.mjSTAGE_ACC):
            continue
        if typ not in joint_types or float(m.sensor_cutoff[sid]) != 0.0 \
                or int(m.sensor_dim[sid]) != 1 or np.any(m.sensor_delay[sid] != 0) \
                or np.any(m.sensor_interval[sid] != 0):
            return None
        jid = int(m.sensor_objid[sid])
        vel = typ == int(mujoco.mjtSensor.mjSENS_JOINTVEL)
        adr = int(m.jnt_dofadr[jid]) if vel else int(m.jnt_qposadr[jid])
        out.append((int(m.sensor_adr[sid]), vel, adr))
    return tuple(out)


def _joint_copies(cols: tuple[tuple[int, bool, int], ...], d: mujoco.MjData) -> tuple:
    """(destination index, source view) pairs that write the joint sensors' columns of a row
    from qpos and qvel: `row[dst] = src` each; slices where the columns and the addresses are
    evenly spaced (the rig's: one copy for the positions, one for the velocities)."""
    out = []
    for vel, buf in ((False, d.qpos), (True, d.qvel)):
        pairs = sorted((c, a) for c, v, a in cols if v == vel)
        if not pairs:
            continue
        cs, adrs = [c for c, _ in pairs], [a for _, a in pairs]
        step = cs[1] - cs[0] if len(cs) > 1 else 1
        if step > 0 and cs == list(range(cs[0], cs[-1] + 1, step)) and \
                adrs == list(range(adrs[0], adrs[0] + len(adrs))):
            out.append((slice(cs[0], cs[-1] + 1, step), buf[adrs[0]:adrs[0] + len(adrs)]))
        else:
            out += [(c, buf[a:a + 1]) for c, a in pairs]
    return tuple(out)


class _ProcessHook:
    """One of MuJoCo's process-global hooks (its getter and setter): installed as this object
    while any user holds it, then the hook installed before is restored. `_hold` and `_drop`
    run with `_lock` held, which also guards what a subclass keeps beside the count."""

    def __init__(self, get: Callable, set_: Callable):
        self._lock = threading.Lock()
        self._get, self._set = get, set_
        self._previous: Callable | None = None
        self._users = 0

    def _hold(self) -> None:
        if self._users == 0:
            self._previous = self._get()
            self._set(self)
        self._users += 1

    def _drop(self) -> None:
        self._users -= 1
        if self._users == 0:
            self._set(self._previous)
            self._previous = None


class _CallbackDispatch(_ProcessHook):
    """MuJoCo's one control callback, shared by the simulations of a process.

    `serving(data, callback)` routes MuJoCo's control callback for `data` (looked up by the
    object's id: the binding passes the `MjData` given to `mj_step`) to `callback` for the
    block. The dispatcher is installed while at least one block is open and removed after the
    last, restoring the callback installed before; steps of any other `MjData` go to that
    one. Safe with threads: the table changes under a lock, and a look-up is one dict read."""

    def __init__(self):
        super().__init__(mujoco.get_mjcb_control, mujoco.set_mjcb_control)
        self._owners: dict[int, Callable[[mujoco.MjModel, mujoco.MjData], None]] = {}

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        cb = self._owners.get(id(d))
        if cb is not None:
            cb(m, d)
        elif self._previous is not None:
            self._previous(m, d)

    @contextlib.contextmanager
    def serving(self, data: mujoco.MjData,
                callback: Callable[[mujoco.MjModel, mujoco.MjData], None]) -> Iterator[None]:
        key = id(data)
        with self._lock:
            if key in self._owners:
                raise RuntimeError("this MjData is already stepped by another simulation")
            self._owners[key] = callback
            self._hold()
        try:
            yield
        finally:
            with self._lock:
                del self._owners[key]
                self._drop()


_DISPATCH = _CallbackDispatch()


class _WarningRoute(_ProcessHook):
    """MuJoCo's one warning handler, routed to the divergence guard of the stepping thread.

    MuJoCo calls the handler in the thread whose `mj_step` warns, so a thread-local guard
    collects its own simulation's text. Installed while any simulation steps; a warning from a
    thread with no guard goes to the handler installed before (or to stderr, as MuJoCo would
    print it)."""

    def __init__(self):
        super().__init__(mujoco.get_mju_user_warning, mujoco.set_mju_user_warning)
        self._local = threading.local()

    def __call__(self, text: str) -> None:
        guard = getattr(self._local, "guard", None)
        if guard is not None:
            guard._collect(text)
        elif self._previous is not None:
            self._previous(text)
        else:
            print(f"WARNING: {text}", file=sys.stderr)

    @contextlib.contextmanager
    def capturing(self, guard: DivergenceGuard) -> Iterator[None]:
        outer = getattr(self._local, "guard", None)
        self._local.guard = guard
        with self._lock:
            self._hold()
        try:
            yield
        finally:
            with self._lock:
                self._drop()
            self._local.guard = outer


_WARNINGS = _WarningRoute()


def trajectory_of(sc: Scenario):
    p = sc.plant
    if p.trajectory == "minimum_jerk":
        return MinimumJerk(p.start_x_m, p.goal_x_m, p.move_start_s, p.move_duration_s)
    return Constant(p.start_x_m)


@dataclasses.dataclass
class _Columns:
    plant_q: int
    plant_v: int
    obstacle_q: int
    obstacle_v: int
    compliance_q: int
    force_x: int
    plant_servo: int
    plant_motor: int
    obstacle_servo: int
    obstacle_motor: int


class Simulation:
    """One trial of a scenario on a freshly built rig.

    The loop (module doc): the control callback is installed for the first physics step of
    every 1 kHz tick only; the 10 kHz rows come from MuJoCo's sensor history. `reference_loop=
    True` runs the plain form instead, a Python callback at every physics step that copies the
    sensor row and runs the tick every tenth call; the two give bit-identical arrays.

    `reference_sensor=True` runs the plain reference of the fast sensing path: every LED's rays
    cast at every physics step (instead of the gap table) and scipy's sosfilt (instead of the
    block-lifted filter), on the reference loop. It is about 50 times slower and agrees to
    interpolation accuracy.
    """

    def __init__(self, sc: Scenario, *, trial: int | None = None, seed: int | None = None,
                 controller: Controller | None = None,
                 virtual_force: VirtualForce | None = None,
                 sensor_law: SensorLaw | None = None,
                 reference_sensor: bool = False, reference_loop: bool = False,
                 rays_rate_hz: float = 0.0,
                 on_chunk: Callable[[Simulation, int, int], None] | None = None,
                 chunk_ticks: int = 50, obstacle_start_s: float | None = None):
        if controller is not None or virtual_force is not None:  # objects of the caller's own
            from paci_mujoco.scenario.plugins import check_controller, check_virtual_force

            if controller is not None:
                check_controller(controller, "Simulation(controller=...)")
            if virtual_force is not None:
                check_virtual_force(virtual_force, "Simulation(virtual_force=...)")
        if reference_sensor and sensor_law is not None:
            raise ValueError("reference_sensor casts the rays every step; it cannot be combined "
                             "with a sensor_law")
        self.sc = sc
        self.trial = None if trial is None else int(trial)  # None: not told (in the log too)
        self.seed = sc.seed + (self.trial or 0) if seed is None else seed
        cal = load_calibration(sc.calibration)  # a user calibration (scenario.calibration)
        self.calibration = cal
        self.paint = obstacle_paint(sc.obstacle, cal.nir_reflectance)
        # The reference loop (a Python callback at every physics step) is the plain form the
        # history loop is tested against; the per-step ray cast needs it too.
        self.reference_loop = bool(reference_loop or reference_sensor)
        spt = int(round((1.0 / sc.control_rate_hz) / sc.rig.timestep_s))
        self.rig = Rig(sc.rig, self.paint, xml=Path(sc.model),
                       sensor_history=0 if self.reference_loop else spt)
        self.pr = Photoreflector(self.rig, sc.photoreflector_params())
        m, d = self.rig.model, self.rig.data
        self.dt = float(m.opt.timestep)
        self.period = 1.0 / sc.control_rate_hz
        self.spt = int(round(self.period / self.dt))
        self.n_steps = int(round(sc.duration_s / self.dt))
        self.n_ticks = (self.n_steps + self.spt - 1) // self.spt
        self.s = sc.facing  # controller frame x' = s x
        rng = np.random.default_rng(self.seed)
        jitter = rng.uniform(-sc.obstacle.start_jitter_m, sc.obstacle.start_jitter_m)
        self.start_gap_m = sc.obstacle.start_gap_m + jitter
        s_ = sc.sensor
        chain_params = SensorChainParams(
            dark_V=s_.dark_V, noise_sd_V=s_.noise_sd_V, adc_lsb_V=s_.adc_lsb_V,
            residual_V=s_.residual_V, filter_order=s_.filter_order, cutoff_hz=s_.cutoff_hz,
            fs_hz=1.0 / self.dt)
        self.chain = build_chain(chain_params, plate_and_dark_V=self.pr.offset_V,
                                 rng=np.random.default_rng([self.seed, 1]), ideal=s_.ideal,
                                 block_len=self.spt, fast_filter=not reference_sensor)
        self.vf = (virtual_force if virtual_force is not None
                   else build_virtual_force_from_spec(sc, self.period))
        self.controller = controller if controller is not None else build_controller_from_spec(sc)
        self.sensor_law = sensor_law if sensor_law is not None else self.pr
        self.trajectory = trajectory_of(sc)
        self.plant_driver = MotorDriver(m, d, "plant", sc.driver)
        self.obstacle_driver = MotorDriver(m, d, "obstacle", sc.driver)
        adr = self.rig.sensor_adr
        self.cols = _Columns(adr["plant_pos"], adr["plant_vel"], adr["obstacle_pos"],
                             adr["obstacle_vel"], adr["compliance_pos"], adr["contact_force"],
                             adr["plant_servo_frc"], adr["plant_motor_frc"],
                             adr["obstacle_servo_frc"], adr["obstacle_motor_frc"])
        # Geometry for 3D views, taken now: mj_forward mid-run would fire the control callback.
        self._scene = self.rig.scene_description()
        self.reference_sensor = reference_sensor
        self.rays_every = int(round(sc.control_rate_hz / rays_rate_hz)) if rays_rate_hz else 0
        self.on_chunk = on_chunk
        self.chunk_ticks = chunk_ticks
        # None: the obstacle cruises from t = 0 (the paper's runs). A time: it stands still until
        # then and reaches its speed along a minimum-jerk ramp of OBSTACLE_RAMP_S.
        if obstacle_start_s is not None and not 0.0 <= float(obstacle_start_s) < sc.duration_s:
            raise ValueError(f"obstacle_start_s must be in [0, duration_s), got "
                             f"{obstacle_start_s!r}")
        self.obstacle_start_s = None if obstacle_start_s is None else float(obstacle_start_s)
        self._obstacle_spec = sc.obstacle
        self._obstacle_program = self._make_obstacle_program()
        self._compiled_sense, self.compiled_tick_reason = None, "the reference loop"
        self._copy_due = 0  # rows of the last tick's steps the next compiled sensing copies
        self._alloc()
        if not self.reference_loop:
            self._init_history_loop()

    # -- buffers ---------------------------------------------------------------------------------
    def _alloc(self) -> None:
        n, k = self.n_steps, self.n_ticks
        self._rows = np.zeros((n + 1, self.rig.model.nsensordata))
        self._ref_obj = np.zeros(n + 1) if self.reference_sensor else None
        self.xi_raw = np.zeros(n + self.spt)  # as the chain sees it: object + plate
        self.xi_meas = np.zeros(n + self.spt)
        self.xi_filt = np.zeros(n + self.spt)
        names = ["t_s", "xi_V", "xi_dot_over_xi_1_s", "f_p_N", "f_c_N", "x_d_m", "u",
                 "plant_mode", "obstacle_mode", "contact"]
        self._part_cols = [f"part{i}_{q}" for i in range(self.controller.n_parts)
                           for q in ("x_m", "v_m_s", "a_m_s2")]
        self._n_part_cols = len(self._part_cols)
        self._ctrl_names = names + self._part_cols
        self._ctrl_rows = np.zeros((k, len(self._ctrl_names)))
        self._gap0 = self.rig.gap_at_home_m
        # gap = gap0 + q_obstacle + q_compliance - q_plant, as one product with a sensor row.
        self._gap_w = np.zeros(self.rig.model.nsensordata)
        self._gap_w[[self.cols.obstacle_q, self.cols.compliance_q]] = 1.0
        self._gap_w[self.cols.plant_q] = -1.0
        self._plate_V = self.pr.params.plate_V
        self._ray_log: list = []
        self._i = 0
        self._k = 0
        self._xi_done = 0  # measurement samples the signal chain has processed
        self.contact = False
        self.contact_tick_time_s: float | None = None
        self._error: BaseException | None = None
        self._state = "new"  # new -> running -> finished, or failed
        self._ticks_done = 0  # ticks whose physics steps have been run
        self._chunk_from = 0  # first tick not yet given to on_chunk
        self.complete = False
        self.observation: Observation | None = None
        self.f_p_N = 0.0

    def _init_history_loop(self) -> None:
        m, d = self.rig.model, self.rig.data
        self._sd = d.sensordata  # views of MjData's buffers, taken once
        self._joint_cols = _joint_sensor_columns(m)
        self._joint_copy = _joint_copies(self._joint_cols, d) if self._joint_cols else ()
        self._hist = d.history
        self._hist_n = int(m.sensor_history[0, 0])
        self._hist_cursor = int(m.sensor_historyadr[0]) + 1
        self._hist_idx: dict[tuple[int, int], np.ndarray] = {}
        self._pending: list[tuple] = []  # control rows not yet copied into _ctrl_rows
        self._flushed = 0
        from operator import itemgetter

        self._part_getter = itemgetter(*self._part_cols) if self._n_part_cols > 1 else None
        # The scenario's chain: its parts' states read directly, the values `signals()` gives
        # (`part{i}_x_m` is part i's x, ...), without building its dict every tick.
        from paci_mujoco.control.chain import ChainController

        ctl = self.controller
        # A wrapper whose signals() are its chain's (the env's) names it as `chain_controller`.
        chain = ctl if type(ctl) is ChainController else getattr(ctl, "chain_controller", None)
        self._chain_parts = tuple(chain.parts) if (
            type(chain) is ChainController and len(chain.parts) * 3 == self._n_part_cols) \
            else None
        max_obj = float(np.max(np.abs(self.pr._lut_V))) if self.sensor_law is self.pr else None
        self._law = self.sensor_law.object_output_V
        if self.sensor_law is self.pr and _C_INTERP is not None:
            # np.interp without its Python wrapper (the same C function, the same values).
            xp, fp, c_interp = self.pr._lut_gap, self.pr._lut_V, _C_INTERP
            self._law = lambda gap: c_interp(gap, xp, fp, None, None)
        spt = self.spt
        noise = next((st for st in self.chain.stages if hasattr(st, "reserve")), None)
        if noise is not None:  # the whole trial's noise drawn now, the same stream
            noise.reserve(self.n_steps + 2 * spt)
        self._kernel = self.chain.block_kernel(self.spt, self._plate_V, max_obj)
        from paci_mujoco.sim import compiled

        self._compiled_sense, self.compiled_tick_reason = compiled.sensing(self) \
            if self._kernel is not None else (None, "the signal chain is not the rig's")
        self._make_tick_halves()

    @property
    def compiled_tick(self) -> bool:
        """True while the tick's sensing runs compiled (paci_mujoco.sim.compiled: Numba, the
        `fast` extra); False where it runs the NumPy path (`compiled_tick_reason` says why).
        Both give the same values, bit for bit."""
        return self._compiled_sense is not None

    def _history_index(self, count: int) -> np.ndarray:
        """Indices into `MjData.history` of the last `count` samples of every sensor, shaped
        (count, nsensordata) like sensor rows, oldest first."""
        cursor = int(self._hist[self._hist_cursor])
        key = (cursor, count)
        idx = self._hist_idx.get(key)
        if idx is None:
            m, n = self.rig.model, self._hist_n
            if count > n:
                raise RuntimeError(f"sensor history of {n} samples cannot hold {count} steps")
            idx = np.zeros((count, m.nsensordata), dtype=np.intp)
            for sid in range(m.nsensor):
                a, dim, col = int(m.sensor_historyadr[sid]), int(m.sensor_dim[sid]), \
                    int(m.sensor_adr[sid])
                if int(m.sensor_history[sid, 0]) != n:
                    raise RuntimeError("every sensor needs the same history length")
                for r in range(count):
                    phys = (cursor + 1 + n - count + r) % n  # ring: the slot after the newest
                    for c in range(dim):          # holds the oldest; values follow the times
                        idx[r, col + c] = a + 2 + n + phys * dim + c
            self._hist_idx[key] = idx
        return idx

    def _copy_history(self, i: int, count: int) -> None:
        """Rows i ... i + count - 1 (each state's full sensor row) from the sensor history."""
        self._hist.take(self._history_index(count), out=self._rows[i:i + count], mode="clip")

    def _sync_rows(self) -> None:
        """The rows of the last tick's steps where their copy was left to the next tick's
        compiled sensing (`_copy_due`): before anything reads the rows."""
        due = self._copy_due
        if due:
            self._copy_due = 0
            self._copy_history(self._i - due, due)

    def _flush_ctrl(self) -> None:
        pending = getattr(self, "_pending", None)
        if pending:
            a = self._flushed
            self._ctrl_rows[a:a + len(pending)] = pending
            self._flushed = a + len(pending)
            pending.clear()

    # -- the history loop's tick -----------------------------------------------------------------
    def _make_tick_halves(self) -> None:
        """The history loop's tick as its two halves, `_tick_sense()` and `_tick_act(obs)`:
        closures over the objects they use, made once (a tick's attribute look-ups are a
        measurable share of it). The run loop calls both in turn; the env calls them around its
        action (`begin_tick` / `end_tick`).

        Sensing: rows before i are in `_rows`, copied from the sensor history after the previous
        tick's steps, or by this tick's compiled call where that copy was left to it
        (`_copy_due`); row i is `sensordata` now, whose force is still the previous step's
        (module doc), with the joint columns from qpos and qvel where no `mj_step1` ran. The
        same operations as the reference loop's `_tick`, leaner: the compiled call
        (paci_mujoco.sim.compiled) or the signal chain's block kernel once the low-pass has its
        state, `chain.process` before (`_sense_block`)."""
        rows, sd, spt, s = self._rows, self._sd, self.spt, self.s
        copies = self._joint_copy if self._joint_cols is not None else None
        kernel, law, gap_w, gap0 = self._kernel, self._law, self._gap_w, self._gap0
        xi_raw, xi_meas, xi_filt = self.xi_raw, self.xi_meas, self.xi_filt
        vf, ctl = self.vf, self.controller
        c = self.cols
        fx, pq, pv = c.force_x, c.plant_q, c.plant_v
        program, trajectory, general = self._obstacle_program, self.trajectory, self._sense_block
        dt, period = self.dt, self.period
        drv, obstacle_drv = self.plant_driver, self.obstacle_driver
        pending = self._pending.append
        parts, n_part_cols, getter = self._chain_parts, self._n_part_cols, self._part_getter
        first_part_col = self._part_cols[0] if n_part_cols else None
        rays_every, ray_log, pr = self.rays_every, self._ray_log, self.pr
        m, d = self.rig.model, self.rig.data
        dot = np.dot

        fused = self._compiled_sense
        stock_vf = fused is not None and fused.uses_stock_virtual_force
        vf_own = vars(vf) if hasattr(vf, "__dict__") else {}
        vf_type = type(vf)
        from paci_mujoco.control.virtual_force import STOCK_VISCOUS_UPDATE as stock_update

        def sense() -> Observation:
            nonlocal fused
            k = self._k
            i = k * spt
            due = self._copy_due  # cleared once copied: an interrupt before leaves it due
            if k and fused is not None:
                # the stock virtual force is updated in the compiled call, unless its update
                # is not the stock one (patched on the instance or on the class)
                vf_on = stock_vf and vf._prev_V is not None and "update" not in vf_own \
                    and vf_type.update is stock_update
                out = fused(i, due, vf_on)
            else:
                out = None
            if out is not None:  # the compiled form of the lines below (compiled.py)
                self._copy_due = 0
                self._xi_done = i + 1
                xi, _, f_p, _, force, x, v = out
                if not vf_on:
                    f_p = vf.update(xi)
            else:
                if k and fused is not None:  # the noise was drawn anew: NumPy from here on
                    fused = self._compiled_sense = None
                    self.compiled_tick_reason = ("the sensor noise was drawn anew during the "
                                                 "run: the NumPy path from then on")
                self._sync_rows()
                r = rows[i]
                r[:] = sd
                if copies is not None:
                    for dst, src in copies:
                        r[dst] = src
                if k and kernel is not None:
                    lo = i - spt + 1
                    gap = dot(rows[lo:i + 1], gap_w)
                    gap += gap0
                    xi = kernel(law(gap), xi_raw[lo:i + 1], xi_meas[lo:i + 1],
                                xi_filt[lo:i + 1])
                else:
                    xi = general(i)
                self._xi_done = i + 1
                f_p = vf.update(xi)
                row = r.tolist()
                force, x, v = row[fx], row[pq], row[pv]
            t = i * dt
            compression = -force  # the previous step's force, see module doc
            program(compression, t)
            x_d, v_d, a_d = trajectory(t)
            obs = Observation(t, s * x, s * v, -compression, f_p, xi, x_d, v_d, a_d,
                              self.contact)
            self.observation = obs
            self.f_p_N = f_p
            return obs

        codes = {mode: int(mode) for mode in DriverMode}  # int() of an IntEnum is slower

        def act(obs: Observation) -> None:
            cmd: Command = ctl.step(obs, period)
            mode, value = cmd.mode, cmd.value
            if mode != drv.mode:
                drv.set_mode(mode)
            drv.apply(s * value, period)
            t, _, _, f_c, f_p, xi, x_d, _, _, _ = obs
            code = codes.get(mode)
            rec = (t, xi, vf.xi_dot_over_xi_1_s, f_p, f_c, x_d, value,
                   int(mode) if code is None else code, codes[obstacle_drv.mode],
                   1.0 if self.contact else 0.0)
            if parts is not None:
                for p in parts:
                    rec += (p.x, p.v, p.a)
            elif n_part_cols:
                sig = ctl.signals()
                rec += getter(sig) if getter is not None else (sig[first_part_col],)
            pending(rec)
            k = self._k
            if rays_every and k % rays_every == 0:
                if copies is not None:  # the rays need this state's kinematics, which
                    mujoco.mj_kinematics(m, d)  # mj_step recomputes
                ray_log.append((t, pr.cast()))
            self._k = k + 1

        self._tick_sense, self._tick_act = sense, act

    def _sense_block(self, i: int) -> float:
        """The first tick's (or, without a block kernel, every tick's) samples through the
        signal chain's `process`; the last filtered sample. The first tick's block repeats
        the initial state (there was none before t = 0)."""
        spt, rows = self.spt, self._rows
        lo = i - spt + 1
        j0 = lo if lo >= 0 else 0
        block = rows[lo:i + 1] if lo >= 0 else np.repeat(rows[i:i + 1], spt, axis=0)
        raw, measured, filtered = self._sense(self.sensor_law.object_output_V(self._gaps(block)))
        n_new = i + 1 - j0
        self.xi_raw[j0:i + 1] = raw[-n_new:]
        self.xi_meas[j0:i + 1] = measured[-n_new:]
        self.xi_filt[j0:i + 1] = filtered[-n_new:]
        return float(filtered[-1])

    # -- the reference loop's callback -----------------------------------------------------------
    def _callback(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if self._error is not None:
            return
        i = self._i
        if i > self.n_steps:
            return
        self._rows[i] = d.sensordata
        if self._ref_obj is not None:
            self._ref_obj[i] = self.pr.cast_output_V()
        self._i = i + 1
        if i % self.spt == 0:
            try:
                self._tick(i, d)
            except BaseException as e:  # re-raised unchanged by run()
                self._error = e

    def _tick(self, i: int, d: mujoco.MjData) -> None:
        c, rows, spt, s = self.cols, self._rows, self.spt, self.s
        lo = i - spt + 1
        j0 = lo if lo >= 0 else 0
        if lo >= 0:
            block = rows[lo:i + 1]
        else:  # the first tick: the state before t = 0 was the initial one
            block = np.repeat(rows[i:i + 1], spt, axis=0)
        if self._ref_obj is not None:
            obj = self._ref_obj[lo:i + 1] if lo >= 0 else np.repeat(self._ref_obj[i], spt)
        else:
            obj = self.sensor_law.object_output_V(self._gaps(block))
        raw, measured, filtered = self._sense(obj)
        n_new = i + 1 - j0
        self._xi_done = i + 1
        self.xi_raw[j0:i + 1] = raw[-n_new:]
        self.xi_meas[j0:i + 1] = measured[-n_new:]
        self.xi_filt[j0:i + 1] = filtered[-n_new:]
        xi = float(filtered[-1])
        f_p = self.vf.update(xi)
        t = i * self.dt
        row = rows[i]
        compression = -float(row[c.force_x])  # the previous step's force, see module doc
        self._obstacle_program(compression, t)
        x_d, v_d, a_d = self.trajectory(t)
        obs = Observation(t, s * float(row[c.plant_q]), s * float(row[c.plant_v]),
                          -compression, f_p, xi, x_d, v_d, a_d, self.contact)
        self.observation, self.f_p_N = obs, f_p
        cmd: Command = self.controller.step(obs, self.period)
        drv = self.plant_driver
        if cmd.mode != drv.mode:
            drv.set_mode(cmd.mode)
        drv.apply(s * cmd.value, self.period)
        k = self._k
        self._ctrl_rows[k, :10] = (t, xi, self.vf.xi_dot_over_xi_1_s, f_p, -compression, x_d,
                                   cmd.value, int(cmd.mode), int(self.obstacle_driver.mode),
                                   1.0 if self.contact else 0.0)
        if self._n_part_cols:
            sig = self.controller.signals()
            self._ctrl_rows[k, 10:] = [sig[name] for name in self._part_cols]
        if self.rays_every and k % self.rays_every == 0:
            self._ray_log.append((t, self.pr.cast()))
        self._k = k + 1

    def _gaps(self, block: np.ndarray) -> np.ndarray:
        """Plate-apex gaps of sensor rows `block` (shape (T, nsensordata))."""
        gap = np.dot(block, self._gap_w)
        gap += self._gap0
        return gap

    def _sense(self, obj: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The obstacle's light through the head and the signal chain: raw (object + plate, the
        chain adds dark), measured and filtered outputs."""
        raw = obj + self._plate_V
        measured, filtered = self.chain.process(raw)
        return raw, measured, filtered

    def _make_obstacle_program(self) -> Callable[[float, float], None]:
        """The obstacle's program, `program(compression_N, t)` each tick: velocity mode until
        contact is detected, then force mode; or hold in position mode. A closure over the
        scenario's (frozen) values, made once; `obstacle_start_s` is read at each tick."""
        o, drv, period = self._obstacle_spec, self.obstacle_driver, self.period
        hold, threshold = o.mode == "hold", o.contact_threshold_N
        force_value, speed_value = self.s * o.force_after_contact_N, self.s * o.speed_m_s
        position, force, velocity = DriverMode.POSITION, DriverMode.FORCE, DriverMode.VELOCITY

        def program(compression_N: float, t: float) -> None:
            if not self.contact and compression_N > threshold:
                self.contact, self.contact_tick_time_s = True, t
            if hold:
                mode, value = position, self._obstacle_hold_q
            elif self.contact:
                mode, value = force, force_value
            else:
                mode, value = velocity, speed_value
                t0 = self.obstacle_start_s
                if t0 is not None and t < t0 + OBSTACLE_RAMP_S:  # a delayed start
                    u = min(max((t - t0) / OBSTACLE_RAMP_S, 0.0), 1.0)
                    value *= u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
            if drv.mode != mode:
                drv.set_mode(mode)
            drv.apply(value, period)

        return program

    # -- running ---------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """True once every tick of the trial has been run (or the run failed)."""
        return self._state in ("failed", "finished") or (
            self._state == "running" and self._ticks_done >= self.n_ticks)

    def start(self) -> None:
        """Place the rig at its initial state and reset the controller (once, before advance)."""
        if self._state != "new":
            raise RuntimeError(f"Simulation.start(): already started (state {self._state})")
        m, d, sc = self.rig.model, self.rig.data, self.sc
        self.rig.place(plant_x_m=self.s * sc.plant.start_x_m, gap_m=self.start_gap_m)
        self._obstacle_hold_q = float(d.qpos[self.rig.obstacle_qadr])
        if sc.obstacle.mode == "velocity_then_force" and self.obstacle_start_s is None:
            # The obstacle is already cruising at t = 0 (on the rig it started far away), so the
            # force sensor does not see the attachment's inertia of a start-up acceleration.
            d.qvel[self.rig.obstacle_dadr] = self.s * sc.obstacle.speed_m_s
            mujoco.mj_forward(m, d)
        self.controller.reset(sc.plant.start_x_m, 0.0)
        self.vf.reset()
        self.plant_driver.set_mode(DriverMode.POSITION)
        self.plant_driver.apply(self.s * sc.plant.start_x_m, self.period)
        self.complete = False
        self._guard = DivergenceGuard(m, d)  # a diverged state stops the run (divergence.py)
        self._guard_next = 0
        self._open_tick = False
        self._state = "running"

    def advance(self, ticks: int = 1) -> int:
        """Run up to `ticks` 1 kHz control ticks (fewer at the end); return how many ran.

        An exception in a controller reaches the caller unchanged and the simulation is then
        failed (`partial_result()` holds what was recorded). `on_chunk` is called every
        `chunk_ticks` ticks, between ticks. No global state is left behind: the reference
        loop's control callback is served only while its physics steps (module doc).
        """
        self._check_running("advance")
        if self._open_tick:
            raise RuntimeError("Simulation.advance(): a tick is open (begin_tick() was called); "
                               "call end_tick() first")
        ticks = int(ticks)
        if ticks < 0:
            raise ValueError(f"ticks must be >= 0, got {ticks}")
        end = min(self.n_ticks, self._ticks_done + ticks)
        with _WARNINGS.capturing(self._guard):
            ran = self._advance_to(end)
        self._check_guard()
        return ran

    def _check_running(self, what: str) -> None:
        if self._state != "running":
            raise RuntimeError(f"Simulation.{what}(): call start() first (state {self._state})"
                               if self._state == "new" else
                               f"Simulation.{what}(): the run is {self._state}")

    def _check_guard(self) -> None:
        """The divergence guard's thorough check, every `chunk_ticks` ticks and at the end."""
        if self._ticks_done >= self._guard_next or self._ticks_done == self.n_ticks:
            self._guard_next = self._ticks_done + self.chunk_ticks
            try:
                self._guard.check(self.rig.data,
                                  min(self._ticks_done * self.spt, self.n_steps) * self.dt)
            except BaseException:
                self._state = "failed"
                raise

    # -- one tick at a time, with the caller inside it (the Gymnasium env) ------------------------
    def begin_tick(self) -> Observation:
        """Run the next tick up to its controller: the first half of the tick's first physics
        step (`mj_step1`), the sensing, the virtual force and the obstacle's program. Returns
        the observation the controller will see; `end_tick()` runs the rest. The history loop
        only; between the two calls the caller may change what the controller does."""
        self._check_begin()
        with _WARNINGS.capturing(self._guard):
            return self._begin_tick()

    def end_tick(self) -> None:
        """The rest of the tick `begin_tick()` opened: the controller on its observation, the
        plant's command, and the tick's physics steps."""
        self._check_end()
        with _WARNINGS.capturing(self._guard):
            self._end_tick()
        self._check_guard()

    def step_tick(self) -> Observation | None:
        """`end_tick()` and then, unless every tick has run (None), `begin_tick()`: one step of
        a caller inside the ticks (the env), with MuJoCo's warnings captured once for both."""
        self._check_end()
        with _WARNINGS.capturing(self._guard):
            self._end_tick()
            self._check_guard()
            if self._ticks_done >= self.n_ticks:
                return None
            self._check_begin()
            return self._begin_tick()

    def _check_begin(self) -> None:
        self._check_running("begin_tick")
        if self.reference_loop:
            raise RuntimeError("begin_tick() steps the history loop; this simulation runs the "
                               "reference loop")
        if self._open_tick:
            raise RuntimeError("Simulation.begin_tick(): a tick is already open")
        if self._ticks_done >= self.n_ticks:
            raise RuntimeError("Simulation.begin_tick(): every tick has run; call finish()")

    def _begin_tick(self) -> Observation:
        try:
            if self._joint_cols is None:
                mujoco.mj_step1(self.rig.model, self.rig.data)
        except BaseException:
            self._state = "failed"
            raise
        try:
            obs = self._tick_sense()
        except BaseException:
            self._fail_in_tick(self._ticks_done * self.spt)
            raise
        self._open_tick = True
        return obs

    def _check_end(self) -> None:
        self._check_running("end_tick")
        if not self._open_tick:
            raise RuntimeError("Simulation.end_tick(): no tick is open; call begin_tick()")

    def _end_tick(self) -> None:
        self._open_tick = False
        m, d, spt = self.rig.model, self.rig.data, self.spt
        k = self._ticks_done
        i = k * spt
        count = min(spt, self.n_steps - i)
        try:
            try:
                self._tick_act(self.observation)
            except BaseException:
                self._fail_in_tick(i)
                raise
            if self._joint_cols is None:
                mujoco.mj_step2(m, d)
                if count > 1:
                    mujoco.mj_step(m, d, nstep=count - 1)
            else:
                mujoco.mj_step(m, d, count)
            self._guard.tick(d, (i + count) * self.dt)
        except BaseException:
            self._state = "failed"
            raise
        self._i = i + count
        self._ticks_done = k + 1
        if self._compiled_sense is not None and self._ticks_done < self.n_ticks:
            self._copy_due = count  # the next tick's compiled sensing copies them
        else:
            self._copy_history(i, count)
        if self.on_chunk is not None and (
                self._ticks_done - self._chunk_from >= self.chunk_ticks
                or self._ticks_done == self.n_ticks):
            a, self._chunk_from = self._chunk_from, self._ticks_done
            self._sync_rows()
            self.on_chunk(self, a, self._ticks_done)

    def _fail_in_tick(self, i: int) -> None:
        """A tick raised between the halves of step i: the step completes with the commands
        of before (as MuJoCo's step went on after a failed callback), its row is kept."""
        if self._joint_cols is None:
            mujoco.mj_step2(self.rig.model, self.rig.data)
        else:
            mujoco.mj_step(self.rig.model, self.rig.data)
        self._copy_history(i, 1)
        self._i = i + 1
        self._state = "failed"

    def _advance_to(self, end: int) -> int:
        m, d = self.rig.model, self.rig.data
        ran = 0
        while self._ticks_done < end:
            stop = end
            if self.on_chunk is not None:
                stop = min(stop, self._chunk_from + self.chunk_ticks)
            if self.reference_loop:
                with _DISPATCH.serving(d, self._callback):
                    for k in range(self._ticks_done, stop):
                        mujoco.mj_step(m, d, nstep=min(self.spt, self.n_steps - k * self.spt))
                        if self._error is not None:
                            self._state = "failed"
                            raise self._error
                        try:
                            self._guard.tick(d, min((k + 1) * self.spt, self.n_steps) * self.dt)
                        except BaseException:
                            self._state = "failed"
                            raise
                        self._ticks_done = k + 1
                        ran += 1
            else:
                ran += self._advance_history(stop)
            if self.on_chunk is not None and (
                    self._ticks_done - self._chunk_from >= self.chunk_ticks
                    or self._ticks_done == self.n_ticks):
                a, self._chunk_from = self._chunk_from, self._ticks_done
                self.on_chunk(self, a, self._ticks_done)
        return ran

    def _advance_history(self, stop: int) -> int:
        """Ticks `_ticks_done` ... stop - 1: each tick between the halves of its first physics
        step, then the tick's other steps with no Python in the loop, then one copy of their
        rows from the history."""
        m, d, spt, n_steps = self.rig.model, self.rig.data, self.spt, self.n_steps
        step1, step2, step = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_step
        sense, act = self._tick_sense, self._tick_act
        guard_tick, dt, half_dt = self._guard.tick, self.dt, 0.5 * self.dt
        hist, index, rows = self._hist, self._history_index, self._rows
        first = self._ticks_done
        split = self._joint_cols is None
        last = stop - 1
        try:
            for k in range(first, stop):
                i = k * spt
                count = spt if i + spt <= n_steps else n_steps - i
                if split:
                    step1(m, d)
                try:
                    act(sense())
                except BaseException:
                    self._fail_in_tick(i)
                    raise
                if split:
                    step2(m, d)
                    if count > 1:
                        step(m, d, nstep=count - 1)
                else:
                    step(m, d, count)  # positional: pybind11 parses a keyword more slowly
                t_end = (i + count) * dt
                if abs(d.time - t_end) > half_dt:  # the guard's own test (DivergenceGuard.tick)
                    guard_tick(d, t_end)
                if k < last and self._compiled_sense is not None:
                    self._copy_due = count  # the next tick's compiled sensing copies them
                else:
                    hist.take(index(count), out=rows[i:i + count], mode="clip")  # _copy_history
                self._i = i + count
                self._ticks_done = k + 1
        except BaseException:
            self._state = "failed"
            self._sync_rows()  # stopped between a tick's steps and the next tick
            raise
        return self._ticks_done - first

    def finish(self) -> SimResult:
        """The trial's result once `done`: the samples after the last tick go through the signal
        chain. Before that (a truncated run) it is `partial_result()`, marked incomplete."""
        if self._state == "finished":
            return self.result()
        if self._state != "running" or self._ticks_done < self.n_ticks or self._open_tick:
            return self.partial_result()
        if self.reference_loop:
            # The force of the last state was computed by the last step's forward pass.
            self._rows[self._i] = self.rig.data.sensordata
        self._finish_sensor()
        self.complete = True
        self._state = "finished"
        return self.result()

    def run(self) -> SimResult:
        """Simulate the whole trial: `start()`, `advance()` over every tick, `finish()`. An
        exception in a controller reaches the caller unchanged; `self.partial_result()` then
        holds what was recorded."""
        self.start()
        self.advance(self.n_ticks)
        return self.finish()

    def _finish_sensor(self) -> None:
        """Run the signal chain over the samples after the last tick (no control acts on them)."""
        self._sync_rows()
        a, b = self._xi_done, min(self._i, self.n_steps)
        if b <= a:
            return
        raw, measured, filtered = self._sense(
            self.sensor_law.object_output_V(self._gaps(self._rows[a:b])))
        self.xi_raw[a:b], self.xi_meas[a:b], self.xi_filt[a:b] = raw, measured, filtered
        self._xi_done = b

    def partial_result(self) -> SimResult:
        return self.result(complete=False)

    def result(self, complete: bool | None = None) -> SimResult:
        self._sync_rows()
        # Rows the signal chain has processed (all of them once the run is complete).
        c, n = self.cols, min(self._xi_done, self.n_steps)
        rows = self._rows
        self._flush_ctrl()
        state = rows[:n]
        # Acceleration-stage sensors (forces) of the same states: the reference loop's row i
        # holds the force of state i - 1; the history holds each state's own row.
        acc = rows[1:n + 1] if self.reference_loop else state
        t = np.arange(n) * self.dt
        gap = self._gaps(state)
        meas = {
            "t_s": t,
            "plant_x_m": state[:, c.plant_q].copy(),
            "plant_v_m_s": state[:, c.plant_v].copy(),
            "obstacle_x_m": state[:, c.obstacle_q].copy(),
            "obstacle_v_m_s": state[:, c.obstacle_v].copy(),
            "contact_force_N": -acc[:, c.force_x].copy(),
            "plant_effort_N": acc[:, c.plant_servo] + acc[:, c.plant_motor],
            "obstacle_effort_N": acc[:, c.obstacle_servo] + acc[:, c.obstacle_motor],
            "attachment_x_m": state[:, c.obstacle_q] + state[:, c.compliance_q],
            "gap_m": gap,
            "xi_raw_V": self.xi_raw[:n] + self.pr.params.dark_V,
            "xi_meas_V": self.xi_meas[:n].copy(),
            "xi_filt_V": self.xi_filt[:n].copy(),
        }
        k = self._k
        ctrl = {name: self._ctrl_rows[:k, j].copy() for j, name in enumerate(self._ctrl_names)}
        from paci_mujoco.analysis.metrics import contact_index, rail_stop_struck, robust_force

        # Contact as the metrics define it (the glitch-filtered force, the hemisphere on the
        # plate), so the log's contact time is the one `inspect` and `run --json` report.
        i0 = contact_index(robust_force(meas["contact_force_N"]), gap_m=meas["gap_m"])
        meta = {
            "scenario": self.sc.as_dict(),
            "seed": self.seed,
            "trial": self.trial,  # of the run; the scenario's `trials` is its file's default
            "calibration": self.calibration.as_dict(),
            "package_version": __version__,
            "complete": bool(self.complete if complete is None else complete),
            "facing": self.s,
            "contact_time_s": None if i0 is None else float(t[i0]),
            "rail_stop": rail_stop_struck(self.rig.model, meas["plant_x_m"],
                                          meas["obstacle_x_m"]),
            "start_gap_m": self.start_gap_m,
            "paint": dataclasses.asdict(self.paint),
            "scene": self._scene,
            "timestep_s": self.dt,
            "control_period_s": self.period,
        }
        return SimResult(meas, ctrl, meta, self._rays())

    def _rays(self) -> dict | None:
        if not self._ray_log:
            return None
        first = self._ray_log[0][1]
        plant_x = [self._rows[int(round(t / self.dt)), self.cols.plant_q]
                   for t, _ in self._ray_log]
        origin = first.origins.copy()
        origin[:, 0] -= plant_x[0]
        return {
            "t_s": np.array([t for t, _ in self._ray_log]),
            "origin_m": origin,
            "dir": first.dirs,
            "origin_index": first.origin_index,
            "dist_m": np.stack([h.dist for _, h in self._ray_log]),
            "intensity": np.stack([h.power for _, h in self._ray_log]),
        }
