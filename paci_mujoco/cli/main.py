"""The `paci-mujoco` command line.

Exit status: 0 done; 1 the run failed (its physics diverged, a trial raised); 2 bad input (one
line on stderr naming the file, the key or the flag, and what is allowed); 128 + N when stopped
by signal N (130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP), with the logs written so far
kept under names that say they are incomplete.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import sys
import time
from pathlib import Path

from paci_mujoco.errors import (
    NO_PLUGINS_ENV,
    EnvironmentFailure,
    Interrupted,
    UserError,
    os_error_line,
)
from paci_mujoco.outputs import _finite_or_none, json_line


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        sub = self.prog.removeprefix("paci-mujoco").strip()
        raise UserError(f"{sub}: {message}" if sub else message)


def _parse_sets(items: list[str]) -> dict:
    from paci_mujoco.scenario.load import parse_value

    out = {}
    for item in items or []:
        if "=" not in item:
            raise UserError(f"--set {item!r}: expected KEY=VALUE, e.g. controller.gp=0.8")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def _summary(peaks: list) -> tuple:
    """Mean and SD of the trials that had a contact; None for both without one."""
    got = [p for p in peaks if p is not None]
    if not got:
        return None, None
    # a sample SD needs two trials: with one it is undefined (null), not 0
    return statistics.fmean(got), (statistics.stdev(got) if len(got) > 1 else None)


def cmd_run(a) -> int:
    from paci_mujoco.analysis.metrics import simulation_metrics
    from paci_mujoco.outputs import RunLogs, check_output_file
    from paci_mujoco.scenario.load import check_run, load_scenario
    from paci_mujoco.sim.loop import Simulation

    overrides = _parse_sets(a.set)
    if a.calibration:
        if not Path(a.calibration).is_file():
            raise UserError(f"--calibration {a.calibration}: no such calibration file")
        overrides = {"scenario.calibration": str(Path(a.calibration).resolve()), **overrides}
    check_run("run", trials=a.trials, seed=a.seed)
    if a.mcap:
        check_output_file(a.mcap, "--mcap")
    if a.rerun_save:
        check_output_file(a.rerun_save, "--rerun-save")
    _check_outputs_are_not_inputs(a, overrides)
    sc = load_scenario(a.scenario, overrides)
    if a.trials is not None and a.trials != sc.trials:  # (in the bounds: check_run)
        import dataclasses

        # the run's count, so the logs' resolved scenario (which `inspect` shows) says how
        # many trials the run had, not the file's default
        sc = dataclasses.replace(sc, trials=a.trials)
    trials = a.trials if a.trials is not None else sc.trials
    seed = a.seed if a.seed is not None else sc.seed
    recordings = None  # one Rerun recording per trial
    if a.rerun_save:
        os.environ.setdefault("RUST_LOG", "off")  # its writer's failure is our one line
    if a.rerun or a.rerun_save or a.rerun_connect:
        try:
            from paci_mujoco.record.rerun_log import TrialRecordings

            mode, target = (("spawn", None) if a.rerun else ("save", a.rerun_save)
                            if a.rerun_save else ("connect", a.rerun_connect))
            recordings = TrialRecordings(mode, target, trials=trials, name=Path(a.scenario).stem,
                                         seed0=seed)
        except UserError as e:
            print(f"paci-mujoco: {e}; simulating without Rerun", file=sys.stderr)
    logs = RunLogs(a.mcap, trials) if a.mcap else None
    writer = None  # several trials' logs: written by a second process while the next one runs
    if logs is not None and trials > 1 and recordings is None and not a.viewer:
        from paci_mujoco.record.log_writer import BackgroundLogWriter

        writer = BackgroundLogWriter.start_if_safe(write_here=_write_mcap_here,
                                                   name_of=logs.name_of)
    out = []
    try:
        for k in range(trials):
            on_chunk = None
            st = None
            if recordings is not None:
                st = recordings.trial(k, seed + k)
                on_chunk = st.on_chunk
            sim = Simulation(sc, trial=k, seed=seed + k, rays_rate_hz=50.0 if recordings else 0.0,
                             on_chunk=on_chunk)
            if a.viewer:
                sim.on_chunk = _with_viewer(sim, on_chunk)
            try:
                r = sim.run()
            except BaseException as e:
                if recordings is not None:
                    with contextlib.suppress(Exception):
                        st.close(sim.partial_result())
                    kept = recordings.abort()
                    recordings = None
                    if kept:
                        print("paci-mujoco: the run did not finish; its Rerun recordings are "
                              "marked incomplete: " + ", ".join(map(str, kept)), file=sys.stderr)
                if logs is not None:
                    _write_log(logs, k, _before_divergence(sim.partial_result(), e), sc)
                raise
            if st is not None:
                st.close(r)
            if logs is not None and writer is not None:
                logs.write(k, lambda tmp, r=r: writer.submit(tmp, r, _attachments(sc)))
            elif logs is not None:
                try:
                    _write_log(logs, k, r, sc)
                except BaseException:  # interrupted while writing: keep what the trial gave
                    r.meta["complete"] = False
                    with contextlib.suppress(BaseException):
                        _write_log(logs, k, r, sc)
                    raise
            met = simulation_metrics(sim, r)
            out.append({"seed": seed + k, "peak_force_N": _finite_or_none(met.peak_force_N),
                        "precontact_displacement_m":
                            _finite_or_none(met.precontact_displacement_m),
                        "second_peak": met.second_peak,
                        "contact_time_s": _finite_or_none(met.contact_time_s),
                        "rail_stop": bool(met.rail_stop)})
        if writer is not None:
            writer.wait()  # the last trials' logs; an error in one is raised here
    except BaseException as e:
        with _signals_deferred():  # a second Ctrl-C must not cut the cleanup short
            if recordings is not None:
                with contextlib.suppress(Exception):
                    recordings.abort()
            if writer is not None:  # the finished trials' logs in flight: whole, then kept
                with contextlib.suppress(Exception):
                    writer.finish()
                writer = None
            if logs is not None:
                paths = logs.abandon()
                if paths:  # said on the error's own line (main prints it)
                    e.paci_note = ("the run did not finish; its logs so far are kept as "
                                   + ", ".join(map(str, paths)))
        raise
    finally:
        if writer is not None:
            writer.close()
    with _signals_held():  # the renames are one step: a signal now acts once they are done
        written = logs.commit() if logs is not None else []
    saved = (recordings.finish() or []) if recordings is not None else []
    mean, sd = _summary([t["peak_force_N"] for t in out])
    doc = {"scenario": str(a.scenario), "overrides": overrides, "trials": out,
           "peak_force_mean_N": mean, "peak_force_sd_N": sd,
           "n_contact": sum(t["peak_force_N"] is not None for t in out),
           "logs": [str(p) for p in written], "rerun_files": [str(p) for p in saved]}
    if a.json:
        print(json_line(doc))
    else:
        for t in out:
            stop = ", STRUCK A RAIL END STOP" if t["rail_stop"] else ""
            if t["peak_force_N"] is None:
                print(f"seed {t['seed']}: no contact within duration_s ({sc.duration_s:g} s)"
                      + stop)
                continue
            print(f"seed {t['seed']}: peak contact force {t['peak_force_N']:.3f} N, "
                  f"pre-contact displacement {1e3 * t['precontact_displacement_m']:.1f} mm, "
                  f"second peak {'yes' if t['second_peak'] else 'no'}" + stop)
        n, hit = len(out), doc["n_contact"]
        if mean is None:
            print("no contact in the one trial" if n == 1 else f"no contact in any of the {n} "
                  "trials")
        else:
            spread = "SD n/a (one trial)" if sd is None else f"SD {sd:.3f} N"
            print(f"mean {mean:.3f} N, {spread}"
                  + (f" (over the {hit} trial{'s' if hit > 1 else ''} with contact)"
                     if hit < n else ""))
        if written or saved:
            print("wrote " + ", ".join(map(str, [*written, *saved])))
    return 0


def _run_inputs(scenario: str, overrides: dict) -> list[tuple[str, Path]]:
    """What a run reads, found without running anything: the scenario file, its calibration
    file, and the files of the plug-in modules it names (read from the TOML, not imported)."""
    import tomllib

    from paci_mujoco.paths import find_scenario
    from paci_mujoco.scenario.plugins import plugin_module_paths

    path = find_scenario(scenario)
    found: list[tuple[str, Path]] = [("scenario file", path)]
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raw = {}  # the loader reports it
    def get(section: str, key: str):
        if f"{section}.{key}" in overrides:
            return overrides[f"{section}.{key}"]
        table = raw.get(section)
        return table.get(key) if isinstance(table, dict) else None

    cal = get("scenario", "calibration")
    if isinstance(cal, str) and cal:
        found.append(("calibration file", (path.parent / cal) if not Path(cal).is_absolute()
                      else Path(cal)))
    specs = [get("controller", "class")]
    vf = get("controller", "virtual_force")
    if isinstance(vf, dict):
        specs.append(vf.get("class"))
    if "controller.virtual_force.class" in overrides:
        specs.append(overrides["controller.virtual_force.class"])
    for spec in specs:
        for q in plugin_module_paths(spec, path.parent):
            found.append(("plug-in module", q))
    return found


def _check_outputs_are_not_inputs(a, overrides: dict) -> None:
    """--mcap, --rerun-save (and the names a run derives from them) never replace an input."""
    from paci_mujoco.outputs import check_not_input, incomplete_path

    inputs = _run_inputs(a.scenario, overrides)
    outs: dict[str, list] = {}
    if a.mcap:
        m = Path(a.mcap)
        outs["--mcap"] = [m, incomplete_path(m)]
        # PATH_trialK.mcap and PATH_trialK.incomplete.mcap of a run of several trials
        for _what, q in inputs:
            if q.name.startswith(f"{m.stem}_trial") and q.suffix == m.suffix:
                outs["--mcap"].append(m.parent / q.name)
    if a.rerun_save:
        outs["--rerun-save"] = [Path(a.rerun_save)]
    if a.mcap and a.rerun_save and Path(a.mcap).resolve() == Path(a.rerun_save).resolve():
        raise UserError(f"--rerun-save {a.rerun_save}: is the --mcap log's own path; give "
                        "another")
    if a.calibration:
        inputs.append(("calibration file", Path(a.calibration)))
    check_not_input(outs, inputs)


def _before_divergence(result, error: BaseException):
    """A diverged run's partial result without what MuJoCo simulated after resetting the state
    (the rows from the divergence on); other results unchanged."""
    from paci_mujoco.sim.divergence import Diverged

    if not isinstance(error, Diverged):
        return result
    t = error.t_s
    result.meas = {k: v[result.meas["t_s"] < t] for k, v in result.meas.items()}
    result.ctrl = {k: v[result.ctrl["t_s"] < t] for k, v in result.ctrl.items()}
    if result.rays is not None:
        keep = result.rays["t_s"] < t
        result.rays = {k: (v[keep] if k in ("t_s", "dist_m", "intensity") else v)
                       for k, v in result.rays.items()}
    result.meta["diverged_at_s"] = t
    return result


def _write_mcap_here(path, result, attachments) -> None:
    """A log the writer process could not take (it died), written in this process."""
    from paci_mujoco.record.mcap_log import write_mcap  # imported only then: 0.1 s

    write_mcap(path, result, attachments=attachments)


def _write_log(logs, k: int, result, sc) -> None:
    from paci_mujoco.record.mcap_log import write_mcap

    logs.write(k, lambda tmp: write_mcap(tmp, result, attachments=_attachments(sc)))


def _display_opens() -> bool:
    """Whether GLFW can open the display. MuJoCo's viewer ends the process when it cannot, so
    the display is tried first, here, where a failure is only a False."""
    import warnings

    try:
        import glfw
    except Exception:
        return False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return bool(glfw.init())
        except Exception:
            return False


def _with_viewer(sim, on_chunk):
    """MuJoCo's passive viewer, synced every chunk of ticks; without a display, a message."""
    import os

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        print("paci-mujoco: --viewer needs a display (DISPLAY is not set); simulating without "
              "the viewer", file=sys.stderr)
        return on_chunk
    if not _display_opens():
        print(f"paci-mujoco: --viewer cannot open the display "
              f"{os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')!r}; simulating "
              "without the viewer", file=sys.stderr)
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


