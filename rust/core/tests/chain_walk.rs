//! The diffeomorphic DS's single walk back through the chain (`Chain::inverse_jacobian_into`,
//! the inverse and the Jacobian together, on the solver with the Lagrange series) and the path
//! before it (`DiffeoDs::eval_previous`: the previous solver, the recorded inverse and a second
//! walk forward) against a tight reference (every root refined to the last bits, the plain
//! forward product), the walk's Jacobian against of the forward product (3.38) and finite
//! differences, and the 1-D solver against a root refined to the last bits.
//!
//! Exactness of the skipping itself (bit for bit against the full walk) is `chain_skip.rs`.

use dsmotion_core::testing::*;
use dsmotion_core::translation::{inverse_coefficient, inverse_coefficient_previous};
use dsmotion_core::*;

#[path = "common/lasa.rs"]
mod lasa;
use lasa::lasa_models;

/// `max_i |a_i − b_i| / (1 + ‖b‖∞)`.
fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = 1.0 + b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    max_abs_diff(a, b) / scale
}

fn diffeo(chain: ChainSpec, d: usize, scaling: Option<f64>, base: bool) -> DiffeoDs {
    let diag = |s: f64| {
        (0..d)
            .map(|i| {
                (0..d)
                    .map(|j| if i == j { s * (1.0 + i as f64) } else { 0.0 })
                    .collect()
            })
            .collect()
    };
    let base = base.then(|| {
        (0..d)
            .map(|i| {
                (0..d)
                    .map(|j| match (i == j, j == i + 1) {
                        (true, _) => 1.5,
                        (_, true) => 0.7,
                        _ => 0.0,
                    })
                    .collect()
            })
            .collect()
    });
    DiffeoDs::new(&DiffeoSpec {
        chain,
        goal: vec![0.25; d],
        scaling: scaling.map(diag),
        base,
    })
    .unwrap()
}

/// The velocity of the diffeomorphic DS `m` at `x` with every translation solved by
/// [`tight_root`] and the Jacobian-vector product walked forward with kernels evaluated at the
/// walk's points (the plain definition, Eq. 3.32; `S` diagonal in these tests).
fn tight_velocity(m: &DiffeoDs, x: &[f64]) -> Vec<f64> {
    let spec = m.spec();
    let d = x.len();
    let ch = &spec.chain;
    let eye = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
    let s = |i: usize, j: usize| spec.scaling.as_ref().map_or(eye(i, j), |s| s[i][j]);
    let bm = |i: usize, j: usize| spec.base.as_ref().map_or(eye(i, j), |b| b[i][j]);
    let mut y: Vec<f64> = (0..d)
        .map(|i| (0..d).map(|j| s(i, j) * (x[j] - spec.goal[j])).sum())
        .collect();
    for j in (0..ch.rhos.len()).rev() {
        let (p, v, rho) = (&ch.centers[j], &ch.vectors[j], ch.rhos[j]);
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for i in 0..d {
            let t = y[i] - p[i];
            a += t * t;
            b += t * v[i];
            c += v[i] * v[i];
        }
        let r = tight_root(a, b, c, rho * rho);
        for i in 0..d {
            y[i] += r * v[i];
        }
    }
    let mut w: Vec<f64> = (0..d)
        .map(|i| -(0..d).map(|j| bm(i, j) * y[j]).sum::<f64>())
        .collect();
    for j in 0..ch.rhos.len() {
        let (p, v, rho2) = (&ch.centers[j], &ch.vectors[j], ch.rhos[j] * ch.rhos[j]);
        let (mut a, mut dw) = (0.0, 0.0);
        for i in 0..d {
            let t = y[i] - p[i];
            a += t * t;
            dw += t * w[i];
        }
        let k = (-rho2 * a).exp();
        let sc = -2.0 * rho2 * k * dw;
        for i in 0..d {
            w[i] += sc * v[i];
            y[i] += k * v[i];
        }
    }
    (0..d).map(|i| w[i] / s(i, i)).collect()
}

