"""Scenario files: TOML checked against one declaration, with dotted `--set` overrides.

A scenario file has the sections [scenario], [obstacle], [plant], [controller], [sensor], and
optionally [rig] and [driver] (physical parameters over the calibrated ones). Each section is a
frozen pydantic dataclass declared with its bounds (`paci_mujoco.schema.field`); the same
declaration checks the values (strictly: no bool as a number, no text for a number, no 1.5 for
an integer, no NaN or infinity), words the one-line error, and generates the key tables of
scenarios/README.md (`python -m paci_mujoco.scenario.load`). `validate` then checks what ties keys
together (the control period, the filter's Nyquist limit, the start on the rail, the run's
memory) before anything is simulated. Errors name the file, the key and what is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import pydantic
import pydantic.dataclasses

from paci_mujoco.errors import UserError, check_known
from paci_mujoco.rig.drivers import DriverGains
from paci_mujoco.rig.materials import COLOR_NAMES
from paci_mujoco.rig.model import SCENE_XML, Rig, RigParams
from paci_mujoco.scenario.sections import (  # noqa: F401 (the 0.1 names of this module)
    _SCENARIO_KEYS,
    _SECTION,
    _SECTIONS,
    MAX_RAYS,
    MAX_RUN_BYTES,
    MAX_RUN_BYTES_ENV,
    MAX_STEPS_PER_TICK,
    MAX_TRIALS,
    OBSTACLE_MODES,
    RAIL_TOLERANCE_M,
    SITUATIONS,
    TRAJECTORIES,
    ControllerCommon,
    ObstacleSpec,
    PlantSpec,
    Scenario,
    ScenarioSection,
    SensorSpec,
    read_toml,
)
from paci_mujoco.schema import (
    allowed_text,
    build,
    did_you_mean,
    markdown_table,
)


def parse_value(text: str) -> Any:
    """A `--set` value: TOML syntax where it parses (numbers, true/false, "strings"), else text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict, overrides: dict[str, Any], where: str) -> dict:
    raw = copy.deepcopy(raw)
    if not isinstance(overrides, dict):
        raise UserError(f"{where}: overrides must be a mapping of dotted keys to values "
                        f"(SECTION.NAME = value), got {type(overrides).__name__}")
    for key, value in overrides.items():
        if not isinstance(key, str):
            raise UserError(f"{where}: override key {key!r}: a key is a dotted name "
                            f"(SECTION.NAME, e.g. obstacle.color), not {type(key).__name__}")
        parts = key.split(".")
        if len(parts) < 2 or parts[0] not in _SECTIONS or not all(parts):
            raise UserError(f"{where}: --set {key}: the key must be SECTION.NAME with SECTION one "
                            f"of {', '.join(sorted(_SECTIONS))}"
                            f"{did_you_mean(parts[0], _SECTIONS)}")
        node = raw.setdefault(parts[0], {})
        for p in parts[1:-1]:
            if not isinstance(node, dict):
                raise UserError(f"{where}: --set {key}: '{p}' is not a table")
            node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise UserError(f"{where}: --set {key}: not a table")
        node[parts[-1]] = value
    return raw


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read, override and validate a scenario file (a path, or the name of a shipped scenario
    such as "table3_position_mode"). Raises UserError naming file and key."""
    from paci_mujoco.paths import find_scenario

    ref = str(path)
    path = find_scenario(path)
    if not path.exists() and "/" not in ref and "\\" not in ref:
        from paci_mujoco.paths import list_scenarios

        names = list(list_scenarios())
        name = ref[:-5] if ref.endswith(".toml") else ref
        raise UserError(f"{ref}: no such scenario file, nor a shipped scenario of that name"
                        f"{did_you_mean(name, names)}; `paci-mujoco scenarios` lists them")
    raw = read_toml(path)
    return scenario_from_dict(raw, where=str(path), overrides=overrides or {})


def _table(raw: dict, name: str, where: str) -> dict:
    t = raw.get(name, {})
    if not isinstance(t, dict):
        raise UserError(f"{where}: [{name}] must be a table of keys, got {t!r}")
    return t


def scenario_from_dict(raw: dict, *, where: str, overrides: dict[str, Any]) -> Scenario:
    """Check every section against its declaration and the run against its limits; the first
    problem is one UserError line naming the file, the key and what is allowed."""
    from paci_mujoco.scenario.calibration import load_calibration

    check_known(raw, _SECTIONS, where)
    raw = apply_overrides(raw, overrides, where)
    top = build(ScenarioSection, _table(raw, "scenario", where), where, "scenario")
    if top.duration_s is None:
        raise UserError(f"{where}: 'scenario.duration_s' is required "
                        f"({allowed_text(ScenarioSection, 'duration_s')})")
    cal_path = _relative_file(top.calibration, where, "scenario.calibration", "calibration file")
    cal = load_calibration(cal_path)
    obstacle = _obstacle(_table(raw, "obstacle", where), where)
    plant = build(PlantSpec, _table(raw, "plant", where), where, "plant")
    sensor = build(SensorSpec, _table(raw, "sensor", where), where, "sensor",
                   _calibrated(cal.sensor_spec, where))
    rig = build(RigParams, _table(raw, "rig", where), where, "rig", _calibrated(cal.rig_params,
                                                                                where))
    driver = build(DriverGains, _table(raw, "driver", where), where, "driver",
                   _calibrated(cal.driver_gains, where))
    controller = dict(_table(raw, "controller", where))
    common = {k: controller[k] for k in ("gp", "saturation_N") if k in controller}
    build(ControllerCommon, common, where, "controller")
    model = _relative_file(top.model, where, "scenario.model", "model file")
    sc = Scenario(
        name=top.name if top.name is not None else Path(where).stem, path=where,
        situation=top.situation, duration_s=top.duration_s, trials=top.trials, seed=top.seed,
        control_rate_hz=top.control_rate_hz, obstacle=obstacle, plant=plant, sensor=sensor,
        controller=controller, rig=rig, driver=driver, overrides=dict(overrides),
        model=model if model is not None else str(SCENE_XML), calibration=cal_path)
    validate(sc, where)
    return sc


def _obstacle(section: dict, where: str) -> ObstacleSpec:
    """[obstacle]. A `paint` table (materials.paint_from_spec) declares a paint of the
    scenario's own beside the eight paper paints; `color` picks the one worn, and defaults to
    the declared paint when the table gives no `color`."""
    from paci_mujoco.rig.materials import paint_from_spec

    if "paint" not in section:
        return build(ObstacleSpec, section, where, "obstacle")
    section = dict(section)
    spec = section.pop("paint")
    p = paint_from_spec(spec, where)
    section.setdefault("color", p.name)
    base = build(ObstacleSpec, section, where, "obstacle")
    return dataclasses.replace(base, paint=dict(spec))


def _calibrated(make, where: str):
    try:
        return make()
    except pydantic.ValidationError as e:
        err = e.errors()[0]
        key = ".".join(map(str, err["loc"]))
        raise UserError(f"{where}: its calibration file holds a bad value: '{e.title}.{key}' = "
                        f"{err.get('input')!r} ({err['msg'].lower()})") from None
    except TypeError as e:
        raise UserError(f"{where}: its calibration file holds an unknown key ({e})") from None


def _relative_file(value: str | None, where: str, key: str, what: str) -> str | None:
    if value is None:
        return None
    p = Path(value)
    if not p.is_absolute():
        p = Path(where).resolve().parent / p
    if not p.is_file():
        raise UserError(f"{where}: '{key}': no such {what} {p}")
    return str(p)


def check_run(where: str, *, trials: int | None = None, seed: int | None = None) -> None:
    """The command line's --trials and --seed, with the bounds of the scenario keys."""
    for flag, key, value in (("--trials", "trials", trials), ("--seed", "seed", seed)):
        if value is not None:
            try:
                build(ScenarioSection, {key: value}, where, "scenario")
            except UserError:
                raise UserError(f"{where}: {flag} must be "
                                f"{allowed_text(ScenarioSection, key)}, got {value!r}") from None


