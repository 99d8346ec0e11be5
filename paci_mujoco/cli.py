"""The `paci-mujoco` command line. Exit status 0 on success, 2 on bad input, 1 otherwise."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from paci_mujoco.errors import UserError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        raise UserError(f"{self.prog}: {message}")


def _parse_sets(items: list[str]) -> dict:
    from paci_mujoco.scenario import parse_value

    out = {}
    for item in items or []:
        if "=" not in item:
            raise UserError(f"--set {item!r}: expected KEY=VALUE, e.g. controller.gp=0.8")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def cmd_run(a) -> int:
    from paci_mujoco.analysis.metrics import trial_metrics
    from paci_mujoco.scenario import load_scenario
    from paci_mujoco.sim import Simulation

    overrides = _parse_sets(a.set)
    sc = load_scenario(a.scenario, overrides)
    trials = a.trials or sc.trials
    seed = a.seed if a.seed is not None else sc.seed
    recordings = None  # one Rerun recording per trial
    if a.rerun or a.rerun_save or a.rerun_connect:
        try:
            from paci_mujoco.record.rerun_log import TrialRecordings

            mode, target = (("spawn", None) if a.rerun else ("save", a.rerun_save)
                            if a.rerun_save else ("connect", a.rerun_connect))
            recordings = TrialRecordings(mode, target, trials=trials, name=Path(a.scenario).stem,
                                         seed0=seed)
        except UserError as e:
            print(f"paci-mujoco: {e}; simulating without Rerun", file=sys.stderr)
    out = []
    for k in range(trials):
        on_chunk = None
        st = None
        if recordings is not None:
            st = recordings.trial(k, seed + k)
            on_chunk = st.on_chunk
        sim = Simulation(sc, seed=seed + k, rays_rate_hz=50.0 if recordings else 0.0,
                         on_chunk=on_chunk)
        if a.viewer:
            sim.on_chunk = _with_viewer(sim, on_chunk)
        try:
            r = sim.run()
        except BaseException:
            if recordings is not None:
                st.close(sim.partial_result())
                kept = recordings.abort()
                if kept:
                    print("paci-mujoco: the run did not finish; its Rerun recordings are marked "
                          "incomplete: " + ", ".join(map(str, kept)), file=sys.stderr)
            if a.mcap:
                from paci_mujoco.record.mcap_log import write_mcap

                write_mcap(_trial_path(a.mcap, k, trials), sim.partial_result(),
                           attachments=_attachments(sc))
            raise
        if st is not None:
            st.close(r)
        if a.mcap:
            from paci_mujoco.record.mcap_log import write_mcap

            write_mcap(_trial_path(a.mcap, k, trials), r, attachments=_attachments(sc))
        met = trial_metrics(r.meas["t_s"], r.meas["contact_force_N"], r.meas["plant_x_m"])
        out.append({"seed": seed + k, "peak_force_N": met.peak_force_N,
                    "precontact_displacement_m": met.precontact_displacement_m,
                    "second_peak": met.second_peak, "contact_time_s": met.contact_time_s})
    if recordings is not None and (saved := recordings.finish()):
        print("paci-mujoco: wrote " + ", ".join(map(str, saved)), file=sys.stderr)
    peaks = [t["peak_force_N"] for t in out]
    doc = {"scenario": str(a.scenario), "overrides": overrides, "trials": out,
           "peak_force_mean_N": statistics.fmean(peaks),
           "peak_force_sd_N": statistics.stdev(peaks) if len(peaks) > 1 else 0.0}
    if a.json:
        print(json.dumps(doc))
    else:
        for t in out:
            print(f"seed {t['seed']}: peak contact force {t['peak_force_N']:.3f} N, "
                  f"pre-contact displacement {1e3 * t['precontact_displacement_m']:.1f} mm, "
                  f"second peak {'yes' if t['second_peak'] else 'no'}")
        print(f"mean {doc['peak_force_mean_N']:.3f} N, SD {doc['peak_force_sd_N']:.3f} N")
    return 0


def _with_viewer(sim, on_chunk):
    """MuJoCo's passive viewer, synced every chunk of ticks; without a display, a message."""
    import os

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        print("paci-mujoco: --viewer needs a display (DISPLAY is not set); simulating without "
              "the viewer", file=sys.stderr)
        return on_chunk
    try:
        import mujoco.viewer

        viewer = mujoco.viewer.launch_passive(sim.rig.model, sim.rig.data)
    except Exception as e:  # no display, no GL: the simulation goes on without the viewer
        print(f"paci-mujoco: cannot open the MuJoCo viewer ({type(e).__name__}: {e}); "
              "simulating without it", file=sys.stderr)
        return on_chunk

    def chunk(s, a, b):
        if viewer.is_running():
            viewer.sync()
        if on_chunk is not None:
            on_chunk(s, a, b)

    return chunk