/// The largest relative error (against [`tight_velocity`]) of the single walk and of the
/// previous path at `xs`; both must succeed or fail together.
fn errors(m: &DiffeoDs, xs: &[Vec<f64>]) -> (f64, f64) {
    let d = m.dim();
    let mut s = vec![0.0; m.scratch_len()];
    let (mut a, mut b) = (vec![0.0; d], vec![0.0; d]);
    let (mut worst_new, mut worst_prev) = (0.0f64, 0.0f64);
    for x in xs {
        let ra = m.eval(x, &mut a, &mut s);
        let rb = m.eval_previous(x, &mut b, &mut s);
        assert_eq!(ra.is_ok(), rb.is_ok(), "result at {x:?}");
        if ra.is_ok() {
            let t = tight_velocity(m, x);
            worst_new = worst_new.max(rel_diff(&a, &t));
            worst_prev = worst_prev.max(rel_diff(&b, &t));
        }
    }
    (worst_new, worst_prev)
}

/// The single walk is as accurate as the previous path. Both (and the reference, also in
/// f64) carry the rounding of ~K solves amplified by the chain's conditioning, so the errors
/// are compared with a margin: within 8 times the previous path's, plus rounding (one-dimensional
/// chains of 150 translations near the bound reach 6e-10 on both paths).
fn assert_as_accurate(what: &str, (new, prev): (f64, f64), floor: f64) {
    assert!(
        new <= 8.0 * prev + floor,
        "{what}: single walk {new:e}, previous path {prev:e}"
    );
}

#[test]
fn single_walk_matches_the_previous_path_on_random_chains() {
    let mut rng = Rng::new(2026);
    for d in [1, 2, 3, 4] {
        for k in [1, 20, 150] {
            for frac in [0.3, 0.9, 0.999] {
                let spec = random_diffeo_chain(&mut rng, k, d, frac);
                let xs: Vec<Vec<f64>> = (0..200)
                    .map(|i| rng.vec(d, [0.1, 1.0, 3.0][i % 3]))
                    .collect();
                for (scaling, base) in [(None, false), (Some(0.7), true)] {
                    let m = diffeo(spec.clone(), d, scaling, base);
                    // both solve each translation to ~1e-15; the chain amplifies it
                    let what = format!("d={d} K={k} frac={frac}");
                    assert_as_accurate(&what, errors(&m, &xs), 1e-14);
                }
            }
        }
    }
}

#[test]
fn single_walk_matches_the_previous_path_on_lasa_learnt_chains() {
    let mut rng = Rng::new(7);
    let models = lasa_models();
    assert!(models.len() >= 5, "the LASA chains are missing");
    for (name, m) in &models {
        let d = m.dim();
        let xs: Vec<Vec<f64>> = (0..500)
            .map(|_| {
                let mut x = m.goal().to_vec();
                for v in x.iter_mut() {
                    *v += rng.range(-60.0, 60.0);
                }
                x
            })
            .collect();
        let _ = d;
        let (new, prev) = errors(m, &xs);
        assert_as_accurate(name, (new, prev), 1e-14);
        assert!(new < 1e-11, "{name}: {new:e}");
    }
}

/// The Jacobian of the walk back against the forward product (3.38) at the walk's `y`, and
/// against central differences of the forward map there.
#[test]
fn jacobian_of_the_walk_matches_the_forward_product_and_finite_differences() {
    let mut rng = Rng::new(33);
    for d in [1, 2, 3, 5] {
        let spec = random_diffeo_chain(&mut rng, 60, d, 0.9);
        let chain = Chain::new(&spec, d).unwrap();
        for i in 0..100 {
            let x = rng.vec(d, [0.3, 1.0, 2.0][i % 3]);
            let (mut y, mut jac, mut tmp) = (vec![0.0; d], vec![0.0; d * d], vec![0.0; 2 * d]);
            chain
                .inverse_jacobian_into(&x, &mut y, &mut jac, &mut tmp)
                .unwrap();
            // y is the inverse: Φ(y) = x
            let mut back = vec![0.0; d];
            chain.forward_into(&y, &mut back);
            assert!(max_abs_diff(&back, &x) < 1e-12, "d={d}: Φ(Φ⁻¹(x)) at {x:?}");
            let (mut fwd, mut scratch) = (vec![0.0; d * d], vec![0.0; 2 * d]);
            chain.jacobian_into(&y, &mut fwd, &mut scratch);
            assert!(
                rel_diff(&jac, &fwd) < 1e-12,
                "d={d}: J vs forward product {:e}",
                rel_diff(&jac, &fwd)
            );
            let f = |z: &[f64]| {
                let mut o = vec![0.0; d];
                chain.forward_into(z, &mut o);
                o
            };
            let fd = fd_jacobian(&f, &y, 1e-6);
            assert!(
                rel_diff(&jac, &fd) < 1e-5,
                "d={d}: J vs finite differences {:e}",
                rel_diff(&jac, &fd)
            );
        }
    }
}

