//! The SEDS training objective J(θ) and its analytic gradient (the compiled twin of
//! `dsmotion.learners.seds.objective.SEDSObjective`, which stays the NumPy reference).
//!
//! θ holds, per component k, α_k (π = softmax(α)), μ_k and the lower triangles L_k, B_k, C_k
//! (strictly lower) and, for the likelihood only, M_k, with Σ_k = L_kL_kᵀ + ε_Σ I,
//! A_k = −(B_kB_kᵀ + ε_A I) + (C_k − C_kᵀ), S_k = M_kM_kᵀ + ε_S I, so A_k + A_kᵀ ≺ 0 and the
//! model f(x) = Σ_k h_k(x) A_k x is globally asymptotically stable for every θ
//! (Khansari-Zadeh & Billard 2011, T-RO 27(5), Thm. 1 and Eq. 16; Ahonen 2018, Eq. 3.16–3.19).
//! Layout (component-major inside each block): α (K), μ (K·d), L (K·t), B (K·t), C (K·s),
//! M (K·t), t = d(d+1)/2, s = d(d−1)/2, triangles row by row (NumPy's `tril_indices`).
//!
//! The objectives, with normalised point weights w_i (Σ w_i = 1):
//! * likelihood: J = −Σ_i w_i log p(x_i, ẋ_i) of the joint mixture, whose component k is
//!   N(x; μ_k, Σ_k) N(ẋ; A_k x, S_k) (Eq. 3.2–3.3: the joint Gaussian with mean [μ; Aμ] and
//!   covariance [[Σ, ΣAᵀ], [AΣ, AΣAᵀ + S]] factorises so);
//! * mse: J = Σ_i w_i ‖f(x_i) − ẋ_i‖² (T-RO 2011, Eq. 16 without its ½);
//! * seds_error: J = Σ_i w_i √(r(1 − c_i)² + q‖f_i − ẋ_i‖²/‖ẋ_i‖² + τ²) − τ,
//!   c_i = ẋ_iᵀf_i/(‖ẋ_i‖(‖f_i‖ + η)), r = 0.6, q = 0.4, η = 10⁻¹² (T-RO 2011, Eq. 23, smoothed
//!   by τ; points with ẋ_i = 0 get weight 0).
//!
//! Optionally the convergence regulariser R = (μ_R/m) Σ_j (far_j max(0, λ_j − ρ_j)/λ_j)² is
//! added, ρ_j = −u_jᵀf(u_j)/‖u_j‖² the contraction rate of V = ½‖x‖² at the rate point u_j and
//! λ_j = λ·scale_j.
//!
//! Per call the K Cholesky factors of Σ_k (and S_k) are formed and inverted by triangular
//! substitution (O(K d³), no general inverse); each point's log-weights
//! ℓ_k = log π_k − ½ log|Σ_k| − ½‖R_k⁻¹(x − μ_k)‖² (− ½ log|S_k| − ½‖R_{S,k}⁻¹(ẋ − A_kx)‖²)
//! are normalised by log-sum-exp, and the reverse pass accumulates, per component, the moments
//! Σ_i W_ik [1, e, eeᵀ] (e = x − μ_k, W = ∂J/∂ℓ) and ∂J/∂A_k, from which ∂J/∂θ follows in
//! O(K d³): ∂J/∂Σ = −½ w P + ½ P E P (P = Σ⁻¹), ∂J/∂μ = P Σ_i W_i e_i, ∂J/∂L = 2 (∂J/∂Σ) L,
//! ∂J/∂B = −(G_A + G_Aᵀ) B, ∂J/∂C = G_A − G_Aᵀ. The points are taken in blocks of [`BLOCK`],
//! each with its own partial sums added in block order, so the result is the same for any
//! number of threads (the blocks run as tasks of the persistent [`crate::pool`]). A call allocates
//! nothing, on one thread or, once the pool's workers exist, on several.

use crate::check;
use crate::error::{CoreError, Result};
use crate::pool;

const LOG_2PI: f64 = 1.837_877_066_409_345_5;
/// Points per block of partial sums.
pub const BLOCK: usize = 128;

/// Which J the kernel computes (module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Objective {
    Likelihood,
    Mse,
    SedsError,
}

impl Objective {
    /// `"likelihood"`, `"mse"` or `"seds_error"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "likelihood" => Ok(Self::Likelihood),
            "mse" => Ok(Self::Mse),
            "seds_error" => Ok(Self::SedsError),
            _ => Err(CoreError::param(
                "objective",
                format!("{name:?} (must be one of \"likelihood\", \"mse\", \"seds_error\")"),
            )),
        }
    }
}

/// The convergence regulariser's points (m·d, row-major), mask, per-point scale of λ, λ, μ_R.
#[derive(Clone, Debug, Default)]
pub struct RateSpec {
    pub points: Vec<f64>,
    pub far: Option<Vec<f64>>,
    pub scale: Option<Vec<f64>>,
    pub min_rate: f64,
    pub rate_weight: f64,
}

/// Everything the objective depends on besides θ (normalised units, goal at 0).
#[derive(Clone, Debug)]
pub struct SedsObjectiveSpec {
    /// Positions, n·d row-major.
    pub x: Vec<f64>,
    /// Velocities, n·d row-major.
    pub v: Vec<f64>,
    pub dim: usize,
    pub n_components: usize,
    pub objective: Objective,
    /// Non-negative point weights (n), normalised here; None: uniform.
    pub weights: Option<Vec<f64>>,
    pub eps_a: f64,
    pub eps_sigma: f64,
    pub eps_s: f64,
    pub tau: f64,
    pub rate: Option<RateSpec>,
}

/// Where each block of θ starts, and its length.
#[derive(Clone, Debug)]
pub struct ThetaLayout {
    pub mu: usize,
    pub l: usize,
    pub b: usize,
    pub c: usize,
    /// Start of M (likelihood only).
    pub m: Option<usize>,
    pub size: usize,
}

