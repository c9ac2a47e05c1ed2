"""Markdown output shared by the benchmarks' reports and the command line's ``demo`` report."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["md_table"]


def _cell(value: object) -> str:
    # A "|" inside a cell would end it; a newline would end the row.
    return " ".join(str(value).split("\n")).replace("|", "\\|")


def md_table(header: Sequence[object], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub-flavoured Markdown table, without a trailing newline.

    Parameters
    ----------
    header : sequence
        The column titles.
    rows : sequence of sequences
        The cells, each converted with ``str``; a ``|`` in a cell is escaped and a newline becomes
        a space, so a cell never breaks the table.

    Returns
    -------
    str
        ``| a | b |``, ``|---|---|`` and one line per row.

    Raises
    ------
    ValueError
        ``header`` is empty, or a row has a different number of cells.
    """
    if len(header) == 0:
        raise ValueError("invalid `header`: a table needs at least one column")
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise ValueError(
                f"invalid `rows`: row {i} has {len(row)} cells, the header {len(header)}"
            )
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |"]
    lines.append("|" + "|".join("---" for _ in header) + "|")
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)