@functools.lru_cache(maxsize=16)
def _model_facts(model: str, standoff_m: float) -> dict[str, Any]:
    """What the cross-checks need from the compiled model: rail ranges, the home gap and the
    size of a 10 kHz row. A model that does not load, or lacks the rig's names, is one line."""
    try:
        rig = Rig(RigParams(sensor_standoff_m=standoff_m), "white", xml=Path(model))
    except UserError:
        raise
    except (ValueError, KeyError, IndexError) as e:
        detail = " ".join(str(e).split())[:300]
        raise UserError(f"'scenario.model': {model} is not a usable rig model ({detail})") from None
    m = rig.model

    def rng(joint: str) -> tuple[float, float] | None:
        j = m.joint(joint).id
        return tuple(float(v) for v in m.jnt_range[j]) if m.jnt_limited[j] else None

    return {"plant_range": rng("plant_x"), "obstacle_range": rng("obstacle_x"),
            "gap_at_home_m": rig.gap_at_home_m, "nsensordata": int(m.nsensordata)}


def run_bytes(sc: Scenario, nsensordata: int) -> int:
    """The run's buffers, estimated: the 10 kHz rows and their channels in the result (about
    `nsensordata + 20` doubles per physics step), the control rows, and the first tick's block."""
    n_steps = sc.duration_s / sc.rig.timestep_s
    n_ticks = sc.duration_s * sc.control_rate_hz
    return int(8 * (n_steps * (nsensordata + 20) + n_ticks * 40))


