//! Rollouts of chain models in their latent coordinates: the batch integrators of
//! [`crate::integrate`] for a diffeomorphic DS, possibly wrapped in scalar speed layers, with
//! one inverse of the chain per row instead of one per stage.
//!
//! For the diffeomorphic DS `f(x) = −S⁻¹ J_Φ(y) B y`, `y = Φ⁻¹(S(x − x*))` (Ahonen 2018,
//! Remark 3.31, Eq. 3.32; Perrin & Schlehüser-Caissier 2016), the chain's Jacobian cancels along
//! a solution: `ẏ = J_Φ(y)⁻¹ S ẋ = −B y`, the base system of Theorem 3.30. A wrapper that
//! multiplies the velocity by a positive scalar `c(x)` (the speed modulation
//! `μ(x)/(‖f‖ + ε)`, Def. 2.18; the speed limit `min(1, v_max/‖f‖)`) gives `ẏ = −c(x(y)) B y`:
//! the same path in `y`, travelled at another speed. So a row needs `Φ⁻¹` once, at its start,
//! and afterwards only forward passes `x = x* + S⁻¹Φ(y)` (with `J_Φ(y)` applied to `−B y` by
//! the forward-mode walk [`crate::translation::Chain::jvp_in_place`] where `c` or the speed
//! needs `f`): no Newton solve.
//!
//! The ODE integrated is `ẏ = −c(x(y)) B y` by the same schemes, with the same steps and the
//! same decisions as the `x`-space kernels: [`rk4_reach`] takes the classical RK4 step of
//! [`crate::integrate::rk4_reach`] in `y` and tests `‖x − goal‖ ≤ tol` after every step, in
//! `x`; [`dp_arrivals`] takes the Dormand–Prince pair of [`crate::integrate::dp_arrivals`] in
//! `y`, with the local error measured in `x` (the two embedded solutions mapped through `Φ`,
//! so a step is accepted on the same criterion), the speed observed at the stage points, and
//! the arrival found on the step's Hermite interpolant in `y` mapped to `x`. Both integrate the
//! same flow as the `x`-space kernels; the discrete trajectories differ by the integrators'
//! truncation errors (in `y` the field is `−c B y`, nearly linear, so the latent one is the
//! more accurate). Without a wrapper `c ≡ 1` and the RK4 stages need no evaluation at all.
//!
//! A row whose start cannot be mapped (the inverse fails), whose velocity at the start is not
//! finite (evaluated there in every case: the `x`-space kernel's first evaluation), or whose
//! values turn non-finite on the way is integrated again from its start by the `x`-space
//! kernel, so it is reported exactly as that kernel reports it. (Past the start the latent form
//! needs no inverse, so an inverse that would fail at a later `x`-space stage point cannot stop
//! it; the safeguarded inverse does not fail on a valid chain.) A model that is not a diffeomorphic DS under scalar speed layers only
//! (e.g. LMDS, whose rotation is not a scalar; SEDS) is integrated by the `x`-space kernel.

use crate::check;
use crate::diffeo::DiffeoDs;
use crate::error::Result;
use crate::field::VectorField;
use crate::integrate::{self as ig, combine, Arrivals, DpOptions, Reach, ReachShape, RowOut};
use crate::model::DsModel;
use crate::modulation::SpeedModulated;
use crate::saturation::limit_speed;

#[path = "latent_lanes.rs"]
mod lanes;

/// A layer that multiplies the velocity of what it wraps by a positive scalar.
#[derive(Debug, Clone, Copy)]
enum Wrapper<'a> {
    Modulated(&'a SpeedModulated),
    Limited(f64),
}

/// A diffeomorphic DS under scalar speed layers, seen from its latent coordinates, optionally
/// in the frame `z = (x − centre)/scale` (the acceptance check's units of the data).
#[derive(Debug, Clone)]
pub struct Latent<'a> {
    diffeo: &'a DiffeoDs,
    /// Innermost first.
    wrappers: Vec<Wrapper<'a>>,
    d: usize,
    scaling_inv: Option<Vec<f64>>,
    base: Option<Vec<f64>>,
    frame: Option<(&'a [f64], f64)>,
    wrap_scratch: usize,
    flat: lanes::Flat,
}

