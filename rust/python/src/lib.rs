//! `dsmotion._core`: thin PyO3 bindings of `dsmotion-core`. No numerics live here: every
//! function converts its arguments, calls the core, and maps core errors to the exception classes
//! of `dsmotion.errors`.

mod components;
mod convert;
mod fidelity;
mod integrate;
mod latent;
mod models;
mod tick;
mod train_chain;
mod train_seds;

use pyo3::prelude::*;

/// Threads for large batches: `DSMOTION_NUM_THREADS` if set (≥ 1), else the available cores.
pub(crate) fn batch_threads() -> usize {
    static THREADS: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *THREADS.get_or_init(|| {
        std::env::var("DSMOTION_NUM_THREADS")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .filter(|&n| n >= 1)
            .unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            })
    })
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<models::DynamicalSystem>()?;
    m.add_class::<models::LinearDS>()?;
    m.add_class::<models::GMRModel>()?;
    m.add_class::<models::SEDSModel>()?;
    m.add_class::<models::DiffeomorphicDS>()?;
    m.add_class::<models::LMDSModel>()?;
    m.add_class::<models::SpeedModulatedDS>()?;
    m.add_class::<models::SpeedLimitedDS>()?;
    m.add_class::<models::ControllerKernel>()?;
    m.add_class::<tick::RobotSideKernel>()?;
    m.add_class::<components::LocalTranslation>()?;
    m.add_class::<components::TranslationChain>()?;
    m.add_class::<components::GaussianProcess>()?;
    m.add_class::<train_seds::SedsObjectiveKernel>()?;
    m.add_function(wrap_pyfunction!(models::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(models::load_model_with_metadata, m)?)?;
    m.add_function(wrap_pyfunction!(models::model_from_json, m)?)?;
    m.add_function(wrap_pyfunction!(components::matrix_from_angle, m)?)?;
    m.add_function(wrap_pyfunction!(
        components::matrix_from_compact_axis_angle,
        m
    )?)?;
    m.add_function(wrap_pyfunction!(components::logistic_start, m)?)?;
    m.add_function(wrap_pyfunction!(
        train_chain::chain_cosine_value_and_grad,
        m
    )?)?;
    m.add_function(wrap_pyfunction!(train_chain::chain_origin_walk, m)?)?;
    m.add_function(wrap_pyfunction!(train_chain::chain_origin_adjoint, m)?)?;
    m.add_function(wrap_pyfunction!(train_chain::chain_latent_points, m)?)?;
    m.add_function(wrap_pyfunction!(train_chain::chain_greedy_match, m)?)?;
    m.add_function(wrap_pyfunction!(integrate::integrate_rk4_to_goal, m)?)?;
    m.add_function(wrap_pyfunction!(integrate::integrate_dp_arrivals, m)?)?;
    m.add_function(wrap_pyfunction!(latent::integrate_rk4_latent, m)?)?;
    m.add_function(wrap_pyfunction!(latent::integrate_dp_latent, m)?)?;
    m.add_function(wrap_pyfunction!(latent::latent_form, m)?)?;
    m.add_function(wrap_pyfunction!(fidelity::fidelity_path_distances, m)?)?;
    m.add_function(wrap_pyfunction!(fidelity::fidelity_paths, m)?)?;
    m.add_function(wrap_pyfunction!(fidelity::fidelity_latent_paths, m)?)?;
    m.add("INVERTIBILITY_BOUND", dsmotion_core::INVERTIBILITY_BOUND)?;
    m.add("REACH_STEP_TOL", dsmotion_core::latent::REACH_STEP_TOL)?;
    m.add("SCHEMA_VERSION", dsmotion_core::SCHEMA_VERSION)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
