//! Training kernels of the diffeomorphic learner's cosine refinement (`dsmotion-core`
//! `train_chain`): the objective and its gradient with respect to every translation parameter,
//! and the walk of the origin with its adjoint. They read the caller's float64 arrays in place
//! (C-contiguous views, no copy) and run with the GIL released; the objective of a large set runs
//! on several threads, with the same result as on one.

use crate::convert::{input_error, IntoPyResult};
use dsmotion_core::train_chain::{self, greedy, ChainArrays, ChainGradient};
use numpy::{
    Ix1, Ix2, PyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

/// Points × translations from which the objective runs on [`crate::batch_threads`] threads.
const PARALLEL_WORK: usize = 16_384;

type Grads<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
);

/// A read-only view of a float64 array with `D` dimensions, or InvalidInputError naming `name`.
fn view<'py, D: numpy::ndarray::Dimension>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    ndim: usize,
) -> PyResult<PyReadonlyArray<'py, f64, D>> {
    let arr = obj.cast::<PyArray<f64, D>>().map_err(|_| {
        input_error(
            name,
            format!("must be a float64 NumPy array with {ndim} dimension(s)"),
        )
    })?;
    arr.try_readonly()
        .map_err(|_| input_error(name, "is being written by another call"))
}

/// The row-major data of a view, or InvalidInputError naming `name` (NumPy's `as_slice` also
/// accepts Fortran order, which would be read transposed).
fn data<'a, D: numpy::ndarray::Dimension>(
    ro: &'a PyReadonlyArray<'_, f64, D>,
    name: &str,
) -> PyResult<&'a [f64]> {
    if !ro.is_c_contiguous() {
        return Err(input_error(name, "must be C-contiguous"));
    }
    ro.as_slice()
        .map_err(|_| input_error(name, "must be C-contiguous"))
}

/// The chain's three views and its dimension d (the centres' columns).
struct ChainViews<'py> {
    centers: PyReadonlyArray<'py, f64, Ix2>,
    vectors: PyReadonlyArray<'py, f64, Ix2>,
    rhos: PyReadonlyArray<'py, f64, Ix1>,
    dim: usize,
}

impl<'py> ChainViews<'py> {
    fn new(
        centers: &Bound<'py, PyAny>,
        vectors: &Bound<'py, PyAny>,
        rhos: &Bound<'py, PyAny>,
    ) -> PyResult<Self> {
        let centers = view::<Ix2>(centers, "centers", 2)?;
        let vectors = view::<Ix2>(vectors, "vectors", 2)?;
        let rhos = view::<Ix1>(rhos, "rhos", 1)?;
        let dim = centers.shape()[1];
        if vectors.shape() != centers.shape() || rhos.shape()[0] != centers.shape()[0] {
            return Err(input_error(
                "vectors",
                format!(
                    "centers {:?}, vectors {:?} and rhos {:?} must have shapes (K, d), (K, d), (K,)",
                    centers.shape(),
                    vectors.shape(),
                    rhos.shape()
                ),
            ));
        }
        Ok(Self {
            centers,
            vectors,
            rhos,
            dim,
        })
    }

    fn arrays(&self) -> PyResult<ChainArrays<'_>> {
        ChainArrays::new(
            data(&self.centers, "centers")?,
            data(&self.vectors, "vectors")?,
            data(&self.rhos, "rhos")?,
            self.dim,
        )
        .py()
    }
}

