"""Tests of the LASA benchmark (dsmotion.bench): end to end on 2 shapes with the linear baseline
and a tiny budget, the results schema (validated with jsonschema), resumability, failures that are
recorded and not fatal (a learner that raises, one that cannot be built, one that kills its worker
process), learner options checked against the learner's parameters, and the summary."""

from __future__ import annotations

import copy
import json
import os

import numpy as np
import pytest

import dsmotion.learners as registry
from dsmotion.bench import (
    ENTRY_NUMBERS,
    load_results,
    measure_query_us,
    method_means,
    results_problems,
    results_schema,
    run_lasa_benchmark,
    validate_results,
)
from dsmotion.bench.lasa import check_learner_options, summary_markdown
from dsmotion.data import load_lasa
from dsmotion.errors import InvalidInputError, InvalidParameterError
from dsmotion.metrics import METRIC_NAMES, evaluate

SHAPES = ["Angle", "Sine"]
STARTS = 8


class ExplodingLearner:
    """A learner whose fit always raises."""

    def __init__(self, message: str = "deliberate failure") -> None:
        self.message = message

    def fit(self, demonstrations):
        raise RuntimeError(self.message)


class WarningLearner:
    """The linear baseline, with a warning during fit."""

    def fit(self, demonstrations):
        import warnings

        from dsmotion.learners.linear import LinearBaseline

        warnings.warn("only a few points", UserWarning, stacklevel=2)
        return LinearBaseline().fit(demonstrations)


class CrashingLearner:
    """A learner that kills its process (as a segfault in native code would)."""

    def fit(self, demonstrations):
        os._exit(3)


@pytest.fixture(scope="module")
def bench_dir(tmp_path_factory):
    """One end-to-end run with a process pool: 2 shapes x linear x both protocols."""
    out = tmp_path_factory.mktemp("lasa")
    obj = run_lasa_benchmark(
        ["linear"], SHAPES, out, workers=2, n_starts=STARTS, progress=False, query_calls=200
    )
    return out, obj


def test_end_to_end_layout_and_numbers(bench_dir):
    out, obj = bench_dir
    assert obj["schema"] == "dsmotion-lasa-results" and obj["version"] == 1
    assert set(obj["results"]) == set(SHAPES)
    assert obj["run"]["computed"] == 4 and obj["run"]["reused"] == 0
    for shape in SHAPES:
        for protocol in ("all", "split"):
            e = obj["results"][shape]["linear"][protocol]
            assert e["error"] is None
            assert set(ENTRY_NUMBERS) <= set(e)
            assert all(e[n] is not None for n in ENTRY_NUMBERS)
            assert 0 <= e["cosine_similarity"] <= 1 and 0 <= e["convergence_rate"] <= 1
            # the fit's own time: positive, within the job's, and the one the model file records
            rec = json.loads((out / "partial" / f"{shape}__linear__{protocol}.json").read_text())
            assert 0 < e["train_seconds"] < rec["job_seconds"]
            assert rec["entry"]["train_seconds"] == e["train_seconds"]
            meta = json.loads((out / e["model"]).read_text())["metadata"]
            assert meta["train_seconds"] == e["train_seconds"]
            assert e["query_us"] > 0
        assert (out / f"figures/{shape}.png").read_bytes()[:4] == b"\x89PNG"
        assert obj["figures"][shape] == f"figures/{shape}.png"
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["results"] == obj["results"]
    assert (out / "summary.md").is_file()


def test_metrics_match_direct_evaluation(bench_dir):
    """The numbers are those of dsmotion.metrics.evaluate on the protocol's test demonstrations."""
    out, obj = bench_dir
    import dsmotion as dm

    demos = load_lasa("Sine")
    for protocol, test_idx in (("all", list(range(7))), ("split", [4, 5, 6])):
        e = obj["results"]["Sine"]["linear"][protocol]
        model, meta = dm.load_model_with_metadata(str(out / e["model"]))
        assert (
            meta["method"] == "linear"
            and meta["protocol"] == protocol
            and meta["data"] == "lasa:Sine"
        )
        ref = evaluate(model, demos[test_idx], n_starts=STARTS)
        for name in METRIC_NAMES:
            assert e[name] == pytest.approx(ref[name], rel=1e-9, abs=1e-12), name
    # all and split test on different demonstrations, so they differ
    assert (
        obj["results"]["Sine"]["linear"]["all"]["swept_error_area"]
        != obj["results"]["Sine"]["linear"]["split"]["swept_error_area"]
    )


