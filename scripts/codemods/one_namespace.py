#!/usr/bin/env python3
"""Codemod: the old top-level import names become the one ``hide`` namespace (docs/architecture.md).

    python scripts/codemods/one_namespace.py [ROOT] [--check]

ROOT defaults to the repository this script lives in; ``--check`` only lists the files it would change
(exit 1 if any). The repository keeps its folders; only the names under which Python imports them change:

    hide_registry/ -> hide            agents/ -> hide.agents         planners/ -> hide.planners
    controllers/   -> hide.controllers                               server/  -> hide.server

What it rewrites, in every tracked text file outside :data:`SKIP` (``models/`` and ``results/`` are
published or raw records and are never touched; nor are the history files):

* Python (``.py``): ``import``/``from`` statements (parsed with :mod:`ast`, so ``from agents import maze``
  and ``import agents.maze as m`` are both handled); the uses of a name an ``import agents...`` binds
  (``agents.maze.Layout`` -> ``hide.agents.maze.Layout``); dotted module paths inside strings, docstrings and
  comments (``"planners.planner:HiDePlanner"``, ``monkeypatch.setattr("agents.maze.X", ...)``, gymnasium
  entry points) — only where the path names a module that exists in the folders (or a moved one), so a
  variable such as ``server.url`` is left alone. Afterwards ``ruff check --select I --fix`` sorts the import
  blocks the rename reordered (ruff is the project's linter; ``known-first-party = ["hide"]`` in
  pyproject.toml).
* Model cards (``models/<kind>/<name>/<version>/README.md``): only the template's lines that quote module
  paths (the usage block's ``from ... import`` lines and the ``README.md`` line of "Files"), so that every
  card stays equal to what ``hide.cards.render_card`` makes from its manifest; the hashed files
  (``model.safetensors``, ``manifest.json``) are never opened for writing.
* Text (``.md``, ``.toml``, ``.sh``, ``.txt``, ``.cfg``, ``.yaml``; the comment lines of ``.maze`` files, which
  quote the module that wrote them): the same dotted module paths; in pyproject.toml the old names as
  ``[tool.setuptools.package-data]`` keys. Bare names in prose (`` `agents` ``, `` `hide_registry` ``) are left:
  whether they mean the folder or the package is for a reader to say.

Also applied: :data:`MOVED_MODULES` (old alias modules that no longer exist: ``hide_registry.hac`` ->
``hide.training.hac``) and :data:`MOVED_NAMES` (``Registry`` moved from ``store`` to ``registry``: a
``from hide_registry.store import Registry, default_root`` becomes two imports).

Exit status: 0 done, 1 (``--check``) something to rewrite, 2 a file could not be rewritten (left unchanged,
listed), 3 done but some lines are now longer than pyproject's ``line-length`` (listed: a docstring that
quotes ``agents.x`` grows by five characters; ruff can wrap imports, not prose).

Idempotent: the new names never match the old ones (``hide.agents.maze`` has no ``agents`` that is not
preceded by a dot), so a second run changes nothing. A file whose rewritten Python does not parse is left
unchanged and reported (exit 2).
"""

from __future__ import annotations

import argparse
import ast
import io
import re
import shutil
import subprocess
import sys
import tokenize
from collections.abc import Iterator
from pathlib import Path

TOPS: dict[str, str] = {
    "hide_registry": "hide",
    "agents": "hide.agents",
    "planners": "hide.planners",
    "controllers": "hide.controllers",
    "server": "hide.server",
}
"""Old top-level package (= the repository folder) -> its name under the one namespace."""

MOVED_MODULES: dict[str, str] = {
    "hide_registry.hac": "hide_registry.training.hac",
    "hide_registry.push_training": "hide_registry.training.push_training",
    "hide_registry.checkpoint": "hide_registry.training.checkpoint",
    "hide_registry.training_export": "hide_registry.training.export",
}
"""Old module paths that were aliases of moved modules (removed): old -> the module's (old-style) path."""

MOVED_NAMES: dict[tuple[str, str], str] = {
    ("hide_registry.store", "Registry"): "hide_registry.registry",
}
"""(old module, name) -> the (old-style) module that defines the name now."""

