//! Training kernels of the diffeomorphic learner's cosine refinement (Ahonen 2018, Remark 3.51).
//!
//! The objective is J = −(1/N) Σ_i cos∠(S⁻¹ J_Φ(y_i)(−y_i), e_i) over latent points
//! y_i = Φ⁻¹(z_i) (computed by the caller, e.g. with [`crate::Chain::inverse_into`]), for a chain
//! Φ = ψ_K ∘ … ∘ ψ_1 of local translations ψ_j(y) = y + k_j(y) v_j,
//! k_j(y) = exp(−ρ_j²‖y − p_j‖²) (Eq. 3.40–3.41). [`cosine_value_and_grad`] returns J and its
//! gradient with respect to every centre p_j, vector v_j and ρ_j, by reverse mode through the
//! forward walk y_j = ψ_j(y_{j−1}), w_j = J_ψj(y_{j−1}) w_{j−1} (w_0 = −y_0), and through the
//! inverse steps implicitly: from ψ_j(y_{j−1}; θ_j) = y_j,
//! dy_{j−1} = J_ψj⁻¹(dy_j − ∂ψ_j/∂θ_j dθ_j), with J_ψj⁻ᵀ applied by Sherman–Morrison
//! (J_ψ = I − α v qᵀ, α = 2ρ²k, q = y − p).
//!
//! [`origin_walk`] and [`origin_adjoint`] are the walk of the origin through the chain
//! (o_j = ψ_j(o_{j−1}), o_0 = 0) and the reverse-mode gradient of a linear function of Φ(0), for
//! the Φ(0) = 0 correction (Eq. 3.54) that the refinement differentiates through.
//!
//! These are the NumPy reference of `dsmotion.learners.diffeo.objective` in compiled form: every
//! array is row-major, nothing is validated beyond the shapes (the caller builds the chain), and
//! each point is walked once with a scratch of O(K d) reused for all points.

use crate::error::{CoreError, Result};

#[path = "train_greedy.rs"]
pub mod greedy;

/// The chain's arrays: centres (K·d), vectors (K·d), ρ (K), row-major.
#[derive(Clone, Copy, Debug)]
pub struct ChainArrays<'a> {
    pub centers: &'a [f64],
    pub vectors: &'a [f64],
    pub rhos: &'a [f64],
    pub dim: usize,
}

impl<'a> ChainArrays<'a> {
    /// Checks the lengths (K·d, K·d, K with d ≥ 1).
    pub fn new(
        centers: &'a [f64],
        vectors: &'a [f64],
        rhos: &'a [f64],
        dim: usize,
    ) -> Result<Self> {
        if dim == 0 {
            return Err(CoreError::input("dim", "must be at least 1"));
        }
        let k = rhos.len();
        if centers.len() != k * dim {
            return Err(CoreError::input(
                "centers",
                format!("has {} values, expected K·d = {}", centers.len(), k * dim),
            ));
        }
        if vectors.len() != k * dim {
            return Err(CoreError::input(
                "vectors",
                format!("has {} values, expected K·d = {}", vectors.len(), k * dim),
            ));
        }
        Ok(Self {
            centers,
            vectors,
            rhos,
            dim,
        })
    }

    /// K, the number of translations.
    pub fn len(&self) -> usize {
        self.rhos.len()
    }

    /// Whether the chain is the identity.
    pub fn is_empty(&self) -> bool {
        self.rhos.is_empty()
    }

    fn center(&self, j: usize) -> &'a [f64] {
        &self.centers[j * self.dim..(j + 1) * self.dim]
    }

    fn vector(&self, j: usize) -> &'a [f64] {
        &self.vectors[j * self.dim..(j + 1) * self.dim]
    }
}

/// Gradient of the objective with respect to the chain's centres, vectors (K·d each) and ρ (K).
#[derive(Clone, Debug, PartialEq)]
pub struct ChainGradient {
    pub centers: Vec<f64>,
    pub vectors: Vec<f64>,
    pub rhos: Vec<f64>,
}

impl ChainGradient {
    /// All zeros for K translations in dimension d.
    pub fn zeros(k: usize, dim: usize) -> Self {
        Self {
            centers: vec![0.0; k * dim],
            vectors: vec![0.0; k * dim],
            rhos: vec![0.0; k],
        }
    }
}