def test_results_validate_against_the_schema(bench_dir):
    out, obj = bench_dir
    validate_results(obj)
    assert results_problems(obj) == []
    assert load_results(out / "results.json")["results"] == obj["results"]


def test_schema_catches_violations(bench_dir):
    _, obj = bench_dir

    def broken(edit):
        o = copy.deepcopy(obj)
        edit(o)
        return results_problems(o)

    entry = lambda o: o["results"]["Angle"]["linear"]["all"]
    assert broken(lambda o: o.pop("config"))
    assert broken(lambda o: o.update(schema="something-else"))
    assert broken(lambda o: o.update(version=2))
    assert broken(lambda o: entry(o).pop("dtw"))
    assert broken(lambda o: entry(o).update(cosine_similarity=1.5))
    assert broken(lambda o: entry(o).update(convergence_rate=-0.1))
    assert broken(lambda o: entry(o).update(vrmse="fast"))
    assert broken(lambda o: entry(o).update(unexpected=1))
    assert broken(lambda o: entry(o).update(error="RuntimeError: x"))  # an error with metrics set
    assert broken(
        lambda o: o["results"]["Angle"]["linear"].update(loo=entry(o))
    )  # unknown protocol
    assert broken(
        lambda o: o["results"]["Angle"].update(other=o["results"]["Angle"]["linear"])
    )  # not in config
    assert broken(lambda o: o["config"].update(n_starts=0))
    assert not broken(lambda o: entry(o).update(dtw=None, warnings=["dtw is not finite (nan)"]))
    with pytest.raises(InvalidInputError, match="problem"):
        validate_results({"schema": "dsmotion-lasa-results"})


def test_the_schema_file_is_a_valid_2020_12_schema_and_problems_name_their_place(bench_dir):
    import jsonschema

    schema = results_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"].endswith("2020-12/schema")
    schema["version"] = "edited"  # a copy: the validator's own schema is unaffected
    _, obj = bench_dir
    o = copy.deepcopy(obj)
    o["results"]["Angle"]["linear"]["all"]["cosine_similarity"] = 1.5
    (problem,) = results_problems(o)
    assert problem.startswith("results/Angle/linear/all/cosine_similarity: 1.5")


def test_learner_options_are_checked_against_the_learners_parameters():
    """A Learner lists its parameters (parameter_names); another factory is read by signature."""
    from dsmotion.learners.linear import LinearBaseline

    check_learner_options("linear", {"gain": 2.0})
    with pytest.raises(InvalidParameterError, match="takes no option 'gian'") as info:
        check_learner_options("linear", {"gian": 2.0})
    if hasattr(LinearBaseline, "parameter_names"):
        assert ", ".join(LinearBaseline.parameter_names()) in str(info.value)
    registry.register("exploding", __name__, "ExplodingLearner")
    try:
        check_learner_options("exploding", {"message": "x"})
        with pytest.raises(InvalidParameterError, match="its options: message"):
            check_learner_options("exploding", {"mesage": "x"})
    finally:
        registry._REGISTRY.pop("exploding", None)
    with pytest.raises(InvalidParameterError, match="unknown method"):
        check_learner_options("nope", {})
    # The signature of a learner taking **kwargs accepted anything; its parameter table does not.
    with pytest.raises(InvalidParameterError, match="method 'diffeo' takes no option 'bogus'"):
        check_learner_options("diffeo", {"bogus": 1})
    check_learner_options("diffeo_refined", {"refine_maxiter": 3})


def test_resume_recomputes_nothing(bench_dir):
    out, obj = bench_dir
    partials = sorted((out / "partial").glob("*.json"))
    models = sorted((out / "models").glob("*.json"))
    stamp = {p: p.stat().st_mtime_ns for p in partials + models + [out / "figures/Angle.png"]}
    again = run_lasa_benchmark(
        ["linear"], SHAPES, out, workers=2, n_starts=STARTS, progress=False, query_calls=200
    )
    assert again["run"]["computed"] == 0 and again["run"]["reused"] == 4
    assert {p: p.stat().st_mtime_ns for p in stamp} == stamp
    assert again["results"] == obj["results"]

    # A different configuration is not mistaken for the finished one.
    def one_angle():
        return run_lasa_benchmark(
            ["linear"],
            ["Angle"],
            out,
            protocols=["all"],
            workers=1,
            n_starts=STARTS + 1,
            progress=False,
            figures=False,
            query_calls=200,
        )

    third = one_angle()
    assert (
        third["run"]["computed"] == 1
        and third["results"]["Angle"]["linear"]["all"]["convergence_rate"] is not None
    )
    # An unreadable partial file is recomputed, not trusted.
    (out / "partial" / "Angle__linear__all.json").write_text("{ truncated")
    fourth = one_angle()
    assert fourth["run"]["computed"] == 1