def _attachments(sc) -> dict:
    from paci_mujoco.rig.model import MODEL_DIR

    att = {"dual_linear_stage.xml": (MODEL_DIR / "dual_linear_stage.xml").read_bytes()}
    if Path(sc.path).is_file():
        att[Path(sc.path).name] = Path(sc.path).read_bytes()
    return att


def cmd_reproduce(a) -> int:
    from paci_mujoco.experiments.figures import TRACE_ROWS, FigureProcess
    from paci_mujoco.experiments.rows import paper_rows, run_rows, summarize, write_report
    from paci_mujoco.outputs import OwnedFolder, check_out_folder
    from paci_mujoco.paths import SCENARIO_DIR
    from paci_mujoco.scale.progress import progress_bar

    if a.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {a.jobs}")
    package = Path(__file__).resolve().parent.parent
    out = check_out_folder(a.out, "--out", [("scenarios", SCENARIO_DIR), ("package", package)])
    rows = paper_rows(include_extensions=not a.quick)
    trials = 1 if a.quick else 3
    t0 = time.perf_counter()
    # Everything is written into a new folder beside `out`; only once the report is whole are
    # its files renamed into `out` (each replaced whole; any other file there is kept): an
    # interrupted or failed run leaves the previous report as it was.
    # The figures are drawn in a second process that starts now (matplotlib's import and the
    # two figures that need no trial overlap the trials).
    with OwnedFolder(out) as stage, FigureProcess(stage) as figs:
        rec_dir = None
        if not a.quick:
            rec_dir = stage / "recordings"
            rec_dir.mkdir()
        with progress_bar(len(rows) * trials, desc="trials") as bar:
            outcomes = run_rows(rows, trials=trials, jobs=a.jobs, keep_traces=set(TRACE_ROWS),
                                mcap_dir=rec_dir, progress=bar.update)
        wall = time.perf_counter() - t0
        summary = summarize(rows, outcomes)
        summary["wall_s"] = wall
        summary["jobs"] = a.jobs
        write_report(stage, summary, outcomes, wall,
                     draw=lambda s: figs.finish(s, outcomes))
    print(f"wrote {out / 'report.md'}, {out / 'results.json'} ({wall:.1f} s, {a.jobs} jobs)")
    return 0


