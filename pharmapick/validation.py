"""What a config field allows, declared once next to the field, and the check of a whole config against it.

A dataclass field states its range or its choices where it is declared::

    batch_size: int = setting(64, ge=1)  # and its docstring below, as for any field
    segmentation: str = setting("geometric", choices=SEGMENTATION_MODES)

:func:`validate` walks a dataclass instance (nested dataclasses included) and returns one :class:`Violation` per
bad value, each one line naming the dotted key, the value and what is allowed (``trainer.batch_size=0: must be
>= 1``). Every float must be finite, declared or not. Rules that tie fields together live in the dataclass as a
``constraints()`` method yielding violations keyed relative to it; they run once its own fields are valid. Choices
kept in a registry are given as a callable returning it, read at check time, so the registry stays the only list.

For command-line tools: :class:`OneLineParser` (argparse errors on one line, exit status 2), :func:`option` (an
argument's default and checked type taken from a dataclass field) and :func:`checked` / :func:`path_type`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple, NoReturn

__all__ = [
    "Allowed",
    "OneLineParser",
    "Violation",
    "checked",
    "config_from_any",
    "first_violation",
    "option",
    "path_type",
    "require_valid",
    "setting",
    "show",
    "validate",
]

_KEY = "pharmapick.allowed"
PATH_KINDS = ("exists", "file", "dir", "output_dir", "output_file")
"""``exists``: a file or directory; ``file`` / ``dir``: an existing one of that kind; ``output_dir``: a directory
or a new path; ``output_file``: anything but an existing directory."""


def show(value: Any) -> str:
    """A value as the user writes it on the command line (``null``, ``true``, ``[1,2]``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list | tuple):
        return "[" + ",".join(show(v) for v in value) + "]"
    return str(value)


class Violation(NamedTuple):
    """One bad value: its dotted key, the value and what is allowed."""

    key: str
    value: Any
    allowed: str

    def __str__(self) -> str:
        return f"{self.key}={show(self.value)}: {self.allowed}"

    def under(self, prefix: str) -> Violation:
        """The same violation with its key below ``prefix``."""
        return self._replace(key=f"{prefix}.{self.key}") if prefix else self