SKIP: tuple[str, ...] = ("models/", "results/", "runs/", "build/", ".venv/", "scripts/codemods/", "CHANGELOG.md",
                         "research/history.md", "tests/test_codemod_one_namespace.py")
"""Path prefixes never rewritten: published artifacts, raw results, history, this codemod's own tables."""

TEXT_SUFFIXES = {".md", ".toml", ".sh", ".txt", ".cfg", ".ini", ".yaml", ".yml"}

_DOTTED = re.compile(r"(?<![\w./\\-])(?:" + "|".join(TOPS) + r")(?:\.[A-Za-z_]\w*)+")
"""An old top-level name followed by at least one ``.part``, not itself part of a longer dotted name or path."""
_NAME_AS = r"\w+(?:[ \t]+as[ \t]+\w+)?"
_FROM_IMPORT_TEXT = re.compile(r"(\bfrom[ \t]+)((?:" + "|".join(TOPS) + r")(?:\.\w+)*)[ \t]+import[ \t]+("
                               + _NAME_AS + r"(?:,[ \t]*" + _NAME_AS + r")*)")
"""``from agents.maze import Layout, validate`` quoted in text (docs, card templates, strings)."""
_ARTICLE = re.compile(r"""\b([Aa])n ([`'"~:]*)hide\.""")
"""``an agents.maze.Layout`` became ``an hide.agents...``: the article follows the new name."""
_CARD_TEMPLATE_LINE = re.compile(r"^(?:from |import |- `README\.md`: this card)")
"""The lines of a model card that its template writes with module paths (``hide.cards``), never manifest text."""
_PACKAGE_DATA_KEY = re.compile(r"^(" + "|".join(TOPS) + r")(\s*=)", re.M)


# -------------------------------------------------------------------------------------------------
# names
# -------------------------------------------------------------------------------------------------
def old_modules(root: Path) -> set[str]:
    """Every importable old dotted name the folders hold (packages and modules), plus the moved aliases."""
    found: set[str] = set(MOVED_MODULES)
    for top in TOPS:
        folder = root / top
        if not (folder / "__init__.py").is_file():
            continue
        for path in folder.rglob("*.py"):
            rel = path.relative_to(root).with_suffix("")
            if any(part.startswith(".") or part == "__pycache__" for part in rel.parts):
                continue
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            if all(p.isidentifier() for p in parts):
                found.add(".".join(parts))
    return found