/// Small dimensions get their own compiled loops (the loops over d unroll); others share one.
trait Dim: Copy + Send + Sync {
    fn get(self) -> usize;
}
#[derive(Clone, Copy)]
struct Fixed<const D: usize>;
impl<const D: usize> Dim for Fixed<D> {
    #[inline(always)]
    fn get(self) -> usize {
        D
    }
}
#[derive(Clone, Copy)]
struct Dyn(usize);
impl Dim for Dyn {
    #[inline(always)]
    fn get(self) -> usize {
        self.0
    }
}

/// The data in point-major layout, and the rate points.
struct Data {
    objective: Objective,
    k: usize,
    d: usize,
    n: usize,
    x: Vec<f64>,
    v: Vec<f64>,
    w: Vec<f64>,
    /// ẋ/‖ẋ‖ and 1/‖ẋ‖² (0 where ẋ = 0), seds_error only.
    vhat: Vec<f64>,
    inv_v2: Vec<f64>,
    /// the same by coordinate (d arrays of n) for the blocked path
    x_soa: Vec<f64>,
    v_soa: Vec<f64>,
    vhat_soa: Vec<f64>,
    /// the normalised weights of all the points given (the arrays above hold the points whose
    /// weight is > 0: the others add exactly 0)
    w_all: Vec<f64>,
    tau: f64,
    rate: Option<RateData>,
    /// whether the blocked structure-of-arrays path is used (d <= MAX_SOA_DIM)
    soa: bool,
}

struct RateData {
    /// the rate points with far_j != 0 (the others add exactly 0), and by coordinate
    u: Vec<f64>,
    u_soa: Vec<f64>,
    /// m, the number of rate points given
    m_all: usize,
    inv_u2: Vec<f64>,
    far: Vec<f64>,
    /// λ_j = λ·scale_j
    lam: Vec<f64>,
    /// μ_R / m
    c: f64,
}

/// The model's matrices at the current θ (dense d×d, row-major, per component).
struct Params {
    pri: Vec<f64>,
    /// ℓ constants of the data points and of the rate points
    cst: Vec<f64>,
    cst_u: Vec<f64>,
    mu: Vec<f64>,
    lf: Vec<f64>,
    bf: Vec<f64>,
    mf: Vec<f64>,
    /// R⁻¹ with Σ = R Rᵀ (lower), and the same of S
    t: Vec<f64>,
    ts: Vec<f64>,
    a: Vec<f64>,
    work: Vec<f64>,
}

/// Partial sums of a block (or the total), and the block's per-point scratch.
struct Acc {
    j: f64,
    wk: Vec<f64>,
    wkd: Vec<f64>,
    se: Vec<f64>,
    /// Σ W e eᵀ, packed lower triangle (t per component)
    see: Vec<f64>,
    ga: Vec<f64>,
    srx: Vec<f64>,
    srr: Vec<f64>,
    ell: Vec<f64>,
    h: Vec<f64>,
    e: Vec<f64>,
    y: Vec<f64>,
    f: Vec<f64>,
    g: Vec<f64>,
    /// blocked path: K × BLOCK logits and responsibilities, per-point columns
    kb1: Vec<f64>,
    kb2: Vec<f64>,
    pb: Vec<f64>,
}

impl Acc {
    fn new(k: usize, d: usize, blocked: bool) -> Self {
        let t = d * (d + 1) / 2;
        let (kb, pb) = if blocked {
            (k * BLOCK, (2 * d + 3) * BLOCK)
        } else {
            (0, 0)
        };
        Self {
            kb1: vec![0.0; kb],
            kb2: vec![0.0; kb],
            pb: vec![0.0; pb],
            j: 0.0,
            wk: vec![0.0; k],
            wkd: vec![0.0; k],
            se: vec![0.0; k * d],
            see: vec![0.0; k * t],
            ga: vec![0.0; k * d * d],
            srx: vec![0.0; k * d * d],
            srr: vec![0.0; k * t],
            ell: vec![0.0; k],
            h: vec![0.0; k],
            e: vec![0.0; k * d],
            y: vec![0.0; k * d],
            f: vec![0.0; d],
            g: vec![0.0; d],
        }
    }

    fn reset(&mut self) {
        self.j = 0.0;
        for s in [
            &mut self.wk,
            &mut self.wkd,
            &mut self.se,
            &mut self.see,
            &mut self.ga,
            &mut self.srx,
            &mut self.srr,
        ] {
            s.fill(0.0);
        }
    }

    fn add(&mut self, o: &Acc) {
        self.j += o.j;
        for (s, t) in [
            (&mut self.wk, &o.wk),
            (&mut self.wkd, &o.wkd),
            (&mut self.se, &o.se),
            (&mut self.see, &o.see),
            (&mut self.ga, &o.ga),
            (&mut self.srx, &o.srx),
            (&mut self.srr, &o.srr),
        ] {
            for (a, b) in s.iter_mut().zip(t.iter()) {
                *a += b;
            }
        }
    }
}

struct Block {
    rate: bool,
    start: usize,
    end: usize,
    acc: Acc,
}

/// The SEDS objective of one problem: [`SedsObjectiveKernel::value_and_grad`] evaluates J(θ)
/// and ∇J(θ) with the scratch the kernel owns.
pub struct SedsObjectiveKernel {
    data: Data,
    layout: ThetaLayout,
    eps_a: f64,
    eps_sigma: f64,
    eps_s: f64,
    tril: Vec<(usize, usize)>,
    stril: Vec<(usize, usize)>,
    params: Params,
    blocks: Vec<Block>,
    total: Acc,
    /// the blocked path runs its AVX2 build (same bits, [`SedsObjectiveKernel::set_simd`])
    simd: bool,
}

fn check_len(name: &str, v: &[f64], want: usize, what: &str) -> Result<()> {
    if v.len() != want {
        return Err(CoreError::param(
            name,
            format!("has {} values, expected {what} = {want}", v.len()),
        ));
    }
    Ok(())
}

