//! Batch integration of a vector field to its goal: the finite-time convergence checks of the
//! learners (fixed-step RK4, [`rk4_reach`]) and the acceptance check (adaptive Dormand–Prince
//! 5(4), [`dp_arrivals`]).
//!
//! Both integrate every row of a batch on its own (rows are independent), each row with one
//! scratch buffer and fixed-size state allocated when the call starts and nothing per step.
//! Large batches are spread over the threads of the persistent [`crate::pool`], rows handed out
//! one at a time (their costs differ: a row that arrives early stops early). The arithmetic follows the NumPy reference
//! implementation in `dsmotion.learners._convergence` operation by operation, so the results
//! agree with it to rounding.
//!
//! A row whose velocity (or stage point) is not finite stops the call with the field's typed
//! error, naming the start (`starts[i]`) and the step.

use crate::error::{CoreError, Result};
use crate::field::VectorField;
use std::sync::Mutex;

/// The field seen in the coordinates `z = (x − centre)/scale`: `ż = f(centre + scale·z)/scale`
/// (the acceptance check's "units of the data"). Evaluated as `centre + scale * z` and then a
/// division by `scale`, as the Python reference does.
#[derive(Debug, Clone, Copy)]
pub struct Scaled<'a, F: ?Sized> {
    field: &'a F,
    centre: &'a [f64],
    scale: f64,
}

impl<'a, F: VectorField + ?Sized> Scaled<'a, F> {
    /// `centre` has length `field.dim()`, `scale` is finite and positive.
    pub fn new(field: &'a F, centre: &'a [f64], scale: f64) -> Result<Self> {
        check_len("centre", centre, field.dim())?;
        check_finite("centre", centre)?;
        check_scale(scale)?;
        Ok(Scaled {
            field,
            centre,
            scale,
        })
    }
}

/// The `scale` of a [`Scaled`] view: finite and positive, or an input error naming it.
pub fn check_scale(scale: f64) -> Result<()> {
    if scale.is_finite() && scale > 0.0 {
        return Ok(());
    }
    Err(CoreError::input(
        "scale",
        format!("is {scale} (must be finite and positive)"),
    ))
}

impl<F: VectorField + ?Sized> VectorField for Scaled<'_, F> {
    fn dim(&self) -> usize {
        self.field.dim()
    }
    fn scratch_len(&self) -> usize {
        self.field.dim() + self.field.scratch_len()
    }
    fn eval(&self, z: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        let (x, rest) = scratch.split_at_mut(self.field.dim());
        for ((xi, zi), ci) in x.iter_mut().zip(z).zip(self.centre) {
            *xi = ci + self.scale * zi;
        }
        self.field.velocity_into(x, out, rest)?;
        for o in out.iter_mut() {
            *o /= self.scale;
        }
        Ok(())
    }
    fn cost_hint_ns(&self) -> f64 {
        self.field.cost_hint_ns()
    }
}

/// The step of [`rk4_reach`]: one for every row, or one per row.
#[derive(Debug, Clone, Copy)]
pub enum Step<'a> {
    All(f64),
    PerRow(&'a [f64]),
}

/// What [`rk4_reach`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Reach {
    /// Per row: came within the tolerance of the goal.
    pub reached: Vec<bool>,
    /// Row-major `(n_failed, n_samples, d)`: the rows that did not arrive, in order, each at
    /// the `n_samples` recorded step indices ([`sample_steps`]; the last is the end).
    pub samples: Vec<f64>,
    /// Per row: the step after which it was first within the tolerance (0: it started there),
    /// `None` where it never arrived.
    pub arrival_steps: Vec<Option<usize>>,
}

/// The step indices at which [`rk4_reach`] records a row: `linspace(0, n_steps, n_samples + 1)`
/// truncated to integers, without the first and without repeats, computed as NumPy computes it
/// (`i · (n_steps / n_samples)`, the last exactly `n_steps`).
pub fn sample_steps(n_steps: usize, n_samples: usize) -> Vec<usize> {
    let step = n_steps as f64 / n_samples as f64;
    let mut at: Vec<usize> = (1..=n_samples)
        .map(|i| {
            if i == n_samples {
                n_steps
            } else {
                (i as f64 * step) as usize
            }
        })
        .collect();
    at.dedup();
    at
}

/// A field the integrators can share between threads.
pub trait FieldSync: VectorField + Sync {}
impl<T: VectorField + Sync + ?Sized> FieldSync for T {}

