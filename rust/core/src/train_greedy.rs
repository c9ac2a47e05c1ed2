//! The greedy matching of fast diffeomorphic matching (Perrin & Schlehüser-Caissier 2016,
//! Algorithm 1; Ahonen 2018, Sec. 3.2.4): the compiled form of
//! `dsmotion.learners.diffeo.fdm.greedy_match`, the same steps in the same order.
//!
//! Starting from `Z = source`, iteration `j`:
//!
//! 1. `m = argmax_i ‖X_i − Z_i‖` (the first of equal errors), with `X = target`;
//! 2. `p_j = Z_m`, `v_j = β_j (X_m − Z_m)`;
//! 3. `ρ_j` minimises `E(ρ) = Σ_i ‖R_i + k_i(ρ) v_j‖²` (`R = Z − X`,
//!    `k_i(ρ) = exp(−ρ² ‖Z_i − p_j‖²)`, Eq. 3.40–3.41) on `[ρ_lo, ρ_max]`, with
//!    `ρ_max = min(μ_j B/‖v_j‖, ρ_cap)` (Eq. 3.43 with the safety factor `μ_j`) and
//!    `ρ_lo = min(ρ_min, ρ_max/2)`: `E(ρ) − E_0 = Σ_i (2 k_i (R_i·v) + k_i² ‖v‖²)` on a log grid of
//!    `n_grid` values, then on `n_refine` log-spaced values between the best grid point's
//!    neighbours (the finer pass wins only when strictly better);
//! 4. `Z ← ψ_j(Z)`, `R ← R + k(ρ_j) v_j` (all points at once).
//!
//! It stops when the largest error is at most `tol`. The exponentials are
//! [`crate::gmm::exp_weight`] (within an ulp of libm's) and the sums over the points run in four
//! interleaved partial sums, so the chain agrees with the NumPy code to rounding (its `exp` and
//! BLAS sums round differently), not bit for bit.

use crate::error::{CoreError, Result};
use crate::gmm::{exp_weight, EXP_SHIFT, EXP_TAYLOR, LN2_HI, LN2_LO};
use crate::INVERTIBILITY_BOUND;

/// Options of [`greedy_match`] (those of `fdm.greedy_match`).
#[derive(Clone, Copy, Debug)]
pub struct GreedyOptions {
    /// Early stop when the largest point error is at most this (≥ 0).
    pub tol: f64,
    /// Widest kernel considered (smallest ρ, > 0).
    pub rho_min: f64,
    /// Upper bound of every ρ (> 0; may be +∞).
    pub rho_cap: f64,
    /// Points of the coarse log grid (≥ 1).
    pub n_grid: usize,
    /// Points of the finer log grid (0: none).
    pub n_refine: usize,
}

/// The chain found by [`greedy_match`] and its history (row-major arrays).
#[derive(Clone, Debug, PartialEq)]
pub struct GreedyMatch {
    /// Centres p_j (K·d).
    pub centers: Vec<f64>,
    /// Vectors v_j (K·d).
    pub vectors: Vec<f64>,
    /// ρ_j (K).
    pub rhos: Vec<f64>,
    /// μ_j of each translation (K).
    pub safeties: Vec<f64>,
    /// Φ(source) after the K translations (n·d).
    pub curve: Vec<f64>,
    /// Largest point error before each iteration, and at the end (K + 1).
    pub max_errors: Vec<f64>,
    /// RMS point error, likewise (K + 1).
    pub rms_errors: Vec<f64>,
    /// Whether the tolerance was met before the last iteration.
    pub stopped_early: bool,
}

