//! A persistent pool of worker threads for the core's batch kernels.
//!
//! [`run`] cuts a call into `n` numbered tasks and runs them on the calling thread and up to
//! `threads − 1` workers of one process-wide pool. The workers are created once, lazily, the
//! first time a call asks for them (so a process that never asks has none), and then wait for
//! the next call: first by a short spin ([`SPIN`]) on the pool's job counter, then parked
//! on a condition variable (a futex), so an idle pool uses no CPU. Tasks are handed out one at
//! a time from an atomic counter: whoever is free takes the next one, the calling thread
//! included, so a worker that is late to wake up (or descheduled on a busy machine) only means
//! the caller does more of the tasks itself. A call allocates nothing (the job lives on the
//! caller's stack); the pool grows by a thread only when a call asks for more threads than it
//! has.
//!
//! **Which tasks run where does not change what they compute**: a task must write only its
//! own output (a kernel's block of partial sums, a block of rows), and the caller combines the
//! outputs in task order afterwards, so results are the same bit for bit for every number of
//! threads.
//!
//! **No oversubscription**: the workers serve one call at a time and only while it is the only
//! call of [`run`] in flight in the process. A call that starts while another one is running
//! (e.g. a second SEDS candidate fitted on another Python thread, or a nested call from inside a
//! task) runs all its tasks on its own thread, and the workers of the first call stop taking new
//! tasks as soon as the second call starts (the first caller finishes the rest). So k threads
//! calling [`run`] at once keep at most k cores busy (plus a task a worker had already begun).
//!
//! **Panics**: a panic in a task (on any thread) is caught, the remaining tasks are not started,
//! and once every thread has left the call the first payload is re-raised on the calling thread
//! (as `std::thread::scope` does); the workers survive it and the pool stays usable.

use std::any::Any;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

/// How long an idle worker spins for the next call before it parks. Short: it catches calls
/// made back to back, and a worker that parks costs a call only its wake-up time (the caller
/// takes tasks meanwhile), whereas a spinning worker takes CPU time from the caller's own
/// process when the machine is busy.
pub const SPIN: Duration = Duration::from_micros(20);

/// How long a caller that has run out of tasks spins for the workers' last ones before it
/// parks (about two of the SEDS objective's blocks).
pub const WAIT_SPIN: Duration = Duration::from_micros(50);

/// The most worker threads the pool creates.
pub const MAX_WORKERS: usize = 63;

type Payload = Box<dyn Any + Send + 'static>;

/// One call's tasks: `run(i)` for i in 0..n.
struct Job<'a> {
    run: &'a (dyn Fn(usize) + Sync + 'a),
    n: usize,
    next: AtomicUsize,
    panic: Mutex<Option<Payload>>,
}

struct State {
    /// The job being served (None between calls).
    job: Option<&'static Job<'static>>,
    /// How many workers may still join it.
    seats: usize,
    /// Workers created.
    workers: usize,
    /// Workers parked on `wake`.
    sleeping: usize,
    /// Whether the caller is parked on `idle`.
    waiting: bool,
}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
    idle: Condvar,
    /// Bumped (under `state`) for every job posted: what an idle worker spins on.
    epoch: AtomicU64,
    /// Workers inside the current job.
    active: AtomicUsize,
    /// Threads inside [`run`].
    callers: AtomicUsize,
    /// Whether a call owns the workers.
    busy: AtomicBool,
    /// The process that created the workers (a forked child has none of them: it runs every
    /// call on its calling thread).
    pid: u32,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // nothing panics while the pool's locks are held, but a poisoned lock must not hang the pool
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn shared() -> &'static Shared {
    static POOL: OnceLock<Shared> = OnceLock::new();
    POOL.get_or_init(|| Shared {
        state: Mutex::new(State {
            job: None,
            seats: 0,
            workers: 0,
            sleeping: 0,
            waiting: false,
        }),
        wake: Condvar::new(),
        idle: Condvar::new(),
        epoch: AtomicU64::new(0),
        active: AtomicUsize::new(0),
        callers: AtomicUsize::new(0),
        busy: AtomicBool::new(false),
        pid: std::process::id(),
    })
}

/// Spins until `done()` or about `limit` has passed; whether `done()` became true.
fn spin_until(limit: Duration, done: impl Fn() -> bool) -> bool {
    let start = Instant::now();
    let mut i: u32 = 0;
    loop {
        if done() {
            return true;
        }
        std::hint::spin_loop();
        i = i.wrapping_add(1);
        if i % 64 == 0 && start.elapsed() >= limit {
            return done();
        }
    }
}

