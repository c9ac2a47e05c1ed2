"""The benchmark hands its jobs out longest first (dsmotion.bench.schedule), keeping every job,
the plan order among equals, and the results' order."""

from __future__ import annotations

from dsmotion.bench import runner
from dsmotion.bench.job import failure_record
from dsmotion.bench.lasa import _job, make_plan
from dsmotion.bench.schedule import DEFAULT_SECONDS, JOB_SECONDS, estimated_seconds, longest_first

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