/// `r + exp(−ρ²(a + 2rb + r²c)) = 0` refined by bracketed Newton steps until they stop moving.
fn tight_root(a: f64, b: f64, c: f64, rho2: f64) -> f64 {
    let e0 = rho2 * a;
    if e0 > 746.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (-1.0f64, 0.0f64);
    let mut r = -(-e0).exp();
    for _ in 0..500 {
        let k = (-rho2 * (a + r * (2.0 * b + r * c)).max(0.0)).exp();
        let h = r + k;
        if h > 0.0 {
            hi = r;
        } else if h < 0.0 {
            lo = r;
        } else {
            return r;
        }
        let hp = 1.0 - 2.0 * rho2 * (b + r * c) * k;
        let mut next = r - h / hp;
        if !(next > lo && next < hi) {
            next = 0.5 * (lo + hi);
        }
        if next == r {
            return r;
        }
        r = next;
    }
    r
}

/// The solver (series below k₀ = 1e-3, Halley above) against the tight root over the whole
/// range of kernel values, directions and ρ‖v‖ up to the invertibility bound; the previous
/// solver beside it.
#[test]
fn inverse_coefficient_matches_a_tight_root() {
    let mut rng = Rng::new(99);
    let (mut worst_new, mut worst_prev, mut worst_series) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..200_000 {
        let rho = rng.range(0.05, 5.0);
        let frac = [0.1, 0.5, 0.9, 0.99, 0.9999][(rng.uniform() * 5.0) as usize % 5];
        let nv = frac * INVERTIBILITY_BOUND / rho;
        // ‖x − p‖ with ρ²‖x − p‖² spread over [0, 40], the angle to v uniform in cos
        let e0 = rng.range(0.0, 1.0).powi(2) * 40.0;
        let dist = e0.sqrt() / rho;
        let cos = rng.range(-1.0, 1.0);
        let (a, b, c) = (dist * dist, dist * nv * cos, nv * nv);
        let rho2 = rho * rho;
        let tight = tight_root(a, b, c, rho2);
        let r = inverse_coefficient(a, b, c, rho2).unwrap();
        let rp = inverse_coefficient_previous(a, b, c, rho2).unwrap();
        worst_new = worst_new.max((r - tight).abs());
        if (-rho2 * a).exp() < 1e-3 {
            // the Lagrange series: to the rounding of the exponent ρ²a (relative e₀·ε in k₀)
            let rel = (r - tight).abs() / tight.abs();
            worst_series = worst_series.max(rel / (1.0 + rho2 * a));
        }
        worst_prev = worst_prev.max((rp - tight).abs());
    }
    assert!(worst_new < 4e-15, "new solver: {worst_new:e}");
    assert!(
        worst_series < 1e-15,
        "series: relative / (1 + e₀) {worst_series:e}"
    );
    assert!(worst_prev < 1e-13, "previous solver: {worst_prev:e}");
    eprintln!(
        "largest |r − r*|: new {worst_new:e}, previous {worst_prev:e}; series relative / (1 + e₀) {worst_series:e}"
    );
}