def _trial_path(path: str, k: int, n: int) -> Path:
    p = Path(path)
    return p if n == 1 else p.with_name(f"{p.stem}_trial{k}{p.suffix}")


def _attachments(sc) -> dict:
    from paci_mujoco.rig import MODEL_DIR

    att = {"dual_linear_stage.xml": (MODEL_DIR / "dual_linear_stage.xml").read_bytes()}
    if Path(sc.path).is_file():
        att[Path(sc.path).name] = Path(sc.path).read_bytes()
    return att


def cmd_reproduce(a) -> int:
    from tqdm import tqdm

    from paci_mujoco.experiments import paper_rows, run_rows, summarize, write_report
    from paci_mujoco.figures import TRACE_ROWS

    if a.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {a.jobs}")
    out = Path(a.out)
    rows = paper_rows(include_extensions=not a.quick)
    trials = 1 if a.quick else 3
    t0 = time.perf_counter()
    rec_dir = None
    if not a.quick:
        rec_dir = out / "recordings"
        rec_dir.mkdir(parents=True, exist_ok=True)
    with tqdm(total=len(rows) * trials, desc="trials", disable=not sys.stderr.isatty()) as bar:
        outcomes = run_rows(rows, trials=trials, jobs=a.jobs, keep_traces=set(TRACE_ROWS),
                            mcap_dir=rec_dir, progress=bar.update)
    wall = time.perf_counter() - t0
    summary = summarize(rows, outcomes)
    summary["wall_s"] = wall
    summary["jobs"] = a.jobs
    write_report(out, summary, outcomes, wall)
    print(f"wrote {out / 'report.md'}, {out / 'results.json'} ({wall:.1f} s, {a.jobs} jobs)")
    return 0


def cmd_inspect(a) -> int:
    from paci_mujoco.record.inspect import format_inspection, inspect_recording

    d = inspect_recording(Path(a.recording), Path(a.baseline) if a.baseline else None)
    print(json.dumps(d, default=str) if a.json else format_inspection(d))
    return 0


def cmd_view(a) -> int:
    from paci_mujoco.record.rerun_log import view_mcap

    if a.save:
        view_mcap(Path(a.recording), mode="save", target=Path(a.save))
        print(f"paci-mujoco: wrote {a.save}", file=sys.stderr)
    else:
        view_mcap(Path(a.recording), mode="connect" if a.connect else "spawn", target=a.connect)
    return 0


def cmd_design(a) -> int:
    from paci_mujoco.analysis.transition import design_admittance

    try:
        r = design_admittance(a.m, a.omega_i, a.zeta_i, margin=a.margin)
    except ValueError as e:
        raise UserError(f"design: {e}") from None
    d = r.as_dict()
    if a.json:
        print(json.dumps(d))
    else:
        print(f"omega_i = {d['omega_i']:g} rad/s, zeta_i = {d['zeta_i']:g}: the transition "
              f"condition eq:omega_a_condition_best needs {d['omega_a_min']:g} <= omega_a < "
              f"{d['omega_a_max']:g} rad/s")
        print(f"recommended admittance part: zeta_a = 1, omega_a = {d['omega_a']:.4g} rad/s "
              f"(margin {d['margin']:g}), satisfied: {d['satisfied']}")
    return 0


