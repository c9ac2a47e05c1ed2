"""The benchmark hands its jobs out longest first (dsmotion.bench.schedule), keeping every job,
the plan order among equals, and the results' order."""

from __future__ import annotations

from dsmotion.bench import runner
from dsmotion.bench.job import failure_record
from dsmotion.bench.lasa import _job, make_plan
from dsmotion.bench.schedule import (
    DEFAULT_SECONDS,
    JOB_SECONDS,
    estimated_seconds,
    figures_first,
    longest_first,
)

METHODS = ["linear", "seds", "diffeo", "lmds"]


def _jobs(tmp_path, methods=METHODS, shapes=("Angle", "Sine")):
    plan = make_plan(
        {m: (m, {}) for m in methods},
        list(shapes),
        tmp_path,
        ["all", "split"],
        1,
        n_starts=8,
        metrics=None,
        seed=0,
        train_points=None,
        query_calls=10,
        lasa_folder=None,
        figures=False,
    )
    return [_job(plan, s, m, p) for s in plan.shapes for m in plan.names for p in plan.protocols]


def test_longest_first_orders_by_method_and_keeps_ties_in_plan_order(tmp_path):
    jobs = _jobs(tmp_path)
    got = longest_first(jobs)
    assert sorted(map(id, got)) == sorted(map(id, jobs))  # every job, once
    assert [j.method for j in got] == ["diffeo"] * 4 + ["lmds"] * 4 + ["seds"] * 4 + ["linear"] * 4
    diffeo = [(j.shape, j.protocol) for j in got if j.method == "diffeo"]
    assert diffeo == [("Angle", "all"), ("Angle", "split"), ("Sine", "all"), ("Sine", "split")]
    estimates = [estimated_seconds(j) for j in got]
    assert estimates == sorted(estimates, reverse=True)


def test_unknown_method_gets_the_default_estimate(tmp_path):
    job = _jobs(tmp_path, methods=["linear"])[0]
    other = type(job)(**{**job.__dict__, "method": "mine", "learner": "mine"})
    assert "mine" not in JOB_SECONDS
    assert estimated_seconds(other) == DEFAULT_SECONDS
    variant = type(job)(**{**job.__dict__, "method": "diffeo[k=3]", "learner": "diffeo"})
    assert estimated_seconds(variant) == JOB_SECONDS["diffeo"]  # a sweep variant: its learner


def test_execute_hands_out_the_longest_jobs_first(tmp_path, monkeypatch):
    ran = []

    def fake_run_job(job):
        ran.append(job.method)
        return failure_record(job, "not run")

    monkeypatch.setattr(runner, "run_job", fake_run_job)
    done = []
    runner.execute(_jobs(tmp_path), lambda j, r: done.append(j.method), workers=1)
    assert ran == done == ["diffeo"] * 4 + ["lmds"] * 4 + ["seds"] * 4 + ["linear"] * 4


def test_figures_first_puts_each_shapes_figure_jobs_together_first(tmp_path):
    jobs = _jobs(tmp_path, shapes=("Angle", "Sine", "CShape"))
    got = figures_first(jobs, ["Angle", "CShape"], "all")
    assert sorted(map(id, got)) == sorted(map(id, jobs))  # every job, once
    head = [(j.shape, j.method, j.protocol) for j in got[:8]]
    assert head == [("Angle", m, "all") for m in ("diffeo", "lmds", "seds", "linear")] + [
        ("CShape", m, "all") for m in ("diffeo", "lmds", "seds", "linear")
    ]
    assert [j.method for j in got[8:]] == longest_first_methods(got[8:])  # the rest: LPT
    assert ("Sine", "all") in {(j.shape, j.protocol) for j in got[8:]}


def longest_first_methods(jobs):
    return [j.method for j in longest_first(jobs)]


def test_a_figure_is_drawn_as_soon_as_its_protocols_jobs_are_done(tmp_path, monkeypatch):
    """The driving process draws a shape's figure while the other jobs still run: here, in
    this process (one worker), before any "split" job and before the next shape's jobs."""
    from dsmotion.bench import lasa

    events = []

    def fake_run_job(job):
        events.append(("job", job.shape, job.protocol))
        return failure_record(job, "not run")

    def fake_figure(shape, *args, **kwargs):
        events.append(("figure", shape, ""))
        return f"figures/{shape}.png"

    monkeypatch.setattr(runner, "run_job", fake_run_job)
    monkeypatch.setattr(lasa, "figure_job", fake_figure)
    plan = make_plan(
        {m: (m, {}) for m in ("linear", "seds")}, ["Angle", "Sine"], tmp_path, ["all", "split"],
        1, n_starts=8, metrics=None, seed=0, train_points=None, query_calls=10,
        lasa_folder=None, figures=True,
    )  # fmt: skip
    lasa.run_plan(plan, progress=False)
    kinds = [(k, s, p) for k, s, p in events]
    assert kinds[:6] == [
        ("job", "Angle", "all"), ("job", "Angle", "all"), ("figure", "Angle", ""),
        ("job", "Sine", "all"), ("job", "Sine", "all"), ("figure", "Sine", ""),
    ]  # fmt: skip
    assert sorted(kinds[6:]) == [("job", s, "split") for s in ("Angle", "Angle", "Sine", "Sine")]
