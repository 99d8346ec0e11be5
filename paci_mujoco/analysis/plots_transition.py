"""Figure of the smooth-transition analysis: f_tra(t)/f_tra(0) as in ``fig:graph_gen_ftra``."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from paci_mujoco.analysis.transition import f_tra, f_tra_initial, omega_i_range, t_ex

# The paper's figure: sigma = 0.05, nu = 0.3, omega_a = 10, zeta_i = 1 (M_i cancels in the ratio).
DEFAULT_RATIOS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)


def plot_ftra(
    path: str | Path,
    *,
    sigma_m: float = 0.05,
    nu_m_s: float = 0.3,
    omega_a: float = 10.0,
    zeta_i: float = 1.0,
    M_i: float = 1.0,
    ratios: Sequence[float] = DEFAULT_RATIOS,
    t_max_s: float = 1.0,
) -> Path:
    """Write a PNG of f_tra(t)/f_tra(0) (``eq:ftra``) for several omega_i/omega_a.

    Left: the curves; those inside ``eq:omega_i_condition_best`` (2 zeta_i < omega_i/omega_a
    <= 4 zeta_i) solid, the others dashed, each extremum after contact (``eq:tex``) marked.
    Right: omega_a t_ex against omega_i/omega_a, with the condition's band shaded: t_ex > 0 means
    an extremum after contact. Returns the path written.
    """
    path = Path(path)
    lo, hi = omega_i_range(zeta_i, omega_a)
    t = np.linspace(0.0, t_max_s, 1001)
    fig = Figure(figsize=(10.0, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(1, 2, width_ratios=(1.4, 1.0))
    for i, r in enumerate(ratios):
        w_i = r * omega_a
        D_i, K_i = 2.0 * zeta_i * w_i * M_i, w_i * w_i * M_i
        kw = dict(D_i=D_i, K_i=K_i, omega_a=omega_a, sigma_m=sigma_m, nu_m_s=nu_m_s)
        f0 = f_tra_initial(D_i=D_i, K_i=K_i, sigma_m=sigma_m, nu_m_s=nu_m_s)
        inside = lo < w_i <= hi
        color = f"C{i % 10}"
        ax.plot(
            t,
            f_tra(t, **kw) / f0,
            color=color,
            linestyle="-" if inside else "--",
            label=f"{r:g}",
        )
        te = t_ex(**kw)
        if 0.0 < te <= t_max_s:
            ax.plot([te], [float(f_tra(te, **kw)) / f0], "o", color=color, markersize=5)
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    ax.axhline(1.0, color="0.6", linewidth=0.8, linestyle=":")
    ax.set_xlabel("time from contact t (s)")
    ax.set_ylabel(r"$f_\mathrm{tra}(t)/f_\mathrm{tra}(0)$")
    ax.set_title(
        rf"$\sigma$={sigma_m:g} m, $\nu$={nu_m_s:g} m/s, $\omega_a$={omega_a:g} rad/s, "
        rf"$\zeta_i$={zeta_i:g}; dots: extremum",
        fontsize=9,
    )
    ax.legend(title=r"$\omega_i/\omega_a$ (solid: inside condition)", fontsize=8, title_fontsize=8)

    r = np.linspace(0.5, max(max(ratios), 4.0 * zeta_i) * 1.1, 2000)
    w = r * omega_a
    te = np.array(
        [
            t_ex(
                D_i=2 * zeta_i * wi * M_i,
                K_i=wi * wi * M_i,
                omega_a=omega_a,
                sigma_m=sigma_m,
                nu_m_s=nu_m_s,
            )
            for wi in w
        ]
    )
    te[~np.isfinite(te) | (np.abs(te * omega_a) > 20.0)] = np.nan  # hide the pole at 2 zeta_i
    ax2.axvspan(
        lo / omega_a, hi / omega_a, color="C2", alpha=0.2, label=r"condition $(2\zeta_i, 4\zeta_i]$"
    )
    ax2.plot(r, omega_a * te, color="k")
    ax2.axhline(0.0, color="0.6", linewidth=0.8)
    # Exact upper threshold for this initial state (t_ex = 0, from eq:deformed_num_tex_condition2).
    r_exact = 4.0 * zeta_i + 2.0 * zeta_i * omega_a * sigma_m / nu_m_s
    if math.isfinite(r_exact):
        ax2.axvline(r_exact, color="C3", linestyle=":", label="t_ex = 0 for this state")
    ax2.set_ylim(-5.0, 5.0)
    ax2.set_xlabel(r"$\omega_i/\omega_a$")
    ax2.set_ylabel(r"$\omega_a t_\mathrm{ex}$ (> 0: extremum after contact)")
    ax2.legend(fontsize=8)
    from paci_mujoco.outputs import save_figure

    save_figure(fig, path, dpi=120)
    return path


__all__ = ["plot_ftra"]
