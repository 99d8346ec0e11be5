"""The Rerun layout of one trial: the rig in 3D beside the paper's time series.

Entity paths are shared with `rerun_log`: the 3D scene lives under `world/`, the plots under
`plots/<group>/<series>`.
"""

from __future__ import annotations

import inspect
from typing import Any

TIMELINE = "sim_time"
WORLD = "world"
# Plot group -> title; `rerun_log` logs each series of a group under plots/<group>/.
PLOT_GROUPS = {
    "position": "Positions [m]",
    "force": "Contact force [N]",
    "sensor": "Proximity sensor output [V]",
    "virtual_force": "Virtual force f_p [N]",
}


def plot_path(group: str, series: str = "") -> str:
    return f"plots/{group}/{series}" if series else f"plots/{group}"


# Plot ranges for a live stream, before the data are known (the rig's stroke, Table III's
# largest forces, the sensor's output range, f_p's usual span).
DEFAULT_Y_RANGES = {"position": (-0.16, 0.16), "force": (-1.0, 18.0), "sensor": (-0.1, 2.5),
                    "virtual_force": (-30.0, 30.0)}


def _time_panel(rrb: Any) -> Any:
    """The time panel on the sim_time timeline, collapsed.

    rerun-sdk up to 0.44 also let a blueprint pause playback (`play_state`); 0.45 removed that
    argument (the viewer's own playback default applies there), so it is passed only where the
    installed SDK still takes it.
    """
    kwargs: dict[str, Any] = {"timeline": TIMELINE, "state": "collapsed"}
    if "play_state" in inspect.signature(rrb.TimePanel.__init__).parameters:
        kwargs["play_state"] = "paused"
    return rrb.TimePanel(**kwargs)


def make_blueprint(
    *,
    eye_m: tuple[float, float, float] | None = None,
    look_at_m: tuple[float, float, float] | None = None,
    y_ranges: dict[str, tuple[float, float]] | None = None,
) -> Any:
    """The layout: the 3D rig on the left, four stacked time series on the right.

    `eye_m` and `look_at_m` place the 3D camera (world frame, metres); by default the viewer
    frames the whole scene. `y_ranges` gives each plot group's initial value range (defaults:
    `DEFAULT_Y_RANGES`), so a screenshot or a live stream starts with readable axes.
    """
    ranges = {**DEFAULT_Y_RANGES, **(y_ranges or {})}
    import rerun.blueprint as rrb

    eye = None
    if eye_m is not None:
        eye = rrb.EyeControls3D(position=eye_m, look_target=look_at_m, eye_up=(0.0, 0.0, 1.0))
    rig = rrb.Spatial3DView(origin=WORLD, name="Rig", eye_controls=eye)
    plots = rrb.Vertical(
        *(
            rrb.TimeSeriesView(
                origin=plot_path(group),
                name=title,
                plot_legend=rrb.PlotLegend(corner="RightTop"),
                axis_y=rrb.ScalarAxis(range=ranges[group]),
            )
            for group, title in PLOT_GROUPS.items()
        )
    )
    return rrb.Blueprint(
        rrb.Horizontal(rig, plots, column_shares=[1.0, 1.0]),
        rrb.BlueprintPanel(state="expanded"),  # lists the recordings: one per trial
        rrb.SelectionPanel(state="collapsed"),
        _time_panel(rrb),
        auto_views=False,
    )
