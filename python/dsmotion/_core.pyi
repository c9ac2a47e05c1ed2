"""Type stubs of the compiled core ``dsmotion._core`` (checked against the module by
``mypy.stubtest`` in ``tests/test_stubs.py``)."""

from os import PathLike
from typing import Any, final

import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import disjoint_base

_F = NDArray[np.float64]
_Path = str | PathLike[str]

INVERTIBILITY_BOUND: float
REACH_STEP_TOL: float  # local error of the adaptive reach (rust/core/src/latent.rs)
SCHEMA_VERSION: int
__version__: str
__all__ = [
    "INVERTIBILITY_BOUND",
    "REACH_STEP_TOL",
    "SCHEMA_VERSION",
    "ControllerKernel",
    "DiffeomorphicDS",
    "DynamicalSystem",
    "GMRModel",
    "GaussianProcess",
    "LMDSModel",
    "LinearDS",
    "LocalTranslation",
    "RobotSideKernel",
    "SEDSModel",
    "SedsObjectiveKernel",
    "SpeedLimitedDS",
    "SpeedModulatedDS",
    "TranslationChain",
    "__version__",
    "chain_cosine_value_and_grad",
    "chain_greedy_match",
    "chain_latent_points",
    "chain_origin_adjoint",
    "chain_origin_walk",
    "fidelity_latent_paths",
    "fidelity_path_distances",
    "fidelity_paths",
    "integrate_dp_arrivals",
    "integrate_dp_latent",
    "integrate_rk4_latent",
    "integrate_rk4_to_goal",
    "latent_form",
    "load_model",
    "load_model_with_metadata",
    "logistic_start",
    "matrix_from_angle",
    "matrix_from_compact_axis_angle",
    "model_from_json",
]

@disjoint_base
class DynamicalSystem:
    @property
    def dim(self) -> int: ...
    @property
    def kind(self) -> str: ...
    @property
    def goal(self) -> _F | None: ...
    @property
    def params(self) -> dict[str, Any]: ...
    def velocity(self, x: ArrayLike) -> _F: ...
    def velocity_into(self, x: ArrayLike, out: _F) -> None: ...
    def velocity_batch(self, xs: ArrayLike) -> _F: ...
    def __call__(self, x: ArrayLike) -> _F: ...
    def lyapunov(self, x: ArrayLike) -> float | None: ...
    def lyapunov_batch(self, xs: ArrayLike) -> _F | None: ...
    def to_json(self, metadata: Any | None = None) -> str: ...
    def save(self, path: _Path, metadata: Any | None = None) -> None: ...
    def _time_velocity_ns(
        self, xs: ArrayLike, calls: int = 100000, full: bool = False
    ) -> float: ...
    def _time_batch_ns(self, xs: ArrayLike, path: str) -> float: ...
    def _velocity_general(self, x: ArrayLike) -> _F: ...
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...

@final
class LinearDS(DynamicalSystem):
    def __new__(cls, a: ArrayLike, goal: ArrayLike) -> LinearDS: ...
    @property
    def a(self) -> _F: ...
    def jacobian(self, x: ArrayLike) -> _F: ...

@final
class GMRModel(DynamicalSystem):
    def __new__(
        cls,
        priors: ArrayLike,
        means: ArrayLike,
        covariances: ArrayLike,
        slopes: ArrayLike,
        offsets: ArrayLike,
    ) -> GMRModel: ...
    @property
    def n_components(self) -> int: ...
    @property
    def output_dim(self) -> int: ...
    def predict(self, x: ArrayLike) -> _F: ...
    def responsibilities(self, x: ArrayLike) -> _F: ...
    def jacobian(self, x: ArrayLike) -> _F: ...

@final
class SEDSModel(DynamicalSystem):
    def __new__(
        cls,
        priors: ArrayLike,
        means: ArrayLike,
        covariances: ArrayLike,
        a: ArrayLike,
        goal: ArrayLike,
    ) -> SEDSModel: ...
    @property
    def n_components(self) -> int: ...
    @property
    def priors(self) -> _F: ...
    @property
    def means(self) -> _F: ...
    @property
    def covariances(self) -> _F: ...
    @property
    def a(self) -> _F: ...
    def responsibilities(self, x: ArrayLike) -> _F: ...
    def jacobian(self, x: ArrayLike) -> _F: ...

