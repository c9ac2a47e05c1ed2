//! The diffeomorphic DS `f(x) = −S⁻¹ J_Φ(Φ⁻¹(z)) B Φ⁻¹(z)`, `z = S (x − x*)`
//! (Ahonen 2018, Remark 3.31, Eq. 3.32; Perrin & Schlehüser-Caissier 2016).
//!
//! The base DS is `ẏ = −B y` with `B + Bᵀ ≻ 0`; `V(x) = ½‖Φ⁻¹(S(x − x*))‖²` is a Lyapunov
//! function (`dV/dt = −yᵀ B y`), so the DS is globally asymptotically stable (Theorem 3.30).

use crate::check;
use crate::error::{CoreError, Result};
use crate::field::VectorField;
use crate::translation::{Chain, ChainSpec};
use serde::{Deserialize, Serialize};

/// Parameters of a diffeomorphic DS as stored in a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffeoSpec {
    pub chain: ChainSpec,
    pub goal: Vec<f64>,
    /// `S` (row-major rows); `None` is the identity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scaling: Option<Vec<Vec<f64>>>,
    /// `B` of the base `ẏ = −B y`; `None` is the identity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Clone)]
pub struct DiffeoDs {
    d: usize,
    chain: Chain,
    goal: Vec<f64>,
    scaling: Option<Vec<f64>>,
    scaling_inv: Option<Vec<f64>>,
    base: Option<Vec<f64>>,
}

impl DiffeoDs {
    pub fn new(spec: &DiffeoSpec) -> Result<Self> {
        let d = spec.goal.len();
        if d == 0 {
            return Err(CoreError::param(
                "goal",
                "is empty (dimension must be at least 1)",
            ));
        }
        check::finite("goal", &spec.goal)?;
        if let Some(c) = spec.chain.centers.first() {
            if c.len() != d {
                return Err(CoreError::param(
                    "goal",
                    format!(
                        "has length {d}, but the chain acts on dimension {}",
                        c.len()
                    ),
                ));
            }
        }
        let chain = Chain::new(&spec.chain, d).map_err(|e| e.within("chain"))?;
        let (scaling, scaling_inv) = match &spec.scaling {
            None => (None, None),
            Some(rows) => {
                let s = check::square("scaling", rows, d)?;
                if check::is_identity(d, &s) {
                    (None, None)
                } else {
                    let inv = check::inverse("scaling", d, &s)?;
                    (Some(s), Some(inv))
                }
            }
        };
        let base = match &spec.base {
            None => None,
            Some(rows) => {
                let b = check::square("base", rows, d)?;
                let neg: Vec<f64> = b.iter().map(|v| -v).collect();
                check::negative_definite("base", d, &neg).map_err(|e| {
                    let why = match e {
                        CoreError::InvalidParameter { reason, .. } => reason.replace("A + Aᵀ is not negative definite", "−(B + Bᵀ) is not negative definite"),
                        other => other.to_string(),
                    };
                    CoreError::param("base", format!("B + Bᵀ is not positive definite, so the base DS ẏ = −B y is not stable ({why})"))
                })?;
                if check::is_identity(d, &b) {
                    None
                } else {
                    Some(b)
                }
            }
        };
        check_phi0(&chain)?;
        if let Some(inv) = &scaling_inv {
            check_length(&chain, d, inv)?;
        }
        Ok(DiffeoDs {
            d,
            chain,
            goal: spec.goal.clone(),
            scaling,
            scaling_inv,
            base,
        })
    }

    pub fn spec(&self) -> DiffeoSpec {
        let d = self.d;
        DiffeoSpec {
            chain: self.chain.spec(),
            goal: self.goal.clone(),
            scaling: self.scaling.as_ref().map(|s| check::rows_of(d, d, s)),
            base: self.base.as_ref().map(|b| check::rows_of(d, d, b)),
        }
    }
    pub fn chain(&self) -> &Chain {
        &self.chain
    }
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// `z = S (x − x*)` into `z`.
    #[inline(always)]
    fn to_latent(&self, x: &[f64], z: &mut [f64], tmp: &mut [f64]) {
        match &self.scaling {
            None => {
                for i in 0..self.d {
                    z[i] = x[i] - self.goal[i];
                }
            }
            Some(s) => {
                for i in 0..self.d {
                    tmp[i] = x[i] - self.goal[i];
                }
                check::matvec(self.d, self.d, s, tmp, z);
            }
        }
    }

