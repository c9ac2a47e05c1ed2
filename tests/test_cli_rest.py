"""The command line on recordings that rest before and after the motion (issue 10): rest trimming
by default, ``--no-trim-rest``, ``--strict`` and the acceptance check's exit code 3, and ``eval``
stating when its numbers disagree."""

from __future__ import annotations

import json
import re
import sys

import numpy as np
import pytest

import dsmotion as dm
import dsmotion.learners as registry
from dsmotion.cli import main
from dsmotion.data import Demonstrations, load_csv, save_csv


def run(capsys, *argv):
    code = main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------- issue 10: recordings at rest
def resting_csv(path):
    """Three minimum-jerk 2-D demos (metres, 100 Hz) that rest 0.5 s before and after a 2 s
    motion, written in the documented CSV format: the issue-10 example."""
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 3.0 + 1e-9, 0.01)
    tau = np.clip((t - 0.5) / 2.0, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    pos = [np.outer(1 - s, np.array([0.5, 0.4]) + 0.05 * rng.standard_normal(2)) for _ in range(3)]
    save_csv(Demonstrations.from_arrays(pos, times_list=[t] * 3), path)
    return path


@pytest.fixture(scope="module")
def resting(tmp_path_factory):
    return resting_csv(tmp_path_factory.mktemp("rest") / "mine.csv")


def test_csv_at_rest_fitted_by_seds_reaches_the_goal_and_eval_agrees(capsys, tmp_path, resting):
    """The issue's example: the SEDS model reaches the goal from every demonstration start, and
    `dsmotion eval` says so (it used to report endpoint_error 0.43 beside convergence_rate 1.0)."""
    out_file = tmp_path / "seds.json"
    code, out, err = run(capsys, "fit", resting, "--method", "seds", "--out", out_file, "--strict")
    assert code == 0, err
    assert "acceptance check passed: 3 of 3 demonstration starts reach the goal" in out
    assert "FitWarning" not in err
    model = dm.load_model(str(out_file))
    demos = load_csv(resting)
    from dsmotion.metrics import demo_arrivals

    arr = demo_arrivals(model, demos)
    assert arr["rate"] == 1.0 and max(arr["final_distances"]) <= arr["tolerance"]
    code, out, _ = run(capsys, "eval", out_file, resting, "--json", "--starts", "100")
    assert code == 0
    doc = json.loads(out)
    m = doc["metrics"]
    assert m["demo_arrival_rate"] == 1.0 and m["convergence_rate"] == 1.0
    assert (
        m["endpoint_error"] < 0.01 * 0.5
        and m["demo_final_distance"] <= doc["arrivals"]["tolerance"]
    )
    assert doc["disagreement"] is None
    code, out, _ = run(capsys, "eval", out_file, resting, "--starts", "100")
    assert code == 0 and "arrival from each demonstration's start" in out and "NOTE" not in out
    assert doc["metrics"]["probe_arrival_time"] < 2.0  # the probes about the starts arrive too
    assert all(t is not None for t in doc["arrivals"]["probe_arrival_times"])


def test_eval_integrates_the_arrivals_once(capsys, tmp_path, resting, monkeypatch):
    """The metrics' arrival figures and the per-demonstration table come from one integration
    (``dsmotion eval`` integrated the demonstration starts twice)."""
    import dsmotion.learners.acceptance as acceptance

    out_file = tmp_path / "linear.json"
    assert run(capsys, "fit", resting, "--method", "linear", "--out", out_file)[0] == 0
    calls = []
    real = acceptance.arrivals_from_starts
    monkeypatch.setattr(
        acceptance, "arrivals_from_starts", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    code, out, _ = run(capsys, "eval", out_file, resting, "--json", "--starts", "50")
    assert code == 0 and len(calls) == 1
    doc = json.loads(out)
    assert doc["metrics"]["demo_arrival_rate"] == doc["arrivals"]["rate"] == 1.0
    assert doc["metrics"]["probe_arrival_time"] == doc["arrivals"]["worst_probe_time_ratio"]
    code, out, _ = run(capsys, "eval", out_file, resting, "--json", "--metrics", "dtw")
    assert code == 0 and len(calls) == 1 and json.loads(out)["arrivals"] is None


def test_no_trim_rest_fails_the_check_warns_and_strict_exits_3(capsys, tmp_path, resting):
    """Without rest trimming SEDS creeps from a resting start (or from a point 1 % about it): the
    FitWarning is printed (always), --strict turns it into exit code 3, and `eval` states the
    disagreement when a start itself creeps."""
    out_file = tmp_path / "seds_raw.json"
    code, out, err = run(
        capsys, "fit", resting, "--method", "seds", "--no-trim-rest", "--out", out_file
    )
    assert code == 0
    assert "acceptance check FAILED" in out
    assert re.search(
        r"warning: FitWarning: SEDS: the fitted model failed the acceptance check: from (the start "
        r"of 'demo_\d'|\[[^]]+\], 1 % of the extent from the start of 'demo_\d' \([^)]+\),) the "
        r"model is still 0\.\d+ from the goal",
        err,
    )
    code, _, err = run(
        capsys,
        "fit",
        resting,
        "--method",
        "seds",
        "--no-trim-rest",
        "--out",
        out_file,
        "--strict",
    )
    assert code == 3 and "FitWarning" in err and "exit code 3" in err
    assert out_file.exists()  # written for inspection
    code, out, _ = run(capsys, "eval", out_file, resting, "--starts", "100")
    assert code == 0
    first = err.split("failed the acceptance check: ")[1].split("; ")[0]
    if first.startswith("from the start of"):  # a start itself creeps: eval says so too
        assert "NOTE" in out and "does not reproduce the motion in time" in " ".join(out.split())
    else:  # a point 1 % about a start creeps (the check's probes): eval integrates them too
        assert "1 % of the extent from the start of" in first and "slow on that side" in first
        text = " ".join(out.split())
        assert "NOTE" in text and "slow on that side of the start" in text
        assert "arrival from each demonstration's start" in out and "probes' arrival" in text


def test_trim_rest_flag_reaches_the_learner(capsys, tmp_path, resting, monkeypatch):
    seen = {}

    class Spy:
        def __init__(self, trim_rest=True):
            seen["trim_rest"] = trim_rest

        def fit(self, demos):
            return dm.LinearDS(-np.eye(demos.dim), demos.goal)

    monkeypatch.setitem(registry._REGISTRY, "spy", registry.MethodInfo("spy", __name__, "Spy"))
    monkeypatch.setattr(sys.modules[__name__], "Spy", Spy, raising=False)
    assert (
        run(
            capsys,
            "fit",
            resting,
            "--method",
            "spy",
            "--no-trim-rest",
            "--out",
            tmp_path / "a.json",
        )[0]
        == 0
    )
    assert seen["trim_rest"] is False
    assert (
        run(capsys, "fit", resting, "--method", "spy", "--trim-rest", "--out", tmp_path / "b.json")[
            0
        ]
        == 0
    )
    assert seen["trim_rest"] is True
    code, _, err = run(
        capsys,
        "fit",
        resting,
        "--method",
        "spy",
        "--no-trim-rest",
        "--option",
        "trim_rest=true",
        "--out",
        tmp_path / "c.json",
    )
    assert code == 2 and "not both" in err
