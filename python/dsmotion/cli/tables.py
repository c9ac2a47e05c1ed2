"""Printed tables that fit the terminal without ever breaking a number across lines.

A table of metrics is printed as it is when it fits the console's width; otherwise transposed when
that fits; otherwise its columns are split over several tables, each repeating the row labels.
Number cells never wrap (``no_wrap``); only the row labels and the headers may fold at spaces.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["print_items", "print_metric_table", "table_width"]

#: Characters a rich table adds per column (two padding spaces and a border) ...
_PER_COLUMN = 3
#: ... and once (the left border).
_EDGE = 1


def _col_width(header: str, cells: Sequence[str]) -> int:
    return max([len(header), *(len(c) for c in cells)])


def table_width(
    row_labels: Sequence[str], columns: Sequence[str], cells: Sequence[Sequence[str]], label: str
) -> int:
    """The printed width of a table with these labels, headers and cells (rich's default box)."""
    est = _EDGE + _col_width(label, row_labels) + _PER_COLUMN
    for j, c in enumerate(columns):
        est += _col_width(c, [r[j] for r in cells]) + _PER_COLUMN
    return est


def _table(
    label: str, row_labels: Sequence[str], columns: Sequence[str], cells: Sequence[Sequence[str]]
) -> Any:
    from rich.table import Table

    t = Table()
    t.add_column(label, overflow="fold")
    for j, c in enumerate(columns):
        width = max(len(r[j]) for r in cells) if cells else None
        t.add_column(c, justify="right", no_wrap=True, min_width=width)
    for r, row in zip(row_labels, cells):
        t.add_row(r, *row)
    return t


def _column_groups(
    row_labels: Sequence[str],
    columns: Sequence[str],
    cells: Sequence[Sequence[str]],
    label: str,
    width: int,
) -> list[list[int]]:
    """Consecutive column indices, greedily grouped so that each group's table fits ``width``."""
    base = _EDGE + _col_width(label, row_labels) + _PER_COLUMN
    groups: list[list[int]] = []
    cur: list[int] = []
    used = base
    for j, c in enumerate(columns):
        w = _col_width(c, [r[j] for r in cells]) + _PER_COLUMN
        if cur and used + w > width:
            groups.append(cur)
            cur, used = [], base
        cur.append(j)
        used += w
    if cur:
        groups.append(cur)
    return groups


def print_metric_table(
    console: Any,
    title: str,
    row_labels: Sequence[str],
    columns: Sequence[str],
    cells: Sequence[Sequence[str]],
    label: str,
) -> None:
    """Print a table of strings; whole numbers at any console width (module docstring)."""
    console.print(f"[bold]{title}[/bold]")
    width = int(console.width)
    rows = [list(r) for r in cells]
    if table_width(row_labels, columns, rows, label) <= width:
        console.print(_table(label, row_labels, columns, rows))
        return
    transposed = [[rows[i][j] for i in range(len(row_labels))] for j in range(len(columns))]
    if table_width(columns, row_labels, transposed, "metric") <= width:
        console.print(_table("metric", columns, row_labels, transposed))
        return
    for g in _column_groups(row_labels, columns, rows, label, width):
        console.print(
            _table(label, row_labels, [columns[j] for j in g], [[r[j] for j in g] for r in rows])
        )


def print_items(console: Any, title: str, items: Sequence[tuple[str, str]]) -> None:
    """Print (quantity, value) pairs as a two-column table under a bold title."""
    from rich.table import Table

    console.print(f"[bold]{title}[/bold]")
    t = Table()
    t.add_column("quantity", overflow="fold")
    width = max((len(v) for _, v in items), default=5)
    t.add_column("value", justify="right", no_wrap=True, min_width=width)
    for k, v in items:
        t.add_row(k, v)
    console.print(t)
