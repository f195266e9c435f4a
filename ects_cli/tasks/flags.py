"""Command-line flags declared on the fields of the options dataclasses.

Each flag is written once, beside the field it sets and its default: its name, help, value
kind, range and choices. ``commands._common.flag_options`` turns them into click options,
``commands._common.options_from`` the parsed values back into the dataclass, and the CLI
tests check every default through the same declarations. Plain data: no click here (the
tasks layer does not know the command line's library).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Iterator

from ..errors import UsageError

#: the metadata key of a field's Flag
FLAG = "flag"
#: the metadata key of a nested options dataclass's flags: {its field name: Flag}
NESTED = "flags"
#: value kinds a Flag can name (``commands._common.KINDS`` gives each its click type)
KINDS = ("positive", "non_negative", "count", "non_negative_int", "candidates", "tabu_size",
         "workers", "seed", "names")


@dataclass(frozen=True)
class Flag:
    """How one option field shows on the command line."""

    help: str
    """The help text of ``--help``."""
    name: str | None = None
    """The option's name without '--' (default: the field's name, '_' as '-')."""
    param: str | None = None
    """The parsed value's key (default: the field's name)."""
    kind: str | None = None
    """A value kind of ``KINDS`` ('names': a comma-separated list into a tuple); None: a
    string, a choice, a bounded float or a switch (from the other fields and the default)."""
    choices: tuple[str, ...] | None = None
    bounds: tuple[float | None, float | None, bool, bool] | None = None
    """A finite float in (min, max, min_open, max_open)."""
    metavar: str | None = None
    show_default: bool = True
    off: str | None = None
    """A switch's negative name ('no-polish' gives --polish/--no-polish); None: a plain flag."""
    also: tuple[str, ...] = ()
    """Other fields (dotted: 'ects.objective') that take the same value."""

    def __post_init__(self) -> None:
        if self.kind is not None and self.kind not in KINDS:
            raise ValueError(f"flag kind must be one of {KINDS}")


def flag(default: Any, help: str, **how: Any) -> Any:
    """A dataclass field with ``default`` shown on the command line as ``Flag(help, **how)``."""
    return field(default=default, metadata={FLAG: Flag(help, **how)})


@dataclass(frozen=True)
class FlagField:
    """One flag of an options dataclass: the field it sets (dotted for a nested one), its
    Flag and the default of the dataclass."""

    path: str
    flag: Flag
    default: Any

    @property
    def param(self) -> str:
        """The parsed value's key (click's parameter name)."""
        return self.flag.param or self.path.rsplit(".", 1)[-1]

    @property
    def option(self) -> str:
        """``--name`` on the command line."""
        return "--" + (self.flag.name or self.path.rsplit(".", 1)[-1].replace("_", "-"))


def flag_fields(cls: type) -> dict[str, FlagField]:
    """Every flag of the options dataclass ``cls`` (nested ones too), keyed by param."""
    defaults = cls()
    return {f.param: f for f in _walk(cls, defaults)}


def _walk(cls: type, defaults: Any) -> Iterator[FlagField]:
    for f in dataclasses.fields(cls):
        if FLAG in f.metadata:
            yield FlagField(f.name, f.metadata[FLAG], getattr(defaults, f.name))
        for sub, sub_flag in f.metadata.get(NESTED, {}).items():
            yield FlagField(f"{f.name}.{sub}", sub_flag, getattr(getattr(defaults, f.name), sub))


def options_from(cls: type, values: dict[str, Any]) -> Any:
    """The ``cls`` options of parsed flag ``values`` (keyed by param; a flag not in
    ``values`` keeps its default). A nested dataclass is the default one with its flags'
    values replaced."""
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for f in flag_fields(cls).values():
        if f.param not in values:
            continue
        value = values[f.param]
        if f.flag.kind == "names":
            value = tuple(k.strip() for k in value.split(",") if k.strip())
        for path in (f.path, *f.flag.also):
            outer, _, inner = path.partition(".")
            if inner:
                nested.setdefault(outer, {})[inner] = value
            else:
                top[outer] = value
    defaults = cls()
    for outer, changes in nested.items():
        top[outer] = dataclasses.replace(getattr(defaults, outer), **changes)
    return cls(**top)


def check_choices(options: Any, *names: str) -> None:
    """Refuse a value of the fields ``names`` outside its Flag's choices, in that order
    (UsageError naming the field and the choices; None passes: not given)."""
    declared = {f.name: f.metadata[FLAG] for f in dataclasses.fields(options) if FLAG in f.metadata}
    for name in names:
        value, choices = getattr(options, name), declared[name].choices or ()
        if value is not None and value not in choices:
            *head, last = [repr(c) for c in choices]
            raise UsageError(f"{name} must be {', '.join(head)} or {last}")
