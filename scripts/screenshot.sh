#!/usr/bin/env bash
# Regenerate docs/rerun_two_trials.png (the README's Rerun screenshot) on a machine without a
# display: installs Mesa's Vulkan driver (software rendering) when apt-get is there and the
# driver is missing, then runs scripts/screenshot.py with the active Python (an environment with
# this project installed). Arguments go to scripts/screenshot.py.
set -euo pipefail
cd "$(dirname "$0")/.."
if command -v apt-get >/dev/null && ! ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1; then
    apt-get update -qq && apt-get install -y -qq mesa-vulkan-drivers
fi
exec python scripts/screenshot.py "$@"
