//! Gaussian mixture regression (GMR) and SEDS.
//!
//! `f(x) = Σ_k h_k(x) (A_k (x − c) + b_k)` with responsibilities `h_k` computed by log-sum-exp
//! from precomputed Cholesky factors and log-determinants (Ahonen 2018, Def. 3.10 and
//! Eq. 3.5–3.6; Khansari-Zadeh & Billard, IEEE T-RO 27(5), 2011). For a general GMR `c = 0`; for
//! SEDS `c = x*`, `b_k = 0` and every `A_k + A_kᵀ ≺ 0`, so `V(x) = ½‖x − x*‖²` proves global
//! asymptotic stability (Theorem 3.7).

use crate::check;
use crate::error::{CoreError, Result};
use crate::field::VectorField;
use serde::{Deserialize, Serialize};

const LOG_2PI: f64 = 1.837_877_066_409_345_5;
/// `exp(x) == 0.0` in f64 below this; such components are skipped exactly.
const EXP_UNDERFLOW: f64 = -746.0;
/// Points per block of the structure-of-arrays batch path (portable: SSE2, two per register).
const BLOCK: usize = 16;
/// Points per block of the batch kernel before [`Mixture::mean_batch_block`].
const PREVIOUS_BLOCK: usize = 8;
/// Points per block of its AVX2 path (four per register).
const SIMD_BLOCK: usize = 32;

/// `exp(t)` for `t ∈ [−746, 0]` (the mixture weights `exp(log w_k − max_j log w_j)`), written
/// without branches or calls so that the batch kernel's lane loops vectorise. The single-point
/// path keeps libm's `exp` (faster one at a time), so a batch row of dimension 2 or 3 agrees
/// with the single point to an ulp per weight, not bit for bit (`tests/batch_kernels.rs`
/// bounds the difference at 1e-13 relative; measured ≈ 5e-16).
///
/// Cody–Waite reduction (Cody & Waite, *Software Manual for the Elementary Functions*, 1980;
/// the constants of fdlibm's `e_exp.c`): `t = k ln 2 + r` with `k = round(t / ln 2)` (by the
/// `1.5·2⁵²` shift), `r = (t − k ln2_hi) − k ln2_lo` (`k ln2_hi` exact: `ln2_hi` has 21 trailing
/// zero bits and `|k| ≤ 1077`), `|r| ≤ ½ ln 2 + 2⁻³⁰`; `e^r = 1 + r + r² P(r)` with the Taylor
/// polynomial to degree 13, whose truncation error `|r|¹⁴/14! < 4.2e-18` is below 0.04 ulp of
/// `e^r ≥ 0.7`; the rounding of Horner's scheme adds at most about an ulp (checked against libm
/// over the whole range: at most 1 ulp apart, test `fast_exp_matches_libm`). The scale `2^k` is
/// applied as `2^⌊k/2⌋ · 2^(k − ⌊k/2⌋)`: both factors are normal for `k ≥ −1077`, the first
/// product is exact and the second rounds once, so a subnormal result (`t < −708.4`) is
/// correctly rounded from `(1 + p) 2^k` as well.
#[inline(always)]
pub fn exp_weight(t: f64) -> f64 {
    // below the domain (and NaN) to its low end, one select: the callers discard such lanes
    // (a `clamp` plus a NaN test here kept the lane loops from vectorising)
    let t = if t > -746.0 { t } else { -746.0 };
    let kb = t * std::f64::consts::LOG2_E + EXP_SHIFT;
    let kf = kb - EXP_SHIFT;
    let r = (t - kf * LN2_HI) - kf * LN2_LO;
    let mut p = EXP_TAYLOR[0];
    for c in &EXP_TAYLOR[1..] {
        p = p * r + c;
    }
    times_pow2(p * r * r + r, kb)
}

/// [`exp_weight`] with its reduction's second step and its polynomial in fused multiply-adds
/// (`f64::mul_add`, one rounding each), for the AVX2 + FMA batch kernel, which inlines it into
/// code compiled with FMA. Elsewhere `mul_add` is libm's correctly rounded `fma`, so the same
/// values, slower. Within an ulp of libm's `exp` over `[−746, 0]` as well (tested); the
/// reduction's first step `t − k ln2_hi` is exact either way.
#[inline(always)]
pub fn exp_weight_fma(t: f64) -> f64 {
    let t = if t > -746.0 { t } else { -746.0 };
    let kb = t.mul_add(std::f64::consts::LOG2_E, EXP_SHIFT);
    let kf = kb - EXP_SHIFT;
    let r = (-kf).mul_add(LN2_LO, (-kf).mul_add(LN2_HI, t));
    let mut p = EXP_TAYLOR[0];
    for c in &EXP_TAYLOR[1..] {
        p = p.mul_add(r, *c);
    }
    times_pow2((p * r).mul_add(r, r), kb)
}

/// The reduction's shift `1.5 · 2⁵²`: `t / ln 2 + shift` rounds `t / ln 2` to an integer `k`,
/// held in the low bits.
pub(crate) const EXP_SHIFT: f64 = 6_755_399_441_055_744.0;
pub(crate) const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // 6.93147180369123816490e-1
pub(crate) const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // 1.90821492927058770002e-10
/// `1/13!, 1/12!, …, 1/2!`: `P(r)` of `e^r = 1 + r + r² P(r)`, for Horner's scheme.
pub(crate) const EXP_TAYLOR: [f64; 12] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
];