/// `run` on `model` itself or, with `frame = Some((centre, scale))`, on it seen in
/// `z = (x − centre)/scale` ([`Scaled`]).
pub fn in_frame<F: FieldSync, R>(
    model: &F,
    frame: Option<(&[f64], f64)>,
    run: impl FnOnce(&(dyn FieldSync + '_)) -> Result<R>,
) -> Result<R> {
    match frame {
        None => run(model),
        Some((c, s)) => run(&Scaled::new(model, c, s)?),
    }
}

/// Classical RK4 from every row of `starts` (row-major `(n, d)`) towards `goal`, `n_steps`
/// steps of its `dt`, a row frozen once within `tol` of `goal`
/// (k₁ = f(x), k₂ = f(x + h/2 k₁), k₃ = f(x + h/2 k₂), k₄ = f(x + h k₃),
/// x ← x + h/6 (k₁ + 2k₂ + 2k₃ + k₄)). The rows that never arrive are recorded at
/// [`sample_steps`]`(n_steps, n_samples)`, padded with their final position.
#[allow(clippy::too_many_arguments)]
pub fn rk4_reach<F: VectorField + Sync + ?Sized>(
    f: &F,
    starts: &[f64],
    goal: &[f64],
    tol: f64,
    dt: Step<'_>,
    n_steps: usize,
    n_samples: usize,
    threads: usize,
) -> Result<Reach> {
    let shape = ReachShape::new(goal, tol, dt, n_steps, n_samples, threads);
    let buf = 6 * f.dim() + f.scratch_len();
    reach_rows(f, starts, &shape, (1, buf), |rows, at, ws| {
        each_reach(rows, |r| {
            rk4_row(f, r.x0, goal, tol, r.h, n_steps, at, r.rec, ws)
        })
    })
}

/// One row of [`reach_rows`]: its index, start, step, record and arrival step.
pub(crate) struct ReachItem<'a> {
    pub index: usize,
    pub x0: &'a [f64],
    pub h: f64,
    pub rec: &'a mut [f64],
    pub step: &'a mut Option<usize>,
}

/// Set every row's arrival step to `row(row)`; the error of the first failing row.
pub(crate) fn each_reach(
    rows: &mut [ReachItem<'_>],
    mut row: impl FnMut(&mut ReachItem<'_>) -> Result<Option<usize>>,
) -> Result<()> {
    let mut first = None;
    for r in rows.iter_mut() {
        match row(r) {
            Ok(s) => *r.step = s,
            Err(e) => {
                first.get_or_insert(row_error(e, r.index));
            }
        }
    }
    first.map_or(Ok(()), Err)
}

/// The common arguments of [`rk4_reach`] and its latent twin (`crate::latent`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct ReachShape<'a> {
    pub goal: &'a [f64],
    pub tol: f64,
    pub dt: Step<'a>,
    pub n_steps: usize,
    pub n_samples: usize,
    pub threads: usize,
}

impl<'a> ReachShape<'a> {
    pub(crate) fn new(
        goal: &'a [f64],
        tol: f64,
        dt: Step<'a>,
        n_steps: usize,
        n_samples: usize,
        threads: usize,
    ) -> Self {
        ReachShape {
            goal,
            tol,
            dt,
            n_steps,
            n_samples,
            threads,
        }
    }
}

/// The body of [`rk4_reach`] with the integrator of a group of rows `rows(group, at, ws)`
/// given (`group.0` rows at a time, a work buffer of `group.1` values per thread; it sets each
/// row's arrival step and returns the error of its first failing row, named by
/// [`row_error`]): checks, threads, the recorded samples of the rows that did not arrive.
pub(crate) fn reach_rows<F: VectorField + Sync + ?Sized>(
    f: &F,
    starts: &[f64],
    shape: &ReachShape<'_>,
    group: (usize, usize),
    rows: impl Fn(&mut [ReachItem<'_>], &[usize], &mut [f64]) -> Result<()> + Sync,
) -> Result<Reach> {
    let (goal, tol, dt) = (shape.goal, shape.tol, shape.dt);
    let (n_steps, n_samples, threads) = (shape.n_steps, shape.n_samples, shape.threads);
    let (d, n) = check_batch(f, starts, goal, tol)?;
    match dt {
        Step::All(h) => check_step("dt", &[h])?,
        Step::PerRow(h) => {
            check_len("dt", h, n)?;
            check_step("dt", h)?;
        }
    }
    if n_samples == 0 {
        return Err(CoreError::input("n_samples", "is 0 (must be at least 1)"));
    }
    let mut at = sample_steps(n_steps, n_samples);
    at.retain(|&k| k >= 1); // step 0 is never recorded (the loop starts at step 1)
    let mut steps = vec![None; n];
    let mut rec = vec![0.0; n * n_samples * d];
    let work = n as f64 * n_steps.min(400) as f64 * 4.0 * f.cost_hint_ns();
    {
        let mut items: Vec<ReachItem<'_>> = starts
            .chunks_exact(d)
            .zip(steps.iter_mut())
            .zip(rec.chunks_exact_mut(n_samples * d))
            .enumerate()
            .map(|(index, ((x0, step), rec))| ReachItem {
                index,
                x0,
                h: match dt {
                    Step::All(h) => h,
                    Step::PerRow(h) => h[index],
                },
                rec,
                step,
            })
            .collect();
        let (size, buf) = (group.0.max(1), group.1);
        let threads = threads_for(threads, n.div_ceil(size), work);
        for_each_row(items.chunks_mut(size), threads, buf, |g, ws| {
            rows(g, &at, ws)
        })?;
    }
    let reached: Vec<bool> = steps.iter().map(Option::is_some).collect();
    let mut samples = Vec::with_capacity(reached.iter().filter(|r| !**r).count() * n_samples * d);
    for (r, s) in reached.iter().zip(rec.chunks_exact(n_samples * d)) {
        if !r {
            samples.extend_from_slice(s);
        }
    }
    Ok(Reach {
        reached,
        samples,
        arrival_steps: steps,
    })
}

/// One row of [`rk4_reach`]; `rec` (n_samples × d) receives the recorded positions. Returns
/// the step after which the row was within `tol` of `goal` (0: at the start), or `None`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn rk4_row<F: VectorField + ?Sized>(
    f: &F,
    x0: &[f64],
    goal: &[f64],
    tol: f64,
    h: f64,
    n_steps: usize,
    at: &[usize],
    rec: &mut [f64],
    ws: &mut [f64],
) -> Result<Option<usize>> {
    let d = x0.len();
    let (x, rest) = ws.split_at_mut(d);
    let (k1, rest) = rest.split_at_mut(d);
    let (k2, rest) = rest.split_at_mut(d);
    let (k3, rest) = rest.split_at_mut(d);
    let (k4, rest) = rest.split_at_mut(d);
    let (p, scratch) = rest.split_at_mut(d);
    x.copy_from_slice(x0);
    if distance(x, goal) <= tol {
        return Ok(Some(0));
    }
    let half = 0.5 * h;
    let sixth = h / 6.0;
    let mut next = 0;
    for k in 1..=n_steps {
        f.velocity_into(x, k1, scratch).map_err(|e| at_step(e, k))?;
        axpy(p, x, half, k1);
        f.velocity_into(p, k2, scratch).map_err(|e| at_step(e, k))?;
        axpy(p, x, half, k2);
        f.velocity_into(p, k3, scratch).map_err(|e| at_step(e, k))?;
        axpy(p, x, h, k3);
        f.velocity_into(p, k4, scratch).map_err(|e| at_step(e, k))?;
        for i in 0..d {
            x[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        if distance(x, goal) <= tol {
            return Ok(Some(k));
        }
        record(rec, at, &mut next, k, x);
    }
    pad(rec, next, x);
    Ok(None)
}

/// Record `x` as sample `next` if step `k` is the next of `at`.
#[inline]
pub(crate) fn record(rec: &mut [f64], at: &[usize], next: &mut usize, k: usize, x: &[f64]) {
    let d = x.len();
    if *next < at.len() && at[*next] == k {
        rec[*next * d..(*next + 1) * d].copy_from_slice(x);
        *next += 1;
    }
}

/// The samples from `next` on are the row's final position.
pub(crate) fn pad(rec: &mut [f64], next: usize, x: &[f64]) {
    for r in rec[next * x.len()..].chunks_exact_mut(x.len()) {
        r.copy_from_slice(x);
    }
}

/// The options of [`dp_arrivals`].
#[derive(Debug, Clone, Copy)]
pub struct DpOptions<'a> {
    /// Goal tolerance (a row arrives within it).
    pub tol: f64,
    /// The first step of every row, and 64× the shortest.
    pub dt: f64,
    /// Largest local error (max-norm) of an accepted step, relative to the row's distance to
    /// the goal (at least `tol`).
    pub step_tol: f64,
    /// Track the largest ‖f‖ met at evaluated points inside this box `(lo, hi)`.
    pub speed_box: Option<(&'a [f64], &'a [f64])>,
    /// Most threads to use.
    pub threads: usize,
    /// Most attempts (accepted and rejected steps) per row, or None: only the limit of
    /// [`dp_arrivals`]. A row that uses them all before it arrives or reaches its horizon stops
    /// there (`Arrivals::exhausted`).
    pub max_steps: Option<usize>,
}

/// What [`dp_arrivals`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrivals {
    /// Per row: arrival time (NaN: not within its horizon).
    pub times: Vec<f64>,
    /// Per row: distance to the goal at arrival or at the horizon.
    pub final_distances: Vec<f64>,
    /// Largest ‖f‖ met inside the speed box (0 if none), and the first point where it was met.
    pub max_speed: f64,
    pub max_at: Option<Vec<f64>>,
    /// Evaluations of the field in all.
    pub evaluations: usize,
    /// Per row: attempts made (accepted and rejected steps).
    pub steps: Vec<usize>,
    /// Per row: it used up its attempts (`DpOptions::max_steps`, or the kernel's own limit)
    /// before it arrived or reached its horizon.
    pub exhausted: Vec<bool>,
    /// Per row (row-major `(n, d)`): where it ended (at arrival, at its horizon, or where it
    /// ran out of attempts).
    pub ends: Vec<f64>,
}

/// Dormand & Prince (1980) RK5(4)7FM: stage coefficients a_ij (row i: stage i + 1).
pub(crate) const DP_A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// The error weights b − b̂ of the pair.
pub(crate) const DP_E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];

/// The fastest point of one row: speed, (attempt, stage) of its first occurrence, position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Seen {
    speed: f64,
    key: (usize, usize),
}

/// No fastest point yet.
pub(crate) const UNSEEN: Seen = Seen {
    speed: 0.0,
    key: (usize::MAX, usize::MAX),
};

/// Per-row results of [`dp_row`].
pub(crate) struct RowOut<'a> {
    pub time: &'a mut f64,
    pub last: &'a mut f64,
    pub seen: &'a mut Seen,
    pub at: &'a mut [f64],
    pub evals: &'a mut usize,
    /// Attempts made, and whether the row ran out of them.
    pub steps: &'a mut usize,
    pub exhausted: &'a mut bool,
    /// Where the row ended (the last accepted point; [`dp_arrivals`] only).
    pub end: Option<&'a mut [f64]>,
}