/// The diffeomorphic DS inside `model` and the scalar layers around it (innermost first), or
/// `None` when anything else is in the tree.
fn unwrap(model: &DsModel) -> Option<(&DiffeoDs, Vec<Wrapper<'_>>)> {
    match model {
        DsModel::Diffeomorphic(m) => Some((m, Vec::new())),
        DsModel::SpeedModulated(m) => {
            let (dm, mut w) = unwrap(m.base())?;
            w.push(Wrapper::Modulated(m));
            Some((dm, w))
        }
        DsModel::SpeedLimited(m) => {
            let (dm, mut w) = unwrap(m.base())?;
            w.push(Wrapper::Limited(m.max_speed()));
            Some((dm, w))
        }
        _ => None,
    }
}

/// `model`'s tree as the latent integration sees it (e.g.
/// `speed_limited(speed_modulated(diffeomorphic))`), or `None` when it does not qualify.
pub fn describe(model: &DsModel) -> Option<String> {
    let (_, wrappers) = unwrap(model)?;
    let mut s = String::from("diffeomorphic");
    for w in wrappers {
        let name = match w {
            Wrapper::Modulated(_) => "speed_modulated",
            Wrapper::Limited(_) => "speed_limited",
        };
        s = format!("{name}({s})");
    }
    Some(s)
}

/// A row's state could not be continued in latent form (the row falls back to `x`-space).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fallback;

type Step<T> = std::result::Result<T, Fallback>;

