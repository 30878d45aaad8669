"""Model cards: generated from the manifest, written atomically on publish, shown by `hide show --card`."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hide.cards import CARD, read_record, render_card, wilson_interval, write_card
from hide.cli import app
from hide.registry import Registry
from hide.store import default_root

BUNDLED = sorted(default_root().glob("*/*/[0-9]*/manifest.json"))


def _digests(directory: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in directory.iterdir() if p.name != CARD}


@pytest.mark.parametrize("manifest", BUNDLED, ids=lambda p: "/".join(p.parts[-4:-1]))
def test_every_bundled_version_has_its_generated_card(manifest: Path) -> None:
    card = manifest.parent / CARD
    assert card.is_file(), f"{card} missing: run scripts/write_model_cards.py"
    record = read_record(default_root())  # the rows the compatibility record measured with this version
    assert card.read_text() == render_card(json.loads(manifest.read_text()), record), \
        "stale: run scripts/write_model_cards.py"


def test_card_content_interval_and_untouched_artifact(tmp_path: Path) -> None:
    source = default_root() / "controller" / "arm" / "3"
    copy = tmp_path / "3"
    copy.mkdir()
    for p in source.iterdir():
        if p.name != CARD:
            (copy / p.name).write_bytes(p.read_bytes())
    before = _digests(copy)
    text = write_card(copy).read_text()
    assert _digests(copy) == before  # the hashed files are only read
    assert not list(copy.glob(".*.tmp"))
    assert text.startswith("---\nlibrary_name: hide\n") and "# controller/arm@3" in text
    lo, hi = wilson_interval(91, 100)
    assert f"| table/simple-random | 100 | 91 | 91.0 % | {100 * lo:.1f} – {100 * hi:.1f} % |" in text
    assert "hide train arm --seed 1" in text and "## How to use it" in text
    assert wilson_interval(0, 0) == (0.0, 1.0) and wilson_interval(10, 10)[1] == 1.0


def test_publish_writes_the_card_and_show_renders_it(tmp_path: Path) -> None:
    registry = Registry(tmp_path / "reg")
    source = Registry(default_root()).load("planner/ball@1")
    published = registry.publish("planner", "mine", source.tensors, dict(source.manifest))
    card = published.path / CARD
    assert card.read_text() == render_card(published.manifest)
    assert "# planner/mine@1" in card.read_text()
    registry.verify("planner/mine@1")  # the card does not disturb verification
    result = CliRunner().invoke(app, ["show", "planner/mine", "--card", "--registry", str(tmp_path / "reg")])
    assert result.exit_code == 0, result.output
    assert result.output.strip() == card.read_text().strip()