fn grads_to_py(py: Python<'_>, g: ChainGradient, k: usize, d: usize) -> PyResult<Grads<'_>> {
    Ok((
        PyArray1::from_vec(py, g.centers).reshape([k, d])?,
        PyArray1::from_vec(py, g.vectors).reshape([k, d])?,
        PyArray1::from_vec(py, g.rhos),
    ))
}

/// J = −mean_i cos∠(S⁻¹ J_Φ(y_i)(−y_i), e_i) and its gradients (centres (K, d), vectors (K, d),
/// ρ (K,)); `latent` holds y_i = Φ⁻¹(z_i) (N, d), `directions` the unit e_i (N, d), `s_inv` the
/// diagonal of S⁻¹ (d,).
#[pyfunction]
pub fn chain_cosine_value_and_grad<'py>(
    py: Python<'py>,
    centers: &Bound<'py, PyAny>,
    vectors: &Bound<'py, PyAny>,
    rhos: &Bound<'py, PyAny>,
    latent: &Bound<'py, PyAny>,
    directions: &Bound<'py, PyAny>,
    s_inv: &Bound<'py, PyAny>,
) -> PyResult<(f64, Grads<'py>)> {
    let views = ChainViews::new(centers, vectors, rhos)?;
    let chain = views.arrays()?;
    let (k, d) = (chain.len(), chain.dim);
    let latent = view::<Ix2>(latent, "latent", 2)?;
    let directions = view::<Ix2>(directions, "directions", 2)?;
    let s_inv = view::<Ix1>(s_inv, "s_inv", 1)?;
    if latent.shape()[1] != d || directions.shape() != latent.shape() {
        return Err(input_error(
            "latent",
            format!(
                "latent {:?} and directions {:?} must both be (N, {d})",
                latent.shape(),
                directions.shape()
            ),
        ));
    }
    let (y, e, s) = (
        data(&latent, "latent")?,
        data(&directions, "directions")?,
        data(&s_inv, "s_inv")?,
    );
    // threads only where the work outweighs starting them (the result is the same either way)
    let n = y.len() / d.max(1);
    let threads = if n * k >= PARALLEL_WORK && n > train_chain::CHUNK {
        crate::batch_threads()
    } else {
        1
    };
    let (value, grad) = py
        .detach(move || {
            let mut grad = ChainGradient::zeros(k, d);
            train_chain::cosine_value_and_grad(&chain, y, e, s, &mut grad, threads)
                .map(|v| (v, grad))
        })
        .py()?;
    Ok((value, grads_to_py(py, grad, k, d)?))
}

/// The walk of the origin through the chain, o_0 = 0, o_j = ψ_j(o_{j−1}): shape (K + 1, d).
#[pyfunction]
pub fn chain_origin_walk<'py>(
    py: Python<'py>,
    centers: &Bound<'py, PyAny>,
    vectors: &Bound<'py, PyAny>,
    rhos: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let views = ChainViews::new(centers, vectors, rhos)?;
    let chain = views.arrays()?;
    let (k, d) = (chain.len(), chain.dim);
    let out = py
        .detach(move || {
            let mut out = vec![0.0; (k + 1) * d];
            train_chain::origin_walk(&chain, &mut out).map(|_| out)
        })
        .py()?;
    PyArray1::from_vec(py, out).reshape([k + 1, d])
}

/// The gradient of ō·Φ(0) (centres, vectors, ρ) given the origin's `walk` from
/// :func:`chain_origin_walk`.
#[pyfunction]
pub fn chain_origin_adjoint<'py>(
    py: Python<'py>,
    centers: &Bound<'py, PyAny>,
    vectors: &Bound<'py, PyAny>,
    rhos: &Bound<'py, PyAny>,
    walk: &Bound<'py, PyAny>,
    ob: &Bound<'py, PyAny>,
) -> PyResult<Grads<'py>> {
    let views = ChainViews::new(centers, vectors, rhos)?;
    let chain = views.arrays()?;
    let (k, d) = (chain.len(), chain.dim);
    let walk = view::<Ix2>(walk, "walk", 2)?;
    let ob = view::<Ix1>(ob, "ob", 1)?;
    let (w, b) = (data(&walk, "walk")?, data(&ob, "ob")?);
    let grad = py
        .detach(move || {
            let mut grad = ChainGradient::zeros(k, d);
            train_chain::origin_adjoint(&chain, w, b, &mut grad).map(|_| grad)
        })
        .py()?;
    grads_to_py(py, grad, k, d)
}