/// Points per chunk of [`cosine_value_and_grad`].
pub const CHUNK: usize = 64;

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Per-step values of one point's forward walk, kept for the reverse passes.
struct Scratch {
    /// q_j = y_{j−1} − p_j (K·d)
    q: Vec<f64>,
    /// w_{j−1}, the tangent before step j (K·d)
    w_prev: Vec<f64>,
    /// explicit adjoint of y_{j−1} from step j (K·d)
    ye: Vec<f64>,
    /// ‖q_j‖², q_j·w_{j−1}, k_j, v_j·w̄_j (K each)
    a: Vec<f64>,
    s: Vec<f64>,
    k: Vec<f64>,
    g: Vec<f64>,
    y: Vec<f64>,
    w: Vec<f64>,
    wb: Vec<f64>,
    yb: Vec<f64>,
    lam: Vec<f64>,
}

impl Scratch {
    fn new(k: usize, d: usize) -> Self {
        Self {
            q: vec![0.0; k * d],
            w_prev: vec![0.0; k * d],
            ye: vec![0.0; k * d],
            a: vec![0.0; k],
            s: vec![0.0; k],
            k: vec![0.0; k],
            g: vec![0.0; k],
            y: vec![0.0; d],
            w: vec![0.0; d],
            wb: vec![0.0; d],
            yb: vec![0.0; d],
            lam: vec![0.0; d],
        }
    }
}

/// The objective J (see the module documentation) and its gradient, added into `grad`.
///
/// * `latent`: the N points y_i = Φ⁻¹(z_i), row-major (N·d);
/// * `directions`: unit demonstrated directions e_i in original coordinates (N·d);
/// * `s_inv`: the diagonal of S⁻¹ (d), f = −S⁻¹ J_Φ(y) y up to a positive factor.
///
/// Returns J = −mean cos. An empty set of points gives J = 0 and no gradient. The points are
/// taken in chunks of [`CHUNK`], spread over `threads` threads (1: the calling thread); the
/// chunks' sums are added in order, so the result is the same for every number of threads.
///
/// # Errors
/// [`CoreError::InvalidInput`] for arrays of the wrong length, and when a point's result is not
/// finite (the chain overflows there).
pub fn cosine_value_and_grad(
    chain: &ChainArrays<'_>,
    latent: &[f64],
    directions: &[f64],
    s_inv: &[f64],
    grad: &mut ChainGradient,
    threads: usize,
) -> Result<f64> {
    let d = chain.dim;
    let kk = chain.len();
    if latent.len() % d != 0 {
        return Err(CoreError::input(
            "latent",
            format!("has {} values, not a multiple of d = {d}", latent.len()),
        ));
    }
    let n = latent.len() / d;
    if directions.len() != n * d {
        return Err(CoreError::input(
            "directions",
            format!("has {} values, expected N·d = {}", directions.len(), n * d),
        ));
    }
    if s_inv.len() != d {
        return Err(CoreError::input(
            "s_inv",
            format!("has {} values, expected d = {d}", s_inv.len()),
        ));
    }
    if grad.centers.len() != kk * d || grad.vectors.len() != kk * d || grad.rhos.len() != kk {
        return Err(CoreError::input("grad", "does not match the chain's size"));
    }
    if n == 0 {
        return Ok(0.0);
    }
    let n_chunks = n.div_ceil(CHUNK);
    let threads = threads.clamp(1, n_chunks);
    // each chunk of CHUNK points has its own partial sums, added in chunk order afterwards: the
    // result does not depend on the number of threads
    let work = |first: usize, step: usize| -> Result<Vec<(usize, f64, ChainGradient)>> {
        let mut sc = Scratch::new(kk, d);
        let mut out = Vec::new();
        for c in (first..n_chunks).step_by(step) {
            let mut g = ChainGradient::zeros(kk, d);
            let mut total = 0.0;
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                let y0 = &latent[i * d..(i + 1) * d];
                let e = &directions[i * d..(i + 1) * d];
                let cos = point_value_and_grad(chain, y0, e, s_inv, n as f64, &mut sc, &mut g);
                if !cos.is_finite() {
                    return Err(CoreError::input(
                        format!("latent[{i}]"),
                        "the cosine is not finite at this point (the chain overflows)",
                    ));
                }
                total += cos;
            }
            out.push((c, total, g));
        }
        Ok(out)
    };
    let mut parts = if threads == 1 {
        work(0, 1)?
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|t| scope.spawn(move || work(t, threads)))
                .collect();
            let mut all = Vec::with_capacity(n_chunks);
            for h in handles {
                all.extend(h.join().expect("a training-kernel thread panicked")?);
            }
            Ok::<_, CoreError>(all)
        })?
    };
    parts.sort_by_key(|p| p.0);
    let mut total = 0.0;
    for (_, t, g) in &parts {
        total += t;
        for (a, b) in grad.centers.iter_mut().zip(&g.centers) {
            *a += b;
        }
        for (a, b) in grad.vectors.iter_mut().zip(&g.vectors) {
            *a += b;
        }
        for (a, b) in grad.rhos.iter_mut().zip(&g.rhos) {
            *a += b;
        }
    }
    let value = -total / n as f64;
    if grad
        .centers
        .iter()
        .chain(&grad.vectors)
        .chain(&grad.rhos)
        .any(|g| !g.is_finite())
    {
        return Err(CoreError::input("latent", "the gradient is not finite"));
    }
    Ok(value)
}