/// Takes tasks of `job` until none is left (a worker also stops when another call has
/// started); panics are caught and kept in the job.
fn work(pool: &Shared, job: &Job<'_>, worker: bool) {
    loop {
        if worker && pool.callers.load(Ordering::Relaxed) > 1 {
            return;
        }
        let i = job.next.fetch_add(1, Ordering::Relaxed);
        if i >= job.n {
            return;
        }
        if let Err(p) = panic::catch_unwind(AssertUnwindSafe(|| (job.run)(i))) {
            // no further task starts; the first payload is the one re-raised
            job.next.store(job.n, Ordering::Relaxed);
            let mut slot = lock(&job.panic);
            if slot.is_none() {
                *slot = Some(p);
            }
        }
    }
}

fn worker_loop(pool: &'static Shared, mut seen: u64) {
    loop {
        spin_until(SPIN, || pool.epoch.load(Ordering::Acquire) != seen);
        let job = {
            let mut st = lock(&pool.state);
            loop {
                let epoch = pool.epoch.load(Ordering::Acquire);
                if epoch != seen {
                    seen = epoch;
                    if let (Some(job), true) = (st.job, st.seats > 0) {
                        st.seats -= 1;
                        pool.active.fetch_add(1, Ordering::AcqRel);
                        break job;
                    }
                }
                st.sleeping += 1;
                st = pool.wake.wait(st).unwrap_or_else(|e| e.into_inner());
                st.sleeping -= 1;
            }
        };
        work(pool, job, true);
        let st = lock(&pool.state);
        if pool.active.fetch_sub(1, Ordering::AcqRel) == 1 && st.waiting {
            pool.idle.notify_one();
        }
    }
}

/// Leaves a call of [`run`]: `callers` is decremented however the call ends.
struct Caller<'a>(&'a Shared);

impl Drop for Caller<'_> {
    fn drop(&mut self) {
        self.0.callers.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Ends the job the workers serve: no worker joins it any more, and this returns only when
/// every worker that joined has left it (also when the caller unwinds).
struct Close<'a>(&'a Shared);

impl Drop for Close<'_> {
    fn drop(&mut self) {
        let pool = self.0;
        {
            let mut st = lock(&pool.state);
            st.job = None;
            st.seats = 0;
        }
        if !spin_until(WAIT_SPIN, || pool.active.load(Ordering::Acquire) == 0) {
            let mut st = lock(&pool.state);
            while pool.active.load(Ordering::Acquire) != 0 {
                st.waiting = true;
                st = pool.idle.wait(st).unwrap_or_else(|e| e.into_inner());
            }
            st.waiting = false;
        }
        pool.busy.store(false, Ordering::Release);
    }
}

