//! Rollouts of chain models in their latent coordinates (`dsmotion-core` `latent`): the twins of
//! the `integrate` bindings with the same arguments and results, for a diffeomorphic DS under
//! scalar speed layers integrated as `ẏ = −c(x) B y` (one chain inverse per row); any other
//! model, and any row the latent form cannot continue, by the `x`-space kernel. The GIL is
//! released during the integration, rows spread over [`crate::batch_threads`] threads.

use crate::convert::input_error;
use crate::integrate::{core_model, dp_impl, reach_tuple, rk4_impl, DpArgs, LatentScheme, Rk4Args};
use dsmotion_core::latent;
use pyo3::prelude::*;

/// `integrate_rk4_to_goal` in latent form where the model allows it (same signature and
/// results, up to the integrators' truncation errors; see `dsmotion_core::latent`).
/// `scheme="adaptive"` (default): the flow's arrival time by adaptive Dormand–Prince steps, the
/// arrival step ⌈t*/dt⌉; `"rk4"`: RK4 with the step `dt` in the latent coordinates.
#[pyfunction]
#[pyo3(signature = (
    model, starts, goal, tol, dt, n_steps, n_samples=None, centre=None, scale=1.0,
    return_steps=false, scheme="adaptive"
))]
#[allow(clippy::too_many_arguments)]
pub fn integrate_rk4_latent<'py>(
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
    scheme: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let scheme = match scheme {
        "adaptive" => LatentScheme::Adaptive,
        "rk4" => LatentScheme::Rk4,
        other => {
            return Err(input_error(
                "scheme",
                format!("is {other:?} (must be \"adaptive\" or \"rk4\")"),
            ))
        }
    };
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
    reach_tuple(py, rk4_impl(py, &args, Some(scheme), return_steps)?)
}

/// `integrate_dp_arrivals` in latent form where the model allows it (same signature).
#[pyfunction]
#[pyo3(signature = (
    model, starts, goal, tol, horizons, dt, step_tol=1e-4, speed_box=None, centre=None, scale=1.0,
    max_steps=None, return_steps=false
))]
#[allow(clippy::too_many_arguments)]
pub fn integrate_dp_latent<'py>(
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
    crate::integrate::dp_result(py, dp_impl(py, &args, true)?, return_steps)
}

/// The model's tree as the latent integration sees it (e.g.
/// `"speed_limited(speed_modulated(diffeomorphic))"`), or None when the latent bindings
/// integrate it in `x`-space (anything but a diffeomorphic DS under scalar speed layers).
#[pyfunction]
pub fn latent_form(model: &Bound<'_, PyAny>) -> PyResult<Option<String>> {
    let m = core_model(model)?;
    Ok(latent::describe(&m))
}
