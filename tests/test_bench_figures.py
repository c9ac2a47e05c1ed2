"""The shape figure reuses the "all" protocol jobs' reproductions (the same model, saved and read
back exactly, the same starts and times) instead of recomputing them: the same PNG, and no
reproductions in the partial files."""

from __future__ import annotations

import json

import pytest

import dsmotion.metrics
from dsmotion.bench import run_lasa_benchmark
from dsmotion.bench.report import figure_job
from dsmotion.data import load_lasa

pytest.importorskip("matplotlib")

FAST = dict(n_starts=8, query_calls=10, workers=1, progress=False, figures=True)


def _counting_reproduce(monkeypatch):
    """Count the figure's own reproductions (it imports dsmotion.metrics.reproduce when drawing;
    the jobs' metrics call theirs through dsmotion.metrics.summary)."""
    calls = []
    real = dsmotion.metrics.reproduce

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(dsmotion.metrics, "reproduce", counting)
    return calls


def test_all_protocol_figure_reuses_the_jobs_reproductions(tmp_path, monkeypatch):
    calls = _counting_reproduce(monkeypatch)
    res = run_lasa_benchmark("linear", "Angle", tmp_path / "a", protocols="all,split", **FAST)
    assert res["figures"]["Angle"] == "figures/Angle.png"
    assert calls == []  # the figure recomputed nothing
    partial = json.loads((tmp_path / "a/partial/Angle__linear__all.json").read_text())
    assert "reproductions" not in partial


def test_split_only_figure_computes_its_own(tmp_path, monkeypatch):
    calls = _counting_reproduce(monkeypatch)
    run_lasa_benchmark("linear", "Angle", tmp_path / "s", protocols="split", **FAST)
    assert calls == [1]  # split's test demos are not the figure's: computed


def test_the_figure_is_the_same_with_and_without_reuse(tmp_path):
    res = run_lasa_benchmark(
        "linear,diffeo", "Angle", tmp_path, protocols="all", n_starts=8, query_calls=10,
        workers=1, progress=False, figures=False, metrics=["dtw"],
    )  # fmt: skip
    entries = {m: res["results"]["Angle"][m]["all"] for m in ("linear", "diffeo")}
    from dsmotion.core import load_model

    demos = load_lasa("Angle")
    reps = {m: dsmotion.metrics.reproduce(load_model(str(tmp_path / e["model"])), demos)
            for m, e in entries.items()}  # fmt: skip
    names = ["linear", "diffeo"]
    rel = figure_job("Angle", names, "all", entries, str(tmp_path), None)
    computed = (tmp_path / rel).read_bytes()
    figure_job("Angle", names, "all", entries, str(tmp_path), None, reproductions=reps)
    assert (tmp_path / rel).read_bytes() == computed
    wrong = {"linear": reps["linear"][:3], "diffeo": None}  # not one per demonstration: computed
    figure_job("Angle", names, "all", entries, str(tmp_path), None, reproductions=wrong)
    assert (tmp_path / rel).read_bytes() == computed


def test_the_jobs_reproductions_are_those_of_the_saved_model(tmp_path):
    import numpy as np

    from dsmotion.bench.job import run_job
    from dsmotion.bench.lasa import _job, make_plan
    from dsmotion.core import load_model

    plan = make_plan(
        {"diffeo": ("diffeo", {})}, ["Angle"], tmp_path, ["all"], 1, n_starts=8,
        metrics=["dtw"], seed=0, train_points=None, query_calls=10, lasa_folder=None,
        figures=True,
    )  # fmt: skip
    job = _job(plan, "Angle", "diffeo", "all")
    assert job.keep_reproductions
    rec = run_job(job)
    (tmp_path / "m.json").write_text(rec["model_file"], encoding="utf-8")
    again = dsmotion.metrics.reproduce(load_model(str(tmp_path / "m.json")), load_lasa("Angle"))
    assert len(rec["reproductions"]) == 7
    for a, b in zip(rec["reproductions"], again):
        np.testing.assert_array_equal(a, b)  # bit for bit
    split = _job(plan, "Angle", "diffeo", "split")
    assert not split.keep_reproductions
