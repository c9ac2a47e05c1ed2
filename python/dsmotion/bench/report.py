"""The LASA benchmark's reports: per-method means, ``summary.md`` and the per-shape figures."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsmotion._markdown import md_table
from dsmotion.bench.common import ENTRY_NUMBERS, error_text, format_value
from dsmotion.bench.job import load_shape

__all__ = ["SHORT", "figure_job", "method_means", "summary_markdown"]


def method_means(obj: Mapping[str, Any], protocol: str) -> dict[str, dict[str, Any]]:
    """Per-method means over shapes of every number, for one protocol.

    Returns
    -------
    dict
        method -> {number name: mean or None, "ok": shapes without error, "failed": shapes with
        one}. A mean is over the shapes where the value is not null.
    """
    out: dict[str, dict[str, Any]] = {}
    methods = obj["config"]["methods"]
    for m in methods:
        row: dict[str, Any] = {"ok": 0, "failed": 0}
        acc: dict[str, list[float]] = {n: [] for n in ENTRY_NUMBERS}
        for per in obj["results"].values():
            e = per.get(m, {}).get(protocol)
            if e is None:
                continue
            if e.get("error"):
                row["failed"] += 1
            else:
                row["ok"] += 1
            for n in ENTRY_NUMBERS:
                if e.get(n) is not None:
                    acc[n].append(float(e[n]))
        for n in ENTRY_NUMBERS:
            row[n] = float(np.mean(acc[n])) if acc[n] else None
        out[m] = row
    return out


SHORT = {
    "cosine_similarity": "cos sim ↑",
    "cumulative_error": "cum. err ↓",
    "seds_error": "ē ↓",
    "swept_error_area": "SEA mm² ↓",
    "vrmse": "vRMSE mm/s ↓",
    "dtw": "DTW ↓",
    "endpoint_error": "end err mm ↓",
    "convergence_rate": "conv. ↑",
    "train_seconds": "train s",
    "query_us": "query µs",
}


def summary_markdown(obj: Mapping[str, Any]) -> str:
    """The Markdown summary of a results object: per-method means for each protocol, failures, then
    one table per shape."""
    cfg = obj["config"]
    cols = list(ENTRY_NUMBERS)
    parts = [
        "# LASA benchmark",
        "",
        f"Created {obj['created']}; dsmotion {cfg.get('dsmotion_version', '?')}; "
        f"{len(cfg['shapes'])} shapes × {len(cfg['methods'])} methods × "
        f"protocols {', '.join(cfg['protocols'])}; "
        f"convergence from {cfg['n_starts']} random starts; "
        + (
            "training on the data as recorded"
            if cfg.get("train_points") is None
            else f"training data resampled to {cfg['train_points']} points per demonstration"
        )
        + ".",
        "",
        "Metrics (docs/benchmark-schema.md): cosine similarity (Ahonen 2018, Alg. 2), "
        "cumulative error (Alg. 1), SEDS error ē (Khansari-Zadeh & Billard 2011, Eq. 23), "
        "swept error area (2014, Eq. 14), velocity RMSE, DTW, endpoint error, convergence rate; "
        "`train s` is the wall-clock fit time and `query µs` the median latency of one "
        "`model.velocity(x)` call. ↑ higher is better, ↓ lower is better; — means not available.",
        "",
    ]
    for p in cfg["protocols"]:
        split = cfg.get("splits", {}).get(p, {})
        parts.append(
            f"## Mean over shapes — protocol `{p}`"
            + (f" (train {split.get('train')}, test {split.get('test')})" if split else "")
        )
        parts.append("")
        means = method_means(obj, p)
        rows = [
            [m, f"{r['ok']}/{r['ok'] + r['failed']}"] + [format_value(c, r[c]) for c in cols]
            for m, r in means.items()
        ]
        parts.append(md_table(["method", "ok"] + [SHORT[c] for c in cols], rows))
        parts.append("")
    failures = [
        (s, m, p, e["error"])
        for s, per in obj["results"].items()
        for m, pp in per.items()
        for p, e in pp.items()
        if e.get("error")
    ]
    if failures:
        parts += ["## Failures", ""]
        parts += [f"- {s} · {m} · {p}: {err}" for s, m, p, err in failures]
        parts.append("")
    parts += ["## Per shape", ""]
    figs = obj.get("figures") or {}
    for s, per in obj["results"].items():
        parts.append(f"### {s}")
        parts.append("")
        if figs.get(s):
            parts += [f"![{s}]({figs[s]})", ""]
        rows = []
        for m, pp in per.items():
            for p, e in pp.items():
                rows.append(
                    [m, p]
                    + (
                        ["failed"] + [""] * (len(cols) - 1)
                        if e.get("error")
                        else [format_value(c, e.get(c)) for c in cols]
                    )
                )
        parts.append(md_table(["method", "protocol"] + [SHORT[c] for c in cols], rows))
        parts.append("")
    return "\n".join(parts)


def figure_job(
    shape: str,
    methods: Sequence[str],
    protocol: str,
    entries: Mapping[str, Any],
    out_dir: str,
    folder: str | None,
    reproductions: Mapping[str, Any] | None = None,
) -> str:
    """Draw figures/<shape>.png from the saved models (one panel per method); its relative path.

    ``reproductions`` maps a method to its job's reproductions of the shape's demonstrations
    (the same model, saved and read back exactly, from the same starts at the same times), which
    are then not recomputed; a method without them (or whose list does not fit the
    demonstrations) has them computed.
    """
    from dsmotion.core import load_model
    from dsmotion.plotting import plot_methods, save_figure

    out = Path(out_dir)
    demos = load_shape(shape, folder)
    given = reproductions or {}
    models: dict[str, Any] = {}
    subtitles: dict[str, str] = {}
    for m in methods:
        e = entries.get(m) or {}
        if e.get("error"):
            models[m] = e["error"]
            continue
        if not e.get("model"):
            models[m] = "model file not saved"
            continue
        try:
            models[m] = load_model(str(out / e["model"]))
        except Exception as exc:
            models[m] = error_text(exc)
            continue
        cs = e.get("cosine_similarity")
        if cs is not None:
            subtitles[m] = f"cos {cs:.3f} · ē {format_value('seds_error', e.get('seds_error'))}"
    fig = plot_methods(
        models,
        demos,
        reproductions={m: _fitting(given.get(m), demos) for m in methods},
        ncols=min(3, len(models)),
        suptitle=f"{shape} (protocol {protocol!r})",
        units="mm",
        subtitles=subtitles,
    )
    rel = f"figures/{shape}.png"
    save_figure(fig, out / rel, dpi=100)
    return rel


def _fitting(reps: Any, demos: Any) -> Any:
    """``reps`` if they are one (T_n, d) array per demonstration, else ``"auto"`` (computed)."""
    if reps is None or len(reps) != demos.n_demos:
        return "auto"
    for r, tr in zip(reps, demos):
        if np.shape(r) != np.shape(tr.positions):
            return "auto"
    return list(reps)
