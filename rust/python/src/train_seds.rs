//! The SEDS training objective as a compiled kernel (`dsmotion-core` `train_seds`): built once
//! per problem from the training arrays, then `value_and_grad(theta, grad_out)` reads θ in place,
//! writes ∇J into the caller's array and runs with the GIL released.

use crate::convert::{array_data, input_error, param_error, IntoPyResult, Role};
use dsmotion_core::train_seds::{
    self, Objective, RateSpec, SedsObjectiveSpec, BLOCK as SEDS_BLOCK,
};
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// Points × components from which a call runs on [`crate::batch_threads`] threads (the core's
/// persistent pool, `dsmotion_core::pool`), if it also has at least [`PARALLEL_BLOCKS`] blocks
/// of points. A call on the pool costs a few microseconds of CPU time more than one on the
/// calling thread (waking the worker, its spin, waiting for its last block), which the second
/// core's share pays for from about this size (the caller's CPU time and the process's measured
/// side by side, 1 vs 2 threads); LASA's problems (n ≈ 3 200 points and rate points, K = 16:
/// 51 000) are well above it. Calls made while another call is in
/// flight (the further SEDS candidates fitted on two Python threads) run on their own thread
/// whatever this says, and `dsmotion bench` sets its workers to one thread.
const PARALLEL_WORK: usize = 8_000;
/// Blocks of points ([`SEDS_BLOCK`] each) from which a call is split.
const PARALLEL_BLOCKS: usize = 4;

/// The (n, d) data of `obj` (copied), or InvalidParameterError naming `name`.
fn rows(
    obj: &Bound<'_, PyAny>,
    name: &str,
    d: Option<usize>,
) -> PyResult<(usize, usize, Vec<f64>)> {
    let (shape, data) = array_data(obj, name, 2, Role::Parameter)?;
    if let Some(d) = d {
        if shape[1] != d {
            return Err(param_error(
                name,
                format!("has shape {shape:?}, expected (·, {d})"),
            ));
        }
    }
    Ok((shape[0], shape[1], data))
}

/// The (m,) data of an optional 1-D argument.
fn opt_vec(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Option<Vec<f64>>> {
    match obj {
        None => Ok(None),
        Some(o) if o.is_none() => Ok(None),
        Some(o) => Ok(Some(array_data(o, name, 1, Role::Parameter)?.1)),
    }
}

/// SEDS objective J(θ) and ∇J(θ) of one training problem (the compiled twin of
/// `dsmotion.learners.seds.objective.SEDSObjective`; same arguments, same θ layout).
#[pyclass(module = "dsmotion._core", name = "SedsObjectiveKernel")]
pub struct SedsObjectiveKernel {
    inner: train_seds::SedsObjectiveKernel,
    threads: usize,
}

#[pymethods]
impl SedsObjectiveKernel {
    #[new]
    #[pyo3(signature = (x, v, n_components, objective="likelihood", weights=None, eps_a=1e-2, eps_sigma=1e-4, eps_s=1e-4, tau=1e-3, rate_points=None, min_rate=0.0, rate_weight=0.0, far=None, rate_scale=None, threads=None))]
    fn new(
        x: &Bound<'_, PyAny>,
        v: &Bound<'_, PyAny>,
        n_components: usize,
        objective: &str,
        weights: Option<&Bound<'_, PyAny>>,
        eps_a: f64,
        eps_sigma: f64,
        eps_s: f64,
        tau: f64,
        rate_points: Option<&Bound<'_, PyAny>>,
        min_rate: f64,
        rate_weight: f64,
        far: Option<&Bound<'_, PyAny>>,
        rate_scale: Option<&Bound<'_, PyAny>>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let objective = Objective::parse(objective).py()?;
        let (n, d, x) = rows(x, "X", None)?;
        let (nv, _, v) = rows(v, "V", Some(d))?;
        if nv != n {
            return Err(param_error("V", format!("has {nv} rows, X has {n}")));
        }
        let rate = match rate_points {
            Some(p) if !p.is_none() => Some(RateSpec {
                points: rows(p, "rate_points", Some(d))?.2,
                far: opt_vec(far, "far")?,
                scale: opt_vec(rate_scale, "rate_scale")?,
                min_rate,
                rate_weight,
            }),
            _ => None,
        };
        let spec = SedsObjectiveSpec {
            x,
            v,
            dim: d,
            n_components,
            objective,
            weights: opt_vec(weights, "weights")?,
            eps_a,
            eps_sigma,
            eps_s,
            tau,
            rate,
        };
        let inner = train_seds::SedsObjectiveKernel::new(&spec).py()?;
        let points = inner.n_points() + inner.n_rate_points();
        let threads = match threads {
            Some(0) => return Err(param_error("threads", "must be at least 1")),
            Some(t) => t,
            None if points * n_components >= PARALLEL_WORK
                && points >= PARALLEL_BLOCKS * SEDS_BLOCK =>
            {
                crate::batch_threads()
            }
            None => 1,
        };
        Ok(Self { inner, threads })
    }

    /// The length of θ.
    #[getter]
    fn size(&self) -> usize {
        self.inner.size()
    }

    /// The threads a call runs on (the result does not depend on it).
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    /// The normalised point weights (0 where ẋ = 0 for seds_error).
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.weights())
    }

    /// J(θ); ∇J(θ) is written into `grad_out` (a writable float64 array of θ's length).
    fn value_and_grad(
        &mut self,
        py: Python<'_>,
        theta: &Bound<'_, PyAny>,
        grad_out: &Bound<'_, PyAny>,
    ) -> PyResult<f64> {
        let theta = theta
            .cast::<PyArray1<f64>>()
            .map_err(|_| input_error("theta", "must be a 1-D float64 NumPy array"))?;
        let theta = theta
            .try_readonly()
            .map_err(|_| input_error("theta", "is being written by another call"))?;
        let th = theta
            .as_slice()
            .map_err(|_| input_error("theta", "must be contiguous"))?;
        let grad = grad_out
            .cast::<PyArray1<f64>>()
            .map_err(|_| input_error("grad_out", "must be a 1-D float64 NumPy array"))?;
        let mut grad = grad.try_readwrite().map_err(|_| {
            input_error(
                "grad_out",
                "must be writable and not shared with another argument",
            )
        })?;
        if !grad.is_c_contiguous() {
            return Err(input_error("grad_out", "must be contiguous"));
        }
        let g = grad
            .as_slice_mut()
            .map_err(|_| input_error("grad_out", "must be contiguous"))?;
        let threads = self.threads;
        let inner = &mut self.inner;
        py.detach(move || inner.value_and_grad(th, g, threads)).py()
    }
}
