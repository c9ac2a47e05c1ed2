"""The hand-written stubs `_core.pyi` agree with the compiled module (mypy stubtest)."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

import dsmotion


def test_stubs_match_the_compiled_module(tmp_path):
    pytest.importorskip("mypy")
    pkg = pathlib.Path(dsmotion.__file__).parent
    assert (pkg / "_core.pyi").is_file() and (pkg / "py.typed").is_file()
    proc = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "dsmotion._core"],
        # Run from an empty folder: mypy treats the working directory as user code, and
        # from site-packages (a non-editable install) the top-level modules there, such
        # as typing_extensions.py, would "shadow library modules" and abort the check.
        # The installed package is found like any PEP 561 package (or through the .pth
        # file of an editable install).
        cwd=tmp_path,
        env={k: v for k, v in os.environ.items() if k != "MYPYPATH"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
