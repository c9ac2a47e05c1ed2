"""A fuzz case and its outcome, the outcome categories, and the classification of an exception
(see :mod:`dsmotion._fuzz`)."""

from __future__ import annotations

from dataclasses import dataclass, field

#: Every outcome category; the first two are passes.
OUTCOMES = (
    "rejected",
    "accepted",
    "panic",
    "untyped",
    "unstable",
    "unpickled",
    "hang",
    "crash",
    "memory",
)


#: The categories that are findings.
FINDINGS = OUTCOMES[2:]


TARGETS = ("model", "csv", "npz")


@dataclass
class Case:
    """One generated input: ``data`` is the file's bytes, ``kind`` the seed's model type (or
    ``csv`` / ``npz``), ``mutations`` the steps that made it (for the report)."""

    seed: int
    index: int
    target: str
    kind: str
    data: bytes
    mutations: list[str] = field(default_factory=list)

    @property
    def suffix(self) -> str:
        return {"model": ".json", "csv": ".csv", "npz": ".npz"}[self.target]


@dataclass
class Outcome:
    """The oracle's verdict: ``category`` is one of :data:`OUTCOMES`."""

    category: str
    detail: str = ""
    seconds: float = 0.0

    @property
    def is_finding(self) -> bool:
        return self.category in FINDINGS


class Tripwire:
    """Unpickling one of these counts; the NPZ loader must never unpickle."""

    count = 0

    def __reduce__(self) -> tuple:
        return (_trip, ())


def _trip() -> None:
    Tripwire.count += 1


def classify(exc: BaseException, where: str) -> Outcome:
    from dsmotion.errors import DsmotionError

    name = type(exc).__name__
    msg = " ".join(str(exc).split())[:500]
    if isinstance(exc, DsmotionError):
        return Outcome("rejected", f"{name}: {msg}"[:300])
    if name == "PanicException":
        return Outcome("panic", f"{where}: {name}: {msg}")
    if isinstance(exc, MemoryError):
        return Outcome("memory", f"{where}: MemoryError: {msg}")
    if isinstance(exc, RecursionError):
        return Outcome("untyped", f"{where}: RecursionError: {msg}")
    return Outcome("untyped", f"{where}: {type(exc).__module__}.{name}: {msg}")
