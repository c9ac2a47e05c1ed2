"""The demo surfaces what the fits' acceptance checks said (their FitWarning / ShapeWarning), in the
console and in report.md, instead of leaving them in results.json only."""

from __future__ import annotations

from dsmotion.cli.demo import _first_sentence
from dsmotion.cli.demo_report import DemoRun, _metrics

SHAPE = (
    "ShapeWarning: SEDS: the model does not follow the demonstrations' shape: the reproduction "
    "from the start of 'WShape[6]' is 0.258 of the data's extent away from it (DTW per point), "
    "above the fidelity threshold 0.175"
)


def test_first_sentence_keeps_the_category_and_the_figure_and_drops_the_parenthesis() -> None:
    line = _first_sentence(SHAPE)
    assert line.startswith("ShapeWarning: SEDS: the model does not follow")
    assert "0.258 of the data's extent" in line
    assert "DTW per point" not in line


def test_report_lists_every_warning_of_the_fits() -> None:
    run = DemoRun(quick=True, shapes=["WShape"], methods=["seds"], missing=[])
    assert "Warnings of the fits" not in "\n".join(_metrics(run))
    run.warnings.append(("WShape", "seds", SHAPE))
    text = "\n".join(_metrics(run))
    assert "### Warnings of the fits" in text
    assert f"- WShape · seds: {SHAPE}" in text
