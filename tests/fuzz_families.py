"""The bad-input campaign's families beyond scenario files (tests/test_fuzz_inputs.py runs them):
plug-ins, the env, files read, outputs, CLI flags and the environment variables. Each case is
generated from a seed (random.Random), run, and classified:

- an expected outcome: "exit 0" (finite results), "exit 1, one line", "exit 2, one line", or
  for the env "refused (TypeError: ...)" (an exception of a documented type, with a message);
- an anomaly: "traceback" (a traceback, an exit status outside 0/1/2/128+N, more than one line,
  an undocumented exception type), "nonsense" (a non-finite or out-of-space result, exit 0
  with an error), "hang" (past the alarm), "memory blow-up" (the process's peak RSS grows past
  MEMORY_LIMIT_BYTES in one case), "data loss" (a file that was there before changed or went
  away without the command having written it), "security" (code a scenario named was called
  although it is not a plug-in class).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import random
import resource
import signal
import struct
import subprocess
import sys
import textwrap
import zlib
from collections import Counter
from pathlib import Path

from paci_mujoco.cli import main as cli

ANOMALIES = ("traceback", "nonsense", "hang", "memory blow-up", "data loss", "security")
CASE_TIMEOUT_S = 60
MEMORY_LIMIT_BYTES = 1_500_000_000  # growth of the peak RSS in one case
SCRIPT = str(Path(sys.executable).parent / "paci-mujoco")
SHORT = ["--set", "scenario.duration_s=0.03"]


class Anomaly(Exception):
    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


def _maxrss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


@contextlib.contextmanager
def alarm(seconds: int = CASE_TIMEOUT_S):
    def hang(signum, frame):
        raise TimeoutError(f"case took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, hang)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def run_case(family_tally: Counter, fn, *args) -> str:
    """One case: its outcome counted; an anomaly counted under its kind and raised again."""
    before = _maxrss()
    try:
        with alarm():
            outcome = fn(*args)
    except TimeoutError as e:
        family_tally["hang"] += 1
        raise Anomaly("hang", str(e)) from None
    except MemoryError as e:
        family_tally["memory blow-up"] += 1
        raise Anomaly("memory blow-up", str(e)) from None
    except Anomaly as e:
        family_tally[e.kind] += 1
        raise
    if _maxrss() - before > MEMORY_LIMIT_BYTES:
        family_tally["memory blow-up"] += 1
        raise Anomaly("memory blow-up", f"peak RSS grew by {_maxrss() - before} bytes")
    family_tally[outcome] += 1
    return outcome


def cli_outcome(argv, *, cwd: Path, json_out: bool = False, stdout=None) -> str:
    """The command line in this process; the outcome, or an Anomaly."""
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(stdout or out), contextlib.redirect_stderr(err):
            rc = cli.main([str(a) for a in argv])
    except SystemExit as e:
        raise Anomaly("traceback", f"SystemExit({e.code}) out of main: {argv}") from None
    except BaseException as e:  # noqa: BLE001 - every escape is the anomaly counted
        if isinstance(e, TimeoutError | MemoryError):
            raise
        raise Anomaly("traceback", f"{type(e).__name__}: {e} out of main: {argv}") from None
    finally:
        os.chdir(here)
    text = err.getvalue()
    lines = text.strip().splitlines()
    if "Traceback" in text:
        raise Anomaly("traceback", text[-800:])
    if rc == 0:
        if json_out:
            try:
                json.loads(out.getvalue(), parse_constant=lambda c: (_ for _ in ()).throw(
                    ValueError(c)))
            except ValueError as e:
                raise Anomaly("nonsense", f"exit 0 with JSON {out.getvalue()[:200]!r}: {e}") \
                    from None
        return "exit 0"
    if rc not in (1, 2):
        raise Anomaly("traceback", f"exit {rc}: {text[-400:]}")
    if len(lines) != 1 or not lines[0].startswith("paci-mujoco: "):
        raise Anomaly("traceback", f"exit {rc} with {len(lines)} lines: {text[-600:]}")
    if "paci-mujoco: paci-mujoco" in lines[0]:
        raise Anomaly("traceback", f"doubled prefix: {lines[0]}")
    return f"exit {rc}, one line"


def _files(folder: Path) -> dict[str, str]:
    out = {}
    for p in folder.rglob("*"):
        if p.is_file() and not p.is_symlink():
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def check_kept(before: dict, after: dict, written: set[str]) -> None:
    for name, digest in before.items():
        if name in written:
            continue
        if after.get(name) != digest:
            raise Anomaly("data loss", f"{name} {'changed' if name in after else 'is gone'}")


# -- plug-ins ----------------------------------------------------------------------------------

EXCS = ["ValueError('bad')", "SystemExit(0)", "SystemExit(3)", "KeyboardInterrupt()",
        "GeneratorExit()", "RecursionError()", "ZeroDivisionError()", "BaseException('b')",
        "StopIteration()", "ArithmeticError()", "AssertionError()", "OverflowError()"]
SPECS = ["", ":", "a:", ":b", "os:system", "subprocess:run", "subprocess:Popen", "builtins:eval",
         "builtins:exec", "builtins:print", "math:pi", "sys:exit", "os:_exit", "shutil:rmtree",
         "paci_mujoco:Command", "nonexistent_xyz", "x.y.z:C", "a b:C", "os.path:join",
         "n" * 300 + ":C", "builtins:object", "builtins:type", "collections:OrderedDict",
         "pathlib:Path", "threading:Thread", "paci_mujoco.control.base:Command", 7, True, []]
RETURNS = ["Command(DriverMode.FORCE, 0.0)", "Command(DriverMode.FORCE, float('nan'))",
           "Command(DriverMode.FORCE, float('inf'))", "Command(DriverMode.POSITION, 1e300)",
           "None", "1.5", "'force'", "(DriverMode.FORCE, 0.0)", "Command('FORCE', 0.0)",
           "Command(DriverMode.VELOCITY, 5e-324)", "Command(DriverMode.FORCE, True)"]
N_PARTS = ["0", "1", "-1", "1.5", "True", "None", "'0'", "10**6"]
SIGNALS = ["{}", "None", "[]", "{'part0_x_m': 0.0}", "{'x': float('nan')}", "7"]
VF_RETURNS = ["0.0", "float('nan')", "None", "'a'", "1e300", "-0.0", "5e-324", "[1.0]", "True"]


def _controller_module(rng: random.Random) -> str:
    top = f"raise {rng.choice(EXCS)}\n" if rng.random() < 0.15 else ""
    methods = [m for m in ("reset", "step", "signals") if rng.random() < 0.9]
    body = [f"    n_parts = {rng.choice(N_PARTS)}"]
    if rng.random() < 0.2:
        body.append(f"    def __init__(self):\n        raise {rng.choice(EXCS)}")
    for m in methods:
        if m == "reset":
            act = f"raise {rng.choice(EXCS)}" if rng.random() < 0.15 else "pass"
            body.append(f"    def reset(self, x0_m, v0_m_s):\n        {act}")
        elif m == "step":
            if rng.random() < 0.3:
                act = (f"if obs.t_s > {rng.choice([0.0, 0.005, 0.02])}:\n"
                       f"            raise {rng.choice(EXCS)}\n        return "
                       "Command(DriverMode.FORCE, 0.0)")
            else:
                act = f"return {rng.choice(RETURNS)}"
            body.append(f"    def step(self, obs, dt_s):\n        {act}")
        else:
            body.append(f"    def signals(self):\n        return {rng.choice(SIGNALS)}")
    return ("from paci_mujoco import Command, DriverMode\n" + top + "class C:\n"
            + "\n".join(body) + "\n")


def _vf_module(rng: random.Random) -> str:
    top = f"raise {rng.choice(EXCS)}\n" if rng.random() < 0.1 else ""
    upd = (f"raise {rng.choice(EXCS)}" if rng.random() < 0.25
           else f"return {rng.choice(VF_RETURNS)}")
    attr = "    xi_dot_over_xi_1_s = float('nan')\n" if rng.random() < 0.85 else ""
    return (top + "class L:\n" + attr + "    def __init__(self, gain_N=1.0, dt_s=None):\n"
            "        self.g = gain_N\n    def reset(self):\n        pass\n"
            f"    def update(self, xi_V):\n        {upd}\n")


PACIC = textwrap.dedent("""
    type = "pacic"
    gp = 0.8
    M_a = 1.0
    omega_a = 5.0
    zeta_a = 1.0
    m = 0.5
    omega_i = 15.0
    zeta_i = 1.0
    form = "mi_equals_m"
    """)


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def plugin_case(seed: int, tmp: Path) -> str:
    rng = random.Random(seed)
    mod = f"fuzzplug_{seed}"
    kind = rng.choice(["controller", "controller", "virtual force", "spec"])
    marker = tmp / "CALLED"
    if kind == "controller":
        (tmp / f"{mod}.py").write_text(_controller_module(rng))
        controller = f'type = "python"\nclass = "{mod}:C"\n'
    elif kind == "virtual force":
        (tmp / f"{mod}.py").write_text(_vf_module(rng))
        controller = PACIC + f'virtual_force = {{ class = "{mod}:L", gain_N = ' \
            f'{rng.choice([1.0, -1.0, 0.0, 1e300])} }}\n'
    else:
        spec = rng.choice(SPECS)
        extra = rng.choice([f'args = ["touch", "{marker}"]', f'command = "touch {marker}"',
                            f'path = "{marker}"', f'source = "open({str(marker)!r}, \'w\')"',
                            ""])
        controller = f'type = "python"\nclass = {_toml(spec)}\n{extra}\n'
        if rng.random() < 0.3:
            controller = PACIC + f"virtual_force = {{ class = {_toml(spec)} }}\n"
    path = tmp / "s.toml"
    path.write_text(textwrap.dedent("""
        [scenario]
        situation = "c"
        duration_s = 0.03
        seed = 7
        [obstacle]
        start_gap_m = 0.03
        [controller]
        """) + controller)
    argv = ["run", path, "--trials", "1", "--json"]
    if rng.random() < 0.1:
        argv.insert(0, "--no-plugins")
    if rng.random() < 0.3:
        argv += ["--mcap", tmp / "r.mcap"]
    outcome = cli_outcome(argv, cwd=tmp, json_out=True)
    if marker.exists():
        raise Anomaly("security", f"the scenario's command ran: {controller!r}")
    if "--no-plugins" in argv and outcome == "exit 0":
        raise Anomaly("security", "--no-plugins ran a plug-in")
    return outcome


# -- the env (gymnasium.make, reset, step) -----------------------------------------------------

ENV_OK_ERRORS = ("UserError", "ValueError", "TypeError", "RuntimeError", "PluginError", "Error",
                 "DependencyNotInstalled", "InvalidAction", "ResetNeeded", "NameNotFound",
                 "Diverged", "OSError", "FileNotFoundError", "IsADirectoryError")
# Env defects the campaign once found (env.step([]) an IndexError; scenario=5 and
# overrides={1: 2} AttributeErrors; reward_weights=(nan, 1) accepted) are fixed; a message
# pattern listed here would be counted apart as a known defect, by name, never hidden.
KNOWN_ENV_DEFECTS: dict[str, str] = {}
BAD_NUMBERS = [float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 5e-324, -0.0, 0.0,
               1.0, -1.0, 2**70, -(2**70), True, "1", None, [], [1.0, 2.0], [[1.0]], {}]


def _raised_in_gymnasium_make(e: BaseException) -> bool:
    """Whether `e` came from gymnasium's own registration code, not from the env."""
    import traceback

    frames = traceback.extract_tb(e.__traceback__)
    return bool(frames) and frames[-1].filename.replace("\\", "/").endswith(
        "gymnasium/envs/registration.py")