def _number(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


@dataclasses.dataclass(frozen=True)
class Allowed:
    """What a field accepts. Bounds apply to a number or to every entry of a sequence; None always passes (whether
    a field may be None is its type's business, which OmegaConf checks)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple | Callable[[], Iterable] | None = None
    """The valid values, or a callable returning the registry that holds them."""
    length: int | None = None
    """A sequence: exactly this many entries."""
    ordered: bool = False
    """A sequence: non-decreasing (a ``[low, high]`` range)."""
    power_of_two: bool = False
    path: str | None = None
    """A path of one of :data:`PATH_KINDS`."""
    suffix: str | None = None
    """A path: its file name ends in this (``.png``)."""
    integer: bool = False
    """A whole number (for a field whose type admits words too, see ``also``)."""
    also: tuple = ()
    """Words accepted besides the numbers the bounds allow (``collector.workers``: ``auto``)."""

    def options(self) -> tuple:
        """The valid values (the registry's, read now)."""
        opts = self.choices() if callable(self.choices) else self.choices
        return tuple(opts or ())

    def bounds(self) -> str | None:
        """``>= 1``, ``in [0, 1]``, ``in (0, 90)``, ... (None: any finite number)."""
        low = ("[", self.ge) if self.ge is not None else ("(", self.gt) if self.gt is not None else None
        high = (self.le, "]") if self.le is not None else (self.lt, ")") if self.lt is not None else None
        if low and high:
            return f"in {low[0]}{_number(low[1])}, {_number(high[0])}{high[1]}"
        if low:
            return f"{'>=' if low[0] == '[' else '>'} {_number(low[1])}"
        if high:
            return f"{'<=' if high[1] == ']' else '<'} {_number(high[0])}"
        return None

    def _number_problem(self, x: Any) -> str | None:
        if isinstance(x, bool) or not isinstance(x, int | float):
            return "must be a number"
        if not math.isfinite(x):
            return "must be a finite number"
        ok = (
            (self.ge is None or x >= self.ge)
            and (self.gt is None or x > self.gt)
            and (self.le is None or x <= self.le)
            and (self.lt is None or x < self.lt)
        )
        if not ok:
            return f"must be {self.bounds()}"
        if self.integer and not isinstance(x, int):
            return "must be a whole number"
        if self.power_of_two and (not isinstance(x, int) or x < 1 or x & (x - 1)):
            return "must be a power of two (1, 2, 4, ...)"
        return None

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not allowed (None: it is)."""
        if self.also:  # a number or one of these words, nothing else (the field's type admits anything)
            if isinstance(value, str) and value in self.also:
                return None
            if value is None or isinstance(value, bool | str) or not isinstance(value, int | float):
                return f"must be a number {self.bounds()} or {', '.join(self.also)}"
        if value is None:
            return None
        if self.path is not None:
            if self.suffix is not None and not str(value).endswith(self.suffix):
                return f"must end in {self.suffix}"
            return path_problem(value, self.path)
        if self.choices is not None:
            opts = self.options()
            return None if value in opts else f"must be one of {', '.join(show(o) for o in opts)}"
        if isinstance(value, str):
            return None if self.bounds() is None and not self.power_of_two else "must be a number"
        if isinstance(value, list | tuple):
            if self.length is not None and len(value) != self.length:
                return f"must have {self.length} entries"
            for v in value:
                problem = self._number_problem(v)
                if problem is not None:
                    return f"every entry {problem}"
            if self.ordered and any(a > b for a, b in zip(value, value[1:], strict=False)):
                return "must be [low, high] with low <= high"
            return None
        return self._number_problem(value)


def setting(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING, **allowed: Any) -> Any:
    """A dataclass field with its default and what it allows (the keywords of :class:`Allowed`)."""
    return dataclasses.field(default=default, default_factory=default_factory, metadata={_KEY: Allowed(**allowed)})


def allowed(field: dataclasses.Field) -> Allowed | None:
    """What a dataclass field declared with :func:`setting` allows (None: undeclared)."""
    return field.metadata.get(_KEY)


def _floats_finite(value: Any) -> bool:
    items = value if isinstance(value, list | tuple) else [value]
    return all(math.isfinite(v) for v in items if isinstance(v, float))


def validate(obj: Any, prefix: str = "") -> list[Violation]:
    """Every violation in dataclass instance ``obj`` and the dataclasses in it, keys below ``prefix``."""
    found: list[Violation] = []
    names = [f.name for f in dataclasses.fields(obj)]
    for extra in sorted(set(vars(obj)) - set(names)):  # e.g. OmegaConf.to_object of a config with ``+key=...``
        allowed_keys = f"unknown key; {type(obj).__name__} has {', '.join(names)}"
        found.append(Violation(extra, vars(obj)[extra], allowed_keys).under(prefix))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            found += [v.under(prefix) for v in validate(value, f.name)]
            continue
        rule = allowed(f)
        problem = rule.problem(value) if rule is not None else None
        if problem is None and not _floats_finite(value):
            problem = "must be a finite number"
        if problem is not None:
            found.append(Violation(f.name, value, problem).under(prefix))
    constraints = getattr(obj, "constraints", None)
    if not found and callable(constraints):  # cross-field rules read valid fields only
        found += [v.under(prefix) for v in constraints()]
    return found


def first_violation(obj: Any, prefix: str = "") -> Violation | None:
    """The first violation in ``obj`` (None: it is valid)."""
    return next(iter(validate(obj, prefix)), None)


class ConfigError(ValueError):
    """A config value that its schema does not allow (one line: ``key=value: what is allowed``)."""


def require_valid(obj: Any, prefix: str = "") -> None:
    """Raise a one-line :class:`ConfigError` for the first violation in ``obj``."""
    problem = first_violation(obj, prefix)
    if problem is not None:
        raise ConfigError(str(problem))


def path_problem(value: Any, kind: str) -> str | None:
    """Why ``value`` is not a path of ``kind`` (one of :data:`PATH_KINDS`; None: it is)."""
    p = Path(str(value)).expanduser()
    if kind in ("exists", "file", "dir") and not p.exists():
        return "does not exist"
    if kind == "file" and not p.is_file():
        return "is not a file"
    if kind == "dir" and not p.is_dir():
        return "is not a directory"
    if kind in ("exists", "file", "dir"):
        return None
    if kind == "output_dir":
        return "exists and is not a directory" if p.exists() and not p.is_dir() else None
    if kind == "output_file":
        return "is a directory; must be a file name" if p.is_dir() else None
    raise ValueError(f"unknown path kind {kind!r}; valid: {', '.join(PATH_KINDS)}")


# ------------------------------------------------------------------------------------------- command lines
class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr (``error: ...``) and exit status 2; its subparsers
    are of the same class."""

    def error(self, message: str) -> NoReturn:
        """Print ``error: message (PROG --help)`` and exit 2 (argparse prints the usage block first)."""
        self.exit(2, f"error: {' '.join(message.split())} ({self.prog} --help)\n")

    def add_progress_option(self) -> None:
        """``--quiet``: no progress bar (``args.quiet``)."""
        self.add_argument("--quiet", action="store_true", help="no progress bar")

    def parse_or_status(self, argv: list[str] | None = None) -> argparse.Namespace | int:
        """The parsed arguments, or the exit status (0 after ``--help``, 2 after an error) for ``main`` to return."""
        try:
            return self.parse_args(argv)
        except SystemExit as done:
            return int(done.code or 0)


def checked(kind: type, rule: Allowed) -> Callable[[str], Any]:
    """An argparse ``type``: parse the text as ``kind`` and check it against ``rule`` (text that is not a ``kind``
    may still be one of ``rule.also``'s words)."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            if not rule.also:
                article = "an" if kind is int else "a"
                raise argparse.ArgumentTypeError(f"{text!r} is not {article} {kind.__name__}") from None
            value = text  # one of the rule's words, or what it says it allows
        problem = rule.problem(value)
        if problem is not None:
            raise argparse.ArgumentTypeError(f"{text}: {problem}")
        return value

    parse.__name__ = kind.__name__
    return parse


def path_type(kind: str, suffix: str | None = None) -> Callable[[str], Path]:
    """An argparse ``type`` for a path of ``kind`` (one of :data:`PATH_KINDS`), ending in ``suffix`` if given."""
    return checked(Path, Allowed(path=kind, suffix=suffix))


def option(cls: type, name: str, **kwargs: Any) -> dict:
    """``add_argument`` keywords for field ``name`` of dataclass ``cls``: its default and a type that parses the
    text and checks it against the field's declared range or choices (``kwargs`` add to or replace them)."""
    field = {f.name: f for f in dataclasses.fields(cls)}[name]
    default = field.default if field.default is not dataclasses.MISSING else field.default_factory()
    rule = allowed(field) or Allowed()
    kind = (int if rule.integer else float) if rule.also else type(default)  # a word or a number: parse a number
    out: dict[str, Any] = {"default": default, "type": checked(kind, rule)}
    if rule.choices is not None:
        out["metavar"] = "{" + ",".join(str(o) for o in rule.options()) + "}"
    out = {**out, **kwargs}
    limits = f"; {rule.bounds()}" if rule.bounds() else ""
    out["help"] = f"{out['help']} " if "help" in out else ""
    out["help"] += f"(default %(default)s{limits}; the config's {cls.__name__}.{name})"
    return out


def config_from_any(cls: type, value: Any, what: str) -> Any:
    """A dataclass config ``cls`` from an instance (as it is), a dict of its fields (lists as tuples; unknown keys: a
    one-line ValueError naming ``what``'s options) or None (the defaults)."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    d = dict(value)
    valid = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(d) - valid)
    if bad:
        raise ValueError(f"unknown {what} option(s) {bad}; valid options: {', '.join(sorted(valid))}")
    for k in valid:
        if isinstance(d.get(k), list | tuple):
            d[k] = tuple(d[k])
    return cls(**d)


def typed_config(schema: type, node: Any) -> Any:
    """``node`` (a config mapping, e.g. as a checkpoint stores it; None: the defaults) as ``schema``'s dataclass."""
    from omegaconf import OmegaConf

    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schema), node or {}))


def asks_for_help(argv: list[str], doc: str | None) -> bool:
    """``-h``/``--help`` among a key=value command's ``argv``: its usage ``doc`` is printed (the command exits 0)."""
    if not {"-h", "--help"} & set(argv):
        return False
    print((doc or "").strip())
    return True


def fields_of(obj: Any) -> Iterator[tuple[str, dataclasses.Field, Any]]:
    """(dotted key, field, value) of every non-dataclass field in ``obj``, nested dataclasses walked."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            for key, sub, v in fields_of(value):
                yield f"{f.name}.{key}", sub, v
        else:
            yield f.name, f, value