impl<'a> Latent<'a> {
    /// The latent view of `model` (in `frame` if given), or `None` when the model is not a
    /// diffeomorphic DS under scalar speed layers. Precomputes `S⁻¹` and `B` (allocating).
    pub fn new(model: &'a DsModel, frame: Option<(&'a [f64], f64)>) -> Result<Option<Self>> {
        let d = model.dim();
        if let Some((c, s)) = frame {
            check::length("centre", c.len(), d, "the model's dimension")?;
            check::finite("centre", c)?;
            ig::check_scale(s)?;
        }
        let Some((diffeo, wrappers)) = unwrap(model) else {
            return Ok(None);
        };
        let spec = diffeo.spec();
        let scaling_inv = match &spec.scaling {
            None => None,
            Some(rows) => Some(check::inverse(
                "scaling",
                d,
                &check::square("scaling", rows, d)?,
            )?),
        };
        let base = match &spec.base {
            None => None,
            Some(rows) => Some(check::square("base", rows, d)?),
        };
        let wrap_scratch = wrappers
            .iter()
            .map(|w| match w {
                Wrapper::Modulated(m) => m.scratch_len(),
                Wrapper::Limited(_) => 0,
            })
            .max()
            .unwrap_or(0);
        Ok(Some(Latent {
            diffeo,
            wrappers,
            d,
            scaling_inv,
            base,
            frame,
            wrap_scratch,
            flat: lanes::Flat::new(diffeo.chain()),
        }))
    }

    pub fn dim(&self) -> usize {
        self.d
    }

    /// True when a speed layer makes `c` depend on the point (then every stage needs `f`).
    pub fn is_wrapped(&self) -> bool {
        !self.wrappers.is_empty()
    }

    /// Scratch of [`Latent::to_latent`] and [`Latent::eval`].
    pub fn scratch_len(&self) -> usize {
        4 * self.d + self.wrap_scratch.max(2 * self.d)
    }

    /// `y = Φ⁻¹(S(x − x*))` for the frame point `z` (`x = centre + scale·z`, as
    /// [`Scaled`](crate::integrate::Scaled) computes it).
    pub fn to_latent(&self, z: &[f64], y: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        let (x, rest) = scratch.split_at_mut(self.d);
        match self.frame {
            None => x.copy_from_slice(z),
            Some((c, s)) => {
                for ((xi, zi), ci) in x.iter_mut().zip(z).zip(c) {
                    *xi = ci + s * zi;
                }
            }
        }
        self.diffeo.latent_into(x, y, rest)
    }

    /// At the latent point `y`: `z` (the frame point of `x = x* + S⁻¹Φ(y)`) and, when
    /// `need_f` or a layer needs it, `f` (the model's velocity there, in the frame); returns
    /// the layers' factor `c` (1 without layers), so that `ẏ = −c B y`. Allocates nothing.
    pub fn eval(
        &self,
        y: &[f64],
        need_f: bool,
        z: &mut [f64],
        f: &mut [f64],
        scratch: &mut [f64],
    ) -> Step<f64> {
        let d = self.d;
        if !y.iter().all(|v| v.is_finite()) {
            return Err(Fallback);
        }
        let (phi, rest) = scratch.split_at_mut(d);
        let (w, rest) = rest.split_at_mut(d);
        let chain = self.diffeo.chain();
        let with_f = need_f || self.is_wrapped();
        if with_f {
            self.minus_b(y, w);
            phi.copy_from_slice(y);
            chain.jvp_in_place(phi, w); // phi = Φ(y), w = −J_Φ(y) B y
        } else {
            chain.forward_into(y, phi);
        }
        self.finish(phi, w, with_f, z, f, rest)
    }

    /// The rest of [`Latent::eval`] from `phi = Φ(y)` and (`with_f`) `w = −J_Φ(y) B y`:
    /// `z`, `f` and the layers' factor. Scratch: `scratch_len() − 2d`.
    fn finish(
        &self,
        phi: &[f64],
        w: &[f64],
        with_f: bool,
        z: &mut [f64],
        f: &mut [f64],
        scratch: &mut [f64],
    ) -> Step<f64> {
        let d = self.d;
        let (t, rest) = scratch.split_at_mut(d);
        let (u, rest) = rest.split_at_mut(d);
        // x = x* + S⁻¹ Φ(y) into t
        self.unscale(phi, u);
        for ((ti, ui), gi) in t.iter_mut().zip(u.iter()).zip(self.diffeo.goal()) {
            *ti = gi + ui;
        }
        let mut c = 1.0;
        if with_f {
            self.unscale(w, f);
            for wr in &self.wrappers {
                match wr {
                    Wrapper::Modulated(m) => {
                        u.copy_from_slice(f);
                        c *= m.modulate_into(t, u, f, rest).map_err(|_| Fallback)?;
                    }
                    Wrapper::Limited(v) => c *= limit_speed(*v, f).ok_or(Fallback)?,
                }
            }
        }
        match self.frame {
            None => z.copy_from_slice(t),
            Some((centre, s)) => {
                for ((zi, ti), ci) in z.iter_mut().zip(t.iter()).zip(centre) {
                    *zi = (ti - ci) / s;
                }
                if with_f {
                    for v in f.iter_mut() {
                        *v /= s;
                    }
                }
            }
        }
        let finite = |v: &[f64]| v.iter().all(|a| a.is_finite());
        if !(c.is_finite() && finite(z) && (!with_f || finite(f))) {
            return Err(Fallback);
        }
        Ok(c)
    }

    /// `out = −B y`.
    #[inline]
    fn minus_b(&self, y: &[f64], out: &mut [f64]) {
        match &self.base {
            None => {
                for (o, v) in out.iter_mut().zip(y) {
                    *o = -v;
                }
            }
            Some(b) => {
                check::matvec(self.d, self.d, b, y, out);
                for o in out.iter_mut() {
                    *o = -*o;
                }
            }
        }
    }

    /// `out = S⁻¹ v`.
    #[inline]
    fn unscale(&self, v: &[f64], out: &mut [f64]) {
        match &self.scaling_inv {
            None => out.copy_from_slice(v),
            Some(si) => check::matvec(self.d, self.d, si, v, out),
        }
    }

    /// The latent velocity `out = −c B y`.
    #[inline]
    fn velocity(&self, y: &[f64], c: f64, out: &mut [f64]) {
        self.minus_b(y, out);
        if c != 1.0 {
            for o in out.iter_mut() {
                *o *= c;
            }
        }
    }

    /// `c` at a stage point (1 without layers, where nothing is evaluated).
    #[inline]
    fn stage_factor(&self, p: &[f64], z: &mut [f64], f: &mut [f64], s: &mut [f64]) -> Step<f64> {
        if self.is_wrapped() {
            self.eval(p, true, z, f, s)
        } else {
            Ok(1.0)
        }
    }

    fn rk4_buf(&self) -> usize {
        8 * self.d + self.scratch_len()
    }

    /// One row of [`rk4_reach`] in latent form: [`crate::integrate::rk4_reach`]'s RK4 step on
    /// `ẏ = −c B y`, the goal test and the records in the frame. `Err`: fall back.
    #[allow(clippy::too_many_arguments)]
    fn rk4_row(
        &self,
        x0: &[f64],
        goal: &[f64],
        tol: f64,
        h: f64,
        n_steps: usize,
        at: &[usize],
        rec: &mut [f64],
        ws: &mut [f64],
    ) -> Step<Option<usize>> {
        let d = self.d;
        let (y, rest) = ws.split_at_mut(d);
        let (k1, rest) = rest.split_at_mut(d);
        let (k2, rest) = rest.split_at_mut(d);
        let (k3, rest) = rest.split_at_mut(d);
        let (k4, rest) = rest.split_at_mut(d);
        let (p, rest) = rest.split_at_mut(d);
        let (z, rest) = rest.split_at_mut(d);
        let (f, scratch) = rest.split_at_mut(d);
        if ig::distance(x0, goal) <= tol {
            return Ok(Some(0));
        }
        self.to_latent(x0, y, scratch).map_err(|_| Fallback)?;
        let wrapped = self.is_wrapped();
        // f at the start in every case: where the x-space kernel's first velocity is not
        // finite, the row falls back and is reported as it reports it
        let mut c = self.eval(y, true, z, f, scratch)?;
        z.copy_from_slice(x0);
        let (half, sixth) = (0.5 * h, h / 6.0);
        let mut next = 0;
        for k in 1..=n_steps {
            self.velocity(y, c, k1);
            ig::axpy(p, y, half, k1);
            let c2 = self.stage_factor(p, z, f, scratch)?;
            self.velocity(p, c2, k2);
            ig::axpy(p, y, half, k2);
            let c3 = self.stage_factor(p, z, f, scratch)?;
            self.velocity(p, c3, k3);
            ig::axpy(p, y, h, k3);
            let c4 = self.stage_factor(p, z, f, scratch)?;
            self.velocity(p, c4, k4);
            for i in 0..d {
                y[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            c = self.eval(y, wrapped, z, f, scratch)?;
            if ig::distance(z, goal) <= tol {
                return Ok(Some(k));
            }
            ig::record(rec, at, &mut next, k, z);
        }
        ig::pad(rec, next, z);
        Ok(None)
    }

    fn dp_buf(&self) -> usize {
        16 * self.d + self.scratch_len()
    }

    /// One row of [`dp_arrivals`] in latent form (module documentation). `Err`: fall back.
    #[allow(clippy::too_many_arguments)]
    fn dp_row(
        &self,
        x0: &[f64],
        goal: &[f64],
        horizon: f64,
        opts: &DpOptions<'_>,
        max_iter: usize,
        out: &mut RowOut<'_>,
        ws: &mut [f64],
        mut stops: Option<Stops<'_>>,
    ) -> Step<()> {
        let d = self.d;
        let (y, rest) = ws.split_at_mut(d);
        let (kk, rest) = rest.split_at_mut(7 * d);
        let (p, rest) = rest.split_at_mut(d);
        let (zc, rest) = rest.split_at_mut(d); // the frame point of y
        let (zp, rest) = rest.split_at_mut(d); // ... of the current stage point
        let (fp, rest) = rest.split_at_mut(d);
        let (z4, rest) = rest.split_at_mut(d);
        let (q, rest) = rest.split_at_mut(d);
        let (f4, scratch) = rest.split_at_mut(d);
        let (tol, dt) = (opts.tol, opts.dt);
        let hmin = dt / 64.0;
        zc.copy_from_slice(x0);
        if ig::distance(zc, goal) <= tol {
            *out.time = 0.0;
            out.finish(zc, goal);
            return Ok(());
        }
        self.to_latent(x0, y, scratch).map_err(|_| Fallback)?;
        let need_f = opts.speed_box.is_some();
        let c = self.eval(y, true, zp, fp, scratch)?; // f at the start: see `rk4_row`
        self.velocity(y, c, &mut kk[..d]);
        *out.evals += 1;
        ig::observe(opts, out, zp, fp, (0, 0));
        let (mut t, mut h) = (0.0f64, dt);
        let mut next = 0;
        let mut done = false;
        for it in 1..=max_iter {
            *out.steps = it;
            let end = stops
                .as_ref()
                .map_or(horizon, |s| s.time(next).min(horizon));
            let left = end - t;
            let hh = h.min(left).max(hmin.min(left));
            for i in 1..7 {
                combine(p, y, hh, &ig::DP_A[i][..i], kk);
                let c = self.eval(p, need_f, zp, fp, scratch)?;
                self.velocity(p, c, &mut kk[i * d..(i + 1) * d]);
                *out.evals += 1;
                ig::observe(opts, out, zp, fp, (it, i - 1));
            }
            // p is the 5th-order solution (zp its frame point); the embedded 4th-order one is
            // p − hh Σ e_j k_j: the local error is measured between the two in the frame
            combine(q, p, -hh, &ig::DP_E, kk);
            self.eval(q, false, z4, f4, scratch)?;
            let emax = zp
                .iter()
                .zip(z4.iter())
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            let dist = ig::distance(zc, goal);
            let (accept, h_next) = ig::step_control(emax, hh, hmin, opts.step_tol, dist, tol);
            h = h_next;
            if !accept {
                continue;
            }
            t += hh;
            if ig::distance(zp, goal) <= tol {
                // the Hermite interpolant of the step in y, its points mapped to the frame
                let (y1, k7) = (&*p, &kk[6 * d..]);
                let frac = ig::crossing(y, &kk[..d], y1, k7, hh, tol, q, |s| {
                    match self.eval(s, false, z4, f4, scratch) {
                        Ok(_) => ig::distance(z4, goal),
                        Err(_) => f64::NAN,
                    }
                });
                *out.time = t - (1.0 - frac) * hh;
                zc.copy_from_slice(zp);
                done = true;
                break;
            }
            y.copy_from_slice(p);
            zc.copy_from_slice(zp);
            let (k1, rest) = kk.split_at_mut(d);
            k1.copy_from_slice(&rest[5 * d..]);
            if let Some(s) = stops.as_mut() {
                while next < s.at.len() && t >= s.time(next) - 1e-9 * dt {
                    s.rec[next * d..(next + 1) * d].copy_from_slice(zc);
                    next += 1;
                }
            }
            if t >= horizon - 1e-9 * dt {
                done = true;
                break;
            }
        }
        *out.exhausted = !done;
        if let Some(s) = stops.as_mut() {
            ig::pad(s.rec, next, zc);
        }
        out.finish(zc, goal);
        Ok(())
    }

    /// One row of [`reach_adaptive`]: [`Latent::dp_row`] up to `n_steps·h` with the steps
    /// ending at the sample times; the arrival step is `⌈t*/h⌉` for the arrival time `t*`.
    #[allow(clippy::too_many_arguments)]
    fn reach_row(
        &self,
        x0: &[f64],
        goal: &[f64],
        tol: f64,
        h: f64,
        n_steps: usize,
        at: &[usize],
        rec: &mut [f64],
        ws: &mut [f64],
    ) -> Step<Option<usize>> {
        let opts = DpOptions {
            tol,
            dt: h,
            step_tol: REACH_STEP_TOL,
            speed_box: None,
            threads: 1,
            max_steps: None,
        };
        let horizon = n_steps as f64 * h;
        let max_iter = 4 * (horizon / (h / 64.0)).ceil() as usize + 1;
        let (mut time, mut last, mut seen, mut evals) = (f64::NAN, 0.0, ig::UNSEEN, 0);
        let (mut steps, mut exhausted) = (0, false);
        let (buf, ws) = ws.split_at_mut(self.d);
        let mut out = RowOut {
            time: &mut time,
            last: &mut last,
            seen: &mut seen,
            at: buf,
            evals: &mut evals,
            steps: &mut steps,
            exhausted: &mut exhausted,
            end: None,
        };
        let stops = Stops { at, h, rec };
        self.dp_row(
            x0,
            goal,
            horizon,
            &opts,
            max_iter,
            &mut out,
            ws,
            Some(stops),
        )?;
        if time.is_nan() {
            return Ok(None);
        }
        Ok(Some(
            ((time / h).ceil() as usize).clamp(usize::from(time > 0.0), n_steps),
        ))
    }
}

/// Local error (max-norm, in the frame) of an accepted step of [`reach_adaptive`], relative to
/// the row's distance to the goal (at least the tolerance).
pub const REACH_STEP_TOL: f64 = 1e-6;

/// Times at which [`Latent::dp_row`] ends a step and records the frame point: `at[j]·h`.
struct Stops<'a> {
    at: &'a [usize],
    h: f64,
    rec: &'a mut [f64],
}

