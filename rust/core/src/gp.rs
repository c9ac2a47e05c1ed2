//! Compact Gaussian-process predictor with a squared-exponential kernel shared by several outputs
//! (Rasmussen & Williams, "Gaussian Processes for Machine Learning", 2006, Eq. 2.25–2.26; used for
//! the modulation of Kronander, Khansari-Zadeh & Billard, IROS 2015).
//!
//! `α = (K + σ_n² I)⁻¹ Y` and the Cholesky factor of `K + σ_n² I` are computed once, at
//! construction; a prediction is one kernel row and a weighted sum, no solve.

use crate::check;
use crate::error::{CoreError, Result};
use crate::gmm::{exp_weight, exp_weight_fma};
use serde::{Deserialize, Serialize};

const EXP_UNDERFLOW: f64 = 746.0;
/// Training points per step of the structure-of-arrays predictor (its lanes); the point count is
/// padded to a multiple of it with points of zero weight.
const LANES: usize = 16;
/// Largest number of training points of a [`Gp`]. Building one is O(N²) memory and O(N³) time
/// (kernel matrix, Cholesky factor, stored copy): loading an LMDS file with 2048 points took
/// 100 MB and 1.6 s on a loaded 2-core machine (4096: 350 MB, 37 s), which bounds what a model
/// file under the size cap can demand. The LMDS learner keeps 200 points by default.
pub const MAX_GP_POINTS: usize = 2048;

/// Parameters of a GP as stored in a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpSpec {
    /// Training inputs, `N` rows of length `d`.
    pub inputs: Vec<Vec<f64>>,
    /// Training outputs, `N` rows of length `m`.
    pub outputs: Vec<Vec<f64>>,
    pub length_scales: Vec<f64>,
    pub signal_variance: f64,
    pub noise_variance: f64,
}

#[derive(Debug, Clone)]
pub struct Gp {
    n: usize,
    d: usize,
    m: usize,
    spec: GpSpec,
    inv_ell: Vec<f64>,
    /// Inputs divided by the length scales, row-major `N x d`.
    scaled: Vec<f64>,
    /// `σ_f² α`, row-major `N x m` (the signal variance folded in).
    alpha_sf2: Vec<f64>,
    /// Lower Cholesky factor of `K + σ_n² I`, row-major `N x N`.
    chol: Vec<f64>,
    /// `N` rounded up to a multiple of [`LANES`].
    npad: usize,
    /// `scaled` by columns (structure of arrays): column `i` at `[i·npad, (i+1)·npad)`, the
    /// padding zero.
    cols: Vec<f64>,
    /// `alpha_sf2` by columns, `m x npad`, the padding zero (so padded terms add `+0`).
    alpha_cols: Vec<f64>,
    /// Whether the CPU has AVX2 and FMA (detected once, at construction).
    simd: bool,
    /// Route [`Gp::predict_into`] to [`Gp::predict_reference`] (benchmarks, parity tests).
    reference: bool,
}