impl RowOut<'_> {
    /// Record the row's last point `y` and its distance to `goal`.
    pub(crate) fn finish(&mut self, y: &[f64], goal: &[f64]) {
        *self.last = distance(y, goal);
        if let Some(e) = self.end.as_deref_mut() {
            e.copy_from_slice(y);
        }
    }
}

impl RowOut<'_> {
    /// Back to the state before the row was integrated (for a fallback that starts over).
    pub(crate) fn reset(&mut self) {
        *self.time = f64::NAN;
        *self.last = 0.0;
        *self.seen = UNSEEN;
        self.at.fill(0.0);
        *self.evals = 0;
        *self.steps = 0;
        *self.exhausted = false;
        if let Some(e) = self.end.as_deref_mut() {
            e.fill(0.0);
        }
    }
}

/// Integrate every row of `starts` (row-major `(n, d)`), each up to its `horizons[i]`, until
/// within `opts.tol` of `goal`, by Dormand & Prince's embedded RK5(4) pair with a step per row
/// (Hairer, Nørsett & Wanner, *Solving ODEs I*, Sec. II.5), exactly as
/// `dsmotion.learners._convergence.arrivals` does: a step is accepted when its local error
/// estimate (max-norm) is at most `step_tol` × the row's distance to the goal (at least `tol`);
/// the next step is h·clip(0.9 (allowed/err)^(1/5), 0.2, 5); no step is shorter than `dt`/64 (such
/// a step is accepted whatever its error), none longer than the time left; a row arrives at the
/// time its step's cubic Hermite interpolant first enters the tolerance ball (17 samples, refined
/// linearly), and each row makes at most 4⌈max(horizons)/(dt/64)⌉ + 1 attempts, and at most
/// `opts.max_steps` when given (a row that runs out of them stops: `Arrivals::exhausted`).
pub fn dp_arrivals<F: VectorField + Sync + ?Sized>(
    f: &F,
    starts: &[f64],
    goal: &[f64],
    horizons: &[f64],
    opts: &DpOptions<'_>,
) -> Result<Arrivals> {
    let buf = 11 * f.dim() + f.scratch_len();
    arrive_rows(
        f,
        starts,
        goal,
        horizons,
        opts,
        (1, buf),
        |rows, max_iter, ws| {
            each_row(rows, |r| {
                dp_row(f, r.x0, goal, r.horizon, opts, max_iter, &mut r.out, ws)
            })
        },
    )
}

/// One row of [`arrive_rows`]: its index, start, horizon and outputs.
pub(crate) struct RowItem<'a> {
    pub index: usize,
    pub x0: &'a [f64],
    pub horizon: f64,
    pub out: RowOut<'a>,
}

