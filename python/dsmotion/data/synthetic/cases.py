"""The named cases of :mod:`dsmotion.data.synthetic`: :data:`SYNTHETIC_CASES` and the functions
that list, build and cache them."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

from dsmotion.data.demonstrations import Demonstrations
from dsmotion.data.synthetic.panda import panda_demonstrations, sim_available
from dsmotion.data.synthetic.paths import handwriting_demonstrations, reach_demonstrations
from dsmotion.errors import InvalidInputError

__all__ = [
    "DATASET_PREFIX",
    "SYNTHETIC_CASES",
    "CaseSpec",
    "case_info",
    "make_case",
    "parse_dataset_name",
    "synthetic_case_names",
    "synthetic_cases",
]

#: Prefix of synthetic dataset names where a LASA shape name is accepted: ``synthetic:<case>``.
DATASET_PREFIX = "synthetic:"


# --------------------------------------------------------------------------
# the registry
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class CaseSpec:
    """One named synthetic case: which generator, with which arguments.

    Attributes
    ----------
    name : str
    family : {"reach", "panda", "hand"}
    params : dict
        Keyword arguments of the family's generator.
    description : str
    """

    name: str
    family: str
    params: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    @property
    def needs_sim(self) -> bool:
        """Whether building the case needs the ``sim`` extras."""
        return self.family == "panda"

    @property
    def units(self) -> str:
        """``"m"`` or ``"mm"``."""
        return "mm" if self.params.get("scale", 1.0) == 1000.0 else "m"

    @property
    def rate_hz(self) -> float:
        """The sampling rate."""
        default = 1000.0 if self.family == "panda" else 100.0
        return float(self.params.get("rate_hz", default))

    @property
    def n_demos(self) -> int:
        """The number of demonstrations."""
        default = 3 if self.family == "hand" else 5
        return int(self.params.get("n_demos", default))

    def build(self) -> Demonstrations:
        """Generate the case (not cached; :func:`make_case` caches)."""
        gen = {
            "reach": reach_demonstrations,
            "panda": panda_demonstrations,
            "hand": handwriting_demonstrations,
        }
        return gen[self.family](**self.params)


def _reach(name: str, description: str, **params: Any) -> CaseSpec:
    return CaseSpec(name, "reach", params, description)


def _panda(name: str, description: str, **params: Any) -> CaseSpec:
    return CaseSpec(name, "panda", params, description)


def _hand(name: str, description: str, **params: Any) -> CaseSpec:
    return CaseSpec(name, "hand", params, description)


_MM = 1000.0

#: Every named case, in table order.
SYNTHETIC_CASES: dict[str, CaseSpec] = {
    c.name: c
    for c in (
        _reach("reach_1khz_m_5", "5 reaches, 1 kHz, metres", n_demos=5, rate_hz=1000.0, seed=1),
        _reach("reach_100hz_m_5", "5 reaches, 100 Hz, metres", n_demos=5, rate_hz=100.0, seed=1),
        _reach(
            "reach_1khz_mm_5",
            "reach_1khz_m_5 in millimetres",
            n_demos=5,
            rate_hz=1000.0,
            scale=_MM,
            seed=1,
        ),
        _reach(
            "reach_100hz_mm_5",
            "reach_100hz_m_5 in millimetres",
            n_demos=5,
            rate_hz=100.0,
            scale=_MM,
            seed=1,
        ),
        _reach("reach_1khz_m_1", "1 reach, 1 kHz, metres", n_demos=1, rate_hz=1000.0, seed=2),
        _reach(
            "reach_100hz_mm_1",
            "1 reach, 100 Hz, millimetres",
            n_demos=1,
            rate_hz=100.0,
            scale=_MM,
            seed=2,
        ),
        _reach(
            "reach_100hz_m_5_noise1",
            "5 reaches, 100 Hz, noise 1 % of the extent",
            n_demos=5,
            rate_hz=100.0,
            noise=0.01,
            seed=3,
        ),
        _reach(
            "reach_1khz_m_5_noise01",
            "5 reaches, 1 kHz, noise 0.1 % of the extent",
            n_demos=5,
            rate_hz=1000.0,
            noise=0.001,
            seed=3,
        ),
        _reach(
            "reach_100hz_m_5_goals",
            "5 reaches, 100 Hz, goals up to 0.5 % of the extent apart",
            n_demos=5,
            rate_hz=100.0,
            goal_spread=0.005,
            seed=4,
        ),
        _reach(
            "reach_1khz_mm_5_goals_noise02",
            "5 reaches, 1 kHz, mm, goals 0.5 % apart, noise 0.2 %",
            n_demos=5,
            rate_hz=1000.0,
            scale=_MM,
            goal_spread=0.005,
            noise=0.002,
            seed=5,
        ),
        _panda(
            "panda1_1khz_m_5",
            "Panda pattern 1, 5 demos, 1 kHz, metres",
            pattern=1,
            n_demos=5,
            rate_hz=1000.0,
        ),
        _panda(
            "panda2_100hz_m_5",
            "Panda pattern 2, 5 demos, 100 Hz, metres",
            pattern=2,
            n_demos=5,
            rate_hz=100.0,
        ),
        _panda(
            "panda3_100hz_mm_5",
            "Panda pattern 3, 5 demos, 100 Hz, millimetres",
            pattern=3,
            n_demos=5,
            rate_hz=100.0,
            scale=_MM,
        ),
        _panda(
            "panda1_100hz_m_1",
            "Panda pattern 1, 1 demo, 100 Hz, metres",
            pattern=1,
            n_demos=1,
            rate_hz=100.0,
        ),
        _panda(
            "panda2_1khz_m_5_jitter",
            "Panda pattern 2, 5 demos, 1 kHz, encoder noise 2e-5 rad",
            pattern=2,
            n_demos=5,
            rate_hz=1000.0,
            joint_noise=2e-5,
        ),
        _hand("hand_s_100hz_m_3", "handwriting 'S', 3 demos, 100 Hz, metres, via CSV", stroke="s"),
        _hand(
            "hand_hook_100hz_m_3",
            "handwriting hook, 3 demos, 100 Hz, metres, via CSV",
            stroke="hook",
        ),
        _hand(
            "hand_w_50hz_mm_3",
            "handwriting 'W', 3 demos, 50 Hz, millimetres, via CSV",
            stroke="w",
            rate_hz=50.0,
            scale=_MM,
        ),
    )
}


def synthetic_case_names(include_sim: bool | None = None) -> list[str]:
    """The names of the cases, in table order.

    Parameters
    ----------
    include_sim : bool, optional
        Include the Panda cases; default: when :func:`sim_available`.
    """
    if include_sim is None:
        include_sim = sim_available()
    return [n for n, c in SYNTHETIC_CASES.items() if include_sim or not c.needs_sim]


def case_info(name: str) -> CaseSpec:
    """The :class:`CaseSpec` of a case (``synthetic:`` prefix allowed).

    Raises
    ------
    InvalidInputError
        Unknown name; the message lists the known ones.
    """
    if not isinstance(name, str):
        raise InvalidInputError(f"a synthetic case name must be a str, got {type(name).__name__}")
    key = name.removeprefix(DATASET_PREFIX)
    try:
        return SYNTHETIC_CASES[key]
    except KeyError:
        raise InvalidInputError(
            f"unknown synthetic case {name!r}; known: {', '.join(SYNTHETIC_CASES)}"
        ) from None


@functools.cache
def _cached(name: str) -> Demonstrations:
    return SYNTHETIC_CASES[name].build()


def make_case(name: str) -> Demonstrations:
    """The demonstrations of a named case (built once per process; Demonstrations are immutable).

    Parameters
    ----------
    name : str
        A key of :data:`SYNTHETIC_CASES`, optionally prefixed with ``synthetic:``.

    Raises
    ------
    InvalidInputError
        Unknown name, or a Panda case without the sim extras.
    """
    return _cached(case_info(name).name)


def synthetic_cases(
    names: Any = None, include_sim: bool | None = None
) -> dict[str, Demonstrations]:
    """Name → Demonstrations for the given cases (default: every case, see
    :func:`synthetic_case_names`)."""
    if names is None:
        names = synthetic_case_names(include_sim)
    elif isinstance(names, str):
        names = [s.strip() for s in names.split(",") if s.strip()]
    return {case_info(n).name: make_case(n) for n in names}


def parse_dataset_name(name: str) -> str | None:
    """The case name of a ``synthetic:<case>`` dataset name, None for any other string.

    Raises
    ------
    InvalidInputError
        A ``synthetic:`` name whose case is unknown.
    """
    if isinstance(name, str) and name.startswith(DATASET_PREFIX):
        return case_info(name).name
    return None
