"""The hand-written stubs `_core.pyi` agree with the compiled module (mypy stubtest)."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

import dsmotion


def test_stubs_match_the_compiled_module():
    pytest.importorskip("mypy")
    pkg = pathlib.Path(dsmotion.__file__).parent
    assert (pkg / "_core.pyi").is_file() and (pkg / "py.typed").is_file()
    proc = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "dsmotion._core"],
        cwd=pkg.parent,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