def max_run_bytes() -> int:
    v = os.environ.get(MAX_RUN_BYTES_ENV)
    if v:
        try:
            n = float(v)
            if not math.isfinite(n) or n < 0:
                raise ValueError(v)
            return int(n)
        except ValueError:
            raise UserError(f"{MAX_RUN_BYTES_ENV}={v!r}: must be a number of bytes, 0 or "
                            f"more") from None
    return MAX_RUN_BYTES


def validate(sc: Scenario, where: str) -> None:
    """The checks that tie keys together; each key alone was checked by its declaration."""
    def bad(key: str, allowed: str, got: Any) -> UserError:
        return UserError(f"{where}: '{key}' must be {allowed}, got {got!r}")

    declared = () if sc.obstacle.paint is None else (str(sc.obstacle.paint["name"]).lower(),)
    if sc.obstacle.color.lower() not in (*COLOR_NAMES, *declared):
        raise bad("obstacle.color", "one of " + ", ".join((*COLOR_NAMES, *declared)),
                  sc.obstacle.color)
    dt = sc.rig.timestep_s
    period = 1.0 / sc.control_rate_hz
    if dt > period * (1 + 1e-9):
        raise bad("rig.timestep_s", f"<= the control period {period:g} s", dt)
    ratio = period / dt
    if not math.isfinite(ratio) or round(ratio) > MAX_STEPS_PER_TICK:
        raise bad("scenario.control_rate_hz", f">= {1 / (MAX_STEPS_PER_TICK * dt):g} Hz (at most "
                  f"{MAX_STEPS_PER_TICK} physics steps of {dt:g} s per control period)",
                  sc.control_rate_hz)
    if abs(ratio - round(ratio)) > 1e-6 * ratio:
        raise UserError(f"{where}: the control period must be a whole number of physics steps: "
                        f"1 / 'scenario.control_rate_hz' = {period:g} s is {ratio:.6g} steps of "
                        f"'rig.timestep_s' = {dt:g} s; change either key")
    if round(ratio) > MAX_STEPS_PER_TICK:
        raise bad("scenario.control_rate_hz", f">= {1 / (MAX_STEPS_PER_TICK * dt):g} Hz (at most "
                  f"{MAX_STEPS_PER_TICK} physics steps of {dt:g} s per control period)",
                  sc.control_rate_hz)
    if sc.duration_s < period:
        raise bad("scenario.duration_s", f">= one control period ({period:g} s)", sc.duration_s)
    nyquist = 0.5 / dt
    if not sc.sensor.cutoff_hz < nyquist:
        raise bad("sensor.cutoff_hz", f"below the Nyquist frequency {nyquist:g} Hz of the "
                  f"{dt:g} s physics step", sc.sensor.cutoff_hz)
    if sc.obstacle.start_jitter_m >= sc.obstacle.start_gap_m:
        raise bad("obstacle.start_jitter_m", "smaller than start_gap_m "
                  f"({sc.obstacle.start_gap_m:g} m)", sc.obstacle.start_jitter_m)
    facts = _model_facts(sc.model, sc.rig.sensor_standoff_m)
    s = sc.facing
    plant_q = s * sc.plant.start_x_m
    pr, orng = facts["plant_range"], facts["obstacle_range"]
    if pr is not None:
        lo, hi = sorted((s * pr[0], s * pr[1]))
        lo, hi = lo - RAIL_TOLERANCE_M, hi + RAIL_TOLERANCE_M
        if not lo <= sc.plant.start_x_m <= hi:
            raise bad("plant.start_x_m", f"on the plant's rail, [{lo:g}, {hi:g}] m in situation "
                      f"({sc.situation})", sc.plant.start_x_m)
        if sc.plant.trajectory == "minimum_jerk" and not lo <= sc.plant.goal_x_m <= hi:
            raise bad("plant.goal_x_m", f"on the plant's rail, [{lo:g}, {hi:g}] m",
                      sc.plant.goal_x_m)
    if orng is not None:
        o = sc.obstacle
        q_far = o.start_gap_m + o.start_jitter_m - facts["gap_at_home_m"] + plant_q
        q_near = o.start_gap_m - o.start_jitter_m - facts["gap_at_home_m"] + plant_q
        tol = RAIL_TOLERANCE_M
        if not (orng[0] - tol <= q_near and q_far <= orng[1] + tol):
            room = orng[1] + tol - (plant_q - facts["gap_at_home_m"]) - o.start_jitter_m
            raise bad("obstacle.start_gap_m", f"small enough for the obstacle to start on its rail "
                      f"(at most {room:.4g} m with this plant start and jitter)", o.start_gap_m)
    _check_numbers(sc.controller, "controller", where)
    try:
        from paci_mujoco.scenario.build import (
            build_controller_from_spec,
            build_virtual_force_from_spec,
        )

        build_controller_from_spec(sc)
        build_virtual_force_from_spec(sc)
    except (ValueError, KeyError, TypeError) as e:
        raise UserError(f"{where}: [controller]: {e}") from None
    need, limit = run_bytes(sc, facts["nsensordata"]), max_run_bytes()
    if need > limit:
        raise bad("scenario.duration_s", f"short enough for the run's buffers: {need / 1e9:.3g} GB"
                  f" needed, the limit is {limit / 1e9:.3g} GB ({MAX_RUN_BYTES_ENV} sets it)",
                  sc.duration_s)


