//! Batch integration to the goal (`dsmotion-core` `integrate`): the learners' RK4 convergence
//! checks and the acceptance check's Dormand–Prince arrivals, over a model's `DynamicalSystem`,
//! optionally in the coordinates `z = (x − centre)/scale`. Array arguments are copied once into
//! float64 row-major buffers ([`crate::convert::array_data`], small beside the integration); the
//! integration runs with the GIL released, on [`crate::batch_threads`] threads for large batches.

use crate::convert::{array_data, count, input_error, IntoPyResult, Role};
use crate::models::DynamicalSystem;
use dsmotion_core::integrate::{self, DpOptions, Step};
use dsmotion_core::latent;
use dsmotion_core::{DsModel, VectorField};
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::sync::Arc;

/// The data (row-major, converted to float64 once) of an array argument of shape `shape` (`None`:
/// any length on that axis), or InvalidInputError naming it.
pub(crate) fn array(
    obj: &Bound<'_, PyAny>,
    name: &str,
    shape: &[Option<usize>],
) -> PyResult<Vec<f64>> {
    let (got, data) = array_data(obj, name, shape.len(), Role::Input)?;
    if got
        .iter()
        .zip(shape)
        .any(|(g, w)| w.is_some_and(|w| w != *g))
    {
        let want: Vec<String> = shape
            .iter()
            .map(|w| w.map_or("n".into(), |w| w.to_string()))
            .collect();
        return Err(input_error(
            name,
            format!("has shape {got:?}, expected ({})", want.join(", ")),
        ));
    }
    Ok(data)
}

/// The core model of a `DynamicalSystem` argument (shared, not copied).
pub(crate) fn core_model(obj: &Bound<'_, PyAny>) -> PyResult<Arc<DsModel>> {
    let ds = obj.cast::<DynamicalSystem>().map_err(|_| {
        input_error(
            "model",
            "must be a dsmotion model (a DynamicalSystem) evaluated by the core",
        )
    })?;
    Ok(ds.get().model.clone())
}

/// `(reached (n,), samples (n_failed, n_samples, d))`, and the arrival steps (n,) (−1: not
/// arrived) when asked for.
pub(crate) type ReachOut<'py> = (
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyAny>,
    Option<Bound<'py, PyArray1<i64>>>,
);

/// The arguments of the RK4 bindings, converted.
pub(crate) struct Rk4Args<'py> {
    pub model: Bound<'py, PyAny>,
    pub starts: Bound<'py, PyAny>,
    pub goal: Bound<'py, PyAny>,
    pub tol: f64,
    pub dt: Bound<'py, PyAny>,
    pub n_steps: Bound<'py, PyAny>,
    pub n_samples: Option<Bound<'py, PyAny>>,
    pub centre: Option<Bound<'py, PyAny>>,
    pub scale: f64,
}

/// Classical RK4 from every row of `starts` (n, d) towards `goal`, `n_steps` steps of `dt` (a
/// float, or one per row, shape (n,)), rows frozen within `tol` of `goal` (`n_samples`: 8 when
/// None); optionally in `z = (x − centre)/scale`. Returns `(reached (n,), samples (n_failed, n_samples, d))`, the
/// failed rows' positions at the `n_samples` evenly spaced step indices (the last is the end),
/// and with `return_steps` a third array, each row's arrival step (0: it started within `tol`,
/// −1: it did not arrive).
#[pyfunction]
#[pyo3(signature = (
    model, starts, goal, tol, dt, n_steps, n_samples=None, centre=None, scale=1.0,
    return_steps=false
))]
#[allow(clippy::too_many_arguments)]
pub fn integrate_rk4_to_goal<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    starts: &Bound<'py, PyAny>,
    goal: &Bound<'py, PyAny>,
    tol: f64,
    dt: &Bound<'py, PyAny>,
    n_steps: &Bound<'py, PyAny>,
    n_samples: Option<&Bound<'py, PyAny>>,
    centre: Option<&Bound<'py, PyAny>>,
    scale: f64,
    return_steps: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let args = Rk4Args {
        model: model.clone(),
        starts: starts.clone(),
        goal: goal.clone(),
        tol,
        dt: dt.clone(),
        n_steps: n_steps.clone(),
        n_samples: n_samples.cloned(),
        centre: centre.cloned(),
        scale,
    };
    reach_tuple(py, rk4_impl(py, &args, None, return_steps)?)
}