    /// `z = S (x − x*)`, the chain's input (allocating; for benchmarks and tests).
    #[doc(hidden)]
    pub fn latent_input(&self, x: &[f64]) -> Vec<f64> {
        let (mut z, mut tmp) = (vec![0.0; self.d], vec![0.0; self.d]);
        self.to_latent(x, &mut z, &mut tmp);
        z
    }

    /// `y = Φ⁻¹(S (x − x*))`, the point of the base system. Scratch: `2d`.
    pub fn latent_into(&self, x: &[f64], y: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        let (z, tmp) = scratch.split_at_mut(self.d);
        self.to_latent(x, z, tmp);
        self.chain.inverse_into(z, y)
    }

    /// `V(x) = ½‖Φ⁻¹(S(x − x*))‖²`.
    pub fn lyapunov(&self, x: &[f64], scratch: &mut [f64]) -> Result<f64> {
        let (y, rest) = scratch.split_at_mut(self.d);
        self.latent_into(x, y, rest)?;
        Ok(0.5 * check::dot(y, y))
    }
}

/// The largest own length `ℓ = ‖S⁻¹‖·max(1, max_j(‖p_j‖ + 1/ρ_j))` a diffeomorphic DS may have.
///
/// The field is defined through `y = S(x − x*)`: a tiny `scaling` stretches every latent length
/// by `‖S⁻¹‖`. Past about 1e300 the chain's features lie beyond the float range in task space,
/// every representable `x` maps to within rounding of `y = 0`, and the field is the constant
/// `f(x*) ≠ 0` (the equilibrium offset `S⁻¹Φ(0)`, at rounding level of `ℓ`, is then not
/// representable either). Such a file is rejected.
pub const MAX_MODEL_LENGTH: f64 = 1e300;

fn check_length(chain: &Chain, d: usize, scaling_inv: &[f64]) -> Result<()> {
    let spec = chain.spec();
    let lat = spec
        .centers
        .iter()
        .zip(&spec.rhos)
        .map(|(c, r)| check::safe_norm(c) + 1.0 / r)
        .fold(1.0, f64::max);
    // ‖S⁻¹‖₂ ≤ √d · max|entry|·√d; the max-entry bound is enough to tell "far beyond 1e300".
    let inv_max = scaling_inv.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let length = lat * inv_max * (d as f64);
    if length.is_finite() && length <= MAX_MODEL_LENGTH {
        return Ok(());
    }
    Err(CoreError::param(
        "scaling",
        format!(
            "makes the model's own length ‖S⁻¹‖·L ≈ {length:.3e} exceed {MAX_MODEL_LENGTH:e}: its field could not be resolved in floating point (every representable point would map to within rounding of the goal's latent point)"
        ),
    ))
}

/// `‖Φ(0)‖` allowed relative to the chain's largest `‖v_j‖`.
pub const PHI0_RTOL: f64 = 1e-9;

/// `Err` unless `Φ(0) = 0` (Ahonen 2018, Eq. 3.54) to [`PHI0_RTOL`] of the largest translation:
/// the DS's equilibrium is `x* + S⁻¹Φ(0)`, so a chain that moves the origin puts it off the goal
/// (an inconsistent file, or a chain built without the final correction). The learners end every
/// chain with a translation centred at `Φ_K(0)` with vector `−Φ_K(0)`, which is exact.
fn check_phi0(chain: &Chain) -> Result<()> {
    if chain.is_empty() {
        return Ok(());
    }
    let d = chain.dim();
    let mut phi0 = vec![0.0; d];
    chain.forward_into(&vec![0.0; d], &mut phi0);
    let spec = chain.spec();
    let vmax = spec
        .vectors
        .iter()
        .map(|v| check::safe_norm(v))
        .fold(0.0, f64::max);
    let err = check::safe_norm(&phi0);
    if phi0.iter().all(|v| v.is_finite()) && err <= PHI0_RTOL * vmax {
        return Ok(());
    }
    Err(CoreError::param(
        "chain",
        format!(
            "Φ(0) = {phi0:?} is not 0 (|Φ(0)| = {err:.3e}, more than {PHI0_RTOL:e} of the largest |v| = {vmax:.3e}): the DS's equilibrium would be x* + S⁻¹Φ(0), not the goal (Ahonen 2018, Eq. 3.54); end the chain with a translation centred at Φ(0) with vector −Φ(0)"
        ),
    ))
}

