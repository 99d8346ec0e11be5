"""Where the model and the scenario files are: the repository's top-level `models/` and
`scenarios/` in a source checkout, their copies inside the package in an installed wheel."""

from __future__ import annotations

import importlib
from pathlib import Path

_TOP = Path(__file__).resolve().parent.parent


def _locate(top: str, package: str) -> Path:
    source = _TOP / top
    if source.is_dir():
        return source
    return Path(next(iter(importlib.import_module(package).__path__)))  # a namespace package


MODELS_DIR = _locate("models", "paci_mujoco._models")
SCENARIO_DIR = _locate("scenarios", "paci_mujoco._scenarios")


_ABBREVIATIONS = {"sec", "fig", "figs", "eq", "eqs", "e.g", "i.e", "cf", "al", "vs", "no", "ref"}


def _description(path: Path) -> str:
    """A scenario file's one-line description: `scenario.description`, else its first comment
    line."""
    import tomllib

    text = path.read_text()
    try:
        desc = tomllib.loads(text).get("scenario", {}).get("description")
    except tomllib.TOMLDecodeError:
        desc = None
    if isinstance(desc, str) and desc.strip():
        return " ".join(desc.split())
    words: list[str] = []
    for line in text.splitlines():
        line = line.strip()
        if not line.startswith("#"):
            break
        words += line.lstrip("#").split()
    for i, w in enumerate(words):  # up to the first full stop that ends a sentence
        if w.endswith(".") and w.strip("(.").lower() not in _ABBREVIATIONS:
            words = words[:i + 1]
            break
    return " ".join(words)


def list_scenarios() -> dict[str, str]:
    """The shipped scenarios (sweeps and tunes excluded): name -> one-line description."""
    return {p.stem: _description(p) for p in sorted(SCENARIO_DIR.glob("*.toml"))}


def find_scenario(ref: str | Path) -> Path:
    """A scenario file from a path, or from the name of a shipped scenario (with or without
    `.toml`, e.g. "table3_position_mode"). An existing path always wins; a name that is
    neither is returned unchanged, for the loader to report."""
    p = Path(ref)
    if p.exists():
        return p
    text = str(ref)
    if "/" in text or "\\" in text:
        return p
    name = text[:-5] if text.endswith(".toml") else text
    shipped = SCENARIO_DIR / f"{name}.toml"
    return shipped if shipped.is_file() else p