fn positive(name: &str, v: f64) -> Result<f64> {
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err(CoreError::param(name, format!("is {v} (must be > 0)")))
    }
}

/// The normalised weights (0 where ẋ = 0 for seds_error), ẋ/‖ẋ‖ and 1/‖ẋ‖².
fn point_weights(spec: &SedsObjectiveSpec, n: usize) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let d = spec.dim;
    let mut w = match &spec.weights {
        None => vec![1.0; n],
        Some(w) => {
            check_len("weights", w, n, "n")?;
            if let Some(i) = w.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(CoreError::param(
                    "weights",
                    format!("entry {i} is {} (must be finite and >= 0)", w[i]),
                ));
            }
            w.clone()
        }
    };
    let (mut vhat, mut inv_v2) = (Vec::new(), Vec::new());
    if spec.objective == Objective::SedsError {
        vhat = vec![0.0; n * d];
        inv_v2 = vec![0.0; n];
        for i in 0..n {
            let vi = &spec.v[i * d..(i + 1) * d];
            let nv = vi.iter().map(|a| a * a).sum::<f64>().sqrt();
            if nv == 0.0 {
                w[i] = 0.0;
            } else {
                for a in 0..d {
                    vhat[i * d + a] = vi[a] / nv;
                }
                inv_v2[i] = 1.0 / (nv * nv);
            }
        }
    }
    let total: f64 = w.iter().sum();
    if !(total > 0.0 && total.is_finite()) {
        return Err(CoreError::param(
            "weights",
            "no usable training point (every weight is zero; are all velocities zero?)",
        ));
    }
    w.iter_mut().for_each(|x| *x /= total);
    Ok((w, vhat, inv_v2))
}

/// Row-major (n, d) → d arrays of n.
fn to_soa(rows: &[f64], d: usize) -> Vec<f64> {
    let n = rows.len() / d;
    let mut out = vec![0.0; rows.len()];
    for i in 0..n {
        for a in 0..d {
            out[a * n + i] = rows[i * d + a];
        }
    }
    out
}

fn rate_data(spec: &SedsObjectiveSpec, d: usize) -> Result<Option<RateData>> {
    let Some(r) = &spec.rate else {
        return Ok(None);
    };
    if r.points.len() % d != 0 {
        return Err(CoreError::param(
            "rate_points",
            format!("has {} values, not a multiple of d = {d}", r.points.len()),
        ));
    }
    let m = r.points.len() / d;
    for (name, v) in [("min_rate", r.min_rate), ("rate_weight", r.rate_weight)] {
        if !v.is_finite() {
            return Err(CoreError::param(name, format!("is {v} (must be finite)")));
        }
    }
    if m == 0 || !(r.min_rate > 0.0 && r.rate_weight > 0.0) {
        return Ok(None);
    }
    check::finite("rate_points", &r.points)?;
    let mut inv_u2 = vec![0.0; m];
    for j in 0..m {
        let n2: f64 = r.points[j * d..(j + 1) * d].iter().map(|a| a * a).sum();
        if !(n2 > 0.0) {
            return Err(CoreError::param(
                format!("rate_points[{j}]"),
                "is the goal (a rate point must be away from 0)",
            ));
        }
        inv_u2[j] = 1.0 / n2;
    }
    let far = r.far.clone().unwrap_or_else(|| vec![1.0; m]);
    check_len("far", &far, m, "m")?;
    check::finite("far", &far)?;
    let scale = r.scale.clone().unwrap_or_else(|| vec![1.0; m]);
    check_len("rate_scale", &scale, m, "m")?;
    if let Some(i) = scale.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
        return Err(CoreError::param(
            "rate_scale",
            format!("entry {i} is {} (must be finite and > 0)", scale[i]),
        ));
    }
    // the points with far_j = 0 add exactly 0: left out
    let keep: Vec<usize> = (0..m).filter(|&j| far[j] != 0.0).collect();
    let u: Vec<f64> = keep
        .iter()
        .flat_map(|&j| r.points[j * d..(j + 1) * d].iter().copied())
        .collect();
    Ok(Some(RateData {
        u_soa: to_soa(&u, d),
        u,
        m_all: m,
        inv_u2: keep.iter().map(|&j| inv_u2[j]).collect(),
        far: keep.iter().map(|&j| far[j]).collect(),
        lam: keep.iter().map(|&j| r.min_rate * scale[j]).collect(),
        c: r.rate_weight / m as f64,
    }))
}

