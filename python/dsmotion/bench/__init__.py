"""Benchmarks of the learning methods.

:func:`run_lasa_benchmark` runs every LASA shape × method × protocol ("all", "split") in parallel,
resumably, and writes ``results.json`` (schema ``results.schema.json`` beside this file, documented
in ``docs/benchmark-schema.md``), ``summary.md``, the trained models and per-shape figures;
:func:`run_sweep` runs a grid of learner options the same way. The jobs run on a local process pool,
or on a Dask or Ray cluster (``backend=``).

Modules: ``lasa`` (the run), ``job`` (one job), ``runner`` (pool and clusters), ``report``
(summary, figures), ``schema`` (validation), ``sweep`` (grids), ``options`` (argument checks),
``progress``, ``realistic`` (the realistic-data suite).
"""

from dsmotion.bench.lasa import (
    ENTRY_NUMBERS,
    PROTOCOLS,
    SCHEMA_NAME,
    SCHEMA_VERSION,
    check_learner_options,
    format_value,
    load_results,
    measure_query_us,
    method_means,
    results_problems,
    results_schema,
    run_lasa_benchmark,
    summary_markdown,
    validate_results,
)
from dsmotion.bench.runner import BACKENDS

__all__ = [
    "BACKENDS",
    "ENTRY_NUMBERS",
    "PROTOCOLS",
    "SCHEMA_NAME",
    "SCHEMA_VERSION",
    "check_learner_options",
    "format_value",
    "load_results",
    "measure_query_us",
    "method_means",
    "results_problems",
    "results_schema",
    "run_lasa_benchmark",
    "summary_markdown",
    "validate_results",
]
