//! The structure-of-arrays GP predictor (`Gp::predict_into`) against the path it replaced
//! (`Gp::predict_reference`), and LMDS velocities on both: random models of every (d, m) the
//! fast path covers, point counts around its lane width, points near the data, far from it and
//! at the goal; both the AVX2 + FMA build (where the CPU has it) and the portable one.

use dsmotion_core::testing::*;
use dsmotion_core::*;

/// `(max_c |fast_c − ref_c| / max_c |ref_c|, max_c |fast_c − ref_c| / S_c)` at `x`, where
/// `S_c = Σ_r |k_r σ_f² α_rc|` is the scale of output `c`'s sum: the reference's own rounding
/// error is of order `N ε S_c`, so where the weights `α` cancel (ill-conditioned kernel
/// matrices) neither path is closer than that to the exact value, and the first ratio measures
/// that cancellation rather than the predictor.
fn gp_error(gp: &Gp, alpha: &nalgebra::DMatrix<f64>, x: &[f64]) -> (f64, f64) {
    let m = gp.output_dim();
    let mut s = vec![0.0; gp.scratch_len()];
    let (mut a, mut b) = (vec![0.0; m], vec![0.0; m]);
    gp.predict_reference(x, &mut a, &mut s);
    gp.predict_into(x, &mut b, &mut s);
    let size = a.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    if size == 0.0 {
        assert_eq!(a, b, "an all-zero reference output must stay exactly zero");
        return (0.0, 0.0);
    }
    let scale = abs_sum(gp.spec(), alpha, x);
    let mut by_scale = 0.0f64;
    for c in 0..m {
        by_scale = by_scale.max((a[c] - b[c]).abs() / scale[c].max(1e-300));
    }
    (max_abs_diff(&a, &b) / size, by_scale)
}

/// `α = (K + σ_n² I)⁻¹ Y`, computed here independently of the predictor (nalgebra Cholesky).
fn alpha_of(spec: &GpSpec) -> nalgebra::DMatrix<f64> {
    let n = spec.inputs.len();
    let m = spec.outputs[0].len();
    let mut k = nalgebra::DMatrix::<f64>::zeros(n, n);
    for a in 0..n {
        for b in 0..n {
            k[(a, b)] = kernel(spec, &spec.inputs[a], &spec.inputs[b]);
        }
        k[(a, a)] += spec.noise_variance;
    }
    let y = nalgebra::DMatrix::from_fn(n, m, |r, c| spec.outputs[r][c]);
    k.cholesky().unwrap().solve(&y)
}

fn kernel(spec: &GpSpec, a: &[f64], b: &[f64]) -> f64 {
    let q: f64 = a
        .iter()
        .zip(b)
        .zip(&spec.length_scales)
        .map(|((u, v), l)| ((u - v) / l).powi(2))
        .sum();
    spec.signal_variance * (-0.5 * q).exp()
}

/// `S_c = Σ_r |k(x, x_r) α_rc|` for each output `c`.
fn abs_sum(spec: &GpSpec, alpha: &nalgebra::DMatrix<f64>, x: &[f64]) -> Vec<f64> {
    let m = alpha.ncols();
    let mut s = vec![0.0; m];
    for (r, xr) in spec.inputs.iter().enumerate() {
        let k = kernel(spec, x, xr);
        for c in 0..m {
            s[c] += (k * alpha[(r, c)]).abs();
        }
    }
    s
}

fn points(rng: &mut Rng, spec: &GpSpec, goal: &[f64]) -> Vec<Vec<f64>> {
    let d = goal.len();
    let mut out = vec![goal.to_vec(), vec![0.0; d]];
    for r in spec.inputs.iter().take(20) {
        out.push(r.clone()); // on a training input
        out.push(r.iter().map(|v| v + 0.01 * rng.normal()).collect()); // near one
    }
    for scale in [0.5, 1.0, 3.0, 10.0, 100.0, 1e4] {
        for _ in 0..20 {
            out.push(rng.vec(d, scale));
        }
    }
    out
}

fn random_spec(rng: &mut Rng, n: usize, d: usize, m: usize, ell: f64) -> GpSpec {
    let mut spec = random_gp(rng, n, d, m);
    spec.length_scales = (0..d).map(|_| ell * rng.range(0.5, 1.5)).collect();
    spec.noise_variance = 1e-3;
    spec
}

