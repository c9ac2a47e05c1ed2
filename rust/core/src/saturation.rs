//! Speed limit (saturation) layer: `f(x) = f_b(x) · min(1, v_max / ‖f_b(x)‖)`.
//!
//! The layer multiplies the base field by the positive scalar `c(x) = min(1, v_max/‖f_b(x)‖)`,
//! so it never changes the direction of `f_b`: for any Lyapunov function `V` of the base,
//! `V̇ = ∇V · f = c(x) ∇V · f_b` keeps its sign and `V` still proves global asymptotic
//! stability (the argument of Ahonen 2018, Theorem 2.21, for speed modulation with `μ > 0`).
//! Where the base is slower than `v_max` the field is the base's, bit for bit.
//!
//! The norm is computed overflow-safely (`‖f‖ = m ‖f/m‖`, `m = maxᵢ |fᵢ|`), so a base velocity
//! whose squared norm overflows is still limited correctly. A base velocity that is itself
//! non-finite is left as it is and reported by [`VectorField::velocity_into`] as an error:
//! its direction is unknown, and guessing it could break the Lyapunov argument.

use crate::error::{CoreError, Result};
use crate::field::VectorField;
use crate::model::{DsModel, ModelSpec};
use serde::{Deserialize, Serialize};

/// Parameters of a speed-limited DS as stored in a model file (type `"speed_limited"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedLimitedSpec {
    pub base: Box<ModelSpec>,
    pub max_speed: f64,
}

/// `f(x) = f_b(x) · min(1, v_max / ‖f_b(x)‖)` over any base model.
#[derive(Debug, Clone)]
pub struct SpeedLimited {
    d: usize,
    base: Box<DsModel>,
    max_speed: f64,
}

/// Overflow-safe `‖f‖` as `(m, r)` with `‖f‖ = m · r`, `m = maxᵢ |fᵢ|`, `r = ‖f/m‖ ∈ [1, √d]`;
/// `None` when an entry is not finite, `(0, 0)` for the zero vector.
#[inline(always)]
fn scaled_norm(f: &[f64]) -> Option<(f64, f64)> {
    let mut m = 0.0f64;
    for &v in f {
        if !v.is_finite() {
            return None;
        }
        m = m.max(v.abs());
    }
    if m == 0.0 {
        return Some((0.0, 0.0));
    }
    let inv = 1.0 / m;
    let mut s = 0.0;
    for &v in f {
        let t = v * inv;
        s += t * t;
    }
    Some((m, s.sqrt()))
}

/// Limit `f` in place to the speed `max_speed`; returns `Some(c)`, the factor applied to `f`
/// (`1` where `‖f‖ ≤ max_speed`), or `None` when `f` is not finite (then `f` is unchanged).
#[inline]
pub fn limit_speed(max_speed: f64, f: &mut [f64]) -> Option<f64> {
    let (m, r) = scaled_norm(f)?;
    // m·r may round to +inf for |f| near f64::MAX; the comparison is then still right.
    if m * r <= max_speed {
        return Some(1.0);
    }
    // f ← v_max · (f/m)/r: every intermediate is bounded, so nothing overflows.
    let inv_m = 1.0 / m;
    for v in f.iter_mut() {
        *v = max_speed * ((*v * inv_m) / r);
    }
    Some((max_speed * inv_m) / r)
}

impl SpeedLimited {
    pub fn from_spec(spec: &SpeedLimitedSpec) -> Result<Self> {
        let base = DsModel::from_spec(&spec.base).map_err(|e| e.within("base"))?;
        SpeedLimited::new(base, spec.max_speed)
    }
    pub fn new(base: DsModel, max_speed: f64) -> Result<Self> {
        // A subnormal limit loses the direction of f in the rescaling (v_max·(f/m)/r rounds to
        // ±5e-324 along whichever axis survives), so the limit must be a normal float.
        if !(max_speed >= f64::MIN_POSITIVE) || !max_speed.is_finite() {
            return Err(CoreError::param(
                "max_speed",
                format!("is {max_speed:e} (must be finite and at least {:e}, the smallest normal float)", f64::MIN_POSITIVE),
            ));
        }
        if let DsModel::Gmr(g) = &base {
            if g.output_dim() != g.dim() {
                return Err(CoreError::param(
                    "base",
                    format!(
                        "is a GMR from R^{} to R^{}, not a vector field",
                        g.dim(),
                        g.output_dim()
                    ),
                ));
            }
        }
        Ok(SpeedLimited {
            d: base.dim(),
            base: Box::new(base),
            max_speed,
        })
    }
    pub fn spec(&self) -> SpeedLimitedSpec {
        SpeedLimitedSpec {
            base: Box::new(self.base.spec()),
            max_speed: self.max_speed,
        }
    }
    pub fn base(&self) -> &DsModel {
        &self.base
    }
    pub fn max_speed(&self) -> f64 {
        self.max_speed
    }
    pub fn goal(&self) -> Option<&[f64]> {
        self.base.goal()
    }
}

