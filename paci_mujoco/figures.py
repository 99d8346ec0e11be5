"""Figures of the reproduction, as PNG (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from paci_mujoco.materials import COLOR_NAMES, PAPER_REFLECTANCE_RATIO  # noqa: E402

TRACE_ROWS = ("fig9/contact", "fig9/combined", "table3/none", "table3/white", "table3/gray3")


def _trace(outcomes: dict, row: str) -> dict | None:
    for o in outcomes.get(row, []):
        if o.traces:
            return o.traces
    return None


def make_figures(out_dir: Path, summary: dict, outcomes: dict) -> list[Path]:
    paths = []
    a, b = _trace(outcomes, "fig9/contact"), _trace(outcomes, "fig9/combined")
    if a and b:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(a["ctrl_t_s"], np.array(a["x_d_m"]) * 1e3, "k:", label="desired x_d (no obstacle)")
        ax.plot(a["t_s"], np.array(a["plant_x_m"]) * 1e3, label="G_p = 0")
        ax.plot(b["t_s"], np.array(b["plant_x_m"]) * 1e3, label="G_p = 0.8")
        ax.set(xlabel="time (s)", ylabel="plant position (mm)", title="Fig. 8: plant position")
        ax.legend()
        fig.tight_layout()
        paths.append(out_dir / "fig8_position.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for tr, lab in ((a, "G_p = 0"), (b, "G_p = 0.8")):
            t = np.array(tr["t_s"])
            f = np.array(tr["contact_force_N"])
            i0 = int(np.argmax(f > 0.05)) if np.any(f > 0.05) else 0
            ax.plot(t - t[i0], f, label=lab)
        ax.set(xlim=(-0.05, 0.5), xlabel="time from contact (s)", ylabel="contact force (N)",
               title="Fig. 9: contact force")
        ax.legend()
        fig.tight_layout()
        paths.append(out_dir / "fig9_force.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    eff = summary.get("reduction_effect_pct", {})
    if eff:
        fig, ax = plt.subplots(figsize=(5, 4))
        for c in COLOR_NAMES:
            if c in eff:
                ax.scatter(100 * PAPER_REFLECTANCE_RATIO[c], eff[c]["paper"], marker="o",
                           color="C0", label="paper" if c == "white" else None)
                ax.scatter(100 * summary["reflectance_ratio"][c].get("sim", np.nan),
                           eff[c]["sim"], marker="x", color="C3",
                           label="simulation" if c == "white" else None)
                ax.annotate(c, (100 * PAPER_REFLECTANCE_RATIO[c], eff[c]["paper"]), fontsize=7)
        ax.set(xlabel="reflectance ratio to White (%)", ylabel="impact reduction effect (%)",
               title="Reflectance vs. impact reduction")
        ax.legend()
        fig.tight_layout()
        paths.append(out_dir / "reflectance_vs_reduction.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    drew = False
    for row in ("table3/white", "table3/gray3"):
        tr = _trace(outcomes, row)
        if tr:
            drew = True
            ax.plot(tr["t_s"], np.array(tr["plant_x_m"]) * 1e3, label=f"plant ({row})")
            ax.plot(tr["t_s"], (np.array(tr["plant_x_m"]) + np.array(tr["gap_m"])) * 1e3, "--",
                    label=f"obstacle apex - plate ({row})")
    if drew:
        ax.set(xlabel="time (s)", ylabel="position (mm)", ylim=(-160, 120),
               title="Behaviour of the impact reduction (Fig. 6)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(out_dir / "snap_onlyadm_positions.png")
        fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    from paci_mujoco.analysis.plots_transition import plot_ftra
    from paci_mujoco.sensors.characterize import characterize

    paths.append(plot_ftra(out_dir / "ftra_transition.png"))
    characterize(out_dir / "photoreflector_characterization.png")
    paths.append(out_dir / "photoreflector_characterization.png")
    return paths