impl SedsObjectiveKernel {
    /// Validates the problem and preallocates everything a call needs.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] naming the argument: lengths that do not match n·d,
    /// non-finite data, negative weights or all weights zero, ε_Σ, ε_S (likelihood) or τ
    /// (seds_error) not > 0, ε_A < 0, a rate point at the goal, a scale not > 0.
    pub fn new(spec: &SedsObjectiveSpec) -> Result<Self> {
        let (d, k) = (spec.dim, spec.n_components);
        if d == 0 {
            return Err(CoreError::param("dim", "must be at least 1"));
        }
        if k == 0 {
            return Err(CoreError::param("n_components", "must be at least 1"));
        }
        if spec.x.len() % d != 0 || spec.x.is_empty() {
            return Err(CoreError::param(
                "X",
                format!("has {} values, expected n·d with n >= 1", spec.x.len()),
            ));
        }
        let n = spec.x.len() / d;
        check_len("V", &spec.v, n * d, "n·d")?;
        check::finite("X", &spec.x)?;
        check::finite("V", &spec.v)?;
        positive("eps_sigma", spec.eps_sigma)?;
        if !(spec.eps_a >= 0.0 && spec.eps_a.is_finite()) {
            return Err(CoreError::param(
                "eps_a",
                format!("is {} (must be >= 0)", spec.eps_a),
            ));
        }
        let lik = spec.objective == Objective::Likelihood;
        if lik {
            positive("eps_s", spec.eps_s)?;
        }
        if spec.objective == Objective::SedsError {
            positive("tau", spec.tau)?;
        }
        let (w_all, vhat_all, inv_v2_all) = point_weights(spec, n)?;
        let rate = rate_data(spec, d)?;
        let soa = d <= soa::MAX_SOA_DIM;
        // the points of weight 0 add exactly 0 to J and ∇J: left out
        let keep: Vec<usize> = (0..n).filter(|&i| w_all[i] > 0.0).collect();
        let rows = |src: &[f64]| -> Vec<f64> {
            keep.iter()
                .flat_map(|&i| src[i * d..(i + 1) * d].iter().copied())
                .collect()
        };
        let (x, v) = (rows(&spec.x), rows(&spec.v));
        let vhat = if vhat_all.is_empty() {
            Vec::new()
        } else {
            rows(&vhat_all)
        };
        let w: Vec<f64> = keep.iter().map(|&i| w_all[i]).collect();
        let inv_v2 = if inv_v2_all.is_empty() {
            Vec::new()
        } else {
            keep.iter().map(|&i| inv_v2_all[i]).collect()
        };
        let n_used = keep.len();
        let (t, s) = (d * (d + 1) / 2, d * (d - 1) / 2);
        let mu = k;
        let l = mu + k * d;
        let b = l + k * t;
        let c = b + k * t;
        let (m, size) = if lik {
            (Some(c + k * s), c + k * s + k * t)
        } else {
            (None, c + k * s)
        };
        let tril = (0..d).flat_map(|a| (0..=a).map(move |b| (a, b))).collect();
        let stril = (0..d).flat_map(|a| (0..a).map(move |b| (a, b))).collect();
        let mut blocks = Vec::new();
        let mut push = |rate: bool, len: usize| {
            for start in (0..len).step_by(BLOCK) {
                blocks.push(Block {
                    rate,
                    start,
                    end: (start + BLOCK).min(len),
                    acc: Acc::new(k, d, soa),
                });
            }
        };
        push(false, n_used);
        if let Some(r) = &rate {
            push(true, r.lam.len());
        }
        let dd = k * d * d;
        Ok(Self {
            data: Data {
                objective: spec.objective,
                k,
                d,
                n: n_used,
                x_soa: to_soa(&x, d),
                v_soa: to_soa(&v, d),
                vhat_soa: to_soa(&vhat, d),
                x,
                v,
                w,
                vhat,
                inv_v2,
                w_all,
                tau: spec.tau,
                rate,
                soa,
            },
            layout: ThetaLayout {
                mu,
                l,
                b,
                c,
                m,
                size,
            },
            eps_a: spec.eps_a,
            eps_sigma: spec.eps_sigma,
            eps_s: spec.eps_s,
            tril,
            stril,
            params: Params {
                pri: vec![0.0; k],
                cst: vec![0.0; k],
                cst_u: vec![0.0; k],
                mu: vec![0.0; k * d],
                lf: vec![0.0; dd],
                bf: vec![0.0; dd],
                mf: vec![0.0; dd],
                t: vec![0.0; dd],
                ts: vec![0.0; dd],
                a: vec![0.0; dd],
                work: vec![0.0; 6 * d * d],
            },
            blocks,
            total: Acc::new(k, d, false),
            simd: soa::has_avx2(),
        })
    }

    /// The length of θ.
    pub fn size(&self) -> usize {
        self.layout.size
    }

    /// Where θ's blocks start.
    pub fn layout(&self) -> &ThetaLayout {
        &self.layout
    }

    /// n, the number of training points.
    pub fn n_points(&self) -> usize {
        self.data.w_all.len()
    }

    /// m, the number of rate points in use (0: no regulariser).
    pub fn n_rate_points(&self) -> usize {
        self.data.rate.as_ref().map_or(0, |r| r.m_all)
    }

    /// The normalised point weights.
    pub fn weights(&self) -> &[f64] {
        &self.data.w_all
    }

    /// J(θ), with ∇J(θ) written to `grad` (length [`Self::size`]), on `threads` threads
    /// (1: the calling thread; the result does not depend on it). J = +∞ (and `grad` = 0) where
    /// some Σ_k or S_k is not numerically positive definite (entries of L or M ~ 10⁸ √ε), so a
    /// line search backs off.
    ///
    /// # Errors
    /// [`CoreError::InvalidInput`] when `theta` or `grad` has the wrong length or `theta` a
    /// non-finite entry.
    pub fn value_and_grad(
        &mut self,
        theta: &[f64],
        grad: &mut [f64],
        threads: usize,
    ) -> Result<f64> {
        let size = self.layout.size;
        if theta.len() != size {
            return Err(CoreError::input(
                "theta",
                format!("has {} values, expected {size}", theta.len()),
            ));
        }
        if grad.len() != size {
            return Err(CoreError::input(
                "grad",
                format!("has {} values, expected {size}", grad.len()),
            ));
        }
        if let Some(i) = theta.iter().position(|x| !x.is_finite()) {
            return Err(CoreError::input(
                "theta",
                format!("entry {i} is {} (must be finite)", theta[i]),
            ));
        }
        if !self.update_params(theta) {
            grad.fill(0.0);
            return Ok(f64::INFINITY);
        }
        match (self.data.d, self.data.soa) {
            (1, true) => self.run_soa::<1>(threads),
            (2, true) => self.run_soa::<2>(threads),
            (3, true) => self.run_soa::<3>(threads),
            (4, true) => self.run_soa::<4>(threads),
            _ => self.run_points(threads),
        }
        self.total.reset();
        for b in &self.blocks {
            self.total.add(&b.acc);
        }
        let mut value = self.total.j;
        if self.data.objective == Objective::SedsError {
            value -= self.data.tau;
        }
        self.gradient(grad);
        Ok(value)
    }

    /// Whether the blocked path (d <= 4) runs its AVX2 build where the CPU has AVX2 (the
    /// default); the values and gradients are the same bits either way (tested). Returns
    /// whether it does now.
    pub fn set_simd(&mut self, on: bool) -> bool {
        self.simd = on && soa::has_avx2();
        self.simd
    }

