//! The acceptance check's fidelity measure (`dsmotion-core` `fidelity`): DTW per point between
//! each demonstration's path and the reproduction from its start, both thinned and resampled in
//! arc length. Arrays are copied once into float64 row-major buffers
//! ([`crate::convert::array_data`]); the work runs with the GIL released.

use crate::convert::{array_data, count, input_error, IntoPyResult, Role};
use crate::integrate::{array, core_model};
use dsmotion_core::fidelity::{self, PathOptions};
use dsmotion_core::integrate;
use dsmotion_core::VectorField;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;

/// `fidelity_paths(model, starts, goal, tol, spans, centre=None, scale=1.0, step_tol=1e-4,
/// max_steps=3200, min_points=64)`: the model's Dormand–Prince path from every start (in the
/// frame `z = (x − centre)/scale` when `centre` is given), up to its span or within `tol` of
/// `goal`; returns `(points (m, d), offsets)`, row `i` in `points[offsets[i]:offsets[i + 1]]`
/// (a row whose velocity is not finite ends with a NaN point).
#[pyfunction]
#[pyo3(signature = (
    model, starts, goal, tol, spans, centre=None, scale=1.0, step_tol=1e-4, max_steps=3200,
    min_points=64
))]
#[allow(clippy::too_many_arguments)]
pub fn fidelity_paths<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    starts: &Bound<'py, PyAny>,
    goal: &Bound<'py, PyAny>,
    tol: f64,
    spans: &Bound<'py, PyAny>,
    centre: Option<&Bound<'py, PyAny>>,
    scale: f64,
    step_tol: f64,
    max_steps: usize,
    min_points: usize,
) -> PyResult<(Bound<'py, PyAny>, Vec<usize>)> {
    let m = core_model(model)?;
    let d = m.dim();
    let x0s = array(starts, "starts", &[None, Some(d)])?;
    let n = x0s.len() / d;
    let gs = array(goal, "goal", &[Some(d)])?;
    let hs = array(spans, "spans", &[Some(n)])?;
    let cs = centre.map(|c| array(c, "centre", &[Some(d)])).transpose()?;
    let opts = PathOptions {
        tol,
        step_tol,
        max_steps,
        min_points,
    };
    let (points, offsets) = py
        .detach(move || {
            integrate::check_scale(scale)?;
            let frame = cs.as_deref().map(|c| (c, scale));
            integrate::in_frame(&*m, frame, |f| fidelity::dp_paths(f, &x0s, &gs, &hs, &opts))
        })
        .py()?;
    let rows = points.len() / d;
    let arr = PyArray1::from_vec(py, points).reshape([rows, d])?;
    Ok((arr.into_any(), offsets))
}

/// `fidelity_path_distances(demos, offsets, repros, spacing, n_curve)`: `demos` (rows, d) the
/// demonstrations' points one after the other, demonstration `i` in rows
/// `offsets[i]:offsets[i + 1]`; `repros` (len(offsets) − 1, steps, d) one reproduction per
/// demonstration. Returns DTW / `n_curve` per demonstration (NaN where a curve is not finite).
#[pyfunction]
#[pyo3(signature = (demos, offsets, repros, spacing, n_curve))]
pub fn fidelity_path_distances<'py>(
    py: Python<'py>,
    demos: &Bound<'py, PyAny>,
    offsets: &Bound<'py, PyAny>,
    repros: &Bound<'py, PyAny>,
    spacing: f64,
    n_curve: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (dshape, dv) = array_data(demos, "demos", 2, Role::Input)?;
    let (rshape, rv) = array_data(repros, "repros", 3, Role::Input)?;
    let n = count(n_curve, "n_curve", Role::Input)?;
    let offs: Vec<usize> = offsets
        .extract::<Vec<i64>>()
        .map_err(|_| input_error("offsets", "must be a sequence of ints"))?
        .into_iter()
        .map(|v| usize::try_from(v).map_err(|_| input_error("offsets", "has a negative entry")))
        .collect::<PyResult<_>>()?;
    let d = dshape[1];
    if rshape[2] != d {
        return Err(input_error(
            "repros",
            format!("has {} columns, the demonstrations {d}", rshape[2]),
        ));
    }
    let steps = rshape[1];
    let out = py
        .detach(move || fidelity::path_distances(&dv, &offs, &rv, steps, d, spacing, n))
        .py()?;
    Ok(PyArray1::from_vec(py, out))
}

/// `fidelity_latent_paths(model, starts, centre, scale, n_latent, chord, rounds)`: the exact
/// paths of a chain model under scalar speed layers from every start (frame
/// `z = (x − centre)/scale`), `(points (m, d), offsets)`; None when the model is not one
/// (`dsmotion_core::fidelity::latent_paths`).
#[pyfunction]
#[pyo3(signature = (model, starts, centre, scale, n_latent, chord, rounds))]
#[allow(clippy::too_many_arguments)]
pub fn fidelity_latent_paths<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    starts: &Bound<'py, PyAny>,
    centre: &Bound<'py, PyAny>,
    scale: f64,
    n_latent: usize,
    chord: f64,
    rounds: usize,
) -> PyResult<Option<(Bound<'py, PyAny>, Vec<usize>)>> {
    let m = core_model(model)?;
    let d = m.dim();
    let z0s = array(starts, "starts", &[None, Some(d)])?;
    let cs = array(centre, "centre", &[Some(d)])?;
    integrate::check_scale(scale).py()?;
    let opts = fidelity::LatentOptions {
        n: n_latent,
        chord,
        rounds,
    };
    let out = py.detach(move || {
        fidelity::scalar_chain(&m)
            .map(|dm| fidelity::latent_paths(dm, &z0s, &cs, scale, &opts))
            .transpose()
    });
    let Some((points, offsets)) = out.py()? else {
        return Ok(None);
    };
    let rows = points.len() / d;
    let arr = PyArray1::from_vec(py, points).reshape([rows, d])?;
    Ok(Some((arr.into_any(), offsets)))
}