/// Forward walk of one point (fills the scratch); returns the final tangent's cosine pieces.
fn forward_walk(chain: &ChainArrays<'_>, y0: &[f64], sc: &mut Scratch) {
    let d = chain.dim;
    sc.y.copy_from_slice(y0);
    for (w, y) in sc.w.iter_mut().zip(y0) {
        *w = -y;
    }
    for j in 0..chain.len() {
        let c = chain.center(j);
        let v = chain.vector(j);
        let rho2 = chain.rhos[j] * chain.rhos[j];
        let q = &mut sc.q[j * d..(j + 1) * d];
        for t in 0..d {
            q[t] = sc.y[t] - c[t];
        }
        let a = dot(q, q);
        let s = dot(q, &sc.w);
        let k = (-rho2 * a).exp();
        sc.w_prev[j * d..(j + 1) * d].copy_from_slice(&sc.w);
        let f = 2.0 * rho2 * k * s;
        for t in 0..d {
            sc.w[t] -= f * v[t];
            sc.y[t] += k * v[t];
        }
        sc.a[j] = a;
        sc.s[j] = s;
        sc.k[j] = k;
    }
}

/// One point's cosine; its share of the gradient (with the 1/N of the mean) is added to `grad`.
fn point_value_and_grad(
    chain: &ChainArrays<'_>,
    y0: &[f64],
    e: &[f64],
    s_inv: &[f64],
    n: f64,
    sc: &mut Scratch,
    grad: &mut ChainGradient,
) -> f64 {
    let d = chain.dim;
    let kk = chain.len();
    forward_walk(chain, y0, sc);
    // F = S⁻¹ w_K, cos = F̂·e; w̄_K = −(e − cos F̂)/(‖F‖ N) ⊙ s⁻¹
    let mut nf2 = 0.0;
    for t in 0..d {
        let f = sc.w[t] * s_inv[t];
        nf2 += f * f;
    }
    let nf = nf2.sqrt().max(1e-300);
    let mut cos = 0.0;
    for t in 0..d {
        cos += sc.w[t] * s_inv[t] / nf * e[t];
    }
    for t in 0..d {
        let fh = sc.w[t] * s_inv[t] / nf;
        sc.wb[t] = -(e[t] - cos * fh) / (nf * n) * s_inv[t];
    }
    // reverse pass 1: the w recursion w_j = w_{j−1} − α_j s_j v_j (y held fixed)
    for j in (0..kk).rev() {
        let v = chain.vector(j);
        let rho = chain.rhos[j];
        let rho2 = rho * rho;
        let (a, s, k) = (sc.a[j], sc.s[j], sc.k[j]);
        let alpha = 2.0 * rho2 * k;
        let g = dot(&sc.wb, v);
        sc.g[j] = g;
        let q = &sc.q[j * d..(j + 1) * d];
        let wp = &sc.w_prev[j * d..(j + 1) * d];
        let gv = &mut grad.vectors[j * d..(j + 1) * d];
        let gc = &mut grad.centers[j * d..(j + 1) * d];
        let ye = &mut sc.ye[j * d..(j + 1) * d];
        for t in 0..d {
            gv[t] -= alpha * s * sc.wb[t];
            // explicit adjoint of y_{j−1}: −g (s ∇α + α w), ∇α = −2ρ² α q
            ye[t] = g * 2.0 * rho2 * alpha * s * q[t] - g * alpha * wp[t];
            gc[t] -= ye[t];
            sc.wb[t] -= alpha * g * q[t];
        }
        grad.rhos[j] -= g * s * 4.0 * rho * k * (1.0 - rho2 * a);
    }
    // reverse pass 2: the implicit inverse steps y_{j−1} = ψ_j⁻¹(y_j);
    // λ = J_ψj⁻ᵀ ȳ_{j−1}, Jᵀ = I − α q vᵀ, det J = 1 − α q·v > 0
    for t in 0..d {
        sc.yb[t] = sc.ye[t] - sc.wb[t]; // w_0 = −y_0
    }
    for j in 0..kk {
        let v = chain.vector(j);
        let rho = chain.rhos[j];
        let (a, k) = (sc.a[j], sc.k[j]);
        let alpha = 2.0 * rho * rho * k;
        let q = &sc.q[j * d..(j + 1) * d];
        let den = 1.0 - alpha * dot(q, v);
        let f = alpha * dot(&sc.yb, v) / den;
        for t in 0..d {
            sc.lam[t] = sc.yb[t] + f * q[t];
        }
        let vl = dot(&sc.lam, v);
        let gv = &mut grad.vectors[j * d..(j + 1) * d];
        let gc = &mut grad.centers[j * d..(j + 1) * d];
        for t in 0..d {
            gv[t] -= k * sc.lam[t];
            gc[t] -= alpha * vl * q[t];
        }
        grad.rhos[j] -= vl * (-2.0 * rho * a * k);
        if j + 1 < kk {
            let ye = &sc.ye[(j + 1) * d..(j + 2) * d];
            for t in 0..d {
                sc.yb[t] = ye[t] + sc.lam[t];
            }
        }
    }
    cos
}

