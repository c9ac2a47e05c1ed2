//! `dsmotion-core`: real-time evaluators of stable dynamical systems learned from demonstrations.
//!
//! Pure Rust, no Python. Every evaluator is validated and precomputed once at construction, is
//! immutable afterwards, and has an allocation-free single-point path ([`VectorField::eval`] with
//! a caller-owned scratch buffer, see [`Workspace`]) and a batch path over row-major `(n, d)`
//! arrays. The mathematics is fixed in `docs/math.md`.
//!
//! | module | what |
//! |---|---|
//! | [`gmm`] | GMR posterior mean, SEDS, their Jacobian |
//! | [`translation`] | local translations, chains, safeguarded Newton inverse |
//! | [`diffeo`] | the diffeomorphic DS |
//! | [`gp`] | compact GP predictor |
//! | [`rotation`] | 2-D rotation, Rodrigues' formula |
//! | [`lmds`] | locally modulated DS |
//! | [`modulation`] | speed modulation, logistic start |
//! | [`saturation`] | the speed limit `f_b · min(1, v_max/‖f_b‖)` |
//! | [`model`] | composite models and the JSON model file |
//! | [`latent`] | rollouts of chain models in their latent coordinates |
//! | [`pool`] | the persistent worker threads of the batch kernels |

pub mod check;
pub mod diffeo;
pub mod error;
pub mod fidelity;
pub mod field;
pub mod gmm;
pub mod gp;
pub mod ik;
pub mod integrate;
pub mod latent;
pub mod linear;
pub mod lmds;
pub mod model;
pub mod modulation;
pub mod pool;
pub mod rollout;
pub mod rotation;
pub mod saturation;
/// Test helpers (random valid specs, a PRNG), only with the `testing` feature: not public API.
#[cfg(feature = "testing")]
pub mod testing;
pub mod tick;
pub mod train_chain;
pub mod train_seds;
pub mod translation;

pub use diffeo::{DiffeoDs, DiffeoSpec};
pub use error::{CoreError, Result};
pub use field::{VectorField, Workspace};
pub use gmm::{Gmr, GmrSpec, Mixture, Seds, SedsSpec};
pub use gp::{Gp, GpSpec};
pub use linear::{LinearDs, LinearSpec};
pub use lmds::{Lmds, LmdsOptions, LmdsSpec, ModulationKind};
pub use model::{DsModel, ModelDocument, ModelSpec, FORMAT_NAME, SCHEMA_VERSION};
pub use modulation::{logistic_start, SpeedModulated, SpeedModulatedSpec, SpeedSource, SpeedSpec};
pub use saturation::{limit_speed, SpeedLimited, SpeedLimitedSpec};
pub use translation::{Chain, ChainSpec, LocalTranslation, TranslationSpec, INVERTIBILITY_BOUND};
