"""Check the structure rules of a Python package tree (issue 12); exit status 1 on a violation.

    python scripts/check_structure.py                    # python/dsmotion, every check
    python scripts/check_structure.py --only cycles      # one check (functions|files|cycles|duplicates)
    python scripts/check_structure.py --root some/pkg --design docs/design.md

The four rules:

functions
    No function or method (nested ones counted on their own, a factory as long as the closures it
    defines) is longer than ``--max-function`` lines (80), except those listed, each with a
    reason, in the "Functions over 80 lines" table of ``docs/design.md``.  A listed function that
    is no longer over the limit, or no longer exists, is an error too (the table stays true).
files
    No ``.py`` file is longer than ``--max-file`` lines (600).
cycles
    No import cycle among the package's modules.  The module graph is built with ``ast`` from
    every ``import`` statement anywhere in a file -- inside functions and ``if TYPE_CHECKING:``
    blocks too, since a late import is how a cycle is usually hidden.  ``import a.b`` and
    ``from a import b`` (``b`` a submodule) point at ``a.b``; ``from a import name`` points at
    ``a`` (its ``__init__``).  Each cycle is printed with the line of every import on it.
duplicates
    No block of ``--min-lines`` (6) or more lines stands in two different files.  Lines are
    compared with their white space folded; blank lines, comment-only lines, lines without a
    letter or digit (lone brackets, ``\"\"\"``), numpydoc section headings, the lines of
    import statements and of ``__all__`` lists (a package re-exports its modules' names by
    design) are passed over.  Every window of 6 kept lines is hashed, and runs of
    matching windows are merged and printed as pairs ``a.py:10-24 ~ b.py:40-54``.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import importlib.util
import itertools
import re
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_ROOT = REPO / "python" / "dsmotion"
DEFAULT_DESIGN = REPO / "docs" / "design.md"
CHECKS = ("functions", "files", "cycles", "duplicates")
EXCEPTIONS_HEADING = "functions over 80 lines"
NUMPYDOC_HEADINGS = frozenset(
    "parameters returns yields raises warns warnings see also notes references examples "
    "attributes methods other parameters receives".split()
)


def _load_longest_functions():
    spec = importlib.util.spec_from_file_location(
        "_longest_functions", Path(__file__).resolve().parent / "longest_functions.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


functions = _load_longest_functions().functions


@dataclass
class Problem:
    """One violation: the check that found it and a message naming the place."""

    check: str
    message: str

    def __str__(self) -> str:
        return f"{self.check}: {self.message}"


def python_files(root: Path) -> list[Path]:
    """The ``.py`` files below ``root``, sorted (caches and build trees left out)."""
    return sorted(
        p for p in root.rglob("*.py") if not any(s in p.parts for s in ("__pycache__", "target"))
    )


def _rel(path: Path, root: Path) -> str:
    base = root.parent
    return str(path.relative_to(base)) if path.is_relative_to(base) else str(path)


# --------------------------------------------------------------------------- functions and files


def listed_exceptions(design: Path) -> dict[str, str]:
    """``{"pkg/mod.py::Qual.name": reason}`` from the "Functions over 80 lines" table.

    The table's rows are ``| `pkg/mod.py::Qual.name` | reason |`` (extra columns allowed; the
    reason is the last non-empty cell).  Rows without a reason are returned with ``""``.
    """
    if not design.is_file():
        return {}
    out: dict[str, str] = {}
    inside = False
    for line in design.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            inside = EXCEPTIONS_HEADING in line.lower()
            continue
        if not inside or not line.lstrip().startswith("|"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        m = re.fullmatch(r"`([^`]+::[^`]+)`", cells[0]) if cells else None
        if m:
            rest = [c for c in cells[1:] if c]
            out[m.group(1)] = rest[-1] if rest else ""
    return out


def check_functions(root: Path, design: Path, limit: int = 80) -> list[Problem]:
    """Functions longer than ``limit`` not listed (with a reason) in ``design``; stale entries."""
    listed = listed_exceptions(design)
    seen: set[str] = set()
    problems = []
    for path in python_files(root):
        for n, name, line in functions(path):
            key = f"{_rel(path, root)}::{name}"
            if n <= limit:
                if key in listed:
                    seen.add(key)
                    problems.append(
                        Problem("functions", f"{key} is listed in {design.name} but has {n} lines")
                    )
                continue
            seen.add(key)
            if key not in listed:
                problems.append(Problem("functions", f"{key} (line {line}): {n} lines > {limit}"))
            elif not listed[key]:
                problems.append(Problem("functions", f"{key}: listed without a reason"))
    for key in sorted(set(listed) - seen):
        problems.append(Problem("functions", f"{key} is listed in {design.name} but not found"))
    return problems


def check_files(root: Path, limit: int = 600) -> list[Problem]:
    """Python files longer than ``limit`` lines."""
    problems = []
    for path in python_files(root):
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > limit:
            problems.append(Problem("files", f"{_rel(path, root)}: {n} lines > {limit}"))
    return problems


# --------------------------------------------------------------------------- import cycles


def module_name(path: Path, root: Path) -> str:
    """The dotted module name of ``path`` in the package rooted at ``root``."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph(root: Path) -> dict[str, dict[str, int]]:
    """``{module: {imported module: line of the first such import}}`` within the package."""
    modules = {module_name(p, root): p for p in python_files(root)}
    graph: dict[str, dict[str, int]] = {m: {} for m in modules}
    for mod, path in modules.items():
        is_pkg = path.name == "__init__.py"
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            for target in _targets(node, mod, is_pkg, modules):
                if target != mod:
                    graph[mod].setdefault(target, node.lineno)
    return graph


