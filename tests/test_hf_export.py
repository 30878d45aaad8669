"""The Hugging Face convention (issue 42, item 4): `hide export REF --format hf DIR` and `hide import DIR`,
round-tripped offline, and the model cards' license, use, limitations, citation and model-index."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from hide.cards import read_record, recorded_for
from hide.cli import app
from hide.registry import Registry
from hide.store import Store, bundled_root

REPO = Path(__file__).resolve().parents[1]
BUNDLED = Store(bundled_root())
HEADLINES = ("planner/ball@6", "planner/ball@7", "agent/ball-ant", "agent/ball-arm")


def hide(*args: str) -> object:
    result = CliRunner().invoke(app, list(args))
    assert "Traceback" not in result.output, result.output
    return result


def front_matter(readme: Path) -> dict:
    text = readme.read_text()
    assert text.startswith("---\n")
    return yaml.safe_load(text.split("---\n")[1])


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("HIDE_HOME", str(tmp_path / "home"))  # nothing lands in the real user registry
    monkeypatch.delenv("HIDE_REGISTRY", raising=False)
    return tmp_path


def test_export_writes_the_hub_layout(env: Path) -> None:
    out = env / "ball6"
    result = hide("export", "planner/ball@6", str(out), "--format", "hf")
    assert result.exit_code == 0, result.output
    source = BUNDLED.resolve("planner/ball@6")
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "config.json", "model.safetensors"]
    assert (out / "model.safetensors").read_bytes() == (source.path / "model.safetensors").read_bytes()
    config = json.loads((out / "config.json").read_text())
    assert config["hide_ref"] == "planner/ball@6"
    assert config["sha256"] == source.sha256 == _sha(out / "model.safetensors")
    assert config["manifest"] == source.manifest
    meta = front_matter(out / "README.md")
    assert meta["library_name"] == "hide" and meta["license"] == "mit" and meta["hide_ref"] == "planner/ball@6"
    (index,) = meta["model-index"]
    assert index["name"] == "planner/ball@6" and index["results"]
    for r in index["results"]:
        assert r["task"]["type"] == "reinforcement-learning"
        assert {"type", "name", "split"} <= set(r["dataset"]) and r["dataset"]["args"]["source"]
        metrics = {m["type"]: m["value"] for m in r["metrics"]}
        assert metrics["success_rate"] == round(100 * metrics["successes"] / metrics["episodes"], 1)
        assert metrics["success_rate_ci95_low"] <= metrics["success_rate"] <= metrics["success_rate_ci95_high"]
    text = (out / "README.md").read_text()
    for heading in ("## Intended use", "## Limitations", "## License", "## Citation"):
        assert heading in text
    assert "Christen" in text and "Learning Functionally Decomposed Hierarchies" in text and "RA-L" in text


def test_round_trip_into_an_empty_registry(env: Path) -> None:
    out, reg = env / "ball6", env / "reg"
    assert hide("export", "planner/ball@6", str(out)).exit_code == 0
    result = hide("import", str(out), "--registry", str(reg))
    assert result.exit_code == 0, result.output
    assert "published planner/ball@1 sha256 " + BUNDLED.resolve("planner/ball@6").sha256 in result.output
    back = Registry(reg).resolve("planner/ball@1")
    assert (back.path / "model.safetensors").read_bytes() == (out / "model.safetensors").read_bytes()
    original = BUNDLED.resolve("planner/ball@6").manifest
    drop = ("version", "imported", "created")
    assert {k: v for k, v in back.manifest.items() if k not in drop} == {
        k: v for k, v in original.items() if k not in drop}
    Registry(reg).verify("planner/ball@1", build=True)  # hashes, schema, strict rebuild of the layer
    # and out again: the same weights, the same config apart from the version it has here
    again = env / "again"
    assert hide("export", "planner/ball@1", str(again), "--registry", str(reg)).exit_code == 0
    assert _sha(again / "model.safetensors") == _sha(out / "model.safetensors")


def test_an_agent_travels_with_its_layers(env: Path) -> None:
    out, reg = env / "arm", env / "reg"
    assert hide("export", "agent/ball-arm", str(out)).exit_code == 0
    assert {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} == {
        f"{d}{f}" for d in ("", "planner/", "controller/") for f in ("README.md", "config.json", "model.safetensors")}
    result = hide("import", str(out), "--registry", str(reg))
    assert result.exit_code == 0, result.output
    mine = Registry(reg)
    mine.verify("agent/ball-arm", build=True)
    source, copy = BUNDLED.resolve("agent/ball-arm").manifest, mine.resolve("agent/ball-arm").manifest
    assert copy["config"] == source["config"]  # the same adapter and H
    assert {r: copy["layers"][r]["sha256"] for r in ("planner", "controller")} == {
        r: source["layers"][r]["sha256"] for r in ("planner", "controller")}
    assert "recomposed" in result.output  # its layers are @1 here, not @1/@3: the seal had to name them


def test_a_changed_folder_is_refused_and_nothing_is_written(env: Path) -> None:
    out, reg = env / "ball6", env / "reg"
    reg.mkdir()
    assert hide("export", "planner/ball@6", str(out)).exit_code == 0
    weights = out / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 1
    weights.write_bytes(bytes(data))
    result = hide("import", str(out), "--registry", str(reg))
    assert result.exit_code == 1 and "the folder was changed after export" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not [p for p in reg.rglob("*") if p.is_file()]
    # not an HF folder at all, when asked for one
    plain = hide("import", str(env), "--format", "hf", "--registry", str(reg))
    assert plain.exit_code == 1 and "no config.json" in plain.output


def test_export_refuses_a_non_empty_folder(env: Path) -> None:
    out = env / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = hide("export", "planner/ball@6", str(out))
    assert result.exit_code == 1 and "not an empty folder" in result.output
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert hide("export", "planner/ball@6", str(out), "--format", "onnx").exit_code == 2


def test_the_plain_import_still_reads_an_exported_artifact(env: Path) -> None:
    src, reg = env / "plain", env / "reg"
    src.mkdir()
    for name in ("model.safetensors", "manifest.json"):
        (src / name).write_bytes((BUNDLED.resolve("planner/ball@6").path / name).read_bytes())
    result = hide("import", str(src), "--registry", str(reg), "--name", "mine")
    assert result.exit_code == 0 and "published planner/mine@1" in result.output, result.output


def test_huggingface_hub_reads_the_folder(env: Path) -> None:
    """What huggingface_hub does with the folder, offline: the card's metadata and model-index, and a
    ModelHubMixin's from_pretrained (config.json → __init__, the weights file beside it)."""
    hub = pytest.importorskip("huggingface_hub")
    out = env / "ball7"
    assert hide("export", "planner/ball@7", str(out)).exit_code == 0
    card = hub.ModelCard.load(out / "README.md")
    assert card.data.license == "mit" and card.data.library_name == "hide" and card.data.model_name == "planner/ball@7"
    results = card.data.eval_results
    assert results and {r.dataset_split for r in results} == {"validation", "test"}
    rates = [r for r in results if r.metric_type == "success_rate" and r.dataset_split == "test"]
    assert rates and all(r.metric_value == 100.0 for r in rates)  # ball@7 + controller/ball@2: 3200 of 3200

    class HideFolder(hub.ModelHubMixin, library_name="hide"):
        def __init__(self, **config: object) -> None:
            self.config = config

        @classmethod
        def _from_pretrained(cls, *, model_id: str, **kwargs: object) -> HideFolder:
            known = ("revision", "cache_dir", "force_download", "local_files_only", "token", "proxies",
                     "resume_download")
            obj = cls(**{k: v for k, v in kwargs.items() if k not in known})
            obj.weights = Path(model_id) / "model.safetensors"
            return obj

        def _save_pretrained(self, save_directory: Path) -> None:  # pragma: no cover - not used
            raise NotImplementedError

    loaded = HideFolder.from_pretrained(str(out))
    assert loaded.config["hide_ref"] == "planner/ball@7"
    assert _sha(loaded.weights) == loaded.config["sha256"]