def cmd_inspect(a) -> int:
    from paci_mujoco.record.inspect import format_inspection, inspect_recording

    d = inspect_recording(Path(a.recording), Path(a.baseline) if a.baseline else None)
    print(json_line(d) if a.json else format_inspection(d))
    return 0


def cmd_view(a) -> int:
    if a.save:
        from paci_mujoco.outputs import check_not_input, check_output_file

        check_output_file(a.save, "--save")
        check_not_input({"--save": [Path(a.save)]}, [("recording", Path(a.recording))])
        os.environ.setdefault("RUST_LOG", "off")  # its writer's failure is our one line
    from paci_mujoco.record.rerun_log import view_mcap

    if a.save:
        try:
            view_mcap(Path(a.recording), mode="save", target=Path(a.save))
        except RuntimeError as e:  # Rerun's file writer stopped (a full disk, ulimit -f)
            from paci_mujoco.errors import EnvironmentFailure

            raise EnvironmentFailure(f"--save {a.save}: Rerun could not write the recording "
                                     f"({_one_line(e)}); a full disk or a file size limit? "
                                     f"{a.save} was left as it was") from None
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
        print(json_line(d))
    else:
        print(f"omega_i = {d['omega_i']:g} rad/s, zeta_i = {d['zeta_i']:g}: the transition "
              f"condition Eq. (38) needs {d['omega_a_min']:g} <= omega_a < "
              f"{d['omega_a_max']:g} rad/s")
        print(f"recommended admittance part: zeta_a = 1, omega_a = {d['omega_a']:.4g} rad/s "
              f"(margin {d['margin']:g}), satisfied: {d['satisfied']}")
    return 0