/// y_i = Φ⁻¹(z_i) (N, d) by Newton steps warm-started from `steps` (N, K), a writable float64
/// array that receives the steps found (NaN: no start yet); see `train_chain::latent_points`.
#[pyfunction]
pub fn chain_latent_points<'py>(
    py: Python<'py>,
    centers: &Bound<'py, PyAny>,
    vectors: &Bound<'py, PyAny>,
    rhos: &Bound<'py, PyAny>,
    z: &Bound<'py, PyAny>,
    steps: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let views = ChainViews::new(centers, vectors, rhos)?;
    let chain = views.arrays()?;
    let (k, d) = (chain.len(), chain.dim);
    let z = view::<Ix2>(z, "z", 2)?;
    if z.shape()[1] != d {
        return Err(input_error(
            "z",
            format!("has shape {:?}, expected (N, {d})", z.shape()),
        ));
    }
    let n = z.shape()[0];
    let steps = steps
        .cast::<PyArray2<f64>>()
        .map_err(|_| input_error("steps", "must be a float64 NumPy array of shape (N, K)"))?;
    let mut rw = steps.try_readwrite().map_err(|_| {
        input_error(
            "steps",
            "must be writable and not shared with another argument",
        )
    })?;
    if rw.shape() != [n, k] || !rw.is_c_contiguous() {
        return Err(input_error(
            "steps",
            format!(
                "has shape {:?}, expected a C-contiguous ({n}, {k})",
                rw.shape()
            ),
        ));
    }
    let ts = rw
        .as_slice_mut()
        .map_err(|_| input_error("steps", "must be C-contiguous"))?;
    let zs = data(&z, "z")?;
    let threads = if n * k >= PARALLEL_WORK && n > train_chain::CHUNK {
        crate::batch_threads()
    } else {
        1
    };
    let out = py
        .detach(move || {
            let mut out = vec![0.0; n * d];
            train_chain::latent_points(&chain, zs, ts, &mut out, threads).map(|_| out)
        })
        .py()?;
    PyArray1::from_vec(py, out).reshape([n, d])
}

type GreedyOut<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    bool,
);

/// The greedy matching of `source` (n, d) onto `target` (n, d) with the schedules `betas`,
/// `mus` (K,) (`train_chain::greedy::greedy_match`): centres (K', d), vectors (K', d), ρ (K'),
/// the matched curve (n, d), the largest and RMS errors before each iteration and at the end
/// (K' + 1,), and whether it stopped at `tol`.
#[pyfunction]
#[pyo3(signature = (target, source, betas, mus, tol, rho_min, rho_cap, n_grid=24, n_refine=12))]
#[allow(clippy::too_many_arguments)]
pub fn chain_greedy_match<'py>(
    py: Python<'py>,
    target: &Bound<'py, PyAny>,
    source: &Bound<'py, PyAny>,
    betas: &Bound<'py, PyAny>,
    mus: &Bound<'py, PyAny>,
    tol: f64,
    rho_min: f64,
    rho_cap: f64,
    n_grid: usize,
    n_refine: usize,
) -> PyResult<GreedyOut<'py>> {
    let target = view::<Ix2>(target, "target", 2)?;
    let source = view::<Ix2>(source, "source", 2)?;
    let betas = view::<Ix1>(betas, "betas", 1)?;
    let mus = view::<Ix1>(mus, "mus", 1)?;
    if source.shape() != target.shape() {
        return Err(input_error(
            "source",
            format!(
                "has shape {:?}, target {:?} (must be equal)",
                source.shape(),
                target.shape()
            ),
        ));
    }
    let (n, d) = (target.shape()[0], target.shape()[1]);
    let (xs, ss) = (data(&target, "target")?, data(&source, "source")?);
    let (bs, ms) = (data(&betas, "betas")?, data(&mus, "mus")?);
    let opts = greedy::GreedyOptions {
        tol,
        rho_min,
        rho_cap,
        n_grid,
        n_refine,
    };
    let m = py
        .detach(move || greedy::greedy_match(xs, ss, d, bs, ms, &opts))
        .py()?;
    let k = m.rhos.len();
    Ok((
        PyArray1::from_vec(py, m.centers).reshape([k, d])?,
        PyArray1::from_vec(py, m.vectors).reshape([k, d])?,
        PyArray1::from_vec(py, m.rhos),
        PyArray1::from_vec(py, m.curve).reshape([n, d])?,
        PyArray1::from_vec(py, m.max_errors),
        PyArray1::from_vec(py, m.rms_errors),
        m.stopped_early,
    ))
}