class Renamer:
    """Maps old dotted paths (``agents.maze.Layout``) to their new ones (``hide.agents.maze.Layout``)."""

    def __init__(self, modules: set[str]) -> None:
        self.modules = modules

    def module_prefix(self, dotted: str) -> str | None:
        """The longest prefix of ``dotted`` that is an old module, or None."""
        parts = dotted.split(".")
        for n in range(len(parts), 0, -1):
            candidate = ".".join(parts[:n])
            if candidate in self.modules:
                return candidate
        return None

    def rename(self, dotted: str) -> str | None:
        """The new path of an old dotted path, or None when it names no known module (left as it is)."""
        module = self.module_prefix(dotted)
        if module is None:
            return None
        rest = dotted[len(module):]
        module = MOVED_MODULES.get(module, module)
        attr = rest[1:].split(".", 1)[0] if rest else ""
        if attr and (module, attr) in MOVED_NAMES:
            module = MOVED_NAMES[(module, attr)]
        return self.top(module) + rest

    @staticmethod
    def top(module: str) -> str:
        """Swap the top-level name of an (old-style) module path."""
        head, dot, tail = module.partition(".")
        return TOPS[head] + dot + tail

    def from_import(self, module: str, names: list[tuple[str, str | None]]) -> list[tuple[str, list[str]]]:
        """``from module import names`` as (new module, imported names) groups: one, unless some names moved
        to another module (:data:`MOVED_NAMES`, :data:`MOVED_MODULES`). ``names``: (name, alias or None)."""
        groups: dict[str, list[str]] = {}
        for name, alias in names:
            full = f"{module}.{name}"
            if full in MOVED_MODULES:  # ``from hide_registry import hac`` -> ``from hide.training import hac``
                parent, _, leaf = MOVED_MODULES[full].rpartition(".")
                target, spelled = self.top(parent), leaf + (f" as {alias}" if alias else
                                                            "" if leaf == name else f" as {name}")
            elif (module, name) in MOVED_NAMES:
                target, spelled = self.top(MOVED_NAMES[(module, name)]), name + (f" as {alias}" if alias else "")
            else:
                target = self.top(MOVED_MODULES.get(module, module))
                spelled = name + (f" as {alias}" if alias else "")
            groups.setdefault(target, []).append(spelled)
        return list(groups.items())

    def in_text(self, text: str, masked: list[tuple[int, int]] | None = None) -> str:
        """Every old dotted module path in free text renamed (outside the ``masked`` spans); a quoted
        ``from OLD import A, B`` follows names that moved (into two lines if they part ways)."""
        def skip(match: re.Match[str]) -> bool:
            return bool(masked) and any(a <= match.start() < b for a, b in masked or [])

        def sub_from(match: re.Match[str]) -> str:
            module = match.group(2)
            if skip(match) or self.module_prefix(module) != module:
                return match.group(0)
            names = []
            for part in match.group(3).split(","):
                name, _, alias = part.strip().partition(" as ")
                names.append((name.strip(), alias.strip() or None))
            indent = re.match(r"[ \t]*", text[text.rfind("\n", 0, match.start()) + 1:]).group(0)
            lines = [f"from {target} import {', '.join(spelled)}"
                     for target, spelled in self.from_import(module, names)]
            return ("\n" + indent).join(lines)

        def sub(match: re.Match[str]) -> str:
            # ``server.url`` in free text is more likely a variable than the package's attribute: a path whose
            # only module is a generic top-level name stays (``hide_registry.x`` cannot be anything else).
            if skip(match) or (self.module_prefix(match.group(0)) in TOPS and not match.group(0).startswith(
                    "hide_registry.")):
                return match.group(0)
            new = self.rename(match.group(0))
            return match.group(0) if new is None else new

        new = _DOTTED.sub(sub, _FROM_IMPORT_TEXT.sub(sub_from, text))
        return new if new == text else _ARTICLE.sub(r"\1 \2hide.", new)


# -------------------------------------------------------------------------------------------------
# Python sources
# -------------------------------------------------------------------------------------------------
class _Offsets:
    """(line, column) of :mod:`ast` (UTF-8 byte columns) or :mod:`tokenize` (characters) -> string index."""

    def __init__(self, source: str) -> None:
        self.lines = source.splitlines(keepends=True)
        self.starts = [0]
        for line in self.lines:
            self.starts.append(self.starts[-1] + len(line))

    def from_ast(self, lineno: int, byte_col: int) -> int:
        line = self.lines[lineno - 1] if lineno - 1 < len(self.lines) else ""
        return self.starts[lineno - 1] + len(line.encode("utf-8")[:byte_col].decode("utf-8"))

    def from_token(self, lineno: int, col: int) -> int:
        return self.starts[lineno - 1] + col


def _fstring_fields(token: str) -> list[tuple[int, int]]:
    """Spans of the ``{...}`` replacement fields of an f-string token (their code is not free text)."""
    spans, depth, start, i = [], 0, 0, 0
    while i < len(token):
        ch = token[i]
        if ch == "{" and depth == 0 and token[i:i + 2] == "{{":
            i += 2
            continue
        if ch == "{":
            if depth == 0:
                start = i
            depth += 1
        elif ch == "}" and depth:
            depth -= 1
            if depth == 0:
                spans.append((start, i + 1))
        i += 1
    return spans


