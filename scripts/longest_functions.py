"""List the longest functions (and the longest files) of a Python tree, with an optional check.

    python scripts/longest_functions.py                  # the 20 longest in python/dsmotion
    python scripts/longest_functions.py -n 50 path/...   # other paths, more rows
    python scripts/longest_functions.py --max 80 --max-file 600 python/dsmotion/robot/loop

A function's length is its source lines from the ``def`` (decorators included) to its last line,
nested functions included (a factory is as long as the closures it defines); nested functions
are also listed on their own.  With ``--max`` / ``--max-file`` the exit status is 1 when a
function / a file is longer, and the offenders are printed.  ``scripts/check_structure.py``
runs the project's rules (this listing with the exceptions of ``docs/design.md``, file length,
import cycles, repeated blocks) and is what ``tests/test_structure.py`` checks.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def functions(path: Path) -> list[tuple[int, str, int]]:
    """(length, qualified name, first line) of every function and method in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: list[tuple[int, str, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                start = min([child.lineno] + [d.lineno for d in child.decorator_list])
                out.append((child.end_lineno - start + 1, f"{prefix}{child.name}", start))
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(tree, "")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", default=[str(REPO / "python" / "dsmotion")])
    ap.add_argument("-n", type=int, default=20, help="rows to list (default 20)")
    ap.add_argument("--max", type=int, default=None, help="fail on a function longer than this")
    ap.add_argument("--max-file", type=int, default=None, help="fail on a file longer than this")
    args = ap.parse_args(argv)
    files: list[Path] = []
    for p in map(Path, args.paths):
        files += sorted(p.rglob("*.py")) if p.is_dir() else [p]
    rows, sizes = [], []
    for f in files:
        rel = f.resolve().relative_to(REPO) if f.resolve().is_relative_to(REPO) else f
        sizes.append((len(f.read_text(encoding="utf-8").splitlines()), str(rel)))
        rows += [(n, f"{rel}:{line}", name) for n, name, line in functions(f)]
    rows.sort(reverse=True)
    sizes.sort(reverse=True)
    print(f"{'lines':>6}  function")
    for n, where, name in rows[: args.n]:
        print(f"{n:6d}  {name}  ({where})")
    print(f"\n{'lines':>6}  file")
    for n, name in sizes[: min(args.n, 10)]:
        print(f"{n:6d}  {name}")
    bad = [r for r in rows if args.max is not None and r[0] > args.max]
    bad_files = [s for s in sizes if args.max_file is not None and s[0] > args.max_file]
    for n, where, name in bad:
        print(f"too long: {name} ({where}): {n} lines > {args.max}")
    for n, name in bad_files:
        print(f"too long: {name}: {n} lines > {args.max_file}")
    return 1 if bad or bad_files else 0


if __name__ == "__main__":
    sys.exit(main())