fn check_inputs(
    target: &[f64],
    source: &[f64],
    dim: usize,
    betas: &[f64],
    mus: &[f64],
    o: &GreedyOptions,
) -> Result<()> {
    if dim == 0 {
        return Err(CoreError::input("dim", "must be at least 1"));
    }
    if target.is_empty() || target.len() % dim != 0 {
        return Err(CoreError::input(
            "target",
            format!(
                "has {} values, expected n·d with n ≥ 1, d = {dim}",
                target.len()
            ),
        ));
    }
    if source.len() != target.len() {
        return Err(CoreError::input(
            "source",
            format!("has {} values, target {}", source.len(), target.len()),
        ));
    }
    for (name, a) in [("target", target), ("source", source)] {
        if let Some(i) = a.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::input(
                name,
                format!("entry {i} is {} (must be finite)", a[i]),
            ));
        }
    }
    if mus.len() != betas.len() {
        return Err(CoreError::input(
            "mus",
            format!("has {} values, betas {}", mus.len(), betas.len()),
        ));
    }
    if let Some(i) = betas.iter().position(|b| !(*b > 0.0 && b.is_finite())) {
        return Err(CoreError::input(
            "betas",
            format!("entry {i} is {} (must be positive and finite)", betas[i]),
        ));
    }
    if let Some(i) = mus.iter().position(|m| !(*m > 0.0 && *m < 1.0)) {
        return Err(CoreError::input(
            "mus",
            format!("entry {i} is {} (must be in (0, 1))", mus[i]),
        ));
    }
    if !(o.tol >= 0.0 && o.tol.is_finite()) {
        return Err(CoreError::input(
            "tol",
            format!("is {} (must be finite and ≥ 0)", o.tol),
        ));
    }
    if !(o.rho_min > 0.0 && o.rho_min.is_finite()) {
        return Err(CoreError::input(
            "rho_min",
            format!("is {} (must be positive and finite)", o.rho_min),
        ));
    }
    if !(o.rho_cap > 0.0) {
        return Err(CoreError::input(
            "rho_cap",
            format!("is {} (must be positive)", o.rho_cap),
        ));
    }
    if o.n_grid == 0 {
        return Err(CoreError::input("n_grid", "must be at least 1"));
    }
    Ok(())
}

/// `n` values of `np.linspace(0, 1, n)`: `i · (1/(n − 1))`, the last exactly 1.
fn unit_grid(n: usize) -> Vec<f64> {
    if n <= 1 {
        return vec![0.0; n];
    }
    let step = 1.0 / (n - 1) as f64;
    let mut u: Vec<f64> = (0..n).map(|i| i as f64 * step).collect();
    u[n - 1] = 1.0;
    u
}

/// `lo · exp(u_i ln(hi/lo))` into `out` (the `_log_grid` of `fdm`).
#[inline(always)]
fn log_grid(lo: f64, hi: f64, unit: &[f64], out: &mut [f64]) {
    let l = (hi / lo).ln();
    for (o, u) in out.iter_mut().zip(unit) {
        *o = lo * (u * l).exp();
    }
}

const W: usize = 8;

/// Below this exponent [`exp_lanes`] returns 0 (e^−700 ≈ 1e−304: a term of the sums that small
/// is far below their rounding).
const EXP_FLOOR: f64 = -700.0;

/// `e^t` for the `W` lanes of `t`: the reduction and polynomial of [`crate::gmm::exp_weight`],
/// so the same values for `t ≥ EXP_FLOOR` (where the result is normal, `(1 + q) 2^k` is exact
/// with `2^k` added to the exponent bits, as `exp_weight`'s two exact scalings give), 0 below.
/// Written lane by lane, with the integer steps in wrapping arithmetic, so that it vectorises
/// (`exp_weight`'s split scale needs an arithmetic shift, which SSE2 lacks).
#[inline(always)]
fn exp_lanes(t: &[f64; W]) -> [f64; W] {
    let x: [f64; W] = std::array::from_fn(|l| if t[l] >= EXP_FLOOR { t[l] } else { EXP_FLOOR });
    let kb: [f64; W] = std::array::from_fn(|l| x[l] * std::f64::consts::LOG2_E + EXP_SHIFT);
    let r: [f64; W] = std::array::from_fn(|l| {
        let kf = kb[l] - EXP_SHIFT;
        (x[l] - kf * LN2_HI) - kf * LN2_LO
    });
    let mut p = [EXP_TAYLOR[0]; W];
    for c in &EXP_TAYLOR[1..] {
        for l in 0..W {
            p[l] = p[l] * r[l] + c;
        }
    }
    std::array::from_fn(|l| {
        let e = 1.0 + (p[l] * r[l] * r[l] + r[l]);
        let k = kb[l].to_bits().wrapping_sub(EXP_SHIFT.to_bits());
        let v = f64::from_bits(e.to_bits().wrapping_add(k << 52));
        if t[l] >= EXP_FLOOR {
            v
        } else {
            0.0
        }
    })
}