def cmd_calibrate(a) -> int:
    import dataclasses

    from paci_mujoco.experiments.calibrate import (
        fit_mechanics,
        fit_sensor_placement,
        nir_reflectances,
        trial_map,
        write_calibration,
    )
    from paci_mujoco.experiments.rows import SCENARIO_DIR
    from paci_mujoco.outputs import check_output_file
    from paci_mujoco.scenario.calibration import CALIBRATION_FILE, load_calibration

    target = check_output_file(a.out, "--out")
    from paci_mujoco.outputs import check_not_input

    check_not_input({"--out": [target]}, [("calibration set's scenario file", q)
                                          for q in sorted(SCENARIO_DIR.glob("*.toml"))])
    package = CALIBRATION_FILE.parent.parent.resolve()
    if target.resolve().is_relative_to(package):
        raise UserError(f"--out {target}: is inside the installed package ({package}), which "
                        "calibrate never changes; write it elsewhere and load it with run "
                        "--calibration FILE or scenario.calibration")
    if a.max_nfev < 1:
        raise UserError(f"--max-nfev must be >= 1, got {a.max_nfev}")
    if a.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {a.jobs}")
    log = lambda s: print(s, file=sys.stderr)  # noqa: E731
    with trial_map(a.jobs) as trials_map:
        fitted = fit_mechanics(SCENARIO_DIR, max_nfev=a.max_nfev, log=log,
                               trials_map=trials_map)
        placement = fit_sensor_placement(SCENARIO_DIR,
                                         {**fitted["rig"], **fitted.get("driver_fit", {})},
                                         log=log,
                                         trials_map=trials_map)
    fitted["rig"].update(sensor_standoff_m=placement["sensor_standoff_m"])
    fitted["residuals_pct"].update(placement["residual_pct"])
    cal = load_calibration()
    rig = dataclasses.replace(cal.rig_params(), **fitted["rig"])
    sensor = dict(cal.sensor)
    nir = nir_reflectances(rig, dataclasses.replace(cal.sensor_spec(), **sensor))
    write_calibration(target, fitted, nir, sensor)
    print(f"wrote {target}: " + ", ".join(f"{k} = {v:.4g}" for k, v in fitted["rig"].items()))
    return 0


