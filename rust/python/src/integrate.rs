//! Batch integration to the goal (`dsmotion-core` `integrate`): the learners' RK4 convergence
//! checks and the acceptance check's Dormand–Prince arrivals, over a model's `DynamicalSystem`,
//! optionally in the coordinates `z = (x − centre)/scale`. Float64 C-contiguous arrays are read
//! in place (others are converted once); the integration runs with the GIL released, on
//! [`crate::batch_threads`] threads for large batches.

use crate::convert::{array_f64, input_error, IntoPyResult, Role};
use crate::models::DynamicalSystem;
use dsmotion_core::integrate::{self, DpOptions, Scaled, Step};
use dsmotion_core::{CoreError, DsModel, Result as CoreResult, VectorField};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::sync::Arc;

/// A float64 array argument: a read-only view, or a C-order copy when it is not contiguous.
struct View<'py> {
    ro: PyReadonlyArrayDyn<'py, f64>,
    copy: Option<Vec<f64>>,
}

impl<'py> View<'py> {
    fn new(obj: &Bound<'py, PyAny>, name: &str, shape: &[Option<usize>]) -> PyResult<Self> {
        let a = array_f64(obj, name, Role::Input)?;
        let ro = a
            .try_readonly()
            .map_err(|_| input_error(name, "is being written by another call"))?;
        let got = ro.shape();
        let fits = got.len() == shape.len()
            && got
                .iter()
                .zip(shape)
                .all(|(g, w)| w.is_none_or(|w| w == *g));
        if !fits {
            let want: Vec<String> = shape
                .iter()
                .map(|w| w.map_or("n".into(), |w| w.to_string()))
                .collect();
            return Err(input_error(
                name,
                format!("has shape {got:?}, expected ({})", want.join(", ")),
            ));
        }
        let copy = if ro.is_c_contiguous() {
            None
        } else {
            Some(ro.as_array().iter().cloned().collect())
        };
        Ok(View { ro, copy })
    }
    fn slice(&self) -> &[f64] {
        match &self.copy {
            Some(c) => c,
            None => self.ro.as_slice().unwrap_or(&[]),
        }
    }
    fn len(&self, axis: usize) -> usize {
        self.ro.shape()[axis]
    }
}

/// A count argument of at least `min`, or InvalidInputError naming it.
fn count(name: &str, v: i64, min: i64) -> PyResult<usize> {
    if v < min {
        return Err(input_error(
            name,
            format!("is {v} (must be at least {min})"),
        ));
    }
    usize::try_from(v).map_err(|_| input_error(name, format!("is {v} (too large)")))
}

/// The core model of a `DynamicalSystem` argument (shared, not copied).
fn core_model(obj: &Bound<'_, PyAny>) -> PyResult<Arc<DsModel>> {
    let ds = obj.cast::<DynamicalSystem>().map_err(|_| {
        input_error(
            "model",
            "must be a dsmotion model (a DynamicalSystem) evaluated by the core",
        )
    })?;
    Ok(ds.get().model.clone())
}

