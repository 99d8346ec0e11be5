"""Search a small policy for the Gymnasium env with the cross-entropy method (CEM).

The policy scales and limits the paper's virtual force, ``a = clip(g * f_p, -L, L)`` (g = 1 and
L = inf is PACIC), and CEM searches (g, L) for the best return of the env's default reward,
``-(F_max / 1 N + R_max / 0.1 m)``: the largest contact force against the retreat it costs.
Every candidate is evaluated on the same two seeds (common random numbers). About a minute of
CPU:

    python examples/env_search.py [--iterations 5] [--population 8]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import paci_mujoco.env as penv


def episode(env, g: float, limit_N: float, seed: int) -> tuple[float, dict]:
    obs, info = env.reset(seed=seed)
    total = 0.0
    while True:
        a = np.clip(g * info["f_p_N"], -limit_N, limit_N)
        obs, reward, terminated, truncated, info = env.step(np.array([a]))
        total += reward
        if terminated or truncated:
            return total, info


def evaluate(env, theta: np.ndarray, seeds: list[int]) -> tuple[float, float, float]:
    """Mean return, mean peak force (N) and mean retreat (m) of policy theta = (g, log10 L)."""
    g, limit_N = float(theta[0]), float(10.0 ** theta[1])
    out = [episode(env, g, limit_N, s) for s in seeds]
    return (float(np.mean([r for r, _ in out])),
            float(np.mean([i["peak_force_N"] or 0.0 for _, i in out])),
            float(np.mean([i["max_retreat_m"] for _, i in out])))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--population", type=int, default=8)
    p.add_argument("--elite", type=int, default=3)
    p.add_argument("--seeds", default="100,101")
    p.add_argument("--scenario", default="table3_position_mode")
    a = p.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    env = gym.make(penv.ENV_ID, scenario=a.scenario)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    ret, peak, retreat = evaluate(env, np.array([1.0, 3.0]), seeds)
    print(f"PACIC (g = 1, no limit): return {ret:.3f}, peak {peak:.3f} N, retreat "
          f"{1e3 * retreat:.1f} mm")
    mean, sd = np.array([1.0, 1.5]), np.array([0.5, 0.7])  # g, log10 of the limit in N
    best = (-np.inf, None, None, None)
    for it in range(a.iterations):
        pop = mean + sd * rng.standard_normal((a.population, 2))
        pop[:, 0] = np.clip(pop[:, 0], 0.0, 3.0)
        pop[:, 1] = np.clip(pop[:, 1], -1.0, 3.0)
        scores = [evaluate(env, th, seeds) for th in pop]
        order = np.argsort([-s[0] for s in scores])
        elite = pop[order[:a.elite]]
        mean, sd = elite.mean(axis=0), elite.std(axis=0) + 0.02
        top = scores[order[0]]
        if top[0] > best[0]:
            best = (top[0], pop[order[0]], top[1], top[2])
        print(f"iteration {it}: best return {top[0]:.3f} (g = {pop[order[0]][0]:.3f}, L = "
              f"{10 ** pop[order[0]][1]:.2f} N): peak {top[1]:.3f} N, retreat "
              f"{1e3 * top[2]:.1f} mm")
    ret, th, peak, retreat = best
    print(f"best: g = {th[0]:.3f}, L = {10 ** th[1]:.2f} N: return {ret:.3f}, peak {peak:.3f} N, "
          f"retreat {1e3 * retreat:.1f} mm")
    held_out = [s + 1000 for s in range(4)]  # seeds the search never saw
    for name, theta in (("PACIC", np.array([1.0, 3.0])), ("best", th)):
        ret, peak, retreat = evaluate(env, theta, held_out)
        print(f"held-out seeds {held_out[0]}-{held_out[-1]}, {name}: return {ret:.3f}, peak "
              f"{peak:.3f} N, retreat {1e3 * retreat:.1f} mm")
    print(f"({time.perf_counter() - t0:.0f} s)")
    env.close()


if __name__ == "__main__":
    main()
