"""Sweeps (dsmotion.bench.sweep): the grid, its names and checks, and the same jobs run on a Dask
cluster started in-process (distributed.LocalCluster, 2 workers) giving results identical to the
local process pool's, with the same resumable partial files."""

from __future__ import annotations

import argparse
import json

import pytest

from dsmotion.bench import load_results
from dsmotion.bench.sweep import (
    add_backend_arguments,
    add_sweep_arguments,
    expand_grid,
    parse_grid,
    run_sweep,
    run_sweep_from_args,
    sweep_table,
)
from dsmotion.errors import InvalidInputError, InvalidParameterError

SHAPES = ["Angle", "Sine"]
GRID = {"linear": {"gain": [1.0, 3.0]}, "diffeo": {"n_translations": [5, 10]}}
FAST = {"n_starts": 8, "query_calls": 50, "metrics": ["cosine_similarity", "vrmse", "dtw"]}
TIMINGS = ("train_seconds", "query_us")


def _without_timings(obj):
    return {
        s: {
            v: {p: {k: x for k, x in e.items() if k not in TIMINGS} for p, e in pp.items()}
            for v, pp in per.items()
        }
        for s, per in obj["results"].items()
    }


def test_grid_expands_into_named_variants_with_fixed_options_and_seeds():
    variants = expand_grid(
        ["linear", "seds"],
        {"linear": {"gain": [1.0, 2.5]}, "seds": {"n_components": [3, 5]}},
        seeds=[0, 1],
        method_options={"seds": {"n_restarts": 1}},
    )
    assert list(variants) == [
        "linear[gain=1.0]",
        "linear[gain=2.5]",
        "seds[n_components=3,seed=0]",
        "seds[n_components=3,seed=1]",
        "seds[n_components=5,seed=0]",
        "seds[n_components=5,seed=1]",
    ]  # linear takes no seed: it runs once per gain
    assert variants["seds[n_components=5,seed=1]"] == (
        "seds",
        {"n_restarts": 1, "n_components": 5, "seed": 1},
    )
    assert expand_grid(["linear"]) == {"linear": ("linear", {})}


def test_grid_mistakes_are_named():
    with pytest.raises(InvalidParameterError, match="takes no option 'gian'"):
        expand_grid(["linear"], {"linear": {"gian": [1.0]}})
    with pytest.raises(InvalidParameterError, match="not among the methods swept"):
        expand_grid(["linear"], {"seds": {"n_components": [3]}})
    with pytest.raises(InvalidParameterError, match="lists 1.0 twice"):
        expand_grid(["linear"], {"linear": {"gain": [1.0, 1.0]}})
    with pytest.raises(InvalidParameterError, match="both fixed and varied"):
        expand_grid(["linear"], {"linear": {"gain": [1.0]}}, method_options={"linear": {"gain": 2}})
    with pytest.raises(InvalidParameterError, match="must be a list"):
        expand_grid(["linear"], {"linear": {"gain": 1.0}})
    with pytest.raises(InvalidParameterError, match="gain"):  # a bad value fails before any job
        run_sweep(["linear"], {"linear": {"gain": [-1.0]}}, ["Angle"], "unused", progress=False)


def test_parse_grid():
    assert parse_grid(["seds.n_components=3,5", "diffeo.beta=[0.1,0.2],[0.3,0.4]"]) == {
        "seds": {"n_components": [3, 5]},
        "diffeo": {"beta": [[0.1, 0.2], [0.3, 0.4]]},
    }
    assert parse_grid(["linear.speed_limit_factor=None,2.0"]) == {
        "linear": {"speed_limit_factor": [None, 2.0]}
    }
    for bad in ("seds=3", "seds.n_components", "seds.=3", "seds.n_components="):
        with pytest.raises(InvalidInputError, match="METHOD.KEY=V1,V2"):
            parse_grid([bad])
    with pytest.raises(InvalidInputError, match="given twice"):
        parse_grid(["seds.tol=1", "seds.tol=2"])


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep-local")
    return out, run_sweep(grid=GRID, shapes=SHAPES, out_dir=out, workers=2, progress=False, **FAST)


