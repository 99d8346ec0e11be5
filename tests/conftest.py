"""Test-session setup: a fresh, empty cache for the photoreflector tables.

The suite must pass with a cold cache and must not write into the user's ~/.cache; the one
folder is shared by the session's subprocesses (CLI tests), as a user's cache would be.
"""

import atexit
import os
import shutil
import tempfile

_CACHE = tempfile.mkdtemp(prefix="paci-mujoco-test-cache-")
os.environ["PACI_MUJOCO_CACHE_DIR"] = _CACHE
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)
