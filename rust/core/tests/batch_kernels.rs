//! The structure-of-arrays batch path of GMR/SEDS and its threaded split give every row of the
//! single-point path (bit for bit, `f64::to_bits`, but in dimensions 1 to 4, whose kernel's
//! branch-free exponential agrees to 1e-13 relative), with the same errors.

use dsmotion_core::testing::*;
use dsmotion_core::*;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn rows(rng: &mut Rng, d: usize, n: usize) -> Vec<f64> {
    let mut xs = Vec::with_capacity(n * d);
    for i in 0..n {
        let s = [0.01, 1.0, 3.0, 30.0, 1e3][i % 5];
        xs.extend(rng.vec(d, s));
    }
    // far rows (every quadratic form overflows: the scale-safe branch) and exact zeros
    for (r, v) in [(3, 1e200), (17, -3e160), (40, 0.0)] {
        if r < n {
            xs[r * d..(r + 1) * d].fill(v);
            xs[r * d] = v * 0.5;
        }
    }
    xs
}

/// Every row of the batch (on 1-3 threads) against the single point: bit for bit, but for
/// dimensions 1 to 4, whose block kernel takes the weights' exponential from
/// `gmm::exp_weight` (within an ulp of libm's) and agrees to 1e-13 relative to the experts'
/// outputs (`Mixture::expert_scale`); there the libm
/// kernel (`Mixture::mean_batch_libm`) is bit for bit, and the batch is the same bit for bit
/// whatever the number of threads.
fn check_model(model: &DsModel, mix: &Mixture, xs: &[f64], what: &str) {
    let d = model.dim();
    let mut single = vec![0.0; xs.len()];
    let mut ws = Workspace::for_field(model);
    for (x, o) in xs.chunks_exact(d).zip(single.chunks_exact_mut(d)) {
        ws.velocity(model, x, o).unwrap();
    }
    let mut first: Option<Vec<f64>> = None;
    for threads in [1, 2, 3] {
        let mut out = vec![0.0; xs.len()];
        model
            .velocity_batch_parallel(xs, &mut out, threads)
            .unwrap();
        if d <= 4 {
            for (r, (a, b)) in out.chunks_exact(d).zip(single.chunks_exact(d)).enumerate() {
                // relative to the experts' outputs (where they cancel, `f` is small)
                let scale = mix.expert_scale(&xs[r * d..(r + 1) * d]);
                let err = max_abs_diff(a, b);
                assert!(
                    err <= 1e-13 * scale,
                    "{what}: {threads} thread(s), row {r}: {a:?} vs {b:?}"
                );
            }
            match &first {
                None => first = Some(out),
                Some(f) => assert_eq!(bits(&out), bits(f), "{what}: {threads} thread(s)"),
            }
        } else {
            assert_eq!(bits(&out), bits(&single), "{what}: {threads} thread(s)");
        }
    }
    let mut libm = vec![0.0; xs.len()];
    mix.mean_batch_libm(xs, &mut libm);
    assert_eq!(bits(&libm), bits(&single), "{what}: the libm kernel");
}

#[test]
fn seds_and_gmr_batches_match_single_points() {
    let mut rng = Rng::new(99);
    for d in [1, 2, 3, 4] {
        for k in [1, 2, 7, 20] {
            for n in [1, 7, 8, 9, 63, 1000, 20_011] {
                let s = Seds::new(&random_seds(&mut rng, k, d)).unwrap();
                let seds = DsModel::Seds(s.clone());
                let xs = rows(&mut rng, d, n);
                check_model(&seds, s.mixture(), &xs, &format!("SEDS d={d} K={k} n={n}"));
                let s = random_seds(&mut rng, k, d);
                let g = Gmr::new(&GmrSpec {
                    priors: s.priors,
                    means: s.means,
                    covariances: s.covariances,
                    slopes: s.a,
                    offsets: (0..k).map(|_| rng.vec(d, 1.0)).collect(),
                })
                .unwrap();
                let gmr = DsModel::Gmr(g.clone());
                check_model(&gmr, g.mixture(), &xs, &format!("GMR d={d} K={k} n={n}"));
            }
        }
    }
}

#[test]
fn batch_errors_name_the_first_bad_row() {
    let mut rng = Rng::new(5);
    let seds = DsModel::Seds(Seds::new(&random_seds(&mut rng, 7, 3)).unwrap());
    let mut xs = rows(&mut rng, 3, 100);
    xs[41 * 3 + 2] = f64::NAN;
    xs[77 * 3] = f64::INFINITY;
    let mut out = vec![0.0; xs.len()];
    for threads in [1, 2] {
        let err = seds
            .velocity_batch_parallel(&xs, &mut out, threads)
            .unwrap_err();
        assert!(
            matches!(&err, CoreError::InvalidInput { name, reason } if name == "x[41]" && reason.contains("entry 2 is NaN")),
            "{err}"
        );
    }
    // a GMR whose output dimension differs from its input is not a vector field
    let s = random_seds(&mut rng, 2, 3);
    let gmr = DsModel::Gmr(
        Gmr::new(&GmrSpec {
            priors: s.priors,
            means: s.means,
            covariances: s.covariances,
            slopes: (0..2).map(|_| vec![rng.vec(3, 1.0)]).collect(),
            offsets: vec![vec![0.0]; 2],
        })
        .unwrap(),
    );
    let err = gmr.velocity_batch(&xs[..6], &mut out[..6]).unwrap_err();
    assert!(err.to_string().contains("not a vector field"), "{err}");
}

/// `gmm::exp_weight` (the branch-free exponential of the mixture weights) and
/// `gmm::exp_weight_fma` (the AVX2 path's, in fused multiply-adds: outside an FMA context
/// `mul_add` is libm's correctly rounded `fma`, the same values) are within one ulp of libm's
/// `exp` over their whole domain `[−746, 0]`, subnormal results included, and exact at 0.
#[test]
fn fast_exp_matches_libm() {
    let ulps = |a: f64, b: f64| (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs();
    let exps: [fn(f64) -> f64; 2] = [gmm::exp_weight, gmm::exp_weight_fma];
    for (name, exp) in ["exp_weight", "exp_weight_fma"].into_iter().zip(exps) {
        assert_eq!(exp(0.0), 1.0, "{name}");
        assert_eq!(exp(-0.0), 1.0, "{name}");
        let mut worst = 0u64;
        let n = 2_000_000;
        for i in 0..=n {
            let t = -746.0 * (i as f64) / (n as f64);
            worst = worst.max(ulps(exp(t), t.exp()));
        }
        let mut rng = Rng::new(5);
        for _ in 0..200_000 {
            // small arguments (weights near 1), the subnormal range and around the reduction's
            // half-way points k ln 2 ± ln 2 / 2
            for t in [
                -rng.uniform() * 1e-6,
                -708.0 - 38.0 * rng.uniform(),
                -(rng.range(0.0, 1076.0).round() + 0.5) * std::f64::consts::LN_2,
            ] {
                if t >= -746.0 {
                    worst = worst.max(ulps(exp(t), t.exp()));
                }
            }
        }
        assert!(worst <= 1, "{name} is {worst} ulps from libm");
    }
}
