"""Test-wide settings: headless MuJoCo rendering before anything imports mujoco, and a user registry
(``$HIDE_HOME``) of the test session's own, so that nothing a test composes or imports lands in the real one."""

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
if "HIDE_HOME" not in os.environ:
    _home = tempfile.mkdtemp(prefix="hide-home-tests-")
    os.environ["HIDE_HOME"] = _home
    atexit.register(shutil.rmtree, _home, ignore_errors=True)