def env_case(seed: int, tmp: Path) -> str:
    import gymnasium as gym
    import numpy as np

    import paci_mujoco.env  # noqa: F401 (registers the id)

    rng = random.Random(seed)
    kwargs = {}
    overrides = {"scenario.duration_s": rng.choice([0.005, 0.01, 0.02])}
    if rng.random() < 0.5:
        from test_fuzz_inputs import KEYS

        for _ in range(rng.randint(1, 3)):
            overrides[rng.choice(KEYS)] = rng.choice(BAD_NUMBERS + ["white", "x", ""])
    if rng.random() < 0.1:
        overrides = rng.choice([None, [], "x", {1: 2}, {"scenario.duration_s": float("nan")}])
    kwargs["overrides"] = overrides
    if rng.random() < 0.2:
        kwargs["scenario"] = rng.choice(["nonexistent", 5, None, "", "../../etc/passwd",
                                         "table4_pacic", "fig9_trajectory", "n" * 300,
                                         str(tmp), "/dev/null"])
    if rng.random() < 0.3:
        kwargs["reward_weights"] = rng.choice([(1, 10), (-1, 1), (float("nan"), 1), "ab", (1,),
                                               (1, 2, 3), None, (1e308, 1e308), (5e-324, 0)])
    if rng.random() < 0.3:
        kwargs["action_limit_N"] = rng.choice(BAD_NUMBERS)
    if rng.random() < 0.1:
        kwargs["render_mode"] = rng.choice(["human", "rgb_array", 3, None])
    if rng.random() < 0.3:  # the residual action and its options
        kwargs["action"] = rng.choice(["residual", "force", "gain", 1, None])
        kwargs["normalize"] = rng.choice([True, False, "yes", 1])
        kwargs["fp_limit_N"] = rng.choice(BAD_NUMBERS + [None, 20.0, "20"])
        kwargs["residual_limit_N"] = rng.choice(BAD_NUMBERS + [10.0])
    if rng.random() < 0.2:
        kwargs["retreat_free_m"] = rng.choice(BAD_NUMBERS + [0.1, 0.3, 0.31])
    if rng.random() < 0.2:
        kwargs["episodes"] = rng.choice(["varied", "fixed", "random", 0])
    env = None

    def refused(e: BaseException) -> str:
        name = type(e).__name__
        text = f"{name}: {e}"
        for pattern, what in KNOWN_ENV_DEFECTS.items():
            if pattern in text:
                return f"known defect (issue 19): {what}"
        if _raised_in_gymnasium_make(e) and not isinstance(kwargs.get("render_mode", ""), str):
            # gymnasium.make itself calls render_mode.endswith before our constructor runs;
            # the env built directly refuses it with a UserError (tests/test_env.py)
            return "refused by gymnasium.make (its own error for a render_mode that is no text)"
        if name not in ENV_OK_ERRORS or not str(e).strip():
            raise Anomaly("traceback", f"{text} from {kwargs}") from None
        return f"refused ({name})"

    try:
        try:
            env = gym.make("paci_mujoco/ImpactReduction-v0", **kwargs)
        except Exception as e:  # noqa: BLE001
            return refused(e)
        try:
            obs, info = env.reset(seed=rng.choice([None, 0, 1, 2**31, -1, 2**70, 1.5, "a"]))
        except Exception as e:  # noqa: BLE001
            return refused(e)
        for _ in range(rng.randint(1, 40)):
            a = rng.choice(BAD_NUMBERS + [rng.uniform(-2000, 2000)] * 6)
            if isinstance(a, float | int) and not isinstance(a, bool) and rng.random() < 0.8:
                a = np.array([a], dtype=np.float64) if abs(float(a)) < 1e300 else a
            try:
                obs, reward, term, trunc, info = env.step(a)
            except Exception as e:  # noqa: BLE001
                return refused(e)
            o = np.asarray(obs, dtype=np.float64)
            if o.shape != (5,) or not np.all(np.isfinite(o)) or not math.isfinite(reward):
                raise Anomaly("nonsense", f"obs {obs}, reward {reward} after action {a!r} "
                                          f"({kwargs})")
            if term or trunc:
                break
        return "episode ran (finite)"
    finally:
        if env is not None:
            with contextlib.suppress(Exception):
                env.close()