@final
class DiffeomorphicDS(DynamicalSystem):
    def __new__(
        cls,
        chain: TranslationChain,
        goal: ArrayLike,
        scaling: ArrayLike | None = None,
        base: ArrayLike | None = None,
    ) -> DiffeomorphicDS: ...
    @property
    def chain(self) -> TranslationChain: ...
    def latent(self, x: ArrayLike) -> _F: ...

@final
class LMDSModel(DynamicalSystem):
    def __new__(
        cls,
        base: DynamicalSystem,
        gp: GaussianProcess,
        kind: str,
        goal: ArrayLike | None = None,
        goal_radius: float = 0.0,
        blend_width: float = 0.0,
        kappa_min: float = -0.9,
        kappa_max: float | None = None,
    ) -> LMDSModel: ...
    @property
    def base(self) -> DynamicalSystem: ...
    @property
    def gp(self) -> GaussianProcess: ...
    def modulation(self, x: ArrayLike) -> _F: ...

@final
class SpeedModulatedDS(DynamicalSystem):
    def __new__(
        cls,
        base: DynamicalSystem,
        speed: float | GaussianProcess | GMRModel,
        goal: ArrayLike | None = None,
        floor: float = 1e-3,
        epsilon: float = 1e-6,
        brake_radius: float = 0.0,
    ) -> SpeedModulatedDS: ...
    @property
    def base(self) -> DynamicalSystem: ...
    def speed(self, x: ArrayLike) -> float: ...

@final
class SpeedLimitedDS(DynamicalSystem):
    def __new__(cls, base: DynamicalSystem, max_speed: float) -> SpeedLimitedDS: ...
    @property
    def base(self) -> DynamicalSystem: ...
    @property
    def max_speed(self) -> float: ...
    def jacobian(self, x: ArrayLike) -> _F: ...

@final
class ControllerKernel:
    def __new__(
        cls,
        model: DynamicalSystem,
        lo: ArrayLike,
        hi: ArrayLike,
        kl: float,
        k_q: float,
        damping2: float,
        inv_vmax: ArrayLike,
        vmin2: float,
        orientation_gain: float,
        max_model_speed: float,
        max_cartesian_speed: float,
        offsets: tuple[int, int, int, int, int],
        r_desired: ArrayLike | None = None,
    ) -> ControllerKernel: ...
    def step(self, row: _F, jac: _F, kp_rest: _F, s: float, rot: _F | None = None) -> bool: ...
    def orientation(self, row: _F, rot: _F) -> None: ...

@final
class RobotSideKernel:
    SLOTS: list[str]
    def __new__(
        cls,
        options: tuple[bool, bool, bool, bool, bool],
        alpha: float,
        a_max: ArrayLike,
        j_max: ArrayLike,
        dt: float,
        q_lo: ArrayLike,
        q_hi: ArrayLike,
        inv2a: ArrayLike,
        a_over_j: ArrayLike,
        alim: ArrayLike,
        jlim: ArrayLike,
        offsets: tuple[int, int, int, int],
    ) -> RobotSideKernel: ...
    def step(self, row: _F, state: _F, fresh: bool) -> int: ...
    def pc_step(self, row: _F, state: _F) -> None: ...

@final
class LocalTranslation:
    def __new__(cls, center: ArrayLike, vector: ArrayLike, rho: float) -> LocalTranslation: ...
    @property
    def dim(self) -> int: ...
    @property
    def center(self) -> _F: ...
    @property
    def vector(self) -> _F: ...
    @property
    def rho(self) -> float: ...
    def kernel(self, x: ArrayLike) -> float: ...
    def forward(self, x: ArrayLike) -> _F: ...
    def inverse(self, x: ArrayLike) -> _F: ...
    def jacobian(self, x: ArrayLike) -> _F: ...
    def forward_batch(self, xs: ArrayLike) -> _F: ...
    def inverse_batch(self, xs: ArrayLike) -> _F: ...

