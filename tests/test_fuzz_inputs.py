"""Property-based hunting for bad input (hypothesis): scenario files and `--set` values, valid and
invalid, through the command line in this process.

The property: every case ends with exit 0 and finite results (null where a trial had no
contact), or exit 1 with one line (a diverged run), or exit 2 with one line (bad input); never a
traceback, never a hang (an alarm bounds each case), never memory past the stated limits (the
run-buffer limit is lowered for the hunt, so that whatever validation lets through is short).

The in-suite run is small and fast: most cases only validate (a duration the memory limit
refuses, or a bad key); a few simulate for at most 0.05-0.3 s. The large campaign is the same
property with many more examples and a tally of the outcomes, over six families (scenario
files; plug-ins; the env; files read; outputs under signals, full disks, odd paths, concurrent
writers and folders holding other files; CLI flags; see tests/fuzz_families.py):

    PACI_FUZZ_EXAMPLES=600 PACI_FUZZ_REPORT=fuzz.json \
        python -m pytest -m fuzz tests/test_fuzz_inputs.py
    python tests/fuzz_families.py fuzz.json   # the counts into docs/validation.md
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import os
import re
import signal
import tomllib
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from paci_mujoco.cli import main as cli
from paci_mujoco.paths import SCENARIO_DIR
from paci_mujoco.rig.drivers import DriverGains
from paci_mujoco.rig.model import RigParams
from paci_mujoco.scenario.load import (
    ControllerCommon,
    ObstacleSpec,
    PlantSpec,
    ScenarioSection,
    SensorSpec,
)

CAMPAIGN = int(os.environ.get("PACI_FUZZ_EXAMPLES", "0"))
REPORT = os.environ.get("PACI_FUZZ_REPORT")
BASES = ["table4_pacic.toml", "table3_position_mode.toml", "fig9_trajectory.toml",
         "baseline_sato.toml", "situation_a.toml"]
CASE_TIMEOUT_S = 60  # a hang: no case of a 0.3 s simulation or a validation takes this long
SECTIONS = {"scenario": ScenarioSection, "obstacle": ObstacleSpec, "plant": PlantSpec,
            "sensor": SensorSpec, "rig": RigParams, "driver": DriverGains,
            "controller": ControllerCommon}
KEYS = sorted(f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls))
KEYS += ["controller.M_a", "controller.omega_a", "controller.zeta_a", "controller.m",
         "controller.omega_i", "controller.zeta_i", "controller.form", "controller.type",
         "controller.K_a", "obstacle.colour", "rig.nonsense", "scenario", "nosection.x",
         "controller.parts"]
# Keys that change the ray-cast gap table: simulated cases leave them alone (a new table per
# case would make the hunt slow, not more thorough; validation cases still vary them).
TABLE_KEYS = {"sensor.n_rays", "sensor.cone_half_angle_deg", "sensor.led_pattern_exponent",
              "rig.sensor_standoff_m", "scenario.model"}
TALLY: Counter = Counter()
REASONS: Counter = Counter()  # what the refusals named (the campaign's report)

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1.0, 1.0),
    st.integers(-(10**20), 10**20),
    st.integers(-3, 3),
    st.sampled_from([0, 1, -1, 0.0, 1e-9, 1e30, -1e30, 0.5, 1000, 1e8, 2**63, 0.001, 1e6]),
)
values = st.one_of(numbers, st.booleans(), st.text(max_size=6),
                   st.sampled_from(["white", "gray3", "pink", "hold", "minimum_jerk", "c", "e",
                                    "pacic", "chain", "1", "0.3", "", "mi_equals_m"]),
                   st.lists(numbers, max_size=3),
                   st.dictionaries(st.sampled_from(["name", "rgba", "x"]), numbers, max_size=2))


def toml_literal(v) -> str:
    """`v` as `--set` text (TOML where TOML has it)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) \
            else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_literal(x)}" for k, x in v.items()) + "}"
    return str(v)