def cmd_characterize(a) -> int:
    from paci_mujoco.experiments.characterize import characterize
    from paci_mujoco.outputs import check_output_file

    if a.out:
        check_output_file(a.out, "--out")
    d = characterize(Path(a.out) if a.out else None)
    print(json_line(d) if a.json else
          f"fit of Eq. (6) over {d['range_m'][0] * 1e3:.0f}-{d['range_m'][1] * 1e3:.0f} mm: "
          f"n = {d['n']:.3f}, d_o = {1e3 * d['d_o_m']:.2f} mm, max error "
          f"{d['max_rel_error_pct']:.2f} %")
    return 0


def cmd_residual_study(a) -> int:
    from paci_mujoco.scale.progress import progress_bar
    from paci_mujoco.studies.residual_study import (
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
    import math

    if not residuals or not all(math.isfinite(v) and 0.0 <= v <= 10.0 for v in residuals):
        raise UserError(f"--residuals must be numbers in [0, 10] V, got {a.residuals!r}")
    if a.trials < 1 or a.jobs < 1:
        raise UserError(f"--trials and --jobs must be >= 1, got {a.trials} and {a.jobs}")
    from paci_mujoco.outputs import check_out_folder

    check_out_folder(a.out, "--out")
    t0 = time.perf_counter()
    with progress_bar(len(residuals), desc="residuals") as bar:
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
    from paci_mujoco.scale.bench import run_bench

    d = run_bench(repeats=a.repeats)
    print(json_line(d) if a.json else "\n".join(
        f"{k}: {v:.4g}" if isinstance(v, float | int) and not isinstance(v, bool) else f"{k}: {v}"
        for k, v in d.items() if v != ""))
    return 0


def _version_line() -> str:
    """This package's version and those of the libraries whose behaviour it depends on most."""
    from importlib.metadata import PackageNotFoundError, version

    from paci_mujoco._version import __version__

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
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser, metavar="COMMAND")
    r = sub.add_parser("run", help="run a scenario file (or a shipped scenario by name)")
    r.add_argument("scenario", help="a scenario file (TOML; keys in scenarios/README.md), or "
                   "the name of a shipped one (see `paci-mujoco scenarios`); a scenario naming "
                   "a plug-in runs its Python code, like a script (--no-plugins refuses it)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key, e.g. controller.gp=0.8 (repeatable)")
    r.add_argument("--trials", type=int, help="number of trials (default: the file's "
                   "scenario.trials); trial k uses seed + k")
    r.add_argument("--seed", type=int, help="seed of the first trial (default: the file's)")
    r.add_argument("--calibration", metavar="FILE", help="a calibration file written by "
                   "`paci-mujoco calibrate` (same as --set scenario.calibration=FILE)")
    r.add_argument("--mcap", metavar="PATH.mcap", help="write an MCAP log (several trials: "
                   "PATH_trial0.mcap, ...; an interrupted run: PATH.incomplete.mcap)")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--rerun", action="store_true", help="stream to a Rerun viewer it spawns")
    g.add_argument("--rerun-save", metavar="PATH.rrd", help="write a Rerun recording")
    g.add_argument("--rerun-connect", metavar="URL", help="stream to a running Rerun viewer")
    r.add_argument("--viewer", action="store_true", help="open MuJoCo's passive viewer (needs "
                   "a display; without one, a line says so and the run goes on)")
    r.add_argument("--json", action="store_true", help="print one JSON object (null for what "
                   "a trial without contact does not have)")
    r.set_defaults(func=cmd_run)
    r = sub.add_parser("reproduce", help="every experiment of the paper")
    r.add_argument("--out", default="out", help="folder for report.md, results.json and the "
                   "figures (default: out); only its own files there are replaced, each "
                   "whole, any other file is kept")
    r.add_argument("--jobs", type=int,
                   help="worker processes (default: the CPUs this process may use)")
    r.add_argument("--quick", action="store_true", help="one trial per condition, no logs")
    r.set_defaults(func=cmd_reproduce)
    r = sub.add_parser("inspect", help="metrics from an MCAP log")
    r.add_argument("recording", help="an MCAP log written by run --mcap or reproduce")
    r.add_argument("--baseline", metavar="OTHER.mcap", help="a log to compute the reduction "
                   "effect against")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=cmd_inspect)
    r = sub.add_parser("view", help="an MCAP log in the Rerun viewer")
    r.add_argument("recording", help="an MCAP log written by run --mcap or reproduce")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--save", metavar="PATH.rrd",
                   help="write a Rerun recording instead of opening a viewer (headless machines)")
    g.add_argument("--connect", metavar="URL",
                   help="send to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    r.set_defaults(func=cmd_view)
    r = sub.add_parser("design", help="transition condition and admittance part (Sec. VI-A)")
    r.add_argument("--omega-i", type=float, required=True, help="impedance part's natural "
                   "angular frequency, rad/s")
    r.add_argument("--zeta-i", type=float, required=True, help="impedance part's damping ratio")
    r.add_argument("--m", type=float, default=0.5, help="plant mass, kg (default 0.5)")
    r.add_argument("--margin", type=float, default=0.2, help="relative margin inside the "
                   "condition (default 0.2)")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=cmd_design)
    r = sub.add_parser("calibrate", help="re-fit the free parameters to the calibration set")
    r.add_argument("--out", default="calibration.toml", help="the calibration file to write "
                   "(default ./calibration.toml; the package's own file is never changed); use "
                   "it with run --calibration FILE or scenario.calibration")
    r.add_argument("--max-nfev", type=int, default=40, help="most function evaluations of the "
                   "least-squares fit (default 40)")
    r.add_argument("--jobs", type=int, help="worker processes for the trials of each fit "
                   "evaluation (default: the CPUs this process may use); the result does not "
                   "depend on it")
    r.set_defaults(func=cmd_calibrate)
    r = sub.add_parser("characterize", help="fit Eq. (6) to the emulated sensor")
    r.add_argument("--out", help="PNG of output against distance for the eight colours")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=cmd_characterize)
    r = sub.add_parser("residual-study",
                       help="re-calibrate for each calibration residual and predict Table III")
    r.add_argument("--residuals", help="comma-separated residuals in V (default: 2 mV, then "
                   "0.05 to 0.5 V in steps of 0.05)")
    r.add_argument("--trials", type=int, default=3, help="trials per condition (default 3)")
    r.add_argument("--jobs", type=int,
                   help="worker processes (default: the CPUs this process may use)")
    r.add_argument("--out", default="out/residual_study", help="output folder (default "
                   "out/residual_study)")
    r.set_defaults(func=cmd_residual_study)

    r = sub.add_parser("scenarios", help="list the shipped scenarios (run them by name)")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=cmd_scenarios)
    r = sub.add_parser("bench", help="closed loop against bare MuJoCo")
    r.add_argument("--repeats", type=int, default=5, help="repeats per measurement (default 5)")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=cmd_bench)
    from paci_mujoco.cli.experiments import add_parser as add_uncertainty_parser
    from paci_mujoco.cli.record import add_parsers as add_record_parsers
    from paci_mujoco.cli.scale import add_parsers as add_sweep_parsers

    add_sweep_parsers(sub)
    add_uncertainty_parser(sub)
    add_record_parsers(sub)
    _add_no_plugins(p, sub)  # last: every command's parser takes --no-plugins
    return p