def rewrite_python(source: str, renamer: Renamer) -> str:
    """The source with every old import name renamed (see the module docstring)."""
    tree = ast.parse(source)
    at = _Offsets(source)
    edits: list[tuple[int, int, str]] = []
    bound: set[str] = set()  # old top-level names an ``import agents...`` (no ``as``) binds in this file
    parents: dict[ast.AST, ast.AST] = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                head = alias.name.split(".", 1)[0]
                if head not in TOPS:
                    continue
                new = renamer.rename(alias.name) or renamer.top(alias.name)
                start = at.from_ast(alias.lineno, alias.col_offset)
                edits.append((start, start + len(alias.name), new))
                if alias.asname is None:
                    bound.add(head)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".", 1)[0] not in TOPS:
                continue
            start = at.from_ast(node.lineno, node.col_offset)
            end = at.from_ast(node.end_lineno or node.lineno, node.end_col_offset or 0)
            groups = renamer.from_import(node.module, [(a.name, a.asname) for a in node.names])
            if len(groups) > 1 or groups[0][0] != renamer.top(MOVED_MODULES.get(node.module, node.module)) or any(
                    f"{node.module}.{a.name}" in MOVED_MODULES for a in node.names):
                indent = " " * node.col_offset
                edits.append((start, end, ("\n" + indent).join(
                    f"from {target} import {', '.join(spelled)}" for target, spelled in groups)))
            else:
                segment = source[start:end]
                match = re.match(r"from\s+([\w.]+)", segment)
                if match is None or match.group(1) != node.module:
                    raise ValueError(f"line {node.lineno}: cannot locate the module of {segment!r}")
                edits.append((start + match.start(1), start + match.end(1), groups[0][0]))

    for node in ast.walk(tree):  # uses of a bound old name: the whole dotted chain, so moved modules map too
        if not (isinstance(node, ast.Name) and node.id in bound and isinstance(node.ctx, ast.Load)):
            continue
        chain: ast.AST = node
        while isinstance(parents.get(chain), ast.Attribute) and parents[chain].value is chain:  # type: ignore[attr-defined]
            chain = parents[chain]
        start = at.from_ast(chain.lineno, chain.col_offset)  # type: ignore[attr-defined]
        end = at.from_ast(chain.end_lineno, chain.end_col_offset)  # type: ignore[attr-defined]
        text = source[start:end]
        new = renamer.rename(text) if re.fullmatch(r"[\w.]+", text) else None
        if new is None:  # a chain that is not a plain dotted path (or names no module): the name alone
            start, end, new = (at.from_ast(node.lineno, node.col_offset),
                               at.from_ast(node.end_lineno or node.lineno, node.end_col_offset or 0),
                               TOPS[node.id])
        edits.append((start, end, new))

    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    free_text = {tokenize.STRING, tokenize.COMMENT} | {getattr(tokenize, "FSTRING_MIDDLE", tokenize.STRING)}
    for tok in tokens:
        if tok.type not in free_text:
            continue
        masked = None
        if tok.type == tokenize.STRING:
            prefix = re.match(r"[A-Za-z]*", tok.string).group(0).lower()
            masked = _fstring_fields(tok.string) if "f" in prefix else None
        new = renamer.in_text(tok.string, masked)
        if new != tok.string:
            start = at.from_token(*tok.start)
            edits.append((start, start + len(tok.string), new))

    edits.sort()
    for (a0, a1, _), (b0, _, _) in zip(edits, edits[1:], strict=False):
        if b0 < a1:
            raise ValueError(f"overlapping edits at offsets {a0}-{a1} and {b0}")
    out = source
    for start, end, new in reversed(edits):
        out = out[:start] + new + out[end:]
    return out


# -------------------------------------------------------------------------------------------------
# text files
# -------------------------------------------------------------------------------------------------
def rewrite_text(path: Path, text: str, renamer: Renamer) -> str:
    if is_model_card(path):
        return "".join(renamer.in_text(line) if _CARD_TEMPLATE_LINE.match(line) else line
                       for line in text.splitlines(keepends=True))
    if path.suffix == ".maze":  # only comment lines (``; written by agents.layouts...``)
        return "".join(renamer.in_text(line) if line.lstrip().startswith(";") else line
                       for line in text.splitlines(keepends=True))
    out = renamer.in_text(text)
    if path.name == "pyproject.toml":
        out = _rename_package_data_keys(out)
    return out


def is_model_card(path: Path) -> bool:
    """``<registry>/<kind>/<name>/<version>/README.md`` beside a ``manifest.json``."""
    return path.name == "README.md" and path.parent.name.isdigit() and (path.parent / "manifest.json").is_file()


def _rename_package_data_keys(text: str) -> str:
    match = re.search(r"^\[tool\.setuptools\.package-data\]\n(.*?)(?=^\[|\Z)", text, re.M | re.S)
    if match is None:
        return text
    table = _PACKAGE_DATA_KEY.sub(lambda m: f'"{TOPS[m.group(1)]}"{m.group(2)}', match.group(1))
    return text[:match.start(1)] + table + text[match.end(1):]


