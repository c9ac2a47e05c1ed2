//! The PC-side controller step of the 1 kHz loop on fixed-size arrays, in one call: the DS
//! velocity, its soft start and speed cap, the orientation hold, and damped least-squares
//! differential IK with the joint-limit and posture terms in the null space (Ahonen 2018,
//! Ch. 4; DLS after Nakamura & Hanafusa 1986 and Wampler 1986):
//!
//! `z = k_l clip(q, lo, hi) + k_p q_rest − (k_p + k_l) q`,
//! `q̇ = z + Jᵀ (J Jᵀ + λ² I)⁻¹ (e − J z)`, `e = [s v; k_o log(R_d Rᵀ)]`,
//!
//! then `q̇` is scaled down uniformly if a joint exceeds its velocity limit. The Python twin is
//! `dsmotion.robot.kinematics.DifferentialIK.solver` with `robot.loop.controller`'s command step;
//! the two agree to rounding (NumPy's BLAS and Eigen's LLT sum in another order). Allocation-free.

use crate::error::{CoreError, Result};
use crate::field::VectorField;

/// Joints of the arm.
pub const NJ: usize = 7;

/// Constants of the damped least-squares IK (precomputed once).
#[derive(Debug, Clone)]
pub struct DlsIk {
    lo: [f64; NJ],
    hi: [f64; NJ],
    kl: f64,
    k_q: f64,
    lam2: f64,
    inv_vmax: [f64; NJ],
    vmin2: f64,
}

/// What a controller step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    /// Command and IK computed.
    Done,
    /// The DS velocity is non-finite or faster than `max_model_speed`: its raw value is in
    /// `v`, nothing else was computed (the caller stops the arm).
    BadVelocity,
}

fn finite7(name: &str, v: &[f64; NJ]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(CoreError::param(
            name,
            format!("entry {i} is {} (must be finite)", v[i]),
        )),
    }
}

impl DlsIk {
    /// `lo`/`hi`: the joint range the limit term keeps to; `kl`: its gain; `k_q = k_p + k_l`;
    /// `damping2 = λ²`; `inv_vmax`: reciprocal joint velocity limits; `vmin2`: the smallest
    /// limit squared (below it no joint can exceed its limit).
    pub fn new(
        lo: [f64; NJ],
        hi: [f64; NJ],
        kl: f64,
        k_q: f64,
        damping2: f64,
        inv_vmax: [f64; NJ],
        vmin2: f64,
    ) -> Result<Self> {
        finite7("lo", &lo)?;
        finite7("hi", &hi)?;
        finite7("inv_vmax", &inv_vmax)?;
        if let Some(i) = (0..NJ).find(|&i| !(lo[i] <= hi[i])) {
            return Err(CoreError::param(
                "lo",
                format!("entry {i} is above hi[{i}]"),
            ));
        }
        if inv_vmax.iter().any(|v| !(*v > 0.0)) {
            return Err(CoreError::param("inv_vmax", "must be positive"));
        }
        for (name, v) in [("kl", kl), ("k_q", k_q), ("vmin2", vmin2)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CoreError::param(
                    name,
                    format!("is {v} (need a finite number >= 0)"),
                ));
            }
        }
        if !(damping2.is_finite() && damping2 > 0.0) {
            return Err(CoreError::param(
                "damping2",
                format!("is {damping2} (need a positive finite λ², so J Jᵀ + λ² I is definite)"),
            ));
        }
        Ok(DlsIk {
            lo,
            hi,
            kl,
            k_q,
            lam2: damping2,
            inv_vmax,
            vmin2,
        })
    }

    /// `out = q̇` for the task velocity `task` at `q` with the TCP Jacobian `jac` (row-major
    /// 6 × 7) and the posture term `kp_rest = k_p q_rest`.
    pub fn solve(
        &self,
        jac: &[f64; 6 * NJ],
        q: &[f64; NJ],
        kp_rest: &[f64; NJ],
        task: &[f64; 6],
        out: &mut [f64; NJ],
    ) {
        let mut z = [0.0; NJ];
        for i in 0..NJ {
            // NumPy's clip: NaN passes through
            let c = if q[i] < self.lo[i] {
                self.lo[i]
            } else if q[i] > self.hi[i] {
                self.hi[i]
            } else {
                q[i]
            };
            z[i] = c * self.kl + kp_rest[i] - q[i] * self.k_q;
        }
        // r = e − J z; A = J Jᵀ + λ² I (lower triangle)
        let mut r = [0.0; 6];
        for a in 0..6 {
            let row = &jac[a * NJ..(a + 1) * NJ];
            let mut s = 0.0;
            for i in 0..NJ {
                s += row[i] * z[i];
            }
            r[a] = task[a] - s;
        }
        let mut l = [[0.0; 6]; 6];
        for a in 0..6 {
            for b in 0..=a {
                let mut s = 0.0;
                for i in 0..NJ {
                    s += jac[a * NJ + i] * jac[b * NJ + i];
                }
                l[a][b] = if a == b { s + self.lam2 } else { s };
            }
        }
        // Cholesky in place (A is definite: λ² > 0), then y = A⁻¹ r by two triangular solves
        for a in 0..6 {
            for b in 0..=a {
                let mut s = l[a][b];
                for c in 0..b {
                    s -= l[a][c] * l[b][c];
                }
                l[a][b] = if a == b {
                    s.max(f64::MIN_POSITIVE).sqrt()
                } else {
                    s / l[b][b]
                };
            }
        }
        let mut y = [0.0; 6];
        for a in 0..6 {
            let mut s = r[a];
            for c in 0..a {
                s -= l[a][c] * y[c];
            }
            y[a] = s / l[a][a];
        }
        for a in (0..6).rev() {
            let mut s = y[a];
            for c in a + 1..6 {
                s -= l[c][a] * y[c];
            }
            y[a] = s / l[a][a];
        }
        // q̇ = z + Jᵀ y, scaled down uniformly past a joint velocity limit
        let mut n2 = 0.0;
        for i in 0..NJ {
            let mut s = 0.0;
            for a in 0..6 {
                s += y[a] * jac[a * NJ + i];
            }
            out[i] = s + z[i];
            n2 += out[i] * out[i];
        }
        if n2 > self.vmin2 {
            let ratio = (0..NJ).fold(0.0f64, |m, i| m.max((out[i] * self.inv_vmax[i]).abs()));
            if ratio > 1.0 {
                let inv = 1.0 / ratio;
                for o in out.iter_mut() {
                    *o *= inv;
                }
            }
        }
    }
}

/// The command half of the step: `v = f(x)` (checked), rejected when not finite or above
/// `max_speed2` (squared), scaled by the soft start `s` and capped at `vcap`; `w = k_o oerr`.
#[allow(clippy::too_many_arguments)]
pub fn command<F: VectorField + ?Sized>(
    model: &F,
    scratch: &mut [f64],
    x: &[f64; 3],
    s: f64,
    max_speed2: f64,
    vcap: f64,
    v: &mut [f64; 3],
) -> Result<StepStatus> {
    model.velocity_into(x, v, scratch)?;
    let mut n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    if !(n2 <= max_speed2) {
        return Ok(StepStatus::BadVelocity);
    }
    let mut s = s;
    n2 *= s * s;
    if n2 > vcap * vcap {
        s *= vcap / n2.sqrt();
    }
    if s != 1.0 {
        for c in v.iter_mut() {
            *c *= s;
        }
    }
    Ok(StepStatus::Done)
}