# -- files read --------------------------------------------------------------------------------

MAGIC = b"\x89MCAP0\r\n"


def _record(opcode: int, body: bytes, length: int | None = None) -> bytes:
    return bytes([opcode]) + struct.pack("<Q", len(body) if length is None else length) + body


def _string(s: str) -> bytes:
    return struct.pack("<I", len(s)) + s.encode()


def crafted_mcap(rng: random.Random) -> bytes:
    import lz4.frame
    import zstandard

    n = rng.choice([0, 10, 1000, 10**6, 10**8])
    comp = rng.choice(["zstd", "lz4", "", "brotli", "z" * 40])
    raw = bytes(n) if n <= 10**6 or comp else b""
    data = (zstandard.ZstdCompressor().compress(raw) if comp == "zstd" else
            lz4.frame.compress(raw) if comp == "lz4" else raw)
    declared = rng.choice([n, 0, n + 1, max(n - 1, 0), 2**63, 2**64 - 1, 3 * 2**30])
    length = rng.choice([None] * 4 + [0, 5, 2**63, 2**64 - 1, 10**9])
    chunk = _record(0x06, struct.pack("<QQQI", 0, 0, declared, rng.choice([0, zlib.crc32(raw)]))
                    + _string(comp) + struct.pack("<Q", rng.choice([len(data), len(data) + 9,
                                                                    2**63])) + data, length)
    parts = [MAGIC, _record(0x01, _string("") + _string("fuzz")), chunk,
             _record(0x0F, struct.pack("<I", 0)), _record(0x02, struct.pack("<QQI", 0, 0, 0)),
             MAGIC]
    if rng.random() < 0.2:
        parts.insert(rng.randint(1, 4), bytes(rng.randrange(256) for _ in range(30)))
    return b"".join(parts)