/// Largest number of Newton steps of one translation's inverse in [`latent_points`].
const MAX_NEWTON: usize = 100;

/// y_i = Φ⁻¹(z_i) for the rows of `z` (N·d), into `out` (N·d), warm-started from `steps`.
///
/// Φ⁻¹ = ψ_1⁻¹ ∘ … ∘ ψ_K⁻¹, and ψ_j⁻¹(x) = x − t v_j where t ∈ [0, 1] solves
/// φ(t) = t − exp(−ρ_j²‖x − p_j − t v_j‖²) = 0; φ' = 1 − 2ρ_j² k (q·v_j) ≥ 1 − √2 e^{−1/2} ρ_j‖v_j‖ > 0
/// under the bound (3.43), so the root is unique. Each is found by Newton's method kept inside a
/// bracket [lo, hi] ⊂ [0, 1] (bisection when a step leaves it), to |Δt| ≤ 16ε|t|, starting from
/// `steps[i·K + j]` when that is in [0, 1] (the previous evaluation's t, which the L-BFGS
/// iterations barely move) and from exp(−ρ²‖x − p‖²) otherwise; the t found is stored back in
/// `steps` (N·K). Points are processed on `threads` threads (each point on its own, so the result
/// does not depend on the number).
///
/// # Errors
/// [`CoreError::InvalidInput`] for arrays of the wrong length or a non-finite point;
/// [`CoreError::Convergence`] if a solve does not converge (not seen under the bound).
pub fn latent_points(
    chain: &ChainArrays<'_>,
    z: &[f64],
    steps: &mut [f64],
    out: &mut [f64],
    threads: usize,
) -> Result<()> {
    let d = chain.dim;
    let kk = chain.len();
    if z.len() % d != 0 || out.len() != z.len() {
        return Err(CoreError::input(
            "z",
            format!(
                "z ({}) and out ({}) must both have N·d values",
                z.len(),
                out.len()
            ),
        ));
    }
    let n = z.len() / d;
    if steps.len() != n * kk {
        return Err(CoreError::input(
            "steps",
            format!("has {} values, expected N·K = {}", steps.len(), n * kk),
        ));
    }
    if let Some(i) = z.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::input(format!("z[{}]", i / d), "is not finite"));
    }
    if n == 0 {
        return Ok(());
    }
    out.copy_from_slice(z);
    let per = n.div_ceil(threads.clamp(1, n));
    let solve = |ys: &mut [f64], ts: &mut [f64]| -> Result<()> {
        for (y, t) in ys.chunks_exact_mut(d).zip(ts.chunks_exact_mut(kk.max(1))) {
            for j in (0..kk).rev() {
                t[j] = inverse_step(chain, j, y, t[j])?;
                let v = chain.vector(j);
                for c in 0..d {
                    y[c] -= t[j] * v[c];
                }
            }
        }
        Ok(())
    };
    if per >= n || kk == 0 {
        return solve(out, steps);
    }
    std::thread::scope(|scope| {
        let handles: Vec<_> = out
            .chunks_mut(per * d)
            .zip(steps.chunks_mut(per * kk))
            .map(|(ys, ts)| scope.spawn(move || solve(ys, ts)))
            .collect();
        for h in handles {
            h.join().expect("a training-kernel thread panicked")?;
        }
        Ok(())
    })
}