def _targets(node: ast.AST, mod: str, is_pkg: bool, modules) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name in modules]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level:
        package = mod.split(".") if is_pkg else mod.split(".")[:-1]
        package = package[: len(package) - node.level + 1]
        base = ".".join(package + ([node.module] if node.module else []))
    else:
        base = node.module or ""
    out = []
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        if sub in modules:
            out.append(sub)
        elif base in modules:
            out.append(base)
    return out


def strongly_connected(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module, each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        comp.append(top)
                        if top == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif child not in index:
                index[child] = low[child] = counter
                counter += 1
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return out


def _one_cycle(graph: dict[str, dict[str, int]], comp: list[str]) -> list[str]:
    """A shortest cycle through the first module of ``comp`` (breadth first inside ``comp``)."""
    members = set(comp)
    start = comp[0]
    parent: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for node in frontier:
            for child in sorted(graph[node]):
                if child == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(parent[path[-1]])
                    return [*path[::-1], start]
                if child in members and child not in parent:
                    parent[child] = node
                    nxt.append(child)
        frontier = nxt
    return comp


def check_cycles(root: Path) -> list[Problem]:
    """One problem per import cycle (strongly connected component), with a cycle spelled out."""
    graph = import_graph(root)
    problems = []
    for comp in strongly_connected(graph):
        cycle = _one_cycle(graph, comp)
        hops = (
            " -> ".join(f"{a} (line {graph[a][b]})" for a, b in itertools.pairwise(cycle))
            + f" -> {cycle[-1]}"
        )
        extra = f" [{len(comp)} modules: {', '.join(comp)}]" if len(comp) > len(cycle) - 1 else ""
        problems.append(Problem("cycles", f"{hops}{extra}"))
    return problems


# --------------------------------------------------------------------------- duplicated blocks


def kept_lines(path: Path) -> list[tuple[int, str]]:
    """``(line number, normalised text)`` of the lines the duplicate check compares."""
    text = path.read_text(encoding="utf-8")
    skip: set[int] = set()
    for node in ast.walk(ast.parse(text, filename=str(path))):
        if isinstance(node, (ast.Import, ast.ImportFrom)) or _is_dunder_all(node):
            skip.update(range(node.lineno, node.end_lineno + 1))
    out = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = " ".join(raw.split())
        if number in skip or not line or line.startswith("#"):
            continue
        if not any(c.isalnum() for c in line):
            continue
        if line.lower().strip("\"'. ") in NUMPYDOC_HEADINGS:
            continue
        out.append((number, line))
    return out


def _is_dunder_all(node: ast.AST) -> bool:
    """``__all__ = [...]`` (or ``+=``): a list of exported names, which a package's ``__init__``
    repeats from its modules by design, as it repeats their import lines."""
    if isinstance(node, ast.Assign):
        targets = node.targets
    elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
        targets = [node.target]
    else:
        return False
    return any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets)


