//! `cargo bench -p dsmotion-core`: single-point latency of every evaluator, and a check that the
//! single-point path performs zero heap allocations. Prints a Markdown table.
//!
//! Each row: the model is built once, 1024 random query points are prepared, then the evaluator
//! is called in a loop over them; the reported figure is the median over 15 repetitions of the
//! mean time per call (ns), with the best repetition beside it. Allocations are counted by a
//! counting global allocator over the timed calls.
#![allow(unsafe_code)] // the counting allocator below

use dsmotion_core::testing::*;
use dsmotion_core::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        System.realloc(p, l, n)
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

struct Row {
    name: String,
    target_ns: Option<f64>,
    before: Option<Timing>,
    after: Timing,
    /// Fraction of the translations the skipping inverse skipped (chains only).
    skipped: Option<f64>,
}

#[derive(Clone, Copy)]
struct Timing {
    median_ns: f64,
    best_ns: f64,
    allocs: usize,
}

/// A single-point evaluation `f(x, out)` under test.
type PointFn<'a> = dyn FnMut(&[f64], &mut [f64]) + 'a;

/// Calls per repetition so that one repetition of `f` takes about 20 ms.
fn calibrate(d: usize, pts: &[f64], f: &mut dyn FnMut(&[f64], &mut [f64])) -> usize {
    let n = pts.len() / d;
    let mut out = vec![0.0; d];
    let mut iters = 1024usize;
    loop {
        let t = Instant::now();
        for i in 0..iters {
            f(black_box(&pts[(i % n) * d..(i % n + 1) * d]), &mut out);
        }
        if t.elapsed().as_secs_f64() > 0.02 || iters > 1 << 26 {
            return iters;
        }
        iters *= 2;
    }
}

/// Median / best over 15 repetitions of the mean ns per call of each of `fs` (cycling over the
/// rows of `pts`, `d` columns), the functions alternating repetition by repetition so that a
/// change in the machine's load hits them alike; heap allocations counted over the timed calls.
fn time_alternating(d: usize, pts: &[f64], fs: &mut [&mut PointFn]) -> Vec<Timing> {
    let n = pts.len() / d;
    let mut out = vec![0.0; d];
    let iters: Vec<usize> = fs.iter_mut().map(|f| calibrate(d, pts, *f)).collect();
    // (`vec![v; n]` would clone the vectors without their capacity)
    let mut samples: Vec<Vec<f64>> = (0..fs.len()).map(|_| Vec::with_capacity(15)).collect();
    let mut allocs = vec![0usize; fs.len()];
    for _ in 0..15 {
        for (j, f) in fs.iter_mut().enumerate() {
            let a0 = ALLOCS.load(Ordering::Relaxed);
            let t = Instant::now();
            for i in 0..iters[j] {
                f(black_box(&pts[(i % n) * d..(i % n + 1) * d]), &mut out);
                black_box(&out);
            }
            samples[j].push(t.elapsed().as_secs_f64() * 1e9 / iters[j] as f64);
            allocs[j] += ALLOCS.load(Ordering::Relaxed) - a0; // `samples` is pre-reserved
        }
    }
    samples
        .into_iter()
        .zip(allocs)
        .map(|(mut s, allocs)| {
            s.sort_by(|a, b| a.partial_cmp(b).unwrap());
            Timing {
                median_ns: s[7],
                best_ns: s[0],
                allocs,
            }
        })
        .collect()
}

fn gaussian_points(rng: &mut Rng, d: usize, scale: f64) -> Vec<f64> {
    (0..1024 * d).map(|_| scale * rng.normal()).collect()
}

/// The public single-point path `Workspace::velocity` (checks included).
fn bench(name: &str, target_ns: Option<f64>, model: &DsModel, pts: &[f64]) -> Row {
    let mut ws = Workspace::for_field(model);
    let mut f = |x: &[f64], o: &mut [f64]| ws.velocity(model, x, o).unwrap();
    let after = time_alternating(model.dim(), pts, &mut [&mut f])[0];
    Row {
        name: name.into(),
        target_ns,
        before: None,
        after,
        skipped: None,
    }
}