/// Runs `task(i)` for every i in 0..n on the calling thread and up to `threads − 1` workers of
/// the pool (module documentation), and returns when all have run.
///
/// The calling thread alone runs them, in order, when `threads <= 1`, `n <= 1`, another call is
/// in flight, the process is a fork of the one that created the pool, or no worker thread can
/// be created.
///
/// # Panics
/// Re-raises the first panic of a task, after every thread has left the call.
pub fn run(threads: usize, n: usize, task: &(dyn Fn(usize) + Sync)) {
    let pool = shared();
    pool.callers.fetch_add(1, Ordering::AcqRel);
    let _caller = Caller(pool);
    let helpers = threads.min(n).saturating_sub(1).min(MAX_WORKERS);
    if helpers == 0
        || pool.callers.load(Ordering::Acquire) > 1
        || std::process::id() != pool.pid
        || pool.busy.swap(true, Ordering::AcqRel)
    {
        (0..n).for_each(task);
        return;
    }
    let job = Job {
        run: task,
        n,
        next: AtomicUsize::new(0),
        panic: Mutex::new(None),
    };
    // SAFETY: the erased reference lets the workers see `job` (and `task`, which it borrows)
    // only between here and the drop of `close` below: they take it from `state.job` only under
    // the lock, while it is there; `Close::drop` (which runs however this function is left, also
    // by unwinding) clears `state.job` under the lock and then waits until `active` (the workers
    // that took it) is 0 again, and a worker decrements `active` only after its last use of the
    // job. So no worker uses the reference after `job` and `task` go out of scope
    // (tests: pool::tests, rust/core/tests/pool.rs).
    #[allow(unsafe_code)]
    let erased: &'static Job<'static> =
        unsafe { std::mem::transmute::<&Job<'_>, &'static Job<'static>>(&job) };
    let close = Close(pool);
    {
        let mut st = lock(&pool.state);
        let epoch = pool.epoch.load(Ordering::Acquire);
        while st.workers < helpers {
            let spawned = std::thread::Builder::new()
                .name(format!("dsmotion-pool-{}", st.workers))
                .spawn(move || worker_loop(pool, epoch));
            if spawned.is_err() {
                break;
            }
            st.workers += 1;
        }
        st.seats = helpers.min(st.workers);
        st.job = Some(erased);
        pool.epoch.store(epoch + 1, Ordering::Release);
        if st.sleeping > 0 {
            pool.wake.notify_all();
        }
    }
    work(pool, &job, false);
    drop(close);
    if let Some(p) = job.panic.into_inner().unwrap_or_else(|e| e.into_inner()) {
        panic::resume_unwind(p);
    }
}

/// Workers created so far (0 until a call first asks for more than one thread).
pub fn workers() -> usize {
    lock(&shared().state).workers
}

/// Runs `task(offset, chunk)` on `items` cut into contiguous chunks of `len` items (the last may
/// be shorter), on up to `threads` threads ([`run`]); `offset` is the chunk's first index in
/// `items`. Each chunk is handed to exactly one call of `task`. When that would make more than
/// [`MAX_PARTS`] chunks, the chunks are the smallest multiple of `len` that makes at most that
/// many (so chunks of whole rows stay whole rows).
///
/// # Panics
/// Re-raises the first panic of `task` ([`run`]).
pub fn for_each_chunk<T: Send>(
    items: &mut [T],
    len: usize,
    threads: usize,
    task: impl Fn(usize, &mut [T]) + Sync,
) {
    let len = len.max(1);
    let len = len * items.len().div_ceil(len * MAX_PARTS).max(1);
    let mut slots: [Mutex<Option<&mut [T]>>; MAX_PARTS] = std::array::from_fn(|_| Mutex::new(None));
    let mut used = 0;
    for (slot, chunk) in slots.iter_mut().zip(items.chunks_mut(len)) {
        *slot.get_mut().unwrap_or_else(|e| e.into_inner()) = Some(chunk);
        used += 1;
    }
    let slots = &slots;
    let run_chunk = |i: usize| {
        let chunk = lock(&slots[i]).take();
        if let Some(chunk) = chunk {
            task(i * len, chunk);
        }
    };
    run(threads, used, &run_chunk);
}

/// [`for_each_chunk`] with `items` cut into `parts` chunks of equal length (at most
/// [`MAX_PARTS`]; the last may be shorter).
///
/// # Panics
/// Re-raises the first panic of `task` ([`run`]).
pub fn for_each_part<T: Send>(
    items: &mut [T],
    parts: usize,
    threads: usize,
    task: impl Fn(usize, &mut [T]) + Sync,
) {
    let parts = parts.clamp(1, MAX_PARTS);
    for_each_chunk(items, items.len().div_ceil(parts), threads, task);
}

/// The most chunks [`for_each_chunk`] cuts a slice into.
pub const MAX_PARTS: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn every_task_runs_once() {
        for threads in [1, 2, 3, 8] {
            for n in [0, 1, 2, 5, 100] {
                let hits: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
                run(threads, n, &|i| {
                    hits[i].fetch_add(1, Ordering::Relaxed);
                });
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
            }
        }
    }

    #[test]
    fn chunks_are_whole_multiples_of_the_length_at_their_offsets() {
        for len in [0, 1, 5, 100, 1001, 6400] {
            for rows in [1, 3, 64, 100] {
                let mut v = vec![usize::MAX; len];
                for_each_chunk(&mut v, rows, 2, |offset, chunk| {
                    assert!(
                        offset % rows == 0
                            && (chunk.len() % rows == 0 || offset + chunk.len() == len)
                    );
                    for (j, x) in chunk.iter_mut().enumerate() {
                        assert_eq!(*x, usize::MAX, "visited twice");
                        *x = offset + j;
                    }
                });
                assert!(v.iter().enumerate().all(|(i, &x)| x == i), "{len} {rows}");
            }
        }
    }

    #[test]
    fn parts_cover_the_slice_in_order() {
        for len in [0, 1, 3, 64, 65, 1000] {
            for parts in [1, 2, 7, 64, 200] {
                let mut v = vec![0usize; len];
                for_each_part(&mut v, parts, 3, |offset, part| {
                    part.iter_mut().for_each(|x| *x += offset + 1);
                });
                // parts are contiguous, numbered in slice order, each visited once
                assert!(v.windows(2).all(|w| w[0] <= w[1]), "{len} {parts}");
                assert!(v.iter().all(|&x| x >= 1));
            }
        }
    }
}
