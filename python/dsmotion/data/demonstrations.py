"""Demonstration containers: one :class:`Trajectory` and a set of them, :class:`Demonstrations`.

A demonstration is a sampled trajectory (τ_{n,t}, x_{n,t}) with velocities ẋ_{n,t}, n = 1..N,
t = 1..T_n (Ahonen 2018, Eqs. 2.15-2.16); every demonstration of a set may have its own number of
points T_n, and all end at a common goal x* (the equilibrium of the dynamical system to be learnt).

Both classes are immutable: their arrays are read-only copies, and every transformation
(``centered``, ``shifted``, the functions of :mod:`dsmotion.data.preprocess`) returns a new object.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from dsmotion.data._checks import check_real as _check_real
from dsmotion.data._checks import end_hint, in_seconds, order_error
from dsmotion.data.velocity import check_dt, check_velocity_method, estimate_velocity_array
from dsmotion.errors import DemonstrationError, InvalidInputError

if TYPE_CHECKING:
    from dsmotion.typing import FloatArray

__all__ = ["DEFAULT_GOAL_TOLERANCE_FRACTION", "DemoIndexError", "Demonstrations", "Trajectory"]

#: Default goal tolerance, as a fraction of the diagonal of the data's bounding box.
DEFAULT_GOAL_TOLERANCE_FRACTION = 0.05


class DemoIndexError(InvalidInputError, IndexError):
    """A demonstration index is out of range.

    It is an :class:`~dsmotion.errors.InvalidInputError` (like every bad input
    of the package) and an :class:`IndexError` (so sequence idioms work)."""


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _where(label: str) -> str:
    return f"demonstration {label!r}" if label else "demonstration"


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One demonstrated trajectory.

    Parameters
    ----------
    times : array_like, shape (T,)
        Seconds, finite and strictly increasing; clock values (datetime64, datetime,
        timedelta64, timedelta) are read as seconds (since the first sample for dates).
    positions : array_like, shape (T, d)
        Positions x_t.  A 1-D array of length T is read as d = 1.
    velocities : array_like, shape (T, d)
        Velocities ẋ_t (measured or estimated).
    label : str, optional
        A name used in messages and files (``""`` by default; a
        :class:`Demonstrations` names unlabelled members ``demo_<i>``).

    Raises
    ------
    DemonstrationError
        Fewer than 2 points, a non-finite value, times not strictly increasing, or arrays
        of mismatched lengths or dimensions.  The message names the demonstration.

    Notes
    -----
    The arrays are stored as read-only float64 copies.  Equality is identity (``eq=False``).
    """

    times: FloatArray
    positions: FloatArray
    velocities: FloatArray
    label: str = ""

    def __post_init__(self) -> None:
        label = self.label
        if not isinstance(label, str):
            raise DemonstrationError(
                f"demonstration label must be a str, got {type(label).__name__}"
            )
        where = _where(label)
        _check_real(where, times=self.times, positions=self.positions, velocities=self.velocities)
        try:
            t = np.array(in_seconds(where, self.times), dtype=np.float64, copy=True)
            x = np.array(self.positions, dtype=np.float64, copy=True)
            v = np.array(self.velocities, dtype=np.float64, copy=True)
        except (TypeError, ValueError) as exc:
            raise DemonstrationError(f"{where}: arrays must be numeric ({exc})") from None
        if t.ndim != 1:
            raise DemonstrationError(
                f"{where}: times must be 1-D of shape (T,), got shape {t.shape}"
            )
        x = x[:, None] if x.ndim == 1 else x
        v = v[:, None] if v.ndim == 1 else v
        if x.ndim != 2:
            raise DemonstrationError(
                f"{where}: positions must be 2-D of shape (T, d), got shape {x.shape}"
            )
        if v.ndim != 2:
            raise DemonstrationError(
                f"{where}: velocities must be 2-D of shape (T, d), got shape {v.shape}"
            )
        n = t.shape[0]
        if x.shape[0] != n or v.shape[0] != n:
            raise DemonstrationError(
                f"{where}: mismatched lengths: {n} times, {x.shape[0]} positions, {v.shape[0]} velocities"
            )
        if x.shape[1] == 0:
            raise DemonstrationError(f"{where}: positions have dimension 0")
        if v.shape[1] != x.shape[1]:
            raise DemonstrationError(
                f"{where}: velocities have dimension {v.shape[1]} but positions have dimension {x.shape[1]}"
            )
        if n < 2:
            raise DemonstrationError(f"{where}: needs at least 2 points, got {n}")
        for name, arr in (("times", t), ("positions", x), ("velocities", v)):
            if not np.isfinite(arr).all():  # the method: 3 µs less than np.all; a fit makes ~30
                bad = int(np.argwhere(~np.isfinite(arr))[0][0])
                raise DemonstrationError(
                    f"{where}: {name} contain NaN or Inf (first at point {bad})"
                )
        if not (t[1:] > t[:-1]).all():
            raise order_error(where, t)
        object.__setattr__(self, "times", _readonly(t))
        object.__setattr__(self, "positions", _readonly(x))
        object.__setattr__(self, "velocities", _readonly(v))

    # --- read-only views -------------------------------------------------
    @property
    def n_points(self) -> int:
        """Number of samples T."""
        return int(self.times.shape[0])

    @property
    def dim(self) -> int:
        """State dimension d."""
        return int(self.positions.shape[1])

    @property
    def duration(self) -> float:
        """``times[-1] - times[0]``."""
        return float(self.times[-1] - self.times[0])

    @property
    def start(self) -> FloatArray:
        """First position, shape (d,)."""
        return self.positions[0]

    @property
    def end(self) -> FloatArray:
        """Last position, shape (d,)."""
        return self.positions[-1]

    def step_lengths(self) -> FloatArray:
        """Euclidean lengths ‖x_{t+1} − x_t‖ of the T − 1 steps, shape (T − 1,)."""
        return np.linalg.norm(np.diff(self.positions, axis=0), axis=1)

    def arc_length(self) -> float:
        """Length of the polyline through the positions."""
        return float(self.step_lengths().sum())

    def __len__(self) -> int:
        return self.n_points

    def __repr__(self) -> str:
        return f"Trajectory(label={self.label!r}, n_points={self.n_points}, dim={self.dim})"

    def replace(self, **changes: Any) -> Trajectory:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)


