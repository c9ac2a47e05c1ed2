//! The SEDS/GMR batch kernel's paths against each other and against the single point: the
//! runtime-selected AVX2 + FMA path (`Mixture::mean_batch_simd`, where the CPU has it), the
//! portable path (`Mixture::mean_batch_portable`) and the kernel before both
//! (`Mixture::mean_batch_previous`), on batches whose length is not a multiple of a block, single
//! points, one component, dimensions 1 to 4, and points far from every Gaussian (the AVX2
//! path's exponential against libm: `batch_kernels.rs`, `fast_exp_matches_libm`).

use dsmotion_core::testing::*;
use dsmotion_core::*;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Rows at several scales, with points so far from every mean that every component's weight
/// underflows against the nearest one's (`exp(−q/2)` of every `q` is 0 in f64, so only the shifted
/// log-weights give an answer) and points where every quadratic form overflows.
fn rows(rng: &mut Rng, d: usize, n: usize) -> Vec<f64> {
    let mut xs = Vec::with_capacity(n * d);
    for i in 0..n {
        let s = [0.3, 1.0, 3.0, 60.0, 2e3, 1e5][i % 6];
        xs.extend(rng.vec(d, s));
    }
    for (r, v) in [(2, 1e200), (13, -4e170), (29, 0.0), (31, 5e4), (64, -1e6)] {
        if r < n {
            xs[r * d..(r + 1) * d].fill(v);
            xs[r * d] = -0.5 * v;
        }
    }
    xs
}

fn single_points(model: &DsModel, xs: &[f64]) -> Vec<f64> {
    let d = model.dim();
    let mut out = vec![0.0; xs.len()];
    let mut ws = Workspace::for_field(model);
    for (x, o) in xs.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        ws.velocity(model, x, o).unwrap();
    }
    out
}

/// `a` and `b` agree row by row to `tol` relative to the experts' outputs at the row's point
/// (`Mixture::expert_scale`: where the experts cancel, `f` itself is small) and are finite.
fn assert_close(mix: &Mixture, xs: &[f64], a: &[f64], b: &[f64], tol: f64, what: &str) {
    let d = mix.input_dim();
    for (r, (ra, rb)) in a.chunks_exact(d).zip(b.chunks_exact(d)).enumerate() {
        let scale = mix.expert_scale(&xs[r * d..(r + 1) * d]);
        let err = max_abs_diff(ra, rb);
        assert!(
            err <= tol * scale && ra.iter().all(|v| v.is_finite()),
            "{what}, row {r}: {ra:?} vs {rb:?} (error {err:e}, scale {scale:e})"
        );
    }
}

fn check(model: &DsModel, mix: &Mixture, xs: &[f64], what: &str) {
    let d = model.dim();
    let single = single_points(model, xs);
    let mut portable = vec![f64::NAN; xs.len()];
    mix.mean_batch_portable(xs, &mut portable);
    assert_close(
        mix,
        xs,
        &portable,
        &single,
        1e-13,
        &format!("{what}: portable"),
    );
    if d == 2 || d == 3 {
        // the previous kernel: the same arithmetic, block for block
        let mut previous = vec![f64::NAN; xs.len()];
        mix.mean_batch_previous(xs, &mut previous);
        assert_eq!(bits(&previous), bits(&portable), "{what}: previous kernel");
    }
    let mut simd = vec![f64::NAN; xs.len()];
    if mix.mean_batch_simd(xs, &mut simd) {
        assert_close(mix, xs, &simd, &single, 1e-13, &format!("{what}: AVX2"));
        assert_close(
            mix,
            xs,
            &simd,
            &portable,
            1e-13,
            &format!("{what}: AVX2 vs portable"),
        );
        // what `velocity_batch` runs here, on any number of threads
        for threads in [1, 2] {
            let mut out = vec![f64::NAN; xs.len()];
            model
                .velocity_batch_parallel(xs, &mut out, threads)
                .unwrap();
            assert_eq!(bits(&out), bits(&simd), "{what}: {threads} thread(s)");
        }
    }
}

#[test]
fn every_batch_path_matches_the_single_point() {
    let mut rng = Rng::new(2024);
    let sizes = [1, 2, 15, 16, 17, 31, 32, 33, 65, 1000, 4099];
    for (d, k, n) in (1..=5)
        .flat_map(|d| [1, 2, 7, 16].map(|k| (d, k)).into_iter())
        .flat_map(|(d, k)| sizes.map(|n| (d, k, n)).into_iter())
    {
        let spec = random_seds(&mut rng, k, d);
        let xs = rows(&mut rng, d, n);
        let what = format!("d={d} K={k} n={n}");
        // the SEDS model and a GMR with the same mixture and offsets
        let offsets: Vec<Vec<f64>> = (0..k).map(|_| rng.vec(d, 1.0)).collect();
        let gmr = Gmr::new(&GmrSpec {
            offsets,
            slopes: spec.a.clone(),
            priors: spec.priors.clone(),
            means: spec.means.clone(),
            covariances: spec.covariances.clone(),
        })
        .unwrap();
        let seds = Seds::new(&spec).unwrap();
        check(
            &DsModel::Seds(seds.clone()),
            seds.mixture(),
            &xs,
            &format!("SEDS {what}"),
        );
        check(
            &DsModel::Gmr(gmr.clone()),
            gmr.mixture(),
            &xs,
            &format!("GMR {what}"),
        );
    }
}

/// Far from every Gaussian (hundreds of standard deviations: every unshifted log-weight is below
/// −746, so `exp` of each is 0) the batch still gives the nearest component's expert, as the
/// single point does, on a whole block of such points.
#[test]
fn far_points_where_every_weight_underflows() {
    let mut rng = Rng::new(8);
    for d in 1..=4 {
        let s = Seds::new(&random_seds(&mut rng, 7, d)).unwrap();
        let model = DsModel::Seds(s.clone());
        let mut xs = Vec::new();
        for i in 0..100 {
            let dir = rng.vec(d, 1.0);
            let n = dir.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-3);
            let r = [50.0, 300.0, 1e4, 1e7][i % 4];
            xs.extend(dir.iter().map(|v| v / n * r));
        }
        // 50 to 1e7 from the origin: most of them hundreds of standard deviations from every mean
        let mix = s.mixture();
        let single = single_points(&model, &xs);
        let mut out = vec![0.0; xs.len()];
        model.velocity_batch(&xs, &mut out).unwrap();
        assert_close(mix, &xs, &out, &single, 1e-13, &format!("d={d}"));
        let mut portable = vec![0.0; xs.len()];
        mix.mean_batch_portable(&xs, &mut portable);
        assert_close(
            mix,
            &xs,
            &portable,
            &single,
            1e-13,
            &format!("d={d} portable"),
        );
    }
}