/// Run `row` on every row of `rows`; the error of the first failing one (named by its index).
pub(crate) fn each_row(
    rows: &mut [RowItem<'_>],
    mut row: impl FnMut(&mut RowItem<'_>) -> Result<()>,
) -> Result<()> {
    let mut first = None;
    for r in rows.iter_mut() {
        if let Err(e) = row(r) {
            first.get_or_insert(row_error(e, r.index));
        }
    }
    first.map_or(Ok(()), Err)
}

/// The body of [`dp_arrivals`] with the integrator of a group of rows
/// `rows(group, max_iter, ws)` given (`group.0` rows at a time, a work buffer of `group.1`
/// values per thread; it returns the error of its first failing row, named by
/// [`row_error`]): checks, the attempt limit, threads, the fastest point over all rows.
pub(crate) fn arrive_rows<F: VectorField + Sync + ?Sized>(
    f: &F,
    starts: &[f64],
    goal: &[f64],
    horizons: &[f64],
    opts: &DpOptions<'_>,
    group: (usize, usize),
    rows: impl Fn(&mut [RowItem<'_>], usize, &mut [f64]) -> Result<()> + Sync,
) -> Result<Arrivals> {
    let (d, n) = check_batch(f, starts, goal, opts.tol)?;
    check_len("horizons", horizons, n)?;
    check_finite("horizons", horizons)?;
    for (name, v) in [("dt", opts.dt), ("step_tol", opts.step_tol)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(CoreError::input(
                name,
                format!("is {v} (must be finite and positive)"),
            ));
        }
    }
    if let Some((lo, hi)) = opts.speed_box {
        check_len("speed_box[0]", lo, d)?;
        check_len("speed_box[1]", hi, d)?;
    }
    let hmax = horizons.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
    let max_iter = 4.0 * (hmax / (opts.dt / 64.0)).ceil() + 1.0;
    let max_iter = if max_iter.is_finite() && max_iter > 0.0 {
        max_iter.min(usize::MAX as f64 / 2.0) as usize
    } else {
        0
    };
    if opts.max_steps == Some(0) {
        return Err(CoreError::input("max_steps", "is 0 (must be at least 1)"));
    }
    let max_iter = opts.max_steps.map_or(max_iter, |m| m.min(max_iter));
    let mut times = vec![f64::NAN; n];
    let mut last = vec![0.0; n];
    let mut seen = vec![UNSEEN; n];
    let mut at = vec![0.0; n * d];
    let mut evals = vec![0usize; n];
    let mut steps = vec![0usize; n];
    let mut exhausted = vec![false; n];
    let mut ends = vec![0.0; n * d];
    let work = n as f64 * 200.0 * 6.0 * f.cost_hint_ns();
    {
        let mut items: Vec<RowItem<'_>> = starts
            .chunks_exact(d)
            .zip(horizons)
            .zip(times.iter_mut().zip(last.iter_mut()))
            .zip(seen.iter_mut().zip(at.chunks_exact_mut(d)))
            .zip(evals.iter_mut().zip(steps.iter_mut()))
            .zip(exhausted.iter_mut().zip(ends.chunks_exact_mut(d)))
            .enumerate()
            .map(
                |(
                    index,
                    (((((x0, &horizon), (time, last)), (seen, at)), (evals, steps)), (exh, end)),
                )| {
                    let out = RowOut {
                        time,
                        last,
                        seen,
                        at,
                        evals,
                        steps,
                        exhausted: exh,
                        end: Some(end),
                    };
                    RowItem {
                        index,
                        x0,
                        horizon,
                        out,
                    }
                },
            )
            .collect();
        let (size, buf) = (group.0.max(1), group.1);
        let threads = threads_for(opts.threads, n.div_ceil(size), work);
        // groups in a multiple of the threads, of nearly equal size (the rows' results do not
        // depend on how they are grouped: tests/latent.rs, lock step against row by row)
        let size = balanced_group(n, size, threads);
        for_each_row(items.chunks_mut(size), threads, buf, |g, ws| {
            rows(g, max_iter, ws)
        })?;
    }
    // the first occurrence, in (attempt, stage, row) order, of the largest speed
    let mut best: Option<(Seen, usize)> = None;
    for (i, s) in seen.iter().enumerate() {
        if s.key.0 == usize::MAX {
            continue;
        }
        let better = match best {
            None => true,
            Some((b, _)) => s.speed > b.speed || (s.speed == b.speed && s.key < b.key),
        };
        if better {
            best = Some((*s, i));
        }
    }
    Ok(Arrivals {
        times,
        final_distances: last,
        max_speed: best.map_or(0.0, |(s, _)| s.speed),
        max_at: best.map(|(_, i)| at[i * d..(i + 1) * d].to_vec()),
        evaluations: evals.iter().sum(),
        steps,
        exhausted,
        ends,
    })
}

/// One row of [`dp_arrivals`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn dp_row<F: VectorField + ?Sized>(
    f: &F,
    x0: &[f64],
    goal: &[f64],
    horizon: f64,
    opts: &DpOptions<'_>,
    max_iter: usize,
    out: &mut RowOut<'_>,
    ws: &mut [f64],
) -> Result<()> {
    let d = x0.len();
    let (y, rest) = ws.split_at_mut(d);
    let (kk, rest) = rest.split_at_mut(7 * d);
    let (p, rest) = rest.split_at_mut(d);
    let (yn, rest) = rest.split_at_mut(d);
    let (q, scratch) = rest.split_at_mut(d);
    y.copy_from_slice(x0);
    let (tol, dt) = (opts.tol, opts.dt);
    let hmin = dt / 64.0;
    if distance(y, goal) <= tol {
        *out.time = 0.0;
        out.finish(y, goal);
        return Ok(());
    }
    f.velocity_into(y, &mut kk[..d], scratch)
        .map_err(|e| at_step(e, 0))?;
    *out.evals += 1;
    observe(opts, out, y, &kk[..d], (0, 0));
    let (mut t, mut h) = (0.0f64, dt);
    let mut done = false;
    for it in 1..=max_iter {
        *out.steps = it;
        let left = horizon - t;
        let hh = h.min(left).max(hmin.min(left));
        for i in 1..7 {
            combine(p, y, hh, &DP_A[i][..i], kk);
            let ki = &mut kk[i * d..(i + 1) * d];
            f.velocity_into(p, ki, scratch)
                .map_err(|e| at_step(e, it))?;
            *out.evals += 1;
            observe(opts, out, p, ki, (it, i - 1));
        }
        // the last stage point is the 5th-order solution, and f there the next step's k1
        yn.copy_from_slice(p);
        let emax = dp_error_max(kk, d);
        let (accept, h_next) =
            step_control(hh * emax, hh, hmin, opts.step_tol, distance(y, goal), tol);
        h = h_next;
        if !accept {
            continue;
        }
        t += hh;
        if distance(yn, goal) <= tol {
            // the Hermite interpolant of the step, from (y, k1) to (yn, k7)
            let frac = crossing(y, &kk[..d], yn, &kk[6 * d..], hh, tol, q, |p| {
                distance(p, goal)
            });
            *out.time = t - (1.0 - frac) * hh;
            y.copy_from_slice(yn);
            done = true;
            break;
        }
        y.copy_from_slice(yn);
        let (k1, rest) = kk.split_at_mut(d);
        k1.copy_from_slice(&rest[5 * d..]);
        if t >= horizon - 1e-9 * dt {
            done = true;
            break;
        }
    }
    *out.exhausted = !done;
    out.finish(y, goal);
    Ok(())
}

/// Record `‖v‖` at `x` if `x` is inside the speed box and it is the row's fastest yet.
pub(crate) fn observe(
    opts: &DpOptions<'_>,
    out: &mut RowOut<'_>,
    x: &[f64],
    v: &[f64],
    key: (usize, usize),
) {
    let Some((lo, hi)) = opts.speed_box else {
        return;
    };
    let inside = x
        .iter()
        .zip(lo.iter().zip(hi))
        .all(|(xi, (l, h))| *xi >= *l && *xi <= *h);
    if !inside {
        return;
    }
    let s = norm(v);
    let s = if s.is_finite() { s } else { f64::INFINITY };
    if s > out.seen.speed {
        *out.seen = Seen { speed: s, key };
        out.at.copy_from_slice(x);
    }
}

/// Fraction of the step (in [0, 1]) at which the cubic Hermite interpolant from (y0, f0) to
/// (y1, f1) first comes within `tol` of the goal (`y1` is inside): the first of 17 samples
/// inside, refined by linear interpolation of the distance from the sample before it;
/// `dist(p)` is the distance of an interpolated point `p` to the goal.
#[allow(clippy::too_many_arguments)]
pub(crate) fn crossing(
    y0: &[f64],
    f0: &[f64],
    y1: &[f64],
    f1: &[f64],
    h: f64,
    tol: f64,
    p: &mut [f64],
    mut dist: impl FnMut(&[f64]) -> f64,
) -> f64 {
    let mut gap_at = |j: usize, p: &mut [f64]| {
        let s = j as f64 / 16.0;
        let (s2, s3) = (s * s, s * s * s);
        let c1 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let c2 = (s3 - 2.0 * s2 + s) * h;
        let c3 = -2.0 * s3 + 3.0 * s2;
        let c4 = (s3 - s2) * h;
        for m in 0..p.len() {
            p[m] = c1 * y0[m] + c2 * f0[m] + c3 * y1[m] + c4 * f1[m];
        }
        let g = dist(p) - tol;
        if j == 16 {
            g.min(0.0)
        } else {
            g
        }
    };
    let mut prev = gap_at(0, p);
    if prev <= 0.0 {
        return 0.0;
    }
    for j in 1..17 {
        let g = gap_at(j, p);
        if g <= 0.0 {
            let den = prev - g;
            let w = if den > 0.0 { prev / den } else { 0.0 };
            let (si, sj) = ((j - 1) as f64 / 16.0, j as f64 / 16.0);
            return si + w.clamp(0.0, 1.0) * (sj - si);
        }
        prev = g;
    }
    1.0
}

/// `out = x + a·v`.
#[inline]
pub(crate) fn axpy(out: &mut [f64], x: &[f64], a: f64, v: &[f64]) {
    for ((o, xi), vi) in out.iter_mut().zip(x).zip(v) {
        *o = xi + a * vi;
    }
}

#[inline]
pub(crate) fn norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |s, a| s + a * a).sqrt()
}

