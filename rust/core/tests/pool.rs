//! The persistent thread pool (`dsmotion_core::pool`): every task runs exactly once and before
//! `run` returns, many calls in a row, more tasks than threads, panics on a worker or on the
//! caller (re-raised, no hang, the pool usable afterwards), nested calls, concurrent callers
//! (which run on their own threads only), no allocation per call on the caller's thread, and
//! the SEDS kernel's result on 1, 2 and 3 threads bit for bit.
//!
//! The tests of this file share the process-wide pool and some need its workers (which serve a
//! call only while it is the only one in flight), so they take `SERIAL` first.

use dsmotion_core::pool;
use dsmotion_core::train_seds::{Objective, RateSpec, SedsObjectiveKernel, SedsObjectiveSpec};
use std::collections::HashSet;
use std::panic;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

#[path = "common/counting.rs"]
mod counting;
use counting::{Counting, ALLOCS, COUNTING};

#[global_allocator]
static GLOBAL: Counting = Counting;

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn on_worker() -> bool {
    std::thread::current()
        .name()
        .is_some_and(|n| n.starts_with("dsmotion-pool-"))
}

/// Waits (up to 20 s, for a loaded machine) until `flag` is set; whether it was.
fn wait_for(flag: &AtomicBool) -> bool {
    let start = Instant::now();
    while !flag.load(Ordering::Acquire) {
        if start.elapsed() > Duration::from_secs(20) {
            return false;
        }
        std::thread::sleep(Duration::from_micros(100));
    }
    true
}

/// Runs one call on `threads` threads in which the caller's first task waits until a worker has
/// taken a task (so the workers surely take part); returns the tasks each side ran.
fn call_with_a_worker(threads: usize, n: usize) -> (usize, usize) {
    let worker_in = AtomicBool::new(false);
    let (by_worker, by_caller) = (AtomicUsize::new(0), AtomicUsize::new(0));
    pool::run(threads, n, &|_| {
        if on_worker() {
            worker_in.store(true, Ordering::Release);
            std::thread::sleep(Duration::from_micros(200));
            by_worker.fetch_add(1, Ordering::AcqRel);
        } else {
            assert!(wait_for(&worker_in), "no worker took a task within 20 s");
            by_caller.fetch_add(1, Ordering::AcqRel);
        }
    });
    (by_worker.into_inner(), by_caller.into_inner())
}

#[test]
fn many_calls_run_every_task_once_before_returning() {
    let _s = serial();
    for call in 0..3000 {
        let n = 1 + call % 37;
        let threads = 1 + call % 4;
        let hits: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
        pool::run(threads, n, &|i| {
            if i % 5 == 0 {
                // a slow task: `run` must still wait for it
                std::thread::sleep(Duration::from_micros(20));
            }
            hits[i].fetch_add(1, Ordering::AcqRel);
        });
        for (i, h) in hits.iter().enumerate() {
            assert_eq!(h.load(Ordering::Acquire), 1, "call {call}, task {i}");
        }
    }
}

#[test]
fn more_tasks_than_threads_and_the_workers_take_part() {
    let _s = serial();
    let (w, c) = call_with_a_worker(2, 40);
    assert_eq!(w + c, 40);
    assert!(w >= 1 && c >= 1, "worker {w}, caller {c}");
    // more threads than tasks: at most one per task
    let (w, c) = call_with_a_worker(8, 2);
    assert_eq!((w, c), (1, 1));
    assert!(pool::workers() >= 1 && pool::workers() <= pool::MAX_WORKERS);
}

#[test]
fn a_panic_on_a_worker_is_raised_by_the_caller_and_the_pool_survives() {
    let _s = serial();
    for _ in 0..3 {
        let worker_in = AtomicBool::new(false);
        let done = AtomicUsize::new(0);
        let got = panic::catch_unwind(panic::AssertUnwindSafe(|| {
            pool::run(2, 16, &|_| {
                if on_worker() {
                    worker_in.store(true, Ordering::Release);
                    panic!("task failed on a worker");
                }
                assert!(wait_for(&worker_in));
                done.fetch_add(1, Ordering::AcqRel);
            })
        }));
        let payload = got.expect_err("the worker's panic must reach the caller");
        let msg = payload.downcast_ref::<&str>().copied().unwrap_or("");
        assert_eq!(msg, "task failed on a worker");
        // the tasks after the panic were not started (the caller's own current one ends)
        assert!(done.load(Ordering::Acquire) < 16);
        // the pool, its workers included, still serves calls
        let (w, c) = call_with_a_worker(2, 10);
        assert_eq!(w + c, 10);
        assert!(w >= 1);
    }
}

#[test]
fn a_panic_on_the_caller_waits_for_the_workers_then_propagates() {
    let _s = serial();
    let worker_in = AtomicBool::new(false);
    let worker_done = AtomicUsize::new(0);
    let got = panic::catch_unwind(panic::AssertUnwindSafe(|| {
        pool::run(2, 8, &|_| {
            if on_worker() {
                worker_in.store(true, Ordering::Release);
                std::thread::sleep(Duration::from_millis(5));
                worker_done.fetch_add(1, Ordering::AcqRel);
            } else {
                assert!(wait_for(&worker_in));
                panic!("task failed on the caller");
            }
        })
    }));
    assert!(got.is_err());
    // the worker's task that had begun ran to its end before `run` unwound
    assert!(worker_done.load(Ordering::Acquire) >= 1);
    let (w, c) = call_with_a_worker(2, 6);
    assert_eq!(w + c, 6);
}