/// A diffeomorphic DS: before = the previous path (`eval_previous`: the inverse on the solver
/// before the Lagrange series, recording every kernel value, then a second walk forward), after =
/// the public path (the walk with the exponents expanded in the previous root and the
/// inverse series after one exponential at Halley's first step).
fn bench_chain(name: &str, target_ns: Option<f64>, m: &DiffeoDs, pts: &[f64]) -> Row {
    let d = m.dim();
    let mut s = vec![0.0; m.scratch_len()];
    let mut before = |x: &[f64], o: &mut [f64]| {
        // the checks of `velocity_into`, then the previous path
        assert!(x.iter().all(|v| v.is_finite()));
        m.eval_previous(x, o, &mut s).unwrap();
        assert!(o.iter().all(|v| v.is_finite()));
    };
    let mut ws = Workspace::for_field(m);
    let mut after = |x: &[f64], o: &mut [f64]| ws.velocity(m, x, o).unwrap();
    let t = time_alternating(d, pts, &mut [&mut before, &mut after]);
    // the share of translations the inverse skips at these points
    let (k, mut skipped) = (m.chain().len(), 0usize);
    let (mut y, mut coef) = (vec![0.0; d], vec![0.0; k]);
    for x in pts.chunks_exact(d) {
        let z: Vec<f64> = m.latent_input(x);
        m.chain()
            .inverse_recording_sparse(&z, &mut y, &mut coef)
            .unwrap();
        skipped += coef.iter().filter(|c| **c < 0.0).count();
    }
    Row {
        name: name.into(),
        target_ns,
        before: Some(t[0]),
        after: t[1],
        skipped: Some(skipped as f64 / (k * pts.len() / d).max(1) as f64),
    }
}

fn seds(rng: &mut Rng, k: usize, d: usize) -> DsModel {
    DsModel::Seds(Seds::new(&random_seds(rng, k, d)).unwrap())
}

fn diffeo(rng: &mut Rng, k: usize, d: usize) -> DiffeoDs {
    DiffeoDs::new(&DiffeoSpec {
        chain: random_diffeo_chain(rng, k, d, 0.9),
        goal: vec![0.0; d],
        scaling: None,
        base: None,
    })
    .unwrap()
}

fn lmds(rng: &mut Rng, n: usize) -> DsModel {
    let base = seds(rng, 7, 3);
    let gp = Gp::new(&random_gp(rng, n, 3, 4)).unwrap();
    let opts = LmdsOptions {
        kind: ModulationKind::AxisAngle,
        goal: base.goal().unwrap().to_vec(),
        goal_radius: 0.05,
        blend_width: 0.1,
        kappa_min: -0.9,
        kappa_max: None,
    };
    DsModel::Lmds(Lmds::new(base, gp, opts).unwrap())
}

/// `m` (an LMDS model) with its GP on the path before the structure-of-arrays predictor.
fn lmds_reference(m: &DsModel) -> DsModel {
    match m {
        DsModel::Lmds(l) => DsModel::Lmds(l.clone().with_reference_gp(true)),
        _ => unreachable!("an LMDS model"),
    }
}

/// Before = `before` (the same model on its previous path), after = `after`, both through the
/// public path `Workspace::velocity`, alternating.
fn bench_pair(
    name: &str,
    target_ns: Option<f64>,
    before: &DsModel,
    after: &DsModel,
    pts: &[f64],
) -> Row {
    let (mut wb, mut wa) = (Workspace::for_field(before), Workspace::for_field(after));
    let mut fb = |x: &[f64], o: &mut [f64]| wb.velocity(before, x, o).unwrap();
    let mut fa = |x: &[f64], o: &mut [f64]| wa.velocity(after, x, o).unwrap();
    let t = time_alternating(after.dim(), pts, &mut [&mut fb, &mut fa]);
    Row {
        name: name.into(),
        target_ns,
        before: Some(t[0]),
        after: t[1],
        skipped: None,
    }
}

/// The GP mean alone (`Gp::predict_into`, N points, d = 3, 4 outputs as in the LMDS rows):
/// before = `predict_reference`, after = the structure-of-arrays path.
fn bench_gp(rng: &mut Rng, n: usize, pts: &[f64]) -> Row {
    let gp = Gp::new(&random_gp(rng, n, 3, 4)).unwrap();
    let (mut s, mut s2) = (vec![0.0; gp.scratch_len()], vec![0.0; gp.scratch_len()]);
    let (mut o4, mut o42) = ([0.0; 4], [0.0; 4]);
    let mut fb = |x: &[f64], o: &mut [f64]| {
        gp.predict_reference(x, &mut o4, &mut s);
        o.copy_from_slice(&o4[..3]);
    };
    let mut fa = |x: &[f64], o: &mut [f64]| {
        gp.predict_into(x, &mut o42, &mut s2);
        o.copy_from_slice(&o42[..3]);
    };
    let t = time_alternating(3, pts, &mut [&mut fb, &mut fa]);
    Row {
        name: format!("GP mean alone, N={n}, d=3, 4 outputs"),
        target_ns: None,
        before: Some(t[0]),
        after: t[1],
        skipped: None,
    }
}

