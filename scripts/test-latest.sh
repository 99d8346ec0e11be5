#!/usr/bin/env bash
# Maintainer check: build a fresh virtual environment with the newest releases that pyproject
# allows (not the lock), install the project with every extra, and run the test suite.
#
#   scripts/test-latest.sh             newest allowed releases of everything
#   scripts/test-latest.sh --lowest    the declared floors instead (uv's lowest-direct
#                                      resolution: each direct dependency at its floor)
#   VENV=DIR scripts/test-latest.sh    where to build the venv (default: a new temporary folder,
#                                      removed at the end); PYTHON=python3.12 picks the Python
# Extra arguments after the mode go to pytest (e.g. -x, -k rerun).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/_uv.sh
resolution=highest
if [ "${1:-}" = "--lowest" ]; then resolution=lowest-direct; shift; fi
if [ -n "${VENV:-}" ]; then
    venv="$VENV"
else
    venv="$(mktemp -d)/venv"
    trap 'rm -rf "$(dirname "$venv")"' EXIT
fi
uv venv --quiet --python "${PYTHON:-python3}" "$venv"
extras=$(python3 -c 'import tomllib; print(",".join(tomllib.load(open("pyproject.toml", "rb"))["project"].get("optional-dependencies", {})))')
VIRTUAL_ENV="$venv" uv pip install --quiet --refresh --resolution "$resolution" -e ".[${extras}]"
echo "resolution $resolution in $venv:"
VIRTUAL_ENV="$venv" uv pip list 2>/dev/null | grep -E "^(mujoco|rerun-sdk|numpy|scipy|mcap|mcap-protobuf-support|foxglove-schemas-protobuf|protobuf|matplotlib|tqdm|ray|pytest|pydantic|gymnasium|hypothesis|threadpoolctl) " || true
"$venv/bin/python" -m pytest -q -p no:cacheprovider "$@"
