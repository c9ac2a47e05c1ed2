"""Mutation fuzzing of the model-file parser and the CSV / NPZ demonstration loaders.

Used by ``tests/test_fuzz.py`` (a few thousand cases in the normal test run) and by
``scripts/fuzz.py`` (millions of cases in worker processes, with a per-case hang watchdog).
It lives in the package, not in ``tests/``, so that the script and its worker processes import it
by name from any folder, with the installed (editable) package, and no ``sys.path`` edits.

A *case* is a deterministic function of ``(seed, index)``: :meth:`Fuzzer.make_case` rebuilds it
exactly, so a finding is reproduced by its two numbers (``scripts/fuzz.py --replay SEED:INDEX``).

Seeds
    Model files of every model type (``linear``, ``gmr``, ``seds``, ``diffeomorphic``, ``lmds``,
    ``speed_modulated``, ``speed_limited``), constructed by hand and, with ``fitted=True``, fitted
    by the learners on a LASA shape; small CSV and NPZ demonstration files in every layout.
Mutations
    numbers (±1e308, ±9e307, strings ``"nan"``/``"inf"``, 1e400, 0, -0, subnormals, sign flips,
    scalings); matrices (scaled by 1e308, a huge skew part, transposed, sign-flipped, rank
    deficient); structure (keys dropped, duplicated in the text, renamed, types swapped, arrays
    truncated, grown or nested, huge arrays within a bound, subtrees from other seeds spliced in);
    bytes (bit flips, truncation, deleted / repeated ranges, inserted tokens, two files spliced).
Oracle
    A model case passes when loading raises a :mod:`dsmotion.errors` class, or the model loads and
    :func:`dsmotion.reference.stability.stability_violations` returns ``[]``, a few velocities are
    finite (or raise a typed error), the velocity at the goal is zero, and, where the model type
    claims global stability, the velocity points downhill (``(x - x*)·f(x) < 0`` for the models
    with the Lyapunov function ½‖x − x*‖², ``V(x + h f) < V(x)`` with the core's ``lyapunov``
    otherwise). A loader case passes when it raises a :mod:`dsmotion.errors` class or returns
    valid demonstrations. Anything else is a finding: ``panic`` (a Rust panic), ``untyped``
    (another exception), ``unstable`` (accepted, but a check above fails), ``unpickled`` (the
    NPZ loader ran pickled code); ``hang``, ``crash`` and ``memory`` are detected by the script.
"""

from dsmotion._fuzz.cases import FINDINGS, OUTCOMES, TARGETS, Case, Outcome, Tripwire, classify
from dsmotion._fuzz.fuzzer import Fuzzer, run_range
from dsmotion._fuzz.oracle import demo_problems, dynamic_problems, model_length, model_problems
from dsmotion._fuzz.seeds import model_seeds

__all__ = [
    "FINDINGS",
    "OUTCOMES",
    "TARGETS",
    "Case",
    "Fuzzer",
    "Outcome",
    "Tripwire",
    "classify",
    "demo_problems",
    "dynamic_problems",
    "model_length",
    "model_problems",
    "model_seeds",
    "run_range",
]