impl Gp {
    pub fn new(spec: &GpSpec) -> Result<Self> {
        let n = spec.inputs.len();
        if n == 0 {
            return Err(CoreError::param(
                "inputs",
                "is empty (a GP needs at least one training point)",
            ));
        }
        if n > MAX_GP_POINTS {
            return Err(CoreError::param(
                "inputs",
                format!("has {n} points, more than the {MAX_GP_POINTS} a GP may hold (its kernel matrix and Cholesky factor take 16·N² bytes and O(N³) time to build)"),
            ));
        }
        let d = spec.inputs[0].len();
        if d == 0 {
            return Err(CoreError::param("inputs", "has zero columns"));
        }
        let x = check::flatten_rows("inputs", &spec.inputs, d)?;
        check::length(
            "outputs",
            spec.outputs.len(),
            n,
            "one output row per input row",
        )?;
        let m = spec.outputs[0].len();
        if m == 0 {
            return Err(CoreError::param("outputs", "has zero columns"));
        }
        let y = check::flatten_rows("outputs", &spec.outputs, m)?;
        check::length(
            "length_scales",
            spec.length_scales.len(),
            d,
            "one per input dimension",
        )?;
        check::finite("length_scales", &spec.length_scales)?;
        if let Some(i) = spec.length_scales.iter().position(|l| !(*l > 0.0)) {
            return Err(CoreError::param(
                "length_scales",
                format!("entry {i} is {} (must be positive)", spec.length_scales[i]),
            ));
        }
        let sf2 = spec.signal_variance;
        if !(sf2 > 0.0) || !sf2.is_finite() {
            return Err(CoreError::param(
                "signal_variance",
                format!("is {sf2} (must be positive and finite)"),
            ));
        }
        let sn2 = spec.noise_variance;
        if !(sn2 >= 0.0) || !sn2.is_finite() {
            return Err(CoreError::param(
                "noise_variance",
                format!("is {sn2} (must be non-negative and finite)"),
            ));
        }
        let inv_ell: Vec<f64> = spec.length_scales.iter().map(|l| 1.0 / l).collect();
        let mut scaled = x.clone();
        for r in 0..n {
            for i in 0..d {
                scaled[r * d + i] *= inv_ell[i];
            }
        }
        let mut kmat = nalgebra::DMatrix::<f64>::zeros(n, n);
        for a in 0..n {
            for b in 0..=a {
                let mut q = 0.0;
                for i in 0..d {
                    let t = scaled[a * d + i] - scaled[b * d + i];
                    q += t * t;
                }
                let kv = sf2 * (-0.5 * q).exp();
                kmat[(a, b)] = kv;
                kmat[(b, a)] = kv;
            }
            kmat[(a, a)] += sn2;
        }
        let ch = kmat.cholesky().ok_or_else(|| {
            CoreError::param(
                "noise_variance",
                format!("K + noise_variance*I is not positive definite (noise_variance = {sn2}); duplicated inputs need a positive noise_variance"),
            )
        })?;
        let ymat = nalgebra::DMatrix::from_row_slice(n, m, &y);
        let alpha = ch.solve(&ymat);
        let l = ch.l();
        let mut chol = vec![0.0; n * n];
        for a in 0..n {
            for b in 0..=a {
                chol[a * n + b] = l[(a, b)];
            }
        }
        let mut alpha_sf2 = vec![0.0; n * m];
        for r in 0..n {
            for c in 0..m {
                alpha_sf2[r * m + c] = sf2 * alpha[(r, c)];
            }
        }
        check::finite("outputs", &alpha_sf2).map_err(|_| CoreError::param("noise_variance", "the GP weights are not finite (the kernel matrix is too ill-conditioned; raise noise_variance)"))?;
        let npad = n.div_ceil(LANES) * LANES;
        let mut cols = vec![0.0; d * npad];
        let mut alpha_cols = vec![0.0; m * npad];
        for r in 0..n {
            for i in 0..d {
                cols[i * npad + r] = scaled[r * d + i];
            }
            for c in 0..m {
                alpha_cols[c * npad + r] = alpha_sf2[r * m + c];
            }
        }
        Ok(Gp {
            n,
            d,
            m,
            spec: spec.clone(),
            inv_ell,
            scaled,
            alpha_sf2,
            chol,
            npad,
            cols,
            alpha_cols,
            simd: cpu_has_avx2_fma(),
            reference: false,
        })
    }

    /// Make [`Gp::predict_into`] run [`Gp::predict_reference`] (`true`) or the
    /// structure-of-arrays predictor (`false`, the default): for the benchmarks' before/after
    /// columns and the parity tests.
    #[doc(hidden)]
    pub fn set_reference_path(&mut self, on: bool) {
        self.reference = on;
    }

    /// Allow (`true`, the default) or forbid the AVX2 + FMA build of the structure-of-arrays
    /// path; allowing it has no effect on a CPU without those features. For the tests of the
    /// portable path.
    #[doc(hidden)]
    pub fn set_simd_path(&mut self, on: bool) {
        self.simd = on && cpu_has_avx2_fma();
    }

    pub fn spec(&self) -> &GpSpec {
        &self.spec
    }
    pub fn input_dim(&self) -> usize {
        self.d
    }
    pub fn output_dim(&self) -> usize {
        self.m
    }
    pub fn n_points(&self) -> usize {
        self.n
    }
    /// Scratch for [`Gp::predict_into`]: `d`.
    pub fn scratch_len(&self) -> usize {
        self.d
    }