/// The t of ψ_j⁻¹ at the point `x` (see [`latent_points`]).
fn inverse_step(chain: &ChainArrays<'_>, j: usize, x: &[f64], start: f64) -> Result<f64> {
    let (p, v) = (chain.center(j), chain.vector(j));
    let rho2 = chain.rhos[j] * chain.rhos[j];
    // φ(t) = t − exp(−ρ²‖u − t v‖²) with u = x − p: ‖u − t v‖² = uu − 2t uv + t² vv
    let (mut uu, mut uv, mut vv) = (0.0, 0.0, 0.0);
    for c in 0..x.len() {
        let u = x[c] - p[c];
        uu += u * u;
        uv += u * v[c];
        vv += v[c] * v[c];
    }
    let phi = |t: f64| {
        let qq = (uu - 2.0 * t * uv + t * t * vv).max(0.0);
        let k = (-rho2 * qq).exp();
        (t - k, 1.0 - 2.0 * rho2 * k * (uv - t * vv))
    };
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    let mut t = if (0.0..=1.0).contains(&start) {
        start
    } else {
        (-rho2 * uu).exp()
    };
    for _ in 0..MAX_NEWTON {
        let (f, df) = phi(t);
        if f == 0.0 {
            return Ok(t);
        }
        if f < 0.0 {
            lo = lo.max(t);
        } else {
            hi = hi.min(t);
        }
        let mut next = if df > 0.0 { t - f / df } else { f64::NAN };
        // a Newton step onto the bracket's end is kept: the root may be exactly 0 (k underflows
        // far from the centre), which bisection would only approach
        if !(next >= lo && next <= hi) {
            next = 0.5 * (lo + hi);
        }
        // rounding in k leaves Newton alternating between neighbouring floats: stop when the step
        // or the bracket is within 16 ulps
        let tol = 16.0 * f64::EPSILON * t.abs().max(next.abs());
        if (next - t).abs() <= tol || hi - lo <= tol {
            return Ok(next);
        }
        t = next;
    }
    Err(CoreError::Convergence {
        what: format!("the inverse of translation {j}"),
        reason: format!("{MAX_NEWTON} Newton steps"),
    })
}

/// o_0 = 0, o_j = ψ_j(o_{j−1}): the walk of the origin, written into `out` ((K + 1)·d).
///
/// # Errors
/// [`CoreError::InvalidInput`] when `out` has the wrong length.
pub fn origin_walk(chain: &ChainArrays<'_>, out: &mut [f64]) -> Result<()> {
    let d = chain.dim;
    if out.len() != (chain.len() + 1) * d {
        return Err(CoreError::input("out", "must have (K + 1)·d values"));
    }
    out[..d].fill(0.0);
    for j in 0..chain.len() {
        let (prev, next) = out[j * d..(j + 2) * d].split_at_mut(d);
        let c = chain.center(j);
        let mut a = 0.0;
        for t in 0..d {
            let q = prev[t] - c[t];
            a += q * q;
        }
        let k = (-(chain.rhos[j] * chain.rhos[j]) * a).exp();
        let v = chain.vector(j);
        for t in 0..d {
            next[t] = prev[t] + k * v[t];
        }
    }
    Ok(())
}

