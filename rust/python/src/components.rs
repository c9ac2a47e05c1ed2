//! Building blocks exposed on their own: local translations, chains, the GP, rotations.

use crate::convert::{self, finite_rows, scalar, vec1, vec2, with_finite_point, IntoPyResult};
use dsmotion_core::{
    rotation, Chain, ChainSpec, Gp, GpSpec, LocalTranslation as CoreTranslation, TranslationSpec,
};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;

/// Map every row of a batch through `f` (with the GIL released), rejecting non-finite rows
/// before and non-finite results after; returns the number of rows and the row-major output.
fn map_rows<F>(
    py: Python<'_>,
    xs: &Bound<'_, PyAny>,
    d_in: usize,
    d_out: usize,
    mut f: F,
) -> PyResult<(usize, Vec<f64>)>
where
    F: FnMut(&[f64], &mut [f64]) -> Result<(), dsmotion_core::CoreError> + Send,
{
    let (n, data) = convert::batch_data(xs, "xs", d_in)?;
    finite_rows("xs", &data, d_in)?;
    let out = py
        .detach(move || {
            let mut out = vec![0.0; n * d_out];
            for (i, (x, o)) in data
                .chunks_exact(d_in)
                .zip(out.chunks_exact_mut(d_out))
                .enumerate()
            {
                f(x, o)?;
                if o.iter().any(|v| !v.is_finite()) {
                    return Err(dsmotion_core::CoreError::input(
                        format!("xs[{i}]"),
                        "the result overflows at this point (a non-finite result)",
                    ));
                }
            }
            Ok(out)
        })
        .py()?;
    Ok((n, out))
}

/// [`map_rows`] returned as an `(n, d_out)` array.
fn map_rows_2d<'py, F>(
    py: Python<'py>,
    xs: &Bound<'py, PyAny>,
    d_in: usize,
    d_out: usize,
    f: F,
) -> PyResult<Bound<'py, PyArray2<f64>>>
where
    F: FnMut(&[f64], &mut [f64]) -> Result<(), dsmotion_core::CoreError> + Send,
{
    let (n, out) = map_rows(py, xs, d_in, d_out, f)?;
    PyArray1::from_vec(py, out).reshape([n, d_out])
}

/// One local translation ψ(x) = x + exp(−ρ²‖x − p‖²) v (Ahonen 2018, Def. 3.39), with
/// ρ‖v‖ < e^{1/2}/√2 checked at construction.
#[pyclass(frozen, module = "dsmotion._core")]
pub struct LocalTranslation {
    pub t: CoreTranslation,
}

#[pymethods]
impl LocalTranslation {
    #[new]
    fn new(
        center: &Bound<'_, PyAny>,
        vector: &Bound<'_, PyAny>,
        rho: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let spec = TranslationSpec {
            center: vec1(center, "center")?,
            vector: vec1(vector, "vector")?,
            rho: scalar(rho, "rho")?,
        };
        Ok(LocalTranslation {
            t: CoreTranslation::new(&spec).py()?,
        })
    }
    #[getter]
    fn dim(&self) -> usize {
        self.t.dim()
    }
    #[getter]
    fn center<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.t.spec().center)
    }
    #[getter]
    fn vector<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.t.spec().vector)
    }
    #[getter]
    fn rho(&self) -> f64 {
        self.t.spec().rho
    }
    /// k(x) = exp(−ρ²‖x − p‖²).
    fn kernel(&self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        with_finite_point(x, "x", self.t.dim(), |x| Ok(self.t.kernel(x)))
    }
    /// ψ(x).
    fn forward<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut out = vec![0.0; self.t.dim()];
        with_finite_point(x, "x", self.t.dim(), |x| {
            self.t.forward_into(x, &mut out);
            convert::finite_result("x", "ψ(x)", &out)
        })?;
        Ok(PyArray1::from_vec(py, out))
    }
    /// ψ⁻¹(x) by safeguarded Newton on h(r) = r + k(x + r v) (Eq. 3.45–3.50).
    fn inverse<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut out = vec![0.0; self.t.dim()];
        with_finite_point(x, "x", self.t.dim(), |x| {
            self.t.inverse_into(x, &mut out).py()?;
            convert::finite_result("x", "ψ⁻¹(x)", &out)
        })?;
        Ok(PyArray1::from_vec(py, out))
    }
    /// J_ψ(x) = I − 2ρ²k(x) v (x − p)ᵀ (Eq. 3.42), shape (d, d).
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let d = self.t.dim();
        let mut out = vec![0.0; d * d];
        with_finite_point(x, "x", d, |x| {
            self.t.jacobian_into(x, &mut out);
            convert::finite_result("x", "J_ψ(x)", &out)
        })?;
        PyArray1::from_vec(py, out).reshape([d, d])
    }
    fn forward_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let t = self.t.clone();
        let d = t.dim();
        map_rows_2d(py, xs, d, d, move |x, o| {
            t.forward_into(x, o);
            Ok(())
        })
    }
    fn inverse_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let t = self.t.clone();
        let d = t.dim();
        map_rows_2d(py, xs, d, d, move |x, o| t.inverse_into(x, o))
    }
    fn __repr__(&self) -> String {
        let s = self.t.spec();
        format!(
            "LocalTranslation(center={:?}, vector={:?}, rho={})",
            s.center, s.vector, s.rho
        )
    }
}