def _random_text(rng: random.Random) -> bytes:
    kinds = [
        lambda: bytes(rng.randrange(256) for _ in range(rng.randint(0, 2000))),
        lambda: b"a = " + b"[" * rng.choice([10, 1000, 100000]),
        lambda: b"\xef\xbb\xbf[scenario]\nduration_s = 0.03\n",
        lambda: b"[scenario]\nname = \"" + b"x" * rng.choice([10, 10**6]) + b"\"\n",
        lambda: b"[scenario]\x00\n",
        lambda: b"[" * 3 + b"]" * 3,
        lambda: "[scenario]\nname = \"\u202e\ud800\"\n".encode("utf-8", "surrogatepass"),
        lambda: b"x = 1\n" * rng.choice([1, 10**5]),
        lambda: b"[rig]\nplant_mass_kg = 1e400\n",
        lambda: b"[scenario]\ncalibration = \"/dev/zero\"\n",
        lambda: b"[scenario]\nmodel = \"/dev/urandom\"\n",
        lambda: b"[sweep]\nscenario = \"../table3_position_mode.toml\"\n[axes]\n"
                b"\"controller.gp\" = [" + b"0.1, " * rng.choice([1, 10**5]) + b"]\n",
        lambda: b"[sweep]\nscenario = \"/dev/zero\"\n[axes]\n\"controller.gp\" = [0.1]\n",
        lambda: b"[sweep]\nscenario = \"../table3_position_mode.toml\"\n[random]\nn = "
                + str(rng.choice([10**12, -1, 0])).encode() + b"\n",
    ]
    return rng.choice(kinds)()