/// Adds the reverse-mode gradient of ō·Φ(0) to `grad`, with `walk` from [`origin_walk`].
///
/// # Errors
/// [`CoreError::InvalidInput`] for arrays of the wrong length.
pub fn origin_adjoint(
    chain: &ChainArrays<'_>,
    walk: &[f64],
    ob: &[f64],
    grad: &mut ChainGradient,
) -> Result<()> {
    let d = chain.dim;
    let kk = chain.len();
    if walk.len() != (kk + 1) * d {
        return Err(CoreError::input("walk", "must have (K + 1)·d values"));
    }
    if ob.len() != d {
        return Err(CoreError::input("ob", format!("must have d = {d} values")));
    }
    if grad.centers.len() != kk * d || grad.vectors.len() != kk * d || grad.rhos.len() != kk {
        return Err(CoreError::input("grad", "does not match the chain's size"));
    }
    let mut b = ob.to_vec();
    let mut q = vec![0.0; d];
    for j in (0..kk).rev() {
        let o = &walk[j * d..(j + 1) * d];
        let c = chain.center(j);
        for t in 0..d {
            q[t] = o[t] - c[t];
        }
        let a = dot(&q, &q);
        let rho = chain.rhos[j];
        let k = (-(rho * rho) * a).exp();
        let alpha = 2.0 * rho * rho * k;
        let vo = dot(chain.vector(j), &b);
        let gv = &mut grad.vectors[j * d..(j + 1) * d];
        let gc = &mut grad.centers[j * d..(j + 1) * d];
        for t in 0..d {
            gv[t] += k * b[t];
            gc[t] += alpha * vo * q[t];
        }
        grad.rhos[j] += vo * (-2.0 * rho * a * k);
        for t in 0..d {
            b[t] -= alpha * vo * q[t];
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain_data() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let c = vec![0.3, -0.2, -0.5, 0.4, 0.1, 0.6];
        let v = vec![0.2, 0.1, -0.1, 0.15, 0.05, -0.2];
        let r = vec![1.5, 0.8, 2.0];
        (c, v, r)
    }

    fn objective(c: &[f64], v: &[f64], r: &[f64], y: &[f64], e: &[f64], s: &[f64]) -> f64 {
        let ch = ChainArrays::new(c, v, r, 2).unwrap();
        let mut g = ChainGradient::zeros(3, 2);
        cosine_value_and_grad(&ch, y, e, s, &mut g, 1).unwrap()
    }

    /// Φ⁻¹(z) by bisection on each translation's scalar t = k(z − t v) ∈ (0, 1] (test only).
    fn inverse(c: &[f64], v: &[f64], r: &[f64], z: &[f64]) -> Vec<f64> {
        let mut out = z.to_vec();
        for p in out.chunks_exact_mut(2) {
            for j in (0..r.len()).rev() {
                let (cj, vj) = (&c[2 * j..2 * j + 2], &v[2 * j..2 * j + 2]);
                let g = |t: f64| {
                    let q0 = p[0] - t * vj[0] - cj[0];
                    let q1 = p[1] - t * vj[1] - cj[1];
                    t - (-(r[j] * r[j]) * (q0 * q0 + q1 * q1)).exp()
                };
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..200 {
                    let mid = 0.5 * (lo + hi);
                    if g(mid) < 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let t = 0.5 * (lo + hi);
                p[0] -= t * vj[0];
                p[1] -= t * vj[1];
            }
        }
        out
    }

    #[test]
    fn gradient_matches_central_differences_through_the_inverse() {
        let (c, v, r) = chain_data();
        let z = vec![0.7, 0.2, -0.4, -0.6, 0.05, 0.9, 0.3, -0.3];
        let e = vec![0.6, 0.8, -1.0, 0.0, 0.0, 1.0, 0.8, -0.6];
        let s = vec![1.0, 2.0];
        let j = |c: &[f64], v: &[f64], r: &[f64]| objective(c, v, r, &inverse(c, v, r, &z), &e, &s);
        let ch = ChainArrays::new(&c, &v, &r, 2).unwrap();
        let mut g = ChainGradient::zeros(3, 2);
        let y = inverse(&c, &v, &r, &z);
        let j0 = cosine_value_and_grad(&ch, &y, &e, &s, &mut g, 1).unwrap();
        assert!((j0 - j(&c, &v, &r)).abs() < 1e-15 && j0.abs() <= 1.0);
        let h = 1e-6;
        let close = |fd: f64, an: f64| (fd - an).abs() <= 1e-7 * (1.0 + an.abs());
        for i in 0..6 {
            let (mut cp, mut cm) = (c.clone(), c.clone());
            cp[i] += h;
            cm[i] -= h;
            let fd = (j(&cp, &v, &r) - j(&cm, &v, &r)) / (2.0 * h);
            assert!(
                close(fd, g.centers[i]),
                "centre {i}: {fd} vs {}",
                g.centers[i]
            );
            let (mut vp, mut vm) = (v.clone(), v.clone());
            vp[i] += h;
            vm[i] -= h;
            let fd = (j(&c, &vp, &r) - j(&c, &vm, &r)) / (2.0 * h);
            assert!(
                close(fd, g.vectors[i]),
                "vector {i}: {fd} vs {}",
                g.vectors[i]
            );
        }
        for i in 0..3 {
            let (mut rp, mut rm) = (r.clone(), r.clone());
            rp[i] += h;
            rm[i] -= h;
            let fd = (j(&c, &v, &rp) - j(&c, &v, &rm)) / (2.0 * h);
            assert!(close(fd, g.rhos[i]), "rho {i}: {fd} vs {}", g.rhos[i]);
        }
    }

    #[test]
    fn origin_walk_and_adjoint_match_differences() {
        let (c, v, r) = chain_data();
        let ch = ChainArrays::new(&c, &v, &r, 2).unwrap();
        let mut o = vec![0.0; 8];
        origin_walk(&ch, &mut o).unwrap();
        let ob = [0.3, -0.7];
        let mut g = ChainGradient::zeros(3, 2);
        origin_adjoint(&ch, &o, &ob, &mut g).unwrap();
        let f = |c: &[f64], v: &[f64], r: &[f64]| {
            let ch = ChainArrays::new(c, v, r, 2).unwrap();
            let mut o = vec![0.0; 8];
            origin_walk(&ch, &mut o).unwrap();
            ob[0] * o[6] + ob[1] * o[7]
        };
        let h = 1e-6;
        for i in 0..6 {
            let (mut cp, mut cm) = (c.clone(), c.clone());
            cp[i] += h;
            cm[i] -= h;
            let fd = (f(&cp, &v, &r) - f(&cm, &v, &r)) / (2.0 * h);
            assert!(
                (fd - g.centers[i]).abs() < 1e-8,
                "centre {i}: {fd} vs {}",
                g.centers[i]
            );
            let (mut vp, mut vm) = (v.clone(), v.clone());
            vp[i] += h;
            vm[i] -= h;
            let fd = (f(&c, &vp, &r) - f(&c, &vm, &r)) / (2.0 * h);
            assert!((fd - g.vectors[i]).abs() < 1e-8, "vector {i}");
        }
        for i in 0..3 {
            let (mut rp, mut rm) = (r.clone(), r.clone());
            rp[i] += h;
            rm[i] -= h;
            let fd = (f(&c, &v, &rp) - f(&c, &v, &rm)) / (2.0 * h);
            assert!((fd - g.rhos[i]).abs() < 1e-8, "rho {i}");
        }
    }

    #[test]
    fn the_result_does_not_depend_on_the_number_of_threads() {
        let (c, v, r) = chain_data();
        let n = 3 * CHUNK + 5;
        let y: Vec<f64> = (0..2 * n)
            .map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0)
            .collect();
        let e: Vec<f64> = (0..n)
            .flat_map(|i| {
                let a = i as f64 * 0.7;
                [a.cos(), a.sin()]
            })
            .collect();
        let ch = ChainArrays::new(&c, &v, &r, 2).unwrap();
        let mut g1 = ChainGradient::zeros(3, 2);
        let j1 = cosine_value_and_grad(&ch, &y, &e, &[1.0, 0.5], &mut g1, 1).unwrap();
        for threads in [2, 3, 8] {
            let mut g = ChainGradient::zeros(3, 2);
            let j = cosine_value_and_grad(&ch, &y, &e, &[1.0, 0.5], &mut g, threads).unwrap();
            assert_eq!(j.to_bits(), j1.to_bits());
            assert_eq!(g, g1);
        }
    }

    #[test]
    fn latent_points_invert_the_chain_cold_and_warm() {
        let (c, v, r) = chain_data();
        let ch = ChainArrays::new(&c, &v, &r, 2).unwrap();
        let z: Vec<f64> = (0..40)
            .map(|i| ((i * 13 % 17) as f64 / 8.0) - 1.0)
            .collect();
        let mut steps = vec![f64::NAN; 20 * 3];
        let mut y = vec![0.0; 40];
        latent_points(&ch, &z, &mut steps, &mut y, 1).unwrap();
        let reference = inverse(&c, &v, &r, &z);
        for (a, b) in y.iter().zip(&reference) {
            assert!((a - b).abs() < 1e-13, "{a} vs {b}");
        }
        // forward again: Φ(y) = z
        for (i, p) in y.chunks_exact(2).enumerate() {
            let mut x = p.to_vec();
            for j in 0..3 {
                let q0 = x[0] - c[2 * j];
                let q1 = x[1] - c[2 * j + 1];
                let k = (-(r[j] * r[j]) * (q0 * q0 + q1 * q1)).exp();
                x[0] += k * v[2 * j];
                x[1] += k * v[2 * j + 1];
            }
            assert!((x[0] - z[2 * i]).abs() < 1e-14 && (x[1] - z[2 * i + 1]).abs() < 1e-14);
        }
        // warm start from the stored steps, on 3 threads: the same points
        let mut y2 = vec![0.0; 40];
        latent_points(&ch, &z, &mut steps, &mut y2, 3).unwrap();
        for (a, b) in y.iter().zip(&y2) {
            assert!((a - b).abs() < 1e-15);
        }
        assert!(latent_points(&ch, &z[..39], &mut steps, &mut y2[..39], 1).is_err());
        assert!(latent_points(&ch, &z, &mut steps[..59], &mut y2, 1).is_err());
        let mut bad = z.clone();
        bad[3] = f64::NAN;
        assert!(latent_points(&ch, &bad, &mut steps, &mut y2, 1).is_err());
    }

    #[test]
    fn a_step_whose_root_is_zero_converges_from_any_start() {
        // ρ = 40, the point 0.87 from the centre: k = exp(−1211) = 0, so t = 0 exactly
        let (c, v, r) = (vec![0.0, 0.0], vec![0.01, -0.005], vec![40.0]);
        let ch = ChainArrays::new(&c, &v, &r, 2).unwrap();
        for start in [f64::NAN, 0.0, 0.074, 0.5, 1.0] {
            let mut steps = vec![start];
            let mut y = vec![0.0; 2];
            latent_points(&ch, &[0.6, 0.63], &mut steps, &mut y, 1).unwrap();
            assert_eq!(steps[0], 0.0);
            assert_eq!(y, vec![0.6, 0.63]);
        }
    }

    #[test]
    fn wrong_lengths_are_input_errors() {
        let (c, v, r) = chain_data();
        assert!(ChainArrays::new(&c[..5], &v, &r, 2).is_err());
        assert!(ChainArrays::new(&c, &v, &r, 0).is_err());
        let ch = ChainArrays::new(&c, &v, &r, 2).unwrap();
        let mut g = ChainGradient::zeros(3, 2);
        assert!(cosine_value_and_grad(&ch, &[0.0; 3], &[0.0; 3], &[1.0; 2], &mut g, 1).is_err());
        assert!(cosine_value_and_grad(&ch, &[0.1; 4], &[0.0; 2], &[1.0; 2], &mut g, 1).is_err());
        assert!(cosine_value_and_grad(&ch, &[0.1; 4], &[1.0; 4], &[1.0; 3], &mut g, 1).is_err());
        let mut o = vec![0.0; 7];
        assert!(origin_walk(&ch, &mut o).is_err());
    }
}