/// Run `run` on the model itself, or on it seen in `z = (x − centre)/scale`.
fn with_frame<R>(
    model: &DsModel,
    centre: Option<&[f64]>,
    scale: f64,
    run: impl FnOnce(&(dyn VectorFieldSync + '_)) -> CoreResult<R>,
) -> CoreResult<R> {
    match centre {
        None if !(scale.is_finite() && scale > 0.0) => Err(CoreError::input(
            "scale",
            format!("is {scale} (must be finite and positive)"),
        )),
        None => run(model),
        Some(c) => run(&Scaled::new(model, c, scale)?),
    }
}

/// A field the integrator can share between threads.
trait VectorFieldSync: VectorField + Sync {}
impl<T: VectorField + Sync + ?Sized> VectorFieldSync for T {}

type ReachOut<'py> = (Bound<'py, PyArray1<bool>>, Bound<'py, PyAny>);

/// Classical RK4 from every row of `starts` (n, d) towards `goal`, `n_steps` steps of `dt` (a
/// float, or one per row, shape (n,)), rows frozen within `tol` of `goal`; optionally in
/// `z = (x − centre)/scale`. Returns `(reached (n,), samples (n_failed, n_samples, d))`, the
/// failed rows' positions at the `n_samples` evenly spaced step indices (the last is the end).
#[pyfunction]
#[pyo3(signature = (model, starts, goal, tol, dt, n_steps, n_samples=8, centre=None, scale=1.0))]
#[allow(clippy::too_many_arguments)]
pub fn integrate_rk4_to_goal<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    starts: &Bound<'py, PyAny>,
    goal: &Bound<'py, PyAny>,
    tol: f64,
    dt: &Bound<'py, PyAny>,
    n_steps: i64,
    n_samples: i64,
    centre: Option<&Bound<'py, PyAny>>,
    scale: f64,
) -> PyResult<ReachOut<'py>> {
    let n_steps = count("n_steps", n_steps, 0)?;
    let n_samples = count("n_samples", n_samples, 1)?;
    let m = core_model(model)?;
    let d = m.dim();
    let x0 = View::new(starts, "starts", &[None, Some(d)])?;
    let n = x0.len(0);
    let g = View::new(goal, "goal", &[Some(d)])?;
    let c = centre
        .map(|c| View::new(c, "centre", &[Some(d)]))
        .transpose()?;
    let per_row = dt
        .cast::<numpy::PyUntypedArray>()
        .is_ok_and(|a| a.ndim() == 1);
    let (h_all, h_rows) = if per_row {
        (0.0, Some(View::new(dt, "dt", &[Some(n)])?))
    } else {
        let h: f64 = dt
            .extract()
            .map_err(|_| input_error("dt", "must be a float or an array of shape (n,)"))?;
        (h, None)
    };
    let (x0s, gs) = (x0.slice(), g.slice());
    let cs = c.as_ref().map(|c| c.slice());
    let hs = h_rows.as_ref().map(|h| h.slice());
    let threads = crate::batch_threads();
    let out = py
        .detach(move || {
            let step = hs.map_or(Step::All(h_all), Step::PerRow);
            with_frame(&m, cs, scale, |f| {
                integrate::rk4_reach(f, x0s, gs, tol, step, n_steps, n_samples, threads)
            })
        })
        .py()?;
    let failed = out.reached.iter().filter(|r| !**r).count();
    let samples = PyArray1::from_vec(py, out.samples).reshape([failed, n_samples, d])?;
    Ok((PyArray1::from_vec(py, out.reached), samples.into_any()))
}

type DpOut<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    f64,
    Option<Bound<'py, PyArray1<f64>>>,
    usize,
);

/// Dormand–Prince 5(4) with a step per row from every row of `starts` (n, d), each up to its
/// `horizons` (n,), until within `tol` of `goal` (the acceptance check's integration, see
/// `dsmotion.learners._convergence.arrivals`); optionally in `z = (x − centre)/scale`. Returns
/// `(times (n,) NaN where not arrived, final distances (n,), max speed in speed_box, where
/// (or None), evaluations)`.
#[pyfunction]
#[pyo3(signature = (
    model, starts, goal, tol, horizons, dt, step_tol=1e-4, speed_box=None, centre=None, scale=1.0
))]
#[allow(clippy::too_many_arguments)]
pub fn integrate_dp_arrivals<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    starts: &Bound<'py, PyAny>,
    goal: &Bound<'py, PyAny>,
    tol: f64,
    horizons: &Bound<'py, PyAny>,
    dt: f64,
    step_tol: f64,
    speed_box: Option<(Bound<'py, PyAny>, Bound<'py, PyAny>)>,
    centre: Option<&Bound<'py, PyAny>>,
    scale: f64,
) -> PyResult<DpOut<'py>> {
    let m = core_model(model)?;
    let d = m.dim();
    let x0 = View::new(starts, "starts", &[None, Some(d)])?;
    let n = x0.len(0);
    let g = View::new(goal, "goal", &[Some(d)])?;
    let hz = View::new(horizons, "horizons", &[Some(n)])?;
    let c = centre
        .map(|c| View::new(c, "centre", &[Some(d)]))
        .transpose()?;
    let sb = match &speed_box {
        None => None,
        Some((lo, hi)) => Some((
            View::new(lo, "speed_box[0]", &[Some(d)])?,
            View::new(hi, "speed_box[1]", &[Some(d)])?,
        )),
    };
    let (x0s, gs, hzs) = (x0.slice(), g.slice(), hz.slice());
    let cs = c.as_ref().map(|c| c.slice());
    let opts = DpOptions {
        tol,
        dt,
        step_tol,
        speed_box: sb.as_ref().map(|(lo, hi)| (lo.slice(), hi.slice())),
        threads: crate::batch_threads(),
    };
    let out = py
        .detach(move || {
            with_frame(&m, cs, scale, |f| {
                integrate::dp_arrivals(f, x0s, gs, hzs, &opts)
            })
        })
        .py()?;
    Ok((
        PyArray1::from_vec(py, out.times),
        PyArray1::from_vec(py, out.final_distances),
        out.max_speed,
        out.max_at.map(|a| PyArray1::from_vec(py, a)),
        out.evaluations,
    ))
}
