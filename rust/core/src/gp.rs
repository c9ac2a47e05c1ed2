//! Compact Gaussian-process predictor with a squared-exponential kernel shared by several outputs
//! (Rasmussen & Williams, "Gaussian Processes for Machine Learning", 2006, Eq. 2.25–2.26; used for
//! the modulation of Kronander, Khansari-Zadeh & Billard, IROS 2015).
//!
//! `α = (K + σ_n² I)⁻¹ Y` and the Cholesky factor of `K + σ_n² I` are computed once, at
//! construction; a prediction is one kernel row and a weighted sum, no solve.

use crate::check;
use crate::error::{CoreError, Result};
use serde::{Deserialize, Serialize};

const EXP_UNDERFLOW: f64 = 746.0;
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
        Ok(Gp {
            n,
            d,
            m,
            spec: spec.clone(),
            inv_ell,
            scaled,
            alpha_sf2,
            chol,
        })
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

    /// Posterior mean (length `m`) at `x`, allocation-free. Input dimensions 2 and 3 take a
    /// path with the loops unrolled at compile time; the arithmetic is the same.
    #[inline]
    pub fn predict_into(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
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