NO_PLUGINS_HELP = ("refuse every plug-in a scenario names (Python code, which a scenario "
                   "otherwise runs like a script): for scenarios you do not trust; the same as "
                   "PACI_MUJOCO_NO_PLUGINS=1")


def _add_no_plugins(p, sub) -> None:
    """`--no-plugins` before the command or after it, for every command."""
    p.add_argument("--no-plugins", action="store_true", help=NO_PLUGINS_HELP)
    for r in sub.choices.values():
        r.add_argument("--no-plugins", action="store_true", default=argparse.SUPPRESS,
                       help=NO_PLUGINS_HELP)


def _raise_interrupted(signum, _frame):
    raise Interrupted(signum)


_RUN_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def _run_signals_handled_by(handler):
    """SIGINT, SIGTERM and SIGHUP go to `handler` for the block, then back to their own."""
    previous = {}
    for sig in _RUN_SIGNALS:
        with contextlib.suppress(ValueError, OSError):  # not the main thread: leave them
            previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            with contextlib.suppress(ValueError, OSError, TypeError):
                signal.signal(sig, old)


def _signals_deferred():
    """SIGINT, SIGTERM and SIGHUP are ignored while a run that is already ending cleans up
    (its logs moved to their incomplete names); the run then ends with the first one's status."""
    return _run_signals_handled_by(signal.SIG_IGN)


