"""Train a policy on the Gymnasium env with Stable-Baselines3, and test it on a held-out grid.

    pip install -e '.[rl]'
    python examples/train_sb3.py [--algo ppo|sac] [--steps 1000000] [--seed 0] [--out out/train]

The env (docs/env/index.md) runs, by default, with ``action="residual"`` on a saturated f_p:
the action, in [-1, 1], is a correction of up to +-10 N added to the paper's f_p clipped at
+-20 N (``fp_limit_N``). The paper's f_p has spikes of a few hundred N when the reading
saturates at contact, which a bounded residual on f_p itself cannot take back; the zero action
is PACIC with that saturation, and the grid reports it beside PACIC and the learnt policy, so
that what the action space gives and what learning adds are told apart. ``--action force``
makes the policy give the force itself; ``--fp-limit-N`` off (a negative value) is the
residual on the paper's f_p, whose zero is PACIC exactly.

Training episodes are ``episodes="varied"``: the obstacle's speed, start gap, start time and
paint are drawn per episode (seeded). The reward is the env's: the largest force, 1 per N, and
the largest retreat beyond ``--retreat-free-m`` (0.10 m), ``--retreat-weight`` (20) per m; a
rail stop ends the episode with -20. Four envs step in one process (SB3's ``DummyVecEnv``;
``--subproc`` puts them in processes) and an ``EvalCallback`` scores the policy on its own env
in the same process every 50k steps, always on the same 12 validation episodes (seeds from
90000, drawn like the training ones; never the grid's). The policy kept is the one that
scored best there (early stopping; ``--keep last`` keeps the last), and the grid also scores
the last one, so that what the selection did shows.

Afterwards the deterministic policy, its zero action and PACIC run the held-out grid, whose
points training never drew exactly (speeds 0.1-0.5 m/s, the eight paints, two start gaps, two
start times), and Table III's White at G_p = 0.8 (the scenario's three trials, seeds 100-102,
whose paper value is 3.81 N). Written to OUT: training.json (budget, curve, grid peaks, White),
learning_curve.png, grid_peaks.png and the policy.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import paci_mujoco.env as penv  # noqa: E402

GRID_SPEEDS_M_S = (0.1, 0.2, 0.3, 0.4, 0.5)
GRID_GAPS_M = (0.055, 0.07)
GRID_START_TIMES_S = (0.05, 0.25)
WHITE_SEEDS = (100, 101, 102)  # table3_position_mode's three trials (seed 100 + trial)
# PACIC itself: the residual action's zero is the paper's f_p exactly.
PACIC_KW = {"action": "residual", "normalize": True}


def env_kw(action: str, limit_N: float, fp_limit_N: float | None = None) -> dict:
    """The learnt policy's env options: a residual on f_p (saturated at fp_limit_N, if given),
    or the force itself, in [-1, 1]."""
    if action == "residual":
        return {"action": action, "residual_limit_N": limit_N, "fp_limit_N": fp_limit_N,
                "normalize": True}
    return {"action": action, "action_limit_N": limit_N, "normalize": True}


def _n(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def make_train_env(randomize_rig: bool = False, retreat_weight: float = 1.0,
                   kw: dict | None = None, rail_penalty: float = 20.0,
                   retreat_free_m: float = 0.0):
    return gym.make(penv.ENV_ID, episodes="varied", randomize_rig=randomize_rig,
                    reward_weights=(1.0, retreat_weight), rail_penalty=rail_penalty,
                    retreat_free_m=retreat_free_m,
                    **(kw or PACIC_KW))


VALIDATION_SEED0 = 90_000  # validation episodes: seeds of their own (the grid's are 10_001 on)


class FixedEpisodes(gym.Wrapper):
    """Resets cycle through `seeds` whatever seed is passed: an `EvalCallback` on this env
    scores every evaluation on the same episodes (its vector env resets once more after the
    last episode, so the cycle holds one unplayed seed at its end)."""

    def __init__(self, env, seeds):
        super().__init__(env)
        self._seeds = [*seeds, seeds[0]]
        self._next = 0

    def reset(self, *, seed=None, options=None):
        seed = self._seeds[self._next]
        self._next = (self._next + 1) % len(self._seeds)
        return self.env.reset(seed=seed, options=options)


def _episode(env, policy, seed, options=None) -> dict:
    obs, info = env.reset(seed=seed, options=options)
    while True:
        obs, _, term, trunc, info = env.step(policy(obs))
        if term or trunc:
            return {"peak_N": info["peak_force_N"], "rail_stop": bool(info["rail_stop"]),
                    "retreat_m": info["max_retreat_m"]}


def grid(policy, paints, kw: dict, quick: bool = False) -> list[dict]:
    env = gym.make(penv.ENV_ID, episodes="varied", **kw)
    rows, seed = [], 10_000  # noise seeds of their own, too
    speeds, gaps, times = (GRID_SPEEDS_M_S, GRID_GAPS_M, GRID_START_TIMES_S) if not quick else \
        (GRID_SPEEDS_M_S[2:3], GRID_GAPS_M[1:], GRID_START_TIMES_S[:1])
    for v in speeds:
        for paint in paints:
            for gap in gaps:
                for t0 in times:
                    seed += 1
                    ep = {"speed_m_s": v, "paint": paint, "start_gap_m": gap,
                          "start_time_s": t0}
                    rows.append({**ep, **_episode(env, policy, seed, {"episode": ep})})
    env.close()
    return rows


def white(policy, kw: dict, quick: bool = False) -> list[dict]:
    env = gym.make(penv.ENV_ID, **kw)  # the scenario's own trial: Table III, White
    out = [_episode(env, policy, s) for s in (WHITE_SEEDS[:1] if quick else WHITE_SEEDS)]
    env.close()
    return out


def _versions() -> dict[str, str]:
    """The versions the run used (they change what PPO does)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("stable-baselines3", "torch", "gymnasium", "mujoco", "numpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def _mean_peak(rows) -> float | None:
    """The mean peak over the episodes with a contact (None: none had one)."""
    peaks = [r["peak_N"] for r in rows if r["peak_N"] is not None]
    return statistics.fmean(peaks) if peaks else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--randomize-rig", action="store_true")
    ap.add_argument("--action", choices=("residual", "force"), default="residual",
                    help="residual: a correction added to the paper's f_p (saturated at "
                         "--fp-limit-N); force: the policy gives the admittance part's force")
    ap.add_argument("--limit-N", type=float, default=10.0,
                    help="the action's bound in N (the normalised action times this)")
    ap.add_argument("--fp-limit-N", type=float, default=20.0,
                    help="residual: saturate the paper's f_p at +- this first (the zero action "
                         "is then PACIC with a saturated virtual force); <= 0: no saturation, "
                         "the zero action is PACIC exactly")
    ap.add_argument("--retreat-weight", type=float, default=20.0,
                    help="reward per m of the largest retreat beyond --retreat-free-m")
    ap.add_argument("--retreat-free-m", type=float, default=0.10,
                    help="retreat the reward does not count (the env's retreat_free_m)")
    ap.add_argument("--rail-penalty", type=float, default=20.0)
    ap.add_argument("--n-envs", type=int, default=4)
    ap.add_argument("--subproc", action="store_true",
                    help="the training envs in worker processes (SB3's SubprocVecEnv)")
    ap.add_argument("--sde", action="store_true",
                    help="generalised state-dependent exploration (smooth in time)")
    ap.add_argument("--log-std-init", type=float, default=-1.5,
                    help="PPO: the initial log standard deviation of the normalised action")
    ap.add_argument("--out", type=Path, default=Path("out/train"))
    ap.add_argument("--eval-every", type=int, default=50_000)
    ap.add_argument("--validation", type=int, default=12,
                    help="fixed varied episodes the EvalCallback scores every --eval-every "
                         "steps (seeds from 90000; never the grid's)")
    ap.add_argument("--keep", choices=("best", "last"), default="best",
                    help="the policy the grid scores: the best on the validation episodes "
                         "(early stopping), or the last")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: a small grid (one speed, two paints), one White trial")
    a = ap.parse_args(argv)
    try:
        import torch
        from stable_baselines3 import PPO, SAC
        from stable_baselines3.common.callbacks import EvalCallback
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.monitor import Monitor
        from stable_baselines3.common.vec_env import SubprocVecEnv
    except ImportError:
        print("train_sb3.py needs the rl extra: pip install -e '.[rl]'", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    from paci_mujoco.rig.materials import COLOR_NAMES

    a.out.mkdir(parents=True, exist_ok=True)
    if a.fp_limit_N is not None and a.fp_limit_N <= 0:
        a.fp_limit_N = None
    kw = env_kw(a.action, a.limit_N, a.fp_limit_N)
    venv = make_vec_env(make_train_env, n_envs=a.n_envs, seed=a.seed,
                        env_kwargs={"randomize_rig": a.randomize_rig,
                                    "retreat_weight": a.retreat_weight, "kw": kw,
                                    "rail_penalty": a.rail_penalty,
                                    "retreat_free_m": a.retreat_free_m},
                        vec_env_cls=SubprocVecEnv if a.subproc else None)
    n_val = 2 if a.quick else a.validation
    eval_env = Monitor(FixedEpisodes(make_train_env(a.randomize_rig, a.retreat_weight, kw,
                                                    a.rail_penalty, a.retreat_free_m),
                                     [VALIDATION_SEED0 + j for j in range(n_val)]))
    evals = EvalCallback(eval_env, n_eval_episodes=n_val,
                         eval_freq=max(a.eval_every // a.n_envs, 1), log_path=str(a.out / "eval"),
                         best_model_save_path=str(a.out / "best"), deterministic=True,
                         verbose=0)
    if a.algo == "ppo":
        n_steps = min(1024, max(64, a.steps // a.n_envs))  # per env and rollout
        model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(256, n_steps), n_epochs=10,
                    learning_rate=3e-4, gamma=0.999, gae_lambda=0.95, clip_range=0.2,
                    policy_kwargs={"net_arch": [64, 64], "log_std_init": a.log_std_init},
                    use_sde=a.sde, sde_sample_freq=-1, seed=a.seed, device="cpu", verbose=0)
    else:
        model = SAC("MlpPolicy", venv, learning_rate=3e-4, buffer_size=200_000,
                    batch_size=256, gamma=0.999, train_freq=8, gradient_steps=4,
                    policy_kwargs={"net_arch": [64, 64]}, seed=a.seed, device="cpu", verbose=0)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=a.steps, callback=evals)
    wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    model.save(a.out / f"policy_{a.algo}")
    last = model
    best_zip = a.out / "best" / "best_model.zip"
    if a.keep == "best" and best_zip.exists():
        model = (PPO if a.algo == "ppo" else SAC).load(best_zip, device="cpu")
    kept_at = int(evals.evaluations_timesteps[int(np.argmax(
        [np.mean(r) for r in evals.evaluations_results]))]) if a.keep == "best" and \
        evals.evaluations_results else a.steps

    def learnt(obs):
        return model.predict(obs, deterministic=True)[0]

    def learnt_last(obs):
        return last.predict(obs, deterministic=True)[0]

    def pacic(obs):
        return np.zeros(1)

    print(f"trained {a.steps} steps in {wall_s:.0f} s wall, {cpu_s:.0f} s CPU; evaluating",
          file=sys.stderr)
    paints = COLOR_NAMES[:2] if a.quick else COLOR_NAMES
    g_pol, g_pac = grid(learnt, paints, kw, a.quick), grid(pacic, paints, PACIC_KW, a.quick)
    w_pol, w_pac = white(learnt, kw, a.quick), white(pacic, PACIC_KW, a.quick)
    # The policy's own zero action, where it is not PACIC (a saturated f_p): what the action
    # space gives before any learning.
    base = a.action == "residual" and a.fp_limit_N is not None
    g_base = grid(pacic, paints, kw, a.quick) if base else None
    w_base = white(pacic, kw, a.quick) if base else None
    g_last = grid(learnt_last, paints, kw, a.quick) if model is not last else g_pol
    curve = {"timesteps": [int(t) for t in evals.evaluations_timesteps],
             "mean_return": [float(np.mean(r)) for r in evals.evaluations_results]}
    summary = {
        "algo": a.algo, "steps": a.steps, "seed": a.seed, "randomize_rig": a.randomize_rig,
        "reward_weights": [1.0, a.retreat_weight], "rail_penalty": a.rail_penalty,
        "retreat_free_m": a.retreat_free_m,
        "wall_s": wall_s, "cpu_s": cpu_s, "machine": os.environ.get("PACI_MACHINE", ""),
        "env": {**kw, "episodes": "varied"}, "n_envs": a.n_envs, "curve": curve,
        "validation_episodes": n_val, "keep": a.keep, "kept_policy_steps": kept_at,
        "versions": _versions(),
        "last_policy_grid_mean_peak_N": _mean_peak(g_last),
        "last_policy_grid_rail_stops": sum(r["rail_stop"] for r in g_last),
        "grid": {"points": len(g_pol),
                 "policy_mean_peak_N": _mean_peak(g_pol), "pacic_mean_peak_N": _mean_peak(g_pac),
                 "policy_no_contact": sum(r["peak_N"] is None for r in g_pol),
                 "pacic_no_contact": sum(r["peak_N"] is None for r in g_pac),
                 "policy_rail_stops": sum(r["rail_stop"] for r in g_pol),
                 "pacic_rail_stops": sum(r["rail_stop"] for r in g_pac),
                 "policy_wins": sum(p["peak_N"] is not None and q["peak_N"] is not None and
                                    p["peak_N"] < q["peak_N"] for p, q in zip(g_pol, g_pac,
                                                                              strict=True)),
                 "rows_policy": g_pol, "rows_pacic": g_pac,
                 **({"zero_action_mean_peak_N": _mean_peak(g_base),
                     "zero_action_rail_stops": sum(r["rail_stop"] for r in g_base),
                     "zero_action_no_contact": sum(r["peak_N"] is None for r in g_base),
                     "rows_zero_action": g_base} if base else {})},
        "table3_white": {"paper_N": 3.81, "policy_peaks_N": [r["peak_N"] for r in w_pol],
                         "pacic_peaks_N": [r["peak_N"] for r in w_pac],
                         "policy_mean_N": _mean_peak(w_pol), "pacic_mean_N": _mean_peak(w_pac),
                         "policy_rail_stops": sum(r["rail_stop"] for r in w_pol),
                         **({"zero_action_peaks_N": [r["peak_N"] for r in w_base],
                             "zero_action_mean_N": _mean_peak(w_base)} if base else {})},
    }
    (a.out / "training.json").write_text(json.dumps(summary, indent=1) + "\n")
    _figures(a.out, summary)
    g, w = summary["grid"], summary["table3_white"]
    print(f"grid ({g['points']} points): mean peak {_n(g['policy_mean_peak_N'])} N (policy) vs "
          f"{_n(g['pacic_mean_peak_N'])} N (PACIC); rail stops {g['policy_rail_stops']} vs "
          f"{g['pacic_rail_stops']}; no contact {g['policy_no_contact']} vs "
          f"{g['pacic_no_contact']}; policy lower on {g['policy_wins']}")
    print(f"Table III White: {_n(w['policy_mean_N'])} N (policy) vs {_n(w['pacic_mean_N'])} N "
          f"(PACIC; paper 3.81 N)")
    print(f"the policy kept: {a.keep}, from {kept_at} steps; the last policy's grid mean "
          f"{_n(summary['last_policy_grid_mean_peak_N'])} N, rail stops "
          f"{summary['last_policy_grid_rail_stops']}")
    if base:
        print(f"the zero action (f_p saturated at {a.fp_limit_N:g} N): grid "
              f"{_n(g['zero_action_mean_peak_N'])} N, rail stops {g['zero_action_rail_stops']}, "
              f"no contact {g['zero_action_no_contact']}; White {_n(w['zero_action_mean_N'])} N")
    return 0


def _figures(out: Path, s: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    c = s["curve"]
    ax.plot(c["timesteps"], c["mean_return"], "o-")
    ax.xaxis.set_major_formatter(plt.FuncFormatter(lambda x, _: f"{x / 1e3:.0f}k"))
    ax.set_xlabel("training steps (1 kHz ticks)")
    ax.set_ylabel("mean evaluation return")
    n_val = s.get("validation_episodes")
    what = f"the same {n_val} validation episodes" if n_val else "6 new varied episodes"
    ax.set_title(f"{s['algo'].upper()}: mean return on {what} per point", fontsize=9)
    kept = s.get("kept_policy_steps")
    if kept is not None and s.get("keep") == "best":
        ax.axvline(kept, color="0.5", ls=":", lw=1)
        ax.annotate("kept", (kept, ax.get_ylim()[0]), fontsize=8, color="0.4",
                    xytext=(3, 3), textcoords="offset points")
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=120)
    plt.close(fig)

    g = s["grid"]

    def peaks(rows):
        return np.array([r["peak_N"] if r["peak_N"] is not None else np.nan for r in rows])

    pol, pac = peaks(g["rows_policy"]), peaks(g["rows_pacic"])
    zero = peaks(g["rows_zero_action"]) if "rows_zero_action" in g else None
    speeds = np.array([r["speed_m_s"] for r in g["rows_pacic"]])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.5, 4))
    sc = ax.scatter(pac, pol, c=speeds, cmap="viridis", s=14, label="learnt policy")
    if zero is not None:
        ax.scatter(pac, zero, marker="x", c="0.6", s=10, lw=0.7, label="its zero action")
    lim = [0, np.nanmax(np.concatenate([pac, pol])) * 1.05]
    ax.plot(lim, lim, "k--", lw=0.8)
    ax.set_xlabel("PACIC peak force (N)")
    ax.set_ylabel("peak force (N)")
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(f"held-out grid, {g['points']} episodes", fontsize=9)
    fig.colorbar(sc, ax=ax, label="obstacle speed (m/s)")
    vs = sorted(set(speeds.tolist()))
    for y, name, style in ((pac, "PACIC", "s-"), (zero, "zero action", "x--"),
                           (pol, "learnt policy", "o-")):
        if y is not None:
            bx.plot(vs, [np.nanmean(y[speeds == v]) for v in vs], style,
                    label=f"{name}: mean {np.nanmean(y):.2f} N")
    bx.set_xlabel("obstacle speed (m/s)")
    bx.set_ylabel("mean peak force over paints, gaps, start times (N)")
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "grid_peaks.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
