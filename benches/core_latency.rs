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
    median_ns: f64,
    best_ns: f64,
    allocs: usize,
}

fn bench(name: &str, target_ns: Option<f64>, model: &DsModel, rng: &mut Rng, scale: f64) -> Row {
    let d = model.dim();
    let pts: Vec<f64> = (0..1024 * d).map(|_| scale * rng.normal()).collect();
    let mut ws = Workspace::for_field(model);
    let mut out = vec![0.0; d];
    // calibrate the inner loop to about 20 ms
    let mut iters = 1024usize;
    loop {
        let t = Instant::now();
        for i in 0..iters {
            let x = &pts[(i % 1024) * d..(i % 1024 + 1) * d];
            ws.velocity(model, black_box(x), &mut out).unwrap();
        }
        if t.elapsed().as_secs_f64() > 0.02 || iters > 1 << 26 {
            break;
        }
        iters *= 2;
    }
    let mut samples = Vec::with_capacity(15);
    let a0 = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..15 {
        let t = Instant::now();
        for i in 0..iters {
            let x = &pts[(i % 1024) * d..(i % 1024 + 1) * d];
            ws.velocity(model, black_box(x), &mut out).unwrap();
            black_box(&out);
        }
        samples.push(t.elapsed().as_secs_f64() * 1e9 / iters as f64);
    }
    let allocs = ALLOCS.load(Ordering::Relaxed) - a0; // `samples` is pre-reserved
    samples.sort_by(|a, b| a.partial_cmp(b).unwrap());
    Row {
        name: name.into(),
        target_ns,
        median_ns: samples[7],
        best_ns: samples[0],
        allocs,
    }
}

fn seds(rng: &mut Rng, k: usize, d: usize) -> DsModel {
    DsModel::Seds(Seds::new(&random_seds(rng, k, d)).unwrap())
}

fn diffeo(rng: &mut Rng, k: usize, d: usize) -> DsModel {
    DsModel::Diffeomorphic(
        DiffeoDs::new(&DiffeoSpec {
            chain: random_diffeo_chain(rng, k, d, 0.9),
            goal: vec![0.0; d],
            scaling: None,
            base: None,
        })
        .unwrap(),
    )
}

fn lmds(rng: &mut Rng, n: usize) -> DsModel {
    let base = seds(rng, 7, 3);
    let gp = Gp::new(&random_gp(rng, n, 3, 4)).unwrap();
    let opts = LmdsOptions {
        kind: ModulationKind::AxisAngle,
        goal: vec![0.0; 3],
        goal_radius: 0.05,
        blend_width: 0.1,
        kappa_min: -0.9,
        kappa_max: None,
    };
    DsModel::Lmds(Lmds::new(base, gp, opts).unwrap())
}

fn main() {
    // `cargo bench` passes --bench; ignore arguments.
    let mut rng = Rng::new(2024);
    let mut rows = vec![
        bench("SEDS K=7, d=2", None, &seds(&mut rng, 7, 2), &mut rng, 1.0),
        bench(
            "SEDS K=7, d=3",
            Some(150.0),
            &seds(&mut rng, 7, 3),
            &mut rng,
            1.0,
        ),
        bench(
            "chain K=50, d=2 (diffeomorphic DS)",
            None,
            &diffeo(&mut rng, 50, 2),
            &mut rng,
            1.0,
        ),
        bench(
            "chain K=50, d=3 (diffeomorphic DS)",
            None,
            &diffeo(&mut rng, 50, 3),
            &mut rng,
            1.0,
        ),
        bench(
            "chain K=150, d=2 (diffeomorphic DS)",
            None,
            &diffeo(&mut rng, 150, 2),
            &mut rng,
            1.0,
        ),
        bench(
            "chain K=150, d=3 (diffeomorphic DS)",
            Some(10_000.0),
            &diffeo(&mut rng, 150, 3),
            &mut rng,
            1.0,
        ),
        bench(
            "LMDS N=100 over SEDS K=7, d=3",
            None,
            &lmds(&mut rng, 100),
            &mut rng,
            1.0,
        ),
        bench(
            "LMDS N=200 over SEDS K=7, d=3",
            Some(2_000.0),
            &lmds(&mut rng, 200),
            &mut rng,
            1.0,
        ),
    ];
    let sm = DsModel::SpeedModulated(
        SpeedModulated::new(
            lmds(&mut rng, 200),
            SpeedSource::Constant(0.2),
            vec![0.0; 3],
            1e-3,
            1e-6,
            0.05,
        )
        .unwrap(),
    );
    rows.push(bench(
        "speed-modulated LMDS N=200, d=3",
        None,
        &sm,
        &mut rng,
        1.0,
    ));
    println!("\n| evaluator (single point, Rust) | median ns/call | best ns/call | target | heap allocations |");
    println!("|---|---:|---:|---:|---:|");
    let mut ok = true;
    for r in &rows {
        let target = match r.target_ns {
            Some(t) => {
                let pass = r.median_ns <= t;
                ok &= pass;
                format!("≤ {t:.0} {}", if pass { "✓" } else { "✗" })
            }
            None => "—".into(),
        };
        if r.allocs != 0 {
            ok = false;
        }
        println!(
            "| {} | {:.1} | {:.1} | {} | {} |",
            r.name, r.median_ns, r.best_ns, target, r.allocs
        );
    }
    println!(
        "\nall targets met and zero allocations: {}",
        if ok { "yes" } else { "NO" }
    );
}
