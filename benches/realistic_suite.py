"""The realistic-data suite: every method × every synthetic case, and the tables of
docs/realistic-data.md.

Each learner is fitted with its default options on each case of ``dsmotion.data.synthetic``
(reaches, Panda joint recordings through forward kinematics, handwriting through CSV; rates,
units, 1/5 demos, noise, goal spread) and measured by ``dsmotion.bench.realistic.measure``:
arrival from the demo starts (max arrival time / motion duration, max final distance / extent),
peak speed ratio in the 2x box, DTW per point relative to the extent, the warnings issued, the fit
time, the learner's own acceptance verdict and the independent one.

Usage::

    python benches/realistic_suite.py --out realistic-results [--workers 2]
        [--methods a,b] [--cases x,y] [--write-docs docs/realistic-data.md]

``--write-docs`` replaces the part of the page between ``<!-- realistic-table:start -->`` and
``<!-- realistic-table:end -->`` with the new table, and the part between
``<!-- realistic-cases:start -->`` and ``<!-- realistic-cases:end -->`` with the table of the cases
(the rest of the page is left as it is).
The same run is ``dsmotion bench realistic --out DIR``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

START, END = "<!-- realistic-table:start -->", "<!-- realistic-table:end -->"
CASES_START, CASES_END = "<!-- realistic-cases:start -->", "<!-- realistic-cases:end -->"


def _replace(text: str, start: str, end: str, body: str) -> str | None:
    if start not in text or end not in text:
        return None
    before, rest = text.split(start, 1)
    _, after = rest.split(end, 1)
    return before + start + "\n" + body + "\n" + end + after


def _names(text: str | None) -> list[str] | None:
    return [s.strip() for s in text.split(",") if s.strip()] if text else None


def main(argv: list[str] | None = None) -> int:
    from dsmotion import __version__
    from dsmotion.bench.realistic import cases_markdown, run_suite, suite_markdown

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for results.json and table.md")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--methods", default=None)
    ap.add_argument("--cases", default=None)
    ap.add_argument("--write-docs", default=None, metavar="PAGE.md")
    args = ap.parse_args(argv)
    out = Path(args.out)
    obj = run_suite(
        _names(args.methods), _names(args.cases), workers=args.workers, out_dir=out, progress=True
    )
    table = suite_markdown(obj)
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    head = (
        f"Run {obj['created']}, dsmotion {__version__}, {platform.machine()}, "
        f"{args.workers} worker(s), {len(obj['rows'])} cells in {obj['wall_seconds']:.0f} s, "
        f"load average {load} at the end (fit times are wall-clock seconds "
        "with the cores shared by the workers)."
    )
    print(head + "\n\n" + table)
    if args.write_docs:
        page = Path(args.write_docs)
        text = _replace(page.read_text(encoding="utf-8"), START, END, head + "\n\n" + table)
        if text is None:
            print(f"{page}: no {START} ... {END} markers; not written", file=sys.stderr)
            return 1
        text = _replace(text, CASES_START, CASES_END, cases_markdown(obj["cases"])) or text
        page.write_text(text, encoding="utf-8")
        print(f"wrote the tables into {page}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