def cmd_calibrate(a) -> int:
    import dataclasses

    from paci_mujoco.calibration import (
        CALIBRATION_FILE,
        fit_mechanics,
        fit_sensor_placement,
        load_calibration,
        nir_reflectances,
        write_calibration,
    )
    from paci_mujoco.experiments import SCENARIO_DIR

    log = lambda s: print(s, file=sys.stderr)  # noqa: E731
    fitted = fit_mechanics(SCENARIO_DIR, max_nfev=a.max_nfev, log=log)
    placement = fit_sensor_placement(SCENARIO_DIR, fitted["rig"], log=log)
    fitted["rig"].update(sensor_standoff_m=placement["sensor_standoff_m"])
    fitted["residuals_pct"].update(placement["residual_pct"])
    cal = load_calibration()
    rig = dataclasses.replace(cal.rig_params(), **fitted["rig"])
    sensor = dict(cal.sensor)
    nir = nir_reflectances(rig, dataclasses.replace(cal.sensor_spec(), **sensor))
    target = Path(a.out) if a.out else CALIBRATION_FILE
    write_calibration(target, fitted, nir, sensor)
    print(f"wrote {target}: " + ", ".join(f"{k} = {v:.4g}" for k, v in fitted["rig"].items()))
    return 0


def cmd_characterize(a) -> int:
    from paci_mujoco.sensors.characterize import characterize

    d = characterize(Path(a.out) if a.out else None)
    print(json.dumps(d) if a.json else
          f"fit of eq:xi over {d['range_m'][0] * 1e3:.0f}-{d['range_m'][1] * 1e3:.0f} mm: "
          f"n = {d['n']:.3f}, d_o = {1e3 * d['d_o_m']:.2f} mm, max error "
          f"{d['max_rel_error_pct']:.2f} %")
    return 0


def cmd_residual_study(a) -> int:
    from tqdm import tqdm

    from paci_mujoco.residual_study import (
        DEFAULT_RESIDUALS_V,
        gray3_weakest,
        run_study,
        write_study,
    )

    try:
        residuals = (list(DEFAULT_RESIDUALS_V) if a.residuals is None
                     else [float(v) for v in a.residuals.split(",")])
    except ValueError:
        raise UserError(f"--residuals must be comma-separated numbers in V (e.g. 0.002,0.1,0.2), "
                        f"got {a.residuals!r}") from None
    t0 = time.perf_counter()
    with tqdm(total=len(residuals), desc="residuals", disable=not sys.stderr.isatty()) as bar:
        study = run_study(residuals, trials=a.trials, jobs=a.jobs, progress=bar.update)
    paths = write_study(Path(a.out), study)
    for p in study["points"]:
        if p.get("standoff_m") is None:
            print(f"r = {p['residual_V']:g} V: {p['error']}")
            continue
        m = p["sim_mean_N"]
        print(f"r = {p['residual_V']:g} V ({100 * p['residual_share']:.0f} % of White at "
              f"contact): standoff {1e3 * p['standoff_m']:.2f} mm, White {m['table3/white']:.2f} "
              f"N, Gray3 {m['table3/gray3']:.2f} N, Gray3 the weakest: "
              f"{'yes' if gray3_weakest(p) else 'no'}")
    print(f"wrote {', '.join(map(str, paths))} ({time.perf_counter() - t0:.0f} s)")
    return 0


def cmd_scenarios(a) -> int:
    from paci_mujoco.paths import SCENARIO_DIR, list_scenarios

    found = list_scenarios()
    if a.json:
        print(json.dumps({"folder": str(SCENARIO_DIR), "scenarios": found}))
        return 0
    width = max(map(len, found), default=0)
    for name, desc in found.items():
        short = desc if len(desc) <= 100 - width else desc[:97 - width].rstrip() + "..."
        print(f"{name:<{width}}  {short}")
    print(f"({len(found)} scenarios in {SCENARIO_DIR}; run one by name: paci-mujoco run NAME)")
    return 0


