"""The README's first two commands are the project's contract: install-and-demo, and
install-and-test; CI (.ci/run) runs the second one verbatim."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO = "pip install . && dsmotion demo"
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