impl Stops<'_> {
    fn time(&self, j: usize) -> f64 {
        self.at.get(j).map_or(f64::INFINITY, |&k| k as f64 * self.h)
    }
}

/// [`crate::integrate::rk4_reach`] of `model` (in `frame` if given), in latent form when the
/// model qualifies ([`describe`]): fixed-step RK4 in `y`; every other model, and every row that
/// falls back, by the `x`-space kernel. Same arguments, same results up to the integrators'
/// truncation errors.
#[allow(clippy::too_many_arguments)]
pub fn rk4_reach(
    model: &DsModel,
    frame: Option<(&[f64], f64)>,
    starts: &[f64],
    goal: &[f64],
    tol: f64,
    dt: ig::Step<'_>,
    n_steps: usize,
    n_samples: usize,
    threads: usize,
) -> Result<Reach> {
    let shape = ReachShape::new(goal, tol, dt, n_steps, n_samples, threads);
    reach_with(model, frame, starts, &shape, Scheme::Rk4)
}

/// The question of [`crate::integrate::rk4_reach`] (does each row come within `tol` of `goal`
/// by `n_steps·h`, after which step; where is it at the sample steps) answered in latent form by
/// the adaptive Dormand–Prince pair of [`dp_arrivals`] with a tight local error
/// ([`REACH_STEP_TOL`], measured in the frame), its steps ending at the sample times: the flow's
/// arrival time `t*` to that accuracy, arrival step `⌈t*/h⌉` (the first RK4 step boundary inside
/// for an exact integrator). Cheaper than fixed steps where the latent speed `c(x(y))‖B y‖`
/// varies along the path (it follows `J_Φ`, so it is rougher than the `x`-space speed of a
/// speed-modulated chain, and fixed-step RK4 in `y` loses accuracy there). Models that do not
/// qualify, and rows that fall back, by the `x`-space RK4 kernel.
#[allow(clippy::too_many_arguments)]
pub fn reach_adaptive(
    model: &DsModel,
    frame: Option<(&[f64], f64)>,
    starts: &[f64],
    goal: &[f64],
    tol: f64,
    dt: ig::Step<'_>,
    n_steps: usize,
    n_samples: usize,
    threads: usize,
) -> Result<Reach> {
    let shape = ReachShape::new(goal, tol, dt, n_steps, n_samples, threads);
    reach_with(model, frame, starts, &shape, Scheme::Adaptive)
}

