"""Tests of the ``dsmotion`` command line, through ``main([...])``: every subcommand on small inputs,
the exit codes (0 ok, 2 bad input, 1 other failure) and their one-line messages, and the demo's
report listing exactly the metrics it printed."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import dsmotion as dm
import dsmotion.learners as registry
from dsmotion.cli import main, parse_options
from dsmotion.cli.robot import summary_items as _summary_items
from dsmotion.data import Demonstrations, load_csv, load_lasa, save_csv, save_npz
from dsmotion.errors import InvalidInputError
from dsmotion.metrics import evaluate

SUBCOMMANDS = (
    ["demo"],
    ["fit"],
    ["eval"],
    ["rollout"],
    ["plot"],
    ["bench"],
    ["bench", "lasa"],
    ["sim"],
    ["methods"],
)


class RaisingLearner:
    """fit raises an error that is not a dsmotion error (a bug, not bad input)."""

    def fit(self, demonstrations):
        raise RuntimeError("something broke inside")


def run(capsys, *argv):
    code = main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "angle.json"
    assert (
        main(["fit", "Angle", "--method", "linear", "--option", "gain=2", "--out", str(path)]) == 0
    )
    return path


@pytest.fixture(scope="module")
def data3(tmp_path_factory):
    s = np.linspace(0.0, 1.0, 60)[:, None]
    a = np.hstack([1 - s, 0.5 * (1 - s) ** 2, 0.3 * np.sin(np.pi * s) * (1 - s)])
    demos = Demonstrations.from_arrays([a, a * 1.1], dt=0.05, goal=[0.0, 0.0, 0.0])
    path = tmp_path_factory.mktemp("cli3") / "three.npz"
    save_npz(demos, path)
    return path


@pytest.mark.parametrize("cmd", SUBCOMMANDS, ids=lambda c: " ".join(c))
def test_help_of_every_subcommand(capsys, cmd):
    code, out, _ = run(capsys, *cmd, "--help")
    assert code == 0
    assert out.startswith("usage: dsmotion " + " ".join(cmd))


def test_no_command_prints_help_and_exits_2(capsys):
    code, _, err = run(capsys)
    assert code == 2 and "usage: dsmotion" in err
    code, _, err = run(capsys, "bench")
    assert code == 2 and "dsmotion bench lasa" in err


def test_fit_saves_model_with_metadata(model_file):
    model, meta = dm.load_model_with_metadata(str(model_file))
    assert model.kind == "speed_limited"  # every learner limits its model's speed (issue 10)
    np.testing.assert_allclose(model.base.params["a"], -2.0 * np.eye(2))
    assert meta["method"] == "linear" and meta["options"] == {"gain": 2}
    assert meta["acceptance"]["accepted"] is True
    assert meta["data"] == "lasa:Angle" and meta["n_demos"] == 7
    assert meta["train_seconds"] >= 0 and "created" in meta and "dsmotion_version" in meta
    lo, hi = load_lasa("Angle").bounding_box()
    np.testing.assert_allclose(meta["bounds"], [lo, hi])


def test_fit_from_csv_and_npz_with_demo_subset(capsys, tmp_path, data3):
    csv = tmp_path / "sine.csv"
    save_csv(load_lasa("Sine")[[0, 1]], csv)
    code, out, _ = run(
        capsys, "fit", csv, "--method", "linear", "--out", tmp_path / "m.json", "--demos", "1"
    )
    assert code == 0 and "saved" in out
    _, meta = dm.load_model_with_metadata(str(tmp_path / "m.json"))
    assert meta["data"].startswith("csv:") and meta["data"].endswith("[1]") and meta["n_demos"] == 1
    (tmp_path / "sub").mkdir()  # --out needs an existing folder (tests/test_data_safety.py)
    code, _, _ = run(
        capsys, "fit", data3, "--method", "linear", "--out", tmp_path / "sub" / "m3.json"
    )
    assert code == 0 and dm.load_model(str(tmp_path / "sub" / "m3.json")).dim == 3


@pytest.mark.parametrize(
    "argv, message",
    [
        (["fit", "Angle", "--method", "nope", "--out", "{tmp}/m.json"], "unknown method 'nope'"),
        (
            ["fit", "Angle", "--method", "linear", "--option", "gain", "--out", "{tmp}/m.json"],
            "expected key=value",
        ),
        (
            ["fit", "Angle", "--method", "linear", "--option", "2x=1", "--out", "{tmp}/m.json"],
            "not a valid option name",
        ),
        (
            ["fit", "Angle", "--method", "linear", "--option", "foo=1", "--out", "{tmp}/m.json"],
            "takes no option 'foo'",
        ),
        (
            ["fit", "Angle", "--method", "linear", "--base", "seds", "--out", "{tmp}/m.json"],
            "takes no option 'base'",
        ),
        (
            ["fit", "Angle", "--method", "linear", "--option", "gain=-1", "--out", "{tmp}/m.json"],
            "gain",
        ),
        (
            ["fit", "{tmp}/missing.csv", "--method", "linear", "--out", "{tmp}/m.json"],
            "file not found",
        ),
        (["fit", "Circle", "--method", "linear", "--out", "{tmp}/m.json"], "not a LASA shape"),
        (
            ["fit", "lasa:Circle", "--method", "linear", "--out", "{tmp}/m.json"],
            "unknown LASA shape",
        ),
        (["fit", "Angle", "--method", "linear", "--out", "{tmp}/m.txt"], "must end in .json"),
        (
            ["fit", "Angle", "--method", "linear", "--demos", "9", "--out", "{tmp}/m.json"],
            "out of range",
        ),
        (["eval", "{tmp}/absent.json", "Angle"], "cannot read"),
        (["eval", "{tmp}/corrupt.json", "Angle"], "model file"),
        (["eval", "{model}", "Angle", "--metrics", "accuracy"], "unknown metric(s) accuracy"),
        (["eval", "{model}", "{data3}"], "dimension 2 but the data has dimension 3"),
        (["rollout", "{model}", "--start", "1,2,3"], "dimension 2, got 3"),
        (["rollout", "{model}", "--start", "a,b"], "comma-separated numbers"),
        (["rollout", "{model}", "--start", "1,2", "--dt", "0"], "--dt"),
        (["plot", "{model}", "Angle", "--kind", "3d", "--out", "{tmp}/f.png"], "dimension >= 3"),
        (["plot", "{model}", "Angle", "--out", "{tmp}/f.jpg"], "must end in .png"),
        (["plot", "{model}", "--bounds", "1,2,3", "--out", "{tmp}/f.png"], "expected 4 numbers"),
        (["bench", "lasa", "--methods", "nope", "--out", "{tmp}/b"], "unknown method 'nope'"),
        (
            ["bench", "lasa", "--shapes", "Circle", "--out", "{tmp}/b"],
            "unknown LASA shape 'Circle'",
        ),
        (["bench", "lasa", "--option", "gain=1", "--out", "{tmp}/b"], "METHOD.key=value"),
        (
            ["sim", "--method", "seds", "--pattern", "1", "--duration", "-1", "--out", "{tmp}/s"],
            "--duration",
        ),
    ],
)
def test_bad_input_exits_2_with_one_clear_line(capsys, tmp_path, model_file, data3, argv, message):
    (tmp_path / "corrupt.json").write_text(
        '{"format": "dsmotion-model", "schema_version": 1, "model": {"type": "linear"'
    )
    argv = [a.format(tmp=tmp_path, model=model_file, data3=data3) for a in argv]
    code, out, err = run(capsys, *argv)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"dsmotion {argv[0]}")
    assert message in lines[0]
    assert "Traceback" not in err


def test_argument_errors_exit_2(capsys):
    code, _, err = run(capsys, "fit", "Angle", "--method", "linear")  # no --out
    assert code == 2 and "--out" in err
    code, _, err = run(capsys, "plot", "m.json", "--out", "f.png", "--kind", "movie")
    assert code == 2 and "invalid choice" in err
    code, _, err = run(
        capsys, "sim", "--method", "seds", "--pattern", "4", "--duration", "1", "--out", "x"
    )
    assert code == 2 and "invalid choice" in err


def test_other_failures_exit_1(capsys, tmp_path):
    registry.register("raising", __name__, "RaisingLearner")
    try:
        code, _, err = run(
            capsys, "fit", "Angle", "--method", "raising", "--out", tmp_path / "m.json"
        )
        assert code == 1
        assert (
            "dsmotion fit: failed: RuntimeError: something broke inside" in err
            and "Traceback" not in err
        )
        code, _, err = run(
            capsys,
            "--traceback",
            "fit",
            "Angle",
            "--method",
            "raising",
            "--out",
            tmp_path / "m.json",
        )
        assert code == 1 and "Traceback" in err
    finally:
        registry._REGISTRY.pop("raising", None)


def test_eval_table_and_json_match_the_metrics(capsys, model_file):
    model = dm.load_model(str(model_file))
    ref = evaluate(
        model, load_lasa("Angle"), ["cosine_similarity", "vrmse", "convergence_rate"], n_starts=20
    )
    code, out, _ = run(
        capsys,
        "eval",
        model_file,
        "Angle",
        "--json",
        "--starts",
        "20",
        "--metrics",
        "cosine_similarity,vrmse,convergence_rate,query_us",
    )
    assert code == 0
    obj = json.loads(out)
    assert obj["data"] == "lasa:Angle" and obj["method"] == "linear" and obj["n_demos"] == 7
    for k, v in ref.items():
        assert obj["metrics"][k] == pytest.approx(v)
    assert obj["metrics"]["query_us"] > 0
    code, out, _ = run(
        capsys,
        "eval",
        model_file,
        "lasa:Angle",
        "--metrics",
        "cosine_similarity,vrmse",
        "--demos",
        "4,5,6",
    )
    assert code == 0
    ref = evaluate(model, load_lasa("Angle")[[4, 5, 6]], ["cosine_similarity", "vrmse"])
    assert re.search(rf"cosine_similarity\s*│\s*{ref['cosine_similarity']:.4f}", out)
    assert f"{ref['vrmse']:.4g}" in out
    assert obj["goal_mismatch"] is None


def test_fit_reads_a_tab_separated_tsv(capsys, tmp_path):
    d = load_lasa("Angle")[[0, 1]]
    save_csv(d, tmp_path / "a.csv")
    (tmp_path / "a.tsv").write_text((tmp_path / "a.csv").read_text().replace(",", "\t"))
    code, out, err = run(
        capsys, "fit", tmp_path / "a.tsv", "--method", "linear", "--out", tmp_path / "m.json"
    )
    assert code == 0, err
    assert dm.load_model(str(tmp_path / "m.json")).dim == 2


def test_eval_on_data_in_another_unit_warns(capsys, tmp_path, model_file):
    # LASA is in mm with its goal at the origin; the same shape shifted by its own extent is
    # data of another frame: the figures are computed and the mismatch is said
    d = load_lasa("Angle")
    shifted = Demonstrations.from_arrays(
        [tr.positions + [60.0, 40.0] for tr in d], [tr.times for tr in d]
    )
    save_npz(shifted, tmp_path / "shifted.npz")
    args = ["eval", model_file, tmp_path / "shifted.npz", "--metrics", "vrmse", "--json"]
    code, out, err = run(capsys, *args)
    assert code == 0
    assert "dsmotion eval: warning: the data's goal [60.0, 40.0] is 72.11 from" in err
    assert "another frame or unit" in json.loads(out)["goal_mismatch"]


def test_rollout_to_csv_and_stdout(capsys, tmp_path, model_file):
    out_csv = tmp_path / "traj.csv"
    code, out, _ = run(
        capsys,
        "rollout",
        model_file,
        "--start",
        "-10,5",
        "--dt",
        "0.01",
        "--t-max",
        "10",
        "--out",
        out_csv,
    )
    assert code == 0 and "reached the goal" in out
    traj = load_csv(out_csv)  # the dsmotion CSV layout, readable as data
    tr = traj[0]
    np.testing.assert_allclose(tr.start, [-10.0, 5.0])
    # f = -2 (x - 0): x(t) = x0 exp(-2t)
    np.testing.assert_allclose(tr.positions[100], np.array([-10.0, 5.0]) * np.exp(-2.0), rtol=1e-6)
    np.testing.assert_allclose(tr.velocities, -2.0 * tr.positions)
    code, out, err = run(
        capsys, "rollout", model_file, "--start=-1,1", "--t-max", "0.05", "--dt", "0.01"
    )
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[1] == "demo,t,x1,x2,v1,v2" and len(lines) == 2 + 6
    assert "did not reach" in err


def test_plot_every_kind(capsys, tmp_path, model_file, data3):
    for kind in ("field", "speed", "lyapunov"):
        code, out, _ = run(
            capsys,
            "plot",
            model_file,
            "Angle",
            "--kind",
            kind,
            "--resolution",
            "20",
            "--out",
            tmp_path / f"{kind}.png",
        )
        assert code == 0, out
        assert (tmp_path / f"{kind}.png").read_bytes()[:4] == b"\x89PNG"
    # Without DATA the extent comes from the bounds recorded in the model file.
    code, _, _ = run(
        capsys, "plot", model_file, "--resolution", "20", "--out", tmp_path / "nodata.png"
    )
    assert code == 0 and (tmp_path / "nodata.png").is_file()
    m3 = tmp_path / "m3.json"
    assert run(capsys, "fit", data3, "--method", "linear", "--out", m3)[0] == 0
    code, _, _ = run(capsys, "plot", m3, data3, "--kind", "3d", "--out", tmp_path / "three.png")
    assert code == 0 and (tmp_path / "three.png").read_bytes()[:4] == b"\x89PNG"
    code, _, _ = run(capsys, "plot", m3, "--kind", "3d", "--out", tmp_path / "three_nodata.png")
    assert code == 0
    bare = tmp_path / "bare.json"
    dm.LinearDS(-np.eye(2), [0.0, 0.0]).save(str(bare))
    code, _, err = run(capsys, "plot", bare, "--out", tmp_path / "bare.png")
    assert code == 2 and "--bounds" in err
    assert (
        run(capsys, "plot", bare, "--bounds", "-1,1,-1,1", "--out", tmp_path / "bare.png")[0] == 0
    )


def test_bench_lasa_tiny(capsys, tmp_path):
    out_dir = tmp_path / "bench"
    argv = ["bench", "lasa", "--methods", "linear", "--shapes", "Angle", "--protocols", "all"]
    argv += ["--starts", "5", "--workers", "1", "--metrics", "cosine_similarity,vrmse"]
    argv += ["--no-figures", "--no-progress", "--option", "linear.gain=0.5", "--out", out_dir]
    code, out, _ = run(capsys, *argv)
    assert code == 0, out
    from dsmotion.bench import load_results

    obj = load_results(out_dir / "results.json")
    e = obj["results"]["Angle"]["linear"]["all"]
    assert obj["config"]["method_options"] == {"linear": {"gain": 0.5}}
    assert f"{e['cosine_similarity']:.4f}" in out and "1 job(s) computed" in out
    code, out, _ = run(capsys, *argv)  # the same command again: everything is reused
    assert code == 0 and "0 job(s) computed, 1 reused" in out


def test_sim_reports_a_missing_robot(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dsmotion.robot.experiment", None)  # import -> ImportError
    code, _, err = run(
        capsys,
        "sim",
        "--method",
        "seds",
        "--pattern",
        "1",
        "--duration",
        "2",
        "--out",
        tmp_path / "s",
    )
    assert code == 2
    assert (
        err.count("\n") == 1
        and "simulation not available" in err
        and "dsmotion.robot.experiment" in err
    )


def test_sim_calls_run_experiment(capsys, tmp_path, monkeypatch):
    calls = []

    def fake_run_experiment(method, pattern, duration=10.0, realtime=False, out_dir="x"):
        calls.append(
            dict(
                method=method,
                pattern=pattern,
                duration=duration,
                realtime=realtime,
                out_dir=out_dir,
            )
        )
        return {
            "method": method,
            "reached_goal": 5,
            "final_distance_mean": 0.0012,
            "timing": {"controller_median_us": 21.5},
            "runs": [{"index": 0}],
        }

    fake = types.ModuleType("dsmotion.robot.experiment")
    fake.run_experiment = fake_run_experiment
    monkeypatch.setitem(sys.modules, "dsmotion.robot.experiment", fake)
    code, out, _ = run(
        capsys,
        "sim",
        "--method",
        "seds",
        "--pattern",
        "2",
        "--duration",
        "1.5",
        "--realtime",
        "--out",
        tmp_path / "s",
    )
    assert code == 0
    assert calls == [
        dict(method="seds", pattern=2, duration=1.5, realtime=True, out_dir=str(tmp_path / "s"))
    ]
    assert (
        re.search(r"final_distance_mean\s*│\s*0\.0012", out)
        and "timing.controller_median_us" in out
    )
    assert "runs" not in [r[0] for r in _printed_rows(out)]  # bulky entries are left out


def test_summary_items_flatten_and_skip_bulk():
    items = dict(
        _summary_items(
            {
                "a": 1.23456789,
                "b": {"c": 2, "d": {"e": 1}},
                "runs": [1, 2],
                "v": [1.0, 2.0],
                "s": "x",
            }
        )
    )
    assert items == {"a": "1.23457", "b.c": "2", "v": "[1, 2]", "s": "x"}


def test_methods_lists_the_registry(capsys):
    code, out, _ = run(capsys, "methods")
    assert code == 0 and "linear" in out and "available" in out


def test_parse_options():
    assert parse_options(["a=1", "b=0.5", "c=true", "d=[1, 2]", "e=hello", "f=None", 'g="7"']) == {
        "a": 1,
        "b": 0.5,
        "c": True,
        "d": [1, 2],
        "e": "hello",
        "f": None,
        "g": "7",
    }
    with pytest.raises(InvalidInputError, match="given twice"):
        parse_options(["a=1", "a=2"])


def _printed_rows(text):
    """(label, cells) of every body row of the rich tables in ``text``."""
    rows = []
    for line in text.splitlines():
        if line.startswith("│"):
            cells = [c.strip() for c in line.strip().strip("│").split("│")]
            rows.append(cells)
    return rows


def test_demo_quick_reports_what_it_printed(capsys, tmp_path, monkeypatch):
    methods = [m for m in ("linear", "diffeo") if m in registry.available_methods()]
    monkeypatch.setattr(
        registry, "available_methods", lambda: list(methods)
    )  # "every available method"
    sim_calls = []

    def fake_runner():
        def run_experiment(method, pattern, duration, realtime, out_dir, n_reproductions=5):
            sim_calls.append((method, pattern, duration, n_reproductions))
            from pathlib import Path

            Path(out_dir).mkdir(parents=True, exist_ok=True)
            (Path(out_dir) / "reproductions.png").write_bytes(b"\x89PNG fake")
            return {
                "method": method,
                "reached_goal": 1,
                "final_distance_mean": 0.004,
                "figure": str(Path(out_dir) / "reproductions.png"),
            }

        return run_experiment

    import dsmotion.cli.robot as robot_cmd

    monkeypatch.setattr(robot_cmd, "robot_runner", fake_runner)
    out_dir = tmp_path / "demo"
    code, out, err = run(
        capsys, "demo", "--quick", "--out", out_dir, "--workers", "2", "--no-progress"
    )
    assert code == 0, err
    report = (out_dir / "report.md").read_text()
    rows = _printed_rows(out)
    metric_rows = [r for r in rows if len(r) == 11]  # label + 8 metrics + train s + query µs
    assert len(metric_rows) == 2 * len(methods)  # the means table and the per-shape table
    for cells in metric_rows:
        assert "| " + " | ".join(cells) + " |" in report, cells
    assert "**50 random starts**" in report and "Angle" in report
    obj = json.loads((out_dir / "results.json").read_text())
    assert obj["config"]["methods"] == methods and obj["config"]["n_starts"] == 50
    for m in methods:
        cs = obj["results"]["Angle"][m]["all"]["cosine_similarity"]
        assert f"{cs:.4f}" in report
    for rel in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report):
        assert (out_dir / rel).is_file(), rel
    assert "figures/Angle.png" in report and "figures/Angle_speed.png" in report
    assert sim_calls == [("linear", 1, 2.0, 1)]
    assert "final_distance_mean" in report and "sim/reproductions.png" in report
    # A second run starts afresh unless --resume is given.
    code, _, _ = run(
        capsys,
        "demo",
        "--quick",
        "--out",
        out_dir,
        "--workers",
        "1",
        "--no-progress",
        "--no-sim",
        "--resume",
    )
    assert code == 0
    assert json.loads((out_dir / "results.json").read_text())["run"]["computed"] == 0
    assert "skipped: --no-sim was given" in (out_dir / "report.md").read_text()


def test_console_script_module_entry():
    r = subprocess.run(
        [sys.executable, "-m", "dsmotion.cli", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0
    assert r.stdout.startswith("usage: dsmotion") and "demo" in r.stdout and "bench" in r.stdout


def test_fit_prints_a_stop_on_the_way_as_a_warning_and_strict_still_passes(capsys, tmp_path):
    # a reach, a grasp (0.5 s still) and a retreat: the data's DemonstrationWarning is printed
    # like the model's warnings, and --strict does not fail on it (the model is accepted)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    import unseen_cases

    case = unseen_cases.make("retreat_after_grasp")
    path = tmp_path / "grasp.npz"
    save_npz(case.data, path)
    code, out, err = run(
        capsys, "fit", path, "--method", "diffeo_refined", "--out", tmp_path / "m.json", "--strict"
    )
    assert code == 0 and "saved" in out, err
    lines = [ln for ln in err.splitlines() if "DemonstrationWarning" in ln]
    assert len(lines) == 2 and all(ln.startswith("dsmotion fit: warning: ") for ln in lines), err
    assert "stops from t = " in lines[0], lines[0]
