"""The lock (constraints.txt) and pyproject agree, and the install from the lock works.

The fast test runs always: every dependency pyproject declares, extras included, is pinned in
constraints.txt at a version its range admits. The install test builds a fresh virtual
environment, installs a wheel of this tree from the lock with pip alone (as .ci/run does, but
not editable, so the wheel's packaged model and scenarios are used) and runs the installed
command. It needs the package index and about a minute or two, so it runs only when asked:

    PACI_TEST_FRESH_INSTALL=1 python -m pytest -q tests/test_lock.py
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "constraints.txt"


def _declared() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        reqs.extend(extra)
    return [Requirement(r) for r in reqs]


def _pins(env: dict[str, str]) -> dict[str, str]:
    """name -> pinned version for the environment `env` (markers evaluated)."""
    pins = {}
    for line in LOCK.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        req = Requirement(line)
        if req.marker is None or req.marker.evaluate(env):
            (spec,) = req.specifier
            assert spec.operator == "==", line
            pins[canonicalize_name(req.name)] = spec.version
    return pins


def test_the_lock_pins_every_declared_dependency_inside_its_range():
    env = default_environment()
    pins = _pins(env)
    stale = []
    for req in _declared():
        if req.marker is not None and not req.marker.evaluate(env):
            continue
        pinned = pins.get(canonicalize_name(req.name))
        if pinned is None or not req.specifier.contains(pinned, prereleases=True):
            stale.append(f"{req} (lock: {pinned or 'absent'})")
    assert not stale, "constraints.txt is stale, run scripts/lock.sh: " + "; ".join(stale)


@pytest.mark.slow
@pytest.mark.skipif(
    not os.environ.get("PACI_TEST_FRESH_INSTALL"),
    reason="installs from the package index; set PACI_TEST_FRESH_INSTALL=1 to run",
)
def test_fresh_venv_installs_the_lock_and_runs(tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / ("Scripts" if sys.platform == "win32" else "bin") / "python"

    def sh(*args: str, cwd: Path = tmp_path) -> str:
        done = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, f"{args}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        return done.stdout

    pip = (str(py), "-m", "pip", "--disable-pip-version-check")
    # Build from a copy, so that the build leaves nothing (build/, *.egg-info) in the tree.
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", ".tools", "build", "out", "*.egg-info", "__pycache__", ".pytest_cache"))
    sh(*pip, "install", "--quiet", "-c", str(LOCK), f"{src}[test]")
    sh(*pip, "check")
    # Every package installed is at the version the lock pins.
    frozen = {}
    for line in sh(*pip, "list", "--format=freeze", "--exclude", "pip").splitlines():
        name, _, version = line.partition("==")
        frozen[canonicalize_name(name)] = version
    pins = _pins(default_environment())  # the new venv runs this same Python
    off = {n: (v, pins[n]) for n, v in frozen.items() if n in pins and pins[n] != v}
    unpinned = sorted(n for n in frozen if n not in pins and n not in ("paci-mujoco", "setuptools"))
    assert not off, f"installed versions differ from the lock: {off}"
    assert not unpinned, f"installed but not in the lock: {unpinned}"
    # The installed command works from an unrelated folder, with the wheel's own scenarios.
    bin_dir = py.parent
    assert "paci-mujoco 0.1" in sh(str(bin_dir / "paci-mujoco"), "--version")
    scenario = sh(str(py), "-c", "from importlib.resources import files; "
                  "print(files('paci_mujoco._scenarios') / 'table3_position_mode.toml')").strip()
    assert str(ROOT) not in scenario and str(src) not in scenario, scenario
    out = sh(str(bin_dir / "paci-mujoco"), "run", scenario, "--trials", "1", "--json")
    assert '"peak_force_N"' in out