def test_failing_methods_are_recorded_not_fatal(tmp_path):
    registry.register("exploding", __name__, "ExplodingLearner", {"message": "deliberate failure"})
    registry.register("unbuildable", "dsmotion.learners.linear", "LinearBaseline", {"gain": -1.0})
    registry.register("warning", __name__, "WarningLearner")
    try:
        obj = run_lasa_benchmark(
            ["linear", "exploding", "unbuildable", "warning"],
            ["Angle"],
            tmp_path,
            protocols=["all"],
            workers=1,
            n_starts=STARTS,
            progress=False,
            query_calls=100,
        )
    finally:
        registry._REGISTRY.pop("exploding", None)
        registry._REGISTRY.pop("unbuildable", None)
        registry._REGISTRY.pop("warning", None)
    res = obj["results"]["Angle"]
    assert res["warning"]["all"]["error"] is None
    # a linear DS on Angle cuts the corner: the acceptance check's ShapeWarning (fidelity 0.47)
    shape = [w for w in res["linear"]["all"]["warnings"] if w.startswith("ShapeWarning: ")]
    assert len(shape) == 1 and res["linear"]["all"]["warnings"] == shape
    assert res["warning"]["all"]["warnings"] == ["UserWarning: only a few points", *shape]
    assert res["warning"]["all"]["cosine_similarity"] == pytest.approx(
        res["linear"]["all"]["cosine_similarity"]
    )
    assert (
        res["linear"]["all"]["error"] is None
        and res["linear"]["all"]["cosine_similarity"] is not None
    )
    assert res["exploding"]["all"]["error"] == "RuntimeError: deliberate failure"
    assert res["unbuildable"]["all"]["error"].startswith("InvalidParameterError")
    for m in ("exploding", "unbuildable"):
        assert all(res[m]["all"][n] is None for n in METRIC_NAMES)
        assert res[m]["all"]["model"] is None
    rec = json.loads((tmp_path / "partial" / "Angle__exploding__all.json").read_text())
    assert "deliberate failure" in rec["traceback"]
    validate_results(obj)
    summary = (tmp_path / "summary.md").read_text()
    assert "Angle · exploding · all: RuntimeError: deliberate failure" in summary
    assert method_means(obj, "all")["exploding"]["failed"] == 1
    assert (tmp_path / "figures" / "Angle.png").is_file()  # the figure shows the failed panels too


def test_a_crashing_worker_costs_only_its_own_job(tmp_path):
    """A learner registered at run time reaches the spawned workers; when it kills its worker, the
    other jobs still finish and the crash is charged to it alone."""
    registry.register("crashing", __name__, "CrashingLearner")
    try:
        obj = run_lasa_benchmark(
            ["linear", "crashing"],
            ["Angle"],
            tmp_path,
            protocols=["all"],
            workers=2,
            n_starts=STARTS,
            progress=False,
            figures=False,
            metrics=["cosine_similarity", "vrmse"],
            query_calls=100,
        )
    finally:
        registry._REGISTRY.pop("crashing", None)
    res = obj["results"]["Angle"]
    assert res["linear"]["all"]["error"] is None and res["linear"]["all"]["cosine_similarity"] > 0.5
    assert "worker process died" in res["crashing"]["all"]["error"]
    assert res["linear"]["all"]["dtw"] is None  # not among the requested metrics


