"""References to registry entries: ``kind/name[@version|@alias]`` (contract).

``planner/ball@3`` is version 3, ``controller/arm@stable`` follows the alias ``stable``,
``planner/ball@latest`` means the highest published version. A **bare** ``planner/ball`` means
``@stable`` where the name has that alias and the highest version otherwise (``docs/composition.md``:
publishing never moves ``stable``; only ``hide alias`` and ``--promote`` do). Where the context fixes the
kind (``hide compose --planner ball``) the kind may be left out.

Names and aliases are single path components by construction (lower-case letters, digits, ``.``,
``_``, ``-``; starting with a letter or digit; at most 64 characters), so a reference can never
escape the registry root.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from hide.artifact import KINDS, ArtifactError

NAME_RE = re.compile(r"[a-z0-9][a-z0-9._-]{0,63}\Z")
"""ASCII only, matched to the very end (``\\Z``: ``$`` would also accept a trailing newline)."""
VERSION_RE = re.compile(r"[0-9]{1,9}\Z")
"""ASCII digits only: ``str.isdigit`` also accepts ``²`` and ``١``, which ``int`` reads (or fails on)."""
LATEST = "latest"
STABLE = "stable"
"""The alias a bare reference follows (where the name has it)."""


class RefError(ArtifactError):
    """A reference or name that is malformed (a usage error, exit code 2 in the CLI)."""


def validate_name(name: str, what: str = "name") -> str:
    """Return ``name`` if it is a valid registry name, else raise :class:`RefError` saying why."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise RefError(f"invalid {what} {name!r}: use 1-64 characters from a-z 0-9 . _ -, starting with a "
                       "letter or digit (no '/', '..', spaces or upper case)")
    return name


def validate_alias(alias: str) -> str:
    """Aliases follow the name rule, may not be all digits (those are versions) nor ``latest`` (computed)."""
    validate_name(alias, "alias")
    if VERSION_RE.match(alias):
        raise RefError(f"invalid alias {alias!r}: an all-digit alias would be read as a version number")
    if alias == LATEST:
        raise RefError("'latest' is not settable: it always means the highest published version")
    return alias


@dataclass(frozen=True)
class Ref:
    """A parsed reference. ``selector`` is an int version, an alias name, or ``"latest"``."""

    kind: str
    name: str
    selector: int | str = LATEST
    bare: bool = field(default=False, compare=False)
    """Written without a selector: resolves to ``@stable`` where that alias exists, else to ``@latest``."""

    @property
    def version(self) -> int | None:
        return self.selector if isinstance(self.selector, int) else None

    def __str__(self) -> str:
        return self.base if self.bare else f"{self.kind}/{self.name}@{self.selector}"

    @property
    def base(self) -> str:
        """``kind/name`` without a selector."""
        return f"{self.kind}/{self.name}"


def parse_ref(text: str, kind: str | None = None) -> Ref:
    """Parse ``[kind/]name[@version|@alias]``; ``kind`` is the context's kind (required if text has none).

    Raises :class:`RefError` naming the bad part and what would be accepted.
    """
    if not isinstance(text, str) or not text.strip():
        raise RefError("empty reference; expected kind/name[@version|@alias], e.g. planner/ball@3")
    raw = text
    if raw != raw.strip():
        raise RefError(f"reference {raw!r} has leading or trailing whitespace")
    body, sep, selector_text = raw.partition("@")
    if sep and not selector_text:
        raise RefError(f"reference {raw!r} ends with '@'; give a version number or an alias")
    if "/" in body:
        given_kind, _, name = body.partition("/")
        if given_kind not in KINDS:
            raise RefError(f"unknown kind {given_kind!r} in reference {raw!r}; expected one of "
                           f"{', '.join(KINDS)}")
        if kind is not None and given_kind != kind:
            raise RefError(f"expected a {kind} reference, got {raw!r}")
    else:
        if kind is None:
            raise RefError(f"reference {raw!r} needs a kind: write {KINDS[0]}/{body}, {KINDS[1]}/{body} or "
                           f"{KINDS[2]}/{body}")
        if kind not in KINDS:
            raise RefError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
        given_kind, name = kind, body
    validate_name(name)
    selector: int | str = LATEST
    if sep:
        if VERSION_RE.match(selector_text):
            selector = int(selector_text)
            if selector < 1:
                raise RefError(f"version must be >= 1 in {raw!r}")
        else:
            validate_name(selector_text, "alias")
            selector = selector_text
    return Ref(given_kind, name, selector, bare=not sep)