def _in_range_keys() -> dict[str, tuple[float, float, type]]:
    """Numeric keys with their declared bounds, for values that pass the declaration."""
    from paci_mujoco.schema import _base_type, _bounds

    out = {}
    for sec, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            finfo = cls.__pydantic_fields__[f.name]
            base, _ = _base_type(finfo.annotation)
            b = _bounds(finfo)
            if base in (int, float) and ("ge" in b or "gt" in b) and ("le" in b or "lt" in b):
                lo, hi = b.get("ge", b.get("gt")), b.get("le", b.get("lt"))
                out[f"{sec}.{f.name}"] = (lo, hi, base)
    for k in ("scenario.duration_s", "scenario.trials", "scenario.seed") + tuple(TABLE_KEYS):
        out.pop(k, None)
    return out


IN_RANGE = _in_range_keys()


@st.composite
def in_range(draw):
    key = draw(st.sampled_from(sorted(IN_RANGE)))
    lo, hi, kind = IN_RANGE[key]
    if kind is int:
        return key, draw(st.integers(int(lo), int(min(hi, 10**6))))
    return key, draw(st.floats(lo, hi, exclude_min=True, exclude_max=True))


@st.composite
def cases(draw):
    base = draw(st.sampled_from(BASES))
    if draw(st.integers(0, 2)) == 0:  # values the declarations accept: the physics decides
        overrides = draw(st.lists(in_range(), min_size=1, max_size=3))
    else:
        overrides = draw(st.lists(st.tuples(st.sampled_from(KEYS), values), max_size=4))
    raw_sets = (draw(st.lists(st.text(max_size=12), max_size=1))  # text, maybe no KEY=VALUE
                if draw(st.integers(0, 4)) == 0 else [])
    # About one case in ten simulates in the suite, one in three in the campaign.
    simulate = draw(st.integers(0, 2 if CAMPAIGN else 9)) == 0
    # A case that only validates asks for 100 s, which the lowered memory limit refuses last,
    # after every other check had its say.
    duration = draw(st.sampled_from([0.05, 0.1, 0.3])) if simulate else 100.0
    flags = []
    if draw(st.integers(0, 3)) == 0:
        flags += ["--trials", str(draw(st.sampled_from([-1, 0, 1, 2, 10**12])))]
    if draw(st.integers(0, 3)) == 0:
        flags += ["--seed", str(draw(st.sampled_from([-1, 0, 7, 2**64])))]
    in_file = draw(st.booleans())  # the overrides as file content, or as --set
    return base, overrides, raw_sets, simulate, duration, flags, in_file


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()

    def hang(signum, frame):
        raise TimeoutError(f"case took more than {CASE_TIMEOUT_S} s: {argv}")

    previous = signal.signal(signal.SIGALRM, hang)
    signal.alarm(CASE_TIMEOUT_S)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main(argv)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return rc, out.getvalue(), err.getvalue()


def _finite_json(text: str) -> dict:
    def bad(c):
        raise AssertionError(f"JSON holds {c}")

    return json.loads(text, parse_constant=bad)