#[test]
fn nested_calls_run_on_the_calling_thread() {
    let _s = serial();
    let total = AtomicUsize::new(0);
    pool::run(2, 6, &|_| {
        let me = std::thread::current().id();
        pool::run(2, 5, &|_| {
            assert_eq!(std::thread::current().id(), me);
            total.fetch_add(1, Ordering::AcqRel);
        });
    });
    assert_eq!(total.into_inner(), 30);
}

#[test]
fn a_call_while_another_is_in_flight_runs_on_its_own_thread() {
    let _s = serial();
    let a_in = AtomicBool::new(false);
    let release = AtomicBool::new(false);
    let b_threads = Mutex::new(HashSet::new());
    std::thread::scope(|s| {
        s.spawn(|| {
            pool::run(2, 4, &|_| {
                a_in.store(true, Ordering::Release);
                assert!(wait_for(&release));
            });
        });
        assert!(wait_for(&a_in));
        let me = std::thread::current().id();
        pool::run(2, 64, &|_| {
            b_threads
                .lock()
                .unwrap()
                .insert(std::thread::current().id());
            std::thread::sleep(Duration::from_micros(50));
        });
        release.store(true, Ordering::Release);
        let b = b_threads.lock().unwrap();
        assert_eq!(b.len(), 1);
        assert!(b.contains(&me));
    });
}

#[test]
fn concurrent_callers_get_their_own_results() {
    let _s = serial();
    std::thread::scope(|s| {
        for t in 0..4usize {
            s.spawn(move || {
                for call in 0..300usize {
                    let n = 3 + (call + t) % 20;
                    let out: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
                    pool::run(2, n, &|i| {
                        out[i].fetch_add(i * 1000 + t, Ordering::AcqRel);
                    });
                    for (i, o) in out.iter().enumerate() {
                        assert_eq!(o.load(Ordering::Acquire), i * 1000 + t);
                    }
                }
            });
        }
    });
    // and the workers serve a lone call again afterwards
    assert!(call_with_a_worker(2, 8).0 >= 1);
}

#[test]
fn a_call_on_two_threads_allocates_nothing_on_the_caller() {
    let _s = serial();
    let sum = AtomicUsize::new(0);
    let task = |i: usize| {
        sum.fetch_add(i, Ordering::Relaxed);
    };
    pool::run(2, 32, &task); // creates the worker if it was not there yet
    let mut v = vec![0u64; 100];
    COUNTING.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..200 {
        pool::run(2, 32, &task);
        pool::for_each_part(&mut v, 64, 2, |i, part| part[0] += i as u64);
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after, before);
    assert_eq!(sum.into_inner(), 201 * (31 * 32 / 2));
}

fn seds_spec(d: usize, n: usize, m: usize, objective: Objective) -> SedsObjectiveSpec {
    let x: Vec<f64> = (0..n * d)
        .map(|i| ((i * 7919) % 1013) as f64 / 500.0 - 1.0)
        .collect();
    let v: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(i, a)| -0.5 * a + 0.03 * ((i % 7) as f64 - 3.0))
        .collect();
    SedsObjectiveSpec {
        x,
        v,
        dim: d,
        n_components: 5,
        objective,
        weights: Some((0..n).map(|i| 0.5 + (i % 3) as f64).collect()),
        eps_a: 1e-2,
        eps_sigma: 1e-4,
        eps_s: 1e-4,
        tau: 1e-3,
        rate: (m > 0).then(|| RateSpec {
            points: (0..m * d).map(|i| 0.5 + (i % 5) as f64 * 0.3).collect(),
            far: None,
            scale: None,
            min_rate: 1.0,
            rate_weight: 0.5,
        }),
    }
}

#[test]
fn the_seds_kernel_is_the_same_bit_for_bit_on_1_2_3_threads() {
    let _s = serial();
    for objective in [Objective::Likelihood, Objective::Mse, Objective::SedsError] {
        for (d, n, m) in [
            (2, 2766, 458),
            (1, 50, 0),
            (3, 129, 7),
            (4, 1000, 300),
            (6, 700, 90),
        ] {
            let spec = seds_spec(d, n, m, objective);
            let mut ker = SedsObjectiveKernel::new(&spec).unwrap();
            let theta: Vec<f64> = (0..ker.size())
                .map(|i| ((i * 31 % 11) as f64 - 5.0) * 0.05)
                .collect();
            let mut g1 = vec![0.0; ker.size()];
            let j1 = ker.value_and_grad(&theta, &mut g1, 1).unwrap();
            for threads in [2, 3, 1, 2] {
                for _ in 0..3 {
                    let mut g = vec![0.0; ker.size()];
                    let j = ker.value_and_grad(&theta, &mut g, threads).unwrap();
                    assert_eq!(j.to_bits(), j1.to_bits(), "{objective:?} d={d} n={n}");
                    assert!(g.iter().zip(&g1).all(|(a, b)| a.to_bits() == b.to_bits()));
                }
            }
        }
    }
}

#[test]
fn a_seds_kernel_call_on_two_threads_allocates_nothing_on_the_caller() {
    let _s = serial();
    let mut ker = SedsObjectiveKernel::new(&seds_spec(2, 2766, 458, Objective::SedsError)).unwrap();
    let theta: Vec<f64> = (0..ker.size()).map(|i| (i % 7) as f64 * 0.03).collect();
    let mut g = vec![0.0; ker.size()];
    ker.value_and_grad(&theta, &mut g, 2).unwrap(); // the worker exists from here on
    COUNTING.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..20 {
        ker.value_and_grad(&theta, &mut g, 2).unwrap();
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after, before);
}
