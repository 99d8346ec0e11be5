"""The Gymnasium env: registration, the checker, seeding, the PACIC policy reproducing `run`,
the reward's closed form, envs sharing a process, bad actions and arguments, the options."""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import paci_mujoco as pm  # noqa: E402
import paci_mujoco.env as penv  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _episode(env, policy, seed):
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        assert env.observation_space.contains(obs)
        total += reward
        steps += 1
        if terminated or truncated:
            return info, total, steps


def _run_cli(scenario, seed, *sets):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH",
                                                                                     "")]))
    args = [sys.executable, "-m", "paci_mujoco.cli.main", "run", scenario, "--seed", str(seed),
            "--trials", "1", "--json"]
    for s in sets:
        args += ["--set", s]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["trials"][0]


def test_make_registers_the_id_with_table3_white_by_default():
    env = gym.make(penv.ENV_ID)
    u = env.unwrapped
    assert u.sc.name == "table3_position_mode" and u.sc.obstacle.color == "white"
    assert u.sc.gp == 0.8
    assert env.observation_space.shape == (5,) and env.action_space.shape == (1,)
    env.close()


def _check_env_warnings(**kw):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(penv.ENV_ID, overrides={"scenario.duration_s": 0.05}, **kw)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()
    assert mujoco.get_mjcb_control() is None
    return [str(w.message) for w in caught]


def test_check_env_passes_without_warnings_normalised():
    assert _check_env_warnings(normalize=True, action="residual") == []


def test_check_env_warns_raw_only_of_the_unnormalised_spaces():
    caught = _check_env_warnings()
    assert caught and all("normalized" in w or "infinity" in w for w in caught), caught


@pytest.mark.parametrize("scenario, seed", [("table3_position_mode", 100),
                                            ("table4_pacic", 201),
                                            ("fig9_trajectory", 3)])
def test_the_pacic_policy_reproduces_run(scenario, seed):
    """The policy that returns info["f_p_N"] gives `paci-mujoco run`'s peak (to 1 %)."""
    env = gym.make(penv.ENV_ID, scenario=scenario)
    info, _, steps = _episode(env, penv.make_policy_pacic(), seed)
    env.close()
    ref = _run_cli(scenario, seed)
    assert steps == round(env.unwrapped.sc.duration_s * 1000)  # one step per 1 kHz tick
    assert info["peak_force_N"] == pytest.approx(ref["peak_force_N"], rel=0.01)
    assert info["contact_time_s"] == pytest.approx(ref["contact_time_s"], abs=1e-3)
    assert info["rail_stop"] == ref["rail_stop"]


def test_zero_action_is_the_run_without_virtual_force():
    """Action 0 feeds the admittance part nothing: the run with G_p = 0 (Table III's
    "w/o reduction"), whose virtual force is 0."""
    env = gym.make(penv.ENV_ID)
    info, _, _ = _episode(env, lambda o, i: np.zeros(1), 100)
    env.close()
    ref = _run_cli("table3_position_mode", 100, "controller.gp=0.0")
    assert info["peak_force_N"] == pytest.approx(ref["peak_force_N"], rel=0.01)


def test_return_is_minus_weighted_max_force_and_retreat():
    w = (2.0, 30.0)
    env = gym.make(penv.ENV_ID, reward_weights=w)
    info, total, _ = _episode(env, penv.make_policy_pacic(), 7)
    env.close()
    r = info["result"]
    f_max = np.max(r.meas["contact_force_N"])
    retreat = np.max(-(r.meas["plant_x_m"] - r.meas["plant_x_m"][0]))
    assert total == pytest.approx(-(w[0] * f_max + w[1] * retreat), rel=1e-9)
    assert retreat > 0.05  # the PACIC policy retreats (about 130 mm for White)


def test_free_retreat_is_not_counted_in_the_return():
    """retreat_free_m = r0: the return is -(w_F F_max + w_R max(0, R_max - r0)), from the
    record (the PACIC policy retreats about 130 mm for White: 60 mm of it are counted)."""
    w, r0 = (1.0, 50.0), 0.07
    env = gym.make(penv.ENV_ID, reward_weights=w, retreat_free_m=r0)
    info, total, _ = _episode(env, penv.make_policy_pacic(), 7)
    env.close()
    r = info["result"]
    f_max = np.max(r.meas["contact_force_N"])
    retreat = np.max(-(r.meas["plant_x_m"] - r.meas["plant_x_m"][0]))
    assert retreat > r0 + 0.03
    assert total == pytest.approx(-(w[0] * f_max + w[1] * (retreat - r0)), rel=1e-9)


