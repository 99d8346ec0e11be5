#!/usr/bin/env bash
# Regenerate constraints.txt, the lock that .ci/run installs from, from pyproject.toml.
#
#   scripts/lock.sh            keep every pin that pyproject still allows; pin what is new
#   scripts/lock.sh --upgrade  re-resolve everything to the newest releases pyproject allows
#
# The lock covers the dependencies and every optional extra, for Python 3.11 and later on every
# platform (uv's universal resolution), so pip can install any extra from it with `-c`.
# Run the suite after an --upgrade (scripts/test-latest.sh does that without the lock).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/_uv.sh
upgrade=()
case "${1:-}" in
    "") ;;
    --upgrade) upgrade=(--upgrade) ;;
    *) echo "usage: scripts/lock.sh [--upgrade]" >&2; exit 2 ;;
esac
uv pip compile pyproject.toml --all-extras --universal --python-version 3.11 \
    --no-emit-package paci-mujoco --custom-compile-command "scripts/lock.sh" \
    --quiet "${upgrade[@]}" -o constraints.txt
echo "wrote constraints.txt ($(grep -c '==' constraints.txt) pins)"