/// Largest `dim` accepted for an (empty) chain: every evaluation allocates O(d) (a larger value
/// is not a motion model, and 10¹⁵ would abort the process on allocation).
const MAX_DIM: usize = 1_000_000;

/// A chain Φ = ψ_K ∘ … ∘ ψ_1 of local translations (row j of each array is ψ_{j+1}).
/// `dim` is needed only for an empty chain (the identity).
#[pyclass(frozen, module = "dsmotion._core")]
pub struct TranslationChain {
    pub chain: Chain,
}

#[pymethods]
impl TranslationChain {
    #[new]
    #[pyo3(signature = (centers, vectors, rhos, dim=None))]
    fn new(
        centers: &Bound<'_, PyAny>,
        vectors: &Bound<'_, PyAny>,
        rhos: &Bound<'_, PyAny>,
        dim: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let dim = match dim.filter(|d| !d.is_none()) {
            Some(d) => Some(convert::count(d, "dim", convert::Role::Parameter)?),
            None => None,
        };
        if dim == Some(0) {
            return Err(convert::param_error(
                "dim",
                "is 0; the dimension must be at least 1",
            ));
        }
        if let Some(d) = dim.filter(|&d| d > MAX_DIM) {
            return Err(convert::param_error(
                "dim",
                format!("is {d}; at most {MAX_DIM} is supported"),
            ));
        }
        let (shape, _) = convert::array_data(centers, "centers", 2, convert::Role::Parameter)?;
        let d = match (dim, shape[0]) {
            (Some(d), _) => d,
            (None, 0) => {
                return Err(convert::param_error(
                    "dim",
                    "is required for an empty chain",
                ))
            }
            (None, _) => shape[1],
        };
        let spec = ChainSpec {
            centers: vec2(centers, "centers")?,
            vectors: vec2(vectors, "vectors")?,
            rhos: vec1(rhos, "rhos")?,
        };
        Ok(TranslationChain {
            chain: Chain::new(&spec, d).py()?,
        })
    }
    #[getter]
    fn dim(&self) -> usize {
        self.chain.dim()
    }
    fn __len__(&self) -> usize {
        self.chain.len()
    }
    #[getter]
    fn centers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        convert::array2(py, &self.chain.spec().centers, self.chain.dim())
    }
    #[getter]
    fn vectors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        convert::array2(py, &self.chain.spec().vectors, self.chain.dim())
    }
    #[getter]
    fn rhos<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.chain.spec().rhos)
    }
    /// max_j ρ_j‖v_j‖ (must stay below e^{1/2}/√2 ≈ 1.1658).
    fn max_bound_ratio(&self) -> f64 {
        self.chain.max_bound_ratio()
    }
    /// Φ(x).
    fn forward<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut out = vec![0.0; self.chain.dim()];
        with_finite_point(x, "x", self.chain.dim(), |x| {
            self.chain.forward_into(x, &mut out);
            convert::finite_result("x", "Φ(x)", &out)
        })?;
        Ok(PyArray1::from_vec(py, out))
    }
    /// Φ⁻¹(x) = ψ_1⁻¹ ∘ … ∘ ψ_K⁻¹(x) (Eq. 3.35).
    fn inverse<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut out = vec![0.0; self.chain.dim()];
        with_finite_point(x, "x", self.chain.dim(), |x| {
            self.chain.inverse_into(x, &mut out).py()?;
            convert::finite_result("x", "Φ⁻¹(x)", &out)
        })?;
        Ok(PyArray1::from_vec(py, out))
    }
    /// J_Φ(x) by the product (3.38), shape (d, d).
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let d = self.chain.dim();
        let mut out = vec![0.0; d * d];
        let mut s = vec![0.0; 2 * d];
        with_finite_point(x, "x", d, |x| {
            self.chain.jacobian_into(x, &mut out, &mut s);
            convert::finite_result("x", "J_Φ(x)", &out)
        })?;
        PyArray1::from_vec(py, out).reshape([d, d])
    }
    /// det J_Φ(x) = Π_j det J_ψj (each factor positive under the bound).
    fn jacobian_determinant(&self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let d = self.chain.dim();
        let mut s = vec![0.0; d];
        with_finite_point(x, "x", d, |x| {
            let v = self.chain.jacobian_determinant(x, &mut s);
            convert::finite_result("x", "det J_Φ(x)", &[v])?;
            Ok(v)
        })
    }
    fn forward_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = self.chain.clone();
        let d = c.dim();
        map_rows_2d(py, xs, d, d, move |x, o| {
            c.forward_into(x, o);
            Ok(())
        })
    }
    fn inverse_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = self.chain.clone();
        let d = c.dim();
        map_rows_2d(py, xs, d, d, move |x, o| c.inverse_into(x, o))
    }
    fn jacobian_determinant_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let c = self.chain.clone();
        let d = c.dim();
        let mut s = vec![0.0; d];
        let (_, out) = map_rows(py, xs, d, 1, move |x, o| {
            o[0] = c.jacobian_determinant(x, &mut s);
            Ok(())
        })?;
        Ok(PyArray1::from_vec(py, out))
    }
    fn __repr__(&self) -> String {
        format!(
            "TranslationChain(n_translations={}, dim={})",
            self.chain.len(),
            self.chain.dim()
        )
    }
}