/// `(1 + p) · 2^k` for the `k` held by `kb = k + EXP_SHIFT` (`k ∈ [−1077, 0]`), in two normal
/// factors `2^⌊k/2⌋ · 2^(k − ⌊k/2⌋)` so that a subnormal result rounds once.
#[inline(always)]
fn times_pow2(p: f64, kb: f64) -> f64 {
    // integer steps with wrapping arithmetic: no overflow-check branches (the release profile
    // checks overflow), so the lane loops vectorise; nothing wraps
    let k = kb.to_bits().wrapping_sub(EXP_SHIFT.to_bits()) as i64;
    let k_hi = k >> 1;
    let k_lo = k.wrapping_sub(k_hi);
    let s_hi = f64::from_bits((k_hi.wrapping_add(1023) as u64) << 52);
    let s_lo = f64::from_bits((k_lo.wrapping_add(1023) as u64) << 52);
    ((1.0 + p) * s_hi) * s_lo
}

/// One component's quadratic forms `q` (a block's lanes) into `row`, updating the lanes' minimum
/// and NaN flags (a select, not `f64::min`, so the lanes vectorise).
#[inline(always)]
fn store_lanes<const B: usize>(
    q: &[f64; B],
    row: &mut [f64],
    qmin: &mut [f64; B],
    nan: &mut [bool; B],
) {
    for lane in 0..B {
        row[lane] = q[lane];
        qmin[lane] = if q[lane] < qmin[lane] {
            q[lane]
        } else {
            qmin[lane]
        };
        nan[lane] |= q[lane].is_nan();
    }
}

/// One component's quadratic forms in `row` replaced by the shifted log-weights
/// `log c − ½ (q − q_min)` of [`Mixture::shifted_log_weights`], updating the lanes' maximum.
#[inline(always)]
fn shift_lanes<const B: usize>(row: &mut [f64], lc: f64, qmin: &[f64; B], max: &mut [f64; B]) {
    for lane in 0..B {
        let v = lc - 0.5 * (row[lane] - qmin[lane]);
        row[lane] = v;
        max[lane] = if v > max[lane] { v } else { max[lane] };
    }
}

/// Parameters of a general GMR model as stored in a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GmrSpec {
    pub priors: Vec<f64>,
    pub means: Vec<Vec<f64>>,
    pub covariances: Vec<Vec<Vec<f64>>>,
    pub slopes: Vec<Vec<Vec<f64>>>,
    pub offsets: Vec<Vec<f64>>,
}

/// Parameters of a SEDS model as stored in a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SedsSpec {
    pub priors: Vec<f64>,
    pub means: Vec<Vec<f64>>,
    pub covariances: Vec<Vec<Vec<f64>>>,
    pub a: Vec<Vec<Vec<f64>>>,
    pub goal: Vec<f64>,
}

/// The mixture shared by GMR and SEDS: input Gaussians plus one affine expert per component.
#[derive(Debug, Clone)]
pub struct Mixture {
    k: usize,
    d: usize,
    m: usize,
    priors_raw: Vec<f64>,
    means: Vec<f64>,
    covariances: Vec<f64>,
    slopes: Vec<f64>,
    offsets: Vec<f64>,
    center: Vec<f64>,
    // precomputed
    chol: Vec<f64>,
    inv_diag: Vec<f64>,
    log_const: Vec<f64>,
}

impl Mixture {
    fn build(
        priors: &[f64],
        means: &[Vec<f64>],
        covariances: &[Vec<Vec<f64>>],
        slopes: &[Vec<Vec<f64>>],
        offsets: Option<&[Vec<f64>]>,
        center: Option<&[f64]>,
        slopes_name: &str,
    ) -> Result<Self> {
        let k = priors.len();
        if k == 0 {
            return Err(CoreError::param(
                "priors",
                "is empty (need at least one component)",
            ));
        }
        check::finite("priors", priors)?;
        if let Some(i) = priors.iter().position(|p| !(*p > 0.0)) {
            return Err(CoreError::param(
                "priors",
                format!("entry {i} is {} (priors must be positive)", priors[i]),
            ));
        }
        check::length("means", means.len(), k, "one mean per prior")?;
        let d = means[0].len();
        if d == 0 {
            return Err(CoreError::param(
                "means",
                "has zero columns (dimension must be at least 1)",
            ));
        }
        let means_flat = check::flatten_rows("means", means, d)?;
        check::length(
            "covariances",
            covariances.len(),
            k,
            "one covariance per prior",
        )?;
        check::length(slopes_name, slopes.len(), k, "one matrix per prior")?;
        let m = slopes[0].len();
        if m == 0 {
            return Err(CoreError::param(
                slopes_name,
                "has zero rows (output dimension must be at least 1)",
            ));
        }
        let mut cov_flat = Vec::with_capacity(k * d * d);
        let mut chol = Vec::with_capacity(k * d * d);
        let mut inv_diag = Vec::with_capacity(k * d);
        let mut log_const = Vec::with_capacity(k);
        let psum: f64 = priors.iter().sum();
        if !psum.is_finite() {
            return Err(CoreError::param("priors", "their sum overflows f64"));
        }
        let mut slopes_flat = Vec::with_capacity(k * m * d);
        for c in 0..k {
            let name = format!("covariances[{c}]");
            let cov = check::square(&name, &covariances[c], d)?;
            let (l, logdet) = check::cholesky(&name, d, &cov)?;
            for i in 0..d {
                inv_diag.push(1.0 / l[i * d + i]);
            }
            let lc = (priors[c] / psum).ln() - 0.5 * (d as f64 * LOG_2PI + logdet);
            if !lc.is_finite() {
                return Err(CoreError::param(format!("priors[{c}]"), format!("the component's log normaliser is {lc} (prior {} of a total {psum:e} underflows)", priors[c])));
            }
            log_const.push(lc);
            cov_flat.extend_from_slice(&cov);
            chol.extend_from_slice(&l);
            let sname = format!("{slopes_name}[{c}]");
            if slopes[c].len() != m {
                return Err(CoreError::param(
                    sname,
                    format!("has {} rows, expected {m}", slopes[c].len()),
                ));
            }
            slopes_flat.extend(check::flatten_rows(&sname, &slopes[c], d)?);
        }
        let offsets_flat = match offsets {
            Some(o) => {
                check::length("offsets", o.len(), k, "one offset per prior")?;
                check::flatten_rows("offsets", o, m)?
            }
            None => vec![0.0; k * m],
        };
        let center = match center {
            Some(c) => {
                check::length("goal", c.len(), d, "the dimension of the means")?;
                check::finite("goal", c)?;
                c.to_vec()
            }
            None => vec![0.0; d],
        };
        Ok(Mixture {
            k,
            d,
            m,
            priors_raw: priors.to_vec(),
            means: means_flat,
            covariances: cov_flat,
            slopes: slopes_flat,
            offsets: offsets_flat,
            center,
            chol,
            inv_diag,
            log_const,
        })
    }

