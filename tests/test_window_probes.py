"""``scripts/learn_window_probes.py`` (issue #19, the window): its likelihood is the window's, and a tiny real
run (real MuJoCo probes of the published ball controller) refits only the window of ``planner/ball@6`` into an
artifact that ``hide import`` publishes."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


def test_probe_likelihood_is_the_window_nll_without_its_constant() -> None:
    import importlib.util

    from hide.planners.window import WindowParams

    spec = importlib.util.spec_from_file_location("learn_window_probes", ROOT / "scripts" / "learn_window_probes.py")
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    g = torch.Generator().manual_seed(1)
    params = WindowParams(0.5 + 5 * torch.rand(64, generator=g), 0.5 + 5 * torch.rand(64, generator=g),
                          1.8 * torch.rand(64, generator=g) - 0.9)
    d = 6 * torch.randn(64, 2, generator=g)
    torch.testing.assert_close(script.gaussian_nll(params, d) + math.log(2 * math.pi), params.nll(d),
                               atol=1e-4, rtol=1e-5)


@pytest.mark.slow
def test_tiny_probe_fit_changes_only_the_window(tmp_path: Path) -> None:
    from hide.registry import Registry

    out = tmp_path / "fit"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, str(ROOT / "scripts" / "learn_window_probes.py"), "--layouts", "5", "--starts", "2",
           "--directions", "3", "--epochs", "3", "--sigma-max", "10", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    fit = json.loads((out / "fit.json").read_text())
    assert fit["probes"] > 0 and fit["sigma_max_px"] == 10.0 and len(fit["history"]) == 1
    with np.load(out / "probes.npz", allow_pickle=False) as z:
        assert z["disp_rc"].shape == (fit["probes"], 2) and np.abs(z["disp_rc"]).max() > 1.0  # the ball moved
    imported = subprocess.run([sys.executable, "-c", "from hide.cli import main; main()", "import",
                               str(out / "planner"), "--kind", "planner", "--name", "ball-probes",
                               "--registry", str(tmp_path / "registry")],
                              capture_output=True, text=True, timeout=120, env=env, cwd=ROOT)
    assert imported.returncode == 0, imported.stderr[-2000:]
    fitted = Registry(tmp_path / "registry").load_layer("planner/ball-probes", kind="planner")
    start = Registry().load_layer("planner/ball@6", kind="planner")
    assert fitted.config.sigma_max == 10.0 and fitted.config.reach_map == start.config.reach_map
    before, after = start.state_dict(), fitted.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith(("attention.net.", "attention.head.")) for k in changed)
