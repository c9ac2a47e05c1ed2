"""The one ``json.dumps`` default hook (dsmotion._json.json_default), shared by the robot's
recordings and experiment files (it was written twice, with different NumPy coverage)."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from dsmotion._json import json_default


def test_numpy_values_and_paths_become_json():
    obj = {
        "a": np.arange(3.0),
        "f": np.float32(0.5),
        "i": np.int64(7),
        "b": np.bool_(True),
        "p": Path("x") / "y.json",
    }
    assert json.loads(json.dumps(obj, default=json_default)) == {
        "a": [0.0, 1.0, 2.0],
        "f": 0.5,
        "i": 7,
        "b": True,
        "p": str(Path("x") / "y.json"),
    }


def test_anything_else_is_a_type_error_naming_the_type():
    with pytest.raises(TypeError, match="not JSON serialisable: object"):
        json.dumps({"x": object()}, default=json_default)


@pytest.mark.parametrize(
    ("module", "name"),
    [
        ("dsmotion.robot.loop.recording", "_json_default"),
        ("dsmotion.robot.experiment", "json_default"),
    ],
)
def test_the_robot_modules_use_the_shared_hook(module, name):
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:  # the robot extra is not installed
        pytest.skip(str(exc))
    assert getattr(mod, name) is json_default