def test_bad_arguments():
    with pytest.raises(InvalidParameterError, match="unknown method 'nonexistent'"):
        run_lasa_benchmark(["nonexistent"], ["Angle"], "unused", progress=False)
    with pytest.raises(InvalidInputError, match="unknown LASA shape 'Circle'"):
        run_lasa_benchmark(["linear"], ["Circle"], "unused", progress=False)
    with pytest.raises(InvalidInputError, match="unknown protocol"):
        run_lasa_benchmark(["linear"], ["Angle"], "unused", protocols=["loo"], progress=False)
    with pytest.raises(InvalidInputError, match="n_starts"):
        run_lasa_benchmark(["linear"], ["Angle"], "unused", n_starts=0, progress=False)
    with pytest.raises(InvalidParameterError, match="method_options"):
        run_lasa_benchmark(
            ["linear"], ["Angle"], "unused", method_options={"seds": {}}, progress=False
        )
    with pytest.raises(InvalidParameterError, match="takes no option 'gian'; its options: gain"):
        run_lasa_benchmark(
            ["linear"], ["Angle"], "unused", method_options={"linear": {"gian": 2}}, progress=False
        )
    with pytest.raises(InvalidInputError, match="unknown metric"):
        run_lasa_benchmark(["linear"], ["Angle"], "unused", metrics=["accuracy"], progress=False)
    registry.register("ghost", "dsmotion.learners.no_such_module", "Ghost")
    try:
        with pytest.raises(InvalidParameterError, match="not available"):
            run_lasa_benchmark(["ghost"], ["Angle"], "unused", progress=False)
    finally:
        registry._REGISTRY.pop("ghost", None)
    assert not os.path.exists("unused")


def test_shape_names_are_case_insensitive_and_options_reach_the_learner(tmp_path):
    obj = run_lasa_benchmark(
        "linear",
        "angle",
        tmp_path,
        protocols="split",
        workers=1,
        n_starts=STARTS,
        progress=False,
        figures=False,
        method_options={"linear": {"gain": 3.0, "speed_limit_factor": None}},
        metrics=["vrmse"],
        query_calls=100,
    )
    assert list(obj["results"]) == ["Angle"]
    import dsmotion as dm

    model, meta = dm.load_model_with_metadata(
        str(tmp_path / obj["results"]["Angle"]["linear"]["split"]["model"])
    )
    np.testing.assert_allclose(model.params["a"], -3.0 * np.eye(2))
    assert meta["options"] == {"gain": 3.0, "speed_limit_factor": None} and meta["train_demos"] == [
        0,
        1,
        2,
        3,
    ]


def test_measure_query_us():
    import dsmotion as dm

    us = measure_query_us(
        dm.LinearDS(-np.eye(2), [0, 0]), np.random.default_rng(0).normal(size=(50, 2)), calls=400
    )
    assert 0 < us < 1e4
    with pytest.raises(InvalidInputError):
        measure_query_us(dm.LinearDS(-np.eye(2), [0, 0]), np.zeros((0, 2)))


def test_summary_markdown_lists_means(bench_dir):
    _, obj = bench_dir
    text = summary_markdown(obj)
    means = method_means(obj, "all")["linear"]
    mean_cos = np.mean([obj["results"][s]["linear"]["all"]["cosine_similarity"] for s in SHAPES])
    assert means["cosine_similarity"] == pytest.approx(mean_cos)
    assert f"| linear | 2/2 | {mean_cos:.4f} |" in text
    assert "## Mean over shapes — protocol `split`" in text
    assert "### Sine" in text and "![Sine](figures/Sine.png)" in text


