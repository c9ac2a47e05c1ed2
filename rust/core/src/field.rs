//! The one interface every evaluator implements.

use crate::error::{CoreError, Result};

/// An autonomous vector field `ẋ = f(x)` on `R^d`.
///
/// `eval` is the allocation-free single-point path: the caller provides the output (length
/// `dim()`) and a scratch buffer of at least `scratch_len()` values, which the evaluator uses for
/// every intermediate quantity. [`Workspace`] owns such a buffer.
pub trait VectorField {
    /// State dimension `d`.
    fn dim(&self) -> usize;
    /// Number of `f64` scratch slots `eval` needs.
    fn scratch_len(&self) -> usize;
    /// `out = f(x)` with no checks of `x` (the callers below do them).
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()>;

    /// `out = f(x)`, checking the lengths, that `x` is finite and that the result is finite.
    fn velocity_into(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        let d = self.dim();
        if x.len() != d {
            return Err(CoreError::input(
                "x",
                format!("has length {}, expected {d}", x.len()),
            ));
        }
        if out.len() != d {
            return Err(CoreError::input(
                "out",
                format!("has length {}, expected {d}", out.len()),
            ));
        }
        if scratch.len() < self.scratch_len() {
            return Err(CoreError::input(
                "scratch",
                format!("has length {}, needs {}", scratch.len(), self.scratch_len()),
            ));
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::input(
                "x",
                format!("entry {i} is {} (must be finite)", x[i]),
            ));
        }
        self.eval(x, out, scratch)?;
        if out.iter().any(|v| !v.is_finite()) {
            return Err(CoreError::input(
                "x",
                "the velocity overflows at this point (a non-finite result)",
            ));
        }
        Ok(())
    }

    /// `f` at every row of the row-major `(n, d)` array `xs`, written to `out` (same shape).
    /// One scratch buffer is allocated for the whole batch. On error, the failing row is named.
    fn velocity_batch(&self, xs: &[f64], out: &mut [f64]) -> Result<()> {
        let d = self.dim();
        if d == 0 || xs.len() % d != 0 {
            return Err(CoreError::input(
                "xs",
                format!("length {} is not a multiple of the dimension {d}", xs.len()),
            ));
        }
        if out.len() != xs.len() {
            return Err(CoreError::input(
                "out",
                format!("has length {}, expected {}", out.len(), xs.len()),
            ));
        }
        let mut scratch = vec![0.0; self.scratch_len()];
        for (i, (x, o)) in xs.chunks_exact(d).zip(out.chunks_exact_mut(d)).enumerate() {
            self.velocity_into(x, o, &mut scratch)
                .map_err(|e| match e {
                    CoreError::InvalidInput { name, reason } => {
                        CoreError::input(format!("{name}[{i}]"), reason)
                    }
                    other => other,
                })?;
        }
        Ok(())
    }

    /// A rough cost of one evaluation in nanoseconds, used only to decide whether a batch is
    /// worth splitting over threads.
    fn cost_hint_ns(&self) -> f64 {
        100.0
    }

    /// [`VectorField::velocity_batch`] split over up to `threads` threads of the persistent
    /// [`crate::pool`] (runs of rows, a few per thread; the error of the first failing run). A
    /// thread is added only for every ~2 ms of estimated work ([`VectorField::cost_hint_ns`]), so
    /// cheap batches stay on the calling thread: on this project's shared 2-vCPU machine a
    /// 10k-point SEDS batch (~1 ms) ran 2-4.6x slower on two threads than on one when a thread
    /// was spawned per call (benches/core_vs_numpy.py, load 0.3-0.4), so 0.25 ms was too low a
    /// threshold.
    fn velocity_batch_parallel(&self, xs: &[f64], out: &mut [f64], threads: usize) -> Result<()>
    where
        Self: Sync,
    {
        let d = self.dim();
        let n = xs.len().checked_div(d).unwrap_or(0);
        let work_ns = n as f64 * self.cost_hint_ns();
        let threads = threads.clamp(1, ((work_ns / 2e6) as usize).max(1));
        if threads == 1 || xs.len() % d != 0 || out.len() != xs.len() {
            return self.velocity_batch(xs, out);
        }
        // runs of rows, a few per thread, taken by whichever thread of the persistent pool is
        // free; every row is computed as on one thread, so the results are the same bits
        let rows = n.div_ceil((4 * threads).min(crate::pool::MAX_PARTS));
        let first: std::sync::Mutex<Option<(usize, CoreError)>> = std::sync::Mutex::new(None);
        crate::pool::for_each_chunk(out, rows * d, threads, |offset, oc| {
            let xc = &xs[offset..offset + oc.len()];
            let got = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                self.velocity_batch(xc, oc)
            }))
            .unwrap_or_else(|_| Err(CoreError::input("xs", "a worker thread panicked")));
            if let Err(e) = got {
                let e = match e {
                    CoreError::InvalidInput { name, reason } => {
                        // re-base the row index of the failing point on the whole batch
                        let name = match name
                            .strip_prefix("x[")
                            .and_then(|r| r.strip_suffix(']'))
                            .and_then(|r| r.parse::<usize>().ok())
                        {
                            Some(i) => format!("x[{}]", i + offset / d),
                            None => name,
                        };
                        CoreError::InvalidInput { name, reason }
                    }
                    other => other,
                };
                let mut first = first.lock().unwrap_or_else(|p| p.into_inner());
                if first.as_ref().is_none_or(|(o, _)| offset < *o) {
                    *first = Some((offset, e));
                }
            }
        });
        match first.into_inner().unwrap_or_else(|p| p.into_inner()) {
            None => Ok(()),
            Some((_, e)) => Err(e),
        }
    }

    /// Allocating convenience: `f(x)` as a new vector.
    fn velocity(&self, x: &[f64]) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.dim()];
        let mut scratch = vec![0.0; self.scratch_len()];
        self.velocity_into(x, &mut out, &mut scratch)?;
        Ok(out)
    }
}