    pub fn n_components(&self) -> usize {
        self.k
    }
    pub fn input_dim(&self) -> usize {
        self.d
    }
    pub fn output_dim(&self) -> usize {
        self.m
    }
    pub fn slopes(&self) -> &[f64] {
        &self.slopes
    }

    /// `max_k max_i (|b_k,i| + Σ_j |A_k,ij| |x_j − c_j|)`, a bound on every expert's output at `x`:
    /// the scale of the rounding in `f(x) = Σ_k h_k y_k` (an ulp in the weights moves `f` by up
    /// to that much times the ulp even where the experts cancel and `f` is small). For tests
    /// comparing evaluation paths whose weights differ by rounding.
    #[doc(hidden)]
    pub fn expert_scale(&self, x: &[f64]) -> f64 {
        let (d, m) = (self.d, self.m);
        let mut s = 0.0f64;
        for c in 0..self.k {
            for i in 0..m {
                let mut y = self.offsets[c * m + i].abs();
                for j in 0..d {
                    y += self.slopes[(c * m + i) * d + j].abs() * (x[j] - self.center[j]).abs();
                }
                s = s.max(y);
            }
        }
        s
    }

    /// Scratch: `K` log-weights + `d` whitened residual + `m` expert output.
    pub fn scratch_len(&self) -> usize {
        self.k + self.d + self.m
    }

    /// Log-weights `log π_k + log N(x | μ_k, Σ_k)` into `logw`; returns their maximum.
    #[inline(always)]
    fn log_weights(&self, x: &[f64], logw: &mut [f64], z: &mut [f64]) -> f64 {
        let d = self.d;
        let mut qmin = f64::INFINITY;
        let mut nan = false;
        for c in 0..self.k {
            let mu = &self.means[c * d..(c + 1) * d];
            let l = &self.chol[c * d * d..(c + 1) * d * d];
            let inv = &self.inv_diag[c * d..(c + 1) * d];
            let mut q = 0.0;
            for i in 0..d {
                let mut s = x[i] - mu[i];
                let row = &l[i * d..i * d + i];
                for j in 0..i {
                    s -= row[j] * z[j];
                }
                let zi = s * inv[i];
                z[i] = zi;
                q += zi * zi;
            }
            logw[c] = q;
            if q < qmin {
                qmin = q;
            }
            nan |= q.is_nan();
        }
        if qmin == f64::INFINITY || nan {
            self.log_weights_far(x, logw, z);
            return 0.0;
        }
        self.shifted_log_weights(logw, qmin)
    }

    /// `logw` holds the quadratic forms `q_k`; replaces them by `log c_k − ½ (q_k − q_min)`
    /// (the log-weights shifted by the common `½ q_min`, so the priors and determinants are not
    /// lost to rounding against a large `q`) and returns their maximum.
    #[inline(always)]
    fn shifted_log_weights(&self, logw: &mut [f64], qmin: f64) -> f64 {
        let mut max = f64::NEG_INFINITY;
        for (lw, lc) in logw.iter_mut().zip(&self.log_const) {
            let v = lc - 0.5 * (*lw - qmin);
            *lw = v;
            if v > max {
                max = v;
            }
        }
        max
    }

    /// Scale-safe log-weights for points so far away that `‖L_k⁻¹(x − μ_k)‖²` overflows (from
    /// `|x| ≈ 1e154` on): writes `log w_k − max_j log w_j` (so the maximum is 0) as if the
    /// exponent range were unbounded. The residuals are scaled by a power of two `s⁻¹` (exact),
    /// `q_k = s² q̃_k`, and `log w_k − max_j log w_j` is formed from `log c_k − ½ s² (q̃_k − min_j q̃_j)`,
    /// so ties between components (equal `q_k`) still weigh by their priors and determinants.
    #[cold]
    #[inline(never)]
    fn log_weights_far(&self, x: &[f64], logw: &mut [f64], z: &mut [f64]) {
        let d = self.d;
        let a = x
            .iter()
            .chain(&self.means)
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let k = if a > 0.0 {
            (a.log2().ceil() as i32).clamp(-1000, 1023)
        } else {
            0
        };
        let (s, inv_s) = (2f64.powi(k), 2f64.powi(-k));
        let mut qmin = f64::INFINITY;
        for c in 0..self.k {
            let mu = &self.means[c * d..(c + 1) * d];
            let l = &self.chol[c * d * d..(c + 1) * d * d];
            let inv = &self.inv_diag[c * d..(c + 1) * d];
            let mut q = 0.0;
            for i in 0..d {
                let mut t = x[i] * inv_s - mu[i] * inv_s;
                for j in 0..i {
                    t -= l[i * d + j] * z[j];
                }
                let zi = t * inv[i];
                z[i] = zi;
                q += zi * zi;
            }
            logw[c] = q;
            qmin = qmin.min(q);
        }
        let mut max = f64::NEG_INFINITY;
        for c in 0..self.k {
            let lw = self.log_const[c] - 0.5 * (((logw[c] - qmin) * s) * s);
            logw[c] = lw;
            max = max.max(lw);
        }
        for w in logw.iter_mut() {
            *w -= max;
        }
    }