/// `Σ_i k_i a2_i + c Σ_i k_i²` with `k_i = exp(r2 · nd_i)`, in `W` interleaved partial sums.
#[inline(always)]
fn gain(r2: f64, nd: &[f64], a2: &[f64], c: f64) -> f64 {
    let mut s1 = [0.0f64; W];
    let mut s2 = [0.0f64; W];
    let n4 = nd.len() / W * W;
    for (dc, ac) in nd[..n4].chunks_exact(W).zip(a2[..n4].chunks_exact(W)) {
        let t: [f64; W] = std::array::from_fn(|l| r2 * dc[l]);
        let k = exp_lanes(&t);
        for l in 0..W {
            s1[l] += k[l] * ac[l];
            s2[l] += k[l] * k[l];
        }
    }
    for (l, (dv, av)) in nd[n4..].iter().zip(&a2[n4..]).enumerate() {
        let k = exp_weight(r2 * dv);
        s1[l] += k * av;
        s2[l] += k * k;
    }
    halve(&s1) + c * halve(&s2)
}

/// The sum of the `W = 8` partial sums: lane `l` with lane `l + 4`, then `l + 2`, then `l + 1`.
#[inline(always)]
fn halve(s: &[f64; W]) -> f64 {
    const _: () = assert!(W == 8);
    ((s[0] + s[4]) + (s[2] + s[6])) + ((s[1] + s[5]) + (s[3] + s[7]))
}

/// The index of the first smallest value (NumPy's `argmin` for values without NaN).
#[inline(always)]
fn argmin(g: &[f64]) -> usize {
    let mut best = 0;
    for (i, v) in g.iter().enumerate().skip(1) {
        if *v < g[best] {
            best = i;
        }
    }
    best
}

/// Buffers of one search, reused over the iterations.
struct Search {
    unit_grid: Vec<f64>,
    unit_fine: Vec<f64>,
    grid: Vec<f64>,
    fine: Vec<f64>,
    gains: Vec<f64>,
    gains_fine: Vec<f64>,
}

impl Search {
    fn new(o: &GreedyOptions) -> Self {
        Self {
            unit_grid: unit_grid(o.n_grid),
            unit_fine: unit_grid(o.n_refine),
            grid: vec![0.0; o.n_grid],
            fine: vec![0.0; o.n_refine],
            gains: vec![0.0; o.n_grid],
            gains_fine: vec![0.0; o.n_refine],
        }
    }

    /// ρ of the two passes (`fdm._search_rho`) for `a2 = 2 (R_i·v)`, `c = ‖v‖²`, `nd = −D_i`.
    #[inline(always)]
    fn rho(&mut self, a2: &[f64], c: f64, nd: &[f64], rho_max: f64, rho_min: f64) -> f64 {
        let lo = rho_min.min(0.5 * rho_max);
        log_grid(lo, rho_max, &self.unit_grid, &mut self.grid);
        for (g, r) in self.gains.iter_mut().zip(&self.grid) {
            *g = gain(r * r, nd, a2, c);
        }
        let i = argmin(&self.gains);
        if !self.fine.is_empty() {
            let ng = self.grid.len();
            let (a, b) = (
                self.grid[i.saturating_sub(1)],
                self.grid[(i + 1).min(ng - 1)],
            );
            log_grid(a, b, &self.unit_fine, &mut self.fine);
            // the fine grid starts at a = grid[i − 1] exactly (a · e⁰ = a), whose gain is known
            self.gains_fine[0] = self.gains[i.saturating_sub(1)];
            for (g, r) in self.gains_fine.iter_mut().zip(&self.fine).skip(1) {
                *g = gain(r * r, nd, a2, c);
            }
            let j = argmin(&self.gains_fine);
            if self.gains_fine[j] < self.gains[i] {
                return self.fine[j];
            }
        }
        self.grid[i]
    }
}