# -------------------------------------------------------------------------------------------------
# driver
# -------------------------------------------------------------------------------------------------
def candidate_files(root: Path) -> Iterator[Path]:
    """Tracked and untracked-but-not-ignored files (git), else every file under ``root``."""
    try:
        listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                                cwd=root, capture_output=True, check=True).stdout.decode().split("\0")
        paths = sorted({root / p for p in listed if p})
    except (OSError, subprocess.CalledProcessError):
        paths = sorted(p for p in root.rglob("*") if p.is_file())
    for path in paths:
        rel = path.relative_to(root).as_posix()
        if path.is_symlink() or not path.is_file() or (rel.startswith(SKIP) and not is_model_card(path)):
            continue
        if path.suffix == ".py" or path.suffix in TEXT_SUFFIXES or path.suffix == ".maze":
            yield path


def run(root: Path, check: bool = False) -> tuple[list[Path], list[str]]:
    """Rewrite ``root`` in place (or with ``check`` only report): the changed files and the errors."""
    changed, errors, _ = rewrite_tree(root, check)
    return changed, errors


def rewrite_tree(root: Path, check: bool = False) -> tuple[list[Path], list[str], list[str]]:
    """:func:`run`, plus the lines the rename made longer than the project's line length (``path:line``)."""
    renamer = Renamer(old_modules(root))
    changed, errors, before = [], [], {}
    for path in candidate_files(root):
        text = path.read_text(encoding="utf-8")
        try:
            new = rewrite_python(text, renamer) if path.suffix == ".py" else rewrite_text(path, text, renamer)
            if path.suffix == ".py":
                ast.parse(new)
        except (SyntaxError, ValueError) as exc:
            errors.append(f"{path.relative_to(root)}: {exc}")
            continue
        if new != text:
            changed.append(path)
            before[path] = text
            if not check:
                path.write_text(new, encoding="utf-8")
    if changed and not check:
        _sort_imports(root, [p for p in changed if p.suffix == ".py"])
    limit = _line_length(root)
    too_long = [] if check else [
        f"{path.relative_to(root)}:{n}" for path in changed if path.suffix == ".py"
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if len(line) > limit and line not in before[path].splitlines()]
    return changed, errors, too_long


def _line_length(root: Path) -> int:
    match = re.search(r"^line-length\s*=\s*(\d+)", (root / "pyproject.toml").read_text(encoding="utf-8")
                      if (root / "pyproject.toml").is_file() else "", re.M)
    return int(match.group(1)) if match else 120


def _sort_imports(root: Path, files: list[Path]) -> None:
    """``ruff check --select I --fix``: the rename reorders first-party imports (``agents`` -> ``hide.agents``)."""
    if not files:
        return
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(ruff).exists() and shutil.which(ruff) is None:
        raise SystemExit("ruff is needed to sort the rewritten imports: pip install ruff (the test extra has it)")
    subprocess.run([ruff, "check", "--quiet", "--select", "I", "--fix", "--exit-zero",
                    *[str(p) for p in files]], cwd=root, check=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    parser.add_argument("root", nargs="?", type=Path, default=Path(__file__).resolve().parents[2])
    parser.add_argument("--check", action="store_true", help="list the files that would change; exit 1 if any")
    args = parser.parse_args(argv)
    root = args.root.resolve()
    changed, errors, too_long = rewrite_tree(root, check=args.check)
    for path in changed:
        print(("would rewrite " if args.check else "rewrote ") + str(path.relative_to(root)))
    for error in errors:
        print(f"error (left unchanged): {error}", file=sys.stderr)
    for where in too_long:
        print(f"too long now (ruff E501; wrap it by hand): {where}", file=sys.stderr)
    print(f"{len(changed)} file(s) {'to rewrite' if args.check else 'rewritten'}, {len(errors)} error(s), "
          f"{len(too_long)} line(s) made too long")
    if errors:
        return 2
    if too_long:
        return 3
    return 1 if (args.check and changed) else 0


if __name__ == "__main__":
    sys.exit(main())