    /// Expert `c`: `y = A_c (x − center) + b_c`.
    #[inline(always)]
    fn expert(&self, c: usize, x: &[f64], y: &mut [f64]) {
        let (d, m) = (self.d, self.m);
        let a = &self.slopes[c * m * d..(c + 1) * m * d];
        let b = &self.offsets[c * m..(c + 1) * m];
        for i in 0..m {
            let row = &a[i * d..(i + 1) * d];
            let mut s = b[i];
            for j in 0..d {
                s += row[j] * (x[j] - self.center[j]);
            }
            y[i] = s;
        }
    }

    /// Posterior responsibilities `h_k(x)` (log-sum-exp), written to `h` (length `K`).
    pub fn responsibilities(&self, x: &[f64], h: &mut [f64], z: &mut [f64]) {
        let max = self.log_weights(x, h, z);
        let mut sum = 0.0;
        for w in h.iter_mut() {
            let t = *w - max;
            *w = if t < EXP_UNDERFLOW { 0.0 } else { t.exp() };
            sum += *w;
        }
        for w in h.iter_mut() {
            *w /= sum;
        }
    }

    /// `out = Σ_k h_k(x) (A_k (x − c) + b_k)`, allocation-free. Dimensions 2 and 3 take a
    /// path with the loops unrolled at compile time; the arithmetic is the same.
    #[inline]
    pub fn mean_into(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        match (self.d, self.m) {
            (2, 2) => self.mean_fixed::<2>(x, out, scratch),
            (3, 3) => self.mean_fixed::<3>(x, out, scratch),
            _ => self.mean_general(x, out, scratch),
        }
    }

    #[inline(always)]
    fn mean_fixed<const D: usize>(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        // libm's `exp`: one at a time it is faster than `exp_weight` (a runtime-selected FMA
        // path, and a shorter dependency chain); the batch kernel vectorises `exp_weight`
        self.mean_fixed_with::<D>(x, out, scratch, f64::exp)
    }

    /// [`Mixture::mean_fixed`] with the weights' exponential `exp` (`exp_weight`, or libm's for
    /// the benchmarks' "before" column).
    #[inline(always)]
    fn mean_fixed_with<const D: usize>(
        &self,
        x: &[f64],
        out: &mut [f64],
        scratch: &mut [f64],
        exp: impl Fn(f64) -> f64 + Copy,
    ) {
        let x: &[f64; D] = x[..D].try_into().unwrap();
        let mut e = [0.0; D];
        for i in 0..D {
            e[i] = x[i] - self.center[i];
        }
        let logw = &mut scratch[..self.k];
        let mut qmin = f64::INFINITY;
        let mut nan = false;
        for ((mu, l), (inv, lw)) in self
            .means
            .chunks_exact(D)
            .zip(self.chol.chunks_exact(D * D))
            .zip(self.inv_diag.chunks_exact(D).zip(logw.iter_mut()))
        {
            let mut z = [0.0; D];
            let mut q = 0.0;
            for i in 0..D {
                let mut t = x[i] - mu[i];
                for j in 0..i {
                    t -= l[i * D + j] * z[j];
                }
                z[i] = t * inv[i];
                q += z[i] * z[i];
            }
            *lw = q;
            if q < qmin {
                qmin = q;
            }
            nan |= q.is_nan();
        }
        let max = if qmin == f64::INFINITY || nan {
            // far away: every quadratic form overflows (cold path)
            let (logw, rest) = scratch.split_at_mut(self.k);
            self.log_weights_far(x, logw, &mut rest[..D]);
            0.0
        } else {
            self.shifted_log_weights(&mut scratch[..self.k], qmin)
        };
        let logw = &scratch[..self.k];
        let mut acc = [0.0; D];
        let mut sum = 0.0;
        for ((lw, a), b) in logw
            .iter()
            .zip(self.slopes.chunks_exact(D * D))
            .zip(self.offsets.chunks_exact(D))
        {
            let t = lw - max;
            if t < EXP_UNDERFLOW {
                continue;
            }
            let w = exp(t);
            sum += w;
            for i in 0..D {
                let mut y = b[i];
                for j in 0..D {
                    y += a[i * D + j] * e[j];
                }
                acc[i] += w * y;
            }
        }
        let inv = 1.0 / sum;
        for i in 0..D {
            out[i] = acc[i] * inv;
        }
    }