def check_case(case, tmp: Path) -> str:
    base, overrides, raw_sets, simulate, duration, flags, in_file = case
    if simulate:
        overrides = [(k, v) for k, v in overrides if k not in TABLE_KEYS
                     and k != "scenario.duration_s"]
        flags = list(flags)
        if "--trials" in flags:
            i = flags.index("--trials")
            flags[i + 1] = "1" if flags[i + 1] not in ("-1", "0") else flags[i + 1]
        else:
            flags += ["--trials", "1"]
    sets = [f"scenario.duration_s={duration}"]
    scenario = SCENARIO_DIR / base
    if in_file:
        raw = tomllib.loads(scenario.read_text())
        # Each override goes into its section (a key given twice is a TOML error: also a case).
        doc = scenario.read_text()
        for k, v in overrides:
            sec, _, name = k.partition(".")
            if name and sec in raw:
                doc = doc.replace(f"[{sec}]\n", f"[{sec}]\n{name} = {toml_literal(v)}\n", 1)
            elif name:
                doc += f"\n[{sec}]\n{name} = {toml_literal(v)}\n"
            else:
                doc = f"{sec} = {toml_literal(v)}\n" + doc
        path = tmp / "case.toml"
        path.write_text(doc)
    else:
        path = scenario
        sets += [f"{k}={toml_literal(v)}" for k, v in overrides]
    sets += raw_sets
    argv = ["run", str(path), "--json", *flags]
    for s in sets:
        argv += ["--set", s]
    here = os.getcwd()
    os.chdir(tmp)  # MuJoCo writes its warnings (C level, not sys.stderr) to ./MUJOCO_LOG.TXT
    try:
        rc, out, err = _run(argv)
    finally:
        os.chdir(here)
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err
    warned = tmp / "MUJOCO_LOG.TXT"
    assert rc != 0 or not warned.exists(), f"exit 0 after MuJoCo warned: {warned.read_text()}"
    if rc == 0:
        doc = _finite_json(out)
        for t in doc["trials"]:
            peak = t["peak_force_N"]
            assert peak is None or 0.0 < peak < 1e4, t
            assert (peak is None) == (t["contact_time_s"] is None), t
        TALLY["exit 0, finite results"] += 1
        return "ok"
    assert rc in (1, 2), (rc, err)
    assert len(lines) == 1 and lines[0].startswith("paci-mujoco: "), err
    assert "paci-mujoco: paci-mujoco" not in lines[0]
    if rc == 1:
        assert "diverged" in lines[0] or "raised" in lines[0], lines[0]
        TALLY["exit 1, one line (diverged)"] += 1
    else:
        TALLY["exit 2, one line"] += 1
        key = re.search(r"'([A-Za-z_]+(\.[A-Za-z_0-9]+)+)'|(--[a-z]+)|(\[[a-z]+\])|(not valid TOML)"
                        r"|(unknown key)|(unrecognized)|(--set)", lines[0])
        REASONS[(key.group(0) if key else lines[0][:60]).strip("'")] += 1
    return "refused"


@pytest.fixture(autouse=True)
def _limits(monkeypatch):
    # Whatever validation lets through must be short here: 0.3 s of 10 kHz rows and more is
    # refused as too large (the limit is the one `validate` states, lowered).
    monkeypatch.setenv("PACI_MUJOCO_MAX_RUN_BYTES", str(2_000_000))


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=cases())
def test_any_input_is_a_finite_result_or_one_line(case, tmp_path_factory):
    check_case(case, tmp_path_factory.mktemp("case"))


@pytest.mark.fuzz
@pytest.mark.skipif(CAMPAIGN <= 0, reason="the large campaign: set PACI_FUZZ_EXAMPLES=600")
@settings(max_examples=max(CAMPAIGN, 1), deadline=None,
          suppress_health_check=list(HealthCheck))
@given(case=cases())
def test_campaign(case, tmp_path_factory):
    TALLY["cases"] += 1
    try:
        check_case(case, tmp_path_factory.mktemp("case"))
    except TimeoutError:
        TALLY["hangs"] += 1
        raise
    except AssertionError:
        TALLY["tracebacks or nonsense"] += 1
        raise
    finally:
        if REPORT:
            Path(REPORT).write_text(json.dumps({**TALLY, "refusals by key": dict(
                REASONS.most_common())}, indent=2))