@final
class TranslationChain:
    def __new__(
        cls, centers: ArrayLike, vectors: ArrayLike, rhos: ArrayLike, dim: int | None = None
    ) -> TranslationChain: ...
    @property
    def dim(self) -> int: ...
    def __len__(self) -> int: ...
    @property
    def centers(self) -> _F: ...
    @property
    def vectors(self) -> _F: ...
    @property
    def rhos(self) -> _F: ...
    def max_bound_ratio(self) -> float: ...
    def forward(self, x: ArrayLike) -> _F: ...
    def inverse(self, x: ArrayLike) -> _F: ...
    def jacobian(self, x: ArrayLike) -> _F: ...
    def jacobian_determinant(self, x: ArrayLike) -> float: ...
    def forward_batch(self, xs: ArrayLike) -> _F: ...
    def inverse_batch(self, xs: ArrayLike) -> _F: ...
    def jacobian_determinant_batch(self, xs: ArrayLike) -> _F: ...

@final
class GaussianProcess:
    def __new__(
        cls,
        inputs: ArrayLike,
        outputs: ArrayLike,
        length_scales: ArrayLike,
        signal_variance: float,
        noise_variance: float,
    ) -> GaussianProcess: ...
    @property
    def input_dim(self) -> int: ...
    @property
    def output_dim(self) -> int: ...
    @property
    def n_points(self) -> int: ...
    @property
    def inputs(self) -> _F: ...
    @property
    def outputs(self) -> _F: ...
    @property
    def length_scales(self) -> _F: ...
    @property
    def signal_variance(self) -> float: ...
    @property
    def noise_variance(self) -> float: ...
    def predict(self, x: ArrayLike) -> _F: ...
    def predict_batch(self, xs: ArrayLike) -> _F: ...
    def variance_batch(self, xs: ArrayLike) -> _F: ...

@final
class SedsObjectiveKernel:
    def __new__(
        cls,
        x: ArrayLike,
        v: ArrayLike,
        n_components: int,
        objective: str = "likelihood",
        weights: ArrayLike | None = None,
        eps_a: float = 0.01,
        eps_sigma: float = 0.0001,
        eps_s: float = 0.0001,
        tau: float = 0.001,
        rate_points: ArrayLike | None = None,
        min_rate: float = 0.0,
        rate_weight: float = 0.0,
        far: ArrayLike | None = None,
        rate_scale: ArrayLike | None = None,
        threads: int | None = None,
    ) -> SedsObjectiveKernel: ...
    @property
    def size(self) -> int: ...
    @property
    def threads(self) -> int: ...
    @property
    def weights(self) -> _F: ...
    def value_and_grad(self, theta: _F, grad_out: _F) -> float: ...

def load_model(path: _Path, with_metadata: bool = False) -> Any: ...
def load_model_with_metadata(path: _Path) -> tuple[DynamicalSystem, Any]: ...
def model_from_json(text: str) -> DynamicalSystem: ...
def matrix_from_angle(phi: float) -> _F: ...
def matrix_from_compact_axis_angle(omega: ArrayLike) -> _F: ...
def logistic_start(t: float, m: float = 1.0, k: float = 10.0, t0: float = 0.5) -> float: ...

# training kernels of the diffeomorphic refinement (rust/python/src/train_chain.rs)
def chain_cosine_value_and_grad(
    centers: _F, vectors: _F, rhos: _F, latent: _F, directions: _F, s_inv: _F
) -> tuple[float, tuple[_F, _F, _F]]: ...
def chain_origin_walk(centers: _F, vectors: _F, rhos: _F) -> _F: ...
def chain_origin_adjoint(
    centers: _F, vectors: _F, rhos: _F, walk: _F, ob: _F
) -> tuple[_F, _F, _F]: ...
def chain_latent_points(centers: _F, vectors: _F, rhos: _F, z: _F, steps: _F) -> _F: ...
def chain_greedy_match(
    target: _F,
    source: _F,
    betas: _F,
    mus: _F,
    tol: float,
    rho_min: float,
    rho_cap: float,
    n_grid: int = 24,
    n_refine: int = 12,
) -> tuple[_F, _F, _F, _F, _F, _F, bool]: ...