    /// `out = f` at every row of the row-major `(n, d)` array `xs` (no checks: the caller checks
    /// the lengths and that the rows are finite). Vector fields (`m = d`) of dimension 1 to 4
    /// take a structure-of-arrays path over blocks of points whose arithmetic per point is that of [`Mixture::mean_into`]
    /// operation for operation but for the weights' exponential ([`exp_weight`], within an ulp
    /// of libm's), so that the quadratic forms, the exponentials and the experts all vectorise
    /// across the points of a block; every row of such a batch (tail and far rows included) uses
    /// it, and agrees with the single-point result to rounding (1e-13 relative to the experts'
    /// outputs, [`Mixture::expert_scale`]; tested). On an
    /// x86-64 CPU with AVX2 and FMA (detected at run time; the wheel itself targets generic
    /// x86-64) the same kernel runs compiled for those, four points per instruction, its
    /// exponential's polynomial in fused multiply-adds ([`exp_weight_fma`], also within an ulp
    /// of libm's); the quadratic forms and the experts are the same operations in the same order,
    /// so the two paths differ by the exponentials' last bits only. Other shapes run the
    /// single-point path row by row (bit for bit).
    pub fn mean_batch(&self, xs: &[f64], out: &mut [f64]) {
        if !self.mean_batch_simd(xs, out) {
            self.mean_batch_portable(xs, out);
        }
    }

