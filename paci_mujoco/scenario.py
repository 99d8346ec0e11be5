"""Scenario files: TOML parsed into frozen dataclasses, validated, with dotted `--set` overrides.

A scenario file has the sections [scenario], [obstacle], [plant], [controller], [sensor], and
optionally [rig] and [driver] (physical parameters over the calibrated ones). Every key is
documented in scenarios/README.md. Errors name the file, the key and what is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from paci_mujoco.drivers import DriverGains
from paci_mujoco.errors import UserError, check_known
from paci_mujoco.materials import COLOR_NAMES
from paci_mujoco.rig import SCENE_XML, RigParams
from paci_mujoco.sensors.photoreflector import PhotoreflectorParams

SITUATIONS = ("a", "b", "c", "d")
OBSTACLE_MODES = ("velocity_then_force", "hold")


@dataclasses.dataclass(frozen=True)
class ObstacleSpec:
    color: str = "white"
    speed_m_s: float = -0.3  # along x; negative approaches a plant on its -x side
    start_gap_m: float = 0.100  # plate front to hemisphere apex at t = 0
    start_jitter_m: float = 0.001  # per-trial uniform jitter of the start gap, +-
    mode: str = "velocity_then_force"  # or "hold": position mode at the start place
    contact_threshold_N: float = 0.3  # force that makes the driver switch to force mode
    force_after_contact_N: float = 0.0
    nir_reflectance: float | None = None  # the paint's 940 nm reflectance; None: calibrated
    paint: dict | None = None  # a paint of the scenario's own: {name, rgba, nir_reflectance}


@dataclasses.dataclass(frozen=True)
class PlantSpec:
    start_x_m: float = 0.0
    trajectory: str = "constant"  # or "minimum_jerk"
    goal_x_m: float = 0.0
    move_start_s: float = 0.0
    move_duration_s: float = 1.0


@dataclasses.dataclass(frozen=True)
class SensorSpec:
    ideal: bool = False
    noise_sd_V: float = 0.02
    residual_V: float = 0.0
    adc_lsb_V: float | None = 20.0 / 65536  # 16-bit over +-10 V (MicroLabBox)
    floor_V: float = 1.0e-3  # lowest detection floor (the ideal sensor's)
    floor_sigmas: float = 3.0  # detection floor = floor_sigmas x noise_sd_V (3-sigma detection)
    cutoff_hz: float = 500.0
    filter_order: int = 5
    n_rays: int = 400
    cone_half_angle_deg: float = 40.0
    led_pattern_exponent: float = 11.0
    white_contact_V: float = 2.0
    plate_V: float = 0.25
    dark_V: float = 0.01
    saturation_N: float | None = None


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    path: str
    situation: str
    duration_s: float
    trials: int
    seed: int
    control_rate_hz: float
    obstacle: ObstacleSpec
    plant: PlantSpec
    sensor: SensorSpec
    controller: dict
    rig: RigParams
    driver: DriverGains
    overrides: dict
    model: str = str(SCENE_XML)  # the MJCF scene; relative paths are relative to the file

    @property
    def facing(self) -> int:
        """+1: the obstacle on the plant's +x side, (c) and (d); -1: mirrored, (a) and (b)."""
        return 1 if self.situation in ("c", "d") else -1

    @property
    def gp(self) -> float:
        return float(self.controller.get("gp", 0.0))

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return d

    @property
    def detection_floor_V(self) -> float:
        """Below this the sensor reads "nothing": a `floor_sigmas` detection threshold on its
        noise (README [4]); the ideal sensor has only `floor_V`."""
        s = self.sensor
        return s.floor_V if s.ideal else max(s.floor_V, s.floor_sigmas * s.noise_sd_V)

    def photoreflector_params(self) -> PhotoreflectorParams:
        s = self.sensor
        return PhotoreflectorParams(n_rays=s.n_rays,
                                    cone_half_angle_rad=math.radians(s.cone_half_angle_deg),
                                    led_pattern_exponent=s.led_pattern_exponent,
                                    detector_acceptance_exponent=s.led_pattern_exponent,
                                    white_contact_V=s.white_contact_V, plate_V=s.plate_V,
                                    dark_V=s.dark_V)