def cmd_bench(a) -> int:
    from paci_mujoco.bench import run_bench

    d = run_bench(repeats=a.repeats)
    print(json.dumps(d) if a.json else "\n".join(f"{k}: {v:.4g}" for k, v in d.items()))
    return 0


def _version_line() -> str:
    """This package's version and those of the libraries whose behaviour it depends on most."""
    from importlib.metadata import PackageNotFoundError, version

    from paci_mujoco import __version__

    def v(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    deps = ", ".join(f"{n} {v(n)}" for n in ("mujoco", "rerun-sdk", "numpy"))
    return f"paci-mujoco {__version__} ({deps}; Python {sys.version.split()[0]})"


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="paci-mujoco", description=__doc__)
    p.add_argument("--version", action="version", version=_version_line(),
                   help="print the version (and MuJoCo's, Rerun's, NumPy's) and exit")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a scenario file (or a shipped scenario by name)")
    r.add_argument("scenario", help="a scenario file, or the name of a shipped one (see "
                   "`paci-mujoco scenarios`)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    r.add_argument("--trials", type=int)
    r.add_argument("--seed", type=int)
    r.add_argument("--mcap")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--rerun", action="store_true")
    g.add_argument("--rerun-save", metavar="PATH.rrd")
    g.add_argument("--rerun-connect", metavar="URL")
    r.add_argument("--viewer", action="store_true")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_run)
    r = sub.add_parser("reproduce", help="every experiment of the paper")
    r.add_argument("--out", default="out")
    r.add_argument("--jobs", type=int, default=1)
    r.add_argument("--quick", action="store_true")
    r.set_defaults(func=cmd_reproduce)
    r = sub.add_parser("inspect", help="metrics from an MCAP log")
    r.add_argument("recording")
    r.add_argument("--baseline")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_inspect)
    r = sub.add_parser("view", help="an MCAP log in the Rerun viewer")
    r.add_argument("recording")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--save", metavar="PATH.rrd",
                   help="write a Rerun recording instead of opening a viewer (headless machines)")
    g.add_argument("--connect", metavar="URL",
                   help="send to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    r.set_defaults(func=cmd_view)
    r = sub.add_parser("design", help="transition condition and admittance part (Sec. VI-A)")
    r.add_argument("--omega-i", type=float, required=True)
    r.add_argument("--zeta-i", type=float, required=True)
    r.add_argument("--m", type=float, default=0.5)
    r.add_argument("--margin", type=float, default=0.2)
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_design)
    r = sub.add_parser("calibrate", help="re-fit the free parameters to the calibration set")
    r.add_argument("--out")
    r.add_argument("--max-nfev", type=int, default=40)
    r.set_defaults(func=cmd_calibrate)
    r = sub.add_parser("characterize", help="fit eq:xi to the emulated sensor")
    r.add_argument("--out", help="PNG of output against distance for the eight colours")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_characterize)
    r = sub.add_parser("residual-study",
                       help="re-calibrate for each calibration residual and predict Table III")
    r.add_argument("--residuals", help="comma-separated residuals in V (default: 2 mV, then "
                   "0.05 to 0.5 V in steps of 0.05)")
    r.add_argument("--trials", type=int, default=3)
    r.add_argument("--jobs", type=int, default=1)
    r.add_argument("--out", default="out/residual_study")
    r.set_defaults(func=cmd_residual_study)

    r = sub.add_parser("scenarios", help="list the shipped scenarios (run them by name)")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_scenarios)
    r = sub.add_parser("bench", help="closed loop against bare MuJoCo")
    r.add_argument("--repeats", type=int, default=5)
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_bench)
    from paci_mujoco.sweep import add_parsers as add_sweep_parsers

    add_sweep_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from paci_mujoco.threads import single_threaded_blas

    single_threaded_blas()
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UserError as e:
        print(f"paci-mujoco: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("paci-mujoco: interrupted", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