    /// The blocked path for d = D.
    fn run_soa<const D: usize>(&mut self, threads: usize) {
        let (data, prm, simd) = (&self.data, &self.params, self.simd);
        let work = move |blocks: &mut [Block]| {
            for blk in blocks {
                blk.acc.reset();
                if blk.start == blk.end {
                    continue;
                }
                let (s, e, acc) = (blk.start, blk.end, &mut blk.acc);
                match (&data.rate, blk.rate) {
                    (Some(r), true) => run_block::<D>(simd, data, Some(r), prm, s, e, acc),
                    (_, true) => {}
                    _ => run_block::<D>(simd, data, None, prm, s, e, acc),
                }
            }
        };
        split(&mut self.blocks, threads, work);
    }

    /// The point-by-point path.
    fn run_points(&mut self, threads: usize) {
        match self.data.d {
            1 => self.run(Fixed::<1>, threads),
            2 => self.run(Fixed::<2>, threads),
            3 => self.run(Fixed::<3>, threads),
            4 => self.run(Fixed::<4>, threads),
            d => self.run(Dyn(d), threads),
        }
    }

    fn run<Dm: Dim>(&mut self, dm: Dm, threads: usize) {
        let (data, prm) = (&self.data, &self.params);
        split(&mut self.blocks, threads, move |b: &mut [Block]| {
            run_blocks(dm, data, prm, b)
        });
    }

    /// The model's matrices at θ; false where a Cholesky factorisation breaks down.
    fn update_params(&mut self, theta: &[f64]) -> bool {
        let (k, d) = (self.data.k, self.data.d);
        let lik = self.data.objective == Objective::Likelihood;
        let lay = &self.layout;
        let p = &mut self.params;
        let alpha = &theta[..k];
        let amax = alpha.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let ssum: f64 = alpha.iter().map(|a| (a - amax).exp()).sum();
        let lsum = ssum.ln();
        p.mu.copy_from_slice(&theta[lay.mu..lay.mu + k * d]);
        let (t, s) = (self.tril.len(), self.stril.len());
        let dd = d * d;
        let (sig, rest) = p.work.split_at_mut(dd);
        let cfull = &mut rest[..dd];
        for c in 0..k {
            p.pri[c] = (alpha[c] - amax).exp() / ssum;
            let logpi = alpha[c] - amax - lsum;
            let lf = &mut p.lf[c * dd..(c + 1) * dd];
            let bf = &mut p.bf[c * dd..(c + 1) * dd];
            unpack_tri(&theta[lay.l + c * t..], &self.tril, d, lf);
            unpack_tri(&theta[lay.b + c * t..], &self.tril, d, bf);
            gram(lf, d, self.eps_sigma, sig);
            let Some(logdet_x) = chol_inverse(sig, d, &mut p.t[c * dd..(c + 1) * dd]) else {
                return false;
            };
            // A = (C − Cᵀ) − (B Bᵀ + ε_A I)
            cfull.fill(0.0);
            for (j, &(a, b)) in self.stril.iter().enumerate() {
                let v = theta[lay.c + c * s + j];
                cfull[a * d + b] = v;
                cfull[b * d + a] = -v;
            }
            let am = &mut p.a[c * dd..(c + 1) * dd];
            gram(bf, d, self.eps_a, am);
            for (x, y) in am.iter_mut().zip(cfull.iter()) {
                *x = y - *x;
            }
            p.cst_u[c] = logpi - 0.5 * logdet_x;
            p.cst[c] = p.cst_u[c];
            if let (true, Some(mo)) = (lik, lay.m) {
                let mf = &mut p.mf[c * dd..(c + 1) * dd];
                unpack_tri(&theta[mo + c * t..], &self.tril, d, mf);
                gram(mf, d, self.eps_s, sig);
                let Some(logdet_s) = chol_inverse(sig, d, &mut p.ts[c * dd..(c + 1) * dd]) else {
                    return false;
                };
                p.cst[c] = logpi - 0.5 * (logdet_x + logdet_s) - d as f64 * LOG_2PI;
            }
        }
        true
    }

    /// ∇J from the summed moments (module documentation).
    fn gradient(&mut self, grad: &mut [f64]) {
        let (k, d) = (self.data.k, self.data.d);
        let dd = d * d;
        let lay = &self.layout;
        let (t, s) = (self.tril.len(), self.stril.len());
        let acc = &self.total;
        let p = &mut self.params;
        let wsum: f64 = acc.wk.iter().sum();
        let (pm, rest) = p.work.split_at_mut(dd);
        let (em, rest) = rest.split_at_mut(dd);
        let (tmp, rest) = rest.split_at_mut(dd);
        let (gs, rest) = rest.split_at_mut(dd);
        let ga = &mut rest[..dd];
        for c in 0..k {
            grad[c] = acc.wk[c] - p.pri[c] * wsum;
            let tc = &p.t[c * dd..(c + 1) * dd];
            // P = Tᵀ T; ∂J/∂μ = P Σ W e
            gram_t(tc, d, pm);
            for a in 0..d {
                grad[lay.mu + c * d + a] = (0..d).map(|b| pm[a * d + b] * acc.se[c * d + b]).sum();
            }
            unpack_sym(&acc.see[c * t..(c + 1) * t], d, em);
            // ∂J/∂Σ = −½ w P + ½ P E P
            sandwich(pm, em, d, tmp, gs);
            for (g, pv) in gs.iter_mut().zip(pm.iter()) {
                *g = 0.5 * *g - 0.5 * acc.wk[c] * pv;
            }
            tri_grad(
                gs,
                &p.lf[c * dd..],
                &self.tril,
                d,
                &mut grad[lay.l + c * t..],
            );
            ga.copy_from_slice(&acc.ga[c * dd..(c + 1) * dd]);
            if let Some(mo) = lay.m {
                // likelihood: ∂ℓ/∂A = Q r xᵀ, ∂J/∂S = −½ w Q + ½ Q (Σ W r rᵀ) Q
                gram_t(&p.ts[c * dd..(c + 1) * dd], d, pm);
                for a in 0..d {
                    for b in 0..d {
                        ga[a * d + b] += (0..d)
                            .map(|e| pm[a * d + e] * acc.srx[c * dd + e * d + b])
                            .sum::<f64>();
                    }
                }
                unpack_sym(&acc.srr[c * t..(c + 1) * t], d, em);
                sandwich(pm, em, d, tmp, gs);
                for (g, qv) in gs.iter_mut().zip(pm.iter()) {
                    *g = 0.5 * *g - 0.5 * acc.wkd[c] * qv;
                }
                tri_grad(gs, &p.mf[c * dd..], &self.tril, d, &mut grad[mo + c * t..]);
            }
            // ∂J/∂B = −(G_A + G_Aᵀ) B (stored through tri_grad's factor 2 on the symmetric part)
            for a in 0..d {
                for b in 0..=a {
                    let v = -0.5 * (ga[a * d + b] + ga[b * d + a]);
                    tmp[a * d + b] = v;
                    tmp[b * d + a] = v;
                }
            }
            tri_grad(
                tmp,
                &p.bf[c * dd..],
                &self.tril,
                d,
                &mut grad[lay.b + c * t..],
            );
            for (j, &(a, b)) in self.stril.iter().enumerate() {
                grad[lay.c + c * s + j] = ga[a * d + b] - ga[b * d + a];
            }
        }
    }
}