    /// [`Mixture::mean_batch`] along its AVX2 + FMA path if this CPU has those and the model is a
    /// vector field of dimension 1 to 4 (returns `true`), else nothing is written (returns
    /// `false`).
    #[doc(hidden)]
    pub fn mean_batch_simd(&self, xs: &[f64], out: &mut [f64]) -> bool {
        #[cfg(target_arch = "x86_64")]
        if self.m == self.d
            && (1..=4).contains(&self.d)
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the one requirement of calling a `#[target_feature(enable = "avx2,fma")]`
            // function is that the CPU running it has those features, checked just above.
            #[allow(unsafe_code)]
            unsafe {
                self.mean_batch_avx2(xs, out)
            };
            return true;
        }
        let _ = (xs, out);
        false
    }

    /// The structure-of-arrays kernel compiled for AVX2 + FMA (the caller checks the CPU).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn mean_batch_avx2(&self, xs: &[f64], out: &mut [f64]) {
        match self.d {
            1 => self.mean_batch_block::<1, SIMD_BLOCK>(xs, out, exp_weight_fma),
            2 => self.mean_batch_block::<2, SIMD_BLOCK>(xs, out, exp_weight_fma),
            3 => self.mean_batch_block::<3, SIMD_BLOCK>(xs, out, exp_weight_fma),
            _ => self.mean_batch_block::<4, SIMD_BLOCK>(xs, out, exp_weight_fma),
        }
    }

    /// [`Mixture::mean_batch`] along its portable path (generic x86-64: SSE2), whatever the
    /// CPU (what runs where the CPU lacks AVX2 or FMA; for the tests and the benchmarks).
    #[doc(hidden)]
    pub fn mean_batch_portable(&self, xs: &[f64], out: &mut [f64]) {
        match (self.d, self.m) {
            (1, 1) => self.mean_batch_block::<1, BLOCK>(xs, out, exp_weight),
            (2, 2) => self.mean_batch_block::<2, BLOCK>(xs, out, exp_weight),
            (3, 3) => self.mean_batch_block::<3, BLOCK>(xs, out, exp_weight),
            (4, 4) => self.mean_batch_block::<4, BLOCK>(xs, out, exp_weight),
            _ => self.mean_rows(xs, out),
        }
    }

    /// The single-point path row by row.
    fn mean_rows(&self, xs: &[f64], out: &mut [f64]) {
        let mut scratch = vec![0.0; self.scratch_len()];
        for (x, o) in xs.chunks_exact(self.d).zip(out.chunks_exact_mut(self.m)) {
            self.mean_into(x, o, &mut scratch);
        }
    }

    /// [`Mixture::mean_batch`] with libm's `exp` for the weights (the kernel before
    /// [`exp_weight`], for the benchmarks' before/after columns): bit-identical to the
    /// single-point path. Other dimensions run that path row by row.
    #[doc(hidden)]
    pub fn mean_batch_libm(&self, xs: &[f64], out: &mut [f64]) {
        match (self.d, self.m) {
            (2, 2) => self.mean_batch_previous_with::<2, PREVIOUS_BLOCK>(xs, out, f64::exp),
            (3, 3) => self.mean_batch_previous_with::<3, PREVIOUS_BLOCK>(xs, out, f64::exp),
            _ => self.mean_rows(xs, out),
        }
    }

    /// The batch kernel as it was before [`Mixture::mean_batch_block`] (the same arithmetic
    /// with [`exp_weight`], loops the compiler vectorised less well; portable code only), for
    /// the benchmarks' "before" column: bit-identical to [`Mixture::mean_batch_portable`].
    /// Other dimensions run the single-point path row by row (as that kernel's callers did).
    #[doc(hidden)]
    pub fn mean_batch_previous(&self, xs: &[f64], out: &mut [f64]) {
        match (self.d, self.m) {
            (2, 2) => self.mean_batch_previous_with::<2, PREVIOUS_BLOCK>(xs, out, exp_weight),
            (3, 3) => self.mean_batch_previous_with::<3, PREVIOUS_BLOCK>(xs, out, exp_weight),
            _ => self.mean_rows(xs, out),
        }
    }

    /// The structure-of-arrays kernel: blocks of `B` points, each a lane of every loop below (the
    /// innermost loops run over the lanes with the model's parameters broadcast, so each one is
    /// a few vector instructions), in three passes over the components per block: the quadratic
    /// forms `‖L_k⁻¹(x − μ_k)‖²` by forward substitution with the precomputed Cholesky factors
    /// and reciprocal diagonals (no inverse) and their minimum; the shifted log-weights of
    /// [`Mixture::shifted_log_weights`] and their maximum; then the weights' exponentials fused
    /// with the experts' weighted sum (log-sum-exp in one pass, no weights stored). Per point,
    /// the operations and their order are those of [`Mixture::mean_fixed_with`] but for `exp`;
    /// tail rows (fewer than `B`) and far rows (every quadratic form overflows) run that
    /// function itself.
    #[inline(always)]
    fn mean_batch_block<const D: usize, const B: usize>(
        &self,
        xs: &[f64],
        out: &mut [f64],
        exp: impl Fn(f64) -> f64 + Copy,
    ) {
        let k = self.k;
        let mut q = vec![[0.0; B]; k];
        let mut scratch = vec![0.0; self.scratch_len()];
        let mut center = [0.0; D];
        center.copy_from_slice(&self.center[..D]);
        for (xb, ob) in xs.chunks(D * B).zip(out.chunks_mut(D * B)) {
            if xb.len() < D * B {
                for (x, o) in xb.chunks_exact(D).zip(ob.chunks_exact_mut(D)) {
                    self.mean_fixed_with::<D>(x, o, &mut scratch, exp);
                }
                continue;
            }
            let mut x = [[0.0; B]; D];
            for lane in 0..B {
                for i in 0..D {
                    x[i][lane] = xb[lane * D + i];
                }
            }
            // pass 1: the quadratic forms and their minimum
            let mut qmin = [f64::INFINITY; B];
            let mut nan = [false; B];
            for (qc, ((mu, l), inv)) in q.iter_mut().zip(
                self.means
                    .chunks_exact(D)
                    .zip(self.chol.chunks_exact(D * D))
                    .zip(self.inv_diag.chunks_exact(D)),
            ) {
                let mut z = [[0.0; B]; D];
                let mut acc = [0.0; B];
                for i in 0..D {
                    let mut t = [0.0; B];
                    for lane in 0..B {
                        t[lane] = x[i][lane] - mu[i];
                    }
                    for j in 0..i {
                        let lij = l[i * D + j];
                        for lane in 0..B {
                            t[lane] -= lij * z[j][lane];
                        }
                    }
                    for lane in 0..B {
                        z[i][lane] = t[lane] * inv[i];
                        acc[lane] += z[i][lane] * z[i][lane];
                    }
                }
                store_lanes(&acc, qc, &mut qmin, &mut nan);
            }
            // pass 2: the shifted log-weights and their maximum
            let mut max = [f64::NEG_INFINITY; B];
            for (qc, lc) in q.iter_mut().zip(&self.log_const) {
                shift_lanes(qc, *lc, &qmin, &mut max);
            }
            // pass 3: the weights (a component below exp's range is skipped, as in the single
            // point: its lane adds +0.0, which leaves the never −0 sums unchanged, even where
            // its expert's output overflows) and the experts' weighted sum
            let mut e = [[0.0; B]; D];
            for i in 0..D {
                for lane in 0..B {
                    e[i][lane] = x[i][lane] - center[i];
                }
            }
            let mut acc = [[0.0; B]; D];
            let mut sum = [0.0; B];
            for ((vc, a), b) in q
                .iter()
                .zip(self.slopes.chunks_exact(D * D))
                .zip(self.offsets.chunks_exact(D))
            {
                let mut w = [0.0; B];
                let mut on = [false; B];
                for lane in 0..B {
                    let t = vc[lane] - max[lane];
                    w[lane] = exp(t);
                    on[lane] = !(t < EXP_UNDERFLOW);
                    sum[lane] += if on[lane] { w[lane] } else { 0.0 };
                }
                for i in 0..D {
                    let mut y = [b[i]; B];
                    for j in 0..D {
                        let aij = a[i * D + j];
                        for lane in 0..B {
                            y[lane] += aij * e[j][lane];
                        }
                    }
                    for lane in 0..B {
                        acc[i][lane] += if on[lane] { w[lane] * y[lane] } else { 0.0 };
                    }
                }
            }
            for lane in 0..B {
                let o = &mut ob[lane * D..(lane + 1) * D];
                if qmin[lane] == f64::INFINITY || nan[lane] {
                    // far away (cold): the single-point path takes its scale-safe branch
                    self.mean_fixed_with::<D>(&xb[lane * D..(lane + 1) * D], o, &mut scratch, exp);
                    continue;
                }
                let inv = 1.0 / sum[lane];
                for i in 0..D {
                    o[i] = acc[i][lane] * inv;
                }
            }
        }
    }

    #[inline(always)]
    fn mean_batch_previous_with<const D: usize, const B: usize>(
        &self,
        xs: &[f64],
        out: &mut [f64],
        exp: impl Fn(f64) -> f64 + Copy,
    ) {
        let k = self.k;
        // per block: the log-weights of every component and lane, and the exponents t
        let mut lw = vec![0.0; k * B];
        let mut scratch = vec![0.0; self.scratch_len()];
        for (xb, ob) in xs.chunks(D * B).zip(out.chunks_mut(D * B)) {
            let n = xb.len() / D;
            if n < B {
                // the tail: row by row (same arithmetic)
                for (x, o) in xb.chunks_exact(D).zip(ob.chunks_exact_mut(D)) {
                    self.mean_fixed_with::<D>(x, o, &mut scratch, exp);
                }
                continue;
            }
            let mut x = [[0.0; B]; D];
            let mut e = [[0.0; B]; D];
            for l in 0..B {
                for i in 0..D {
                    x[i][l] = xb[l * D + i];
                    e[i][l] = x[i][l] - self.center[i];
                }
            }
            let mut qmin = [f64::INFINITY; B];
            let mut nan = [false; B];
            for (c, ((mu, l), inv)) in self
                .means
                .chunks_exact(D)
                .zip(self.chol.chunks_exact(D * D))
                .zip(self.inv_diag.chunks_exact(D))
                .enumerate()
            {
                let mut z = [[0.0; B]; D];
                let mut q = [0.0; B];
                for i in 0..D {
                    for lane in 0..B {
                        let mut t = x[i][lane] - mu[i];
                        for j in 0..i {
                            t -= l[i * D + j] * z[j][lane];
                        }
                        z[i][lane] = t * inv[i];
                        q[lane] += z[i][lane] * z[i][lane];
                    }
                }
                store_lanes(&q, &mut lw[c * B..(c + 1) * B], &mut qmin, &mut nan);
            }
            // shifted log-weights and their maximum (as `shifted_log_weights`)
            let mut max = [f64::NEG_INFINITY; B];
            for (row, lc) in lw.chunks_exact_mut(B).zip(&self.log_const) {
                shift_lanes(row, *lc, &qmin, &mut max);
            }
            // weights: branch-free exponentials across the lanes (−1 marks a skipped component)
            for row in lw.chunks_exact_mut(B) {
                for lane in 0..B {
                    let t = row[lane] - max[lane];
                    let w = exp(t);
                    row[lane] = if t < EXP_UNDERFLOW { -1.0 } else { w };
                }
            }
            let mut acc = [[0.0; B]; D];
            let mut sum = [0.0; B];
            for ((row, a), b) in lw
                .chunks_exact(B)
                .zip(self.slopes.chunks_exact(D * D))
                .zip(self.offsets.chunks_exact(D))
            {
                // a weight is never negative: −1 marks a component the single-point path
                // skips, and adding +0.0 to the (never −0) sums leaves them unchanged; the
                // lanes are the inner loop, so each output row vectorises across the points
                let mut on = [false; B];
                for lane in 0..B {
                    on[lane] = row[lane] >= 0.0;
                    sum[lane] += if on[lane] { row[lane] } else { 0.0 };
                }
                for i in 0..D {
                    for lane in 0..B {
                        let mut y = b[i];
                        for j in 0..D {
                            y += a[i * D + j] * e[j][lane];
                        }
                        acc[i][lane] += if on[lane] { row[lane] * y } else { 0.0 };
                    }
                }
            }
            for lane in 0..B {
                let o = &mut ob[lane * D..(lane + 1) * D];
                if qmin[lane] == f64::INFINITY || nan[lane] {
                    // far away (cold): the single-point path takes its scale-safe branch
                    let x = &xb[lane * D..(lane + 1) * D];
                    self.mean_fixed_with::<D>(x, o, &mut scratch, exp);
                    continue;
                }
                let inv = 1.0 / sum[lane];
                for i in 0..D {
                    o[i] = acc[i][lane] * inv;
                }
            }
        }
    }

    fn mean_general(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        let (logw, rest) = scratch.split_at_mut(self.k);
        let (z, rest) = rest.split_at_mut(self.d);
        let y = &mut rest[..self.m];
        let max = self.log_weights(x, logw, z);
        out[..self.m].fill(0.0);
        let mut sum = 0.0;
        for c in 0..self.k {
            let t = logw[c] - max;
            if t < EXP_UNDERFLOW {
                continue;
            }
            let w = t.exp();
            sum += w;
            self.expert(c, x, y);
            for i in 0..self.m {
                out[i] += w * y[i];
            }
        }
        let inv = 1.0 / sum;
        for v in out[..self.m].iter_mut() {
            *v *= inv;
        }
    }

    /// Scratch for [`Mixture::jacobian_into`].
    pub fn jacobian_scratch_len(&self) -> usize {
        self.k + self.d + self.k * self.d + self.k * self.m + self.m + self.d
    }

    /// `∂f/∂x` (row-major `m x d`): `Σ h_k A_k + Σ h_k (y_k − f)(g_k − ḡ)ᵀ`, `g_k = −Σ_k⁻¹(x − μ_k)`.
    pub fn jacobian_into(&self, x: &[f64], jac: &mut [f64], scratch: &mut [f64]) {
        let (d, m, k) = (self.d, self.m, self.k);
        let (h, rest) = scratch.split_at_mut(k);
        let (z, rest) = rest.split_at_mut(d);
        let (g, rest) = rest.split_at_mut(k * d);
        let (y, rest) = rest.split_at_mut(k * m);
        let (f, rest) = rest.split_at_mut(m);
        let gbar = &mut rest[..d];
        self.responsibilities(x, h, z);
        f.fill(0.0);
        gbar.fill(0.0);
        for c in 0..k {
            // whitened residual z = L⁻¹(x − μ), then g = −L⁻ᵀ z.
            let mu = &self.means[c * d..(c + 1) * d];
            let l = &self.chol[c * d * d..(c + 1) * d * d];
            let inv = &self.inv_diag[c * d..(c + 1) * d];
            for i in 0..d {
                let mut s = x[i] - mu[i];
                for j in 0..i {
                    s -= l[i * d + j] * z[j];
                }
                z[i] = s * inv[i];
            }
            let gc = &mut g[c * d..(c + 1) * d];
            for i in (0..d).rev() {
                let mut s = z[i];
                for j in i + 1..d {
                    s -= l[j * d + i] * gc[j];
                }
                gc[i] = s * inv[i];
            }
            for v in gc.iter_mut() {
                *v = -*v;
            }
            let yc = &mut y[c * m..(c + 1) * m];
            self.expert(c, x, yc);
            for i in 0..m {
                f[i] += h[c] * yc[i];
            }
            for i in 0..d {
                gbar[i] += h[c] * gc[i];
            }
        }
        jac[..m * d].fill(0.0);
        for c in 0..k {
            if h[c] == 0.0 {
                continue;
            }
            let a = &self.slopes[c * m * d..(c + 1) * m * d];
            for i in 0..m {
                let dy = y[c * m + i] - f[i];
                for j in 0..d {
                    // (h dy)(g − ḡ) rather than h (dy (g − ḡ)): far away dy (g − ḡ) can
                    // overflow where the weighted product is finite.
                    jac[i * d + j] += h[c] * a[i * d + j] + (h[c] * dy) * (g[c * d + j] - gbar[j]);
                }
            }
        }
    }

    fn gmr_spec(&self) -> GmrSpec {
        let (k, d, m) = (self.k, self.d, self.m);
        GmrSpec {
            priors: self.priors_raw.clone(),
            means: check::rows_of(k, d, &self.means),
            covariances: (0..k)
                .map(|c| check::rows_of(d, d, &self.covariances[c * d * d..]))
                .collect(),
            slopes: (0..k)
                .map(|c| check::rows_of(m, d, &self.slopes[c * m * d..]))
                .collect(),
            offsets: check::rows_of(k, m, &self.offsets),
        }
    }
}