#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |s, (x, y)| s + x * y)
}

/// The greedy matching of `source` (n·d, row-major) onto `target` (n·d) with at most
/// `betas.len()` translations, step fractions `betas` and safety factors `mus` (module
/// documentation). Errors name the argument: lengths that do not fit, a non-finite point, a β
/// that is not positive, a μ outside (0, 1), a negative `tol`, a `rho_min` or `rho_cap` that is
/// not positive, `n_grid = 0`.
pub fn greedy_match(
    target: &[f64],
    source: &[f64],
    dim: usize,
    betas: &[f64],
    mus: &[f64],
    opts: &GreedyOptions,
) -> Result<GreedyMatch> {
    check_inputs(target, source, dim, betas, mus, opts)?;
    let problem = Problem {
        target,
        source,
        dim,
        betas,
        mus,
        opts: *opts,
    };
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the one requirement of calling a `#[target_feature(enable = "avx2")]`
        // function is that the CPU running it has AVX2, detected just above.
        #[allow(unsafe_code)]
        return Ok(unsafe { run_avx2(&problem) });
    }
    Ok(run(&problem))
}

/// The checked arguments of [`greedy_match`].
struct Problem<'a> {
    target: &'a [f64],
    source: &'a [f64],
    dim: usize,
    betas: &'a [f64],
    mus: &'a [f64],
    opts: GreedyOptions,
}

/// [`run`] compiled for AVX2 (four lanes per vector; no FMA, so the same values as without).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_avx2(problem: &Problem<'_>) -> GreedyMatch {
    run(problem)
}

/// The iterations of [`greedy_match`].
#[inline(always)]
fn run(problem: &Problem<'_>) -> GreedyMatch {
    let Problem {
        target,
        source,
        dim,
        betas,
        mus,
        opts,
    } = *problem;
    let (d, n) = (dim, target.len() / dim);
    let mut z = source.to_vec();
    let mut r: Vec<f64> = source.iter().zip(target).map(|(s, t)| s - t).collect();
    let mut e2: Vec<f64> = r.chunks_exact(d).map(|ri| dot(ri, ri)).collect();
    let (mut nd, mut a2) = (vec![0.0; n], vec![0.0; n]);
    let mut search = Search::new(&opts);
    let k_max = betas.len();
    let mut out = GreedyMatch {
        centers: Vec::with_capacity(k_max * d),
        vectors: Vec::with_capacity(k_max * d),
        rhos: Vec::with_capacity(k_max),
        safeties: Vec::with_capacity(k_max),
        curve: Vec::new(),
        max_errors: Vec::with_capacity(k_max + 1),
        rms_errors: Vec::with_capacity(k_max + 1),
        stopped_early: false,
    };
    let (mut p, mut v) = (vec![0.0; d], vec![0.0; d]);
    let rms = |e2: &[f64]| (e2.iter().sum::<f64>() / n as f64).sqrt();
    for (&beta, &mu) in betas.iter().zip(mus) {
        let m = argmax(&e2);
        out.max_errors.push(e2[m].sqrt());
        out.rms_errors.push(rms(&e2));
        if e2[m].sqrt() <= opts.tol {
            out.stopped_early = true;
            break;
        }
        p.copy_from_slice(&z[m * d..(m + 1) * d]);
        for (vi, ri) in v.iter_mut().zip(&r[m * d..(m + 1) * d]) {
            *vi = -beta * ri;
        }
        let c = dot(&v, &v);
        let rho_max = (mu * INVERTIBILITY_BOUND / c.sqrt()).min(opts.rho_cap);
        for ((zi, ri), (ndi, ai)) in z
            .chunks_exact(d)
            .zip(r.chunks_exact(d))
            .zip(nd.iter_mut().zip(a2.iter_mut()))
        {
            let q2 = zi
                .iter()
                .zip(&p)
                .fold(0.0, |s, (a, b)| s + (a - b) * (a - b));
            *ndi = -q2;
            *ai = 2.0 * dot(ri, &v);
        }
        let rho = search.rho(&a2, c, &nd, rho_max, opts.rho_min);
        let r2 = rho * rho;
        for (((zi, ri), ndi), ei) in z
            .chunks_exact_mut(d)
            .zip(r.chunks_exact_mut(d))
            .zip(&nd)
            .zip(e2.iter_mut())
        {
            let k = exp_weight(r2 * ndi);
            for ((za, ra), va) in zi.iter_mut().zip(ri.iter_mut()).zip(&v) {
                let kv = k * va;
                *za += kv;
                *ra += kv;
            }
            *ei = dot(ri, ri);
        }
        out.centers.extend_from_slice(&p);
        out.vectors.extend_from_slice(&v);
        out.rhos.push(rho);
        out.safeties.push(mu);
    }
    out.max_errors.push(e2[argmax(&e2)].sqrt());
    out.rms_errors.push(rms(&e2));
    out.curve = z;
    out
}

