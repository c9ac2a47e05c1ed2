//! The latent integrators (`dsmotion_core::latent`) against the `x`-space kernels they stand in
//! for, on random chains (d = 2, 3; with and without scaling and base; plain, speed-modulated,
//! speed-limited), their fallbacks, the models they must not take, and allocations (a counting
//! global allocator: a latent row's steps allocate nothing, a single latent evaluation neither).

use dsmotion_core::integrate::{dp_arrivals, rk4_reach, DpOptions, Scaled, Step};
use dsmotion_core::latent::{self, Latent};
use dsmotion_core::testing::*;
use dsmotion_core::*;

#[path = "common/counting.rs"]
mod counting;
use counting::{allocations, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

fn diffeo(rng: &mut Rng, k: usize, d: usize, scaled: bool, base: bool) -> DsModel {
    let scaling = scaled.then(|| {
        (0..d)
            .map(|i| {
                (0..d)
                    .map(|j| if i == j { 0.5 + 0.3 * i as f64 } else { 0.0 })
                    .collect()
            })
            .collect()
    });
    let base = base.then(|| {
        (0..d)
            .map(|i| {
                (0..d)
                    .map(|j| match (i, j) {
                        _ if i == j => 1.0 + 0.5 * i as f64,
                        (0, 1) => 0.8,
                        (1, 0) => -0.8,
                        _ => 0.0,
                    })
                    .collect()
            })
            .collect()
    });
    DsModel::Diffeomorphic(
        DiffeoDs::new(&DiffeoSpec {
            chain: random_diffeo_chain(rng, k, d, 0.8),
            goal: (0..d).map(|i| 0.1 * i as f64).collect(),
            scaling,
            base,
        })
        .unwrap(),
    )
}

fn modulated(rng: &mut Rng, base: DsModel) -> DsModel {
    let d = base.dim();
    let goal = base.goal().unwrap().to_vec();
    let gp = Gp::new(&random_gp(rng, 30, d, 1)).unwrap();
    DsModel::SpeedModulated(
        SpeedModulated::new(base, SpeedSource::Gp(gp), goal, 0.3, 1e-6, 0.05).unwrap(),
    )
}

fn limited(base: DsModel, v: f64) -> DsModel {
    DsModel::SpeedLimited(SpeedLimited::new(base, v).unwrap())
}

/// Plain, modulated, modulated and limited, limited: for d = 2 and 3.
fn models(seed: u64) -> Vec<DsModel> {
    models_in(seed, &[2, 3])
}

/// [`models`] for the dimensions `dims`.
fn models_in(seed: u64, dims: &[usize]) -> Vec<DsModel> {
    let mut rng = Rng::new(seed);
    let mut out = vec![];
    for &d in dims {
        out.push(diffeo(&mut rng, 30, d, d == 3, d == 2));
        let b = diffeo(&mut rng, 30, d, true, true);
        let m = modulated(&mut rng, b);
        out.push(m.clone());
        out.push(limited(m, 0.6));
        out.push(limited(diffeo(&mut rng, 30, d, false, false), 0.4));
    }
    out
}

fn starts(rng: &mut Rng, n: usize, d: usize) -> Vec<f64> {
    (0..n * d).map(|_| rng.range(-1.5, 1.5)).collect()
}

#[test]
fn describe_takes_chains_under_scalar_layers_only() {
    let mut rng = Rng::new(1);
    let plain = diffeo(&mut rng, 10, 2, false, false);
    assert_eq!(latent::describe(&plain).as_deref(), Some("diffeomorphic"));
    let wrapped = limited(modulated(&mut rng, plain.clone()), 1.0);
    assert_eq!(
        latent::describe(&wrapped).as_deref(),
        Some("speed_limited(speed_modulated(diffeomorphic))")
    );
    let seds = DsModel::Seds(Seds::new(&random_seds(&mut rng, 3, 2)).unwrap());
    assert_eq!(latent::describe(&seds), None);
    assert_eq!(latent::describe(&limited(seds, 1.0)), None);
}

#[test]
fn the_latent_velocity_is_the_models() {
    // at y = Φ⁻¹(S(x − x*)) the latent evaluation gives x back and the model's f(x)
    for model in models(2) {
        let d = model.dim();
        let centre = vec![0.2; d];
        for frame in [None, Some((&centre[..], 3.0))] {
            let lat = Latent::new(&model, frame).unwrap().unwrap();
            let scaled;
            let f: &dyn VectorField = match frame {
                None => &model,
                Some((c, s)) => {
                    scaled = Scaled::new(&model, c, s).unwrap();
                    &scaled
                }
            };
            let mut rng = Rng::new(5);
            for _ in 0..20 {
                let z0 = starts(&mut rng, 1, d);
                let mut s = vec![0.0; lat.scratch_len()];
                let (mut y, mut z, mut v) = (vec![0.0; d], vec![0.0; d], vec![0.0; d]);
                lat.to_latent(&z0, &mut y, &mut s).unwrap();
                lat.eval(&y, true, &mut z, &mut v, &mut s).unwrap();
                let want = f.velocity(&z0).unwrap();
                assert!(max_abs_diff(&z, &z0) < 1e-12, "{z:?} vs {z0:?}");
                let err = max_abs_diff(&v, &want) / norm(&want).max(1e-3);
                assert!(
                    err < 1e-10,
                    "{} frame {:?}: {v:?} vs {want:?}",
                    model.type_name(),
                    frame
                );
            }
        }
    }
}

/// Largest relative difference of the finite entries of `u` (arrival times) from `v`.
fn rel(u: &[f64], v: &[f64]) -> f64 {
    u.iter()
        .zip(v)
        .filter(|(a, _)| a.is_finite())
        .map(|(a, b)| ((a - b) / a.max(0.1)).abs())
        .fold(0.0, f64::max)
}

#[test]
fn latent_rk4_agrees_with_the_x_space_kernel_to_its_accuracy() {
    let (mut same, mut all) = (0, 0);
    for model in models(3) {
        let d = model.dim();
        let mut rng = Rng::new(7);
        let xs = starts(&mut rng, 60, d);
        let goal = model.goal().unwrap().to_vec();
        let h = 0.01;
        // positions after 60 steps (no row arrives at tol = 1e-9), against RK4 at h/16
        let run = |lat: bool, k: usize| {
            let (dt, n) = (Step::All(h / k as f64), 60 * k);
            if lat {
                latent::rk4_reach(&model, None, &xs, &goal, 1e-9, dt, n, 4, 2).unwrap()
            } else {
                rk4_reach(&model, &xs, &goal, 1e-9, dt, n, 4, 2).unwrap()
            }
        };
        let (a, b, r) = (run(false, 1), run(true, 1), run(false, 16));
        let err_x = max_abs_diff(&a.samples, &r.samples);
        let err_latent = max_abs_diff(&b.samples, &r.samples);
        // measured: the latent error equals the x-space one (speed layers: the y-ODE is
        // nonlinear through c) or is far smaller (plain chains: 4e-8 against 2.7e-3)
        assert!(
            err_latent <= 1.01 * err_x + 1e-9,
            "{err_latent:e} vs {err_x:e}"
        );
        // decisions and arrival steps at the metric's tolerance
        for n_steps in [60, 2000] {
            let a = rk4_reach(&model, &xs, &goal, 0.02, Step::All(h), n_steps, 4, 1).unwrap();
            let b = latent::rk4_reach(&model, None, &xs, &goal, 0.02, Step::All(h), n_steps, 4, 2)
                .unwrap();
            for (sa, sb) in a.arrival_steps.iter().zip(&b.arrival_steps) {
                all += 1;
                same += usize::from(sa == sb);
                match (sa, sb) {
                    (Some(p), Some(q)) => assert!(p.abs_diff(*q) <= 1, "{p} vs {q}"),
                    (None, None) => {}
                    other => assert!(n_steps == 60, "{other:?}"), // only at a short horizon
                }
            }
        }
    }
    // measured 950 of 960 (the differing rows are on model 0, whose x-space RK4 is off by
    // 2.7e-3 at this step: an arrival one step earlier or later)
    assert!(same as f64 >= 0.98 * all as f64, "{same} of {all}");
}

#[test]
fn the_adaptive_reach_finds_the_flows_arrival_step() {
    // against x-space RK4 at h/16: the arrival step ⌈t*/h⌉ of the (nearly) exact flow
    let (mut exact, mut all) = (0, 0);
    for model in models(11) {
        let d = model.dim();
        let mut rng = Rng::new(12);
        let xs = starts(&mut rng, 25, d);
        let goal = model.goal().unwrap().to_vec();
        let (tol, h, n) = (0.02, 0.02, 1000);
        let r = rk4_reach(&model, &xs, &goal, tol, Step::All(h / 16.0), 16 * n, 4, 2).unwrap();
        let b =
            latent::reach_adaptive(&model, None, &xs, &goal, tol, Step::All(h), n, 4, 2).unwrap();
        let x = rk4_reach(&model, &xs, &goal, tol, Step::All(h), n, 4, 2).unwrap();
        assert_eq!(r.reached, b.reached);
        assert_eq!(x.reached, b.reached);
        for (sr, sb) in r.arrival_steps.iter().zip(&b.arrival_steps) {
            let (Some(sr), Some(sb)) = (sr, sb) else {
                continue;
            };
            let want = sr.div_ceil(16);
            all += 1;
            exact += usize::from(want == *sb);
            assert!(want.abs_diff(*sb) <= 1, "{want} vs {sb}");
        }
    }
    assert!(exact as f64 >= 0.97 * all as f64, "{exact} of {all}");
}

#[test]
fn latent_dp_agrees_with_the_x_space_kernel_to_its_accuracy() {
    for model in models(4) {
        let d = model.dim();
        let mut rng = Rng::new(9);
        let xs = starts(&mut rng, 30, d);
        let goal = model.goal().unwrap().to_vec();
        let (lo, hi) = (vec![-2.0; d], vec![2.0; d]);
        let mut opts = DpOptions {
            tol: 0.01,
            dt: 0.05,
            step_tol: 1e-4,
            speed_box: Some((&lo, &hi)),
            threads: 2,
            max_steps: None,
        };
        let hz = vec![40.0; 30];
        let a = dp_arrivals(&model, &xs, &goal, &hz, &opts).unwrap();
        let b = latent::dp_arrivals(&model, None, &xs, &goal, &hz, &opts).unwrap();
        opts.step_tol = 1e-9;
        let r = dp_arrivals(&model, &xs, &goal, &hz, &opts).unwrap();
        for (ta, tb) in a.times.iter().zip(&b.times) {
            assert_eq!(ta.is_nan(), tb.is_nan(), "{ta} vs {tb}");
        }
        // measured on these chains: the x-space arrival times are within 5e-4 to 3e-2 of the
        // step_tol = 1e-9 reference, the latent ones within 8e-5 to 7e-3 (at most 1.4x the
        // x-space error)
        let (ex, el) = (rel(&r.times, &a.times), rel(&r.times, &b.times));
        assert!(el <= 2.0 * ex + 1e-3, "{el:e} vs {ex:e}");
        assert!((a.max_speed - b.max_speed).abs() <= 1e-2 * a.max_speed);
        assert!(b.evaluations > 0);
    }
}

#[test]
fn other_models_keep_the_x_space_kernel_bit_for_bit() {
    let mut rng = Rng::new(6);
    let d = 2;
    let inner = diffeo(&mut rng, 20, d, false, false);
    let seds = DsModel::Seds(Seds::new(&random_seds(&mut rng, 3, d)).unwrap());
    let xs = starts(&mut rng, 20, d);
    for model in [seds, limited(DsModel::Linear(lin(d)), 0.5)] {
        let goal = model.goal().unwrap().to_vec();
        let a = rk4_reach(&model, &xs, &goal, 0.01, Step::All(0.01), 500, 4, 1).unwrap();
        let b =
            latent::rk4_reach(&model, None, &xs, &goal, 0.01, Step::All(0.01), 500, 4, 1).unwrap();
        assert_eq!(a, b);
    }
    drop(inner);
}

fn lin(d: usize) -> LinearDs {
    LinearDs::new(&LinearSpec {
        a: (0..d)
            .map(|i| (0..d).map(|j| if i == j { -1.0 } else { 0.0 }).collect())
            .collect(),
        goal: vec![0.0; d],
    })
    .unwrap()
}

#[test]
fn a_row_that_overflows_falls_back_to_the_x_space_kernel_and_its_error() {
    // a start near f64::MAX: S(x − x*) overflows, the latent start is not finite, and the
    // x-space kernel reports the row as it always did
    let mut rng = Rng::new(8);
    let plain = diffeo(&mut rng, 10, 2, true, true);
    let wrapped = limited(modulated(&mut rng, plain.clone()), 1.0);
    for model in [plain, wrapped] {
        let xs = [0.5, 0.5, 1.7e308, -1.7e308];
        let goal = model.goal().unwrap().to_vec();
        let a = rk4_reach(&model, &xs, &goal, 0.01, Step::All(0.01), 100, 4, 1);
        let b = latent::rk4_reach(&model, None, &xs, &goal, 0.01, Step::All(0.01), 100, 4, 1);
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert!(a.is_err());
        let opts = DpOptions {
            tol: 0.01,
            dt: 0.05,
            step_tol: 1e-4,
            speed_box: None,
            threads: 1,
            max_steps: None,
        };
        let a = dp_arrivals(&model, &xs, &goal, &[5.0, 5.0], &opts);
        let b = latent::dp_arrivals(&model, None, &xs, &goal, &[5.0, 5.0], &opts);
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }
}

#[test]
fn latent_rows_allocate_per_call_not_per_step() {
    let mut rng = Rng::new(10);
    let b = diffeo(&mut rng, 40, 3, true, true);
    let model = limited(modulated(&mut rng, b), 0.5);
    let xs: Vec<f64> = (0..12).map(|i| 0.3 + 0.1 * (i % 5) as f64).collect();
    let goal = vec![0.0; 3];
    let centre = model.goal().unwrap().to_vec();
    let frame = Some((&centre[..], 2.0));
    let rk = |n: usize| {
        allocations(|| {
            let r = latent::rk4_reach(&model, frame, &xs, &goal, 1e-9, Step::All(1e-3), n, 8, 1)
                .unwrap();
            assert!(r.reached.iter().all(|r| !r));
        })
    };
    assert_eq!(rk(10), rk(1000));
    let ad = |n: usize| {
        allocations(|| {
            let dt = Step::All(1e-3);
            let r = latent::reach_adaptive(&model, frame, &xs, &goal, 1e-9, dt, n, 8, 1).unwrap();
            assert!(r.reached.iter().all(|r| !r));
        })
    };
    assert_eq!(ad(10), ad(1000));
    let dp = |horizon: f64| {
        allocations(|| {
            let opts = DpOptions {
                tol: 1e-9,
                dt: 1e-3,
                step_tol: 1e-4,
                speed_box: Some((&[-1.0; 3], &[1.0; 3])),
                threads: 1,
                max_steps: None,
            };
            let out = latent::dp_arrivals(&model, frame, &xs, &goal, &[horizon; 4], &opts).unwrap();
            assert!(out.evaluations > 0);
        })
    };
    assert_eq!(dp(0.01), dp(2.0));
    // one latent evaluation allocates nothing
    let lat = Latent::new(&model, frame).unwrap().unwrap();
    let mut s = vec![0.0; lat.scratch_len()];
    let (mut y, mut z, mut f) = (vec![0.0; 3], vec![0.0; 3], vec![0.0; 3]);
    let n = allocations(|| {
        lat.to_latent(&xs[..3], &mut y, &mut s).unwrap();
        for _ in 0..100 {
            lat.eval(&y, true, &mut z, &mut f, &mut s).unwrap();
        }
    });
    assert_eq!(n, 0);
}

#[test]
#[ignore]
fn timing_latent_eval() {
    let mut rng = Rng::new(10);
    let b = diffeo(&mut rng, 150, 2, true, false);
    let plain = b.clone();
    let model = limited(modulated(&mut rng, b), 0.5);
    for m in [&plain, &model] {
        let lat = Latent::new(m, None).unwrap().unwrap();
        let mut s = vec![0.0; lat.scratch_len()];
        let (mut y, mut z, mut f) = (vec![0.0; 2], vec![0.0; 2], vec![0.0; 2]);
        let x0 = [0.3, -0.4];
        lat.to_latent(&x0, &mut y, &mut s).unwrap();
        let n = 200000;
        let t = std::time::Instant::now();
        let mut acc = 0.0;
        for i in 0..n {
            y[0] += 1e-9 * (i % 3) as f64;
            acc += lat.eval(&y, true, &mut z, &mut f, &mut s).unwrap();
        }
        let te = t.elapsed().as_secs_f64() / n as f64 * 1e9;
        let t = std::time::Instant::now();
        for i in 0..n {
            y[0] += 1e-9 * (i % 3) as f64;
            lat.eval(&y, false, &mut z, &mut f, &mut s).unwrap();
        }
        let tf = t.elapsed().as_secs_f64() / n as f64 * 1e9;
        let mut ws = Workspace::for_field(m);
        let t = std::time::Instant::now();
        for _ in 0..n / 10 {
            ws.velocity(m, &x0, &mut f).unwrap();
            acc += f[0];
        }
        let tx = t.elapsed().as_secs_f64() / (n / 10) as f64 * 1e9;
        println!(
            "{}: latent eval {te:.0} ns, forward-only {tf:.0} ns, x-space eval {tx:.0} ns ({acc})",
            m.type_name()
        );
    }
}

/// Bit patterns of an `Arrivals` (NaN times compare equal).
fn bits(a: &integrate::Arrivals) -> (Vec<u64>, Vec<u64>, u64, Option<Vec<u64>>, usize) {
    let b = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    (
        b(&a.times),
        b(&a.final_distances),
        a.max_speed.to_bits(),
        a.max_at.as_deref().map(b),
        a.evaluations,
    )
}

#[test]
fn lock_step_rows_are_the_row_by_row_kernel_bit_for_bit() {
    // d = 2 and 3 walk the lanes with a fixed dimension, 1 and 4 with the generic walk
    let all = models(12).into_iter().chain(models_in(40, &[1, 4]));
    for (m, model) in all.enumerate() {
        let d = model.dim();
        let mut rng = Rng::new(20 + m as u64);
        // 23 rows (groups of 8 with a partial one), one at the goal, one that falls back
        let mut xs = starts(&mut rng, 23, d);
        xs[..d].copy_from_slice(model.goal().unwrap());
        let mut big = xs.clone();
        big[5 * d] = 1.7e308;
        let goal = model.goal().unwrap().to_vec();
        let hz: Vec<f64> = (0..23).map(|i| 0.5 + 0.4 * i as f64).collect();
        let (lo, hi) = (vec![-1.0; d], vec![1.0; d]);
        let centre = vec![0.2; d];
        for (threads, frame) in [(1, None), (2, None), (2, Some((&centre[..], 3.0)))] {
            let opts = DpOptions {
                tol: 0.01,
                dt: 0.05,
                step_tol: 1e-4,
                speed_box: Some((&lo, &hi)),
                threads,
                max_steps: None,
            };
            let a = latent::dp_arrivals(&model, frame, &xs, &goal, &hz, &opts).unwrap();
            let b = latent::dp_arrivals_by_row(&model, frame, &xs, &goal, &hz, &opts).unwrap();
            assert_eq!(bits(&a), bits(&b), "model {m}");
            assert!(a.times.iter().any(|t| t.is_finite()), "model {m}");
            // a row that falls back to the x-space kernel (which may fail on it)
            let a = latent::dp_arrivals(&model, frame, &big, &goal, &hz, &opts);
            let b = latent::dp_arrivals_by_row(&model, frame, &big, &goal, &hz, &opts);
            match (a, b) {
                (Ok(a), Ok(b)) => assert_eq!(bits(&a), bits(&b), "model {m}"),
                (a, b) => assert_eq!(format!("{a:?}"), format!("{b:?}"), "model {m}"),
            }
        }
    }
}

#[test]
fn a_step_budget_stops_the_same_rows_in_lock_step_and_row_by_row() {
    for (m, model) in models(12).into_iter().enumerate() {
        let d = model.dim();
        let mut rng = Rng::new(40 + m as u64);
        let xs = starts(&mut rng, 23, d);
        let goal = model.goal().unwrap().to_vec();
        let hz = vec![20.0; 23];
        let free = DpOptions {
            tol: 0.01,
            dt: 0.05,
            step_tol: 1e-4,
            speed_box: None,
            threads: 2,
            max_steps: None,
        };
        let all = latent::dp_arrivals(&model, None, &xs, &goal, &hz, &free).unwrap();
        assert!(all.exhausted.iter().all(|e| !e), "model {m}");
        // a budget below what some rows need: those stop, the others are unchanged
        let mut sorted = all.steps.clone();
        sorted.sort_unstable();
        let budget = sorted[11].max(1);
        let opts = DpOptions {
            max_steps: Some(budget),
            ..free
        };
        let a = latent::dp_arrivals(&model, None, &xs, &goal, &hz, &opts).unwrap();
        let b = latent::dp_arrivals_by_row(&model, None, &xs, &goal, &hz, &opts).unwrap();
        assert_eq!(bits(&a), bits(&b), "model {m}");
        assert_eq!(
            (&a.steps, &a.exhausted),
            (&b.steps, &b.exhausted),
            "model {m}"
        );
        let eb = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(eb(&a.ends), eb(&b.ends), "model {m}");
        for i in 0..23 {
            let over = all.steps[i] > budget;
            assert_eq!(a.exhausted[i], over, "model {m} row {i}");
            assert_eq!(a.steps[i], all.steps[i].min(budget), "model {m} row {i}");
            if over {
                assert!(a.times[i].is_nan(), "model {m} row {i}");
            } else {
                assert_eq!(
                    a.times[i].to_bits(),
                    all.times[i].to_bits(),
                    "model {m} row {i}"
                );
            }
        }
    }
}

#[test]
#[ignore]
fn timing_lock_step_rows() {
    // a chain of LASA size (K = 150, d = 2) under a speed GP and a limit, 56 rows, one thread,
    // the lock-step and the row-by-row kernel alternately
    let mut rng = Rng::new(10);
    let b = diffeo(&mut rng, 150, 2, true, false);
    let model = limited(modulated(&mut rng, b), 0.5);
    let xs = starts(&mut rng, 56, 2);
    let goal = model.goal().unwrap().to_vec();
    let hz = vec![30.0; 56];
    let (lo, hi) = (vec![-2.0; 2], vec![2.0; 2]);
    let opts = DpOptions {
        tol: 0.01,
        dt: 0.05,
        step_tol: 1e-4,
        speed_box: Some((&lo, &hi)),
        threads: 1,
        max_steps: None,
    };
    let (mut tl, mut tr) = (0.0, 0.0);
    for _ in 0..5 {
        let t = std::time::Instant::now();
        let a = latent::dp_arrivals(&model, None, &xs, &goal, &hz, &opts).unwrap();
        tl += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let b = latent::dp_arrivals_by_row(&model, None, &xs, &goal, &hz, &opts).unwrap();
        tr += t.elapsed().as_secs_f64();
        assert_eq!(bits(&a), bits(&b));
        println!("evaluations {}", a.evaluations);
    }
    println!(
        "lock step {:.2} ms, row by row {:.2} ms per call: {:.2}x",
        tl / 5.0 * 1e3,
        tr / 5.0 * 1e3,
        tr / tl
    );
    // the adaptive reach of the convergence rate: 300 starts, 2000 steps of 0.01
    let xs = starts(&mut rng, 300, 2);
    let (mut tl, mut tr) = (0.0, 0.0);
    for _ in 0..3 {
        let dt = Step::All(0.01);
        let t = std::time::Instant::now();
        let a = latent::reach_adaptive(&model, None, &xs, &goal, 0.01, dt, 2000, 8, 1).unwrap();
        tl += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let b =
            latent::reach_adaptive_by_row(&model, None, &xs, &goal, 0.01, dt, 2000, 8, 1).unwrap();
        tr += t.elapsed().as_secs_f64();
        assert_eq!(a.arrival_steps, b.arrival_steps);
    }
    println!(
        "reach: lock step {:.2} ms, row by row {:.2} ms per call: {:.2}x",
        tl / 3.0 * 1e3,
        tr / 3.0 * 1e3,
        tr / tl
    );
}

#[test]
#[ignore]
fn lock_step_rows_on_saved_models() {
    // DSMOTION_LATENT_CASES="model.json:args.json,...": models and acceptance-check arguments
    // saved from Python (starts, goal, tol, hz, dt, step_tol, lo, hi, centre, scale)
    let Ok(cases) = std::env::var("DSMOTION_LATENT_CASES") else {
        return;
    };
    for case in cases.split(',') {
        let (mp, ap) = case.split_once(':').unwrap();
        let (model, _) = DsModel::load(std::path::Path::new(mp)).unwrap();
        let a: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(ap).unwrap()).unwrap();
        let v = |k: &str| -> Vec<f64> {
            match &a[k] {
                serde_json::Value::Array(r) => r
                    .iter()
                    .flat_map(|x| match x {
                        serde_json::Value::Array(q) => {
                            q.iter().map(|y| y.as_f64().unwrap()).collect()
                        }
                        y => vec![y.as_f64().unwrap()],
                    })
                    .collect(),
                y => vec![y.as_f64().unwrap()],
            }
        };
        let (xs, goal, hz, lo, hi, centre) = (
            v("starts"),
            v("goal"),
            v("hz"),
            v("lo"),
            v("hi"),
            v("centre"),
        );
        let opts = DpOptions {
            tol: v("tol")[0],
            dt: v("dt")[0],
            step_tol: v("step_tol")[0],
            speed_box: Some((&lo, &hi)),
            threads: 2,
            max_steps: None,
        };
        let frame = Some((&centre[..], v("scale")[0]));
        let t = std::time::Instant::now();
        let l = latent::dp_arrivals(&model, frame, &xs, &goal, &hz, &opts).unwrap();
        let tl = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let r = latent::dp_arrivals_by_row(&model, frame, &xs, &goal, &hz, &opts).unwrap();
        let tr = t.elapsed().as_secs_f64();
        println!(
            "{mp}: bit for bit {}, {} evaluations, {:.1} vs {:.1} ms",
            bits(&l) == bits(&r),
            l.evaluations,
            tl * 1e3,
            tr * 1e3
        );
        assert_eq!(bits(&l), bits(&r));
    }
}