@contextlib.contextmanager
def _signals_held():
    """SIGINT, SIGTERM and SIGHUP are held back for the block and raised again when it ends,
    so a step that must not be cut in two (a run's logs renamed onto their names) finishes
    first. Python runs signal handlers in the main thread whichever thread the signal reached,
    so the block's own handlers only note the signal; the process's handlers then get it."""
    pending: list[int] = []
    try:
        with _run_signals_handled_by(lambda signum, _frame: pending.append(signum)):
            yield
    finally:
        if pending:
            signal.raise_signal(pending[0])  # to the handler the run had (Interrupted)


def _install_signal_handlers(handler=None) -> dict:
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        with contextlib.suppress(ValueError, OSError):  # not the main thread: leave them
            previous[sig] = signal.signal(sig, handler or _raise_interrupted)
    # Past a file size limit (ulimit -f) a write then fails with EFBIG, one line, instead of
    # the process being killed (or a writer thread hanging) by SIGXFSZ.
    with contextlib.suppress(ValueError, OSError, AttributeError):
        previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    return previous


def main(argv: list[str] | None = None) -> int:
    """Exit status: 0 done, 1 the run failed (e.g. its physics diverged) or the machine refused
    (a full disk, no permission), 2 bad input, 128 + N killed by signal N (130 for Ctrl-C, 143
    for SIGTERM, 129 for SIGHUP)."""
    # First, signals: while the heavy modules (numpy, MuJoCo) import, one is only noted (raised
    # inside a C extension's import it would become an ImportError), then it takes effect.
    pending: list[int] = []
    previous = _install_signal_handlers(lambda signum, _frame: pending.append(signum))
    no_plugins_before = os.environ.get(NO_PLUGINS_ENV)
    stdout = sys.stdout
    if stdout is not None:
        sys.stdout = _WatchedStdout(stdout)
    try:
        from paci_mujoco.record.log_writer import LogWriteError
        from paci_mujoco.sim.divergence import Diverged
        from paci_mujoco.sim.threads import single_threaded_blas

        single_threaded_blas()
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, _raise_interrupted)
        if pending:
            raise Interrupted(pending[0])
        try:
            parser = build_parser()
            argv = sys.argv[1:] if argv is None else argv
            if not argv:
                parser.print_help()
                return _flushed(0)
            try:
                args = parser.parse_args(argv)
            except SystemExit as e:  # --help, --version: printed, then out
                return _flushed(e.code if isinstance(e.code, int) else 0)
            from paci_mujoco.schema import check_flags

            check_flags(args.cmd, args)  # the same declarations as a scenario's keys
            if getattr(args, "no_plugins", False):  # also for the worker processes
                os.environ[NO_PLUGINS_ENV] = "1"
            return _flushed(args.func(args))
        except (Diverged, LogWriteError, EnvironmentFailure) as e:  # the run failed; a full
            # disk while logging
            print(f"paci-mujoco: {_one_line(e)}{_note(e)}", file=sys.stderr)
            return 1
    except UserError as e:
        print(f"paci-mujoco: {_one_line(e)}{_note(e)}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ImportError) as e:
        if isinstance(e, ImportError):  # a signal inside a C extension's import: that signal
            e = _signal_behind(e)
            if e is None:
                raise
        signum = getattr(e, "signum", signal.SIGINT)
        with contextlib.suppress(Exception):
            print(f"paci-mujoco: interrupted ({signal.Signals(signum).name}){_note(e)}",
                  file=sys.stderr)
        return 128 + int(signum)
    except BrokenPipeError:  # `paci-mujoco inspect ... | head`: the reader left; end quietly
        _stdout_to_devnull()
        return 141
    except OSError as e:  # a full disk, a read-only folder, a name too long, a loop of links
        text, status = os_error_line(e)
        if e.filename is None and _is_stdout_error():
            text = "cannot write the output (standard output): " + text.split(": ", 1)[-1]
            status = 1
            _stdout_to_devnull()
        with contextlib.suppress(OSError):
            print(f"paci-mujoco: {text}{_note(e)}", file=sys.stderr)
        return status
    except RecursionError:  # a file nested thousands deep (TOML "a = [[[[..."): its reader
        with contextlib.suppress(OSError):
            print("paci-mujoco: an input file is nested too deeply to read (a list or table "
                  "inside thousands of others)", file=sys.stderr)
        return 2
    except RuntimeError as e:
        if not _raised_in_rerun(e):
            raise
        with contextlib.suppress(OSError):  # its file writer stopped: a full disk, ulimit -f
            print(f"paci-mujoco: Rerun could not write its recording ({_one_line(e)}); a full "
                  f"disk or a file size limit?{_note(e)}", file=sys.stderr)
        return 1
    except MemoryError as e:
        with contextlib.suppress(OSError):
            print(f"paci-mujoco: out of memory{_note(e)} (a smaller run, or fewer --jobs)",
                  file=sys.stderr)
        return 1
    finally:
        if isinstance(sys.stdout, _WatchedStdout):
            sys.stdout = stdout
        if no_plugins_before is None:
            os.environ.pop(NO_PLUGINS_ENV, None)
        else:
            os.environ[NO_PLUGINS_ENV] = no_plugins_before
        for sig, handler in previous.items():
            with contextlib.suppress(ValueError, OSError, TypeError):
                signal.signal(sig, handler)


def _raised_in_rerun(e: BaseException) -> bool:
    tb = e.__traceback__
    while tb is not None:
        if f"{os.sep}rerun{os.sep}" in tb.tb_frame.f_code.co_filename:
            return True
        tb = tb.tb_next
    return False


def _signal_behind(e: BaseException) -> KeyboardInterrupt | None:
    """The Interrupted (or KeyboardInterrupt) an ImportError was made from, if any."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt):
            return e
        e = e.__cause__ or e.__context__
    return None


class _WatchedStdout:
    """sys.stdout, noting whether a write to it failed (a full disk, /dev/full), so that the
    error line can say it was the output, not a file."""

    def __init__(self, inner):
        self._inner = inner
        self.failed: OSError | None = None

    def write(self, text):
        try:
            return self._inner.write(text)
        except OSError as e:
            self.failed = e
            raise

    def flush(self):
        try:
            return self._inner.flush()
        except OSError as e:
            self.failed = e
            raise

    def __getattr__(self, name):
        return getattr(self._inner, name)


def _flushed(status: int) -> int:
    """`status`, once what was printed is out: a full stdout (/dev/full) is an OSError here,
    not a message at exit (also where argparse swallowed it, for --help)."""
    sys.stdout.flush()
    if _is_stdout_error():
        raise sys.stdout.failed
    return status


def _is_stdout_error() -> bool:
    return isinstance(sys.stdout, _WatchedStdout) and sys.stdout.failed is not None


def _stdout_to_devnull() -> None:
    """Point stdout at /dev/null so that Python's flush at exit does not fail a second time."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _note(e: BaseException) -> str:
    note = getattr(e, "paci_note", None)
    return f"; {note}" if note else ""


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text.removeprefix("paci-mujoco: ")


if __name__ == "__main__":
    sys.exit(main())