def test_a_saturated_fp_feeds_the_admittance_part_the_clipped_paper_force():
    """fp_limit_N = L with a zero residual: each tick's force is clip(f_p, -L, L), f_p being
    the paper's virtual force of that tick (info["f_p_N"]); PACIC's f_p goes past L."""
    lim = 20.0
    env = gym.make(penv.ENV_ID, action="residual", fp_limit_N=lim, residual_limit_N=5.0)
    obs, info = env.reset(seed=100)
    fed, paper = [], []
    while True:
        paper.append(info["f_p_N"])
        obs, _, terminated, truncated, info = env.step(np.array([1.0]))  # +1 N residual
        fed.append(env.unwrapped._ctrl.force_N)
        if terminated or truncated:
            break
    env.close()
    paper = np.array(paper)
    assert np.max(np.abs(paper)) > 2 * lim
    np.testing.assert_array_equal(np.array(fed), np.clip(paper, -lim, lim) + 1.0)


def test_reset_seeds_like_run_and_is_deterministic():
    env = gym.make(penv.ENV_ID, overrides={"scenario.duration_s": 0.3})
    a, _ = env.reset(seed=3)
    steps_a = [env.step(np.array([0.5]))[0] for _ in range(200)]
    b, _ = env.reset(seed=3)
    steps_b = [env.step(np.array([0.5]))[0] for _ in range(200)]
    c, _ = env.reset(seed=4)
    steps_c = [env.step(np.array([0.5]))[0] for _ in range(200)]
    env.close()
    np.testing.assert_array_equal(np.array(steps_a), np.array(steps_b))
    assert not np.array_equal(np.array(steps_a), np.array(steps_c))  # the noise differs
    assert env.unwrapped.trial_seed == 4


def test_an_episode_ended_early_leaves_no_global_state_and_frees_the_process():
    env = gym.make(penv.ENV_ID)
    env.reset(seed=1)
    for _ in range(10):
        env.step(np.zeros(1))
    env.close()
    assert mujoco.get_mjcb_control() is None
    # Another env, and a plain run, work afterwards.
    other = gym.make(penv.ENV_ID, overrides={"scenario.duration_s": 0.02})
    _episode(other, lambda o, i: np.zeros(1), 1)
    other.close()
    pm.Simulation(pm.load_scenario("table3_position_mode",
                                   {"scenario.duration_s": 0.02})).run()


def _arrays_equal(a, b):
    for k in a.meas:
        assert np.array_equal(a.meas[k], b.meas[k]), k
    for k in a.ctrl:
        assert np.array_equal(a.ctrl[k], b.ctrl[k]), k


def test_two_envs_stepped_in_alternation_give_their_runs_bit_for_bit():
    """Two open episodes in one process, stepped in turn, each with a plain Simulation built
    and run in between: every array is that of the run with the same seed."""
    over = {"scenario.duration_s": 0.4}
    envs = [gym.make(penv.ENV_ID, overrides=over), gym.make(penv.ENV_ID, scenario="table4_pacic",
                                                         overrides=over)]
    infos = [e.reset(seed=s)[1] for e, s in zip(envs, (5, 6), strict=True)]
    mid = pm.Simulation(pm.load_scenario("situation_c", {"scenario.duration_s": 0.05})).run()
    done = [False, False]
    last = [None, None]
    while not all(done):
        for j, e in enumerate(envs):
            if not done[j]:
                _, _, term, trunc, infos[j] = e.step(np.array([infos[j]["f_p_N"]]))
                done[j] = term or trunc
                last[j] = infos[j]
    for j, (e, seed) in enumerate(zip(envs, (5, 6), strict=True)):
        ref = pm.Simulation(e.unwrapped.sc, seed=seed).run()
        _arrays_equal(ref, last[j]["result"])
        e.close()
    assert mid.meta["complete"]


def test_a_sync_vector_env_of_4_with_the_fp_policy_gives_the_peaks_of_4_runs():
    from paci_mujoco.analysis.metrics import simulation_metrics

    seeds = [100, 101, 102, 103]
    venv = gym.vector.SyncVectorEnv([lambda: gym.make(penv.ENV_ID) for _ in seeds])
    _, info = venv.reset(seed=seeds)
    peaks = [None] * 4
    for _ in range(2000):
        _, _, term, trunc, info = venv.step(info["f_p_N"].reshape(4, 1))
        for j in np.flatnonzero(term | trunc):
            peaks[j] = info["peak_force_N"][j]
        if all(p is not None for p in peaks):
            break
    venv.close()
    sc = pm.load_scenario("table3_position_mode")
    for j, seed in enumerate(seeds):
        sim = pm.Simulation(sc, seed=seed)
        ref = simulation_metrics(sim, sim.run())
        assert peaks[j] == ref.peak_force_N  # the same run: equal, not close