/// `out = y + h · Σⱼ w[j] · k[j]` per coordinate (`k` holds the stages' derivatives, `d` each,
/// one after the other): a Runge–Kutta stage point or solution from the tableau's row `w`
/// (Dormand & Prince 1980). One loop for every kernel that takes Dormand–Prince steps, so their
/// stage points are the same bits.
#[inline]
pub(crate) fn combine(out: &mut [f64], y: &[f64], h: f64, w: &[f64], k: &[f64]) {
    let d = y.len();
    for m in 0..d {
        let mut s = 0.0;
        for (j, a) in w.iter().enumerate() {
            s += a * k[j * d + m];
        }
        out[m] = y[m] + h * s;
    }
}

/// The largest coordinate of `Σⱼ DP_E[j] · k[j]`: the Dormand–Prince pair's error estimate per
/// unit step (times the step, the local error of [`step_control`]).
pub(crate) fn dp_error_max(kk: &[f64], d: usize) -> f64 {
    let mut emax = 0.0f64;
    for m in 0..d {
        let mut s = 0.0;
        for (j, e) in DP_E.iter().enumerate() {
            s += e * kk[j * d + m];
        }
        emax = emax.max(s.abs());
    }
    emax
}

/// The step control of the Dormand–Prince kernels (this module's, the latent row's and the
/// latent lanes'): an attempt of length `hh` with local error estimate `err` is accepted when
/// `err` is at most `step_tol` × the row's distance `dist` to the goal (at least `step_tol` ×
/// `tol`), or when it is already the shortest step `hmin`; the next attempt is
/// `hh·clip(0.9 (allowed/err)^(1/5), 0.2, 5)`. Returns (accepted, next step).
#[inline(always)]
pub(crate) fn step_control(
    err: f64,
    hh: f64,
    hmin: f64,
    step_tol: f64,
    dist: f64,
    tol: f64,
) -> (bool, f64) {
    let shortest = hh <= hmin * (1.0 + 1e-12);
    let allowed = step_tol * dist.max(tol);
    let accept = err <= allowed || shortest;
    let grow = (0.9 * (allowed / err).powf(0.2)).clamp(0.2, 5.0);
    (accept, hh * grow)
}

#[inline]
pub(crate) fn distance(x: &[f64], goal: &[f64]) -> f64 {
    x.iter()
        .zip(goal)
        .fold(0.0, |s, (a, b)| {
            let e = a - b;
            s + e * e
        })
        .sqrt()
}

/// The dimension and the number of rows, after checking the common arguments.
pub(crate) fn check_batch<F: VectorField + ?Sized>(
    f: &F,
    starts: &[f64],
    goal: &[f64],
    tol: f64,
) -> Result<(usize, usize)> {
    let d = f.dim();
    if d == 0 || starts.len() % d != 0 {
        return Err(CoreError::input(
            "starts",
            format!(
                "length {} is not a multiple of the dimension {d}",
                starts.len()
            ),
        ));
    }
    check_len("goal", goal, d)?;
    check_finite("goal", goal)?;
    check_finite("starts", starts)?;
    if !(tol.is_finite() && tol >= 0.0) {
        return Err(CoreError::input(
            "tol",
            format!("is {tol} (must be finite and non-negative)"),
        ));
    }
    Ok((d, starts.len() / d))
}