#[test]
fn soa_predictor_matches_reference() {
    let mut rng = Rng::new(77);
    let (mut worst_rel, mut worst_scale) = (0.0f64, 0.0f64);
    let mut checked = 0;
    for (d, m) in [
        (2, 1),
        (2, 2),
        (3, 1),
        (3, 3),
        (3, 4),
        (3, 5),
        (2, 3),
        (4, 2),
    ] {
        for n in [1, 7, 8, 9, 100, 200] {
            for ell in [0.05, 0.3, 3.0] {
                let spec = random_spec(&mut rng, n, d, m, ell);
                let Ok(mut gp) = Gp::new(&spec) else {
                    continue; // an ill-conditioned draw
                };
                let alpha = alpha_of(&spec);
                let goal = rng.vec(d, 1.0);
                for simd in [true, false] {
                    gp.set_simd_path(simd);
                    for x in points(&mut rng, &spec, &goal) {
                        let (rel, scale) = gp_error(&gp, &alpha, &x);
                        // the plain relative bound where the sum does not cancel much
                        let size = {
                            let mut o = vec![0.0; m];
                            gp.predict_reference(&x, &mut o, &mut vec![0.0; d]);
                            o.iter().fold(0.0f64, |a, v| a.max(v.abs()))
                        };
                        let s_max = abs_sum(&spec, &alpha, &x)
                            .iter()
                            .fold(0.0f64, |a, v| a.max(*v));
                        if s_max <= 100.0 * size {
                            worst_rel = worst_rel.max(rel);
                        }
                        worst_scale = worst_scale.max(scale);
                        checked += 1;
                    }
                }
            }
        }
    }
    eprintln!(
        "{checked} points: worst |Δ|/max|ref| {worst_rel:.2e} (where S ≤ 100 max|ref|), worst |Δ_c|/S_c {worst_scale:.2e}"
    );
    assert!(checked > 3000);
    assert!(worst_rel <= 1e-12, "relative to the output: {worst_rel:e}");
    assert!(worst_scale <= 1e-13, "relative to S: {worst_scale:e}");
}

#[test]
fn soa_predictor_nan_and_infinite_inputs() {
    let mut rng = Rng::new(5);
    let gp = Gp::new(&random_gp(&mut rng, 50, 3, 4)).unwrap();
    let mut s = vec![0.0; gp.scratch_len()];
    let mut o = [0.0; 4];
    gp.predict_into(&[f64::NAN, 0.0, 0.0], &mut o, &mut s);
    assert!(o.iter().all(|v| v.is_nan()), "NaN in, NaN out: {o:?}");
    for x in [[f64::INFINITY, 0.0, 0.0], [0.0, f64::NEG_INFINITY, 1e300]] {
        let mut r = [1.0; 4];
        gp.predict_reference(&x, &mut r, &mut s);
        gp.predict_into(&x, &mut o, &mut s);
        assert_eq!(o, r);
        assert_eq!(o, [0.0; 4]);
    }
}

fn lmds_model(rng: &mut Rng, kind: ModulationKind, m: usize, n: usize, ell: f64) -> Option<Lmds> {
    let d = if kind == ModulationKind::Angle { 2 } else { 3 };
    let base = Seds::new(&random_seds(rng, 5, d)).ok()?;
    let goal = base.goal().to_vec();
    let gp = Gp::new(&random_spec(rng, n, d, m, ell)).ok()?;
    let opts = LmdsOptions {
        kind,
        goal,
        goal_radius: 0.05,
        blend_width: 0.2,
        kappa_min: -0.9,
        kappa_max: Some(2.0),
    };
    Lmds::new(DsModel::Seds(base), gp, opts).ok()
}

#[test]
fn lmds_velocity_matches_reference() {
    let mut rng = Rng::new(2026);
    let (mut worst, mut worst_plain) = (0.0f64, 0.0f64);
    let mut checked = 0;
    for (kind, m) in [
        (ModulationKind::Angle, 1),
        (ModulationKind::Angle, 2),
        (ModulationKind::AxisAngle, 3),
        (ModulationKind::AxisAngle, 4),
        (ModulationKind::AxisGamma, 4),
        (ModulationKind::AxisGamma, 5),
    ] {
        for n in [9, 100, 200] {
            for ell in [0.1, 0.5, 2.0] {
                let Some(fast) = lmds_model(&mut rng, kind, m, n, ell) else {
                    continue;
                };
                let slow = fast.clone().with_reference_gp(true);
                let alpha = alpha_of(fast.gp().spec());
                let d = fast.dim();
                let goal = fast.goal().to_vec();
                let spec = fast.gp().spec().clone();
                let mut pts = points(&mut rng, &spec, &goal);
                pts.push(goal.iter().map(|g| g + 0.06).collect()); // inside the blend
                let mut s = vec![0.0; fast.scratch_len()];
                let (mut a, mut b) = (vec![0.0; d], vec![0.0; d]);
                for x in pts {
                    slow.eval(&x, &mut a, &mut s).unwrap();
                    fast.eval(&x, &mut b, &mut s).unwrap();
                    let size = norm(&a);
                    if size == 0.0 {
                        assert_eq!(a, b);
                        continue;
                    }
                    // a velocity moves by about |v| times the GP output's error, which is of
                    // order ε S (see `gp_error`)
                    let s_max = abs_sum(&spec, &alpha, &x)
                        .iter()
                        .fold(1.0f64, |a, v| a.max(*v));
                    let rel = max_abs_diff(&a, &b) / size;
                    worst_plain = worst_plain.max(rel);
                    worst = worst.max(rel / s_max);
                    checked += 1;
                }
            }
        }
    }
    eprintln!(
        "{checked} LMDS velocities: worst |Δv|/|v| {worst_plain:.2e}, over max(1, S) {worst:.2e}"
    );
    assert!(checked > 1000);
    assert!(worst <= 1e-12, "{worst:e}");
}