/// A general (possibly unstable) GMR model `f(x) = Σ h_k (A_k x + b_k)`; output dimension `m`
/// may differ from `d` (e.g. a scalar speed profile).
#[derive(Debug, Clone)]
pub struct Gmr {
    mix: Mixture,
}

impl Gmr {
    pub fn new(spec: &GmrSpec) -> Result<Self> {
        let mix = Mixture::build(
            &spec.priors,
            &spec.means,
            &spec.covariances,
            &spec.slopes,
            Some(&spec.offsets),
            None,
            "slopes",
        )?;
        Ok(Gmr { mix })
    }
    pub fn spec(&self) -> GmrSpec {
        self.mix.gmr_spec()
    }
    pub fn mixture(&self) -> &Mixture {
        &self.mix
    }
    pub fn output_dim(&self) -> usize {
        self.mix.m
    }
    /// Mean of the output (length `m`) at `x`.
    #[inline]
    pub fn predict_into(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        self.mix.mean_into(x, out, scratch)
    }
}

impl VectorField for Gmr {
    fn dim(&self) -> usize {
        self.mix.d
    }
    fn scratch_len(&self) -> usize {
        self.mix.scratch_len()
    }
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        if self.mix.m != self.mix.d {
            return Err(CoreError::input(
                "model",
                format!(
                    "this GMR maps R^{} to R^{}, so it is not a vector field; use predict",
                    self.mix.d, self.mix.m
                ),
            ));
        }
        self.mix.mean_into(x, out, scratch);
        Ok(())
    }
    /// The structure-of-arrays batch kernel ([`Mixture::mean_batch`]); rows agree with
    /// [`VectorField::velocity_into`] to rounding (bit for bit in dimensions above 4).
    fn velocity_batch(&self, xs: &[f64], out: &mut [f64]) -> Result<()> {
        if self.mix.m != self.mix.d {
            // not a vector field: the error of `eval`
            return self.eval(&[], &mut [], &mut []);
        }
        crate::field::checked_batch(self.mix.d, xs, out, |x, o| self.mix.mean_batch(x, o))
    }
}