# ---------------------------------------------------------------------------------- the cards
@pytest.mark.parametrize("ref", HEADLINES)
def test_headline_cards_carry_their_recorded_results(ref: str) -> None:
    """planner/ball@6, @7 and the stable ball→ant and ball→arm agents: results from the named result files, the
    numbers the files hold, test results where a test was run for these very files."""
    resolved = BUNDLED.resolve(ref)
    meta = front_matter(resolved.path / "README.md")
    results = meta["model-index"][0]["results"]
    assert results, ref
    rows = recorded_for(resolved.manifest, read_record(bundled_root()))
    assert rows, ref
    for entry in rows:
        if (REPO / entry["source"]).is_file() and entry["source"].startswith("results/"):
            text = (REPO / entry["source"]).read_text()
            assert entry["planner"]["sha256"] in text and entry["controller"]["sha256"] in text
    splits = {r["dataset"]["split"] for r in results}
    assert "validation" in splits
    if ref != "planner/ball@6":  # @6 with controller/ball@2 has no test run of its own (its card says why)
        assert "test" in splits, ref
    card = (resolved.path / "README.md").read_text()
    assert "No results are recorded in this manifest." not in card
    if ref == "planner/ball@6":
        assert "results/learn/round2/ball-test.json" in card and "not listed as this version's result" in card