def _check_numbers(node: Any, key: str, where: str) -> None:
    """Every number anywhere in the [controller] table is finite (a controller's own checks
    then give the ranges); a bool is never a number there."""
    if isinstance(node, dict):
        for k, v in node.items():
            _check_numbers(v, f"{key}.{k}", where)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_numbers(v, f"{key}[{i}]", where)
    elif isinstance(node, float) and not math.isfinite(node):
        raise UserError(f"{where}: '{key}' must be a finite number, got {node}")


def key_tables() -> str:
    """The key tables of scenarios/README.md, generated from the declarations above."""
    from paci_mujoco.scenario.calibration import load_calibration

    cal = load_calibration()
    parts = []
    for section, cls, defaults, calibrated in (
            ("scenario", ScenarioSection, None, ()),
            ("obstacle", ObstacleSpec, None, ()),
            ("plant", PlantSpec, None, ()),
            ("controller", ControllerCommon, None, ()),
            ("sensor", SensorSpec, None, tuple(cal.sensor)),
            ("rig", RigParams, None, tuple(cal.rig)),
            ("driver", DriverGains, None, tuple(cal.driver))):
        parts.append(f"### [{section}]\n\n" + markdown_table(cls, section, defaults,
                                                             frozenset(calibrated)))
    return "\n\n".join(parts) + "\n"


README_BEGIN = "<!-- key tables: generated by `python -m paci_mujoco.scenario.load`; do not edit -->"  # noqa: E501
README_END = "<!-- end of the key tables -->"


def _write_readme_tables(readme: Path) -> None:
    text = readme.read_text()
    a, b = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    readme.write_text(text[:a] + "\n\n" + key_tables() + "\n" + text[b:])


if __name__ == "__main__":  # regenerate scenarios/README.md's key tables
    from paci_mujoco.paths import SCENARIO_DIR

    _write_readme_tables(SCENARIO_DIR / "README.md")
