"""The public names of `paci_mujoco`: each resolves, and `import paci_mujoco` stays light."""

import subprocess
import sys

import paci_mujoco as pm


def test_every_public_name_resolves():
    for name in pm.__all__:
        assert getattr(pm, name) is not None, name
    assert set(dir(pm)) == set(pm.__all__)
    assert pm.Controller is __import__("paci_mujoco.control.base", fromlist=["x"]).Controller


def test_import_does_not_load_mujoco():
    code = "import sys, paci_mujoco; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"