def test_local_sweep_results(local_run):
    out, obj = local_run
    names = ["linear[gain=1.0]", "linear[gain=3.0]"]
    names += ["diffeo[n_translations=5]", "diffeo[n_translations=10]"]
    assert obj["config"]["methods"] == names and obj["config"]["protocols"] == ["split"]
    assert obj["config"]["variants"]["linear[gain=3.0]"] == {
        "method": "linear",
        "options": {"gain": 3.0},
    }
    assert load_results(out / "results.json")["results"] == obj["results"]
    for shape in SHAPES:
        for name in names:
            e = obj["results"][shape][name]["split"]
            assert e["error"] is None and 0 < e["cosine_similarity"] <= 1, (shape, name)
            meta = json.loads((out / e["model"]).read_text())["metadata"]
            assert meta["variant"] == name and meta["method"] == name.split("[")[0]
    slow, fast = (obj["results"]["Angle"][f"linear[gain={g}]"]["split"] for g in ("1.0", "3.0"))
    assert slow["vrmse"] != fast["vrmse"]  # the option reached the learner
    table = sweep_table(obj, "split")
    assert table.splitlines()[0].startswith("| variant | ok | cos sim ↑")
    assert len(table.splitlines()) == 2 + len(names)


def test_dask_cluster_gives_the_local_results(local_run, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, local = local_run
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster),
    ):
        on_cluster = dict(grid=GRID, shapes=SHAPES, out_dir=tmp_path, progress=False, **FAST)
        on_cluster.update(backend="dask", scheduler=cluster.scheduler_address)
        obj = run_sweep(**on_cluster)
        assert obj["run"]["backend"] == "dask" and obj["run"]["computed"] == 8
        assert _without_timings(obj) == _without_timings(local)
        assert obj["config"] == local["config"]
        # Resumable as the local run is: the partial files the cluster's jobs left are reused.
        (tmp_path / "partial" / "Angle__linear[gain=1.0]__split.json").unlink()
        again = run_sweep(**on_cluster)
    assert again["run"]["computed"] == 1 and again["run"]["reused"] == 7
    assert _without_timings(again) == _without_timings(local)


def test_backend_checks():
    with pytest.raises(InvalidParameterError, match="must be one of local, dask, ray"):
        run_sweep(["linear"], shapes=["Angle"], out_dir="unused", backend="slurm")
    with pytest.raises(InvalidParameterError, match="only the dask and ray backends"):
        run_sweep(["linear"], shapes=["Angle"], out_dir="unused", scheduler="tcp://x:1")


def test_command_line_functions(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    add_sweep_arguments(parser)
    args = parser.parse_args(
        ["--out", str(tmp_path), "--grid", "linear.gain=1,2", "--shapes", "Angle"]
        + ["--starts", "8", "--metrics", "cosine_similarity", "--no-progress", "--workers", "1"]
    )
    assert args.backend == "local" and args.scheduler is None
    obj = run_sweep_from_args(args)
    assert obj["config"]["methods"] == ["linear[gain=1]", "linear[gain=2]"]
    out = capsys.readouterr().out
    assert "| linear[gain=2] | 1/1 |" in out and "2 job(s) computed" in out
    bench = argparse.ArgumentParser()
    add_backend_arguments(bench)
    ns = bench.parse_args(["--backend", "dask", "--scheduler", "tcp://127.0.0.1:8786"])
    assert (ns.backend, ns.scheduler) == ("dask", "tcp://127.0.0.1:8786")
    with pytest.raises(SystemExit):
        bench.parse_args(["--backend", "slurm"])


def test_ray_cluster_gives_the_local_results(local_run, tmp_path):
    """Ray (the `cluster` extra): a local Ray instance, 2 jobs, the local pool's numbers."""
    pytest.importorskip("ray")
    _, local = local_run
    grid = {"linear": GRID["linear"]}
    obj = run_sweep(
        grid=grid, shapes=["Angle"], out_dir=tmp_path, progress=False, backend="ray", **FAST
    )
    assert obj["run"]["backend"] == "ray" and obj["run"]["computed"] == 2
    mine = _without_timings(obj)["Angle"]
    assert mine == {k: v for k, v in _without_timings(local)["Angle"].items() if k in mine}
    assert sorted(p.name for p in (tmp_path / "partial").iterdir()) == [
        "Angle__linear[gain=1.0]__split.json",
        "Angle__linear[gain=3.0]__split.json",
    ]
