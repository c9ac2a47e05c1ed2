//! Lock-step rows of [`super::dp_arrivals`]: up to [`LANES`] rows take their Dormand–Prince
//! attempts together, and the stage points of all of them go through the chain in one
//! interleaved walk.
//!
//! The walk of one point is a chain of dependent steps (each translation's exponential waits
//! for the point the previous one moved), so a single row leaves the core mostly waiting on
//! latency; the walks of independent rows interleaved translation by translation overlap.
//! Every row still does exactly what [`Latent::dp_row`] does — the same stage points, the
//! same arithmetic in the same order (the interleaved walk repeats
//! [`crate::translation::Chain::jvp_in_place`] and [`crate::translation::Chain::forward_into`]
//! lane by lane; `tests/latent.rs` checks the results bit for bit against the row-by-row
//! kernel), the same steps, arrival and fallback — only the order in which the rows' evaluations
//! are made changes. A row that falls back is integrated again by the `x`-space kernel, alone.

use super::{Fallback, Latent, Step, Stops, REACH_STEP_TOL};
use crate::error::Result;
use crate::field::VectorField;
use crate::integrate::{self as ig, combine, DpOptions, ReachItem, RowItem, RowOut};
use crate::translation::Chain;

/// Rows in lock step (8 gave 2.7x over the row-by-row kernel on a K = 150 chain, 4 gave 1.5-2x).
pub(super) const LANES: usize = 8;
/// Rows handed to one lock-step group at a time (a lane freed by a row that arrives takes the
/// group's next row).
pub(super) const GROUP: usize = 2 * LANES;
/// As in `translation.rs`: past this exponent `exp(−e)` is 0 and the translation is skipped.
const EXP_UNDERFLOW: f64 = 746.0;
/// Values per slot: y, k (7d), p, zc, zp, fp, z4, q, f4.
const SLOT: usize = 15;

/// The chain's arrays, flat and translation-major, for the interleaved walk.
#[derive(Debug, Clone)]
pub(super) struct Flat {
    centers: Vec<f64>,
    vectors: Vec<f64>,
    rho2: Vec<f64>,
}

impl Flat {
    pub(super) fn new(chain: &Chain) -> Self {
        let spec = chain.spec();
        Flat {
            centers: spec.centers.concat(),
            vectors: spec.vectors.concat(),
            rho2: spec.rhos.iter().map(|r| r * r).collect(),
        }
    }
}

/// A row in a lane: the index of its item and its integration state.
#[derive(Debug, Clone, Copy)]
struct Slot {
    item: usize,
    t: f64,
    h: f64,
    hh: f64,
    it: usize,
    /// The next stop (`Stops`) of the row.
    next: usize,
}

/// A row for the lanes: what [`Latent::dp_row`] takes besides the shared options (`opts.dt`
/// is the row's `dt` here).
pub(super) struct LaneRow<'a, 'b> {
    pub x0: &'a [f64],
    pub horizon: f64,
    pub dt: f64,
    pub max_iter: usize,
    pub out: &'b mut RowOut<'a>,
    pub stops: Option<Stops<'b>>,
}

/// The named parts of a slot's buffer.
struct Bufs<'a> {
    y: &'a mut [f64],
    kk: &'a mut [f64],
    p: &'a mut [f64],
    zc: &'a mut [f64],
    zp: &'a mut [f64],
    fp: &'a mut [f64],
    z4: &'a mut [f64],
    q: &'a mut [f64],
    f4: &'a mut [f64],
}

fn bufs(b: &mut [f64], d: usize) -> Bufs<'_> {
    let (y, r) = b.split_at_mut(d);
    let (kk, r) = r.split_at_mut(7 * d);
    let (p, r) = r.split_at_mut(d);
    let (zc, r) = r.split_at_mut(d);
    let (zp, r) = r.split_at_mut(d);
    let (fp, r) = r.split_at_mut(d);
    let (z4, r) = r.split_at_mut(d);
    let (q, f4) = r.split_at_mut(d);
    Bufs {
        y,
        kk,
        p,
        zc,
        zp,
        fp,
        z4,
        q,
        f4: &mut f4[..d],
    }
}