@pytest.mark.parametrize("bad, what", [(None, "None"), (np.array([np.nan]), "finite"),
                                       (np.array([np.inf]), "finite"),
                                       (np.zeros(2), r"shape \(2,\)"),
                                       (np.zeros((1, 1)), r"shape \(1, 1\)"),
                                       ("x", "numbers")])
def test_a_bad_action_raises_at_that_step_naming_it(bad, what):
    env = gym.make(penv.ENV_ID, overrides={"scenario.duration_s": 0.05})
    env.reset(seed=1)
    env.step(np.zeros(1))
    with pytest.raises(ValueError, match=what):
        env.step(bad)
    env.close()


@pytest.mark.parametrize("kw, key", [({"action_limit_N": -1.0}, "env.action_limit_N"),
                                     ({"action": "torque"}, "env.action"),
                                     ({"episodes": "random"}, "env.episodes"),
                                     ({"render_mode": "human"}, "env.render_mode"),
                                     ({"normalize": 1}, "env.normalize"),
                                     ({"reward_weights": (1.0, -2.0)},
                                      "env.retreat_weight_per_m")])
def test_a_bad_constructor_argument_is_one_schema_error(kw, key):
    from paci_mujoco.errors import UserError

    with pytest.raises(UserError, match=key) as e:
        penv.ImpactReductionEnv(**kw)
    assert "\n" not in str(e.value)


def test_the_residual_action_zero_is_pacic_exactly():
    over = {"scenario.duration_s": 0.5}
    env = gym.make(penv.ENV_ID, overrides=over, action="residual", normalize=True)
    assert env.action_space.low[0] == -1.0 and env.action_space.high[0] == 1.0
    info, _, _ = _episode(env, lambda o, i: np.zeros(1), 9)
    ref = pm.Simulation(env.unwrapped.sc, seed=9).run()
    _arrays_equal(ref, info["result"])
    env.close()


def test_normalised_observations_are_the_raw_ones_over_the_documented_scales():
    raw = gym.make(penv.ENV_ID, overrides={"scenario.duration_s": 0.3})
    nor = gym.make(penv.ENV_ID, overrides={"scenario.duration_s": 0.3}, normalize=True,
                   action="residual")
    a, _ = raw.reset(seed=2)
    b, info = nor.reset(seed=2)
    for _ in range(250):
        a, *_, ia = raw.step(np.array([info["f_p_N"]]))
        b, *_, info = nor.step(np.zeros(1))
    np.testing.assert_array_equal(b, np.clip(a / penv.OBSERVATION_SCALES, -10, 10))
    assert nor.observation_space.contains(b)


def test_varied_episodes_are_seeded_and_drawn_from_the_documented_ranges():
    env = gym.make(penv.ENV_ID, episodes="varied", randomize_rig=True)
    u = env.unwrapped
    seen = []
    for seed in (1, 2, 1):
        env.reset(seed=seed)
        seen.append(dict(u.episode))
    assert seen[0] == seen[2] and seen[0] != seen[1]
    draws = []
    env.reset(seed=3)
    for _ in range(20):
        env.reset()
        draws.append(dict(u.episode))
    for key, (lo, hi) in penv.VARIED_RANGES.items():
        vals = [d[key] for d in draws]
        assert lo <= min(vals) and max(vals) <= hi and len(set(vals)) == 20
    assert len({d["paint"] for d in draws}) >= 4
    sc = u._episode_sc
    assert -sc.obstacle.speed_m_s == pytest.approx(draws[-1]["speed_m_s"])
    assert sc.obstacle.color == draws[-1]["paint"]
    from paci_mujoco.rig.priors import PRIORS

    for p in PRIORS:
        if p.name in penv.RANDOMIZED_PRIORS:
            vals = [d["rig"][p.name] for d in draws]
            assert p.lo <= min(vals) and max(vals) <= p.hi and len(set(vals)) == 20
    env.close()


