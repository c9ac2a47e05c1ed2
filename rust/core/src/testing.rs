//! Deterministic random models and points for tests, benchmarks and examples: a tiny xorshift
//! PRNG (no dependency) and builders of valid random specs.

use crate::{ChainSpec, GpSpec, SedsSpec, INVERTIBILITY_BOUND};

pub struct Rng(u64);
impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407)
            | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        x
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
    pub fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.normal()).collect()
    }
}

/// A random SPD matrix `M Mᵀ + 0.1 I` (rows).
pub fn spd(rng: &mut Rng, d: usize) -> Vec<Vec<f64>> {
    let m: Vec<f64> = rng.vec(d * d, 1.0);
    (0..d)
        .map(|i| {
            (0..d)
                .map(|j| {
                    (0..d).map(|k| m[i * d + k] * m[j * d + k]).sum::<f64>()
                        + if i == j { 0.1 } else { 0.0 }
                })
                .collect()
        })
        .collect()
}

/// A random matrix with `A + Aᵀ ≺ 0`: `−(B Bᵀ + 0.1 I) + (C − Cᵀ)`.
pub fn stable(rng: &mut Rng, d: usize) -> Vec<Vec<f64>> {
    let b = spd(rng, d);
    let c = rng.vec(d * d, 1.0);
    (0..d)
        .map(|i| {
            (0..d)
                .map(|j| -b[i][j] + c[i * d + j] - c[j * d + i])
                .collect()
        })
        .collect()
}

pub fn random_seds(rng: &mut Rng, k: usize, d: usize) -> SedsSpec {
    SedsSpec {
        priors: (0..k).map(|_| rng.range(0.1, 1.0)).collect(),
        means: (0..k).map(|_| rng.vec(d, 2.0)).collect(),
        covariances: (0..k).map(|_| spd(rng, d)).collect(),
        a: (0..k).map(|_| stable(rng, d)).collect(),
        goal: rng.vec(d, 0.5),
    }
}

/// A random valid chain: every `ρ‖v‖` at `frac` of the bound.
pub fn random_chain(rng: &mut Rng, k: usize, d: usize, frac: f64) -> ChainSpec {
    let mut spec = ChainSpec {
        centers: vec![],
        vectors: vec![],
        rhos: vec![],
    };
    for _ in 0..k {
        let v = rng.vec(d, 0.5);
        let nv = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        spec.rhos.push(frac * INVERTIBILITY_BOUND / nv);
        spec.vectors.push(v);
        spec.centers.push(rng.vec(d, 1.0));
    }
    spec
}

/// `spec` with a final translation that maps `Φ(0)` back to 0 (centred at `c = Φ(0)`, vector
/// `−c`, `ρ‖c‖` at half the bound), so a diffeomorphic DS built on it has its equilibrium at the
/// goal (Ahonen 2018, Eq. 3.54), as the learners' chains do.
pub fn zero_corrected(mut spec: ChainSpec) -> ChainSpec {
    let d = match spec.centers.first() {
        Some(c) => c.len(),
        None => return spec,
    };
    let chain = crate::Chain::new(&spec, d).expect("a valid chain");
    let mut c = vec![0.0; d];
    chain.forward_into(&vec![0.0; d], &mut c);
    let nc = norm(&c);
    if nc > 0.0 {
        spec.rhos.push(0.5 * INVERTIBILITY_BOUND / nc);
        spec.vectors.push(c.iter().map(|v| -v).collect());
        spec.centers.push(c);
    }
    spec
}

/// [`random_chain`] followed by [`zero_corrected`]: a chain for a diffeomorphic DS.
pub fn random_diffeo_chain(rng: &mut Rng, k: usize, d: usize, frac: f64) -> ChainSpec {
    zero_corrected(random_chain(rng, k, d, frac))
}

pub fn random_gp(rng: &mut Rng, n: usize, d: usize, m: usize) -> GpSpec {
    GpSpec {
        inputs: (0..n).map(|_| rng.vec(d, 1.0)).collect(),
        outputs: (0..n).map(|_| rng.vec(m, 0.3)).collect(),
        length_scales: (0..d).map(|_| rng.range(0.5, 1.5)).collect(),
        signal_variance: 1.0,
        noise_variance: 1e-4,
    }
}

pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Central finite-difference Jacobian (row-major m x d) of `f`.
pub fn fd_jacobian(f: &dyn Fn(&[f64]) -> Vec<f64>, x: &[f64], h: f64) -> Vec<f64> {
    let d = x.len();
    let m = f(x).len();
    let mut jac = vec![0.0; m * d];
    for j in 0..d {
        let mut xp = x.to_vec();
        let mut xm = x.to_vec();
        xp[j] += h;
        xm[j] -= h;
        let (fp, fm) = (f(&xp), f(&xm));
        for i in 0..m {
            jac[i * d + j] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    jac
}