/// What a row does after an attempt or at its start.
enum Next {
    Go,
    Done,
    Fallback,
}

impl Latent<'_> {
    /// Work buffer of [`Latent::dp_group`] (besides the `x`-space kernel's `xs`).
    pub(super) fn group_buf(&self) -> usize {
        (LANES * SLOT + 5 * LANES) * self.d + self.scratch_len()
    }

    /// [`Latent::eval`] of the `n ≤ LANES` points `ys` (rows of `lane`), the chain walked for
    /// all of them in one interleaved loop: `zs`, `fs` and `c[l]` as `eval` gives them, bit for
    /// bit. `lane` holds the walk's two vectors per point; `scratch`: `scratch_len()`.
    #[allow(clippy::too_many_arguments)]
    fn eval_lanes(
        &self,
        n: usize,
        ys: &[f64],
        need_f: bool,
        zs: &mut [f64],
        fs: &mut [f64],
        c: &mut [Step<f64>; LANES],
        lane: &mut [f64],
        scratch: &mut [f64],
    ) {
        let d = self.d;
        let (phis, ws) = lane.split_at_mut(LANES * d);
        let with_f = need_f || self.is_wrapped();
        let mut live = [false; LANES];
        for l in 0..n {
            let y = &ys[l * d..(l + 1) * d];
            live[l] = y.iter().all(|v| v.is_finite());
            phis[l * d..(l + 1) * d].copy_from_slice(y);
            if with_f {
                self.minus_b(y, &mut ws[l * d..(l + 1) * d]);
            }
        }
        self.walk(n, &live, with_f, phis, ws);
        for l in 0..n {
            c[l] = if live[l] {
                let (phi, w) = (&phis[l * d..(l + 1) * d], &ws[l * d..(l + 1) * d]);
                let (z, f) = (&mut zs[l * d..(l + 1) * d], &mut fs[l * d..(l + 1) * d]);
                self.finish(phi, w, with_f, z, f, &mut scratch[2 * d..])
            } else {
                Err(Fallback)
            };
        }
    }

    /// The chain walk of [`Latent::eval_lanes`]: `phis ← Φ(phis)` and (`with_f`)
    /// `ws ← J_Φ ws` for the live lanes, translation by translation: by [`Latent::walk_fixed`]
    /// for d = 2 and 3, else by [`Latent::walk_generic`] (the same arithmetic).
    fn walk(&self, n: usize, live: &[bool; LANES], with_f: bool, phis: &mut [f64], ws: &mut [f64]) {
        match self.d {
            2 => self.walk_fixed::<2>(n, live, with_f, phis, ws),
            3 => self.walk_fixed::<3>(n, live, with_f, phis, ws),
            _ => self.walk_generic(n, live, with_f, phis, ws),
        }
    }

    /// [`Latent::walk`] for `D = d`, in three passes per translation: every live lane's exponent
    /// `e = ρ²‖y − p‖²` (and `(y − p)·w`), then their exponentials one after the other, then the
    /// updates. Each lane's numbers are those of [`Latent::walk_generic`] (the same operations
    /// on the same values in the same order; only the lanes' operations interleave
    /// differently), so the points and vectors are the same bits; the exponentials, independent
    /// of each other, no longer wait on the lanes' updates in between, and the fixed `D` takes
    /// the index arithmetic and bounds checks out of the inner loops.
    fn walk_fixed<const D: usize>(
        &self,
        n: usize,
        live: &[bool; LANES],
        with_f: bool,
        phis: &mut [f64],
        ws: &mut [f64],
    ) {
        let fl = &self.flat;
        let n = n.min(LANES);
        let mut ys = [[0.0f64; D]; LANES];
        let mut wv = [[0.0f64; D]; LANES];
        for l in 0..n {
            ys[l].copy_from_slice(&phis[l * D..(l + 1) * D]);
            if with_f {
                wv[l].copy_from_slice(&ws[l * D..(l + 1) * D]);
            }
        }
        let lanes: [bool; LANES] = std::array::from_fn(|l| l < n && live[l]);
        let (centers, vectors) = (
            &fl.centers[..fl.rho2.len() * D],
            &fl.vectors[..fl.rho2.len() * D],
        );
        for ((&r2, pc), vc) in fl
            .rho2
            .iter()
            .zip(centers.chunks_exact(D))
            .zip(vectors.chunks_exact(D))
        {
            let p: [f64; D] = std::array::from_fn(|i| pc[i]);
            let v: [f64; D] = std::array::from_fn(|i| vc[i]);
            let mut e = [0.0f64; LANES];
            let mut dw = [0.0f64; LANES];
            let mut kk = [0.0f64; LANES];
            if with_f {
                // as Chain::jvp_in_place
                for l in 0..LANES {
                    if !lanes[l] {
                        continue;
                    }
                    let (mut a, mut b) = (0.0, 0.0);
                    for i in 0..D {
                        let t = ys[l][i] - p[i];
                        a += t * t;
                        b += t * wv[l][i];
                    }
                    e[l] = r2 * a;
                    dw[l] = b;
                }
                for l in 0..LANES {
                    if lanes[l] && !(e[l] > EXP_UNDERFLOW) {
                        kk[l] = (-e[l]).exp();
                    }
                }
                for l in 0..LANES {
                    if !lanes[l] || e[l] > EXP_UNDERFLOW {
                        continue;
                    }
                    let s = -2.0 * r2 * kk[l] * dw[l];
                    for i in 0..D {
                        wv[l][i] += s * v[i];
                        ys[l][i] += kk[l] * v[i];
                    }
                }
            } else {
                // as Chain::forward_into_full (bit-identical to forward_into)
                for l in 0..LANES {
                    if !lanes[l] {
                        continue;
                    }
                    let mut a = 0.0;
                    for i in 0..D {
                        let t = ys[l][i] - p[i];
                        a += t * t;
                    }
                    e[l] = r2 * a;
                }
                for l in 0..LANES {
                    if lanes[l] && !(e[l] > EXP_UNDERFLOW) {
                        kk[l] = (-e[l]).exp();
                    }
                }
                for l in 0..LANES {
                    if lanes[l] && kk[l] != 0.0 {
                        for i in 0..D {
                            ys[l][i] += kk[l] * v[i];
                        }
                    }
                }
            }
        }
        for l in 0..n {
            if lanes[l] {
                phis[l * D..(l + 1) * D].copy_from_slice(&ys[l]);
                if with_f {
                    ws[l * D..(l + 1) * D].copy_from_slice(&wv[l]);
                }
            }
        }
    }

    /// [`Latent::walk`] for any d, lane by lane.
    fn walk_generic(
        &self,
        n: usize,
        live: &[bool; LANES],
        with_f: bool,
        phis: &mut [f64],
        ws: &mut [f64],
    ) {
        let d = self.d;
        let fl = &self.flat;
        for (j, &r2) in fl.rho2.iter().enumerate() {
            let p = &fl.centers[j * d..(j + 1) * d];
            let v = &fl.vectors[j * d..(j + 1) * d];
            for l in (0..n).filter(|&l| live[l]) {
                let y = &mut phis[l * d..(l + 1) * d];
                let (mut a, mut dw) = (0.0, 0.0);
                if with_f {
                    // as Chain::jvp_in_place
                    let w = &mut ws[l * d..(l + 1) * d];
                    for i in 0..d {
                        let t = y[i] - p[i];
                        a += t * t;
                        dw += t * w[i];
                    }
                    let e = r2 * a;
                    if e > EXP_UNDERFLOW {
                        continue;
                    }
                    let kk = (-e).exp();
                    let s = -2.0 * r2 * kk * dw;
                    for i in 0..d {
                        w[i] += s * v[i];
                        y[i] += kk * v[i];
                    }
                } else {
                    // as Chain::forward_into_full (bit-identical to forward_into)
                    for i in 0..d {
                        let t = y[i] - p[i];
                        a += t * t;
                    }
                    let e = r2 * a;
                    let kk = if e > EXP_UNDERFLOW { 0.0 } else { (-e).exp() };
                    if kk != 0.0 {
                        for i in 0..d {
                            y[i] += kk * v[i];
                        }
                    }
                }
            }
        }
    }

    /// The start of a row in a slot (as [`Latent::dp_row`] starts it).
    fn start(
        &self,
        r: &mut LaneRow<'_, '_>,
        goal: &[f64],
        opts: &DpOptions<'_>,
        b: Bufs<'_>,
        scratch: &mut [f64],
    ) -> Next {
        let d = self.d;
        b.zc.copy_from_slice(r.x0);
        if ig::distance(b.zc, goal) <= opts.tol {
            *r.out.time = 0.0;
            r.out.finish(b.zc, goal);
            return Next::Done;
        }
        if self.to_latent(r.x0, b.y, scratch).is_err() {
            return Next::Fallback;
        }
        let Ok(c) = self.eval(b.y, true, b.zp, b.fp, scratch) else {
            return Next::Fallback;
        };
        self.velocity(b.y, c, &mut b.kk[..d]);
        *r.out.evals += 1;
        ig::observe(opts, r.out, b.zp, b.fp, (0, 0));
        Next::Go
    }

    /// The end of an attempt of a row in a slot (its error estimate evaluated: `z4`), as in
    /// [`Latent::dp_row`].
    fn conclude(
        &self,
        s: &mut Slot,
        r: &mut LaneRow<'_, '_>,
        goal: &[f64],
        opts: &DpOptions<'_>,
        b: Bufs<'_>,
        scratch: &mut [f64],
    ) -> Next {
        let d = self.d;
        let (tol, dt) = (opts.tol, r.dt);
        let hh = s.hh;
        let emax =
            b.zp.iter()
                .zip(b.z4.iter())
                .fold(0.0f64, |m, (a, c)| m.max((a - c).abs()));
        let dist = ig::distance(b.zc, goal);
        let (accept, h_next) = ig::step_control(emax, hh, dt / 64.0, opts.step_tol, dist, tol);
        s.h = h_next;
        if !accept {
            return Next::Go;
        }
        s.t += hh;
        if ig::distance(b.zp, goal) <= tol {
            let (y1, k7) = (&*b.p, &b.kk[6 * d..]);
            let (z4, f4) = (b.z4, b.f4);
            let frac = ig::crossing(b.y, &b.kk[..d], y1, k7, hh, tol, b.q, |p| {
                match self.eval(p, false, z4, f4, scratch) {
                    Ok(_) => ig::distance(z4, goal),
                    Err(_) => f64::NAN,
                }
            });
            *r.out.time = s.t - (1.0 - frac) * hh;
            b.zc.copy_from_slice(b.zp);
            return Next::Done;
        }
        b.y.copy_from_slice(b.p);
        b.zc.copy_from_slice(b.zp);
        let (k1, rest) = b.kk.split_at_mut(d);
        k1.copy_from_slice(&rest[5 * d..]);
        if let Some(st) = r.stops.as_mut() {
            while s.next < st.at.len() && s.t >= st.time(s.next) - 1e-9 * dt {
                st.rec[s.next * d..(s.next + 1) * d].copy_from_slice(b.zc);
                s.next += 1;
            }
        }
        if s.t >= r.horizon - 1e-9 * dt {
            return Next::Done;
        }
        Next::Go
    }
}

