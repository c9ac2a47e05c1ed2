"""Demonstration data: containers, loaders (LASA, CSV, NPZ) and preprocessing.

>>> from dsmotion.data import load_lasa, train_test_split
>>> demos = load_lasa("Angle")            # 7 demos x 1000 points, goal (0, 0)
>>> train, test = train_test_split(demos)  # LASA "split" protocol: 0-3 / 4-6
"""

from dsmotion.data.demonstrations import DemoIndexError, Demonstrations, Trajectory
from dsmotion.data.io import load_csv, load_npz, save_csv, save_npz
from dsmotion.data.lasa import (
    lasa_folder,
    lasa_shapes,
    load_lasa,
    multi_pattern_shapes,
    single_pattern_shapes,
)
from dsmotion.data.preprocess import (
    SPLIT_TEST,
    SPLIT_TRAIN,
    estimate_velocities,
    estimate_velocity_array,
    finite_difference_velocity_array,
    resample,
    savgol_velocity_array,
    smooth_positions,
    train_test_split,
    trim_rest,
)
from dsmotion.data.synthetic import (
    SYNTHETIC_CASES,
    make_case,
    synthetic_case_names,
    synthetic_cases,
)

__all__ = [
    "SPLIT_TEST",
    "SPLIT_TRAIN",
    "SYNTHETIC_CASES",
    "DemoIndexError",
    "Demonstrations",
    "Trajectory",
    "estimate_velocities",
    "estimate_velocity_array",
    "finite_difference_velocity_array",
    "lasa_folder",
    "lasa_shapes",
    "load_csv",
    "load_lasa",
    "load_npz",
    "make_case",
    "multi_pattern_shapes",
    "resample",
    "save_csv",
    "save_npz",
    "savgol_velocity_array",
    "single_pattern_shapes",
    "smooth_positions",
    "synthetic_case_names",
    "synthetic_cases",
    "train_test_split",
    "trim_rest",
]