/// How [`reach_with`] integrates a row in latent form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scheme {
    /// [`rk4_reach`].
    Rk4,
    /// [`reach_adaptive`]: rows in lock step.
    Adaptive,
    /// [`reach_adaptive_by_row`].
    AdaptiveByRow,
}

/// [`rk4_reach`], [`reach_adaptive`] or [`reach_adaptive_by_row`].
fn reach_with(
    model: &DsModel,
    frame: Option<(&[f64], f64)>,
    starts: &[f64],
    shape: &ReachShape<'_>,
    scheme: Scheme,
) -> Result<Reach> {
    let latent = Latent::new(model, frame)?;
    let ReachShape {
        goal, tol, n_steps, ..
    } = *shape;
    ig::in_frame(model, frame, |f| {
        let Some(lat) = &latent else {
            let s = shape;
            return ig::rk4_reach(f, starts, goal, tol, s.dt, n_steps, s.n_samples, s.threads);
        };
        if scheme == Scheme::Adaptive {
            // the rows in lock step (`lanes`), each exactly as `Latent::reach_row` integrates it
            let buf = lat.group_buf() + lanes::GROUP * f.dim() + 6 * f.dim() + f.scratch_len();
            return ig::reach_rows(f, starts, shape, (lanes::GROUP, buf), |rows, at, ws| {
                lat.reach_group(f, rows, goal, tol, n_steps, at, ws)
            });
        }
        let buf = (6 * f.dim() + f.scratch_len()).max(lat.rk4_buf().max(lat.dp_buf() + f.dim()));
        ig::reach_rows(f, starts, shape, (1, buf), |rows, at, ws| {
            ig::each_reach(rows, |r| {
                let row = if scheme == Scheme::Rk4 {
                    lat.rk4_row(r.x0, goal, tol, r.h, n_steps, at, r.rec, ws)
                } else {
                    lat.reach_row(r.x0, goal, tol, r.h, n_steps, at, r.rec, ws)
                };
                match row {
                    Ok(s) => Ok(s),
                    Err(Fallback) => ig::rk4_row(f, r.x0, goal, tol, r.h, n_steps, at, r.rec, ws),
                }
            })
        })
    })
}