pub(crate) fn check_len(name: &str, v: &[f64], n: usize) -> Result<()> {
    if v.len() != n {
        return Err(CoreError::input(
            name,
            format!("has length {}, expected {n}", v.len()),
        ));
    }
    Ok(())
}

pub(crate) fn check_finite(name: &str, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(CoreError::input(
            format!("{name}[{i}]"),
            format!("is {} (must be finite)", v[i]),
        )),
    }
}

/// Every step finite and positive (a zero or negative step never reaches the goal).
fn check_step(name: &str, v: &[f64]) -> Result<()> {
    check_finite(name, v)?;
    match v.iter().position(|&x| x <= 0.0) {
        None => Ok(()),
        Some(i) => Err(CoreError::input(
            format!("{name}[{i}]"),
            format!("is {} (must be positive)", v[i]),
        )),
    }
}

/// The field's error at a step of the integration, the step added to the reason.
pub(crate) fn at_step(e: CoreError, step: usize) -> CoreError {
    match e {
        CoreError::InvalidInput { name, reason } => CoreError::InvalidInput {
            name,
            reason: format!("{reason}, at step {step} of the integration"),
        },
        other => other,
    }
}

/// Name the start whose integration failed.
pub(crate) fn row_error(e: CoreError, row: usize) -> CoreError {
    match e {
        CoreError::InvalidInput { name, reason } => CoreError::input(
            format!("starts[{row}]"),
            format!("the integration from this start failed: `{name}` {reason}"),
        ),
        other => other,
    }
}

/// Threads worth using: one per ~2 ms of estimated work (as
/// [`VectorField::velocity_batch_parallel`]), at most `threads` and at most one per row.
/// The size of the groups of `n` rows (at most `size`) that make about a multiple of `threads`
/// groups of nearly equal size (the rows a thread takes from the queue even out): 55 rows in groups of at most 16 on 2 threads are 14, 14, 14, 13
/// (as 16, 16, 16, 7, one thread had 32 rows and the other 23).
pub(crate) fn balanced_group(n: usize, size: usize, threads: usize) -> usize {
    if threads <= 1 || size <= 1 {
        return size.max(1);
    }
    let parts = threads * n.div_ceil(size * threads);
    n.div_ceil(parts.max(1)).clamp(1, size)
}

pub(crate) fn threads_for(threads: usize, n: usize, work_ns: f64) -> usize {
    threads.clamp(1, ((work_ns / 2e6) as usize).clamp(1, n.max(1)))
}

