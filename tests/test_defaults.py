"""Defaults by evidence (issue 42, item 1): the compatibility record, the pick `hide compose` makes from it, and
the stable aliases that follow it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_artifact_support import publish_layer, register_tiny, tiny_controller, tiny_planner
from typer.testing import CliRunner

from hide.cards import RECORD, adapter_key
from hide.cli import app
from hide.composer import RECORD_SCHEMA, compose, load_record, pick_pair, record_from_results
from hide.refs import parse_ref
from hide.registry import Registry
from hide.store import Store, bundled_root

REPO = Path(__file__).resolve().parents[1]
BUNDLED = Store(bundled_root())
IN_CHECKOUT = (REPO / "results").is_dir() and bundled_root() == (REPO / "models").resolve()


def _pick(planner: str, controller: str, registry: Store = BUNDLED, **options):
    return pick_pair(registry, parse_ref(planner, "planner"), parse_ref(controller, "controller"),
                     adapter="auto", **options)


# ---------------------------------------------------------------------------------- the record
@pytest.mark.skipif(not IN_CHECKOUT, reason="the result files are in the checkout, not in the wheel")
def test_the_record_is_what_the_result_files_say() -> None:
    """Rebuilt from results/ and the agents' manifests, the record is the committed one, entry for entry."""
    committed = json.loads((bundled_root() / RECORD).read_text())
    rebuilt = record_from_results(BUNDLED, REPO)
    assert committed["schema"] == RECORD_SCHEMA
    assert json.dumps(rebuilt["entries"], sort_keys=True) == json.dumps(committed["entries"], sort_keys=True)
    for entry in committed["entries"]:
        source = entry["source"]
        assert (REPO / source).is_file() or (bundled_root().parent / source).is_file(), source


def test_every_entry_names_published_bytes() -> None:
    """Each measurement names a published layer version with the sha256 it ran with: aliases moved, no file did."""
    entries = load_record(BUNDLED)
    assert entries
    for entry in entries:
        for role in ("planner", "controller"):
            assert BUNDLED.resolve(entry[role]["ref"], role).sha256 == entry[role]["sha256"], entry[role]
        assert entry["split"] in ("validation", "test")
        for rec in entry["sets"].values():
            assert 0 <= rec["successes"] <= rec["episodes"]


def test_the_ball_validation_that_moved_the_aliases() -> None:
    """The 12 ball validation sets, same episodes for every planner (results/compat/ball-validation.json and
    results/learn/ball-validation-s0.json): @6 and @7 1600 of 1600, @2 (the masked weights) 1528."""
    totals = {}
    for e in load_record(BUNDLED):
        if (e["split"] == "validation" and e["controller"]["ref"] == "controller/ball@2"
                and e["planner"]["ref"] in ("planner/ball@2", "planner/ball@6", "planner/ball@7")
                and len(e["sets"]) == 12):
            totals[e["planner"]["ref"]] = (sum(s["successes"] for s in e["sets"].values()),
                                           sum(s["episodes"] for s in e["sets"].values()))
    assert totals == {"planner/ball@2": (1528, 1600), "planner/ball@6": (1600, 1600),
                      "planner/ball@7": (1600, 1600)}


# ---------------------------------------------------------------------------------- the pick
def test_compose_picks_the_best_recorded_validation_per_pair() -> None:
    ball = _pick("ball", "ball")  # @6 and @7 tie at 1600/1600: the stable one (@6) is kept
    assert (str(ball.planner), str(ball.controller)) == ("planner/ball@6", "controller/ball@2")
    arm = _pick("ball", "arm")  # the masked weights are better on the arm: 64 against 55 of 100
    assert (str(arm.planner), str(arm.controller)) == ("planner/ball@2", "controller/arm@4") and arm.moved
    text = "\n".join(arm.lines)
    assert "64/100" in text and "55/100" in text and "val-complex-agent-ball-arm-3.json" in text
    ant = _pick("ball", "ant")  # the only pair with a validation record for the derived adapter
    assert (str(ant.planner), str(ant.controller)) == ("planner/ball@2", "controller/ant@4")
    assert any("no validation record" in line for line in ant.lines)
    # no adapter at all: then the record has planner/ball@6 on the ant's weights (ant@3 = ant@4's file)
    bare = _pick("ball", "ant", clearance=0.0, reach=0.0)
    assert str(bare.planner) == "planner/ball@6" and "1169/1200" in "\n".join(bare.lines)


def test_an_explicit_version_is_never_overridden() -> None:
    assert str(_pick("planner/ball@6", "arm").planner) == "planner/ball@6"
    assert str(_pick("planner/ball@7", "ball").planner) == "planner/ball@7"
    assert _pick("planner/ball@6", "controller/arm@4") is None  # nothing bare: nothing to pick
    result = compose(BUNDLED, "planner/ball@6", "controller/arm@4", check_only=True, adapter="auto")
    assert result.picked is None and str(result.planner.ref) == "planner/ball@6"