/// [`VectorField::velocity_batch`] for an evaluator with its own batch kernel: the same checks
/// and errors as the row-by-row default (the first row, in order, whose input is not finite or
/// whose velocity is not finite is named `x[i]`), with `kernel(rows, out)` computing the rows
/// before the first non-finite input in one call.
pub(crate) fn checked_batch(
    d: usize,
    xs: &[f64],
    out: &mut [f64],
    kernel: impl FnOnce(&[f64], &mut [f64]),
) -> Result<()> {
    if d == 0 || xs.len() % d != 0 {
        return Err(CoreError::input(
            "xs",
            format!("length {} is not a multiple of the dimension {d}", xs.len()),
        ));
    }
    if out.len() != xs.len() {
        return Err(CoreError::input(
            "out",
            format!("has length {}, expected {}", out.len(), xs.len()),
        ));
    }
    let bad = xs.iter().position(|v| !v.is_finite());
    let rows = bad.map_or(xs.len() / d, |p| p / d);
    kernel(&xs[..rows * d], &mut out[..rows * d]);
    if let Some(p) = out[..rows * d].iter().position(|v| !v.is_finite()) {
        return Err(CoreError::input(
            format!("x[{}]", p / d),
            "the velocity overflows at this point (a non-finite result)",
        ));
    }
    match bad {
        None => Ok(()),
        Some(p) => Err(CoreError::input(
            format!("x[{}]", p / d),
            format!("entry {} is {} (must be finite)", p % d, xs[p]),
        )),
    }
}

/// A scratch buffer sized for one model: the Pinocchio-style "data" beside the immutable "model".
#[derive(Debug, Clone)]
pub struct Workspace {
    scratch: Vec<f64>,
}

impl Workspace {
    pub fn for_field<F: VectorField + ?Sized>(field: &F) -> Self {
        Workspace {
            scratch: vec![0.0; field.scratch_len()],
        }
    }
    /// `out = f(x)`; allocation-free.
    #[inline]
    pub fn velocity<F: VectorField + ?Sized>(
        &mut self,
        field: &F,
        x: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        field.velocity_into(x, out, &mut self.scratch)
    }
    pub fn scratch_mut(&mut self) -> &mut [f64] {
        &mut self.scratch
    }
}

/// `½ Σᵢ (aᵢ − bᵢ)²` (`b = 0` when `None`), the value of a quadratic Lyapunov function, as long
/// as it is representable: where the plain sum overflows it is recomputed as `½ m² Σ (eᵢ/m)²`
/// (`m = maxᵢ |eᵢ|`), and only a value above `f64::MAX` is an error (naming `x`), never `inf`.
pub fn half_squared_distance(a: &[f64], b: Option<&[f64]>) -> Result<f64> {
    let e = |i: usize| a[i] - b.map_or(0.0, |b| b[i]);
    let mut s = 0.0;
    for i in 0..a.len() {
        let t = e(i);
        s += t * t;
    }
    let v = 0.5 * s;
    if v.is_finite() {
        return Ok(v);
    }
    let m = (0..a.len()).fold(0.0f64, |m, i| m.max(e(i).abs()));
    if m.is_finite() {
        let mut s = 0.0;
        for i in 0..a.len() {
            let t = e(i) / m;
            s += t * t;
        }
        let v = (0.5 * m * s) * m;
        if v.is_finite() {
            return Ok(v);
        }
    }
    Err(CoreError::input(
        "x",
        "the Lyapunov function exceeds the largest float (1.8e308) at this point: it is too far from the goal",
    ))
}