/// [`reach_adaptive`] one row at a time (no lock step): the reference the lock-step rows agree
/// with bit for bit (`tests/latent.rs`).
#[doc(hidden)]
#[allow(clippy::too_many_arguments)]
pub fn reach_adaptive_by_row(
    model: &DsModel,
    frame: Option<(&[f64], f64)>,
    starts: &[f64],
    goal: &[f64],
    tol: f64,
    dt: ig::Step<'_>,
    n_steps: usize,
    n_samples: usize,
    threads: usize,
) -> Result<Reach> {
    let shape = ReachShape::new(goal, tol, dt, n_steps, n_samples, threads);
    reach_with(model, frame, starts, &shape, Scheme::AdaptiveByRow)
}

/// [`dp_arrivals`] one row at a time (no lock step): the reference the lock-step rows agree
/// with bit for bit (`tests/latent.rs`).
#[doc(hidden)]
pub fn dp_arrivals_by_row(
    model: &DsModel,
    frame: Option<(&[f64], f64)>,
    starts: &[f64],
    goal: &[f64],
    horizons: &[f64],
    opts: &DpOptions<'_>,
) -> Result<Arrivals> {
    let latent = Latent::new(model, frame)?;
    ig::in_frame(model, frame, |f| {
        let Some(lat) = &latent else {
            return ig::dp_arrivals(f, starts, goal, horizons, opts);
        };
        let buf = (11 * f.dim() + f.scratch_len()).max(lat.dp_buf());
        ig::arrive_rows(f, starts, goal, horizons, opts, (1, buf), |rows, it, ws| {
            ig::each_row(rows, |r| {
                let (x0, hz, out) = (r.x0, r.horizon, &mut r.out);
                match lat.dp_row(x0, goal, hz, opts, it, out, ws, None) {
                    Ok(()) => Ok(()),
                    Err(Fallback) => {
                        out.reset();
                        ig::dp_row(f, x0, goal, hz, opts, it, out, ws)
                    }
                }
            })
        })
    })
}

/// [`crate::integrate::dp_arrivals`] of `model` (in `frame` if given), in latent form when the
/// model qualifies ([`describe`]); every other model, and every row that falls back, by the
/// `x`-space kernel.
pub fn dp_arrivals(
    model: &DsModel,
    frame: Option<(&[f64], f64)>,
    starts: &[f64],
    goal: &[f64],
    horizons: &[f64],
    opts: &DpOptions<'_>,
) -> Result<Arrivals> {
    let latent = Latent::new(model, frame)?;
    ig::in_frame(model, frame, |f| {
        let Some(lat) = &latent else {
            return ig::dp_arrivals(f, starts, goal, horizons, opts);
        };
        // the rows in lock step (`lanes`), each exactly as `Latent::dp_row` integrates it
        let buf = lat.group_buf() + 11 * f.dim() + f.scratch_len();
        let group = (lanes::GROUP, buf);
        ig::arrive_rows(f, starts, goal, horizons, opts, group, |rows, it, ws| {
            lat.dp_group(f, rows, goal, opts, it, ws)
        })
    })
}