/// Compact GP predictor: squared-exponential kernel σ_f² exp(−½ Σ ((x_i − x'_i)/ℓ_i)²), several
/// outputs sharing one kernel, α = (K + σ_n² I)⁻¹ Y precomputed by Cholesky.
#[pyclass(frozen, module = "dsmotion._core")]
pub struct GaussianProcess {
    pub gp: Gp,
}

#[pymethods]
impl GaussianProcess {
    #[new]
    fn new(
        inputs: &Bound<'_, PyAny>,
        outputs: &Bound<'_, PyAny>,
        length_scales: &Bound<'_, PyAny>,
        signal_variance: &Bound<'_, PyAny>,
        noise_variance: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let spec = GpSpec {
            inputs: vec2(inputs, "inputs")?,
            outputs: vec2(outputs, "outputs")?,
            length_scales: vec1(length_scales, "length_scales")?,
            signal_variance: scalar(signal_variance, "signal_variance")?,
            noise_variance: scalar(noise_variance, "noise_variance")?,
        };
        Ok(GaussianProcess {
            gp: Gp::new(&spec).py()?,
        })
    }
    #[getter]
    fn input_dim(&self) -> usize {
        self.gp.input_dim()
    }
    #[getter]
    fn output_dim(&self) -> usize {
        self.gp.output_dim()
    }
    #[getter]
    fn n_points(&self) -> usize {
        self.gp.n_points()
    }
    #[getter]
    fn inputs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        convert::array2(py, &self.gp.spec().inputs, self.gp.input_dim())
    }
    #[getter]
    fn outputs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        convert::array2(py, &self.gp.spec().outputs, self.gp.output_dim())
    }
    #[getter]
    fn length_scales<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.gp.spec().length_scales.clone())
    }
    #[getter]
    fn signal_variance(&self) -> f64 {
        self.gp.spec().signal_variance
    }
    #[getter]
    fn noise_variance(&self) -> f64 {
        self.gp.spec().noise_variance
    }
    /// Posterior mean at one point, shape (m,).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut out = vec![0.0; self.gp.output_dim()];
        let mut s = vec![0.0; self.gp.scratch_len()];
        with_finite_point(x, "x", self.gp.input_dim(), |x| {
            self.gp.predict_into(x, &mut out, &mut s);
            convert::finite_result("x", "the GP mean", &out)
        })?;
        Ok(PyArray1::from_vec(py, out))
    }
    /// Posterior means at every row of xs (n, d); returns (n, m).
    fn predict_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let gp = self.gp.clone();
        let (d, m) = (gp.input_dim(), gp.output_dim());
        let mut s = vec![0.0; gp.scratch_len()];
        map_rows_2d(py, xs, d, m, move |x, o| {
            gp.predict_into(x, o, &mut s);
            Ok(())
        })
    }
    /// Latent posterior variance σ_f² − k*ᵀ(K + σ_n² I)⁻¹k* at every row of xs; returns (n,).
    fn variance_batch<'py>(
        &self,
        py: Python<'py>,
        xs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let gp = self.gp.clone();
        let d = gp.input_dim();
        let mut s = vec![0.0; d + gp.n_points()];
        let (_, out) = map_rows(py, xs, d, 1, move |x, o| {
            o[0] = gp.variance(x, &mut s);
            Ok(())
        })?;
        Ok(PyArray1::from_vec(py, out))
    }
    fn __repr__(&self) -> String {
        format!(
            "GaussianProcess(n_points={}, input_dim={}, output_dim={})",
            self.gp.n_points(),
            self.gp.input_dim(),
            self.gp.output_dim()
        )
    }
}

