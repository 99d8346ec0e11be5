"""Helpers of the public API that belong to no other module (see paci_mujoco/__init__.py)."""

from __future__ import annotations

import os
from pathlib import Path

from paci_mujoco.analysis.metrics import TrialMetrics
from paci_mujoco.analysis.metrics import trial_metrics as _trial_metrics
from paci_mujoco.result import SimResult


def trial_metrics(result: SimResult) -> TrialMetrics:
    """The paper's metrics of one trial (peak impact force, contact time, pre-contact
    displacement, second peak), from its 10 kHz measurement."""
    m = result.meas
    return _trial_metrics(m["t_s"], m["contact_force_N"], m["plant_x_m"], gap_m=m.get("gap_m"))


def save_rerun(path: str | os.PathLike, result: SimResult, *, blueprint: bool = True) -> Path:
    """Write one trial to a Rerun recording (.rrd) with the project's blueprint."""
    from paci_mujoco.record.rerun_log import log_to_rerun, open_stream

    path = Path(path)
    rec = open_stream("save", path)
    try:
        log_to_rerun(result, rec, blueprint=blueprint)
    finally:
        rec.flush()
        rec.disconnect()
    return path