def test_a_varied_episode_has_its_contact_after_the_drawn_start_time():
    env = gym.make(penv.ENV_ID, episodes="varied")
    info, _, _ = _episode(env, lambda o, i: np.zeros(1), 4)
    ep = env.unwrapped.episode
    # Standing still until the start time, then at most the drawn speed (and a ramp).
    earliest = ep["start_time_s"] + (ep["start_gap_m"] - 0.001) / ep["speed_m_s"]
    assert info["contact_time_s"] is not None and info["contact_time_s"] >= earliest
    assert not info["rail_stop"]
    env.close()


def test_render_gives_an_image_or_one_clear_error():
    env = gym.make(penv.ENV_ID, overrides={"scenario.duration_s": 0.02}, render_mode="rgb_array",
                   render_width=64, render_height=48)
    env.reset(seed=1)
    try:
        img = env.render()
    except RuntimeError as e:
        assert "MUJOCO_GL" in str(e) and "\n" not in str(e)
    else:
        assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    env.close()


def _short_env():
    import paci_mujoco.env  # noqa: F401  (a spawned worker registers the id itself)

    return gym.make(penv.ENV_ID, overrides={"scenario.duration_s": 0.05})


def test_async_vector_env_runs_episodes_in_processes():
    venv = gym.vector.AsyncVectorEnv([_short_env, _short_env], context="spawn")
    try:
        obs, _ = venv.reset(seed=[1, 2])
        for _ in range(60):  # past the 50-tick episode: the vector env resets it
            obs, reward, terminated, truncated, info = venv.step(np.zeros((2, 1)))
        assert obs.shape == (2, 5) and np.all(np.isfinite(obs))
    finally:
        venv.close()


def test_make_vec_of_two_steps_both_episodes():
    venv = gym.make_vec(penv.ENV_ID, num_envs=2, vectorization_mode="sync",
                        overrides={"scenario.duration_s": 0.05})
    try:
        venv.reset(seed=[1, 2])
        for _ in range(60):
            obs, *_ = venv.step(np.zeros((2, 1)))
        assert obs.shape == (2, 5) and np.all(np.isfinite(obs))
    finally:
        venv.close()


def test_two_envs_in_two_threads_give_their_runs():
    import threading

    over = {"scenario.duration_s": 0.3}
    out, errors = {}, []

    def work(j, seed):
        try:
            env = gym.make(penv.ENV_ID, overrides=over)
            info, _, _ = _episode(env, penv.make_policy_pacic(), seed)
            out[j] = info["result"]
            env.close()
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(j, 20 + j)) for j in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    sc = pm.load_scenario("table3_position_mode", over)
    for j in range(2):
        _arrays_equal(pm.Simulation(sc, seed=20 + j).run(), out[j])


def test_render_through_egl_gives_the_rig_image_where_egl_exists():
    """In a fresh process with MUJOCO_GL=egl (the backend is chosen at import): an image of
    the requested size that is not blank, or the one clear error where EGL does not work."""
    code = ("import gymnasium as gym, numpy as np, paci_mujoco.env as penv\n"
            "env = gym.make(penv.ENV_ID, overrides={'scenario.duration_s': 0.02},"
            " render_mode='rgb_array', render_width=64, render_height=48)\n"
            "env.reset(seed=1)\n"
            "try:\n"
            "    img = env.render()\n"
            "except RuntimeError as e:\n"
            "    print('NOGL', e)\n"
            "else:\n"
            "    print('IMG', img.shape, img.dtype, int(img.std() > 0))\n")
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env=env)
    assert r.returncode == 0, r.stderr
    out = r.stdout.strip().splitlines()[-1]
    if out.startswith("NOGL"):
        assert "MUJOCO_GL" in out
    else:
        assert out == "IMG (48, 64, 3) uint8 1"


@pytest.mark.parametrize("overrides, words", [
    ({1: 2}, "override key 1: a key is a dotted name"),
    ([], "'env.overrides' must be a table"),
    ("obstacle.color=red", "'env.overrides' must be a table"),
])
def test_overrides_that_are_no_table_of_dotted_keys_are_one_error(overrides, words):
    with pytest.raises(pm.UserError, match=words):
        gym.make(penv.ENV_ID, overrides=overrides)


def test_the_scenario_argument_names_what_is_wrong():
    with pytest.raises(pm.UserError, match="5: no such scenario file"):
        gym.make(penv.ENV_ID, scenario=5)


def test_a_render_mode_that_is_no_text_is_one_error_naming_it():
    # gym.make(render_mode=3) fails inside gymnasium.make, before the env is built; built
    # directly, the env says what is allowed
    with pytest.raises(pm.UserError, match="env.render_mode"):
        penv.ImpactReductionEnv(render_mode=3)