/// The binding's return value: a pair, or a triple with the steps.
pub(crate) fn reach_tuple<'py>(py: Python<'py>, out: ReachOut<'py>) -> PyResult<Bound<'py, PyAny>> {
    use pyo3::IntoPyObjectExt;
    match out.2 {
        None => (out.0, out.1).into_bound_py_any(py),
        Some(s) => (out.0, out.1, s).into_bound_py_any(py),
    }
}

/// The latent schemes of [`rk4_impl`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LatentScheme {
    /// `dsmotion_core::latent::rk4_reach`: fixed-step RK4 in the latent coordinates.
    Rk4,
    /// `dsmotion_core::latent::reach_adaptive`: the flow's arrival, adaptive steps.
    Adaptive,
}

/// [`integrate_rk4_to_goal`], by the `x`-space kernel (`latent` None) or by a latent one
/// (`dsmotion_core::latent`, which itself keeps the `x`-space kernel for models that are not
/// chains under scalar speed layers).
pub(crate) fn rk4_impl<'py>(
    py: Python<'py>,
    a: &Rk4Args<'py>,
    latent: Option<LatentScheme>,
    return_steps: bool,
) -> PyResult<ReachOut<'py>> {
    let n_steps = count(&a.n_steps, "n_steps", Role::Input)?;
    let n_samples = a
        .n_samples
        .as_ref()
        .map_or(Ok(8), |v| count(v, "n_samples", Role::Input))?;
    let m = core_model(&a.model)?;
    let d = m.dim();
    let x0s = array(&a.starts, "starts", &[None, Some(d)])?;
    let n = x0s.len() / d;
    let gs = array(&a.goal, "goal", &[Some(d)])?;
    let cs = a
        .centre
        .as_ref()
        .map(|c| array(c, "centre", &[Some(d)]))
        .transpose()?;
    let dt = &a.dt;
    let per_row = dt
        .cast::<numpy::PyUntypedArray>()
        .is_ok_and(|a| a.ndim() == 1);
    let (h_all, hs) = if per_row {
        (0.0, Some(array(dt, "dt", &[Some(n)])?))
    } else {
        let h: f64 = dt
            .extract()
            .map_err(|_| input_error("dt", "must be a float or an array of shape (n,)"))?;
        (h, None)
    };
    let threads = crate::batch_threads();
    let (tol, scale) = (a.tol, a.scale);
    let out = py
        .detach(move || {
            let step = hs.as_deref().map_or(Step::All(h_all), Step::PerRow);
            integrate::check_scale(scale)?;
            let frame = cs.as_deref().map(|c| (c, scale));
            if let Some(scheme) = latent {
                let run = match scheme {
                    LatentScheme::Rk4 => latent::rk4_reach,
                    LatentScheme::Adaptive => latent::reach_adaptive,
                };
                return run(&m, frame, &x0s, &gs, tol, step, n_steps, n_samples, threads);
            }
            integrate::in_frame(&*m, frame, |f| {
                integrate::rk4_reach(f, &x0s, &gs, tol, step, n_steps, n_samples, threads)
            })
        })
        .py()?;
    let failed = out.reached.iter().filter(|r| !**r).count();
    let samples = PyArray1::from_vec(py, out.samples).reshape([failed, n_samples, d])?;
    let steps = return_steps.then(|| {
        let s: Vec<i64> = out
            .arrival_steps
            .iter()
            .map(|s| s.map_or(-1, |k| k as i64))
            .collect();
        PyArray1::from_vec(py, s)
    });
    Ok((
        PyArray1::from_vec(py, out.reached),
        samples.into_any(),
        steps,
    ))
}

/// `(times, final distances, max speed, where, evaluations)`, and the attempts per row and the
/// rows that ran out of them (returned with `return_steps`).
pub(crate) type DpOutSteps<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    f64,
    Option<Bound<'py, PyArray1<f64>>>,
    usize,
    Option<(
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyAny>,
    )>,
);

/// The arguments of the Dormand–Prince bindings.
pub(crate) struct DpArgs<'py> {
    pub model: Bound<'py, PyAny>,
    pub starts: Bound<'py, PyAny>,
    pub goal: Bound<'py, PyAny>,
    pub tol: f64,
    pub horizons: Bound<'py, PyAny>,
    pub dt: f64,
    pub step_tol: f64,
    pub speed_box: Option<(Bound<'py, PyAny>, Bound<'py, PyAny>)>,
    pub centre: Option<Bound<'py, PyAny>>,
    pub scale: f64,
    pub max_steps: Option<Bound<'py, PyAny>>,
}

