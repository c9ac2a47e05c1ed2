"""The README's first two commands are the project's contract: install-and-demo, and
install-and-test; CI (.ci/run) runs the second one verbatim."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEMO = 'pip install ".[sim]" && dsmotion demo'
TEST = 'pip install ".[test,sim,franka]" && bash scripts/test.sh'


def _bash_blocks(text: str) -> list[str]:
    return [
        m.group(1).strip()
        for m in re.finditer(r"^```(?:bash|sh|shell)[ \t]*\n(.*?)^```[ \t]*$", text, re.S | re.M)
    ]


def test_first_two_bash_blocks_are_the_commands():
    blocks = _bash_blocks((ROOT / "README.md").read_text(encoding="utf-8"))
    assert len(blocks) >= 2
    assert blocks[0] == DEMO
    assert blocks[1] == TEST


def test_ci_runs_the_test_command_verbatim():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert any(line.strip() == TEST for line in ci.splitlines())


def test_the_demo_command_exists():
    # `dsmotion` is the console script of pyproject.toml; its `demo` subcommand must exist.
    py = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert re.search(r'^dsmotion\s*=\s*"dsmotion\.cli:main"', py, re.M)
    from dsmotion.cli import build_parser

    assert build_parser().parse_args(["demo"]).command == "demo"


def test_block_parser_sees_only_fenced_bash():
    text = "x\n```python\nprint(1)\n```\n```bash\na && b\n```\n```\nplain\n```\n```bash\nc\n```\n"
    assert _bash_blocks(text) == ["a && b", "c"]


# ---------------------------------------------------------------- packaging (issue 15, item 8)
def _pyproject() -> dict:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_license_file_and_metadata():
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License") and "dsmotion developers" in text
    project = _pyproject()["project"]
    assert "License :: OSI Approved :: MIT License" in project["classifiers"]
    assert any(c.startswith("Programming Language :: Rust") for c in project["classifiers"])
    assert project["authors"] == [{"name": "dsmotion developers"}]
    # No invented addresses: every URL the metadata gives is a real scheme and no placeholder.
    for url in project.get("urls", {}).values():
        assert url.startswith("https://") and "example" not in url and ".invalid" not in url


def test_library_dependencies_are_ranges_not_exact_pins():
    project = _pyproject()["project"]
    reqs = list(project["dependencies"])
    for extra in ("sim", "franka"):
        reqs += project["optional-dependencies"][extra]
    pinned = [r for r in reqs if "==" in r]
    assert not pinned, pinned
    assert any(r.startswith("mujoco>=") and "<" in r for r in reqs)


def test_cargo_metadata_has_no_placeholder_repository():
    cargo = (ROOT / "Cargo.toml").read_text(encoding="utf-8")
    assert "example.invalid" not in cargo


# ---------------------------------------------------------------- docs that agree with the code
def test_robot_md_states_the_recording_row_length():
    pytest.importorskip("pinocchio")
    from dsmotion.robot.loop.recording import COLUMNS

    text = (ROOT / "docs" / "robot.md").read_text(encoding="utf-8")
    counts = [int(n) for n in re.findall(r"rows of (\d+)\b", text)]
    assert counts and all(n == len(COLUMNS) for n in counts), (counts, len(COLUMNS))


def test_cli_md_lists_the_plot_kinds_and_formats_of_the_code():
    from dsmotion.cli.plot import KINDS
    from dsmotion.plotting import FIGURE_FORMATS

    text = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    m = re.search(r"dsmotion plot .*--kind ([a-z0-9|-]+)\]", text)
    assert m and tuple(m.group(1).split("|")) == KINDS
    assert all(f"fig{suffix}" in text for suffix in FIGURE_FORMATS)
    # The sim's model file records its bounds (robot/experiment.py), as the plot section says.
    assert "`fit` and `sim` record them" in text
