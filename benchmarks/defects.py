"""Re-run every defect of the bad-input report (issue 11's "Why") and print what each does now,
as the Markdown table of docs/validation.md.

    python benchmarks/defects.py > /tmp/defects.md

Each row runs the command in a scratch folder (scenarios/ linked in) and shows its exit status
and its first line of output (stderr where it wrote there, else stdout)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
S = "scenarios/table4_pacic.toml"
T3 = "scenarios/table3_position_mode.toml"
RUN = f"paci-mujoco run {S} --trials 1"

ROWS: list[tuple[str, str]] = [
    ("NaN in controller.gp", f"{RUN} --set controller.gp=nan"),
    ("infinite controller.gp", f"{RUN} --set controller.gp=inf"),
    ("1e30 in controller.gp", f"{RUN} --set controller.gp=1e30"),
    ("NaN obstacle speed", f"{RUN} --set obstacle.speed_m_s=nan"),
    ("1e30 obstacle speed", f"{RUN} --set obstacle.speed_m_s=1e30"),
    ("1e30 start gap", f"{RUN} --set obstacle.start_gap_m=1e30"),
    ("infinite sensor noise", f"{RUN} --set sensor.noise_sd_V=inf"),
    ("NaN driver gain", f"{RUN} --set driver.velocity_kv_N_s_m=nan"),
    ("gp = -1 (a 96 N 'impact')", f"{RUN} --set controller.gp=-1"),
    ("diverged physics reported as a contact",
     f"{RUN} --set rig.timestep_s=0.0005 --set sensor.cutoff_hz=200 "
     "--set rig.contact_stiffness_N_m=1e8"),
    ("receding obstacle (0.222 N 'peak')", f"{RUN} --set obstacle.speed_m_s=0.3"),
    ("receding obstacle, --json", f"{RUN} --set obstacle.speed_m_s=0.3 --json"),
    ("no contact within the run (printed 0.000 N)",
     f"{RUN} --set scenario.duration_s=0.2"),
    ("--seed -1", f"{RUN} --seed -1"),
    ("--trials -1", f"paci-mujoco run {S} --trials -1"),
    ("--trials 0 (ran the file's 3 trials)", f"paci-mujoco run {S} --trials 0"),
    ("text in [scenario]", "printf 'scenario = \"x\"\\n' > text.toml && paci-mujoco run text.toml"),
    ("sensor.cutoff_hz at Nyquist", f"{RUN} --set sensor.cutoff_hz=5000"),
    ("sensor.cutoff_hz above Nyquist", f"{RUN} --set sensor.cutoff_hz=6000"),
    ("rig.timestep_s = 0", f"{RUN} --set rig.timestep_s=0"),
    ("NaN driver gains (4,500 warnings, IndexError)",
     f"{RUN} --set driver.position_kp_N_m=nan --set driver.position_kd_N_s_m=nan"),
    ("a binary scenario file", "head -c 4096 /dev/urandom > bin.toml && paci-mujoco run bin.toml"),
    ("a broken MJCF", "printf '<mujoco><worldbody><body></mujoco>' > broken.xml && "
     f"{RUN} --set scenario.model=\"$PWD/broken.xml\""),
    ("--mcap naming a folder (found after the run)", f"mkdir -p d && {RUN} --mcap d"),
    ("--mcap onto a device node", f"{RUN} --mcap /dev/null"),
    ("--mcap onto a FIFO", f"rm -f fifo && mkfifo fifo && {RUN} --mcap fifo"),
    ("control_rate_hz = 0.001 (5 GB, hung)", f"{RUN} --set scenario.control_rate_hz=0.001"),
    ("n_rays = 1e8 (7 GB)", f"{RUN} --set sensor.n_rays=100000000"),
    ("duration_s = 1e6", f"{RUN} --set scenario.duration_s=1e6"),
    ("duration_s = 3000 (in range, 7.7 GB of buffers)", f"{RUN} --set scenario.duration_s=3000"),
    ("trials = 1.5", f"paci-mujoco run {S} --set scenario.trials=1.5"),
    ("seed = 1.5", f"{RUN} --set scenario.seed=1.5"),
    ("duration_s = \"1\"", f"{RUN} --set 'scenario.duration_s=\"1\"'"),
    ("a bool as a number", f"{RUN} --set rig.plant_mass_kg=true"),
    ("a bool as a controller number", f"{RUN} --set controller.M_a=true"),
    ("text as a controller number", f"{RUN} --set 'controller.M_a=\"1\"'"),
    ("sweep --out onto a PNG (destroyed it)",
     "cp $ROOT/docs/example/fig9_force.png pic.png && paci-mujoco sweep "
     "scenarios/sweeps/gp_color.toml --out pic.png --png p.png; rc=$?; cmp -s pic.png "
     "$ROOT/docs/example/fig9_force.png && echo 'pic.png unchanged'; exit $rc"),
    ("calibrate into the package (rewrote it silently)",
     "paci-mujoco calibrate --out $ROOT/paci_mujoco/data/calibration.toml"),
    ("README sequence: run with 3 trials --mcap run.mcap, then inspect run.mcap",
     f"paci-mujoco run {S} --set scenario.duration_s=0.5 --mcap run.mcap | tail -1 && "
     "paci-mujoco inspect run_trial0.mcap | head -1"),
    ("README sequence as written now",
     f"paci-mujoco run {S} --set obstacle.speed_m_s=-0.4 --trials 1 --mcap run.mcap | tail -1 "
     "&& paci-mujoco inspect run.mcap | head -1"),
    ("inspect ... | head (a reader that leaves early)",
     "paci-mujoco inspect run.mcap | true; echo \"exit of inspect: ${PIPESTATUS[0]}\""),
    ("--json of a log without contact", "paci-mujoco run scenarios/table4_pacic.toml --trials 1 "
     "--set scenario.duration_s=0.2 --mcap nc.mcap > /dev/null && paci-mujoco inspect nc.mcap "
     "--json | grep -o '\"peak_force_N\": [a-z0-9.]*'"),
    ("40 single bit flips in a log (15 changed the data with exit 0, 3 ZstdError tracebacks)",
     "python $ROOT/benchmarks/defects.py --flips run.mcap 40"),
    ("doubled prefix (argparse errors)", "paci-mujoco run"),
    ("bare paci-mujoco", "paci-mujoco | head -1"),
    ("--viewer without a display", f"DISPLAY= WAYLAND_DISPLAY= {RUN} --viewer "
     "--set scenario.duration_s=0.2 2>&1 | head -1"),
    ("--viewer with an unreachable display (MuJoCo ended the process)",
     f"DISPLAY=:99 {RUN} --viewer --set scenario.duration_s=0.2"),
]


def first_line(p: subprocess.CompletedProcess) -> str:
    err = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
    out = [ln for ln in p.stdout.strip().splitlines() if ln.strip()]
    parts = err[:1] + out[:2]
    return " / ".join(parts) if parts else "(no output)"


def flips(path: str, n: int) -> None:
    """`n` single bit flips at random places of `path`, each read by `paci-mujoco inspect`."""
    import collections
    import random

    data = Path(path).read_bytes()
    rng = random.Random(1)
    seen: collections.Counter = collections.Counter()
    for _ in range(n):
        d = bytearray(data)
        d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
        Path("flip.mcap").write_bytes(bytes(d))
        p = subprocess.run(["paci-mujoco", "inspect", "flip.mcap", "--json"], capture_output=True,
                           text=True)
        lines = len(p.stderr.strip().splitlines())
        tb = "Traceback" in p.stderr
        seen[f"exit {p.returncode}" + (", traceback" if tb else f", {lines} line(s)")] += 1
    print(f"{n} flips: " + ", ".join(f"{v} {k}" for k, v in sorted(seen.items())))


def cell(text: str) -> str:
    text = text.replace("|", "\\|").replace(str(ROOT), "$ROOT")
    return text if len(text) < 330 else text[:330] + " ..."


def interrupted(tmp: Path, sig: int, delay_s: float) -> tuple[str, str]:
    (tmp / "run.mcap").write_bytes(b"previous complete log")
    cmd = f"{RUN} --set scenario.duration_s=60 --set obstacle.speed_m_s=0 --mcap run.mcap"
    p = subprocess.Popen(["bash", "-c", f"exec {cmd}"], cwd=tmp, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    time.sleep(delay_s)
    p.send_signal(sig)
    out, err = p.communicate()
    kept = (tmp / "run.mcap").read_bytes() == b"previous complete log"
    files = sorted(q.name for q in tmp.iterdir() if "run" in q.name or q.name.startswith("."))
    return (f"{cmd}, then {signal.Signals(sig).name} after {delay_s:g} s",
            f"exit {p.returncode}: {err.strip().splitlines()[-1] if err.strip() else ''}; the "
            f"previous run.mcap {'kept' if kept else 'REPLACED'}; files: {', '.join(files)}")


def main() -> None:
    env = dict(os.environ, ROOT=str(ROOT), MPLBACKEND="Agg",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    print("| defect | command | what it does now |")
    print("|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        (tmp / "scenarios").symlink_to(ROOT / "scenarios")
        for what, cmd in ROWS:
            p = subprocess.run(["bash", "-c", cmd], cwd=tmp, capture_output=True, text=True,
                               env=env, timeout=900)
            rc = p.returncode
            print(f"| {cell(what)} | `{cell(cmd)}` | exit {rc}: {cell(first_line(p))} |",
                  flush=True)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            sub = tmp / signal.Signals(sig).name
            sub.mkdir()
            (sub / "scenarios").symlink_to(ROOT / "scenarios")
            cmd, now = interrupted(sub, sig, 6.0)
            print(f"| interrupted run ({signal.Signals(sig).name}) | `{cell(cmd)}` | "
                  f"{cell(now)} |", flush=True)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--flips":
        flips(sys.argv[2], int(sys.argv[3]))
    else:
        sys.exit(main())