/// The lanes of [`Latent::dp_group`]: the rows in them, their buffers and the lane buffers.
struct Group<'w> {
    slots: [Option<Slot>; LANES],
    bufs: &'w mut [f64],
    pts: &'w mut [f64],
    zs: &'w mut [f64],
    fs: &'w mut [f64],
    lane: &'w mut [f64],
    scratch: &'w mut [f64],
    /// The lanes taking the current attempt (the first `n`).
    act: [usize; LANES],
    n: usize,
    /// Rows that fall back (integrated by the `x`-space kernel after the group).
    failed: Vec<usize>,
    d: usize,
}

impl Group<'_> {
    fn slot(&mut self, l: usize) -> Bufs<'_> {
        let d = self.d;
        bufs(&mut self.bufs[l * SLOT * d..(l + 1) * SLOT * d], d)
    }

    /// Start rows in the free lanes, from `rows[*next..]`.
    fn fill(
        &mut self,
        lat: &Latent<'_>,
        rows: &mut [LaneRow<'_, '_>],
        next: &mut usize,
        goal: &[f64],
        opts: &DpOptions<'_>,
    ) {
        let d = self.d;
        for l in 0..LANES {
            while self.slots[l].is_none() && *next < rows.len() {
                let i = *next;
                *next += 1;
                let b = bufs(&mut self.bufs[l * SLOT * d..(l + 1) * SLOT * d], d);
                match lat.start(&mut rows[i], goal, opts, b, self.scratch) {
                    Next::Go => {
                        self.slots[l] = Some(Slot {
                            item: i,
                            t: 0.0,
                            h: rows[i].dt,
                            hh: 0.0,
                            it: 0,
                            next: 0,
                        })
                    }
                    Next::Done => {}
                    Next::Fallback => self.failed.push(i),
                }
            }
        }
    }

    /// The row in lane `l` ends (as [`Latent::dp_row`] ends it: the stops padded with its last
    /// point, its distance to the goal there).
    fn end(&mut self, l: usize, s: &Slot, r: &mut LaneRow<'_, '_>, goal: &[f64]) {
        let zc = &*self.slot(l).zc;
        if let Some(st) = r.stops.as_mut() {
            ig::pad(st.rec, s.next, zc);
        }
        r.out.finish(zc, goal);
        self.slots[l] = None;
    }

    /// The next attempt of every row in a lane (its step `hh`); a row out of attempts ends.
    fn begin(&mut self, rows: &mut [LaneRow<'_, '_>], goal: &[f64]) {
        self.n = 0;
        for l in 0..LANES {
            let Some(mut s) = self.slots[l] else { continue };
            s.it += 1;
            let r = &mut rows[s.item];
            if s.it > r.max_iter {
                *r.out.exhausted = true;
                self.end(l, &s, r, goal);
                continue;
            }
            *r.out.steps = s.it;
            let end = r
                .stops
                .as_ref()
                .map_or(r.horizon, |st| st.time(s.next).min(r.horizon));
            let left = end - s.t;
            s.hh = s.h.min(left).max((r.dt / 64.0).min(left));
            self.slots[l] = Some(s);
            self.act[self.n] = l;
            self.n += 1;
        }
    }

    /// Stage `i` (1..=6) of the current attempt of every active row, or (`i = 7`) its embedded
    /// solution for the error estimate; a row whose evaluation fails leaves for the fallback.
    fn stage(
        &mut self,
        lat: &Latent<'_>,
        i: usize,
        rows: &mut [LaneRow<'_, '_>],
        opts: &DpOptions<'_>,
    ) {
        let d = self.d;
        for k in 0..self.n {
            let l = self.act[k];
            let hh = self.slots[l].map_or(0.0, |s| s.hh);
            let b = bufs(&mut self.bufs[l * SLOT * d..(l + 1) * SLOT * d], d);
            let pt = if i < 7 {
                combine(b.p, b.y, hh, &ig::DP_A[i][..i], b.kk);
                &*b.p
            } else {
                combine(b.q, b.p, -hh, &ig::DP_E, b.kk);
                &*b.q
            };
            self.pts[k * d..(k + 1) * d].copy_from_slice(pt);
        }
        let mut cs: [Step<f64>; LANES] = [Ok(1.0); LANES];
        let need_f = opts.speed_box.is_some() && i < 7;
        let n = self.n;
        let pts = &self.pts[..n * d];
        lat.eval_lanes(
            n,
            pts,
            need_f,
            self.zs,
            self.fs,
            &mut cs,
            self.lane,
            self.scratch,
        );
        let mut m = 0;
        for (k, c) in cs.iter().enumerate().take(n) {
            let l = self.act[k];
            let Some(s) = self.slots[l] else { continue };
            let Ok(c) = *c else {
                self.failed.push(s.item);
                self.slots[l] = None;
                continue;
            };
            let b = bufs(&mut self.bufs[l * SLOT * d..(l + 1) * SLOT * d], d);
            let (z, fv) = (&self.zs[k * d..(k + 1) * d], &self.fs[k * d..(k + 1) * d]);
            if i < 7 {
                lat.velocity(b.p, c, &mut b.kk[i * d..(i + 1) * d]);
                b.zp.copy_from_slice(z);
                b.fp.copy_from_slice(fv);
                let r = &mut rows[s.item];
                *r.out.evals += 1;
                ig::observe(opts, r.out, b.zp, b.fp, (s.it, i - 1));
            } else {
                b.z4.copy_from_slice(z);
                b.f4.copy_from_slice(fv);
            }
            self.act[m] = l;
            m += 1;
        }
        self.n = m;
    }

    /// The end of the current attempt of every active row (accepted or not, arrived or not).
    fn conclude(
        &mut self,
        lat: &Latent<'_>,
        rows: &mut [LaneRow<'_, '_>],
        goal: &[f64],
        opts: &DpOptions<'_>,
    ) {
        let d = self.d;
        for k in 0..self.n {
            let l = self.act[k];
            let Some(mut s) = self.slots[l] else { continue };
            let b = bufs(&mut self.bufs[l * SLOT * d..(l + 1) * SLOT * d], d);
            let r = &mut rows[s.item];
            match lat.conclude(&mut s, r, goal, opts, b, self.scratch) {
                Next::Go => self.slots[l] = Some(s),
                _ => self.end(l, &s, r, goal),
            }
        }
    }
}

