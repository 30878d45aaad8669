"""`hide list/show/verify/alias/import/compose/eval` as a user calls them (CliRunner + real subprocesses)."""

from __future__ import annotations

import json
import pickle

import pytest
import torch
from test_artifact_support import publish_layer, register_tiny, run_hide, tiny_controller, tiny_planner
from typer.testing import CliRunner

from hide.artifact import save_artifact
from hide.cli import app
from hide.layers import export_layer
from hide.registry import Registry

TABLE = {"bounds": ((-0.25, 0.25), (-0.25, 0.25)), "threshold": 0.005, "cell_size": 0.05, "body": "arm"}
CORRIDOR = "#######\n#S...G#\n#######\n\n#######\n#G...S#\n#######\n"


@pytest.fixture(autouse=True)
def _tiny_types():
    register_tiny()


@pytest.fixture
def reg(tmp_path):
    (tmp_path / "models").mkdir()  # --registry must name an existing folder
    return Registry(tmp_path / "models")


def hide(reg, *args, env=None):
    result = CliRunner().invoke(app, [*args, "--registry", str(reg.root)], env=env)
    assert "Traceback" not in result.output, result.output
    return result


def _one_line_error(result, code, *needles):
    assert result.exit_code == code, result.output
    text = result.output.strip()
    assert text.startswith("error:") and len(text.splitlines()) == 1, text
    for n in needles:
        assert n in " ".join(text.split()), text


def _pd_controller(gain=1.0, damping=0.5):
    """A hand-set goal-conditioned policy for the ball: action ≈ tanh(3·tanh(k·goal − d·v))."""
    c = tiny_controller(hidden=2)
    with torch.no_grad():
        w = torch.zeros(2, 6)
        w[0, 4], w[0, 1], w[1, 5], w[1, 2] = gain, -damping, gain, -damping
        c.net[0].weight.copy_(w)
        c.net[0].bias.zero_()
        c.net[2].weight.copy_(3 * torch.eye(2))
        c.net[2].bias.zero_()
    return c


# ------------------------------------------------------------------------------------ list/show/verify
def test_list_show_verify(reg):
    assert hide(reg, "list").exit_code == 0
    p = publish_layer(reg, "ball", tiny_planner(), training={"seed": 2, "env_steps": 1234})
    publish_layer(reg, "ball", tiny_controller())
    out = hide(reg, "list", "--json")
    assert out.exit_code == 0
    entries = json.loads(out.output)["entries"]
    assert [(e["kind"], e["name"], e["versions"]) for e in entries] == [("planner", "ball", [1]),
                                                                       ("controller", "ball", [1])]
    assert entries[0]["sha256"] == p.sha256
    assert [e["kind"] for e in json.loads(hide(reg, "list", "--kind", "planner", "--json").output)["entries"]] \
        == ["planner"]
    table = hide(reg, "list").output
    assert "planner/ball" in table and "controller/ball" in table and p.sha256[:12] in table

    shown = hide(reg, "show", "planner/ball@1")
    assert shown.exit_code == 0
    text = " ".join(shown.output.split())
    assert p.sha256 in text and "training.env_steps" in text and "1234" in text and "frame relative" in text
    data = json.loads(hide(reg, "show", "planner/ball", "--json").output)
    assert data["resolved"]["version"] == 1 and data["manifest"]["sha256"] == p.sha256

    ok = hide(reg, "verify", "planner/ball@latest")
    assert ok.exit_code == 0 and ok.output.strip() == f"ok planner/ball@1 sha256 {p.sha256}"


def test_bare_name_needs_kind_when_ambiguous(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "only-ctrl", tiny_controller())
    assert hide(reg, "show", "only-ctrl").exit_code == 0
    _one_line_error(hide(reg, "show", "wall"), 1, "matches nothing")
    publish_layer(reg, "ball", tiny_controller())
    _one_line_error(hide(reg, "show", "ball"), 2, "ambiguous", "planner/ball", "controller/ball")


def test_errors_are_one_line_with_exit_codes(reg):
    _one_line_error(hide(reg, "show", "planner/../etc"), 2, "invalid name '../etc'")
    _one_line_error(hide(reg, "show", "planner/ball"), 1, "planner/ball not found")
    _one_line_error(hide(reg, "list", "--kind", "robot"), 2, "unknown kind 'robot'")
    p = publish_layer(reg, "ball", tiny_planner())
    _one_line_error(hide(reg, "show", "planner/ball@7"), 1, "versions: 1")
    weights = p.path / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0xFF
    weights.write_bytes(bytes(data))
    _one_line_error(hide(reg, "verify", "planner/ball"), 1, "sha256 mismatch", str(weights))