def file_case(seed: int, tmp: Path, good: Path) -> str:
    rng = random.Random(seed)
    kind = rng.choice(["flip", "truncate", "crafted", "crafted", "scenario", "calibration",
                       "sweep", "baseline"])
    target = tmp / "in.mcap"
    data = good.read_bytes()
    if kind == "flip":
        d = bytearray(data)
        for _ in range(rng.randint(1, 3)):
            d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
        target.write_bytes(bytes(d))
    elif kind in ("truncate", "baseline"):
        target.write_bytes(data[:rng.randrange(len(data))])
    elif kind == "crafted":
        target.write_bytes(crafted_mcap(rng))
    if kind in ("flip", "truncate", "crafted", "baseline"):
        argv = ["inspect", target, "--json"]
        if kind == "baseline":
            argv = ["inspect", good, "--baseline", target, "--json"]
        if rng.random() < 0.05:
            argv = ["view", target, "--save", tmp / "v.rrd"]
        outcome = cli_outcome(argv, cwd=tmp, json_out="--json" in argv)
        if outcome == "exit 0" and kind == "flip":
            from paci_mujoco.record.mcap_log import read_mcap

            a, b = read_mcap(good), read_mcap(target)
            if not all((a.meas[k] == b.meas[k]).all() for k in a.meas):
                raise Anomaly("nonsense", "a damaged log read as good with other data")
        return outcome
    text = tmp / "in.toml"
    text.write_bytes(_random_text(rng))
    if kind == "scenario":
        return cli_outcome(["run", text, "--trials", "1", *SHORT, "--json"], cwd=tmp,
                           json_out=True)
    if kind == "calibration":
        return cli_outcome(["run", "table4_pacic", "--trials", "1", *SHORT, "--calibration",
                            text], cwd=tmp)
    return cli_outcome(["sweep", text, "--dry-run"], cwd=tmp)


# -- outputs -----------------------------------------------------------------------------------


def _odd_path(rng: random.Random, tmp: Path) -> str:
    (tmp / "sub").mkdir(exist_ok=True)
    (tmp / "afile").write_text("the user's")
    for a, b in (("loop", "loop2"), ("loop2", "loop")):
        if not (tmp / a).is_symlink():
            (tmp / a).symlink_to(tmp / b)
    if not (tmp / "dangling").is_symlink():
        (tmp / "dangling").symlink_to(tmp / "nowhere")
    if not (tmp / "fifo").exists():
        os.mkfifo(tmp / "fifo")
    return rng.choice(["N" * 256 + ".mcap", "d/" * 2100 + "x", "loop", "loop/x.mcap",
                       "dangling", "sub", "afile/x.mcap", "fifo", "/dev/null", "/dev/full",
                       "nofolder/x.mcap", "", ".", "..", "/", "s.toml", "cal.toml",
                       "plugmod.py", "ok.mcap", "sub/ok.mcap", " ", "-", "x\nname.mcap",
                       "\u00e9.mcap", "a" * 255, "/proc/self/mem"])


def odd_path_case(seed: int, tmp: Path) -> str:
    rng = random.Random(seed)
    p = _odd_path(rng, tmp)
    (tmp / "s.toml").write_text((Path(__file__).parent.parent / "scenarios" /
                                 "table4_pacic.toml").read_text())
    (tmp / "plugmod.py").write_text("class C:\n    pass\n")
    (tmp / "cal.toml").write_bytes((Path(cli.__file__).parent.parent / "data" /
                                    "calibration.toml").read_bytes())
    cmd = rng.choice(["mcap", "rerun-save", "characterize", "reproduce", "residual-study",
                      "uncertainty", "tune", "sweep", "calibrate", "view"])
    argv = {"mcap": ["run", "s.toml", "--trials", "1", *SHORT, "--mcap", p],
            "rerun-save": ["run", "s.toml", "--trials", "1", *SHORT, "--rerun-save", p],
            "characterize": ["characterize", "--out", p],
            "reproduce": ["reproduce", "--quick", "--out", p, "--jobs", "0"],
            "residual-study": ["residual-study", "--out", p, "--trials", "0"],
            "uncertainty": ["uncertainty", "--out", p, "--members", "0"],
            "tune": ["tune", "nosuch.toml", "--out", p],
            "sweep": ["sweep", "nosuch.toml", "--out", p],
            "calibrate": ["calibrate", "--out", p, "--max-nfev", "0"],
            "view": ["view", "nosuch.mcap", "--save", p]}[cmd]
    if cmd == "mcap" and rng.random() < 0.3:
        argv += ["--calibration", "cal.toml"]
    before = _files(tmp)
    outcome = cli_outcome(argv, cwd=tmp)
    after = _files(tmp)
    written = {n for n in after if n not in before or n.endswith((".mcap", ".rrd", ".png"))}
    if outcome == "exit 0":
        written |= {p, str(Path(p))}
    check_kept(before, after, written if outcome == "exit 0" else set())
    return outcome