# --------------------------------------------------------------------------
# the realistic-data suite (dsmotion.bench.realistic, `dsmotion bench realistic`)
# --------------------------------------------------------------------------
def test_realistic_bench_from_the_cli(tmp_path, capsys):
    from dsmotion.cli import main

    out = tmp_path / "realistic"
    code = main(
        [
            "bench",
            "realistic",
            "--out",
            str(out),
            "--methods",
            "linear,diffeo",
            "--cases",
            "reach_100hz_mm_1,synthetic:hand_s_100hz_m_3",
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    assert code == 0
    obj = json.loads((out / "results.json").read_text())
    assert obj["methods"] == ["linear", "diffeo"] and obj["cases"] == [
        "reach_100hz_mm_1",
        "hand_s_100hz_m_3",
    ]
    rows = {(r["method"], r["case"]): r for r in obj["rows"]}
    assert len(rows) == 4 and all(r["error"] is None for r in rows.values())
    for r in rows.values():
        assert r["fit_seconds"] > 0 and r["accepted"] in (True, False)
        assert r["passed"] == (not r["failures"])
        assert r["dtw"] > 0 and r["peak_speed_ratio"] > 0
    table = (out / "table.md").read_text()
    assert "| reach_100hz_mm_1 | linear |" in table and "| hand_s_100hz_m_3 | diffeo |" in table
    assert "cell(s) pass" in capsys.readouterr().out


def test_realistic_bench_records_a_failing_model_with_its_numbers(tmp_path):
    """A deliberately slow model (k = 0.2/s, no speed limit) is judged a failure, with numbers."""
    from dsmotion.bench.realistic import run_suite

    registry.register(
        "slowlinear",
        "dsmotion.learners.linear",
        "LinearBaseline",
        {"gain": 0.2, "speed_limit_factor": None},
    )
    registry.register("exploding", __name__, "ExplodingLearner", {"message": "deliberate failure"})
    try:
        obj = run_suite(["slowlinear", "exploding"], ["reach_100hz_m_5"], out_dir=tmp_path)
    finally:
        registry._REGISTRY.pop("slowlinear", None)
        registry._REGISTRY.pop("exploding", None)
    slow, boom = obj["rows"]
    assert slow["error"] is None and not slow["passed"] and slow["arrival_ratio"] is None
    assert slow["final_distance"] > 0.01 and any("no arrival" in f for f in slow["failures"])
    assert slow["accepted"] is False and slow["fit_warning"]  # the learner's own check agrees
    assert (
        boom["error"] == "RuntimeError: deliberate failure"
        and "deliberate failure" in boom["traceback"]
    )
    table = (tmp_path / "table.md").read_text()
    assert "| reach_100hz_m_5 | slowlinear | — |" in table and "**fail**" in table
    assert "error: RuntimeError: deliberate failure" in table


def test_realistic_bench_rejects_unknown_names(tmp_path, capsys):
    from dsmotion.bench.realistic import run_suite
    from dsmotion.cli import main

    code = main(
        ["bench", "realistic", "--out", str(tmp_path), "--methods", "diffeo", "--cases", "nope"]
    )
    assert code == 2 and "unknown synthetic case 'nope'" in capsys.readouterr().err
    with pytest.raises(InvalidParameterError, match="unknown method"):
        run_suite(["nope"], ["reach_100hz_m_5"])
    with pytest.raises(InvalidInputError, match="workers"):
        run_suite(["diffeo"], ["reach_100hz_m_5"], workers=0)


def test_synthetic_cases_load_wherever_data_is_named(tmp_path):
    from dsmotion.cli import load_data, main

    d, source = load_data("synthetic:reach_100hz_mm_1")
    assert source == "synthetic:reach_100hz_mm_1" and d.n_demos == 1 and d.dim == 3
    model = tmp_path / "m.json"
    assert (
        main(["fit", "synthetic:hand_hook_100hz_m_3", "--method", "diffeo", "--out", str(model)])
        == 0
    )
    assert model.is_file()


class RecordingDisplay:
    """A dsmotion._progress display that records what it is told."""

    def __init__(self):
        self.events = []

    def start(self, description, total):
        self.events.append(("start", description, total))
        return len(self.events)

    def advance(self, handle, n):
        self.events.append(("advance", handle, n))

    def update(self, handle, description):
        self.events.append(("update", handle, description))

    def stop(self, handle):
        self.events.append(("stop", handle))


def test_progress_goes_to_the_active_display(tmp_path):
    """Under the command line's display the bench reports there (one task, a step per job and
    per figure) and draws no bar of its own."""
    from dsmotion import _progress

    display = RecordingDisplay()
    with _progress.displaying(display):
        run_lasa_benchmark(
            ["linear"],
            ["Angle"],
            tmp_path,
            workers=1,
            n_starts=STARTS,
            metrics=["vrmse"],
            query_calls=50,
        )
    starts = [e for e in display.events if e[0] == "start" and e[1].startswith("LASA")]
    assert len(starts) == 1 and starts[0][2] == 3  # 2 protocols + 1 figure
    handle = display.events.index(starts[0]) + 1
    steps = [e for e in display.events if e[0] == "advance" and e[1] == handle]
    assert len(steps) == 3
    texts = [e[2] for e in display.events if e[0] == "update" and e[1] == handle]
    assert any("Angle · linear · split" in t for t in texts)
    # the figure as soon as the "all" job it shows is done (the split job runs after it)
    first = {k: next(i for i, t in enumerate(texts) if k in t) for k in ("all", "figure", "split")}
    assert first["all"] < first["figure"] < first["split"]
    assert display.events[-1] == ("stop", handle)


def test_md_table():
    from dsmotion._markdown import md_table

    assert md_table(["a", "b"], [[1, "x|y"], ["two\nlines", None]]) == (
        "| a | b |\n|---|---|\n| 1 | x\\|y |\n| two lines | None |"
    )
    with pytest.raises(ValueError, match="row 0 has 1 cells, the header 2"):
        md_table(["a", "b"], [["only"]])
    with pytest.raises(ValueError, match="header"):
        md_table([], [])
