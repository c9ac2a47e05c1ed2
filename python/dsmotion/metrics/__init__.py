r"""Similarity measures between a dynamical system and demonstrations.

A model is any :class:`~dsmotion.typing.VectorField` (``velocity(x)``,
``velocity_batch(X)``); demonstrations are a
:class:`~dsmotion.data.Demonstrations` (a single
:class:`~dsmotion.data.Trajectory` is accepted too).  Notation: demonstration
n has points x_{n,t} and velocities ẋ_{n,t}, t = 1..T_n; f is the model.

=====================  ====================================================  ==============================
name (``evaluate``)    what                                                  source
=====================  ====================================================  ==============================
``cosine_similarity``  mean of (1 + cos∠(f(p), q − p))/2 over demo steps     Ahonen 2018, Algorithm 2
``cumulative_error``   Σ ‖x_k − q_k‖ of a time-agnostic reproduction          Ahonen 2018, Algorithm 1
``seds_error``         ē with r = 0.6, q = 0.4                               Khansari-Zadeh & Billard 2011, Eq. 23
``swept_error_area``   Σ area between reproduction and demonstration         Khansari-Zadeh & Billard 2014, Eq. 14
``vrmse``              √(mean ‖ẋ − f(x)‖²) at demo points                    (LPV-DS evaluation scripts)
``dtw``                mean DTW distance reproduction ↔ demonstration        Sakoe & Chiba 1978
``endpoint_error``     mean ‖x_final − x*‖ of reproductions
``convergence_rate``   fraction of random starts that reach x*
=====================  ====================================================  ==============================

Arrival from the demonstrations' own starts (:func:`demo_arrivals`, in :func:`evaluate` under
:data:`ARRIVAL_NAMES`): does the reproduction from each demonstration's first point reach the goal
(within 1 % of the data's extent) within 2× that demonstration's duration, when, and how far from
the goal does it end — the first criterion of the acceptance check
(:mod:`dsmotion.learners.acceptance`).  It can disagree with ``convergence_rate``: random starts in
the box may all converge while the reproduction from a demonstration's resting start creeps;
:func:`disagreement` says so in one sentence.  Data whose goal is far from the model's (another
frame or unit: mm data on a model in m) make every figure meaningless: :func:`goal_mismatch`
says so, and :func:`evaluate` warns with it (a ``DemonstrationWarning``).

=========================  ================================================================
``demo_arrival_rate``      fraction of the demonstrations' starts that arrive in time
``demo_arrival_time``      largest arrival time over duration (inf when one does not arrive)
``demo_final_distance``    largest distance to the goal at arrival or at 2× the duration
``probe_arrival_time``     the same as ``demo_arrival_time`` from the 2d points 1 % of the
                           extent about each start (the acceptance check's probes)
=========================  ================================================================

References
----------
* J. Ahonen, *Learning dynamical systems from demonstrations* (MSc thesis,
  2018), Sec. 2.4 (Algorithms 1 and 2) and Eq. 5.1.
* S. M. Khansari-Zadeh, A. Billard, "Learning stable nonlinear dynamical
  systems with Gaussian mixture models", *IEEE T-RO* 27(5), 2011.
* S. M. Khansari-Zadeh, A. Billard, "Learning control Lyapunov function to
  ensure stability of dynamical system-based robot reaching motions",
  *Robotics and Autonomous Systems* 62(6), 2014.
* H. Sakoe, S. Chiba, "Dynamic programming algorithm optimization for spoken
  word recognition", *IEEE T-ASSP* 26(1), 1978.

The model's velocities at the demonstration points, used by ``cosine_similarity``, ``seds_error``
and ``vrmse``, can be computed once (:func:`field_velocities`) and handed to each
(``velocities=``); :func:`evaluate` does so.

Reproductions ("rollouts") used by ``swept_error_area``, ``dtw`` and
``endpoint_error`` start at each demonstration's first point and are sampled
at the demonstration's own times (RK4, one step per sample interval unless
``max_step`` is given; :func:`dsmotion.rollout.rollout_at_times_batch`).
"""

from dsmotion.metrics.common import goal_mismatch
from dsmotion.metrics.convergence import convergence_rate, demo_arrivals, disagreement
from dsmotion.metrics.dtw import dtw_distances
from dsmotion.metrics.field import (
    cosine_similarity,
    cumulative_error,
    cumulative_error_per_demo,
    field_velocities,
    seds_error,
    similarity_from_error,
    velocity_rmse,
)
from dsmotion.metrics.paths import (
    dtw_distance,
    dtw_to_demos,
    endpoint_error,
    reproduce,
    swept_area,
    swept_error_area,
)
from dsmotion.metrics.summary import ARRIVAL_NAMES, FIELD_NAMES, METRIC_NAMES, evaluate

__all__ = [
    "ARRIVAL_NAMES",
    "FIELD_NAMES",
    "METRIC_NAMES",
    "convergence_rate",
    "cosine_similarity",
    "cumulative_error",
    "cumulative_error_per_demo",
    "demo_arrivals",
    "disagreement",
    "dtw_distance",
    "dtw_distances",
    "dtw_to_demos",
    "endpoint_error",
    "evaluate",
    "field_velocities",
    "goal_mismatch",
    "reproduce",
    "seds_error",
    "similarity_from_error",
    "swept_area",
    "swept_error_area",
    "velocity_rmse",
]