/// [`soa::block`], in its AVX2 build when `simd` (set only where the CPU has AVX2).
#[inline(always)]
fn run_block<const D: usize>(
    simd: bool,
    data: &Data,
    rate: Option<&RateData>,
    prm: &Params,
    s: usize,
    e: usize,
    acc: &mut Acc,
) {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: the one requirement of calling a `#[target_feature(enable = "avx2")]`
        // function is that the CPU running it has AVX2: `simd` is set only after detecting it.
        #[allow(unsafe_code)]
        return unsafe { soa::block_avx2::<D>(data, rate, prm, s, e, acc) };
    }
    let _ = simd;
    soa::block::<D>(data, rate, prm, s, e, acc)
}

/// `work` over the blocks on up to `threads` threads of the persistent [`crate::pool`] (1: this
/// thread): each block (or run of blocks, when there are more than [`pool::MAX_PARTS`]) is one
/// task, taken by whichever thread is free. A block's partial sums depend only on its points,
/// and the caller adds them in block order, so the result does not depend on the threads.
fn split<F: Fn(&mut [Block]) + Sync>(blocks: &mut [Block], threads: usize, work: F) {
    pool::for_each_part(blocks, pool::MAX_PARTS, threads, |_, part| work(part));
}

/// Dense lower-triangular F (d×d) from its packed row-by-row lower triangle.
fn unpack_tri(packed: &[f64], tril: &[(usize, usize)], d: usize, out: &mut [f64]) {
    out[..d * d].fill(0.0);
    for (j, &(a, b)) in tril.iter().enumerate() {
        out[a * d + b] = packed[j];
    }
}

/// Dense symmetric matrix from its packed lower triangle.
fn unpack_sym(packed: &[f64], d: usize, out: &mut [f64]) {
    let mut j = 0;
    for a in 0..d {
        for b in 0..=a {
            out[a * d + b] = packed[j];
            out[b * d + a] = packed[j];
            j += 1;
        }
    }
}

/// F Fᵀ + ε I for lower-triangular F.
fn gram(f: &[f64], d: usize, eps: f64, out: &mut [f64]) {
    for a in 0..d {
        for b in 0..=a {
            let mut v: f64 = (0..=b).map(|c| f[a * d + c] * f[b * d + c]).sum();
            if a == b {
                v += eps;
            }
            out[a * d + b] = v;
            out[b * d + a] = v;
        }
    }
}

/// Tᵀ T for lower-triangular T (= Σ⁻¹ when T = R⁻¹, Σ = R Rᵀ).
fn gram_t(t: &[f64], d: usize, out: &mut [f64]) {
    for a in 0..d {
        for b in 0..=a {
            let v: f64 = (a..d).map(|c| t[c * d + a] * t[c * d + b]).sum();
            out[a * d + b] = v;
            out[b * d + a] = v;
        }
    }
}

/// out = P E P (P, E symmetric), with `tmp` = E P.
fn sandwich(p: &[f64], e: &[f64], d: usize, tmp: &mut [f64], out: &mut [f64]) {
    for a in 0..d {
        for b in 0..d {
            tmp[a * d + b] = (0..d).map(|c| e[a * d + c] * p[c * d + b]).sum();
        }
    }
    for a in 0..d {
        for b in 0..d {
            out[a * d + b] = (0..d).map(|c| p[a * d + c] * tmp[c * d + b]).sum();
        }
    }
}

/// The gradient of a lower-triangular factor F of F Fᵀ: the lower triangle of 2 G F, G = ∂J/∂(F Fᵀ)
/// symmetric.
fn tri_grad(g: &[f64], f: &[f64], tril: &[(usize, usize)], d: usize, out: &mut [f64]) {
    for (j, &(a, b)) in tril.iter().enumerate() {
        out[j] = 2.0 * (b..d).map(|c| g[a * d + c] * f[c * d + b]).sum::<f64>();
    }
}