def full_disk_case(seed: int, tmp: Path) -> str:
    """A file size limit at a random size while a log is written (SIGXFSZ ignored by main)."""
    rng = random.Random(seed)
    old = tmp / "r.mcap"
    old.write_bytes(b"the previous log")
    limit = rng.choice([0, 1, 100, 4096, 20_000, 100_000, 300_000, 10**7])
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    argv = ["run", "table4_pacic", "--trials", str(rng.choice([1, 2])), *SHORT, "--mcap", old]
    if rng.random() < 0.3:
        argv = ["characterize", "--out", tmp / "c.png"]
    before = _files(tmp)
    lowered = os.environ.pop("PACI_MUJOCO_MAX_RUN_BYTES", None)  # characterize runs 1.2 s
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        outcome = cli_outcome(argv, cwd=tmp)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        if lowered is not None:
            os.environ["PACI_MUJOCO_MAX_RUN_BYTES"] = lowered
    after = _files(tmp)
    if outcome != "exit 0":
        check_kept(before, after, {n for n in after if ".incomplete" in n})
        if any(n.startswith(".") or "/." in n for n in after):
            raise Anomaly("data loss", f"a temporary file was left: {sorted(after)}")
    return outcome


def full_stdout_case(seed: int, tmp: Path) -> str:
    rng = random.Random(seed)
    argv = rng.choice([["scenarios"], ["scenarios", "--json"], ["--version"], ["run", "--help"],
                       ["design", "--omega-i", "30", "--zeta-i", "1", "--json"],
                       ["run", "table4_pacic", "--trials", "1", *SHORT, "--json"]])
    with open("/dev/full", "w") as full:
        outcome = cli_outcome(argv, cwd=tmp, stdout=full)
    if outcome == "exit 0":
        raise Anomaly("nonsense", f"exit 0 although nothing could be written: {argv}")
    return outcome


def owned_folder_case(seed: int, tmp: Path) -> str:
    """`--out DIR` holding other files: only the command's own files are replaced."""
    from paci_mujoco.outputs import MANIFEST, OwnedFolder

    rng = random.Random(seed)
    out = tmp / "out"
    out.mkdir(exist_ok=True)
    names = ["report.md", "results.json", "fig.png", "recordings/a.mcap", "recordings/b.mcap",
             "thesis.tex", "notes/x.txt", ".hidden", "report.md.bak"]
    user = {n for n in names if rng.random() < 0.4}
    for n in user:
        (out / n).parent.mkdir(parents=True, exist_ok=True)
        (out / n).write_text(f"user {n}")
    for _ in range(rng.randint(1, 3)):
        ours = {n for n in names[:5] if rng.random() < 0.6} - user
        interrupted = rng.random() < 0.2
        with contextlib.suppress(KeyboardInterrupt), OwnedFolder(out) as stage:
            for n in ours:
                (stage / n).parent.mkdir(parents=True, exist_ok=True)
                (stage / n).write_text(f"ours {n}")
            if interrupted:
                raise KeyboardInterrupt
        for n in user:
            if (out / n).read_text() != f"user {n}":
                raise Anomaly("data loss", f"{n} was replaced")
        if not interrupted:
            listed = json.loads((out / MANIFEST).read_text())["files"]
            if set(listed) != ours:
                raise Anomaly("nonsense", f"manifest {listed} != {sorted(ours)}")
    if [p for p in tmp.iterdir() if p.name.startswith(".out")]:
        raise Anomaly("data loss", "a staging folder was left")
    return "user files kept"