    /// Posterior mean (length `m`) at `x`, allocation-free: `Σ_r exp(−½‖(x − x_r)/ℓ‖²) σ_f² α_r`
    /// (Rasmussen & Williams 2006, Eq. 2.25).
    ///
    /// The (input, output) dimensions of the LMDS models and of a speed GP — (2, 1), (2, 2),
    /// (3, 1), (3, 3), (3, 4), (3, 5) — take a structure-of-arrays path: the training points
    /// (scaled by `1/ℓ` at construction, stored by columns, padded with zero-weight points) in
    /// [`LANES`] lanes, the exponentials by the branch-free [`exp_weight`] (within an ulp of
    /// libm's), one partial sum per lane and output, added pairwise at the end. Where the CPU
    /// has AVX2 and FMA (detected at construction) it runs a build for them: [`exp_weight_fma`],
    /// and the sums in fused multiply-adds. The squared distances are the reference's bit for bit. A term whose exponent is
    /// below `−746` is zero, as in the reference. The result differs from
    /// [`Gp::predict_reference`]'s by rounding only: a few ulps of `S_c = Σ_r |k_r σ_f² α_rc|`
    /// per output (`tests/gp_fast.rs`). Other dimensions and a NaN in `x` take the reference
    /// path.
    #[inline]
    pub fn predict_into(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        if self.reference || x[..self.d].iter().any(|v| v.is_nan()) {
            return self.predict_reference(x, out, scratch);
        }
        #[cfg(target_arch = "x86_64")]
        if self.simd {
            // SAFETY: the one requirement of calling a `#[target_feature(enable = "avx2,fma")]`
            // function is that the CPU running it has those features, detected in `Gp::new`.
            #[allow(unsafe_code)]
            if unsafe { self.predict_avx2(x, out) } {
                return;
            }
        }
        match (self.d, self.m) {
            (2, 1) => self.predict_soa::<2, 1>(x, out, exp_weight, mul_add_unfused),
            (2, 2) => self.predict_soa::<2, 2>(x, out, exp_weight, mul_add_unfused),
            (3, 1) => self.predict_soa::<3, 1>(x, out, exp_weight, mul_add_unfused),
            (3, 3) => self.predict_soa::<3, 3>(x, out, exp_weight, mul_add_unfused),
            (3, 4) => self.predict_soa::<3, 4>(x, out, exp_weight, mul_add_unfused),
            (3, 5) => self.predict_soa::<3, 5>(x, out, exp_weight, mul_add_unfused),
            _ => self.predict_reference(x, out, scratch),
        }
    }