def _bbox_diagonal(trajectories: Sequence[Trajectory]) -> float:
    lo = np.min([tr.positions.min(axis=0) for tr in trajectories], axis=0)
    hi = np.max([tr.positions.max(axis=0) for tr in trajectories], axis=0)
    return float(np.linalg.norm(hi - lo))


class Demonstrations:
    """An immutable set of N demonstrations with a common goal.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        At least one; all of the same dimension d; lengths may differ.
        Members with an empty label are named ``demo_<i>``.
    goal : array_like, shape (d,), optional
        The common goal x*.  Default: the mean of the final points.
    goal_tolerance : float, optional
        Largest allowed distance between a demonstration's final point and
        the goal, in data units.  Default: 5 % of the diagonal of the data's
        bounding box (:data:`DEFAULT_GOAL_TOLERANCE_FRACTION`).  Pass
        ``numpy.inf`` to accept any end point.

    Raises
    ------
    DemonstrationError
        No demonstrations, a member that is not a :class:`Trajectory`, mixed
        dimensions, or a demonstration ending farther than ``goal_tolerance``
        from the goal (the message names it).
    InvalidInputError
        ``goal`` of the wrong shape or not finite, ``goal_tolerance`` negative
        or NaN.
    """

    __slots__ = ("_goal", "_goal_tolerance", "_trajectories")

    _trajectories: tuple[Trajectory, ...]
    _goal: FloatArray
    _goal_tolerance: float

    def __init__(
        self,
        trajectories: Sequence[Trajectory],
        goal: Any = None,
        goal_tolerance: float | None = None,
    ) -> None:
        trajs = list(trajectories)
        if len(trajs) == 0:
            raise DemonstrationError(
                "a demonstration set needs at least one demonstration, got none"
            )
        fixed: list[Trajectory] = []
        for i, tr in enumerate(trajs):
            if not isinstance(tr, Trajectory):
                raise DemonstrationError(
                    f"demonstration {i}: expected a Trajectory, got {type(tr).__name__}"
                )
            if tr.label == "":
                tr = dataclasses.replace(tr, label=f"demo_{i}")
            fixed.append(tr)
        d = fixed[0].dim
        for i, tr in enumerate(fixed):
            if tr.dim != d:
                raise DemonstrationError(
                    f"demonstration {i} ({tr.label!r}) has dimension {tr.dim}, "
                    f"but demonstration 0 ({fixed[0].label!r}) has dimension {d}"
                )
        ends = np.array([tr.end for tr in fixed])
        if goal is None:
            g = ends.mean(axis=0)
        else:
            try:
                g = np.array(goal, dtype=np.float64, copy=True).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(f"goal must be numeric ({exc})") from None
            if g.shape != (d,):
                raise InvalidInputError(f"goal must have shape ({d},), got {np.shape(goal)}")
            if not np.all(np.isfinite(g)):
                raise InvalidInputError("goal contains NaN or Inf")
        if goal_tolerance is None:
            tol = DEFAULT_GOAL_TOLERANCE_FRACTION * _bbox_diagonal(fixed)
        else:
            try:
                tol = float(goal_tolerance)
            except (TypeError, ValueError):
                raise InvalidInputError(
                    f"goal_tolerance must be a number, got {type(goal_tolerance).__name__}"
                ) from None
            if not tol >= 0:
                raise InvalidInputError(f"goal_tolerance must be >= 0, got {goal_tolerance!r}")
        slack = 1e-9 * max(1.0, float(np.abs(ends).max()), float(np.abs(g).max()))  # rounding
        dist = np.linalg.norm(ends - g, axis=1)
        far = np.flatnonzero(dist > tol + slack)
        if far.size:  # a mean goal is pulled by an outlier: name the end farthest from the median
            off = np.linalg.norm(ends - np.median(ends, axis=0), axis=1)
            i = int(far[0] if goal is not None else np.argmax(off))
            hint = end_hint([tr.positions for tr in fixed], i, None if goal is None else g)
            raise DemonstrationError(
                f"demonstration {i} ({fixed[i].label!r}) ends at {fixed[i].end.tolist()}, "
                f"{dist[i]:.6g} from the goal {g.tolist()} (tolerance {tol:.6g})"
                + (f"; {hint}" if hint else "")
            )
        self._trajectories = tuple(fixed)
        self._goal = _readonly(g)
        self._goal_tolerance = tol

    # --- construction -----------------------------------------------------
    @classmethod
    def from_arrays(
        cls,
        positions_list: Sequence[Any],
        times_list: Sequence[Any] | None = None,
        velocities_list: Sequence[Any] | None = None,
        dt: float | None = None,
        goal: Any = None,
        labels: Sequence[str] | None = None,
        velocity_method: str = "savgol",
        goal_tolerance: float | None = None,
    ) -> Demonstrations:
        """Build a set from plain arrays.

        Parameters
        ----------
        positions_list : sequence of array_like, each of shape (T_n, d)
            Positions of each demonstration.
        times_list : sequence of array_like, each of shape (T_n,), optional
            Sample times.  When absent, ``dt`` is required and demonstration n
            gets ``times = dt * arange(T_n)``.
        velocities_list : sequence of array_like, each of shape (T_n, d), optional
            Velocities.  When absent they are estimated from the positions with
            ``velocity_method``.
        dt : float, optional
            Time step, used only when ``times_list`` is absent.
        goal : array_like, shape (d,), optional
            Common goal; default the mean of the final points.
        labels : sequence of str, optional
            One label per demonstration; default ``demo_<i>``.
        velocity_method : {"savgol", "gradient"}
            Estimator used when velocities are absent: Savitzky-Golay
            differentiation or central finite differences (see
            :mod:`dsmotion.data.velocity`).
        goal_tolerance : float, optional
            See :class:`Demonstrations`.

        Returns
        -------
        Demonstrations

        Raises
        ------
        DemonstrationError
            Bad demonstration data (the message names the demonstration).
        InvalidInputError
            Inconsistent arguments: list lengths differ, no times and no
            ``dt``, ``dt`` not positive, unknown ``velocity_method``.
        """
        if isinstance(positions_list, np.ndarray) and positions_list.ndim == 2:
            raise InvalidInputError(
                "positions_list must be a sequence of (T_n, d) arrays; for a single demonstration pass [positions]"
            )
        positions_list = list(positions_list)
        n = _check_lengths(positions_list, times_list, velocities_list, labels)
        if times_list is None and dt is None:
            raise InvalidInputError("dt is required when times_list is not given")
        dt_f = check_dt(dt) if times_list is None else None
        check_velocity_method(velocity_method)
        trajs = [
            _trajectory_from_arrays(
                labels[i] if labels is not None else f"demo_{i}",
                positions_list[i],
                None if times_list is None else times_list[i],
                None if velocities_list is None else velocities_list[i],
                dt_f,
                velocity_method,
            )
            for i in range(n)
        ]
        return cls(trajs, goal=goal, goal_tolerance=goal_tolerance)

    def _new(self, trajectories: Sequence[Trajectory], goal: Any) -> Demonstrations:
        # Derived sets (subsets, shifted, preprocessed) keep this set's effective tolerance,
        # so a subset with a smaller bounding box does not reject one its parent accepted.
        return Demonstrations(trajectories, goal=goal, goal_tolerance=self._goal_tolerance)

    def with_trajectories(
        self, trajectories: Sequence[Trajectory], goal: Any = None
    ) -> Demonstrations:
        """A new set with other trajectories, the same goal (unless ``goal``
        is given) and the same goal tolerance setting."""
        return self._new(trajectories, self._goal if goal is None else goal)

    # --- properties ---------------------------------------------------------
    @property
    def dim(self) -> int:
        """State dimension d."""
        return self._trajectories[0].dim

    @property
    def n_demos(self) -> int:
        """Number of demonstrations N."""
        return len(self._trajectories)

    @property
    def goal(self) -> FloatArray:
        """Common goal x*, shape (d,), read-only."""
        return self._goal

    @property
    def goal_tolerance(self) -> float:
        """The goal tolerance in effect (given, inherited, or the default
        5 % of the bounding-box diagonal), in data units."""
        return self._goal_tolerance

    @property
    def labels(self) -> tuple[str, ...]:
        """Labels of the N demonstrations."""
        return tuple(tr.label for tr in self._trajectories)

    @property
    def trajectories(self) -> tuple[Trajectory, ...]:
        """The N trajectories."""
        return self._trajectories

    @property
    def n_points(self) -> int:
        """Total number of samples over all demonstrations."""
        return sum(tr.n_points for tr in self._trajectories)

    # --- sequence protocol --------------------------------------------------
    def __len__(self) -> int:
        return len(self._trajectories)

    def __iter__(self) -> Iterator[Trajectory]:
        return iter(self._trajectories)

    @overload
    def __getitem__(self, index: int) -> Trajectory: ...
    @overload
    def __getitem__(self, index: slice | Sequence[int] | np.ndarray) -> Demonstrations: ...

    def __getitem__(self, index: Any) -> Trajectory | Demonstrations:
        """``demos[i]`` is a :class:`Trajectory`; ``demos[a:b]``,
        ``demos[[i, j]]`` and integer arrays give a :class:`Demonstrations`
        with the same goal."""
        if isinstance(index, (bool, np.bool_)):
            raise InvalidInputError(
                "a demonstration index must be an int, a slice or a list of ints, not a bool"
            )
        if isinstance(index, (int, np.integer)):
            return self._trajectories[self._check_index(int(index))]
        if isinstance(index, slice):
            picked = self._trajectories[index]
            if len(picked) == 0:
                raise DemonstrationError(
                    f"the slice {index} selects no demonstrations (of {self.n_demos})"
                )
            return self._new(picked, self._goal)
        idx = self._check_indices(index, "index")
        return self._new([self._trajectories[i] for i in idx], self._goal)

    def _check_index(self, i: int) -> int:
        n = self.n_demos
        if not -n <= i < n:
            raise DemoIndexError(f"demonstration index {i} out of range for {n} demonstrations")
        return i % n

    def _check_indices(self, indices: Any, name: str) -> list[int]:
        if isinstance(indices, (int, np.integer)) and not isinstance(indices, (bool, np.bool_)):
            indices = [indices]
        try:
            arr = np.asarray(indices)
        except (TypeError, ValueError):
            raise InvalidInputError(f"{name} must be a sequence of ints") from None
        if arr.ndim != 1:
            raise InvalidInputError(f"{name} must be a 1-D sequence of ints, got shape {arr.shape}")
        if arr.size == 0:
            raise DemonstrationError(f"{name} selects no demonstrations")
        if not np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_:
            raise InvalidInputError(f"{name} must contain ints, got dtype {arr.dtype}")
        return [self._check_index(int(i)) for i in arr]

    def __repr__(self) -> str:
        lengths = sorted({tr.n_points for tr in self._trajectories})
        lens = str(lengths[0]) if len(lengths) == 1 else f"{lengths[0]}..{lengths[-1]}"
        return (
            f"Demonstrations(n_demos={self.n_demos}, dim={self.dim}, points_per_demo={lens}, "
            f"goal={self._goal.tolist()})"
        )

    # --- whole-set views ----------------------------------------------------
    def stacked(self) -> tuple[FloatArray, FloatArray]:
        """All points concatenated in demonstration order.

        Returns
        -------
        X : ndarray, shape (n, d)
            Positions, n = total number of points.
        V : ndarray, shape (n, d)
            Velocities.
        """
        X = np.concatenate([tr.positions for tr in self._trajectories], axis=0)
        V = np.concatenate([tr.velocities for tr in self._trajectories], axis=0)
        return X, V

    def starts(self) -> FloatArray:
        """First points of the N demonstrations, shape (N, d)."""
        return np.array([tr.start for tr in self._trajectories])

    def ends(self) -> FloatArray:
        """Final points of the N demonstrations, shape (N, d)."""
        return np.array([tr.end for tr in self._trajectories])

    def durations(self) -> FloatArray:
        """Durations of the N demonstrations, shape (N,)."""
        return np.array([tr.duration for tr in self._trajectories])

    def bounding_box(self) -> tuple[FloatArray, FloatArray]:
        """Axis-aligned bounding box of all positions.

        Returns
        -------
        lo, hi : ndarray, shape (d,)
            Per-dimension minimum and maximum.
        """
        lo = np.min([tr.positions.min(axis=0) for tr in self._trajectories], axis=0)
        hi = np.max([tr.positions.max(axis=0) for tr in self._trajectories], axis=0)
        return lo, hi

    def bounding_box_diagonal(self) -> float:
        """Length of the bounding box's diagonal, ‖hi − lo‖."""
        return _bbox_diagonal(self._trajectories)

    # --- transformations ----------------------------------------------------
    def shifted(self, offset: Any) -> Demonstrations:
        """Translate every position and the goal by ``offset`` (shape (d,)).

        ``demos.shifted(o).shifted(-o)`` gives back the original data (up to
        rounding).  Times and velocities are unchanged."""
        try:
            o = np.asarray(offset, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"offset must be numeric ({exc})") from None
        if o.shape != (self.dim,):
            raise InvalidInputError(f"offset must have shape ({self.dim},), got {np.shape(offset)}")
        if not np.all(np.isfinite(o)):
            raise InvalidInputError("offset contains NaN or Inf")
        trajs = [dataclasses.replace(tr, positions=tr.positions + o) for tr in self._trajectories]
        return self._new(trajs, self._goal + o)

    def centered(self) -> Demonstrations:
        """The same set with the goal moved to the origin
        (``shifted(-goal)``; undo with ``shifted(goal)``)."""
        return self.shifted(-self._goal)

    def split(self, train_idx: Any, test_idx: Any) -> tuple[Demonstrations, Demonstrations]:
        """Two subsets by index (they may overlap, e.g. the "all" protocol).

        Parameters
        ----------
        train_idx, test_idx : sequence of int
            Demonstration indices (negative ones count from the end).

        Returns
        -------
        train, test : Demonstrations
            Both keep this set's goal.
        """
        tr = self._check_indices(train_idx, "train_idx")
        te = self._check_indices(test_idx, "test_idx")
        return (
            self._new([self._trajectories[i] for i in tr], self._goal),
            self._new([self._trajectories[i] for i in te], self._goal),
        )