def check_duplicates(root: Path, min_lines: int = 6) -> list[Problem]:
    """Blocks of ``min_lines`` or more kept lines that stand in two different files."""
    files = python_files(root)
    lines = {p: kept_lines(p) for p in files}
    windows: dict[bytes, list[tuple[Path, int]]] = defaultdict(list)
    for path, kept in lines.items():
        for i in range(len(kept) - min_lines + 1):
            block = "\n".join(t for _, t in kept[i : i + min_lines])
            windows[hashlib.blake2b(block.encode(), digest_size=16).digest()].append((path, i))
    matches: dict[tuple[Path, Path], set[tuple[int, int]]] = defaultdict(set)
    for places in windows.values():
        for a in range(len(places)):
            for b in range(a + 1, len(places)):
                (pa, ia), (pb, ib) = sorted([places[a], places[b]])
                if pa != pb:
                    matches[(pa, pb)].add((ia, ib))
    problems = []
    for (pa, pb), pairs in sorted(matches.items()):
        for ia, ib, n in _runs(pairs):
            la, lb = lines[pa], lines[pb]
            end = n + min_lines - 1
            problems.append(
                Problem(
                    "duplicates",
                    f"{_rel(pa, root)}:{la[ia][0]}-{la[ia + end - 1][0]} ~ "
                    f"{_rel(pb, root)}:{lb[ib][0]}-{lb[ib + end - 1][0]} ({end} lines)",
                )
            )
    return problems


def _runs(pairs: set[tuple[int, int]]) -> list[tuple[int, int, int]]:
    """Merge matching windows ``(i, j)`` along diagonals into ``(i, j, count)`` runs."""
    out = []
    for i, j in sorted(pairs):
        if (i - 1, j - 1) in pairs:
            continue
        n = 1
        while (i + n, j + n) in pairs:
            n += 1
        out.append((i, j, n))
    return out


# --------------------------------------------------------------------------- driver


def run_checks(
    root: Path = DEFAULT_ROOT,
    design: Path = DEFAULT_DESIGN,
    only: tuple[str, ...] = CHECKS,
    *,
    max_function: int = 80,
    max_file: int = 600,
    min_lines: int = 6,
) -> list[Problem]:
    """Every problem the selected checks find in the package at ``root``."""
    problems: list[Problem] = []
    if "functions" in only:
        problems += check_functions(root, design, max_function)
    if "files" in only:
        problems += check_files(root, max_file)
    if "cycles" in only:
        problems += check_cycles(root)
    if "duplicates" in only:
        problems += check_duplicates(root, min_lines)
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=DEFAULT_ROOT, help="the package directory")
    ap.add_argument("--design", type=Path, default=DEFAULT_DESIGN, help="the exceptions table")
    ap.add_argument("--only", action="append", choices=CHECKS, help="run only this check")
    ap.add_argument("--max-function", type=int, default=80)
    ap.add_argument("--max-file", type=int, default=600)
    ap.add_argument("--min-lines", type=int, default=6)
    args = ap.parse_args(argv)
    only = tuple(args.only or CHECKS)
    problems = run_checks(
        args.root.resolve(),
        args.design,
        only,
        max_function=args.max_function,
        max_file=args.max_file,
        min_lines=args.min_lines,
    )
    for check in only:
        found = [p for p in problems if p.check == check]
        print(f"{check}: {'ok' if not found else f'{len(found)} problem(s)'}")
        for p in found:
            print(f"  {p.message}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
