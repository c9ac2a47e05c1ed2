"""The structure rules of issue 12, checked on the package by ``scripts/check_structure.py``.

The first tests run the checker on small trees written here, so that each rule is shown to catch
its violation (a long function, a long file, an import cycle hidden in a function, a block
repeated across files); the last ones run it on ``python/dsmotion`` itself.
"""

from __future__ import annotations

import importlib.util
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load_checker():
    spec = importlib.util.spec_from_file_location(
        "check_structure", REPO / "scripts" / "check_structure.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


cs = _load_checker()


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text), encoding="utf-8")
    (root / "__init__.py").touch()
    return root


def _long_function(name: str, n: int) -> str:
    body = "".join(f"    x{i} = {i}\n" for i in range(n - 2))
    return f"def {name}():\n{body}    return 0\n"


# --------------------------------------------------------------------------- the rules, shown


def test_long_function_is_found_and_a_listed_one_is_excused(tmp_path):
    root = _tree(tmp_path, {"a.py": _long_function("big", 81) + _long_function("ok", 80)})
    design = tmp_path / "design.md"
    problems = cs.check_functions(root, design)
    assert [p.message.split(" ")[0] for p in problems] == ["pkg/a.py::big"]
    design.write_text("## Functions over 80 lines\n| `pkg/a.py::big` | a reason |\n")
    assert cs.check_functions(root, design) == []


def test_listed_function_needs_a_reason_and_stale_entries_fail(tmp_path):
    root = _tree(tmp_path, {"a.py": _long_function("big", 81) + _long_function("ok", 10)})
    design = tmp_path / "design.md"
    design.write_text(
        "## Functions over 80 lines\n| function | why |\n|---|---|\n"
        "| `pkg/a.py::big` | |\n| `pkg/a.py::ok` | was long |\n| `pkg/a.py::gone` | x |\n"
        "## Elsewhere\n| `pkg/a.py::ok` | a table in another section does not count |\n"
    )
    messages = " | ".join(p.message for p in cs.check_functions(root, design))
    assert "big: listed without a reason" in messages
    assert "pkg/a.py::ok is listed" in messages and "has 10 lines" in messages
    assert "pkg/a.py::gone is listed" in messages and "not found" in messages


def test_nested_function_counts_in_its_factory_and_on_its_own(tmp_path):
    inner = textwrap.indent(_long_function("inner", 81), " " * 8)
    root = _tree(tmp_path, {"a.py": f"class C:\n    def make(self):\n{inner}"})
    names = sorted(p.message.split(" ")[0] for p in cs.check_functions(root, tmp_path / "x.md"))
    assert names == ["pkg/a.py::C.make", "pkg/a.py::C.make.inner"]


def test_long_file_is_found(tmp_path):
    root = _tree(tmp_path, {"a.py": "x = 1\n" * 601, "b.py": "x = 1\n" * 600})
    assert [p.message for p in cs.check_files(root)] == ["pkg/a.py: 601 lines > 600"]


def test_cycle_hidden_in_a_function_is_found(tmp_path):
    root = _tree(
        tmp_path,
        {
            "a.py": "from pkg import b\n",
            "b.py": "def f():\n    from .c import g\n    return g\n",
            "c.py": "import os\n\ndef g():\n    from pkg.a import h\n",
            "d.py": "from pkg import a, b\n",
        },
    )
    problems = cs.check_cycles(root)
    assert len(problems) == 1
    msg = problems[0].message
    assert msg.startswith("pkg.a (line 1) -> pkg.b (line 2) -> pkg.c (line 4) -> pkg.a"), msg


def test_package_init_and_relative_imports_resolve(tmp_path):
    root = _tree(
        tmp_path,
        {
            "sub/__init__.py": "from .x import X\n",
            "sub/x.py": "X = 1\n",
            "sub/y.py": "from . import x\nfrom .. import z\n",
            "z.py": "from pkg.sub import X\n",
        },
    )
    graph = cs.import_graph(root)
    assert graph["pkg.sub"] == {"pkg.sub.x": 1}
    assert graph["pkg.sub.y"] == {"pkg.sub.x": 1, "pkg.z": 2}
    assert graph["pkg.z"] == {"pkg.sub": 1}
    assert cs.check_cycles(root) == []
    (root / "sub" / "x.py").write_text("def late():\n    import pkg.z\n")
    assert len(cs.check_cycles(root)) == 1


def test_repeated_block_across_files_is_found(tmp_path):
    block = "".join(f"    total = total + values[{i}] * {i}\n" for i in range(7))
    a = f"import os\n\n\ndef f(values):\n    total = 0\n{block}    return total\n"
    b = f"# another file\ndef g(values, extra):\n    total = extra\n\n{block}    return total\n"
    root = _tree(tmp_path, {"a.py": a, "b.py": b, "c.py": "x = 1\n"})
    problems = cs.check_duplicates(root)
    assert [p.message for p in problems] == ["pkg/a.py:6-13 ~ pkg/b.py:5-12 (8 lines)"]


def test_duplicates_pass_over_imports_comments_brackets_and_headings(tmp_path):
    common = (
        "from x import (\n    a,\n    b,\n    c,\n    d,\n    e,\n    f,\n)\n"
        "# one\n# two\n# three\n# four\n# five\n# six\n"
        '"""\nParameters\n----------\nReturns\n-------\nRaises\n------\n"""\n'
        "x = [\n    (\n        {\n        },\n        [\n        ],\n    ),\n]\n"
    )
    exported = "__all__ = [\n" + "".join(f'    "name_{i}",\n' for i in range(8)) + "]\n"
    root = _tree(tmp_path, {"a.py": common + exported, "b.py": common + exported})
    assert cs.check_duplicates(root) == []
    (root / "b.py").write_text(common + "y = 1\nz = 2\nw = 3\nv = 4\nu = 5\nt = 6\n")
    (root / "a.py").write_text("y = 1\nz = 2\nw = 3\nv = 4\nu = 5\nt = 6\n" + common)
    assert len(cs.check_duplicates(root)) == 1


def test_command_line_exit_status(tmp_path, capsys):
    root = _tree(tmp_path, {"a.py": "x = 1\n" * 601})
    assert cs.main(["--root", str(root), "--only", "files", "--only", "cycles"]) == 1
    out = capsys.readouterr().out
    assert "files: 1 problem(s)" in out and "cycles: ok" in out
    assert cs.main(["--root", str(root), "--only", "cycles"]) == 0


# --------------------------------------------------------------------------- the package itself


@pytest.mark.parametrize("check", cs.CHECKS)
def test_package_follows_the_rule(check):
    problems = cs.run_checks(only=(check,))
    assert not problems, "\n".join(map(str, problems))
