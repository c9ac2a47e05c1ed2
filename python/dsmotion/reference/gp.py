"""Compact Gaussian-process predictor (docs/math.md §5).

Zero-mean GP regression with an anisotropic squared-exponential kernel
(Rasmussen & Williams 2006, Eq. 2.25–2.26 and Algorithm 2.1):

    k(x, x') = σ_f² exp(−½ Σ_i ((x_i − x'_i)/ℓ_i)²)
    α        = (K + σ_n² I)⁻¹ Y                (Cholesky K + σ_n² I = L Lᵀ)
    mean(x)  = Σ_n k(x, X_n) α_n
    var(x)   = σ_f² − ‖L⁻¹ k(x, X)‖²           (latent variance, no σ_n²)

Used by LMDS (Ahonen (2018), Sec. 3.3; Kronander, Khansari & Billard, IROS
2015) and speed modulation.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular

from dsmotion.errors import InvalidParameterError

from ._util import param_array, point, points

__all__ = ["GaussianProcess"]


class GaussianProcess:
    """GP posterior mean and latent variance with fixed hyper-parameters.

    Parameters
    ----------
    inputs : array_like, shape (N, d)
        Training inputs ``X``.
    outputs : array_like, shape (N, m)
        Training outputs ``Y`` (a 1-D array of length ``N`` is read as ``m = 1``).
    length_scales : array_like, shape (d,)
        ``ℓ_i > 0``.
    signal_variance : float
        ``σ_f² > 0``.
    noise_variance : float
        ``σ_n² ≥ 0``.
    """

    def __init__(self, inputs, outputs, length_scales, signal_variance, noise_variance):
        X = param_array(inputs, "inputs", ndim=2)
        N, d = X.shape
        if N < 1 or d < 1:
            raise InvalidParameterError(
                f"inputs: need N ≥ 1 points of dimension ≥ 1, got {X.shape}"
            )
        Y = param_array(outputs, "outputs")
        if Y.ndim == 1:
            Y = Y[:, None]
        if Y.ndim != 2 or Y.shape[0] != N or Y.shape[1] < 1:
            raise InvalidParameterError(f"outputs: expected shape ({N}, m), got {Y.shape}")
        ell = param_array(length_scales, "length_scales", shape=(d,))
        if np.any(ell <= 0.0):
            raise InvalidParameterError("length_scales: every length scale must be > 0")
        sf2 = float(param_array(signal_variance, "signal_variance", shape=()))
        sn2 = float(param_array(noise_variance, "noise_variance", shape=()))
        if not sf2 > 0.0:
            raise InvalidParameterError(f"signal_variance: must be > 0, got {sf2}")
        if not sn2 >= 0.0:
            raise InvalidParameterError(f"noise_variance: must be ≥ 0, got {sn2}")

        self._X = X
        self._Y = Y
        self._ell = ell
        self._sf2 = sf2
        self._sn2 = sn2

        Kn = self._kernel(X, X) + sn2 * np.eye(N)
        try:
            self._L = cholesky(Kn, lower=True)
        except LinAlgError:
            raise InvalidParameterError(
                "K + noise_variance*I is not positive definite (duplicate inputs with zero noise?)"
            ) from None
        self._alpha = cho_solve((self._L, True), Y)  # (N, m)

    # -- attributes ---------------------------------------------------------
    @property
    def dim(self) -> int:
        """Input dimension ``d``."""
        return self._X.shape[1]

    @property
    def output_dim(self) -> int:
        """Output dimension ``m``."""
        return self._Y.shape[1]

    @property
    def input_dim(self) -> int:
        """Input dimension ``d`` (same as :attr:`dim`)."""
        return self._X.shape[1]

    @property
    def n_points(self) -> int:
        """Number of training points ``N``."""
        return self._X.shape[0]

    n_samples = n_points

    @property
    def inputs(self) -> np.ndarray:
        return self._X.copy()

    @property
    def outputs(self) -> np.ndarray:
        return self._Y.copy()

    @property
    def length_scales(self) -> np.ndarray:
        return self._ell.copy()

    @property
    def signal_variance(self) -> float:
        return self._sf2

    @property
    def noise_variance(self) -> float:
        return self._sn2

    @property
    def alpha(self) -> np.ndarray:
        """``α = (K + σ_n² I)⁻¹ Y``, shape (N, m)."""
        return self._alpha.copy()

    # -- kernel -------------------------------------------------------------
    def _kernel(self, A, B):
        """``k(a, b)`` for all pairs, (p, d) × (q, d) → (p, q); by differences."""
        D = (A[:, None, :] - B[None, :, :]) / self._ell
        return self._sf2 * np.exp(-0.5 * np.sum(D * D, axis=-1))

    def kernel_batch(self, X) -> np.ndarray:
        """``k(x, X_n)`` for every query row and training point, (n, d) → (n, N)."""
        return self._kernel(points(X, self.dim), self._X)

    # -- prediction ---------------------------------------------------------
    def predict_batch(self, X) -> np.ndarray:
        """Posterior mean ``Σ_n k(x, X_n) α_n`` row-wise, (n, d) → (n, m)."""
        return self.kernel_batch(X) @ self._alpha

    def predict(self, x) -> np.ndarray:
        """Posterior mean at one point, (d,) → (m,)."""
        return self.predict_batch(point(x, self.dim)[None, :])[0]

    def variance_batch(self, X) -> np.ndarray:
        """Latent variance ``σ_f² − ‖L⁻¹ k(x, X)‖²`` row-wise, (n, d) → (n,).

        Not clipped at 0 (it can be ~−1e-16 at a training input when σ_n² = 0).
        """
        V = solve_triangular(self._L, self.kernel_batch(X).T, lower=True)  # (N, n)
        return self._sf2 - np.sum(V * V, axis=0)

    def variance(self, x) -> float:
        """Latent variance at one point."""
        return float(self.variance_batch(point(x, self.dim)[None, :])[0])

    def __repr__(self) -> str:
        return f"GaussianProcess(N={self.n_samples}, d={self.dim}, m={self.output_dim})"