/// The chains learnt on LASA shapes (`benches/make_lasa_chains.py`), with query points uniform
/// in the box the chain's centres span (grown by a quarter of its size), mapped to task space.
fn lasa_chains(rng: &mut Rng) -> Vec<(String, DiffeoDs, Vec<f64>)> {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../benches/data/lasa_diffeo");
    let mut files: Vec<_> = match std::fs::read_dir(&dir) {
        Ok(r) => r.filter_map(|e| e.ok().map(|e| e.path())).collect(),
        Err(_) => return vec![],
    };
    files.sort();
    let mut out = vec![];
    for path in files
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
    {
        let Ok((DsModel::Diffeomorphic(m), _)) = DsModel::load(&path) else {
            continue;
        };
        let spec = m.spec();
        let d = m.dim();
        let (mut lo, mut hi) = (vec![f64::INFINITY; d], vec![f64::NEG_INFINITY; d]);
        for c in &spec.chain.centers {
            for i in 0..d {
                lo[i] = lo[i].min(c[i]);
                hi[i] = hi[i].max(c[i]);
            }
        }
        let mut pts = Vec::with_capacity(1024 * d);
        for _ in 0..1024 {
            let z: Vec<f64> = (0..d)
                .map(|i| {
                    let w = hi[i] - lo[i];
                    rng.range(lo[i] - 0.25 * w, hi[i] + 0.25 * w)
                })
                .collect();
            // x = x* + S⁻¹ z (S diagonal in the learnt models; a general S: solve by rows)
            for i in 0..d {
                let sii = spec.scaling.as_ref().map_or(1.0, |s| s[i][i]);
                pts.push(spec.goal[i] + z[i] / sii);
            }
        }
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        out.push((name, m, pts));
    }
    out
}

/// One way of evaluating a batch into the given output.
type BatchFn<'a> = dyn FnMut(&mut [f64]) + 'a;

/// Batches of 10 000 points, SEDS K=7, d = 2 and 3: the row-by-row path on one thread, the
/// structure-of-arrays kernel as landed before the blocked rewrite (`mean_batch_previous`, one
/// thread: what `velocity_batch` ran), the new kernel's portable path, and `velocity_batch` (the
/// AVX2 path where the CPU has it) on one thread and split over `threads`. The variants take
/// turns round by round (median of 31 rounds), so a change in the machine's load hits them alike.
fn batch_rows(rng: &mut Rng) -> Vec<String> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut lines = vec![];
    for d in [2, 3] {
        let model = seds(rng, 7, d);
        let DsModel::Seds(s) = &model else {
            unreachable!()
        };
        let mix = s.mixture().clone();
        let n = 10_000;
        let xs: Vec<f64> = (0..n * d).map(|_| rng.normal()).collect();
        let mut out = vec![0.0; n * d];
        let mut ws = Workspace::for_field(&model);
        let simd = mix.mean_batch_simd(&xs[..d], &mut out[..d]);
        let mut variants: Vec<(String, Box<BatchFn>)> = vec![
            (
                "row by row, 1 thread".into(),
                Box::new(|o: &mut [f64]| {
                    for (x, y) in xs.chunks_exact(d).zip(o.chunks_exact_mut(d)) {
                        ws.velocity(&model, x, y).unwrap();
                    }
                }),
            ),
            (
                "previous SoA kernel, 1 thread (before)".into(),
                Box::new(|o: &mut [f64]| mix.mean_batch_previous(&xs, o)),
            ),
            (
                "blocked kernel, portable, 1 thread".into(),
                Box::new(|o: &mut [f64]| mix.mean_batch_portable(&xs, o)),
            ),
            (
                format!(
                    "blocked kernel, {}, 1 thread (after)",
                    if simd { "AVX2" } else { "portable" }
                ),
                Box::new(|o: &mut [f64]| model.velocity_batch(&xs, o).unwrap()),
            ),
            (
                format!("blocked kernel, forced split over {threads} threads"),
                Box::new(|o: &mut [f64]| {
                    let rows = n.div_ceil(threads);
                    std::thread::scope(|sc| {
                        for (x, y) in xs.chunks(rows * d).zip(o.chunks_mut(rows * d)) {
                            sc.spawn(|| model.velocity_batch(x, y).unwrap());
                        }
                    })
                }),
            ),
        ];
        let mut samples = vec![vec![]; variants.len()];
        for _ in 0..31 {
            for (s, (_, f)) in samples.iter_mut().zip(variants.iter_mut()) {
                let t = Instant::now();
                f(&mut out);
                s.push(t.elapsed().as_secs_f64() * 1e6);
            }
        }
        let med: Vec<f64> = samples
            .into_iter()
            .map(|mut s| {
                s.sort_by(|a, b| a.partial_cmp(b).unwrap());
                s[15]
            })
            .collect();
        for ((name, _), t) in variants.iter().zip(&med) {
            lines.push(format!(
                "| batch 10k, SEDS K=7 d={d}, {name} | {t:.0} µs | {:.1}× | {:.2}× |",
                med[0] / t,
                med[1] / t
            ));
        }
    }
    lines
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