# batch integration to the goal (rust/python/src/integrate.rs)
def integrate_rk4_to_goal(
    model: DynamicalSystem,
    starts: ArrayLike,
    goal: ArrayLike,
    tol: float,
    dt: float | ArrayLike,
    n_steps: int,
    n_samples: int | None = None,  # None: 8
    centre: ArrayLike | None = None,
    scale: float = 1.0,
    return_steps: bool = False,  # True: a third array, the arrival steps (-1: none)
) -> tuple[NDArray[np.bool_], _F] | tuple[NDArray[np.bool_], _F, NDArray[np.int64]]: ...
def integrate_dp_arrivals(
    model: DynamicalSystem,
    starts: ArrayLike,
    goal: ArrayLike,
    tol: float,
    horizons: ArrayLike,
    dt: float,
    step_tol: float = 0.0001,
    speed_box: tuple[ArrayLike, ArrayLike] | None = None,
    centre: ArrayLike | None = None,
    scale: float = 1.0,
    max_steps: int | None = None,  # most attempts per row (None: the kernel's own limit)
    return_steps: bool = False,  # True: attempts per row, rows that ran out, end points (n, d)
) -> (
    tuple[_F, _F, float, _F | None, int]
    | tuple[_F, _F, float, _F | None, int, NDArray[np.int64], NDArray[np.bool_], _F]
): ...

# the same in latent coordinates for chain models (rust/python/src/latent.rs)
def integrate_rk4_latent(
    model: DynamicalSystem,
    starts: ArrayLike,
    goal: ArrayLike,
    tol: float,
    dt: float | ArrayLike,
    n_steps: int,
    n_samples: int | None = None,
    centre: ArrayLike | None = None,
    scale: float = 1.0,
    return_steps: bool = False,
    scheme: str = "adaptive",  # or "rk4"
) -> tuple[NDArray[np.bool_], _F] | tuple[NDArray[np.bool_], _F, NDArray[np.int64]]: ...
def integrate_dp_latent(
    model: DynamicalSystem,
    starts: ArrayLike,
    goal: ArrayLike,
    tol: float,
    horizons: ArrayLike,
    dt: float,
    step_tol: float = 0.0001,
    speed_box: tuple[ArrayLike, ArrayLike] | None = None,
    centre: ArrayLike | None = None,
    scale: float = 1.0,
    max_steps: int | None = None,  # most attempts per row (None: the kernel's own limit)
    return_steps: bool = False,  # True: attempts per row, rows that ran out, end points (n, d)
) -> (
    tuple[_F, _F, float, _F | None, int]
    | tuple[_F, _F, float, _F | None, int, NDArray[np.int64], NDArray[np.bool_], _F]
): ...
def latent_form(model: DynamicalSystem) -> str | None: ...

# the acceptance check's fidelity measure (rust/python/src/fidelity.rs)
def fidelity_path_distances(
    demos: ArrayLike, offsets: list[int], repros: ArrayLike, spacing: float, n_curve: int
) -> _F: ...
def fidelity_paths(
    model: DynamicalSystem,
    starts: ArrayLike,
    goal: ArrayLike,
    tol: float,
    spans: ArrayLike,
    centre: ArrayLike | None = None,
    scale: float = 1.0,
    step_tol: float = 0.0001,
    max_steps: int = 3200,
    min_points: int = 64,
) -> tuple[_F, list[int]]: ...
def fidelity_latent_paths(
    model: DynamicalSystem,
    starts: ArrayLike,
    centre: ArrayLike,
    scale: float,
    n_latent: int,
    chord: float,
    rounds: int,
) -> tuple[_F, list[int]] | None: ...