impl Latent<'_> {
    /// [`Latent::dp_row`] for every row of `rows`, up to [`LANES`] in lock step (module
    /// documentation), in the work buffer `ws` ([`Latent::group_buf`]). Returns the rows that
    /// fall back (for the caller's `x`-space kernel), in order.
    pub(super) fn run_lanes(
        &self,
        rows: &mut [LaneRow<'_, '_>],
        goal: &[f64],
        opts: &DpOptions<'_>,
        ws: &mut [f64],
    ) -> Vec<usize> {
        let d = self.d;
        let (bufs, rest) = ws.split_at_mut(LANES * SLOT * d);
        let (pts, rest) = rest.split_at_mut(LANES * d);
        let (zs, rest) = rest.split_at_mut(LANES * d);
        let (fs, rest) = rest.split_at_mut(LANES * d);
        let (lane, rest) = rest.split_at_mut(2 * LANES * d);
        let scratch = &mut rest[..self.scratch_len()];
        let mut g = Group {
            slots: [None; LANES],
            bufs,
            pts,
            zs,
            fs,
            lane,
            scratch,
            act: [0; LANES],
            n: 0,
            failed: Vec::new(),
            d,
        };
        let mut next = 0;
        loop {
            g.fill(self, rows, &mut next, goal, opts);
            g.begin(rows, goal);
            if g.n == 0 {
                if next >= rows.len() {
                    break;
                }
                continue;
            }
            for i in 1..8 {
                g.stage(self, i, rows, opts);
            }
            g.conclude(self, rows, goal, opts);
        }
        g.failed.sort_unstable();
        g.failed
    }

    /// The rows of [`super::dp_arrivals`] in lock step ([`Latent::run_lanes`]); a row that
    /// falls back is integrated again by the `x`-space kernel `f` (its buffer at the end of `ws`,
    /// after [`Latent::group_buf`]). Returns the error of the first failing row.
    pub(super) fn dp_group<F: VectorField + ?Sized>(
        &self,
        f: &F,
        items: &mut [RowItem<'_>],
        goal: &[f64],
        opts: &DpOptions<'_>,
        max_iter: usize,
        ws: &mut [f64],
    ) -> Result<()> {
        let (ws, xs) = ws.split_at_mut(self.group_buf());
        let failed = {
            let mut rows: Vec<LaneRow<'_, '_>> = items
                .iter_mut()
                .map(|r| LaneRow {
                    x0: r.x0,
                    horizon: r.horizon,
                    dt: opts.dt,
                    max_iter,
                    out: &mut r.out,
                    stops: None,
                })
                .collect();
            self.run_lanes(&mut rows, goal, opts, ws)
        };
        let mut first = None;
        for i in failed {
            let r = &mut items[i];
            r.out.reset();
            if let Err(e) = ig::dp_row(f, r.x0, goal, r.horizon, opts, max_iter, &mut r.out, xs) {
                first.get_or_insert(ig::row_error(e, r.index));
            }
        }
        first.map_or(Ok(()), Err)
    }
}

