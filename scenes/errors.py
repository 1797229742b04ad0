"""The one error type of the scene vocabulary, and the small checks that raise it.

Every message names where the bad value came from (the file, or ``<dict>``) and the key path
inside it (``light.direction``), so that the CLI can print it as one line.
"""

from __future__ import annotations

import math
from typing import Any, Sequence


class SceneError(ValueError):
    """Invalid scene input: ``"<file>: <key.path>: <problem>"``."""

    def __init__(self, problem: str, key: str = "", source: str | None = None):
        self.problem = problem
        self.key = key
        self.source = source or "<dict>"
        where = f"{self.source}: {key}: " if key else f"{self.source}: "
        super().__init__(where + problem)


class Checker:
    """Typed reads out of a nested dict, raising :class:`SceneError` with the key path."""

    def __init__(self, source: str | None):
        self.source = source

    def fail(self, key: str, problem: str):
        raise SceneError(problem, key, self.source)

    def table(self, value: Any, key: str) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"must be a table, got {type(value).__name__}")
        return value

    def no_unknown(self, table: dict, allowed: Sequence[str], key: str):
        for name in table:
            if name not in allowed:
                path = f"{key}.{name}" if key else name
                self.fail(path, f"unknown key (allowed: {', '.join(sorted(allowed))})")

    def number(self, value: Any, key: str, *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, hi_open: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"must be a number, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            self.fail(key, f"must be finite, got {value!r}")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            self.fail(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
        if hi is not None and (x > hi or (hi_open and x == hi)):
            self.fail(key, f"must be {'<' if hi_open else '<='} {hi:g}, got {value!r}")
        return x

    def integer(self, value: Any, key: str, *, lo: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"must be an integer, got {value!r}")
        if lo is not None and value < lo:
            self.fail(key, f"must be >= {lo}, got {value!r}")
        return int(value)

    def string(self, value: Any, key: str, choices: Sequence[str] | None = None) -> str:
        if not isinstance(value, str):
            self.fail(key, f"must be a string, got {value!r}")
        if choices is not None and value not in choices:
            self.fail(key, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def vector(self, value: Any, key: str, n: int = 3, *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, scalar_ok: bool = False,
               nonzero: bool = False) -> tuple[float, ...]:
        if scalar_ok and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value] * n
        if not isinstance(value, (list, tuple)) or len(value) != n:
            self.fail(key, f"must be a list of {n} numbers, got {value!r}")
        out = tuple(self.number(v, f"{key}[{i}]", lo=lo, hi=hi, lo_open=lo_open)
                    for i, v in enumerate(value))
        if nonzero and math.sqrt(sum(v * v for v in out)) < 1e-12:
            self.fail(key, "must not be the zero vector")
        return out


class SettingsError(ValueError):
    """Invalid renderer settings (a keyword argument, a CLI flag or a scene's ``[approx]`` /
    ``[reference]`` table): ``"<where>: <name>: <problem>"``."""

    def __init__(self, problem: str, name: str, source: str | None = None):
        self.problem, self.name, self.source = problem, name, source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{name}: {problem}")