@pytest.mark.fuzz
@pytest.mark.skipif(CAMPAIGN <= 0, reason="the large campaign: set PACI_FUZZ_EXAMPLES=600")
def test_campaign_bit_flips(tmp_path):
    """Damaged logs: single bit flips at random places of a good log, each read by `inspect`."""
    import random

    from paci_mujoco.record.mcap_log import read_mcap

    log = tmp_path / "good.mcap"
    rc, _, err = _run(["run", str(SCENARIO_DIR / BASES[0]), "--trials", "1", "--set",
                       "scenario.duration_s=0.3", "--mcap", str(log)])
    assert rc == 0, err
    good = read_mcap(log)
    data = log.read_bytes()
    rng = random.Random(11)
    flips = Counter()
    for _ in range(max(CAMPAIGN // 3, 1)):
        d = bytearray(data)
        d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
        bad = tmp_path / "flip.mcap"
        bad.write_bytes(bytes(d))
        rc, out, err = _run(["inspect", str(bad), "--json"])
        assert "Traceback" not in err
        if rc == 0:  # read as good: only if the data decoded are exactly the recorded ones
            r = read_mcap(bad)
            same = all((r.meas[k] == good.meas[k]).all() for k in good.meas)
            flips["exit 0, data identical" if same else "exit 0, data CHANGED"] += 1
            assert same
        else:
            assert rc == 2 and len(err.strip().splitlines()) == 1, err
            flips["exit 2, one line"] += 1
    TALLY["bit flips"] = dict(flips)
    if REPORT:
        Path(REPORT).write_text(json.dumps({**TALLY, "refusals by key": dict(
            REASONS.most_common())}, indent=2))


# -- the other five families (tests/fuzz_families.py) ------------------------------------------

import fuzz_families as ff  # noqa: E402

FAMILY_TALLY: dict[str, Counter] = {}
# (family, case function, cases in the suite, share of PACI_FUZZ_EXAMPLES in the campaign)
FAMILIES = [
    ("plug-ins", ff.plugin_case, 4, 0.4),
    ("env", ff.env_case, 3, 0.4),
    ("files read", ff.file_case, 6, 0.5),
    ("outputs: odd paths", ff.odd_path_case, 4, 0.3),
    ("outputs: full disk", ff.full_disk_case, 2, 0.1),
    ("outputs: full stdout", ff.full_stdout_case, 2, 0.05),
    ("outputs: folders holding other files", ff.owned_folder_case, 2, 0.1),
    ("outputs: signals", ff.signal_case, 0, 0.025),
    ("outputs: concurrent writers", ff.concurrent_case, 0, 0.005),
    ("CLI flags", ff.flag_case, 6, 0.5),
    ("environment variables", ff.env_var_case, 4, 0.2),
]


def _write_report():
    if REPORT:
        doc = {"scenario files": {**TALLY, "refusals by key": dict(REASONS.most_common())},
               **{k: dict(v) for k, v in FAMILY_TALLY.items()}}
        Path(REPORT).write_text(json.dumps(doc, indent=2))


@pytest.fixture(scope="module")
def good_log(tmp_path_factory):
    log = tmp_path_factory.mktemp("good") / "good.mcap"
    rc, _, err = _run(["run", str(SCENARIO_DIR / BASES[0]), "--trials", "1", "--set",
                       "scenario.duration_s=0.3", "--mcap", str(log)])
    assert rc == 0, err
    return log


def _family(name, fn, n, tmp_path_factory, good_log, seed0):
    tally = FAMILY_TALLY.setdefault(name, Counter())
    found = []
    needs_log = fn in (ff.file_case, ff.flag_case, ff.env_var_case)
    for i in range(n):
        tally["cases"] += 1
        tmp = tmp_path_factory.mktemp("c")
        args = (seed0 + i, tmp, good_log) if needs_log else (seed0 + i, tmp)
        try:
            ff.run_case(tally, fn, *args)
        except ff.Anomaly as e:
            found.append(str(e)[:400])
    _write_report()
    assert not found, f"{len(found)} anomalies in {name}, e.g.: " + " | ".join(found[:3])


@pytest.mark.parametrize("name,fn,n", [(f[0], f[1], f[2]) for f in FAMILIES if f[2]],
                         ids=[f[0] for f in FAMILIES if f[2]])
def test_family_small(name, fn, n, tmp_path_factory, good_log, monkeypatch):
    monkeypatch.setenv("PACI_MUJOCO_MAX_RUN_BYTES", str(2_000_000))
    _family(name, fn, n, tmp_path_factory, good_log, seed0=1000)


@pytest.mark.fuzz
@pytest.mark.skipif(CAMPAIGN <= 0, reason="the large campaign: set PACI_FUZZ_EXAMPLES=600")
@pytest.mark.parametrize("name,fn,share", [(f[0], f[1], f[3]) for f in FAMILIES],
                         ids=[f[0] for f in FAMILIES])
def test_campaign_family(name, fn, share, tmp_path_factory, good_log, monkeypatch):
    monkeypatch.setenv("PACI_MUJOCO_MAX_RUN_BYTES", str(2_000_000))
    _family(name, fn, max(round(CAMPAIGN * share), 2), tmp_path_factory, good_log, seed0=0)