#[test]
fn lock_step_reach_is_the_row_by_row_reach_bit_for_bit() {
    for (m, model) in models(13).into_iter().enumerate() {
        let d = model.dim();
        let mut rng = Rng::new(40 + m as u64);
        let mut xs = starts(&mut rng, 21, d);
        xs[..d].copy_from_slice(model.goal().unwrap());
        let mut big = xs.clone();
        big[3 * d] = 1.7e308;
        let goal = model.goal().unwrap().to_vec();
        let hs: Vec<f64> = (0..21).map(|i| 0.01 + 0.002 * i as f64).collect();
        let centre = vec![0.1; d];
        let cases = [
            (Step::All(0.02), None, 1, 300),
            (Step::PerRow(&hs), None, 2, 200),
            (Step::All(0.02), Some((&centre[..], 2.0)), 2, 40),
        ];
        for (dt, frame, threads, n_steps) in cases {
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let run = |x: &[f64], lock: bool| {
                let g = &goal;
                if lock {
                    latent::reach_adaptive(&model, frame, x, g, 0.02, dt, n_steps, 5, threads)
                } else {
                    latent::reach_adaptive_by_row(
                        &model, frame, x, g, 0.02, dt, n_steps, 5, threads,
                    )
                }
            };
            let (a, b) = (run(&xs, true).unwrap(), run(&xs, false).unwrap());
            assert_eq!(a.reached, b.reached, "model {m}");
            assert_eq!(a.arrival_steps, b.arrival_steps, "model {m}");
            assert_eq!(bits(&a.samples), bits(&b.samples), "model {m}");
            assert!(a.reached.iter().any(|r| *r), "model {m}");
            let (a, b) = (run(&big, true), run(&big, false));
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "model {m}");
        }
    }
}
