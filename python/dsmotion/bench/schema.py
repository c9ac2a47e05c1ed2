"""The schema of ``results.json`` (``results.schema.json`` beside this file, JSON Schema 2020-12,
documented in ``docs/benchmark-schema.md``), validated with the :mod:`jsonschema` library."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path
from typing import Any

from dsmotion.bench.common import SCHEMA_NAME, SCHEMA_VERSION
from dsmotion.errors import DsmotionError, InvalidInputError

__all__ = ["load_results", "results_problems", "results_schema", "validate_results"]


@functools.lru_cache(maxsize=1)
def _schema_text() -> str:
    from importlib.resources import files

    try:
        return files("dsmotion.bench").joinpath("results.schema.json").read_text(encoding="utf-8")
    except (FileNotFoundError, OSError) as exc:
        raise DsmotionError(
            "results.schema.json is missing from the installed dsmotion.bench package "
            f"({exc}); reinstall dsmotion"
        ) from None


def results_schema() -> dict[str, Any]:
    """The JSON Schema of ``results.json`` (a fresh copy: the caller may change it)."""
    return json.loads(_schema_text())


@functools.lru_cache(maxsize=1)
def _validator() -> Any:
    import jsonschema

    schema = results_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _cross_checks(obj: Any) -> list[str]:
    """What the schema cannot state: every result's shape, method and protocol is in the config."""
    problems = []
    cfg = obj["config"]
    for s, per in obj["results"].items():
        if s not in cfg["shapes"]:
            problems.append(f"results/{s}: shape not listed in config.shapes")
        for m, pp in per.items():
            if m not in cfg["methods"]:
                problems.append(f"results/{s}/{m}: method not listed in config.methods")
            for p in pp:
                if p not in cfg["protocols"]:
                    problems.append(f"results/{s}/{m}/{p}: protocol not listed in config.protocols")
    return problems


def results_problems(obj: Any) -> list[str]:
    """Every way in which ``obj`` departs from the results schema (empty when valid).

    Parameters
    ----------
    obj : Any
        A parsed ``results.json``.

    Returns
    -------
    list of str
        ``"<json path>: <problem>"`` for the schema (in path order), then the cross-checks the
        schema cannot state (every result's shape, method and protocol listed in the config).
    """
    errors = sorted(_validator().iter_errors(obj), key=lambda e: [str(p) for p in e.absolute_path])
    problems = []
    for err in errors:
        loc = "/".join(str(p) for p in err.absolute_path)
        problems.append(f"{loc or '(root)'}: {err.message}")
    return problems or _cross_checks(obj)


def validate_results(obj: Any) -> None:
    """Check a results object against ``results.schema.json`` (see :func:`results_problems`).

    Raises
    ------
    InvalidInputError
        The object does not match; the message counts the problems and lists the first ten.
    """
    problems = results_problems(obj)
    if problems:
        head = "; ".join(problems[:10])
        more = f" (and {len(problems) - 10} more)" if len(problems) > 10 else ""
        raise InvalidInputError(
            f"not a valid {SCHEMA_NAME} v{SCHEMA_VERSION} object: {len(problems)} problem(s): "
            f"{head}{more}"
        )


def load_results(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and validate a ``results.json``.

    Raises
    ------
    InvalidInputError
        Missing file, not JSON, or not valid.
    """
    p = Path(path)
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InvalidInputError(f"{p}: file not found") from None
    except (OSError, ValueError) as exc:
        raise InvalidInputError(f"{p}: not a readable JSON file ({exc})") from None
    validate_results(obj)
    return obj