/// Cholesky Σ = R Rᵀ (Σ overwritten) and T = R⁻¹ by forward substitution; log|Σ|, or None
/// when a pivot is not positive.
fn chol_inverse(sig: &mut [f64], d: usize, t: &mut [f64]) -> Option<f64> {
    let mut logdet = 0.0;
    for j in 0..d {
        let mut diag = sig[j * d + j];
        for c in 0..j {
            diag -= sig[j * d + c] * sig[j * d + c];
        }
        if !(diag > 0.0 && diag.is_finite()) {
            return None;
        }
        let r = diag.sqrt();
        sig[j * d + j] = r;
        logdet += 2.0 * r.ln();
        for i in j + 1..d {
            let mut v = sig[i * d + j];
            for c in 0..j {
                v -= sig[i * d + c] * sig[j * d + c];
            }
            sig[i * d + j] = v / r;
        }
    }
    t[..d * d].fill(0.0);
    for j in 0..d {
        t[j * d + j] = 1.0 / sig[j * d + j];
        for i in j + 1..d {
            let v: f64 = (j..i).map(|c| sig[i * d + c] * t[c * d + j]).sum();
            t[i * d + j] = -v / sig[i * d + i];
        }
    }
    Some(logdet)
}

fn run_blocks<Dm: Dim>(dm: Dm, data: &Data, prm: &Params, blocks: &mut [Block]) {
    for blk in blocks {
        blk.acc.reset();
        if blk.rate {
            if let Some(r) = &data.rate {
                for j in blk.start..blk.end {
                    if r.far[j] == 0.0 {
                        continue;
                    }
                    let u = &r.u[j * dm.get()..(j + 1) * dm.get()];
                    let loss = |f: &[f64], g: &mut [f64]| rate_loss(dm, r, j, u, f, g);
                    regression_point(dm, data.k, prm, &prm.cst_u, u, loss, &mut blk.acc);
                }
            }
            continue;
        }
        let d = dm.get();
        for i in blk.start..blk.end {
            let w = data.w[i];
            if w == 0.0 {
                continue;
            }
            let x = &data.x[i * d..(i + 1) * d];
            let v = &data.v[i * d..(i + 1) * d];
            match data.objective {
                Objective::Likelihood => likelihood_point(dm, data.k, prm, x, v, w, &mut blk.acc),
                Objective::Mse => {
                    let loss = |f: &[f64], g: &mut [f64]| mse_loss(dm, v, w, f, g);
                    regression_point(dm, data.k, prm, &prm.cst, x, loss, &mut blk.acc)
                }
                Objective::SedsError => {
                    let loss = |f: &[f64], g: &mut [f64]| error_loss(dm, data, i, f, g);
                    regression_point(dm, data.k, prm, &prm.cst, x, loss, &mut blk.acc)
                }
            }
        }
    }
}

/// e_k = x − μ_k and ℓ_k = cst_k − ½‖T_k e_k‖² for every component.
#[inline(always)]
fn x_logits<Dm: Dim>(
    dm: Dm,
    k: usize,
    prm: &Params,
    cst: &[f64],
    x: &[f64],
    e: &mut [f64],
    ell: &mut [f64],
) {
    let d = dm.get();
    let dd = d * d;
    for c in 0..k {
        let mu = &prm.mu[c * d..(c + 1) * d];
        let ec = &mut e[c * d..(c + 1) * d];
        for a in 0..d {
            ec[a] = x[a] - mu[a];
        }
        let tc = &prm.t[c * dd..(c + 1) * dd];
        let mut q = 0.0;
        for a in 0..d {
            let mut z = 0.0;
            for b in 0..=a {
                z += tc[a * d + b] * ec[b];
            }
            q += z * z;
        }
        ell[c] = cst[c] - 0.5 * q;
    }
}

/// h = softmax(ℓ) (log-sum-exp); returns (max ℓ, Σ exp(ℓ − max)).
#[inline(always)]
fn softmax(ell: &[f64], h: &mut [f64]) -> (f64, f64) {
    let mx = ell.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut tot = 0.0;
    for (hk, &l) in h.iter_mut().zip(ell) {
        // below −708 the result is subnormal (< 2.3e-308 against the largest term, 1) and libm's
        // exp takes its slow underflow path: 0 instead
        let z = l - mx;
        *hk = if z > -708.0 { z.exp() } else { 0.0 };
        tot += *hk;
    }
    let inv = 1.0 / tot;
    h.iter_mut().for_each(|hk| *hk *= inv);
    (mx, tot)
}

/// Adds W [1, e, e eᵀ] to component c's moments.
#[inline(always)]
fn add_moments<Dm: Dim>(
    dm: Dm,
    c: usize,
    wt: f64,
    e: &[f64],
    wk: &mut [f64],
    se: &mut [f64],
    see: &mut [f64],
) {
    let d = dm.get();
    let t = d * (d + 1) / 2;
    wk[c] += wt;
    let se = &mut se[c * d..(c + 1) * d];
    let see = &mut see[c * t..(c + 1) * t];
    let mut j = 0;
    for a in 0..d {
        let wa = wt * e[a];
        se[a] += wa;
        for b in 0..=a {
            see[j] += wa * e[b];
            j += 1;
        }
    }
}

#[inline(always)]
fn likelihood_point<Dm: Dim>(
    dm: Dm,
    k: usize,
    prm: &Params,
    x: &[f64],
    v: &[f64],
    w: f64,
    acc: &mut Acc,
) {
    let d = dm.get();
    let dd = d * d;
    let t = d * (d + 1) / 2;
    x_logits(dm, k, prm, &prm.cst, x, &mut acc.e, &mut acc.ell);
    for c in 0..k {
        let am = &prm.a[c * dd..(c + 1) * dd];
        let tc = &prm.ts[c * dd..(c + 1) * dd];
        let r = &mut acc.y[c * d..(c + 1) * d];
        for a in 0..d {
            let mut z = v[a];
            for b in 0..d {
                z -= am[a * d + b] * x[b];
            }
            r[a] = z;
        }
        let mut q = 0.0;
        for a in 0..d {
            let mut z = 0.0;
            for b in 0..=a {
                z += tc[a * d + b] * r[b];
            }
            q += z * z;
        }
        acc.ell[c] -= 0.5 * q;
    }
    let (mx, tot) = softmax(&acc.ell, &mut acc.h);
    acc.j -= w * (mx + tot.ln());
    for c in 0..k {
        let wt = -w * acc.h[c];
        acc.wkd[c] += wt;
        add_moments(
            dm,
            c,
            wt,
            &acc.e[c * d..(c + 1) * d],
            &mut acc.wk,
            &mut acc.se,
            &mut acc.see,
        );
        let r = &acc.y[c * d..(c + 1) * d];
        let srx = &mut acc.srx[c * dd..(c + 1) * dd];
        let srr = &mut acc.srr[c * t..(c + 1) * t];
        let mut j = 0;
        for a in 0..d {
            let wr = wt * r[a];
            for b in 0..d {
                srx[a * d + b] += wr * x[b];
            }
            for b in 0..=a {
                srr[j] += wr * r[b];
                j += 1;
            }
        }
    }
}