def test_cli_compose_says_what_it_picked_and_why(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HIDE_HOME", str(tmp_path / "home"))  # --check writes nothing; nowhere real if it did
    monkeypatch.delenv("HIDE_REGISTRY", raising=False)
    runner = CliRunner()
    out = runner.invoke(app, ["compose", "--planner", "ball", "--controller", "ball", "--check"])
    assert out.exit_code == 0, out.output
    text = " ".join(out.output.split())
    assert "picked planner/ball@6 + controller/ball@2" in text and "1600/1600" in text and "1528/1600" in text
    assert "results/compat/ball-validation.json" in text and "nothing saved" in text
    data = json.loads(runner.invoke(app, ["compose", "--planner", "ball", "--controller", "arm", "--check",
                                          "--json"]).output)
    assert data["planner"]["ref"] == "planner/ball@2" and data["picked"]["moved"] is True
    pinned = json.loads(runner.invoke(app, ["compose", "--planner", "planner/ball@6", "--controller", "arm",
                                            "--check", "--json"]).output)
    assert pinned["planner"]["ref"] == "planner/ball@6" and pinned["ok"] is True
    assert not (tmp_path / "home").exists() or not list((tmp_path / "home").rglob("manifest.json"))


# ---------------------------------------------------------------------------------- the aliases
def test_stable_aliases_point_at_the_best_by_evidence() -> None:
    assert BUNDLED.resolve("planner/ball").version == 6
    for agent, planner, controller in (("ball-ball", "ball", "ball"), ("ball-arm", "ball", "arm"),
                                       ("ball-ant", "ball", "ant")):
        stable = BUNDLED.resolve(f"agent/{agent}").manifest
        pick = _pick(planner, controller)
        picked = {r: BUNDLED.resolve(str(getattr(pick, r))) for r in ("planner", "controller")}
        # the stable agent runs the picked weights with the adapter the pick was measured with
        assert {r: stable["layers"][r]["sha256"] for r in picked} == {r: p.sha256 for r, p in picked.items()}, agent
        want = compose(BUNDLED, pick.planner, pick.controller, check_only=True, adapter="auto", pick=False)
        assert adapter_key(stable["config"]["adapter"]) == adapter_key(
            want.adapter.to_dict() if want.adapter else None), agent
    assert BUNDLED.resolve("agent/ball-ball").version == 6


# ---------------------------------------------------------------------------------- the rule, on tiny layers
@pytest.fixture
def tiny(tmp_path: Path) -> Registry:
    register_tiny()
    reg = Registry(tmp_path / "models")
    for seed in (0, 1, 2):
        publish_layer(reg, "p", tiny_planner(seed, threshold=0.5))
    publish_layer(reg, "c", tiny_controller())
    reg.alias("planner/p@1", "stable")
    return reg


def _write(reg: Registry, *measured: tuple[int, dict[str, tuple[int, int]]]) -> None:
    c = reg.resolve("controller/c@1")
    entries = []
    for version, sets in measured:
        p = reg.resolve(f"planner/p@{version}")
        entries.append({"planner": {"ref": str(p.ref), "sha256": p.sha256},
                        "controller": {"ref": str(c.ref), "sha256": c.sha256}, "adapter": None, "horizon": None,
                        "split": "validation", "source": f"v{version}.json", "command": "test",
                        "sets": {n: {"episodes": e, "successes": k, "seed": 0} for n, (k, e) in sets.items()}})
    (reg.root / RECORD).write_text(json.dumps({"schema": RECORD_SCHEMA, "entries": entries}))


def test_rule_ties_keep_stable_then_lower_versions(tiny: Registry) -> None:
    assert _pick("p", "c", tiny) is None  # no record: the stable versions, as before
    _write(tiny, (1, {"a": (9, 10)}), (2, {"a": (10, 10)}), (3, {"a": (10, 10)}))
    assert str(_pick("p", "c", tiny).planner) == "planner/p@2"  # best; @2 and @3 tie: the lower
    _write(tiny, (1, {"a": (10, 10)}), (2, {"a": (10, 10)}))
    pick = _pick("p", "c", tiny)
    assert str(pick.planner) == "planner/p@1" and not pick.moved  # a tie with stable keeps stable


def test_rule_compares_on_shared_sets_only(tiny: Registry) -> None:
    # @2 is better on the shared set "a"; its 100 % on "b" (which @1 lacks) does not count
    _write(tiny, (1, {"a": (8, 10), "x": (0, 10)}), (2, {"a": (9, 10), "b": (10, 10)}))
    pick = _pick("p", "c", tiny)
    assert str(pick.planner) == "planner/p@2" and any("on 1 set(s): a" in line for line in pick.lines)
    # no shared set with the stable pair: the least-measured other pair is set aside, not compared
    _write(tiny, (1, {"a": (8, 10)}), (2, {"b": (1, 1)}))
    pick = _pick("p", "c", tiny)
    assert str(pick.planner) == "planner/p@1" and any("not compared" in line for line in pick.lines)


def test_rule_counts_a_record_only_for_its_adapter(tiny: Registry) -> None:
    _write(tiny, (1, {"a": (5, 10)}), (2, {"a": (10, 10)}))
    record = json.loads((tiny.root / RECORD).read_text())
    record["entries"][1]["adapter"] = {"type": "scale_offset", "scale": 1.0, "offset": [0.0, 0.0], "reach": 0.3}
    (tiny.root / RECORD).write_text(json.dumps(record))
    assert str(_pick("p", "c", tiny).planner) == "planner/p@1"  # @2 was measured with another adapter
    assert str(_pick("p", "c", tiny, reach=0.3).planner) == "planner/p@2"  # ... this one


def test_a_record_of_another_schema_is_an_error(tiny: Registry) -> None:
    from hide.artifact import ArtifactError

    (tiny.root / RECORD).write_text(json.dumps({"schema": "other", "entries": []}))
    with pytest.raises(ArtifactError, match="not a hide.compatibility/1 record"):
        _pick("p", "c", tiny)