/// The index of the first largest value (NumPy's `argmax` for values without NaN).
#[inline(always)]
fn argmax(e: &[f64]) -> usize {
    let mut best = 0;
    for (i, v) in e.iter().enumerate().skip(1) {
        if *v > e[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> GreedyOptions {
        GreedyOptions {
            tol: 1e-3,
            rho_min: 0.1,
            rho_cap: 3.0,
            n_grid: 24,
            n_refine: 12,
        }
    }

    /// A bent target and the straight source of the heuristic (d = 2, n = 100).
    fn curves() -> (Vec<f64>, Vec<f64>) {
        let n = 100;
        let (mut x, mut s) = (Vec::new(), Vec::new());
        for i in 0..n {
            let t = i as f64 / (n - 1) as f64;
            x.extend_from_slice(&[(1.0 - t) * (3.0 * t).cos(), (1.0 - t) * (3.0 * t).sin()]);
            s.extend_from_slice(&[1.0 - t, 0.0]);
        }
        (x, s)
    }

    #[test]
    fn matches_and_respects_the_bound() {
        let (x, s) = curves();
        let k = 80;
        let betas = vec![0.5; k];
        let mus = vec![0.8; k];
        let m = greedy_match(&x, &s, 2, &betas, &mus, &opts()).unwrap();
        assert_eq!(m.max_errors.len(), m.rhos.len() + 1);
        assert!(m.max_errors.last().unwrap() < &(0.1 * m.max_errors[0]));
        for j in 0..m.rhos.len() {
            let v = &m.vectors[2 * j..2 * j + 2];
            let bound = m.safeties[j] * INVERTIBILITY_BOUND;
            assert!(m.rhos[j] * dot(v, v).sqrt() <= bound * (1.0 + 1e-12));
            assert!(m.rhos[j] <= 3.0 * (1.0 + 1e-12) && m.rhos[j] > 0.0);
        }
        // the curve is the source moved by the chain: replay it translation by translation
        let mut z = s.clone();
        for j in 0..m.rhos.len() {
            let (p, v, rho) = (
                &m.centers[2 * j..2 * j + 2],
                &m.vectors[2 * j..2 * j + 2],
                m.rhos[j],
            );
            for zi in z.chunks_exact_mut(2) {
                let q2 = (zi[0] - p[0]).powi(2) + (zi[1] - p[1]).powi(2);
                let kk = (-(rho * rho) * q2).exp();
                zi[0] += kk * v[0];
                zi[1] += kk * v[1];
            }
        }
        for (a, b) in z.iter().zip(&m.curve) {
            assert!((a - b).abs() < 1e-12, "{a} {b}");
        }
    }

    #[test]
    fn the_avx2_build_gives_the_generic_builds_values() {
        let (x, s) = curves();
        let (betas, mus) = (vec![0.6; 60], vec![0.85; 60]);
        let o = opts();
        let a = greedy_match(&x, &s, 2, &betas, &mus, &o).unwrap();
        let problem = Problem {
            target: &x,
            source: &s,
            dim: 2,
            betas: &betas,
            mus: &mus,
            opts: o,
        };
        assert_eq!(a, run(&problem));
    }

    #[test]
    fn stops_at_the_tolerance() {
        let (x, _) = curves();
        let m = greedy_match(&x, &x, 2, &[0.5; 5], &[0.8; 5], &opts()).unwrap();
        assert!(m.stopped_early && m.rhos.is_empty() && m.max_errors == vec![0.0, 0.0]);
    }

    #[test]
    fn bad_inputs_name_the_argument() {
        let (x, s) = curves();
        let name = |r: Result<GreedyMatch>| match r {
            Err(CoreError::InvalidInput { name, .. }) => name,
            other => panic!("expected an input error, got {other:?}"),
        };
        let o = opts();
        assert_eq!(
            name(greedy_match(&x, &s[..10], 2, &[0.5], &[0.8], &o)),
            "source"
        );
        assert_eq!(
            name(greedy_match(&x[..3], &s[..3], 2, &[0.5], &[0.8], &o)),
            "target"
        );
        assert_eq!(name(greedy_match(&x, &s, 0, &[0.5], &[0.8], &o)), "dim");
        let mut bad = s.clone();
        bad[7] = f64::NAN;
        assert_eq!(
            name(greedy_match(&x, &bad, 2, &[0.5], &[0.8], &o)),
            "source"
        );
        assert_eq!(name(greedy_match(&x, &s, 2, &[0.0], &[0.8], &o)), "betas");
        assert_eq!(name(greedy_match(&x, &s, 2, &[0.5], &[1.0], &o)), "mus");
        assert_eq!(name(greedy_match(&x, &s, 2, &[0.5], &[], &o)), "mus");
        let o2 = GreedyOptions { n_grid: 0, ..o };
        assert_eq!(name(greedy_match(&x, &s, 2, &[0.5], &[0.8], &o2)), "n_grid");
        let o3 = GreedyOptions { rho_min: -1.0, ..o };
        assert_eq!(
            name(greedy_match(&x, &s, 2, &[0.5], &[0.8], &o3)),
            "rho_min"
        );
        let o4 = GreedyOptions {
            rho_cap: f64::NAN,
            ..o
        };
        assert_eq!(
            name(greedy_match(&x, &s, 2, &[0.5], &[0.8], &o4)),
            "rho_cap"
        );
        let o5 = GreedyOptions { tol: -1.0, ..o };
        assert_eq!(name(greedy_match(&x, &s, 2, &[0.5], &[0.8], &o5)), "tol");
    }

    #[test]
    fn exp_lanes_is_exp_weight() {
        let mut t = -1e-300;
        while t > -800.0 {
            let xs: [f64; W] = std::array::from_fn(|l| [t, 0.5 * t, 0.0, 2.0 * t][l % 4]);
            for (e, x) in exp_lanes(&xs).iter().zip(xs) {
                let want = if x >= EXP_FLOOR { exp_weight(x) } else { 0.0 };
                assert_eq!(e.to_bits(), want.to_bits(), "{x}");
            }
            t *= 1.001;
            t -= 1e-3;
        }
    }

    #[test]
    fn the_fine_grid_starts_on_a_coarse_point() {
        // what lets `Search::rho` take the fine grid's first gain from the coarse one
        let o = opts();
        let s = Search::new(&o);
        let (mut grid, mut fine) = (vec![0.0; o.n_grid], vec![0.0; o.n_refine]);
        for (lo, hi) in [(0.1, 3.0), (1e-3, 0.2), (0.05, 0.1), (2.9, 3.0), (0.7, 0.7)] {
            log_grid(lo, hi, &s.unit_grid, &mut grid);
            for i in 0..grid.len() {
                let a = grid[i.saturating_sub(1)];
                log_grid(
                    a,
                    grid[(i + 1).min(grid.len() - 1)],
                    &s.unit_fine,
                    &mut fine,
                );
                assert_eq!(fine[0].to_bits(), a.to_bits());
            }
        }
    }

    #[test]
    fn unit_grid_is_numpys_linspace() {
        assert_eq!(unit_grid(1), vec![0.0]);
        assert_eq!(unit_grid(3), vec![0.0, 0.5, 1.0]);
        assert!(unit_grid(0).is_empty());
    }
}