/// `max_steps` of the Dormand–Prince bindings: None, or an integer ≥ 1 (InvalidInputError
/// naming it otherwise).
fn max_steps_arg(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<usize>> {
    let Some(o) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let m = count(o, "max_steps", crate::convert::Role::Input)?;
    if m == 0 {
        return Err(input_error(
            "max_steps",
            "is 0; expected an integer >= 1 (or None)",
        ));
    }
    Ok(Some(m))
}

/// The Python value of a Dormand–Prince binding: the first five of [`DpOutSteps`], and `(steps, exhausted)` appended
/// when `return_steps`.
pub(crate) fn dp_result<'py>(
    py: Python<'py>,
    out: DpOutSteps<'py>,
    return_steps: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let (t, f, v, at, n, st) = out;
    match st.filter(|_| return_steps) {
        Some((s, e, p)) => (t, f, v, at, n, s, e, p)
            .into_pyobject(py)
            .map(|o| o.into_any()),
        None => (t, f, v, at, n).into_pyobject(py).map(|o| o.into_any()),
    }
}

/// Dormand–Prince 5(4) with a step per row from every row of `starts` (n, d), each up to its
/// `horizons` (n,), until within `tol` of `goal` (the acceptance check's integration, see
/// `dsmotion.learners._convergence.arrivals`); optionally in `z = (x − centre)/scale`. Returns
/// `(times (n,) NaN where not arrived, final distances (n,), max speed in speed_box, where
/// (or None), evaluations)`. `max_steps`: most attempts (accepted and rejected steps) per row
/// (None: only the kernel's own limit); a row that uses them all stops there. `return_steps`:
/// three more arrays, the attempts of each row (int64), the rows that ran out of them (bool)
/// and where each row ended ((n, d), in the frame).
#[pyfunction]
#[pyo3(signature = (
    model, starts, goal, tol, horizons, dt, step_tol=1e-4, speed_box=None, centre=None, scale=1.0,
    max_steps=None, return_steps=false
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
    max_steps: Option<&Bound<'py, PyAny>>,
    return_steps: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let args = DpArgs {
        model: model.clone(),
        starts: starts.clone(),
        goal: goal.clone(),
        tol,
        horizons: horizons.clone(),
        dt,
        step_tol,
        speed_box,
        centre: centre.cloned(),
        scale,
        max_steps: max_steps.cloned(),
    };
    dp_result(py, dp_impl(py, &args, false)?, return_steps)
}

/// [`integrate_dp_arrivals`], by the `x`-space kernel or (`use_latent`) the latent one.
pub(crate) fn dp_impl<'py>(
    py: Python<'py>,
    a: &DpArgs<'py>,
    use_latent: bool,
) -> PyResult<DpOutSteps<'py>> {
    let m = core_model(&a.model)?;
    let max_steps = max_steps_arg(a.max_steps.as_ref())?;
    let d = m.dim();
    let x0s = array(&a.starts, "starts", &[None, Some(d)])?;
    let n = x0s.len() / d;
    let gs = array(&a.goal, "goal", &[Some(d)])?;
    let hzs = array(&a.horizons, "horizons", &[Some(n)])?;
    let cs = a
        .centre
        .as_ref()
        .map(|c| array(c, "centre", &[Some(d)]))
        .transpose()?;
    let sb = match &a.speed_box {
        None => None,
        Some((lo, hi)) => Some((
            array(lo, "speed_box[0]", &[Some(d)])?,
            array(hi, "speed_box[1]", &[Some(d)])?,
        )),
    };
    let opts = DpOptions {
        tol: a.tol,
        dt: a.dt,
        step_tol: a.step_tol,
        speed_box: sb.as_ref().map(|(lo, hi)| (&lo[..], &hi[..])),
        threads: crate::batch_threads(),
        max_steps,
    };
    let scale = a.scale;
    let out = py
        .detach(move || {
            integrate::check_scale(scale)?;
            let frame = cs.as_deref().map(|c| (c, scale));
            if use_latent {
                return latent::dp_arrivals(&m, frame, &x0s, &gs, &hzs, &opts);
            }
            integrate::in_frame(&*m, frame, |f| {
                integrate::dp_arrivals(f, &x0s, &gs, &hzs, &opts)
            })
        })
        .py()?;
    Ok((
        PyArray1::from_vec(py, out.times),
        PyArray1::from_vec(py, out.final_distances),
        out.max_speed,
        out.max_at.map(|a| PyArray1::from_vec(py, a)),
        out.evaluations,
        Some((
            PyArray1::from_vec(py, out.steps.iter().map(|&s| s as i64).collect()),
            PyArray1::from_vec(py, out.exhausted),
            PyArray1::from_vec(py, out.ends).reshape([n, d])?.into_any(),
        )),
    ))
}