def test_env_var_selects_the_registry(reg):
    publish_layer(reg, "ball", tiny_planner())
    result = CliRunner().invoke(app, ["list", "--json"], env={"HIDE_REGISTRY": str(reg.root)})
    assert result.exit_code == 0 and json.loads(result.output)["registry"] == str(reg.root)
    assert [e["name"] for e in json.loads(result.output)["entries"]] == ["ball"]


def test_alias(reg):
    publish_layer(reg, "ball", tiny_planner(0))
    publish_layer(reg, "ball", tiny_planner(1))
    out = hide(reg, "alias", "planner/ball@1", "stable")
    assert out.exit_code == 0 and out.output.strip() == "planner/ball@stable -> 1"
    assert json.loads(hide(reg, "show", "planner/ball@stable", "--json").output)["resolved"]["version"] == 1
    _one_line_error(hide(reg, "alias", "planner/ball@1", "latest"), 2, "'latest' is not settable")


def test_import_exported_directory(reg, tmp_path):
    tensors, manifest = export_layer(tiny_planner(), training={"seed": 0})
    export = tmp_path / "run" / "export" / "planner"
    final = save_artifact(export, tensors, manifest)
    out = hide(reg, "import", str(export), "--kind", "planner", "--name", "ball")
    assert out.exit_code == 0 and out.output.splitlines()[0] == f"published planner/ball@1 sha256 {final['sha256']}"
    again = hide(reg, "import", str(export), "--kind", "planner", "--name", "ball").output
    assert again.startswith("published planner/ball@2") and "bare planner/ball still -> @1 (stable)" in again
    assert reg.resolve("planner/ball").version == 1, "importing never moves what a bare reference means"
    promoted = hide(reg, "import", str(export), "--kind", "planner", "--name", "ball", "--promote").output
    assert "bare planner/ball -> @3 (stable)" in promoted and reg.resolve("planner/ball").version == 3
    _one_line_error(hide(reg, "import", str(export), "--kind", "controller", "--name", "x"), 1,
                    "holds a planner, not a controller")
    pkl = tmp_path / "weights.pkl"
    pkl.write_bytes(pickle.dumps({"w": 1}))
    _one_line_error(hide(reg, "import", str(pkl), "--kind", "planner", "--name", "x"), 1, "never loads pickles")
    assert Registry(reg.root).versions("planner", "x") == []


# ------------------------------------------------------------------------------------ compose
def test_compose_fit_and_misfit(reg):
    publish_layer(reg, "ball", tiny_planner(threshold=0.5))
    publish_layer(reg, "ant", tiny_controller(body="ant"))
    publish_layer(reg, "fine", tiny_planner(threshold=0.1))
    checked = hide(reg, "compose", "--planner", "ball", "--controller", "ant", "--check")
    assert checked.exit_code == 0 and "nothing saved" in checked.output
    assert reg.list("agent") == []
    saved = hide(reg, "compose", "--planner", "ball", "--controller", "ant")
    assert saved.exit_code == 0 and "saved agent/ball-ant@1" in saved.output
    assert hide(reg, "verify", "agent/ball-ant").exit_code == 0

    bad = hide(reg, "compose", "--planner", "fine", "--controller", "ant")
    assert bad.exit_code == 1
    text = " ".join(bad.output.split())
    assert "does not fit" in text and "subgoal.threshold" in text and "✗" in text
    assert [e.name for e in reg.list("agent")] == ["ball-ant"]
    as_json = json.loads(hide(reg, "compose", "--planner", "fine", "--controller", "ant", "--json").output)
    assert as_json["ok"] is False and [m["field"] for m in as_json["mismatches"]] == ["subgoal.threshold"]
    assert as_json["mismatches"][0]["planner"] == 0.1 and as_json["mismatches"][0]["controller"] == 0.5


