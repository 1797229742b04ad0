"""The house rules, checked: ``python tools/check_house.py`` (exit 1 and one line per breach).

- imports point one way: each package imports only the packages below it (:data:`ALLOWED`), and
  inside ``reports/`` each room only the rooms below it;
- no import circle between modules (function-level imports included);
- no module over :data:`MAX_MODULE` lines and no function over :data:`MAX_FUNCTION` lines
  (its docstring not counted) outside ``tests/`` (the integrator's sampling loop excepted:
  :data:`LONG_FUNCTIONS`);
- no import of another package's ``_private`` name (``tests/`` included).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = (
    "scenes",
    "approx",
    "reference",
    "peers",
    "learn",
    "reports",
    "volumelight",
    "tests",
    "tools",
)
#: package (or reports' room) → what it may import of ours.
ALLOWED = {
    "scenes": set(),
    "approx": {"scenes"},
    "reference": {"scenes"},
    "peers": {"scenes", "reference"},
    "learn": {"scenes", "approx", "reference"},
    "reports.measures": {"scenes"},
    "reports.publish": {"scenes", "reports.measures"},
    "reports.studies": {"scenes", "approx", "reference", "peers", "learn", "reports.measures"},
    "reports.suites": {
        "scenes",
        "approx",
        "reference",
        "peers",
        "learn",
        "reports.measures",
        "reports.studies",
        "reports.publish",
    },
    "reports": {"scenes", "approx", "reference", "peers", "learn"},
    "volumelight": {"scenes", "approx", "reference", "peers", "learn", "reports"},
    "tests": set(PACKAGES),
    "tools": set(PACKAGES),
}
MAX_MODULE = 500
MAX_FUNCTION = 60
LONG_FUNCTIONS = {"reference/integrators/vl_volpath.py:sample"}


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def room(module: str) -> str:
    """The unit :data:`ALLOWED` speaks of: a package, or a room of ``reports``."""
    parts = module.split(".")
    if parts[0] == "reports" and len(parts) > 1 and f"reports.{parts[1]}" in ALLOWED:
        return f"reports.{parts[1]}"
    return parts[0]


def imports(tree: ast.AST, module: str, is_package: bool) -> list[tuple[str, list[str], int]]:
    """(imported module, names taken from it, line) for every import, relative ones resolved."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = module.split(".")
                anchor = anchor if is_package else anchor[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            out.append((base, [a.name for a in node.names], node.lineno))
    return out


def function_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """A function's lines from its ``def`` to its end, less its docstring: the rule is about
    how much logic one function holds, and numpydoc docstrings are wanted, not penalised."""
    length = node.end_lineno - node.lineno + 1
    first = node.body[0]
    if (
        isinstance(first, ast.Expr)
        and isinstance(first.value, ast.Constant)
        and isinstance(first.value.value, str)
    ):
        length -= first.end_lineno - first.lineno + 1
    return length


def sources(root: Path = ROOT) -> dict[str, tuple[Path, ast.AST]]:
    out = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            out[module_name(path, root)] = (path, ast.parse(path.read_text(), str(path)))
    return out


def _resolve(name: str, known: dict) -> str | None:
    """The module of ours that ``name`` (a module, or a name inside one) refers to."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def check(root: Path = ROOT) -> list[str]:
    """Every breach of the rules in the tree at ``root``, one line each."""
    known = sources(root)
    problems, graph = [], {m: set() for m in known}
    for module, (path, tree) in known.items():
        rel = path.relative_to(root).as_posix()
        lines = len(path.read_text().splitlines())
        if not rel.startswith("tests/") and lines > MAX_MODULE:
            problems.append(f"{rel}: {lines} lines (at most {MAX_MODULE})")
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not rel.startswith(
                "tests/"
            ):
                length = function_lines(node)
                if length > MAX_FUNCTION and f"{rel}:{node.name}" not in LONG_FUNCTIONS:
                    problems.append(
                        f"{rel}:{node.lineno}: {node.name} is {length} lines "
                        f"(at most {MAX_FUNCTION})"
                    )
        for target, names, line in imports(tree, module, path.name == "__init__.py"):
            if target.split(".")[0] not in PACKAGES:
                continue
            ours = _resolve(target, known)
            if ours is None:
                continue
            submodules = [f"{target}.{n}" for n in names if f"{target}.{n}" in known]
            graph[module].update(submodules)  # `from pkg import module` imports it
            if ours != module and (not names or len(submodules) < len(names)):
                graph[module].add(ours)  # a name defined in (or re-exported by) ours
            here, there = room(module), room(ours)
            if (
                here != there
                and there not in ALLOWED.get(here, set())
                and there.split(".")[0] not in ALLOWED.get(here, set())
            ):
                problems.append(
                    f"{rel}:{line}: {here} imports {there} (allowed: "
                    f"{', '.join(sorted(ALLOWED.get(here, ()))) or 'nothing of ours'})"
                )
            if target.split(".")[0] != module.split(".")[0]:
                for name in names:
                    if name.startswith("_") and not name.startswith("__"):
                        problems.append(
                            f"{rel}:{line}: imports {target}.{name}, a private name "
                            "of another package"
                        )
    problems += [f"import circle: {' → '.join(c)}" for c in _cycles(graph)]
    return problems


def _cycles(graph: dict) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component) + [sorted(component)[0]])

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main() -> int:
    problems = check()
    for p in problems:
        print(p)
    print(f"house rules: {len(problems)} breach(es)" if problems else "house rules: clean")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
