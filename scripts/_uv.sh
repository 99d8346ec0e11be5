# Sourced by the scripts here: puts a `uv` command on PATH. An installed uv is used as it is;
# otherwise uv is installed from PyPI with pip into .tools/uv (git-ignored) the first time.
# Needs only python3 with venv and pip.
if ! command -v uv >/dev/null 2>&1; then
    _tools="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/.tools/uv"
    if [ ! -x "$_tools/bin/uv" ]; then
        echo "installing uv into $_tools (once)" >&2
        "${PYTHON:-python3}" -m venv "$_tools"
        "$_tools/bin/python" -m pip install --quiet 'uv>=0.9'
    fi
    export PATH="$_tools/bin:$PATH"
fi
