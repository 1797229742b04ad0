"""The one validation vocabulary: the error types, the typed reads that raise them, and the
field schemas that settings tables are checked against.

Every message names where the bad value came from (the file, or ``<dict>``) and the key path
inside it (``light.direction``), so that the CLI can print it as one line. Scenes, the
approximation's settings and the reference's settings are all read through :class:`Checker`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, NoReturn, overload

#: The largest magnitude a scene number may have: float32 stays finite through the renderers'
#: products (σt · distance, irradiance · phase · albedo) well beyond it.
FLOAT_LIMIT = 1e15
#: The largest seed that a setting or a procedural generator accepts (unsigned 32 bits).
UINT32 = 2**32 - 1


class SceneError(ValueError):
    """Invalid scene input: ``"<file>: <key.path>: <problem>"``."""

    source: str | None  # "<dict>" where unknown; a SettingsError from a call has None

    def __init__(self, problem: str, key: str = "", source: str | None = None):
        self.problem = problem
        self.key = key
        self.source = source or "<dict>"
        where = f"{self.source}: {key}: " if key else f"{self.source}: "
        super().__init__(where + problem)


class SettingsError(SceneError):
    """Invalid renderer settings (a keyword argument, a CLI flag or a scene's ``[approx]`` /
    ``[reference]`` table): ``"<where>: <name>: <problem>"`` (no ``<where>`` for a call)."""

    def __init__(self, problem: str, name: str, source: str | None = None):
        ValueError.__init__(
            self, f"{source}: {name}: {problem}" if source else f"{name}: {problem}"
        )
        self.problem, self.key, self.source = problem, name, source

    @property
    def name(self) -> str:
        return self.key


class RenderError(SceneError):
    """A render of valid input that did not give a finite image (reported, never cached)."""


class Checker:
    """Typed reads out of a nested dict, raising ``error`` (:class:`SceneError` by default)
    with the key path."""

    def __init__(self, source: str | None, error: type = SceneError):
        self.source = source
        self.error = error

    def fail(self, key: str, problem: str) -> NoReturn:
        raise self.error(problem, key, self.source)

    def table(self, value: Any, key: str) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"must be a table, got {type(value).__name__}")
        return value

    def no_unknown(self, table: dict, allowed: Sequence[str], key: str, what: str = "key"):
        for name in table:
            if name not in allowed:
                path = f"{key}.{name}" if key else name
                self.fail(path, f"unknown {what} (allowed: {', '.join(sorted(allowed))})")

    def number(
        self,
        value: Any,
        key: str,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"must be a number, got {value!r}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            self.fail(key, f"must be finite, got {value!r}")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            self.fail(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
        if hi is not None and (x > hi or (hi_open and x == hi)):
            self.fail(key, f"must be {'<' if hi_open else '<='} {hi:g}, got {value!r}")
        if abs(x) > FLOAT_LIMIT:
            self.fail(
                key, f"must be within ±{FLOAT_LIMIT:g} (float32 renders overflow), got {value!r}"
            )
        return x

    def integer(
        self, value: Any, key: str, *, lo: float | None = None, hi: float | None = None
    ) -> int:
        bound = (
            ""
            if lo is None and hi is None
            else f" >= {lo}"
            if hi is None
            else f" <= {hi}"
            if lo is None
            else f" in [{lo}, {hi}]"
        )
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"must be an integer{bound}, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            self.fail(key, f"must be an integer{bound}, got {value!r}")
        return int(value)

    def integer_or(
        self, value: Any, key: str, words: Sequence[str], *, lo: float, hi: float
    ) -> int | str:
        """An integer in [lo, hi], or one of the strings ``words`` (e.g. "auto")."""
        if isinstance(value, str) and value in words:
            return value
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            self.fail(
                key,
                f"must be an integer in [{lo}, {hi}] or "
                f"{' or '.join(map(repr, words))}, got {value!r}",
            )
        return int(value)

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"must be true or false, got {value!r}")
        return value

    def string(self, value: Any, key: str, choices: Sequence[str] | None = None) -> str:
        if not isinstance(value, str):
            self.fail(key, f"must be a string, got {value!r}")
        if choices is not None and value not in choices:
            self.fail(key, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def choice(self, value: Any, key: str, choices: Sequence) -> Any:
        if not any(value == c and type(value) is type(c) for c in choices):
            self.fail(key, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    @overload
    def vector(
        self,
        value: Any,
        key: str,
        n: Literal[3] = 3,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        scalar_ok: bool = False,
        nonzero: bool = False,
    ) -> tuple[float, float, float]: ...

    @overload
    def vector(
        self,
        value: Any,
        key: str,
        n: Literal[2],
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        scalar_ok: bool = False,
        nonzero: bool = False,
    ) -> tuple[float, float]: ...

    @overload
    def vector(
        self,
        value: Any,
        key: str,
        n: int,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        scalar_ok: bool = False,
        nonzero: bool = False,
    ) -> tuple[float, ...]: ...

    def vector(
        self,
        value: Any,
        key: str,
        n: int = 3,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        scalar_ok: bool = False,
        nonzero: bool = False,
    ) -> tuple[float, ...]:
        """A list of ``n`` finite numbers in [lo, hi] (``scalar_ok``: one number, repeated) as
        a tuple of ``n`` floats; ``nonzero`` refuses the zero vector."""
        if scalar_ok and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value] * n
        if not isinstance(value, (list, tuple)) or len(value) != n:
            self.fail(key, f"must be a list of {n} numbers, got {_short(value)}")
        out = tuple(
            self.number(v, f"{key}[{i}]", lo=lo, hi=hi, lo_open=lo_open)
            for i, v in enumerate(value)
        )
        if nonzero and math.sqrt(sum(v * v for v in out)) < 1e-12:
            self.fail(key, "must not be the zero vector")
        return out

    def fields(
        self, table: dict, schema: dict[str, Field], prefix: str = "", what: str = "setting"
    ) -> dict:
        """Validate the entries of ``table`` that are present against ``schema`` (name → Field);
        unknown names fail. Returns the validated entries only (no defaults filled in)."""
        self.no_unknown(table, list(schema), prefix.rstrip("."), what)
        return {
            name: schema[name].read(self, value, prefix + name) for name, value in table.items()
        }


@dataclass(frozen=True)
class Field:
    """One setting: its kind, default, bounds or choices, and a one-line description.

    Kinds: ``int`` (with ``choices``: or one of those strings), ``number``, ``bool``,
    ``choice``, ``vector`` (``n`` numbers), ``table``.
    """

    kind: str
    default: Any = None
    doc: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple = ()
    n: int = 3

    def read(self, check: Checker, value: Any, key: str) -> Any:
        if self.kind == "int" and self.choices:
            assert self.lo is not None and self.hi is not None, "an int field with words has bounds"
            return check.integer_or(value, key, self.choices, lo=self.lo, hi=self.hi)
        if self.kind == "int":
            return check.integer(value, key, lo=self.lo, hi=self.hi)
        if self.kind == "number":
            return check.number(value, key, lo=self.lo, hi=self.hi)
        if self.kind == "bool":
            return check.boolean(value, key)
        if self.kind == "choice":
            return check.choice(value, key, self.choices)
        if self.kind == "vector":
            return check.vector(value, key, self.n, lo=self.lo, hi=self.hi)
        if self.kind == "string":  # a string field whose default is None may be unset again
            return None if value is None and self.default is None else check.string(value, key)
        raise AssertionError(f"unknown field kind {self.kind!r}")


@dataclass(frozen=True)
class Loader:
    """A registered generator or reader and the options it accepts (name → :class:`Field`).

    The entries of :data:`scenes.procedural.PROCEDURAL` (``make(resolution, options, rng)``)
    and :data:`scenes.readers.READERS` (``make(path, options)``) are Loaders; their options are
    validated by :func:`scenes.sources.check_options`.
    """

    make: Callable
    options: dict[str, Field] = field(default_factory=dict)


def defaults(schema: dict[str, Field]) -> dict:
    return {name: f.default for name, f in schema.items()}


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"