impl VectorField for SpeedLimited {
    fn dim(&self) -> usize {
        self.d
    }
    fn scratch_len(&self) -> usize {
        self.base.scratch_len()
    }
    #[inline]
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        self.base.eval(x, out, scratch)?;
        // A non-finite base velocity is left in `out`; velocity_into reports it.
        let _ = limit_speed(self.max_speed, &mut out[..self.d]);
        Ok(())
    }
    fn cost_hint_ns(&self) -> f64 {
        self.base.cost_hint_ns() + 5.0
    }
}

impl DsModel {
    /// Scratch for [`DsModel::jacobian_into`].
    pub fn jacobian_scratch_len(&self) -> usize {
        match self {
            DsModel::Linear(_) => 0,
            DsModel::Gmr(m) => m.mixture().jacobian_scratch_len(),
            DsModel::Seds(m) => m.mixture().jacobian_scratch_len(),
            DsModel::SpeedLimited(m) => {
                2 * m.d + m.base.scratch_len().max(m.base.jacobian_scratch_len())
            }
            _ => 0,
        }
    }

    /// `∂f/∂x` (row-major `d x d`) for the model types that have a closed-form Jacobian:
    /// linear, GMR (with `m = d`), SEDS and a speed limit over one of them. Returns `Ok(false)`
    /// (and leaves `jac` unspecified) for the other types. No checks of `x`.
    ///
    /// Speed limit: `J = J_b` where `‖f_b‖ ≤ v_max`; elsewhere `J = c (I − u uᵀ) J_b` with
    /// `c = v_max/‖f_b‖` and `u = f_b/‖f_b‖` (the one-sided derivative on the sphere
    /// `‖f_b‖ = v_max`, where `f` is not differentiable).
    pub fn jacobian_into(&self, x: &[f64], jac: &mut [f64], scratch: &mut [f64]) -> Result<bool> {
        let d = self.dim();
        match self {
            DsModel::Linear(m) => {
                jac[..d * d].copy_from_slice(m.matrix());
                Ok(true)
            }
            DsModel::Gmr(m) if m.output_dim() == d => {
                m.mixture().jacobian_into(x, jac, scratch);
                Ok(true)
            }
            DsModel::Seds(m) => {
                m.mixture().jacobian_into(x, jac, scratch);
                Ok(true)
            }
            DsModel::SpeedLimited(m) => {
                let (fb, rest) = scratch.split_at_mut(d);
                let (w, rest) = rest.split_at_mut(d);
                if !m.base.jacobian_into(x, jac, rest)? {
                    return Ok(false);
                }
                m.base.eval(x, fb, rest)?;
                let Some(c) = limit_speed(m.max_speed, fb) else {
                    return Err(CoreError::input(
                        "x",
                        "the base velocity overflows at this point (a non-finite result)",
                    ));
                };
                if c < 1.0 {
                    // fb is now v_max u, so u = fb / v_max.
                    let inv = 1.0 / m.max_speed;
                    for v in fb.iter_mut() {
                        *v *= inv;
                    }
                    // w = uᵀ J_b, then J = c (J_b − u w).
                    for j in 0..d {
                        let mut s = 0.0;
                        for i in 0..d {
                            s += fb[i] * jac[i * d + j];
                        }
                        w[j] = s;
                    }
                    for i in 0..d {
                        for j in 0..d {
                            jac[i * d + j] = c * (jac[i * d + j] - fb[i] * w[j]);
                        }
                    }
                }
                Ok(true)
            }
            _ => Ok(false),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::{LinearDs, LinearSpec};

    fn linear(a: f64) -> DsModel {
        DsModel::Linear(
            LinearDs::new(&LinearSpec {
                a: vec![vec![a, 0.0], vec![0.0, a]],
                goal: vec![0.0, 0.0],
            })
            .unwrap(),
        )
    }

    #[test]
    fn limits_only_where_the_base_is_faster() {
        let m = SpeedLimited::new(linear(-1.0), 2.0).unwrap();
        let v = m.velocity(&[0.3, -0.4]).unwrap();
        assert_eq!(v, vec![-0.3, 0.4]);
        let v = m.velocity(&[30.0, -40.0]).unwrap();
        assert!(
            (v[0] + 1.2).abs() < 1e-15 && (v[1] - 1.6).abs() < 1e-15,
            "{v:?}"
        );
    }

    #[test]
    fn the_norm_does_not_overflow() {
        let mut f = [1e200, -1e200, 3e200];
        assert!(limit_speed(1.0, &mut f).unwrap() > 0.0);
        let n = f.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() < 1e-15);
        let mut f = [f64::MAX, f64::MAX];
        limit_speed(3.0, &mut f).unwrap();
        assert!((f[0] - 3.0 / 2f64.sqrt()).abs() < 1e-15);
        let mut f = [f64::INFINITY, 0.0];
        assert!(limit_speed(3.0, &mut f).is_none());
    }

    #[test]
    fn rejects_bad_max_speed() {
        for v in [0.0, -1.0, f64::NAN, f64::INFINITY, 5e-324, 1e-310] {
            assert!(matches!(
                SpeedLimited::new(linear(-1.0), v),
                Err(CoreError::InvalidParameter { .. })
            ));
        }
    }
}
