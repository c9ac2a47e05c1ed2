r"""Realistic synthetic recordings: the data a new user would bring, generated reproducibly.

Three families of demonstrations, each a named, seeded *case* of :data:`SYNTHETIC_CASES`
(:func:`synthetic_cases` builds them, :func:`make_case` one of them; ``dsmotion bench realistic``
and ``tests/test_realistic.py`` run every learner on them):

``reach_*``
    3-D point-to-point reaches (metres or millimetres) that rest at both ends and pass through a
    via point off the straight line (a "bump").  The path is the minimum-jerk trajectory through
    the via point (Flash & Hogan 1985, J. Neurosci. 5(7), Appendix): on τ = t / T ∈ [0, 1] each
    coordinate is

    .. math::

        x(τ) = \sum_{k=0}^{5} a_k τ^k + \sum_j c_j (τ - τ_j)_+^5,

    a quintic spline with knots at the via times τ_j, continuous up to the fourth derivative,
    with x, ẋ, ẍ prescribed at both ends (start and goal at rest) and x(τ_j) = via point j.
    The 3 + m unknowns (a_3, a_4, a_5, c_1..c_m; a_0 = x_0, a_1 = a_2 = 0) solve a (3 + m)² linear
    system (:func:`minimum_jerk_via`).  Each demonstration then rests 0.3–0.6 s at its start and
    at its end before and after the motion (1.2–2.0 s), as a recording started before and stopped
    after the motion does.
``panda*``
    The simulated Franka Emika Panda (MuJoCo) is driven along the teacher paths of
    :mod:`dsmotion.robot.demos` (patterns 1–3, minimum-jerk Bézier curves), its joint angles are
    recorded at 1 kHz (as ``franka_ros`` records them, Ahonen 2018, Sec. 5.1), the arm's rest
    before the teacher starts (0.4 s) and after it stops (0.5 s) is kept, and the recording is
    turned into Cartesian TCP positions by forward kinematics (Pinocchio), with velocities by
    Savitzky-Golay differentiation.  Needs the ``sim`` extras (mujoco, pinocchio).
``hand_*``
    2-D handwriting-like strokes (metres or millimetres, a 0.2 m letter), minimum-jerk through
    2–3 via points, at rest at both ends, 3 demonstrations, written to a CSV file in the documented
    format *without* velocity columns and read back with :func:`dsmotion.data.load_csv` (the
    velocities are estimated on loading, as for a user's own file).

Variants (the case name says which): sampling rate ``100hz`` / ``1khz`` / ``50hz``; units ``m`` /
``mm`` (a ``mm`` case is its ``m`` twin times 1000, same seed, so the two differ by the unit
only); 1, 3 or 5 demonstrations; ``noise<p>``: white Gaussian position noise whose standard
deviation is a fraction of the data's extent (``noise1`` = 1 %, ``noise01`` = 0.1 %,
``noise02`` = 0.2 %) on every sample, rests included, with velocities then estimated from the
noisy positions; ``goals``: each demonstration ends at its own goal, 0.25–0.5 % of the extent from
the nominal one (the set's goal is the mean of the final points); ``jitter``: encoder noise on the
recorded joint angles (Panda), 2·10⁻⁵ rad, tens of micrometres at the TCP, which makes the resting
ends jitter.

The *extent* of a case is the largest side of the bounding box of all its positions
(``dsmotion.learners._prepare.data_scale``), the length every tolerance is relative to.

Everything is deterministic: a case is a pure function of its :class:`CaseSpec` (the Panda
simulation included; MuJoCo is deterministic on one machine).  Cases are cached per process.

>>> from dsmotion.data import make_case, synthetic_case_names
>>> demos = make_case("reach_100hz_m_5")   # 5 demos, metres, 100 Hz
>>> demos.n_demos, demos.dim
(5, 3)
"""

from dsmotion.data.synthetic.cases import (
    DATASET_PREFIX,
    SYNTHETIC_CASES,
    CaseSpec,
    case_info,
    make_case,
    parse_dataset_name,
    synthetic_case_names,
    synthetic_cases,
)
from dsmotion.data.synthetic.panda import panda_demonstrations, sim_available
from dsmotion.data.synthetic.paths import (
    data_extent,
    handwriting_demonstrations,
    minimum_jerk_via,
    reach_demonstrations,
)

__all__ = [
    "DATASET_PREFIX",
    "SYNTHETIC_CASES",
    "CaseSpec",
    "case_info",
    "data_extent",
    "handwriting_demonstrations",
    "make_case",
    "minimum_jerk_via",
    "panda_demonstrations",
    "parse_dataset_name",
    "reach_demonstrations",
    "sim_available",
    "synthetic_case_names",
    "synthetic_cases",
]
