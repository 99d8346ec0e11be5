"""Metrics of one trial, computed as Sec. IV-B of the paper computes them."""

from __future__ import annotations

import dataclasses

import numpy as np

# A force peak counts when it stands this far above its surroundings (the sensor's noise is far
# below; the paper's SDs are about 0.05 N).
_MIN_PROMINENCE_N = 0.05
_RELATIVE_PROMINENCE = 0.05
# Contact onset: the first sample where the hemisphere touches the plate (the plate-apex gap is
# <= 0) and the measured force exceeds this. The gap condition is what makes it a contact: the
# force sensor also reads the attachment's inertia when the obstacle table accelerates (a
# receding obstacle at its end stop reads about 0.2 N), and that is never a contact.
_CONTACT_THRESHOLD_N = 0.05
CONTACT_GAP_M = 0.0
# The impact is looked for in this window after contact onset: a collision of the calibrated
# rig lasts about 20 ms; later maxima belong to the contact impedance's slow rise, not to the
# impact (a gentle contact with no impact peak reports the largest force in the window).
IMPACT_WINDOW_S = 0.05


@dataclasses.dataclass(frozen=True)
class TrialMetrics:
    """Without a contact, `peak_force_N`, `contact_time_s` and `precontact_displacement_m`
    are None (never a number that could be read as a result)."""

    peak_force_N: float | None  # the impact force: the first peak of the measured force after
    # contact
    max_force_N: float  # largest force of the whole record
    contact_time_s: float | None
    precontact_displacement_m: float | None  # plant position at contact minus its start
    second_peak: bool  # another force peak after the impact, before the force converges

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def contact_index(force_N: np.ndarray, threshold_N: float = _CONTACT_THRESHOLD_N,
                  gap_m: np.ndarray | None = None) -> int | None:
    """Index of the first sample above `threshold_N` (with `gap_m`: where the hemisphere also
    touches the plate), or None when there is no contact."""
    touching = np.asarray(force_N) > threshold_N
    if gap_m is not None:
        touching &= np.asarray(gap_m) <= CONTACT_GAP_M
    above = np.flatnonzero(touching)
    return int(above[0]) if above.size else None


def _peaks(force_N: np.ndarray, scale_N: float) -> np.ndarray:
    from paci_mujoco.analysis.peaks import find_peaks  # scipy's, without its import cost

    prominence = max(_MIN_PROMINENCE_N, _RELATIVE_PROMINENCE * scale_N)
    return find_peaks(force_N, prominence)


def impact_force(force_N: np.ndarray, start: int, window: int | None = None
                 ) -> tuple[float, int]:
    """The first prominent peak of `force_N[start:start + window]` (the paper: "the first peak
    of each wave").

    Returns (peak value in N, index into `force_N`). Where the force only rises within the
    window (no peak), the window's maximum is returned.
    """
    f = np.asarray(force_N, dtype=float)[start:None if window is None else start + window]
    peaks = _peaks(f, float(np.max(f)) if f.size else 0.0)
    if peaks.size == 0:
        i = int(np.argmax(f))
        return float(f[i]), start + i
    return float(f[peaks[0]]), start + int(peaks[0])


def has_second_peak(force_N: np.ndarray, impact_index: int) -> bool:
    """Whether the force has another prominent local maximum after the impact peak.

    A second peak is what `eq:omega_i_condition_best` is meant to prevent (Sec. III-C).
    """
    f = np.asarray(force_N, dtype=float)
    after = f[impact_index:]
    if after.size < 3:
        return False
    peaks = _peaks(after, float(f[impact_index]))
    return bool(np.any(peaks > 0))


def trial_metrics(t_s: np.ndarray, force_N: np.ndarray, plant_x_m: np.ndarray,
                  gap_m: np.ndarray | None = None) -> TrialMetrics:
    """All metrics of one trial from its 10 kHz measurement channels (`gap_m`, the plate-apex
    gap, where the record has it: contact then needs the hemisphere on the plate)."""
    force_N = np.asarray(force_N, dtype=float)
    i0 = contact_index(force_N, gap_m=gap_m)
    if i0 is None:
        return TrialMetrics(None, float(np.max(force_N, initial=0.0)), None, None, False)
    dt = float(t_s[1] - t_s[0]) if len(t_s) > 1 else 1e-4
    peak, ipk = impact_force(force_N, i0, int(round(IMPACT_WINDOW_S / dt)))
    return TrialMetrics(
        peak_force_N=peak,
        max_force_N=float(np.max(force_N)),
        contact_time_s=float(t_s[i0]),
        precontact_displacement_m=float(plant_x_m[i0] - plant_x_m[0]),
        second_peak=has_second_peak(force_N, ipk),
    )


def reduction_effect_pct(baseline_mean_N: float, case_mean_N: float) -> float:
    """Impact reduction effect, Sec. IV-B: 100 (baseline - case) / baseline."""
    return 100.0 * (baseline_mean_N - case_mean_N) / baseline_mean_N


def force_ratio_pct(baseline_mean_N: float, case_mean_N: float) -> float:
    """Ratio of impact force to the baseline, Sec. IV-B: 100 case / baseline."""
    return 100.0 * case_mean_N / baseline_mean_N