impl Latent<'_> {
    /// The rows of [`super::reach_adaptive`] in lock step ([`Latent::run_lanes`]), each as
    /// [`Latent::reach_row`] integrates it; a row that falls back by the `x`-space RK4 kernel `f`
    /// (as there). `ws`: [`Latent::group_buf`], `GROUP·d`, then the `x`-space kernel's buffer.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn reach_group<F: VectorField + ?Sized>(
        &self,
        f: &F,
        items: &mut [ReachItem<'_>],
        goal: &[f64],
        tol: f64,
        n_steps: usize,
        at: &[usize],
        ws: &mut [f64],
    ) -> Result<()> {
        let d = self.d;
        let (ws, rest) = ws.split_at_mut(self.group_buf());
        let (seen_at, xs) = rest.split_at_mut(GROUP * d);
        let mut time = [f64::NAN; GROUP];
        let mut last = [0.0; GROUP];
        let mut seen = [ig::UNSEEN; GROUP];
        let mut evals = [0usize; GROUP];
        let mut steps = [0usize; GROUP];
        let mut exhausted = [false; GROUP];
        let opts = DpOptions {
            tol,
            dt: items.first().map_or(1.0, |r| r.h),
            step_tol: REACH_STEP_TOL,
            speed_box: None,
            threads: 1,
            max_steps: None,
        };
        let failed = {
            let mut outs: Vec<RowOut<'_>> = time
                .iter_mut()
                .zip(last.iter_mut())
                .zip(seen.iter_mut().zip(seen_at.chunks_exact_mut(d)))
                .zip(
                    evals
                        .iter_mut()
                        .zip(steps.iter_mut().zip(exhausted.iter_mut())),
                )
                .map(
                    |(((time, last), (seen, at)), (evals, (steps, exh)))| RowOut {
                        time,
                        last,
                        seen,
                        at,
                        evals,
                        steps,
                        exhausted: exh,
                        end: None,
                    },
                )
                .collect();
            let mut rows: Vec<LaneRow<'_, '_>> = items
                .iter_mut()
                .zip(outs.iter_mut())
                .map(|(r, out)| {
                    let horizon = n_steps as f64 * r.h;
                    LaneRow {
                        x0: r.x0,
                        horizon,
                        dt: r.h,
                        max_iter: 4 * (horizon / (r.h / 64.0)).ceil() as usize + 1,
                        out,
                        stops: Some(Stops {
                            at,
                            h: r.h,
                            rec: &mut *r.rec,
                        }),
                    }
                })
                .collect();
            self.run_lanes(&mut rows, goal, &opts, ws)
        };
        let mut first = None;
        let mut fell = failed.iter().peekable();
        for (k, r) in items.iter_mut().enumerate() {
            if fell.next_if_eq(&&k).is_some() {
                match ig::rk4_row(f, r.x0, goal, tol, r.h, n_steps, at, r.rec, xs) {
                    Ok(s) => *r.step = s,
                    Err(e) => {
                        first.get_or_insert(ig::row_error(e, r.index));
                    }
                }
                continue;
            }
            let t = time[k];
            *r.step = (!t.is_nan())
                .then(|| ((t / r.h).ceil() as usize).clamp(usize::from(t > 0.0), n_steps));
        }
        first.map_or(Ok(()), Err)
    }
}