_SECTIONS = {"scenario", "obstacle", "plant", "sensor", "controller", "rig", "driver"}
_SCENARIO_KEYS = {"name", "situation", "duration_s", "trials", "seed", "control_rate_hz",
                  "description", "model"}


def _allowed(cls) -> dict[str, Any]:
    return {f.name: f for f in dataclasses.fields(cls)}


def parse_value(text: str) -> Any:
    """A `--set` value: TOML syntax where it parses (numbers, true/false, "strings"), else text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict, overrides: dict[str, Any], where: str) -> dict:
    raw = copy.deepcopy(raw)
    for key, value in overrides.items():
        parts = key.split(".")
        if len(parts) < 2 or parts[0] not in _SECTIONS:
            raise UserError(f"{where}: --set {key}: the key must be SECTION.NAME with SECTION one "
                            f"of {', '.join(sorted(_SECTIONS))}")
        node = raw.setdefault(parts[0], {})
        for p in parts[1:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return raw


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _build(cls, section: dict, where: str, name: str, defaults=None):
    """`defaults` (or the dataclass's own defaults) with the keys of `section`, type-checked
    against the default's type; an optional number (default None) takes a number."""
    fields = _allowed(cls)
    base = defaults if defaults is not None else cls()
    values = {}
    check_known(section, fields, where, name)
    for key, value in section.items():
        default = getattr(base, key)
        if default is None or isinstance(default, float):
            ok, allowed = _is_number(value), "a number"
            value = float(value) if ok else value
        elif isinstance(default, bool):
            ok, allowed = isinstance(value, bool), "true or false"
        elif isinstance(default, int):
            ok, allowed = isinstance(value, int) and not isinstance(value, bool), "an integer"
        else:
            ok, allowed = isinstance(value, type(default)), type(default).__name__
        if not ok:
            raise UserError(f"{where}: '{name}.{key}' must be {allowed}, got {value!r}")
        values[key] = value
    return dataclasses.replace(base, **values)


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read, override and validate a scenario file (a path, or the name of a shipped scenario
    such as "table3_position_mode"). Raises UserError naming file and key."""
    from paci_mujoco.paths import find_scenario

    path = find_scenario(path)
    where = str(path)
    if not path.is_file():
        raise UserError(f"{where}: no such scenario file")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{where}: not valid TOML: {e}") from None
    return scenario_from_dict(raw, where=where, overrides=overrides or {})


def scenario_from_dict(raw: dict, *, where: str, overrides: dict[str, Any]) -> Scenario:
    from paci_mujoco.calibration import load_calibration

    check_known(raw, _SECTIONS, where)
    raw = apply_overrides(raw, overrides, where)
    top = raw.get("scenario", {})
    check_known(top, _SCENARIO_KEYS, where, "scenario")
    cal = load_calibration()
    obstacle = _obstacle(raw.get("obstacle", {}), where)
    plant = _build(PlantSpec, raw.get("plant", {}), where, "plant")
    sensor = _build(SensorSpec, raw.get("sensor", {}), where, "sensor", cal.sensor_spec())
    rig = _build(RigParams, raw.get("rig", {}), where, "rig", cal.rig_params())
    driver = _build(DriverGains, raw.get("driver", {}), where, "driver", cal.driver_gains())
    controller = dict(raw.get("controller", {}))
    situation = str(top.get("situation", "c")).lower()
    sc = Scenario(
        name=str(top.get("name", Path(where).stem)), path=where, situation=situation,
        duration_s=float(top.get("duration_s", 0.0)), trials=int(top.get("trials", 1)),
        seed=int(top.get("seed", 1)), control_rate_hz=float(top.get("control_rate_hz", 1000.0)),
        obstacle=obstacle, plant=plant, sensor=sensor, controller=controller, rig=rig,
        driver=driver, overrides=dict(overrides),
        model=_model_path(top.get("model"), where))
    validate(sc, where)
    return sc


def _obstacle(section: Any, where: str) -> ObstacleSpec:
    """[obstacle]. A `paint` table (materials.paint_from_spec) declares a paint of the
    scenario's own beside the eight paper paints; `color` picks the one worn, and defaults to
    the declared paint when the table gives no `color`."""
    from paci_mujoco.materials import paint_from_spec

    if not isinstance(section, dict) or "paint" not in section:
        return _build(ObstacleSpec, section, where, "obstacle")
    section = dict(section)
    spec = section.pop("paint")
    p = paint_from_spec(spec, where)
    section.setdefault("color", p.name)
    base = _build(ObstacleSpec, section, where, "obstacle")
    return dataclasses.replace(base, paint=dict(spec))


def _model_path(value: Any, where: str) -> str:
    if value is None:
        return str(SCENE_XML)
    if not isinstance(value, str):
        raise UserError(f"{where}: 'scenario.model' must be a path to an MJCF file, got {value!r}")
    p = Path(value)
    if not p.is_absolute():
        p = Path(where).resolve().parent / p
    if not p.is_file():
        raise UserError(f"{where}: 'scenario.model': no such model file {p}")
    return str(p)


def validate(sc: Scenario, where: str) -> None:
    def bad(key: str, allowed: str, got: Any) -> UserError:
        return UserError(f"{where}: '{key}' must be {allowed}, got {got!r}")

    if sc.situation not in SITUATIONS:
        raise bad("scenario.situation", "one of a, b, c, d", sc.situation)
    declared = () if sc.obstacle.paint is None else (str(sc.obstacle.paint["name"]).lower(),)
    if sc.obstacle.color.lower() not in (*COLOR_NAMES, *declared):
        raise bad("obstacle.color", "one of " + ", ".join((*COLOR_NAMES, *declared)),
                  sc.obstacle.color)
    nir = sc.obstacle.nir_reflectance
    if nir is not None and not 0.0 <= nir <= 1.0:
        raise bad("obstacle.nir_reflectance", "in [0, 1] (or left out: the calibrated value)", nir)
    if sc.obstacle.mode not in OBSTACLE_MODES:
        raise bad("obstacle.mode", "one of " + ", ".join(OBSTACLE_MODES), sc.obstacle.mode)
    if sc.plant.trajectory not in ("constant", "minimum_jerk"):
        raise bad("plant.trajectory", "constant or minimum_jerk", sc.plant.trajectory)
    if sc.trials < 1:
        raise bad("scenario.trials", ">= 1", sc.trials)
    if not sc.duration_s > 0:
        raise bad("scenario.duration_s", "> 0", sc.duration_s)
    if not sc.control_rate_hz > 0:
        raise bad("scenario.control_rate_hz", "> 0", sc.control_rate_hz)
    period = 1.0 / sc.control_rate_hz
    if sc.rig.timestep_s > period:
        raise bad("rig.timestep_s", f"<= the control period {period:g} s", sc.rig.timestep_s)
    ratio = period / sc.rig.timestep_s
    if abs(ratio - round(ratio)) > 1e-9:
        raise bad("rig.timestep_s", "a whole fraction of the control period", sc.rig.timestep_s)
    if sc.obstacle.start_gap_m <= 0 or sc.obstacle.start_jitter_m < 0:
        raise bad("obstacle.start_gap_m", "> 0 (and start_jitter_m >= 0)",
                  sc.obstacle.start_gap_m)
    if sc.obstacle.start_jitter_m >= sc.obstacle.start_gap_m:
        raise bad("obstacle.start_jitter_m", "smaller than start_gap_m", sc.obstacle.start_jitter_m)
    if sc.plant.move_duration_s <= 0:
        raise bad("plant.move_duration_s", "> 0", sc.plant.move_duration_s)
    s = sc.sensor
    if s.noise_sd_V < 0 or s.residual_V < 0 or s.floor_V <= 0:
        raise bad("sensor.noise_sd_V/residual_V/floor_V", ">= 0, >= 0, > 0",
                  (s.noise_sd_V, s.residual_V, s.floor_V))
    if s.n_rays < 1:
        raise bad("sensor.n_rays", ">= 1", s.n_rays)
    if not 0 < s.cone_half_angle_deg < 90:
        raise bad("sensor.cone_half_angle_deg", "in (0, 90)", s.cone_half_angle_deg)
    try:
        sc.rig.validate()
        sc.driver.validate()
    except UserError as e:
        raise UserError(f"{where}: {e}") from None
    try:
        from paci_mujoco.sim import build_controller_from_spec, build_virtual_force_from_spec

        build_controller_from_spec(sc)
        build_virtual_force_from_spec(sc)
    except (ValueError, KeyError, TypeError) as e:
        raise UserError(f"{where}: [controller]: {e}") from None