/// R(φ) = [[cos φ, −sin φ], [sin φ, cos φ]].
#[pyfunction]
pub fn matrix_from_angle<'py>(
    py: Python<'py>,
    phi: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let phi = scalar(phi, "phi")?;
    convert::finite_scalar("phi", phi)?;
    PyArray1::from_slice(py, &rotation::matrix_from_angle(phi)).reshape([2, 2])
}

/// exp([ω]×) by Rodrigues' formula, with a Taylor series for ‖ω‖ < 1e-4.
#[pyfunction]
pub fn matrix_from_compact_axis_angle<'py>(
    py: Python<'py>,
    omega: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    with_finite_point(omega, "omega", 3, |w| {
        let r = rotation::matrix_from_compact_axis_angle(&[w[0], w[1], w[2]]);
        convert::finite_result("omega", "the rotation matrix", &r)?;
        PyArray1::from_slice(py, &r).reshape([3, 3])
    })
}

/// Logistic soft start s(t) = m / (1 + exp(−k (t − t₀))) (Ahonen 2018, Eq. 2.24).
#[pyfunction]
#[pyo3(signature = (t, m=None, k=None, t0=None), text_signature = "(t, m=1.0, k=10.0, t0=0.5)")]
pub fn logistic_start(
    t: &Bound<'_, PyAny>,
    m: Option<&Bound<'_, PyAny>>,
    k: Option<&Bound<'_, PyAny>>,
    t0: Option<&Bound<'_, PyAny>>,
) -> PyResult<f64> {
    let t = scalar(t, "t")?;
    let m = convert::scalar_or(m, "m", 1.0)?;
    let k = convert::scalar_or(k, "k", 10.0)?;
    let t0 = convert::scalar_or(t0, "t0", 0.5)?;
    for (name, v) in [("t", t), ("m", m), ("k", k), ("t0", t0)] {
        convert::finite_scalar(name, v)?;
    }
    if !(m > 0.0) || !(k > 0.0) {
        return Err(convert::param_error(
            if m > 0.0 { "k" } else { "m" },
            "must be positive",
        ));
    }
    Ok(dsmotion_core::logistic_start(t, m, k, t0))
}
