"""`paci-mujoco bench`: the closed loop against bare MuJoCo, interleaved, by CPU time.

The scenario is Table IV's PACIC run (situation (c), White, G_p = 0.8, obstacle at -0.3 m/s, 1 s
with the impact). Each round times, one after the other, on freshly built rigs:

- **bare**: `mj_step` on the same model from the same initial state, replaying the closed
  loop's own trajectory: every tick's actuator controls and servo gains (the drivers' modes),
  recorded once from an untimed run, set between `mj_step(model, data, nstep=10)` calls. No
  callback, no controller, no sensing: the physics of the same motion, contact included.
- **closed loop**: `Simulation.run()`.
- **with MCAP**: `run()` and `write_mcap` of the result.
- **with Rerun**: `run()` and the whole trial logged to an .rrd file.
- **4 envs**: four Gymnasium envs of the scenario stepping in one process (a `SyncVectorEnv`,
  the paper's f_p as the policy), one episode each; its ratio is four bare runs' time over it.

`compiled_tick` says whether the closed loop's sensing ran compiled (Numba, the `fast`
extra: paci_mujoco.sim.compiled) or on the NumPy path, and `compiled_tick_reason` why not.
Unless PACI_MUJOCO_JIT is set, bench compiles from the first run (a long run's state; "auto"
would only from the 20th), so that its figures are a long run's.

Every figure is CPU time of this process (`time.process_time`, all its threads), so other load
on the machine changes it less than wall time. The rounds are interleaved so that drift (other
load, frequency changes) hits every variant alike. Ratios are bare time / variant time within
each round (steps per second of the variant over bare); the report gives the median over the
rounds with the minimum and maximum. One untimed round of every variant goes first (imports,
first-use costs). `mcap_cpu_overhead` is the log's cost relative to the loop alone.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

SCENARIO = "table4_pacic.toml"


def _scenario(duration_s: float | None = None):
    from paci_mujoco.paths import SCENARIO_DIR
    from paci_mujoco.scenario.load import load_scenario

    over = {} if duration_s is None else {"scenario.duration_s": duration_s}
    return load_scenario(SCENARIO_DIR / SCENARIO, over)


def record_trajectory(sc) -> dict[str, Any]:
    """One untimed closed-loop run: per tick, the controls and the servos' gains and biases as
    the loop left them (they hold for the tick's steps)."""
    from paci_mujoco.sim.loop import Simulation

    sim = Simulation(sc)
    m, d = sim.rig.model, sim.rig.data
    servos = [sim.plant_driver.servo, sim.obstacle_driver.servo]
    ctrl, gain, bias = [], [], []
    sim.start()
    while not sim.done:
        sim.advance(1)  # the tick sets them in its first step; they hold for the others
        ctrl.append(d.ctrl.copy())
        gain.append(m.actuator_gainprm[servos, 0].copy())
        bias.append(m.actuator_biasprm[servos, :3].copy())
    sim.finish()
    return {"ctrl": np.array(ctrl), "gain": np.array(gain), "bias": np.array(bias),
            "servos": servos, "n_steps": sim.n_steps, "spt": sim.spt,
            "final_qpos": d.qpos.copy()}


def _bare_s(sc, traj: dict[str, Any]) -> float:
    """CPU seconds of the replayed trajectory on bare MuJoCo."""
    return replay(sc, traj)[0]


def replay(sc, traj: dict[str, Any]) -> tuple[float, np.ndarray]:
    """Bare MuJoCo along the recorded trajectory: (CPU seconds, final qpos)."""
    from paci_mujoco.sim.loop import Simulation

    sim = Simulation(sc)
    sim.start()  # the same initial state (placement, cruising obstacle)
    m, d = sim.rig.model, sim.rig.data
    servos, spt, n = traj["servos"], traj["spt"], traj["n_steps"]
    ctrl, gain, bias = traj["ctrl"], traj["gain"], traj["bias"]
    changed = np.ones(len(ctrl), bool)
    changed[1:] = np.any(gain[1:] != gain[:-1], axis=1) | np.any(
        (bias[1:] != bias[:-1]).reshape(len(ctrl) - 1, -1), axis=1)
    step, dctrl = mujoco.mj_step, d.ctrl
    t0 = time.process_time()
    for k in range(len(ctrl)):
        if changed[k]:
            m.actuator_gainprm[servos, 0] = gain[k]
            m.actuator_biasprm[servos, :3] = bias[k]
        dctrl[:] = ctrl[k]
        step(m, d, nstep=min(spt, n - k * spt))
    return time.process_time() - t0, d.qpos.copy()


def _closed_s(sc, record: str | None = None) -> float:
    """CPU seconds of `run()` (and of writing the log, for `record` "mcap" or "rerun")."""
    from paci_mujoco.sim.loop import Simulation

    sim = Simulation(sc)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.process_time()
        r = sim.run()
        if record == "mcap":
            from paci_mujoco.record.mcap_log import write_mcap

            write_mcap(Path(tmp) / "bench.mcap", r)
        elif record == "rerun":
            from paci_mujoco.record.rerun_log import log_to_rerun, open_stream

            rec = open_stream("save", Path(tmp) / "bench.rrd")
            log_to_rerun(r, rec)
            rec.flush()
        return time.process_time() - t0


def _envs_s(sc, n: int) -> float:
    """CPU seconds of `n` envs of the same scenario stepping in one process, a Gymnasium
    `SyncVectorEnv` with the paper's f_p as the policy, over one episode each (from after the
    reset, which builds the rigs, to the last step, which finishes the trials)."""
    import gymnasium as gym

    from paci_mujoco.env import ENV_ID

    venv = gym.vector.SyncVectorEnv(
        [lambda: gym.make(ENV_ID, scenario=str(sc.path)) for _ in range(n)])
    try:
        _, info = venv.reset(seed=list(range(n)))
        steps = int(venv.envs[0].unwrapped._sim.n_ticks)
        t0 = time.process_time()
        for _ in range(steps):
            _, _, _, _, info = venv.step(info["f_p_N"].reshape(n, 1))
        return time.process_time() - t0
    finally:
        venv.close()


def sensor_costs_us(n: int = 2000) -> dict:
    """Cost of one control tick's sensor update: the fast path (tabulated rays for the tick's
    10 samples, the signal chain, f_p) and the reference path (a fresh cast of every ray)."""
    from paci_mujoco.sim.loop import Simulation

    sim = Simulation(_scenario(0.01))
    gaps = np.linspace(0.030, 0.0297, sim.spt)
    pr, chain, vf = sim.pr, sim.chain, sim.vf

    def fast():
        _, filt = chain.process(pr.object_output_V(gaps) + pr.params.plate_V)
        vf.update(float(filt[-1]))

    def cast():
        pr.cast_output_V()

    out = {}
    for name, f, reps in (("sensor_update_us", fast, n), ("sensor_raycast_us", cast, n // 20)):
        samples = []
        for _ in range(5):
            t = time.process_time()
            for _ in range(reps):
                f()
            samples.append((time.process_time() - t) / reps * 1e6)
        out[name] = statistics.median(samples)
    return out


def _spread(prefix: str, values: list[float]) -> dict[str, float]:
    return {prefix: statistics.median(values), f"{prefix}_min": min(values),
            f"{prefix}_max": max(values)}


def run_bench(repeats: int = 5, duration_s: float | None = None, *, rerun: bool = True,
              sensor_costs: bool = True, envs: int = 4) -> dict:
    """`repeats` interleaved rounds; medians with min and max (see the module doc). `envs`
    > 0 adds the variant of that many Gymnasium envs stepping in one process (`_envs_s`; its
    ratio is `envs` bare runs' time over theirs), where gymnasium is installed."""
    from paci_mujoco.sim import compiled

    mode = compiled.mode()
    previous = compiled.force("on" if mode == "auto" else mode)  # a long run's loop
    try:
        return _run_bench(repeats, duration_s, rerun=rerun, sensor_costs=sensor_costs,
                          envs=envs)
    finally:
        compiled.force(previous)


def _run_bench(repeats: int, duration_s: float | None, *, rerun: bool, sensor_costs: bool,
               envs: int) -> dict:
    sc = _scenario(duration_s)
    traj = record_trajectory(sc)
    n = traj["n_steps"]
    variants: list[tuple[str, str | None]] = [("closed", None), ("mcap", "mcap")]
    if rerun:
        try:
            import rerun  # noqa: F401

            variants.append(("rerun", "rerun"))
        except ImportError:
            pass
    if envs > 0 and duration_s is None:
        try:
            import gymnasium  # noqa: F401

            variants.append(("envs", "envs"))
        except ImportError:
            pass
    times: dict[str, list[float]] = {"bare": []} | {k: [] for k, _ in variants}

    def timed(name: str, record: str | None) -> float:
        if name == "bare":
            return _bare_s(sc, traj)
        if name == "envs":
            return _envs_s(sc, envs)
        return _closed_s(sc, record)

    for name, record in [("bare", None)] + variants:  # one untimed round first: imports and
        timed(name, record)                             # first-use costs out of the figures
    for r in range(repeats):
        order = [("bare", None)] + variants
        if r % 2:  # alternate the order: neither variant always runs first
            order = order[::-1]
        for name, record in order:
            times[name].append(timed(name, record))
    bare = [n / t for t in times["bare"]]
    closed = [n / t for t in times["closed"]]
    out: dict[str, Any] = {}
    out |= _spread("bare_steps_per_s", bare)
    out |= _spread("closed_loop_steps_per_s", closed)
    out |= _spread("ratio", [b / c for b, c in zip(times["bare"], times["closed"], strict=True)])
    for key, name in (("with_mcap_ratio", "mcap"), ("with_rerun_ratio", "rerun")):
        if name in times:
            out |= _spread(key, [b / c for b, c in zip(times["bare"], times[name], strict=True)])
        else:
            out[key] = float("nan")
    if "envs" in times:
        out |= _spread(f"envs{envs}_ratio", [envs * b / c for b, c in zip(
            times["bare"], times["envs"], strict=True)])
    out |= _spread("mcap_cpu_overhead", [m / c - 1 for m, c in zip(times["mcap"],
                                                                    times["closed"], strict=True)])
    timestep_s = float(sc.rig.timestep_s)
    out |= _spread("realtime_factor", [s * timestep_s for s in closed])
    out["physics_step_us"] = 1e6 / out["bare_steps_per_s"]
    if sensor_costs:
        out.update(sensor_costs_us())
    out["repeats"] = repeats
    out["simulated_s"] = n * timestep_s
    from paci_mujoco.sim.loop import Simulation

    probe = Simulation(sc)  # which sensing the closed loop ran (paci_mujoco.sim.compiled)
    out["compiled_tick"] = probe.compiled_tick
    out["compiled_tick_reason"] = probe.compiled_tick_reason
    return out