    /// [`Gp::predict_into`]'s structure-of-arrays path compiled for AVX2 + FMA (the caller
    /// checks the CPU); `false` if (d, m) has no such path.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn predict_avx2(&self, x: &[f64], out: &mut [f64]) -> bool {
        match (self.d, self.m) {
            (2, 1) => self.predict_soa::<2, 1>(x, out, exp_weight_fma, f64::mul_add),
            (2, 2) => self.predict_soa::<2, 2>(x, out, exp_weight_fma, f64::mul_add),
            (3, 1) => self.predict_soa::<3, 1>(x, out, exp_weight_fma, f64::mul_add),
            (3, 3) => self.predict_soa::<3, 3>(x, out, exp_weight_fma, f64::mul_add),
            (3, 4) => self.predict_soa::<3, 4>(x, out, exp_weight_fma, f64::mul_add),
            (3, 5) => self.predict_soa::<3, 5>(x, out, exp_weight_fma, f64::mul_add),
            _ => return false,
        }
        true
    }

    #[inline(always)]
    fn predict_soa<const D: usize, const M: usize>(
        &self,
        x: &[f64],
        out: &mut [f64],
        exp: impl Fn(f64) -> f64,
        fma: impl Fn(f64, f64, f64) -> f64,
    ) {
        let np = self.npad;
        let mut xs = [0.0; D];
        for i in 0..D {
            xs[i] = x[i] * self.inv_ell[i];
        }
        let cols: [&[f64]; D] = std::array::from_fn(|i| &self.cols[i * np..(i + 1) * np]);
        let alpha: [&[f64]; M] = std::array::from_fn(|c| &self.alpha_cols[c * np..(c + 1) * np]);
        let mut acc = [[0.0f64; LANES]; M];
        for b in (0..np).step_by(LANES) {
            let mut q = [0.0f64; LANES];
            for i in 0..D {
                let ci: &[f64; LANES] = cols[i][b..b + LANES].try_into().unwrap();
                for l in 0..LANES {
                    let t = xs[i] - ci[l];
                    q[l] += t * t; // as in the reference, bit for bit
                }
            }
            let mut kv = [0.0f64; LANES];
            for l in 0..LANES {
                let e = 0.5 * q[l];
                let k = exp(-e);
                kv[l] = if e > EXP_UNDERFLOW { 0.0 } else { k };
            }
            for c in 0..M {
                let a: &[f64; LANES] = alpha[c][b..b + LANES].try_into().unwrap();
                for l in 0..LANES {
                    acc[c][l] = fma(kv[l], a[l], acc[c][l]);
                }
            }
        }
        for c in 0..M {
            let a = &acc[c];
            out[c] = pairwise_sum(a);
        }
    }

    /// The posterior mean as computed before the structure-of-arrays path (row by row, libm's
    /// `exp`, one running sum per output): the reference of the parity tests and the
    /// benchmarks' "before" column. Scratch: `d`.
    #[doc(hidden)]
    #[inline]
    pub fn predict_reference(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        match self.d {
            2 => self.predict_fixed::<2>(x, out),
            3 => self.predict_fixed::<3>(x, out),
            _ => self.predict_general(x, out, scratch),
        }
    }

    #[inline(always)]
    fn predict_fixed<const D: usize>(&self, x: &[f64], out: &mut [f64]) {
        let m = self.m;
        let mut xs = [0.0; D];
        for i in 0..D {
            xs[i] = x[i] * self.inv_ell[i];
        }
        let out = &mut out[..m];
        out.fill(0.0);
        for (row, a) in self
            .scaled
            .chunks_exact(D)
            .zip(self.alpha_sf2.chunks_exact(m))
        {
            let mut q = 0.0;
            for i in 0..D {
                let t = xs[i] - row[i];
                q += t * t;
            }
            let e = 0.5 * q;
            if e > EXP_UNDERFLOW {
                continue;
            }
            let kv = (-e).exp();
            for (o, ac) in out.iter_mut().zip(a) {
                *o += kv * ac;
            }
        }
    }

    fn predict_general(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        let (d, m) = (self.d, self.m);
        let xs = &mut scratch[..d];
        for i in 0..d {
            xs[i] = x[i] * self.inv_ell[i];
        }
        out[..m].fill(0.0);
        for r in 0..self.n {
            let row = &self.scaled[r * d..(r + 1) * d];
            let mut q = 0.0;
            for i in 0..d {
                let t = xs[i] - row[i];
                q += t * t;
            }
            let e = 0.5 * q;
            if e > EXP_UNDERFLOW {
                continue;
            }
            let kv = (-e).exp();
            let a = &self.alpha_sf2[r * m..(r + 1) * m];
            for c in 0..m {
                out[c] += kv * a[c];
            }
        }
    }

    /// Latent posterior variance `σ_f² − ‖L⁻¹ k‖²` at `x`. Scratch: `d + N`.
    pub fn variance(&self, x: &[f64], scratch: &mut [f64]) -> f64 {
        let (d, n) = (self.d, self.n);
        let sf2 = self.spec.signal_variance;
        let (xs, v) = scratch.split_at_mut(d);
        let v = &mut v[..n];
        for i in 0..d {
            xs[i] = x[i] * self.inv_ell[i];
        }
        for r in 0..n {
            let row = &self.scaled[r * d..(r + 1) * d];
            let mut q = 0.0;
            for i in 0..d {
                let t = xs[i] - row[i];
                q += t * t;
            }
            v[r] = sf2 * (-0.5 * q).exp();
        }
        // forward substitution v ← L⁻¹ v
        let mut ss = 0.0;
        for r in 0..n {
            let mut s = v[r];
            let lrow = &self.chol[r * n..r * n + r];
            for c in 0..r {
                s -= lrow[c] * v[c];
            }
            let t = s / self.chol[r * n + r];
            v[r] = t;
            ss += t * t;
        }
        (sf2 - ss).max(0.0)
    }
}

/// `Σ a` added pairwise (a balanced tree over the lanes).
#[inline(always)]
fn pairwise_sum(a: &[f64; LANES]) -> f64 {
    let mut v = *a;
    let mut w = LANES;
    while w > 1 {
        w /= 2;
        for l in 0..w {
            v[l] += v[l + w];
        }
    }
    v[0]
}

/// `a b + c` rounded twice (what [`f64::mul_add`] computes slowly, by libm's `fma`, where the
/// code is not compiled for FMA).
#[inline(always)]
fn mul_add_unfused(a: f64, b: f64, c: f64) -> f64 {
    a * b + c
}

fn cpu_has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