def test_compose_derives_the_adapter_unless_strict(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "arm", tiny_controller(**TABLE))
    for flags in (["--strict"], ["--adapter", "none"]):
        refused = hide(reg, "compose", "--planner", "ball", "--controller", "arm", *flags)
        assert refused.exit_code == 1 and "grid.cell_size" in refused.output and "need an adapter" in " ".join(
            refused.output.split())
    assert reg.list("agent") == []
    auto = hide(reg, "compose", "--planner", "ball", "--controller", "arm")   # no flags: derived
    text = " ".join(auto.output.split())
    assert auto.exit_code == 0 and "saved agent/ball-arm@1" in text and "adapter inserted:" in text
    assert "scale = 80 (derived): the planner was trained on 4 m cells, the controller's task has 0.05 m" in text
    derivation = json.loads(hide(reg, "show", "agent/ball-arm", "--json").output)["manifest"]["derivation"]
    assert [d["field"] for d in derivation] == ["scale", "clearance", "reach", "margin"]
    assert {d["source"] for d in derivation} == {"derived"}
    manual = hide(reg, "compose", "--planner", "ball", "--controller", "arm", "--scale", "80", "--name", "manual")
    assert manual.exit_code == 0
    for name in ("ball-arm", "manual"):
        shown = json.loads(hide(reg, "show", f"agent/{name}", "--json").output)["manifest"]
        assert shown["config"]["adapter"]["scale"] == 80.0
    _one_line_error(hide(reg, "compose", "--planner", "ball", "--controller", "arm", "--adapter", "magic"), 2,
                    "--adapter must be 'auto' or 'none'")
    reached = hide(reg, "compose", "--planner", "ball", "--controller", "arm", "--adapter", "auto",
                   "--reach", "0.1", "--name", "short")
    said = " ".join(reached.output.split())  # the table wraps its prose at 80 columns
    assert reached.exit_code == 0 and "subgoals cut to 0.1 m ahead" in said
    assert "reach = 0.1 (flag)" in said
    _one_line_error(hide(reg, "compose", "--planner", "ball", "--controller", "arm", "--strict", "--reach", "0.1"),
                    2, "--strict refuses every adapter")
    adapter = json.loads(hide(reg, "show", "agent/short", "--json").output)["manifest"]["config"]["adapter"]
    assert adapter["scale"] == 80.0 and adapter["reach"] == 0.1
    grown = hide(reg, "compose", "--planner", "ball", "--controller", "arm", "--adapter", "auto",
                 "--clearance", "0.05", "--name", "wide")
    assert grown.exit_code == 0 and "obstacles grown by 0.05 m" in " ".join(grown.output.split())
    adapter = json.loads(hide(reg, "show", "agent/wide", "--json").output)["manifest"]["config"]["adapter"]
    assert adapter["scale"] == 80.0 and adapter["clearance"] == 0.05   # replaces the controller's 0.025
    before = len(reg.list("agent"))
    negative = hide(reg, "compose", "--planner", "ball", "--controller", "arm", "--clearance", "-1", "--name", "neg")
    assert negative.exit_code == 2 and len(reg.list("agent")) == before
    negative = hide(reg, "compose", "--planner", "ball", "--controller", "arm", "--reach", "-1", "--name", "neg")
    assert negative.exit_code == 2 and len(reg.list("agent")) == before


def test_compose_under_the_default_name_keeps_what_others_resolve(reg, tmp_path):
    """The README's `hide show/eval agent/ball-ant` keep naming the same agent after a user composes."""
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    assert hide(reg, "compose", "--planner", "ball", "--controller", "ant").exit_code == 0
    before = json.loads(hide(reg, "show", "agent/ball-ant", "--json").output)["resolved"]
    out = hide(reg, "compose", "--planner", "ball", "--controller", "ant", "--reach", "2")
    text = " ".join(out.output.split())
    assert out.exit_code == 0 and "saved agent/ball-ant@2" in text
    assert "bare agent/ball-ant still -> @1 (stable)" in text
    assert json.loads(hide(reg, "show", "agent/ball-ant", "--json").output)["resolved"] == before
    assert hide(reg, "alias", "agent/ball-ant@2", "stable").exit_code == 0
    assert json.loads(hide(reg, "show", "agent/ball-ant", "--json").output)["resolved"]["version"] == 2