/// The solver's branches are told apart by the exponent `e₀ = ρ²a` (small kernel above
/// `−ln 10⁻¹⁷`, the Lagrange series above `ln 10³`, Halley below), not by `k₀ = exp(−e₀)`: on
/// either side of both boundaries, a few ulps away and further, over the directions and
/// `ρ‖v‖` up to the invertibility bound, the root is that of the tight reference.
#[test]
fn inverse_coefficient_is_accurate_at_its_branch_boundaries() {
    let mut worst = 0.0f64;
    for boundary in [1e3f64.ln(), -(1e-17f64.ln())] {
        for step in [-1e-6, -1e-9, -1e-13, -4e-15, 0.0, 4e-15, 1e-13, 1e-9, 1e-6] {
            let e0 = boundary + step;
            for frac in [0.1, 0.9, 0.9999] {
                for cos in [-1.0, -0.5, 0.0, 0.5, 1.0] {
                    let rho = 1.3;
                    let nv = frac * INVERTIBILITY_BOUND / rho;
                    let dist = e0.sqrt() / rho;
                    let (a, b, c) = (dist * dist, dist * nv * cos, nv * nv);
                    let tight = tight_root(a, b, c, rho * rho);
                    let r = inverse_coefficient(a, b, c, rho * rho).unwrap();
                    worst = worst.max((r - tight).abs() / tight.abs());
                }
            }
        }
    }
    assert!(worst < 1e-14, "relative error at the boundaries {worst:e}");
}

/// A step back that lands on the next translation's centre: the next exponent expanded in the
/// root would be a difference of two terms ~240 times larger than itself (its rounding with
/// it), so the walk forms it directly from the new point there. The walk stays as accurate as
/// the tight reference's rounding, and `Φ(Φ⁻¹(x)) = x`.
#[test]
fn a_step_onto_the_next_centre_stays_accurate() {
    // ψ₁ (applied first going forward) narrow at 0; ψ₂ wide at (1, 0) with a long vector, so
    // that ψ₂⁻¹ takes x ≈ ψ₂(0) = (−1.56, 0) back to about 0, where e₁ ≈ 0 but
    // ρ₁²‖x − p₁‖² ≈ 243.
    let spec = ChainSpec {
        centers: vec![vec![0.0, 0.0], vec![1.0, 0.0]],
        vectors: vec![vec![0.03, 0.04], vec![-2.0, 0.0]],
        rhos: vec![10.0, 0.5],
    };
    let chain = Chain::new(&spec, 2).unwrap();
    let mut rng = Rng::new(5);
    let (mut y, mut back) = (vec![0.0; 2], vec![0.0; 2]);
    let (mut jac, mut tmp) = (vec![0.0; 4], vec![0.0; 4]);
    let (mut worst, mut worst_prev) = (0.0f64, 0.0f64);
    for _ in 0..2000 {
        let mut x = vec![0.0; 2];
        chain.forward_into(&rng.vec(2, 0.05), &mut x);
        chain
            .inverse_jacobian_into(&x, &mut y, &mut jac, &mut tmp)
            .unwrap();
        // the tight inverse: every root refined to the last bits
        let mut t = x.clone();
        for j in (0..2).rev() {
            let (p, v, rho) = (&spec.centers[j], &spec.vectors[j], spec.rhos[j]);
            let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
            for i in 0..2 {
                a += (t[i] - p[i]) * (t[i] - p[i]);
                b += (t[i] - p[i]) * v[i];
                c += v[i] * v[i];
            }
            let r = tight_root(a, b, c, rho * rho);
            for i in 0..2 {
                t[i] += r * v[i];
            }
        }
        worst = worst.max(max_abs_diff(&y, &t));
        let (mut yp, mut coef) = (vec![0.0; 2], vec![0.0; 2]);
        chain
            .inverse_recording_sparse_previous(&x, &mut yp, &mut coef)
            .unwrap();
        worst_prev = worst_prev.max(max_abs_diff(&yp, &t));
        chain.forward_into(&y, &mut back);
        assert!(max_abs_diff(&back, &x) < 1e-15, "Φ(Φ⁻¹(x)) at {x:?}");
    }
    eprintln!("inverse against the tight reference: {worst:e} (the previous walk {worst_prev:e})");
    assert!(
        worst <= 2.0 * worst_prev,
        "inverse against the tight reference: {worst:e} (the previous walk {worst_prev:e})"
    );
}