/// Run `body` on every item of `rows`, on up to `threads` threads of the persistent
/// [`crate::pool`] taking the next row as they finish one; each has its own work buffer of `buf`
/// values (allocated once per call).
/// Every row is run; the error of the lowest-numbered failing row is returned (rows are numbered
/// by their position in `rows`).
pub(crate) fn for_each_row<T: Send, I: Iterator<Item = T> + Send>(
    rows: I,
    threads: usize,
    buf: usize,
    body: impl Fn(T, &mut [f64]) -> Result<()> + Sync,
) -> Result<()> {
    let mut first: Option<(usize, CoreError)> = None;
    let keep = |first: &mut Option<(usize, CoreError)>, i: usize, e: CoreError| {
        if first.as_ref().is_none_or(|(j, _)| i < *j) {
            *first = Some((i, e));
        }
    };
    if threads <= 1 {
        let mut ws = vec![0.0; buf];
        for (i, row) in rows.enumerate() {
            if let Err(e) = body(row, &mut ws) {
                keep(&mut first, i, e);
            }
        }
    } else {
        // `threads` takers of the next row, on the persistent pool (the calling thread is one)
        let queue = Mutex::new(rows.enumerate());
        let errors = Mutex::new(None);
        crate::pool::run(threads, threads, &|_| {
            let mut ws = vec![0.0; buf];
            loop {
                let next = match queue.lock() {
                    Ok(mut q) => q.next(),
                    Err(_) => None,
                };
                let Some((i, row)) = next else { break };
                if let Err(e) = body(row, &mut ws) {
                    if let Ok(mut g) = errors.lock() {
                        keep(&mut g, i, e);
                    }
                }
            }
        });
        first = errors.into_inner().unwrap_or(None);
    }
    match first {
        None => Ok(()),
        Some((_, e)) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ẋ = −a·x: x(t) = x₀ e^{−at}, within `tol` of 0 at t* = ln(‖x₀‖/tol)/a.
    struct Decay {
        a: f64,
        d: usize,
        cost: f64,
    }

    impl VectorField for Decay {
        fn dim(&self) -> usize {
            self.d
        }
        fn scratch_len(&self) -> usize {
            0
        }
        fn eval(&self, x: &[f64], out: &mut [f64], _: &mut [f64]) -> Result<()> {
            for (o, xi) in out.iter_mut().zip(x) {
                *o = -self.a * xi;
            }
            Ok(())
        }
        fn cost_hint_ns(&self) -> f64 {
            self.cost
        }
    }

    /// ẋ = 10·x·‖x‖: blows up in finite time.
    struct Blowup;

    impl VectorField for Blowup {
        fn dim(&self) -> usize {
            2
        }
        fn scratch_len(&self) -> usize {
            0
        }
        fn eval(&self, x: &[f64], out: &mut [f64], _: &mut [f64]) -> Result<()> {
            let r = norm(x);
            for (o, xi) in out.iter_mut().zip(x) {
                *o = 10.0 * xi * r * r;
            }
            Ok(())
        }
    }

    fn decay(a: f64, d: usize) -> Decay {
        Decay { a, d, cost: 100.0 }
    }

    fn opts(tol: f64, dt: f64) -> DpOptions<'static> {
        DpOptions {
            tol,
            dt,
            step_tol: 1e-4,
            speed_box: None,
            threads: 1,
            max_steps: None,
        }
    }

    #[test]
    fn sample_steps_are_numpys() {
        assert_eq!(
            sample_steps(800, 8),
            [100, 200, 300, 400, 500, 600, 700, 800]
        );
        assert_eq!(sample_steps(4, 8), [0, 1, 2, 3, 4]);
        assert_eq!(sample_steps(10, 3), [3, 6, 10]);
        assert_eq!(sample_steps(0, 2), [0]);
    }

    #[test]
    fn rk4_arrives_at_the_step_of_the_exact_amplification() {
        let (a, h, tol): (f64, f64, f64) = (1.5, 0.01, 1e-2);
        let f = decay(a, 2);
        let x0 = [0.6, -0.8]; // ‖x0‖ = 1
                              // RK4 on ẋ = −a x multiplies x by R = 1 − z + z²/2 − z³/6 + z⁴/24 per step (z = a h)
        let z = a * h;
        let r = 1.0 - z + z * z / 2.0 - z * z * z / 6.0 + z.powi(4) / 24.0;
        let k = (tol.ln() / r.ln()).ceil() as usize;
        let exact = (1.0f64 / tol).ln() / a;
        assert!(
            (k as f64 * h - exact).abs() <= h,
            "{k} steps vs t* = {exact}"
        );
        let yes = rk4_reach(&f, &x0, &[0.0, 0.0], tol, Step::All(h), k, 8, 1).unwrap();
        assert_eq!(yes.reached, [true]);
        assert!(yes.samples.is_empty());
        let no = rk4_reach(&f, &x0, &[0.0, 0.0], tol, Step::All(h), k - 1, 4, 1).unwrap();
        assert_eq!(no.reached, [false]);
        // recorded at the steps of sample_steps(k − 1, 4), each x0 R^step
        let at = sample_steps(k - 1, 4);
        assert_eq!(no.samples.len(), 4 * 2);
        for (s, &step) in no.samples.chunks(2).zip(&at) {
            let want = r.powi(step as i32);
            assert!((s[0] / x0[0] - want).abs() < 1e-12 && (s[1] / x0[1] - want).abs() < 1e-12);
        }
    }

    #[test]
    fn rk4_records_from_step_one_and_pads_with_the_end() {
        let f = decay(1.0, 1);
        let out = rk4_reach(&f, &[1.0], &[0.0], 1e-3, Step::All(0.1), 4, 8, 1).unwrap();
        let z: f64 = -0.1;
        let r = 1.0 + z + z * z / 2.0 + z.powi(3) / 6.0 + z.powi(4) / 24.0;
        let want: Vec<f64> = [1, 2, 3, 4, 4, 4, 4, 4]
            .iter()
            .map(|&k| r.powi(k))
            .collect();
        for (a, b) in out.samples.iter().zip(&want) {
            assert!((a - b).abs() < 1e-14, "{:?} vs {want:?}", out.samples);
        }
    }

    #[test]
    fn rk4_per_row_steps_and_rows_already_there() {
        let f = decay(1.0, 3);
        let starts = [1.0, 0.0, 0.0, 0.0, 0.001, 0.0, 0.0, 0.0, 2.0];
        let dts = [0.01, 0.5, 0.001];
        let out = rk4_reach(&f, &starts, &[0.0; 3], 0.01, Step::PerRow(&dts), 500, 2, 1).unwrap();
        // row 0 needs t* = 4.6 s (500 steps of 0.01 s), row 1 starts inside, row 2 needs 5.3 s
        assert_eq!(out.reached, [true, true, false]);
        let e = (-0.25f64).exp(); // 250 steps of 1 ms: x(0.25) ≈ 2 e^{−0.25}
        assert!((out.samples[2] - 2.0 * e).abs() < 1e-9);
        assert!((out.samples[5] - 2.0 * e * e).abs() < 1e-9);
    }

    #[test]
    fn dp_arrival_times_match_the_exponential_decay() {
        for (d, a) in [(2, 1.0), (3, 0.3)] {
            let f = decay(a, d);
            let mut starts = vec![0.0; 3 * d];
            starts[0] = 1.0;
            starts[d + 1] = -0.5;
            starts[2 * d] = 0.004; // inside the ball at once
            let tol = 0.01;
            let hz = [10.0 / a, 10.0 / a, 1.0];
            let out = dp_arrivals(&f, &starts, &vec![0.0; d], &hz, &opts(tol, 0.05)).unwrap();
            for (i, r0) in [(0, 1.0f64), (1, 0.5)] {
                let exact = (r0 / tol).ln() / a;
                let t = out.times[i];
                assert!((t - exact).abs() <= 1e-4 * exact, "row {i}: {t} vs {exact}");
                assert!(out.final_distances[i] <= tol);
            }
            assert_eq!(out.times[2], 0.0);
            assert_eq!(out.final_distances[2], 0.004);
            assert!(out.max_at.is_none() && out.max_speed == 0.0);
        }
    }

    #[test]
    fn dp_rows_out_of_time_keep_their_distance_and_the_speed_box_sees_the_start() {
        let f = decay(1.0, 2);
        let starts = [1.0, 0.0, 0.0, 3.0];
        let (lo, hi) = ([-2.0, -2.0], [2.0, 2.0]);
        let o = DpOptions {
            speed_box: Some((&lo, &hi)),
            ..opts(0.01, 0.05)
        };
        let out = dp_arrivals(&f, &starts, &[0.0, 0.0], &[1.0, 1.0], &o).unwrap();
        assert!(out.times.iter().all(|t| t.is_nan()));
        let e = (-1.0f64).exp();
        assert!(
            (out.final_distances[0] - e).abs() < 1e-4 * e,
            "{:?}",
            out.final_distances
        );
        assert!((out.final_distances[1] - 3.0 * e).abs() < 3e-4 * e);
        // row 1 starts outside the box (speed 3): the fastest point inside is on its way in,
        // the first stage point below 2 met on row 1's path
        assert!(out.max_speed <= 2.0 && out.max_speed > 1.0);
        let at = out.max_at.unwrap();
        assert!(at[0] == 0.0 && at[1] <= 2.0);
    }

    #[test]
    fn a_step_budget_stops_the_rows_that_need_more() {
        let f = decay(1.0, 2);
        // row 0 starts at the goal, row 1 near it, row 2 far: ln(300) s to go
        let starts = [0.0, 0.0, 0.02, 0.0, 3.0, 0.0];
        let hz = [20.0; 3];
        let free = dp_arrivals(&f, &starts, &[0.0, 0.0], &hz, &opts(0.01, 0.05)).unwrap();
        assert_eq!(free.exhausted, vec![false; 3]);
        assert_eq!(free.steps[0], 0);
        assert!(free.steps[1] < free.steps[2], "{:?}", free.steps);
        let o = DpOptions {
            max_steps: Some(free.steps[2] - 1),
            ..opts(0.01, 0.05)
        };
        let out = dp_arrivals(&f, &starts, &[0.0, 0.0], &hz, &o).unwrap();
        assert_eq!(out.exhausted, vec![false, false, true]);
        assert_eq!(out.steps, vec![0, free.steps[1], free.steps[2] - 1]);
        assert_eq!(out.times[..2], free.times[..2]);
        assert!(out.times[2].is_nan() && out.final_distances[2] > 0.01);
        // where it stopped: on the way in, at its final distance
        let end = &out.ends[4..6];
        assert!((norm(end) - out.final_distances[2]).abs() < 1e-15 && end[0] < 3.0);
        assert_eq!(free.ends[..4], out.ends[..4]);
        let o = DpOptions {
            max_steps: Some(0),
            ..opts(0.01, 0.05)
        };
        let e = dp_arrivals(&f, &starts, &[0.0, 0.0], &hz, &o).unwrap_err();
        assert!(matches!(e, CoreError::InvalidInput { ref name, .. } if name == "max_steps"));
    }

    #[test]
    fn threads_give_the_same_results() {
        let f = Decay {
            a: 0.7,
            d: 2,
            cost: 1e6,
        };
        let starts: Vec<f64> = (0..40)
            .map(|i| ((i * 37) % 11) as f64 / 3.0 - 1.6)
            .collect();
        let hz = vec![4.0; 20];
        let goal = [0.1, -0.2];
        let (lo, hi) = ([-1.0, -1.0], [1.0, 1.0]);
        let mut o = DpOptions {
            speed_box: Some((&lo, &hi)),
            ..opts(0.02, 0.05)
        };
        let one = dp_arrivals(&f, &starts, &goal, &hz, &o).unwrap();
        o.threads = 2;
        let two = dp_arrivals(&f, &starts, &goal, &hz, &o).unwrap();
        assert_eq!(format!("{one:?}"), format!("{two:?}"));
        let r1 = rk4_reach(&f, &starts, &goal, 0.02, Step::All(0.01), 300, 8, 1).unwrap();
        let r2 = rk4_reach(&f, &starts, &goal, 0.02, Step::All(0.01), 300, 8, 2).unwrap();
        assert_eq!(r1, r2);
        assert!(r1.reached.iter().any(|r| *r) && r1.reached.iter().any(|r| !*r));
    }

    #[test]
    fn a_field_that_blows_up_is_a_typed_error_naming_the_start() {
        let starts = [0.01, 0.0, 1.0, 1.0];
        for threads in [1, 2] {
            let e = rk4_reach(
                &Blowup,
                &starts,
                &[0.0, 0.0],
                0.001,
                Step::All(0.1),
                100,
                8,
                threads,
            )
            .unwrap_err();
            match e {
                CoreError::InvalidInput { name, reason } => {
                    assert_eq!(name, "starts[1]");
                    assert!(reason.contains("at step"), "{reason}");
                }
                other => panic!("{other:?}"),
            }
            let o = DpOptions {
                threads,
                max_steps: None,
                ..opts(0.001, 0.1)
            };
            let e = dp_arrivals(&Blowup, &starts, &[0.0, 0.0], &[10.0, 10.0], &o).unwrap_err();
            assert!(matches!(e, CoreError::InvalidInput { ref name, .. } if name == "starts[1]"));
        }
    }

    #[test]
    fn bad_arguments_are_typed_errors() {
        let f = decay(1.0, 2);
        let bad = |r: Result<Reach>, what: &str| match r {
            Err(CoreError::InvalidInput { name, .. }) => assert!(name.starts_with(what), "{name}"),
            other => panic!("{other:?}"),
        };
        bad(
            rk4_reach(&f, &[1.0], &[0.0, 0.0], 0.1, Step::All(0.1), 5, 8, 1),
            "starts",
        );
        bad(
            rk4_reach(&f, &[1.0, 0.0], &[0.0], 0.1, Step::All(0.1), 5, 8, 1),
            "goal",
        );
        bad(
            rk4_reach(&f, &[1.0, 0.0], &[0.0, 0.0], -1.0, Step::All(0.1), 5, 8, 1),
            "tol",
        );
        bad(
            rk4_reach(
                &f,
                &[1.0, 0.0],
                &[0.0, 0.0],
                0.1,
                Step::PerRow(&[]),
                5,
                8,
                1,
            ),
            "dt",
        );
        bad(
            rk4_reach(
                &f,
                &[f64::NAN, 0.0],
                &[0.0, 0.0],
                0.1,
                Step::All(0.1),
                5,
                8,
                1,
            ),
            "starts",
        );
        let e = dp_arrivals(&f, &[1.0, 0.0], &[0.0, 0.0], &[1.0], &opts(0.1, 0.0)).unwrap_err();
        assert!(matches!(e, CoreError::InvalidInput { ref name, .. } if name == "dt"));
        let e = dp_arrivals(&f, &[1.0, 0.0], &[0.0, 0.0], &[], &opts(0.1, 0.1)).unwrap_err();
        assert!(matches!(e, CoreError::InvalidInput { ref name, .. } if name == "horizons"));
        assert!(Scaled::new(&f, &[0.0, 0.0], 0.0).is_err());
    }

    #[test]
    fn groups_are_balanced_over_the_threads() {
        // (rows, largest group, threads) -> group size
        for (n, size, threads, want) in [
            (55, 16, 2, 14), // 14, 14, 14, 13 (was 16, 16, 16, 7: 32 rows on one thread)
            (32, 16, 2, 16), // already even
            (33, 16, 2, 9),  // 9, 9, 9, 6
            (10, 16, 2, 5),  // one group per thread
            (55, 16, 1, 16), // one thread: as many rows per group as allowed
            (750, 1, 2, 1),  // row by row
            (3, 16, 8, 1),   // more threads than rows
        ] {
            let got = balanced_group(n, size, threads);
            assert_eq!(got, want, "{n} rows, groups of {size}, {threads} threads");
            assert!(got <= size.max(1));
            let groups = n.div_ceil(got);
            if threads > 1 && size > 1 && n >= threads {
                assert_eq!(
                    groups % threads,
                    0,
                    "{n} rows: {groups} groups on {threads} threads"
                );
            }
        }
    }

    #[test]
    fn scaled_is_the_field_in_units_of_the_data() {
        let f = decay(2.0, 2);
        let c = [1.0, -1.0];
        let s = Scaled::new(&f, &c, 4.0).unwrap();
        let v = s.velocity(&[0.5, 0.25]).unwrap();
        // x = c + 4 z = (3, 0); f = (−6, −0); ż = f/4
        assert_eq!(v, [-1.5, 0.0]);
    }
}
