"""The conventions of issue 15 on the command line: progress on stderr, tables that never break a
number, files that honour the umask, figure formats, ``--version`` and ``python -m dsmotion``,
messages that name the option to use, and the viewer's headless skip."""

from __future__ import annotations

import io
import os
import re
import stat
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import dsmotion as dm
from dsmotion import _progress
from dsmotion.cli import main
from dsmotion.cli.progress import RichDisplay, command_display
from dsmotion.cli.tables import print_metric_table


def run(capsys, *argv):
    code = main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("conv") / "angle.json"
    assert main(["fit", "Angle", "--method", "linear", "--out", str(path)]) == 0
    return path


def _terminal_console(width=100):
    from rich.console import Console

    buf = io.StringIO()
    return Console(file=buf, force_terminal=True, width=width, color_system=None), buf


# ---------------------------------------------------------------- item 7: --version, python -m
def test_version_and_python_m_dsmotion(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.strip() == f"dsmotion {dm.__version__}"
    r = subprocess.run(
        [sys.executable, "-m", "dsmotion", "--version"], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0 and r.stdout.strip() == f"dsmotion {dm.__version__}"
    r = subprocess.run(
        [sys.executable, "-m", "dsmotion", "methods"], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0 and "seds" in r.stdout


# ---------------------------------------------------------------- item 2: progress
def test_rich_display_nests_tasks_and_leaves_one_line_per_finished_task():
    con, buf = _terminal_console()
    display = RichDisplay(con)
    with _progress.displaying(display):
        with _progress.task("fitting seds", total=2) as outer:
            with _progress.task("candidate 1", total=3) as inner:
                inner.advance()
                inner.describe("candidate 1 of 2")
                assert [t.description for t in display._progress.tasks] == [
                    "fitting seds",
                    "  └ candidate 1 of 2",
                ]
            outer.advance(2)
        with pytest.raises(ValueError), _progress.task("failing step"):
            raise ValueError("boom")
    display.close()
    text = buf.getvalue()
    assert re.search(r"✓ fitting seds \(\d+\.\d s\)", text)
    assert "✓ failing step" not in text  # a failed task leaves no "done" line
    assert "✓ candidate" not in text  # nested tasks disappear when they end


def test_command_display_only_on_a_terminal_and_not_with_no_progress():
    con, _ = _terminal_console()
    with command_display(True, con) as d:
        assert isinstance(d, RichDisplay) and _progress._display() is d
    assert _progress._display() is None
    with command_display(False, con) as d:
        assert d is None
    from rich.console import Console

    with command_display(True, Console(file=io.StringIO())) as d:
        assert d is None  # not a terminal: nothing drawn, no control characters in logs


def test_fit_and_eval_show_progress_on_a_terminal(capsys, monkeypatch, tmp_path, model_file):
    monkeypatch.setenv("TTY_COMPATIBLE", "1")  # rich: treat stderr as a terminal
    code, out, err = run(capsys, "fit", "Angle", "--method", "linear", "--out", tmp_path / "m.json")
    assert code == 0 and "saved" in out
    assert "fitting linear on lasa:Angle (7 demonstrations)" in err
    code, out, err = run(capsys, "eval", model_file, "Angle", "--starts", "20")
    assert code == 0 and "evaluating angle.json on lasa:Angle" in err
    code, _, err = run(capsys, "--no-progress", "eval", model_file, "Angle", "--starts", "20")
    assert code == 0 and "evaluating" not in err
    monkeypatch.setenv("TTY_COMPATIBLE", "0")
    code, _, err = run(capsys, "eval", model_file, "Angle", "--starts", "20")
    assert code == 0 and err == ""


# ---------------------------------------------------------------- item 4: tables at 80 columns
def test_tables_never_break_a_number_at_80_columns():
    columns = [f"metric {k}" for k in range(10)]
    cells = [[f"{(k + 1) * 1.641e5 * (i + 1):.3e}" for k in range(10)] for i in range(3)]
    labels = ["seds", "diffeo_refined", "lmds_diffeo"]
    for width in (80, 60, 200):
        con, buf = _terminal_console(width)
        print_metric_table(con, "means", labels, columns, cells, "method")
        text = buf.getvalue()
        assert max(len(line) for line in text.splitlines()) <= width
        for row in cells:
            for c in row:
                assert c in text, (width, c)  # whole, on one line
        for lab in labels:
            assert lab in text


# ---------------------------------------------------------------- item 5: umask
def _modes(folder: Path) -> dict[str, int]:
    return {
        str(p.relative_to(folder)): stat.S_IMODE(p.stat().st_mode)
        for p in folder.rglob("*")
        if p.is_file()
    }


def test_every_written_file_honours_the_umask(capsys, tmp_path, model_file):
    old = os.umask(0o022)
    try:
        assert (
            run(capsys, "fit", "Angle", "--method", "linear", "--out", tmp_path / "m.json")[0] == 0
        )
        assert (
            run(capsys, "rollout", model_file, "--start=-10,5", "--out", tmp_path / "r.csv")[0] == 0
        )
        for suffix in ("png", "pdf", "svg"):
            argv = ["plot", model_file, "Angle", "--resolution", "12", "--out"]
            assert run(capsys, *argv, tmp_path / f"f.{suffix}")[0] == 0
        argv = ["demo", "--quick", "--methods", "linear", "--no-sim", "--workers", "1"]
        assert run(capsys, *argv, "--no-progress", "--out", tmp_path / "demo")[0] == 0
    finally:
        os.umask(old)
    modes = _modes(tmp_path)
    assert {"m.json", "r.csv", "f.png", "demo/report.md", "demo/results.json"} <= set(modes)
    assert any(k.startswith("demo/figures/") for k in modes)
    bad = {k: oct(v) for k, v in modes.items() if v != 0o644}
    assert not bad, bad


# ---------------------------------------------------------------- item 7: figures
def test_plot_writes_png_pdf_svg_by_suffix_and_rejects_others(capsys, tmp_path, model_file):
    heads = {"png": b"\x89PNG", "pdf": b"%PDF"}
    for suffix in ("png", "pdf", "svg", "PDF"):
        out = tmp_path / f"field.{suffix}"
        argv = ["plot", model_file, "Angle", "--resolution", "12", "--out", out]
        assert run(capsys, *argv)[0] == 0
        data = out.read_bytes()
        if suffix.lower() == "svg":
            assert b"<svg" in data[:2000]
        else:
            assert data.startswith(heads[suffix.lower()])
    code, _, err = run(capsys, "plot", model_file, "--out", tmp_path / "f.jpg")
    assert code == 2 and ".png or .pdf or .svg" in err


def test_speed_time_plot_with_and_without_data(capsys, tmp_path, model_file):
    out = tmp_path / "st.png"
    assert run(capsys, "plot", model_file, "Angle", "--kind", "speed-time", "--out", out)[0] == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    # Without DATA the demonstrations are reloaded from the model file's `data` (lasa:Angle).
    code, out_text, _ = run(
        capsys, "plot", model_file, "--kind", "speed-time", "--out", tmp_path / "st2.png"
    )
    assert code == 0 and "speed-time" in out_text
    bare = tmp_path / "bare.json"
    dm.LinearDS(-np.eye(2), [0.0, 0.0]).save(str(bare))
    code, _, err = run(capsys, "plot", bare, "--kind", "speed-time", "--out", tmp_path / "x.png")
    assert code == 2 and "give DATA" in err


def test_speed_profile_and_3d_figures_have_legends_inside_and_upright_labels():
    from dsmotion import plotting
    from dsmotion.data import Demonstrations

    s = np.linspace(0.0, 1.0, 50)[:, None]
    a = np.hstack([0.4 * (1 - s), 0.2 * np.sin(np.pi * s), 0.3 + 0.1 * (1 - s)])
    demos = Demonstrations.from_arrays([a, a * 1.05], dt=0.02, goal=[0.0, 0.0, 0.3])
    model = dm.LinearDS(-np.eye(3), [0.0, 0.0, 0.3])
    fig = plotting.plot_trajectories_3d(
        demos, "auto", model=model, units="m", axis_names=("x", "y", "z")
    )
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("x [m]", "y [m]", "z [m]")
    assert ax.zaxis.get_rotate_label("z [m]") is False and ax.get_legend() is not None
    w, h = fig.get_size_inches() * fig.dpi
    assert w >= 600 and h >= 500  # was 462 x 396 px in the robot experiment
    fig = plotting.plot_speed_profile(demos, model, units="m")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "t [s]" and ax.get_ylabel() == "speed [m/s]"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["demonstrations", "reproductions"]
    np.testing.assert_allclose(ax.lines[0].get_ydata(), np.linalg.norm(demos[0].velocities, axis=1))


def test_methods_figure_has_one_legend_inside_a_panel():
    from dsmotion import plotting
    from dsmotion.data import load_lasa

    demos = load_lasa("Angle")[[0, 1]]
    fig = plotting.plot_methods(
        {"a": dm.LinearDS(-np.eye(2), [0.0, 0.0]), "b": "failed"}, demos, resolution=10
    )
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert len(legends) == 1


# ---------------------------------------------------------------- item 7: messages, --out
def test_no_t_column_names_dt(capsys, tmp_path):
    csv = tmp_path / "no_t.csv"
    csv.write_text("demo,x1,x2\na,1,2\na,0.5,1\na,0,0\n")
    code, _, err = run(capsys, "fit", csv, "--method", "linear", "--out", tmp_path / "m.json")
    assert code == 2 and "no 't' column" in err and "--dt" in err
    code, _, _ = run(
        capsys, "fit", csv, "--method", "linear", "--dt", "0.1", "--out", tmp_path / "m.json"
    )
    assert code == 0


@pytest.mark.parametrize(
    "argv",
    [
        ["plot", "{model}", "Angle", "--out", "/nonexistent_dsm/f.png"],
        ["rollout", "{model}", "--start", "1,2", "--out", "/nonexistent_dsm/r.csv"],
        ["demo", "--quick", "--out", "/nonexistent_dsm/a/demo"],
    ],
)
def test_out_into_a_missing_folder_creates_nothing(capsys, model_file, argv):
    argv = [a.format(model=model_file) for a in argv]
    code, _, err = run(capsys, *argv)
    assert code == 2 and "does not exist" in err
    assert not Path("/nonexistent_dsm").exists()


# ---------------------------------------------------------------- item 1: the sim hint
def test_missing_simulation_dependency_names_the_sim_extra(capsys, tmp_path, monkeypatch):
    for name in [m for m in sys.modules if m.startswith("dsmotion.robot")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco -> ImportError(name="mujoco")
    argv = ["sim", "--method", "linear", "--pattern", "1", "--duration", "1", "--out"]
    code, _, err = run(capsys, *argv, tmp_path / "s")
    assert code == 2 and "pip install 'dsmotion[sim]'" in err and "mujoco" in err
    from dsmotion.cli.demo import _run_sim

    status = _run_sim(tmp_path, ["linear"], quick=True).status
    assert status.startswith("skipped: simulation not available") and "dsmotion[sim]" in status


# ---------------------------------------------------------------- item 10: the viewer
def _fake_sim_module(calls):
    def run_experiment(method, pattern, duration, realtime, out_dir, n_reproductions=5):
        calls.append(method)
        Path(out_dir, "run_0.dsrec").write_bytes(b"not read when headless")
        return {"method": method, "reached_goal": 1}

    fake = types.ModuleType("dsmotion.robot.experiment")
    fake.run_experiment = run_experiment
    return fake


def test_sim_viewer_skips_cleanly_without_a_display(capsys, tmp_path, monkeypatch):
    calls = []
    monkeypatch.setitem(sys.modules, "dsmotion.robot.experiment", _fake_sim_module(calls))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    argv = ["sim", "--method", "linear", "--pattern", "1", "--duration", "1", "--viewer"]
    code, out, err = run(capsys, *argv, "--out", tmp_path / "s")
    assert code == 0, err
    assert calls == ["linear"] and "viewer: skipped, no display" in out


def test_headless_reason():
    from dsmotion.cli.viewer import headless_reason

    assert "no display" in headless_reason({}, "linux")
    assert headless_reason({"DISPLAY": ":0"}, "linux") is None
    assert headless_reason({"WAYLAND_DISPLAY": "wayland-0"}, "linux") is None


def test_viewer_replays_every_run_until_the_window_closes():
    pytest.importorskip("mujoco")
    from dsmotion.cli.viewer import replay
    from dsmotion.robot.panda import build_panda

    panda = build_panda()
    shown = []

    class View:
        def __init__(self, limit):
            self.limit = limit

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def is_running(self):
            return len(shown) < self.limit

        def sync(self):
            shown.append(1)

    q = np.tile(np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]), (100, 1))
    n = replay(
        lambda m, d: View(10**6),
        panda.mj_model,
        panda.qpos_adr,
        [q, q],
        fps=50,
        sleep=lambda s: None,
    )
    assert n == 2 * 5 == len(shown)  # every 20th sample of two 100-sample runs
    shown.clear()
    n = replay(
        lambda m, d: View(3), panda.mj_model, panda.qpos_adr, [q, q], fps=50, sleep=lambda s: None
    )
    assert n == 3  # stops when the window is closed


# ---------------------------------------------------------------- item 6: sim outputs feed back
@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    pytest.importorskip("mujoco")
    pytest.importorskip("pinocchio")
    out = tmp_path_factory.mktemp("sim") / "sim"
    old = os.umask(0o022)
    try:
        argv = ["sim", "--method", "linear", "--pattern", "1", "--duration", "1", "--out", out]
        assert main(list(map(str, argv))) == 0
    finally:
        os.umask(old)
    return out


def test_every_file_sim_writes_opens_with_the_matching_command(capsys, sim_dir):
    files = {p.name for p in sim_dir.iterdir()}
    assert {"model.json", "demonstrations.npz", "demonstrations_joint.npz", "summary.json"} <= files
    model, meta = dm.load_model_with_metadata(str(sim_dir / "model.json"))
    assert meta["units"] == "m" and len(meta["bounds"]) == 2 and meta["data"].startswith("npz:")
    # plot without DATA: a 3-D model gives the 3-D figure, from the recorded data
    for extra in ([], ["--kind", "field"], ["--kind", "speed-time"]):
        out = sim_dir / f"plot{len(extra)}{extra[-1] if extra else ''}.png"
        code, _, err = run(capsys, "plot", sim_dir / "model.json", *extra, "--out", out)
        assert code == 0, err
    # eval on the Cartesian demonstrations and on the joint recordings (converted by FK)
    values = []
    for data in ("demonstrations.npz", "demonstrations_joint.npz"):
        argv = ["eval", sim_dir / "model.json", sim_dir / data, "--json"]
        code, out, err = run(capsys, *argv, "--metrics", "cosine_similarity,endpoint_error")
        assert code == 0, err
        values.append(__import__("json").loads(out)["metrics"])
    assert values[0]["cosine_similarity"] == pytest.approx(values[1]["cosine_similarity"], abs=1e-9)
    # runs, recordings and figures: the run recordings open with the robot loader
    from dsmotion.robot.loop import load_recording

    assert load_recording(sim_dir / "run_0.dsrec").q.shape[1] == 7
    fig = (sim_dir / "reproductions.png").read_bytes()
    w, h = int.from_bytes(fig[16:20], "big"), int.from_bytes(fig[20:24], "big")
    assert w >= 600 and h >= 500
    bad = {k: oct(v) for k, v in _modes(sim_dir).items() if v != 0o644}
    assert not bad, bad


# ---------------------------------------------------------------- sweeps from the command line
def test_sweep_command_runs_the_grid_and_resumes(capsys, tmp_path):
    out = tmp_path / "sweep"
    argv = ["sweep", "--grid", "linear.gain=1,2", "--shapes", "Angle", "--protocols", "all"]
    argv += ["--starts", "5", "--workers", "1", "--metrics", "cosine_similarity", "--out", out]
    code, text, err = run(capsys, *argv, "--no-progress")
    assert code == 0, err
    import json

    obj = json.loads((out / "results.json").read_text())
    assert sorted(obj["config"]["variants"]) == ["linear[gain=1]", "linear[gain=2]"]
    assert "linear[gain=2]" in text and "2 job(s) computed" in text
    code, text, _ = run(capsys, *argv, "--no-progress")
    assert code == 0 and "0 job(s) computed, 2 reused" in text
    code, _, err = run(capsys, "sweep", "--grid", "linear.gain", "--out", tmp_path / "bad")
    assert code == 2 and "dsmotion sweep: error" in err


def test_bench_lasa_and_sweep_take_a_backend(capsys):
    from dsmotion.cli import build_parser

    args = build_parser().parse_args(
        ["bench", "lasa", "--out", "x", "--backend", "dask", "--scheduler", "tcp://h:8786"]
    )
    assert (args.backend, args.scheduler) == ("dask", "tcp://h:8786")
    args = build_parser().parse_args(["sweep", "--out", "x", "--backend", "ray"])
    assert args.backend == "ray" and args.scheduler is None
    code, _, err = run(capsys, "bench", "lasa", "--out", "x", "--backend", "spark")
    assert code == 2 and "invalid choice" in err


def test_version_does_not_import_the_benchmark():
    code = "import sys; from dsmotion.cli import main; main(['--version']); "
    code += "print('dsmotion.bench' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip().endswith("False"), r.stdout


def test_demo_runs_the_robot_with_the_sim_extra(capsys, tmp_path):
    """Item 1: with the sim extra installed the demo's report includes the simulated Panda run (a
    real one here), and its files open with the CLI like those of `dsmotion sim`."""
    pytest.importorskip("mujoco")
    pytest.importorskip("pinocchio")
    out = tmp_path / "demo"
    argv = ["demo", "--quick", "--methods", "linear", "--workers", "1", "--no-progress"]
    code, text, err = run(capsys, *argv, "--out", out)
    assert code == 0, err
    report = (out / "report.md").read_text()
    assert "linear learnt from demonstration pattern 1" in report and "skipped" not in report
    assert "![simulated Panda" in report and (out / "sim" / "reproductions.png").is_file()
    code, _, err = run(capsys, "plot", out / "sim" / "model.json", "--out", tmp_path / "s.png")
    assert code == 0, err