def test_compat_table_and_json(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    publish_layer(reg, "arm", tiny_controller(**TABLE))
    out = hide(reg, "compat")
    text = " ".join(out.output.split())
    assert out.exit_code == 0 and "2 pairs" in text and "as is" in text
    assert "adapter scale 80" in text
    matrix = json.loads(hide(reg, "compat", "--json").output)
    assert [(p["controller"]["name"], p["fits_as_is"], p["fits"]) for p in matrix["pairs"]] == [
        ("ant", True, True), ("arm", False, True)]


# ------------------------------------------------------------------------------------ eval
def test_eval_writes_the_contract_record(reg, tmp_path):
    mazes = tmp_path / "corridor.maze"
    mazes.write_text(CORRIDOR)
    p = publish_layer(reg, "straight", tiny_planner())
    c = publish_layer(reg, "pd", _pd_controller())
    publish_layer(reg, "limp", _pd_controller(gain=0.0, damping=0.0))
    assert hide(reg, "compose", "--planner", "straight", "--controller", "pd").exit_code == 0
    out = tmp_path / "eval.json"
    result = hide(reg, "eval", "agent/straight-pd", "--mazes", str(mazes), "--episodes", "4", "--seed", "3",
                  "--max-steps", "300", "--json", str(out))
    assert result.exit_code == 0, result.output
    record = json.loads(out.read_text())
    assert record["episodes"] == 4 and record["successes"] == 4 and record["success_rate"] == 1.0
    assert 0 < record["mean_steps_success"] < 300 and record["seed"] == 3 and record["body"] == "ball"
    assert [r["sha256"] for r in record["resolved"][1:]] == [p.sha256, c.sha256]
    assert record["resolved"][0]["ref"] == "agent/straight-pd@1" and len(record["records"]) == 4
    assert "success rate" in result.output and "1.000" in result.output

    # The same planner on a controller that does nothing: the numbers come from the episodes.
    out2 = tmp_path / "limp.json"
    limp = hide(reg, "eval", "--planner", "straight", "--controller", "limp", "--mazes", str(mazes),
                "--max-steps", "100", "--json", str(out2))
    assert limp.exit_code == 0, limp.output
    record2 = json.loads(out2.read_text())
    assert record2["episodes"] == 2 and record2["successes"] == 0 and record2["success_rate"] == 0.0
    assert record2["mean_steps_success"] is None
    assert [r["ref"] for r in record2["resolved"]] == ["planner/straight@1", "controller/limp@1"]


def test_eval_usage_errors(reg, tmp_path):
    mazes = tmp_path / "c.maze"
    mazes.write_text(CORRIDOR)
    _one_line_error(hide(reg, "eval", "--mazes", str(mazes)), 2, "give either an agent REF")
    _one_line_error(hide(reg, "eval", "--planner", "a", "--mazes", str(mazes)), 2, "go together")
    _one_line_error(hide(reg, "eval", "agent/x", "--mazes", str(tmp_path / "nope.maze")), 2, "no such file")
    _one_line_error(hide(reg, "eval", "agent/x", "--mazes", str(mazes)), 1, "agent/x not found")


# ------------------------------------------------------------------------------------ real subprocesses
@pytest.mark.slow
def test_installed_hide_script(reg):
    """The console script end to end, with the real controller class (built-in layer type)."""
    from hide.controllers.ddpg import Controller, ControllerConfig

    ctrl = publish_layer(reg, "ball", Controller(ControllerConfig(obs_dim=4, action_dim=2), seed=0))
    publish_layer(reg, "fine", tiny_planner(threshold=0.1))
    listed = run_hide("list", "--json", registry=reg.root)
    assert listed.returncode == 0, listed.stderr
    assert {e["name"] for e in json.loads(listed.stdout)["entries"]} == {"ball", "fine"}
    verified = run_hide("verify", "controller/ball@1", registry=reg.root)
    assert verified.returncode == 0 and verified.stdout.strip() == f"ok controller/ball@1 sha256 {ctrl.sha256}"
    misfit = run_hide("compose", "--planner", "fine", "--controller", "ball", "--check", "--registry",
                      str(reg.root))
    assert misfit.returncode == 1 and "subgoal.threshold" in misfit.stdout
    usage = run_hide("show", "planner/Bad", registry=reg.root)
    assert usage.returncode == 2 and "invalid name 'Bad'" in usage.stderr and "Traceback" not in usage.stderr


@pytest.mark.slow
def test_installed_hide_eval_with_real_layers(reg, tmp_path):
    """`hide eval --planner P --controller C` through the console script with the real HiDe classes."""
    from hide.controllers.ddpg import Controller, ControllerConfig
    from hide.planners.planner import HiDePlanner, PlannerConfig

    torch.manual_seed(0)
    p = publish_layer(reg, "ball", HiDePlanner(PlannerConfig()))
    c = publish_layer(reg, "ball", Controller(ControllerConfig(obs_dim=4, action_dim=2,
                                                               observation=(("rot", 1), ("vx", 1), ("vy", 1),
                                                                            ("omega", 1))), seed=0))
    mazes = tmp_path / "corridor.maze"
    mazes.write_text(CORRIDOR)
    out = tmp_path / "eval.json"
    run = run_hide("eval", "--planner", "ball", "--controller", "ball", "--mazes", str(mazes), "--episodes", "2",
                   "--max-steps", "60", "--seed", "5", "--json", str(out), registry=reg.root)
    assert run.returncode == 0, run.stderr
    record = json.loads(out.read_text())
    assert record["episodes"] == 2 and 0.0 <= record["success_rate"] <= 1.0 and record["seed"] == 5
    assert record["successes"] == sum(r["success"] for r in record["records"])
    assert [(r["ref"], r["sha256"]) for r in record["resolved"]] == [("planner/ball@1", p.sha256),
                                                                     ("controller/ball@1", c.sha256)]
