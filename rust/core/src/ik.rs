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

/// Machine epsilon of f64 (Eigen's `NumTraits<double>::epsilon()`).
const EPS: f64 = f64::EPSILON;
/// ε^(1/3): where [`log3`] switches to its expansions (Pinocchio's
/// `TaylorSeriesExpansion<double>::precision<2>()`).
const LOG3_PREC: f64 = 6.055_454_452_393_343e-6;

/// The axis and angle of a rotation near π from row/column `i0` of `r` (Pinocchio's
/// `internal::compute_theta_axis`, which the singular branch of [`log3`] uses).
fn theta_axis(i0: usize, val: f64, r: &[[f64; 3]; 3]) -> (f64, [f64; 3]) {
    let (i1, i2) = ((i0 + 1) % 3, (i0 + 2) % 3);
    let sign = if r[i2][i1] >= r[i1][i2] { 1.0 } else { -1.0 };
    let s = (val + EPS + EPS * EPS).sqrt() * sign;
    let mut axis = [0.0; 3];
    axis[i0] = s / 2.0;
    axis[i1] = 1.0 / (2.0 * s) * (r[i1][i0] + r[i0][i1]);
    axis[i2] = 1.0 / (2.0 * s) * (r[i2][i0] + r[i0][i2]);
    let w = 1.0 / (2.0 * s) * (r[i2][i1] - r[i1][i2]);
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    (2.0 * n.atan2(w), axis.map(|a| a / n))
}

/// The rotation vector log(R) of a rotation matrix (row-major), as Pinocchio's `log3`
/// (pinocchio/src/spatial/log.hxx): the matrix is renormalised, θ from the trace (with the
/// expansions near 0 and π), `θ/sin θ · skew⁻¹(R)` away from π, the axis from the largest
/// diagonal entry near it. The two agree to rounding.
pub fn log3(rm: &[[f64; 3]; 3]) -> [f64; 3] {
    let col = |j: usize| [rm[0][j], rm[1][j], rm[2][j]];
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let (c0, c1) = (col(0), col(1));
    let (n0, n1) = (norm(c0), norm(c1));
    let c0 = c0.map(|v| v / n0);
    let c1 = c1.map(|v| v / n1);
    let c2 = cross(c0, c1);
    let c0 = cross(c1, c2);
    let r = [
        [c0[0], c1[0], c2[0]],
        [c0[1], c1[1], c2[1]],
        [c0[2], c1[2], c2[2]],
    ];
    let tr = r[0][0] + r[1][1] + r[2][2];
    let cos = (tr - 1.0) / 2.0;
    let prec = LOG3_PREC;
    if cos < -1.0 + prec {
        let val = [0, 1, 2].map(|i| 2.0 * r[i][i] - tr + 1.0);
        let i = if val[0] >= val[1] {
            if val[0] >= val[2] {
                0
            } else {
                2
            }
        } else if val[1] >= val[2] {
            1
        } else {
            2
        };
        let (theta, axis) = theta_axis(i, val[i], &r);
        return axis.map(|a| theta * a);
    }
    let acos_expansion = (2.0 * (1.0 - cos) + EPS * EPS).sqrt();
    let theta = if tr <= 3.0 - prec {
        cos.acos()
    } else {
        acos_expansion
    };
    let anti = [
        0.5 * (r[2][1] - r[1][2]),
        0.5 * (r[0][2] - r[2][0]),
        0.5 * (r[1][0] - r[0][1]),
    ];
    let n2 = anti[0] * anti[0] + anti[1] * anti[1] + anti[2] * anti[2];
    let t = if theta >= prec {
        theta / theta.sin()
    } else {
        1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0
    };
    anti.map(|a| t * a)
}

/// The orientation error log(R_d Rᵀ) (both row-major 3 × 3): the angular velocity that turns R
/// into R_d in one second, the orientation hold's task (the Python loop's
/// `pinocchio.log3(R_d @ R.T)`).
pub fn orientation_error(r_des: &[[f64; 3]; 3], r: &[[f64; 3]; 3]) -> [f64; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = r_des[i][0] * r[j][0] + r_des[i][1] * r[j][1] + r_des[i][2] * r[j][2];
        }
    }
    log3(&m)
}

#[cfg(test)]
mod log3_tests {
    use super::*;

    fn rot(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        let [x, y, z] = axis.map(|a| a / n);
        let (s, c) = angle.sin_cos();
        let t = 1.0 - c;
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    }

    #[test]
    fn log3_inverts_the_rotation_at_every_angle() {
        for (k, angle) in [
            0.0,
            1e-9,
            1e-5,
            1e-3,
            0.5,
            2.0,
            3.1,
            std::f64::consts::PI - 1e-7,
        ]
        .into_iter()
        .enumerate()
        {
            let axis = [0.3 + k as f64, -0.5, 0.8];
            let n = (axis[0] * axis[0] + 0.25 + 0.64f64).sqrt();
            let w = log3(&rot(axis, angle));
            for i in 0..3 {
                assert!((w[i] - axis[i] / n * angle).abs() < 1e-7, "{angle}: {w:?}");
            }
        }
        assert_eq!(LOG3_PREC, EPS.powf(1.0 / 3.0));
        let e = orientation_error(&rot([0.0, 0.0, 1.0], 0.2), &rot([0.0, 0.0, 1.0], 0.1));
        assert!((e[2] - 0.1).abs() < 1e-15 && e[0].abs() < 1e-15);
    }
}