def _check_lengths(positions_list: list, times_list: Any, velocities_list: Any, labels: Any) -> int:
    """The number of demonstrations, which every given list must have (at least one)."""
    n = len(positions_list)
    if n == 0:
        raise DemonstrationError("a demonstration set needs at least one demonstration, got none")
    for name, lst in (
        ("times_list", times_list),
        ("velocities_list", velocities_list),
        ("labels", labels),
    ):
        if lst is not None and len(lst) != n:
            raise InvalidInputError(f"{name} has {len(lst)} entries but positions_list has {n}")
    return n


def _trajectory_from_arrays(
    label: Any, positions: Any, times: Any, velocities: Any, dt: float | None, method: str
) -> Trajectory:
    """One demonstration of :meth:`Demonstrations.from_arrays`: times from ``dt`` when absent,
    velocities estimated with ``method`` when absent (after the arrays are validated)."""
    label = str(label)
    where = _where(label)
    _check_real(where, positions=positions, times=times, velocities=velocities)
    try:
        x = np.asarray(positions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DemonstrationError(f"{where}: positions must be numeric ({exc})") from None
    x = x[:, None] if x.ndim == 1 else x
    if x.ndim != 2:
        raise DemonstrationError(
            f"{where}: positions must be 2-D of shape (T, d), got shape {x.shape}"
        )
    if 2 <= x.shape[0] < x.shape[1]:  # a (d, T) array: T points in T-D, which learners "fit"
        raise DemonstrationError(
            f"{where}: positions of shape {x.shape} have fewer samples than dimensions; a "
            "demonstration is (T, d), one row per sample (pass positions.T if it is (d, T))"
        )
    t = dt * np.arange(x.shape[0], dtype=np.float64) if times is None else times
    if velocities is None:
        # Validate first so that estimation sees clean arrays.
        probe = Trajectory(t, x, np.zeros_like(x), label)
        velocities = estimate_velocity_array(probe.times, probe.positions, method=method)
    return Trajectory(t, x, velocities, label)