/// f = Σ_k h_k A_k x, the loss (J_i, ∂J_i/∂f from `loss`), and its reverse pass through h.
#[inline(always)]
fn regression_point<Dm: Dim, F: FnOnce(&[f64], &mut [f64]) -> f64>(
    dm: Dm,
    k: usize,
    prm: &Params,
    cst: &[f64],
    x: &[f64],
    loss: F,
    acc: &mut Acc,
) {
    let d = dm.get();
    let dd = d * d;
    x_logits(dm, k, prm, cst, x, &mut acc.e, &mut acc.ell);
    softmax(&acc.ell, &mut acc.h);
    let f = &mut acc.f[..d];
    f.fill(0.0);
    for c in 0..k {
        let am = &prm.a[c * dd..(c + 1) * dd];
        let y = &mut acc.y[c * d..(c + 1) * d];
        let hc = acc.h[c];
        for a in 0..d {
            let mut z = 0.0;
            for b in 0..d {
                z += am[a * d + b] * x[b];
            }
            y[a] = z;
            f[a] += hc * z;
        }
    }
    let g = &mut acc.g[..d];
    acc.j += loss(f, g);
    // ∂J/∂h_k = Gᵀ A_k x (kept in ell), then W_k = h_k (g_k − Σ_j h_j g_j)
    let mut gbar = 0.0;
    for c in 0..k {
        let y = &acc.y[c * d..(c + 1) * d];
        let gc: f64 = (0..d).map(|a| g[a] * y[a]).sum();
        acc.ell[c] = gc;
        gbar += acc.h[c] * gc;
    }
    for c in 0..k {
        let hc = acc.h[c];
        let wt = hc * (acc.ell[c] - gbar);
        add_moments(
            dm,
            c,
            wt,
            &acc.e[c * d..(c + 1) * d],
            &mut acc.wk,
            &mut acc.se,
            &mut acc.see,
        );
        let ga = &mut acc.ga[c * dd..(c + 1) * dd];
        for a in 0..d {
            let hg = hc * g[a];
            for b in 0..d {
                ga[a * d + b] += hg * x[b];
            }
        }
    }
}

#[inline(always)]
fn mse_loss<Dm: Dim>(dm: Dm, v: &[f64], w: f64, f: &[f64], g: &mut [f64]) -> f64 {
    let mut j = 0.0;
    for a in 0..dm.get() {
        let e = f[a] - v[a];
        j += w * e * e;
        g[a] = 2.0 * w * e;
    }
    j
}

#[inline(always)]
fn error_loss<Dm: Dim>(dm: Dm, data: &Data, i: usize, f: &[f64], g: &mut [f64]) -> f64 {
    let d = dm.get();
    let vh = &data.vhat[i * d..(i + 1) * d];
    let v = &data.v[i * d..(i + 1) * d];
    error_loss_at(
        vh,
        v,
        data.w[i],
        data.inv_v2[i],
        data.tau,
        &f[..d],
        &mut g[..d],
    )
}

/// The smoothed ē of one point (module documentation) and its gradient `g` w.r.t. f.
#[inline(always)]
fn error_loss_at(
    vh: &[f64],
    v: &[f64],
    w: f64,
    iv2: f64,
    tau: f64,
    f: &[f64],
    g: &mut [f64],
) -> f64 {
    const R: f64 = 0.6;
    const Q: f64 = 0.4;
    const ETA: f64 = 1e-12;
    let d = f.len();
    let (mut nf2, mut vf, mut m) = (0.0, 0.0, 0.0);
    for a in 0..d {
        nf2 += f[a] * f[a];
        vf += vh[a] * f[a];
        let e = f[a] - v[a];
        m += e * e;
    }
    let nf = nf2.sqrt();
    let den = 1.0 / (nf + ETA);
    let one_c = 1.0 - vf * den;
    m *= iv2;
    let e = (R * one_c * one_c + Q * m + tau * tau).sqrt();
    let coef = w / e;
    let s = vf * den * den / nf.max(1e-300);
    for a in 0..d {
        let dc = vh[a] * den - s * f[a];
        g[a] = coef * (Q * iv2 * (f[a] - v[a]) - R * one_c * dc);
    }
    w * e
}

#[inline(always)]
fn rate_loss<Dm: Dim>(dm: Dm, r: &RateData, j: usize, u: &[f64], f: &[f64], g: &mut [f64]) -> f64 {
    let d = dm.get();
    rate_loss_at(r, j, &u[..d], &f[..d], &mut g[..d])
}

/// The regulariser's term of rate point j and its gradient `g` w.r.t. f.
#[inline(always)]
fn rate_loss_at(r: &RateData, j: usize, u: &[f64], f: &[f64], g: &mut [f64]) -> f64 {
    let d = f.len();
    let uf: f64 = (0..d).map(|a| u[a] * f[a]).sum();
    let rho = -uf * r.inv_u2[j];
    let lam = r.lam[j];
    let sl = (lam - rho).max(0.0) * r.far[j] / lam;
    let gc = 2.0 * r.c * sl / lam * r.inv_u2[j];
    for a in 0..d {
        g[a] = gc * u[a];
    }
    r.c * sl * sl
}

#[path = "train_seds_soa.rs"]
mod soa;

#[cfg(test)]
#[path = "train_seds_tests.rs"]
mod tests;
