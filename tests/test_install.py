"""Install: the wheel ships the bundled registry, the default root finds it, missing extras name themselves."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import hide_registry
from hide_registry.extras import MissingExtraError, missing_extra_message, require
from hide_registry.store import default_root

REPO = Path(__file__).resolve().parents[1]


def test_default_root_is_the_bundled_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HIDE_REGISTRY", raising=False)
    assert default_root() == (Path(hide_registry.__file__).parent / "bundled_models").resolve()
    assert (default_root() / "agent" / "ball-ball").is_dir()


def test_the_wheel_ships_every_bundled_model_file(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation",
                           "-q", "-w", str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    (wheel,) = tmp_path.glob("hide-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    bundled = [p.relative_to(REPO / "models").as_posix() for p in (REPO / "models").rglob("*")
               if p.is_file() and not p.name.startswith(".")]  # dotfiles: local locks, never published
    assert bundled
    missing = [n for n in bundled if f"hide_registry/bundled_models/{n}" not in names]
    assert not missing
    assert "agents/data/complex-random.maze" in names


def test_a_missing_extra_names_the_pip_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "robosuite", None)
    with pytest.raises(MissingExtraError, match=r"pip install 'hide\[arm\]'"):
        require("robosuite")
    from agents.arm.push_env import ArmPushEnv

    with pytest.raises(MissingExtraError, match=r"hide\[arm\]"):
        ArmPushEnv()
    assert "hide[viz]" in missing_extra_message("matplotlib.pyplot")
    assert missing_extra_message("numpy") is None