/// SEDS: `f(x) = Σ_k h_k(x) A_k (x − x*)` with every `A_k + A_kᵀ ≺ 0` (Def. 3.10).
#[derive(Debug, Clone)]
pub struct Seds {
    mix: Mixture,
}

impl Seds {
    pub fn new(spec: &SedsSpec) -> Result<Self> {
        let mix = Mixture::build(
            &spec.priors,
            &spec.means,
            &spec.covariances,
            &spec.a,
            None,
            Some(&spec.goal),
            "a",
        )?;
        if mix.m != mix.d {
            return Err(CoreError::param(
                "a",
                format!(
                    "matrices are {}x{}, expected square {}x{}",
                    mix.m, mix.d, mix.d, mix.d
                ),
            ));
        }
        let d = mix.d;
        for c in 0..mix.k {
            check::negative_definite(
                &format!("a[{c}]"),
                d,
                &mix.slopes[c * d * d..(c + 1) * d * d],
            )?;
        }
        Ok(Seds { mix })
    }
    pub fn spec(&self) -> SedsSpec {
        let g = self.mix.gmr_spec();
        SedsSpec {
            priors: g.priors,
            means: g.means,
            covariances: g.covariances,
            a: g.slopes,
            goal: self.mix.center.clone(),
        }
    }
    pub fn goal(&self) -> &[f64] {
        &self.mix.center
    }
    pub fn mixture(&self) -> &Mixture {
        &self.mix
    }
    /// `V(x) = ½‖x − x*‖²`.
    pub fn lyapunov(&self, x: &[f64]) -> f64 {
        0.5 * x
            .iter()
            .zip(&self.mix.center)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
    }
}

impl VectorField for Seds {
    fn dim(&self) -> usize {
        self.mix.d
    }
    fn scratch_len(&self) -> usize {
        self.mix.scratch_len()
    }
    #[inline]
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        self.mix.mean_into(x, out, scratch);
        Ok(())
    }
    /// The structure-of-arrays batch kernel ([`Mixture::mean_batch`]); rows agree with
    /// [`VectorField::velocity_into`] to rounding (bit for bit in dimensions above 4).
    fn velocity_batch(&self, xs: &[f64], out: &mut [f64]) -> Result<()> {
        crate::field::checked_batch(self.mix.d, xs, out, |x, o| self.mix.mean_batch(x, o))
    }
}