impl VectorField for DiffeoDs {
    fn dim(&self) -> usize {
        self.d
    }
    fn scratch_len(&self) -> usize {
        // `eval`: y, w, the walk's 2d and J (d²); `eval_previous`: y, w, d and the K records
        4 * self.d + (self.d * self.d).max(self.chain.len())
    }
    /// One walk back through the chain ([`Chain::inverse_jacobian_into`]: `y = Φ⁻¹(z)` and
    /// `J_Φ(y)` together), skipping the solves that cannot change the point: bit-identical to
    /// [`DiffeoDs::eval_full`].
    #[inline]
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        self.eval_walk::<true>(x, out, scratch)
    }
}

impl DiffeoDs {
    /// [`VectorField::eval`] solving and applying every translation (the reference the
    /// skipping path is tested against).
    #[doc(hidden)]
    pub fn eval_full(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        self.eval_walk::<false>(x, out, scratch)
    }

    #[inline(always)]
    fn eval_walk<const SPARSE: bool>(
        &self,
        x: &[f64],
        out: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        let d = self.d;
        let (y, rest) = scratch.split_at_mut(d);
        let (w, rest) = rest.split_at_mut(d);
        let (tmp, jac) = rest.split_at_mut(2 * d);
        // y = Φ⁻¹(S(x − x*)) and J = J_Φ(y) (w holds z, tmp the scratch of the walk)
        self.to_latent(x, w, tmp);
        if SPARSE {
            self.chain.inverse_jacobian_into(w, y, jac, tmp)?;
        } else {
            self.chain.inverse_jacobian_into_full(w, y, jac, tmp)?;
        }
        self.base_velocity(y, w);
        // f = S⁻¹ J (−B y)
        let jac = &jac[..d * d];
        match &self.scaling_inv {
            None => check::matvec(d, d, jac, w, out),
            Some(si) => {
                check::matvec(d, d, jac, w, tmp);
                check::matvec(d, d, si, tmp, out);
            }
        }
        Ok(())
    }

    /// `w = −B y`.
    #[inline(always)]
    fn base_velocity(&self, y: &[f64], w: &mut [f64]) {
        match &self.base {
            None => {
                for i in 0..self.d {
                    w[i] = -y[i];
                }
            }
            Some(b) => {
                check::matvec(self.d, self.d, b, y, w);
                for v in w.iter_mut() {
                    *v = -*v;
                }
            }
        }
    }

    /// The evaluation before the single walk (the "before" path of the benchmarks and its
    /// parity tests): the inverse on the previous solver recording every kernel value
    /// ([`Chain::inverse_recording_sparse_previous`]), then a second walk forward applying the
    /// Jacobian to `w = −B y` ([`Chain::jvp_recorded_sparse`]).
    #[doc(hidden)]
    pub fn eval_previous(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        let d = self.d;
        let (y, rest) = scratch.split_at_mut(d);
        let (w, rest) = rest.split_at_mut(d);
        let (tmp, coef) = rest.split_at_mut(d);
        self.to_latent(x, w, tmp);
        self.chain.inverse_recording_sparse_previous(w, y, coef)?;
        self.base_velocity(y, w);
        self.chain.jvp_recorded_sparse(y, w, coef);
        match &self.scaling_inv {
            None => out.copy_from_slice(w),
            Some(si) => check::matvec(d, d, si, w, out),
        }
        Ok(())
    }
}
