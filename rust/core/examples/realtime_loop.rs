//! A 1 kHz control loop with the core crate alone: the path to a real robot without Python.
//!
//! ```text
//! cargo run --release -p dsmotion-core --example realtime_loop -- MODEL.json [SECONDS] [x0,y0,...]
//! ```
//!
//! Loads a model file saved from Python (`model.save(path)`), then every millisecond reads the
//! state, evaluates ẋ = f(x) on the allocation-free path and integrates it (a kinematic stand-in
//! for the robot), waiting for the next deadline with a sleep-then-spin wait on a monotonic clock.
//! Prints the per-tick compute-time and lateness histograms and the number of deadline misses.
//! Without arguments it runs a built-in SEDS model for 2 s. A bad command line (SECONDS not a
//! finite number in (0, 3600], a start that is not `d` finite numbers) exits with code 2 and a
//! message; a model error during the run exits with code 1.

use dsmotion_core::testing::{random_seds, Rng};
use dsmotion_core::{DsModel, Seds, VectorField, Workspace};
use std::time::{Duration, Instant};

const PERIOD: Duration = Duration::from_millis(1);
/// Sleep until this long before the deadline, then spin.
const SPIN: Duration = Duration::from_micros(150);

fn histogram(name: &str, samples_ns: &mut [u64]) {
    samples_ns.sort_unstable();
    let q = |p: f64| samples_ns[((samples_ns.len() - 1) as f64 * p).round() as usize];
    println!(
        "{name}: median {:.2} µs, p90 {:.2} µs, p99 {:.2} µs, p99.9 {:.2} µs, max {:.2} µs",
        q(0.5) as f64 / 1e3,
        q(0.9) as f64 / 1e3,
        q(0.99) as f64 / 1e3,
        q(0.999) as f64 / 1e3,
        *samples_ns.last().unwrap() as f64 / 1e3
    );
    let edges = [
        1_000u64,
        2_000,
        5_000,
        10_000,
        20_000,
        50_000,
        100_000,
        300_000,
        1_000_000,
        u64::MAX,
    ];
    let mut lo = 0u64;
    for hi in edges {
        let n = samples_ns.iter().filter(|&&s| s >= lo && s < hi).count();
        if n > 0 {
            let label = if hi == u64::MAX {
                format!("≥ {} µs", lo / 1000)
            } else {
                format!("{}–{} µs", lo / 1000, hi / 1000)
            };
            println!(
                "  {label:>14} {n:>7} {}",
                "#".repeat(((n as f64 / samples_ns.len() as f64) * 50.0).ceil() as usize)
            );
        }
        lo = hi;
    }
}

/// The longest run the example accepts: one hour at 1 kHz (the per-tick histograms keep 2 × 8 bytes
/// per tick, 58 MB for an hour).
const MAX_SECONDS: f64 = 3600.0;

/// Print a usage error and exit with code 2 (bad command line), never a panic.
fn usage_error(msg: &str) -> ! {
    eprintln!("error: {msg}");
    eprintln!("usage: realtime_loop [MODEL.json [SECONDS [x0,y0,...]]]");
    std::process::exit(2);
}

/// SECONDS: a finite number with `0 < SECONDS <= MAX_SECONDS` that gives at least one tick.
fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("SECONDS is {s:?}, not a number"))?;
    if !v.is_finite() || v <= 0.0 {
        return Err(format!("SECONDS is {s:?}; it must be a finite number > 0"));
    }
    if v > MAX_SECONDS {
        return Err(format!(
            "SECONDS is {s:?}; at most {MAX_SECONDS} s (one hour) is supported"
        ));
    }
    if (v * 1000.0).round() < 1.0 {
        return Err(format!(
            "SECONDS is {s:?}; it must give at least one 1 ms tick"
        ));
    }
    Ok(v)
}

/// The start `x0,y0,...`: exactly `d` finite comma-separated numbers.
fn parse_start(s: &str, d: usize) -> Result<Vec<f64>, String> {
    let x = s
        .split(',')
        .enumerate()
        .map(|(i, v)| match v.trim().parse::<f64>() {
            Ok(f) if f.is_finite() => Ok(f),
            Ok(_) => Err(format!("coordinate {i} of the start ({:?}) is not finite", v.trim())),
            Err(_) => Err(format!("coordinate {i} of the start ({:?}) is not a number; the start must be comma-separated numbers", v.trim())),
        })
        .collect::<Result<Vec<f64>, String>>()?;
    if x.len() != d {
        return Err(format!(
            "the start has {} coordinates, the model has dimension {d}",
            x.len()
        ));
    }
    Ok(x)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (model, source) = match args.first() {
        Some(path) => match DsModel::load(std::path::Path::new(path)) {
            Ok((m, _)) => (m, path.clone()),
            Err(e) => {
                eprintln!("error: {e}");
                std::process::exit(2);
            }
        },
        None => {
            let mut rng = Rng::new(1);
            let mut spec = random_seds(&mut rng, 7, 3);
            spec.goal = vec![0.0; 3];
            (
                DsModel::Seds(Seds::new(&spec).expect("valid built-in model")),
                "built-in SEDS K=7, d=3".into(),
            )
        }
    };
    if args.len() > 3 {
        usage_error(&format!("expected at most 3 arguments, got {}", args.len()));
    }
    let seconds = match args.get(1) {
        Some(s) => parse_seconds(s).unwrap_or_else(|e| usage_error(&e)),
        None => 2.0,
    };
    let d = model.dim();
    let mut x: Vec<f64> = match args.get(2) {
        Some(s) => parse_start(s, d).unwrap_or_else(|e| usage_error(&e)),
        None => vec![1.0; d],
    };
    let goal = model.goal().map(|g| g.to_vec()).unwrap_or(vec![0.0; d]);
    let ticks = (seconds * 1000.0).round() as usize;
    let mut ws = Workspace::for_field(&model);
    let mut v = vec![0.0; d];
    let mut compute = Vec::with_capacity(ticks);
    let mut lateness = Vec::with_capacity(ticks);
    let mut misses = 0usize;
    let dt = PERIOD.as_secs_f64();
    println!(
        "model: {} ({}, dim {d}); {ticks} ticks at 1 kHz",
        source,
        model.type_name()
    );
    let start = Instant::now();
    let mut deadline = start + PERIOD;
    for _ in 0..ticks {
        let t0 = Instant::now();
        if let Err(e) = ws.velocity(&model, &x, &mut v) {
            eprintln!("error: {e}; stopping");
            std::process::exit(1);
        }
        for i in 0..d {
            x[i] += dt * v[i];
        }
        let t1 = Instant::now();
        compute.push((t1 - t0).as_nanos() as u64);
        if t1 > deadline {
            misses += 1;
        }
        // wait: coarse sleep, then spin to the deadline
        let now = Instant::now();
        if deadline > now + SPIN {
            std::thread::sleep(deadline - now - SPIN);
        }
        while Instant::now() < deadline {
            std::hint::spin_loop();
        }
        lateness.push(
            Instant::now()
                .saturating_duration_since(deadline)
                .as_nanos() as u64,
        );
        deadline += PERIOD;
    }
    let wall = start.elapsed().as_secs_f64();
    let dist = x
        .iter()
        .zip(&goal)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt();
    histogram("compute per tick", &mut compute);
    histogram("wake-up lateness", &mut lateness);
    println!("deadline misses: {misses} of {ticks} ({:.3}%); wall time {wall:.3} s; final distance to goal {dist:.3e}", 100.0 * misses as f64 / ticks as f64);
}