fn fmt_ns(t: &Option<Timing>) -> String {
    t.map_or("—".into(), |t| format!("{:.1}", t.median_ns))
}

fn main() {
    // `cargo bench` passes --bench; `cargo bench -p dsmotion-core -- chain` times the chain
    // rows alone (the same chains and points).
    let only_chains = std::env::args().any(|a| a == "chain");
    let load_before = load_average();
    let mut rng = Rng::new(2024);
    let mut rows = vec![];
    for (name, d, target) in [
        ("SEDS K=7, d=2", 2, None),
        ("SEDS K=7, d=3", 3, Some(150.0)),
    ] {
        let m = seds(&mut rng, 7, d);
        let pts = gaussian_points(&mut rng, d, 1.0);
        if !only_chains {
            rows.push(bench(name, target, &m, &pts));
        }
    }
    for (k, d, target) in [
        (50, 2, None),
        (50, 3, None),
        (150, 2, None),
        (150, 3, Some(5_000.0)),
    ] {
        let m = diffeo(&mut rng, k, d);
        let pts = gaussian_points(&mut rng, d, 1.0);
        let name = format!("chain K={k}, d={d} (diffeomorphic DS, random)");
        rows.push(bench_chain(&name, target, &m, &pts));
    }
    for (name, m, pts) in lasa_chains(&mut rng) {
        let name = format!(
            "chain K={}, d={} (diffeomorphic DS, LASA {name})",
            m.chain().len(),
            m.dim()
        );
        rows.push(bench_chain(&name, None, &m, &pts));
    }
    let batch = if only_chains {
        vec![]
    } else {
        other_rows(&mut rng, &mut rows)
    };
    print_tables(&load_before, &rows, &batch);
}

/// The LMDS, GP and batch rows (after the chains, in this order, so the generator's stream
/// gives every model the same parameters as before).
fn other_rows(rng: &mut Rng, rows: &mut Vec<Row>) -> Vec<String> {
    // LMDS: before = the GP on `predict_reference` (the landed path), after = the public path
    let m = lmds(rng, 100);
    rows.push(bench_pair(
        "LMDS N=100 over SEDS K=7, d=3",
        None,
        &lmds_reference(&m),
        &m,
        &gaussian_points(rng, 3, 1.0),
    ));
    let m = lmds(rng, 200);
    rows.push(bench_pair(
        "LMDS N=200 over SEDS K=7, d=3",
        Some(2_000.0),
        &lmds_reference(&m),
        &m,
        &gaussian_points(rng, 3, 1.0),
    ));
    let base = lmds(rng, 200);
    let goal = base.goal().unwrap().to_vec();
    let speed = |b: DsModel| {
        let sm = SpeedModulated::new(
            b,
            SpeedSource::Constant(0.2),
            goal.clone(),
            1e-3,
            1e-6,
            0.05,
        );
        DsModel::SpeedModulated(sm.unwrap())
    };
    rows.push(bench_pair(
        "speed-modulated LMDS N=200, d=3",
        None,
        &speed(lmds_reference(&base)),
        &speed(base),
        &gaussian_points(rng, 3, 1.0),
    ));
    for n in [100, 200] {
        let pts = gaussian_points(rng, 3, 1.0);
        rows.push(bench_gp(rng, n, &pts));
    }
    batch_rows(rng)
}

fn print_tables(load_before: &str, rows: &[Row], batch: &[String]) {
    println!(
        "\nload average before: {load_before}; after: {}",
        load_average()
    );
    println!("\n| evaluator (single point, Rust) | before: median ns/call | after: median ns/call | before/after | after: best ns/call | target | heap allocations | translations skipped |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut ok = true;
    for r in rows {
        let target = match r.target_ns {
            Some(t) => {
                let pass = r.after.median_ns <= t;
                ok &= pass;
                format!("≤ {t:.0} {}", if pass { "✓" } else { "✗" })
            }
            None => "—".into(),
        };
        let allocs = r.after.allocs + r.before.map_or(0, |b| b.allocs);
        ok &= allocs == 0;
        let ratio = r.before.map_or("—".into(), |b| {
            format!("{:.2}×", b.median_ns / r.after.median_ns)
        });
        println!(
            "| {} | {} | {:.1} | {} | {:.1} | {} | {} | {} |",
            r.name,
            fmt_ns(&r.before),
            r.after.median_ns,
            ratio,
            r.after.best_ns,
            target,
            allocs,
            r.skipped
                .map_or("—".into(), |f| format!("{:.1} %", 100.0 * f))
        );
    }
    println!("\n| batch (Rust) | median | speed-up over row by row | over the previous kernel |\n|---|---:|---:|---:|");
    for line in batch {
        println!("{line}");
    }
    println!(
        "\nall targets met and zero allocations: {}",
        if ok { "yes" } else { "NO" }
    );
}