def signal_case(seed: int, tmp: Path) -> str:
    """A real process, a signal at a random moment (also while it imports), the old log kept."""
    import time

    rng = random.Random(seed)
    old = tmp / "r.mcap"
    old.write_bytes(b"the previous log")
    sig = rng.choice([signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
    p = subprocess.Popen([SCRIPT, "run", "table4_pacic", "--trials", "2", "--set",
                          "scenario.duration_s=0.3", "--mcap", str(old)], cwd=tmp,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while p.poll() is None:  # the entry point's handlers: from then on, 128 + N
        status = Path(f"/proc/{p.pid}/status").read_text()
        caught = int(next(ln for ln in status.splitlines()
                          if ln.startswith("SigCgt:")).split()[1], 16)
        if caught >> (signal.SIGTERM - 1) & 1 or time.monotonic() - t0 > 30:
            break
        time.sleep(0.002)
    time.sleep(rng.choice([0.0, 0.01, 0.1, 0.3, 0.6, 1.0, 1.5, 2.5]))
    with contextlib.suppress(ProcessLookupError):
        p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    lines = err.strip().splitlines()
    if "Traceback" in err or (p.returncode not in (0, 128 + sig)) or (
            p.returncode != 0 and len(lines) != 1):
        raise Anomaly("traceback", f"exit {p.returncode}: {err[-500:]}")
    if p.returncode != 0 and old.read_bytes() != b"the previous log":
        raise Anomaly("data loss", "the previous log was replaced by an interrupted run")
    if [q for q in tmp.iterdir() if q.name.startswith(".")]:
        raise Anomaly("data loss", "a temporary file was left")
    return "exit 0" if p.returncode == 0 else f"exit {128 + sig}, one line"


def concurrent_case(seed: int, tmp: Path) -> str:
    """Two processes writing the same log at once: the file is one whole log, never a mix."""
    from paci_mujoco.record.mcap_log import read_mcap

    rng = random.Random(seed)
    target = tmp / "same.mcap"
    procs = [subprocess.Popen([SCRIPT, "run", "table4_pacic", "--trials", "1", "--seed",
                               str(rng.randrange(1000) + k), "--set", "scenario.duration_s=0.2",
                               "--mcap", str(target)], cwd=tmp, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for k in range(2)]
    errs = [p.communicate(timeout=300)[1] for p in procs]
    for p, err in zip(procs, errs, strict=True):
        if p.returncode != 0 or "Traceback" in err:
            raise Anomaly("traceback", f"exit {p.returncode}: {err[-400:]}")
    read_mcap(target)  # whole: every CRC checked
    if [q for q in tmp.iterdir() if q.name.startswith(".")]:
        raise Anomaly("data loss", "a temporary file was left")
    return "one whole log"


# -- CLI flags ---------------------------------------------------------------------------------

LONG = {"reproduce", "calibrate", "residual-study", "uncertainty", "tune", "bench", "sweep",
        "characterize", "view"}
FLAG_VALUES = ["0", "-0", "-0.0", "1", "-1", "2", "5e-324", "1e308", "1e309", "nan", "inf",
               "-inf", "1.5", "abc", "", "9" * 30, "2", "8", "0x10", "1_000", " 3", "30", "0.5",
               "--", "-5", "100000", "4096", "1024", "1025", "0.999", "1e-7"]


def _actions(parser):
    import argparse

    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def flag_case(seed: int, tmp: Path, good: Path) -> str:
    rng = random.Random(seed)
    parser = cli.build_parser()
    choices = _actions(parser)
    cmd = rng.choice(sorted(choices))
    argv = [cmd]
    positional = {"run": "table4_pacic", "inspect": str(good), "view": str(good),
                  "sweep": str(Path(__file__).parent.parent / "scenarios" / "sweeps" /
                               "gp_color.toml"),
                  "tune": str(Path(__file__).parent.parent / "scenarios" / "sweeps" /
                              "tune_paper.toml")}
    if cmd in positional and rng.random() < 0.95:
        argv.append(positional[cmd])
    opts = [a for a in choices[cmd]._actions if a.option_strings and a.dest != "help"]
    for a in rng.sample(opts, k=min(len(opts), rng.randint(0, 4))):
        flag = a.option_strings[-1]
        if a.nargs == 0:
            argv.append(flag)
        elif a.dest in ("mcap", "rerun_save", "out", "png", "save", "baseline", "calibration"):
            argv += [flag, rng.choice(["o.mcap", "o.rrd", "out_dir", "o.png", str(good), ""])]
        else:
            argv += [flag, rng.choice(FLAG_VALUES)]
    if cmd == "run":
        argv += ["--trials", "1", *SHORT]  # later flags win: short runs
        argv = [x for x in argv if x not in ("--rerun", "--rerun-connect", "--viewer")]
    if cmd in LONG:  # the flag boundary only: the command itself is not started
        return _boundary_only(argv, tmp)
    return cli_outcome(argv, cwd=tmp, json_out="--json" in argv)


# The environment variables the package reads, and the commands that read them.
ENV_VARS = {
    "PACI_MUJOCO_JIT": [["run", "table4_pacic", "--trials", "1", *SHORT]],
    "PACI_MUJOCO_NO_PLUGINS": [["run", "table4_pacic", "--trials", "1", *SHORT],
                               ["scenarios", "--json"]],
    "PACI_MUJOCO_MAX_RUN_BYTES": [["run", "table4_pacic", "--trials", "1", *SHORT]],
    "PACI_MUJOCO_MAX_READ_BYTES": [["inspect", "GOOD", "--json"]],
    "PACI_MUJOCO_CACHE_DIR": [["run", "table4_pacic", "--trials", "1", *SHORT]],
}


def _env_value(rng: random.Random, tmp: Path, good: Path) -> str:
    kind = rng.randrange(9)
    if kind == 0:
        return rng.choice(["", " ", "0", "1", "on", "off", "auto", "yes", "no", "true", "FALSE"])
    if kind == 1:
        return rng.choice(["-1", "0", "1", "1e3", "1e99", "nan", "inf", "-inf", "2**63",
                           "18446744073709551616", "0x10", "1_000", "3.5"])
    if kind == 2:
        return "".join(rng.choice("abc019 -_.:/\\é€\t") for _ in range(rng.randint(1, 12)))
    if kind == 3:
        return str(tmp / rng.choice(["new", "new/deeper", "with space", "é"]))
    if kind == 4:
        return rng.choice(["/proc/nope", "/dev/null", "/", str(good), "/nonexistent/x"])
    if kind == 5:
        return str(rng.randint(-10**6, 10**12))
    if kind == 6:
        return "x" * rng.randint(200, 5000)
    if kind == 7:
        return rng.choice(["\n", "1\n", " 1 ", "on\t"])
    return rng.choice(["sometimes", "maybe", "2", "-0", "none", "null"])


def env_var_case(seed: int, tmp: Path, good: Path) -> str:
    """An environment variable the package reads, set to a random value, around a command that
    reads it: the command runs, or refuses with one line."""
    rng = random.Random(seed)
    name = rng.choice(sorted(ENV_VARS))
    value = _env_value(rng, tmp, good)
    argv = [str(good) if a == "GOOD" else a for a in rng.choice(ENV_VARS[name])]
    before = os.environ.get(name)
    os.environ[name] = value
    try:
        return cli_outcome(argv, cwd=tmp, json_out="--json" in argv)
    finally:
        if before is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = before


def _boundary_only(argv, tmp: Path) -> str:
    """Parse and check `argv` as main does, then stop where the command would start."""
    real = cli.build_parser

    def stubbed():
        p = real()
        for r in _actions(p).values():
            if r.get_default("func") is not None:
                r.set_defaults(func=lambda a: 0)
        return p

    cli.build_parser = stubbed
    try:
        return cli_outcome(argv, cwd=tmp)
    finally:
        cli.build_parser = real


# -- the report into docs/validation.md --------------------------------------------------------

BEGIN = "<!-- campaign counts: generated by `python tests/fuzz_families.py fuzz.json` -->"
END = "<!-- end of the campaign counts -->"


def campaign_markdown(report: dict) -> str:
    rows = ["| family | cases | exit 0 / ran | exit 1, one line | exit 2, one line / refused | "
            "other expected | tracebacks | nonsense | hangs | memory blow-ups | data loss | "
            "security |", "|---" * 12 + "|"]
    total = Counter()
    for family, t in report.items():
        t = dict(t)
        if family == "scenario files":
            cases = t.get("cases", 0)
            ok = t.get("exit 0, finite results", 0)
            one = t.get("exit 1, one line (diverged)", 0)
            two = t.get("exit 2, one line", 0)
            flips = t.get("bit flips", {})
            other = ""
            anomalies = {"traceback": t.get("tracebacks or nonsense", 0),
                         "hang": t.get("hangs", 0)}
            if flips:
                family = "scenario files (and bit flips in a log)"
                cases += sum(flips.values())
                two += flips.get("exit 2, one line", 0)
                ok += flips.get("exit 0, data identical", 0)
                anomalies["nonsense"] = flips.get("exit 0, data CHANGED", 0)
        else:
            cases = t.get("cases", 0)
            ok = sum(v for k, v in t.items() if k in ("exit 0", "episode ran (finite)"))
            one = t.get("exit 1, one line", 0)
            two = sum(v for k, v in t.items() if k == "exit 2, one line"
                      or k.startswith("refused"))
            known = sum(v for k, v in t.items() if k.startswith("known defect"))
            rest = {k: v for k, v in t.items() if k not in ANOMALIES and k != "cases"
                    and k not in ("exit 0", "episode ran (finite)", "exit 1, one line",
                                  "exit 2, one line") and not k.startswith(("refused",
                                                                            "known defect"))}
            other = ", ".join(f"{v} {k}" for k, v in sorted(rest.items()))
            if known:
                other = (other + "; " if other else "") + f"{known} known env defects (below)"
            anomalies = {k: t.get(k, 0) for k in ANOMALIES}
        total["cases"] += cases
        cells = [anomalies.get(k, 0) for k in ANOMALIES]
        for k, v in zip(ANOMALIES, cells, strict=True):
            total[k] += v
        rows.append(f"| {family} | {cases} | {ok} | {one} | {two} | {other} | "
                    + " | ".join(map(str, cells)) + " |")
    rows.append(f"| **all** | **{total['cases']}** | | | | | "
                + " | ".join(f"**{total[k]}**" for k in ANOMALIES) + " |")
    return "\n".join(rows)


def _update_doc(report_path: str) -> None:
    doc = Path(__file__).resolve().parent.parent / "docs" / "validation.md"
    text = doc.read_text()
    table = campaign_markdown(json.loads(Path(report_path).read_text()))
    block = f"{BEGIN}\n{table}\n{END}"
    if BEGIN in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text += "\n" + block + "\n"
    doc.write_text(text)
    print(table)


if __name__ == "__main__":
    _update_doc(sys.argv[1])
