//! The acceptance check's fidelity measure (`dsmotion.learners.fidelity`): how far a model's
//! reproduction from a demonstration's start is from that demonstration's path.
//!
//! Both curves (row-major `(m, d)` points) are *thinned* — a point closer than `spacing` to the
//! last one kept is dropped, the last point is kept unless it repeats the last one kept — and
//! *resampled* at `n` points equally spaced in arc length along the thinned polyline (linear
//! interpolation, the operations of NumPy's `interp` on `linspace(0, length, n)`). The measure
//! is the dynamic time warping distance between the two resampled curves (Sakoe & Chiba 1978,
//! *IEEE Trans. ASSP* 26(1); Euclidean cost `c_ij = ‖a_i − b_j‖`,
//! `D_ij = c_ij + min(D_{i−1,j}, D_{i,j−1}, D_{i−1,j−1})`) divided by `n`: the mean distance
//! between matched points. The cells are computed with the floating-point operations of the
//! cell-by-cell definition (squares added component after component, then the square root), as
//! `dsmotion.metrics.dtw` computes them for `d < 8`.
//!
//! [`dp_paths`] gives the reproductions of a model that is not a chain (whose path is known in
//! closed form, `dsmotion.learners.fidelity.latent_paths`): the Dormand–Prince pair and step
//! control of [`crate::integrate::dp_arrivals`] (Dormand & Prince 1980), every accepted step's
//! end recorded, the step at most `span / min_points` so that the path has at least
//! `min_points` points.

use crate::diffeo::DiffeoDs;
use crate::error::{CoreError, Result};
use crate::field::VectorField;
use crate::integrate::{combine, distance as gap, dp_error_max, step_control, DP_A};
use crate::model::DsModel;
use nalgebra::DMatrix;

/// The diffeomorphic DS inside `model` when it is one under positive scalar speed layers only
/// (speed modulation, speed limit): its solutions' paths are then those of the diffeomorphic
/// DS alone ([`latent_paths`]).
pub fn scalar_chain(model: &DsModel) -> Option<&DiffeoDs> {
    match model {
        DsModel::Diffeomorphic(m) => Some(m),
        DsModel::SpeedModulated(m) => scalar_chain(m.base()),
        DsModel::SpeedLimited(m) => scalar_chain(m.base()),
        _ => None,
    }
}

/// The options of [`latent_paths`].
#[derive(Debug, Clone, Copy)]
pub struct LatentOptions {
    /// Samples of `s` evenly spaced in [0, 1] to begin with.
    pub n: usize,
    /// Segments longer than this (in the frame's units) are halved ...
    pub chord: f64,
    /// ... at most this many times.
    pub rounds: usize,
}

/// The paths of the diffeomorphic DS `dm` (`f(x) = −S⁻¹ J_Φ(y) B y`, `y = Φ⁻¹(S(x − x*))`,
/// Ahonen 2018, Eq. 3.32) from every row of `starts` (in the frame `z = (x − centre)/scale`),
/// in that frame: `x(τ) = x* + S⁻¹ Φ(exp(−B τ) y₀)`, exactly the path of a solution under any
/// positive scalar speed layers (`ẏ = −c B y`, `crate::latent`), sampled at `τ = −ln(s)/λ`
/// (`λ` the slowest rate of `B`; for `B = b I`, `y = s y₀`) for `s` evenly spaced in [0, 1],
/// every segment longer than `opts.chord` halved `opts.rounds` times at most. Returns the
/// points of every row one after the other and the row offsets (`n + 1` entries).
///
/// # Errors
/// The chain's inverse fails at a start; `CoreError::InvalidInput` for bad lengths or `opts`.
pub fn latent_paths(
    dm: &DiffeoDs,
    starts: &[f64],
    centre: &[f64],
    scale: f64,
    opts: &LatentOptions,
) -> Result<(Vec<f64>, Vec<usize>)> {
    let d = centre.len();
    if d != dm.chain().dim() || starts.len() % d != 0 {
        return Err(CoreError::input("starts", format!("must be (n, {d}) rows")));
    }
    if opts.n < 2 || !(opts.chord > 0.0) {
        return Err(CoreError::input(
            "n_latent",
            "must be at least 2, chord positive",
        ));
    }
    let map = LatentMap::new(dm, centre, scale)?;
    let (mut points, mut offsets) = (Vec::new(), vec![0]);
    let mut scratch = vec![0.0; 2 * d];
    for z0 in starts.chunks_exact(d) {
        let x0: Vec<f64> = z0.iter().zip(centre).map(|(z, c)| c + scale * z).collect();
        let mut y0 = vec![0.0; d];
        dm.latent_into(&x0, &mut y0, &mut scratch)?;
        map.row(&y0, opts, &mut points);
        offsets.push(points.len() / d);
    }
    Ok((points, offsets))
}

/// The map `s ↦ z(s)` of [`latent_paths`] for one model and frame.
struct LatentMap<'a> {
    dm: &'a DiffeoDs,
    flat: FlatChain,
    s_inv: DMatrix<f64>,
    b: DMatrix<f64>,
    iso: bool,
    rate: f64,
    centre: &'a [f64],
    scale: f64,
}

impl<'a> LatentMap<'a> {
    /// The map of `dm` in the frame `(centre, scale)`: `S⁻¹`, `B`, whether `B = b I`, and its
    /// slowest rate.
    fn new(dm: &'a DiffeoDs, centre: &'a [f64], scale: f64) -> Result<Self> {
        let spec = dm.spec();
        let d = centre.len();
        let rows = |m: &Option<Vec<Vec<f64>>>| match m {
            Some(r) => DMatrix::from_fn(d, d, |i, j| r[i][j]),
            None => DMatrix::identity(d, d),
        };
        let (sm, bm) = (rows(&spec.scaling), rows(&spec.base));
        // The model's own scale-free inverse (a power-of-two rescale first), so S of any unit
        // (1e-200 .. 1e200) inverts as the model's construction inverted it.
        let flat: Vec<f64> = (0..d * d).map(|k| sm[(k / d, k % d)]).collect();
        let inv = crate::check::inverse("scaling", d, &flat)
            .map_err(|_| CoreError::input("model", "its scaling S is singular"))?;
        let s_inv = DMatrix::from_fn(d, d, |i, j| inv[i * d + j]);
        let iso =
            (0..d).all(|i| (0..d).all(|j| bm[(i, j)] == if i == j { bm[(0, 0)] } else { 0.0 }));
        let rate = bm
            .clone()
            .complex_eigenvalues()
            .iter()
            .map(|c| c.re)
            .fold(f64::INFINITY, f64::min);
        Ok(LatentMap {
            dm,
            flat: FlatChain::new(dm),
            s_inv,
            b: bm,
            iso,
            rate,
            centre,
            scale,
        })
    }
}

impl LatentMap<'_> {
    /// The latent point `y(s)` of the row from `y0` into `y`.
    fn latent(&self, y0: &[f64], s: f64, y: &mut [f64]) {
        let d = y0.len();
        if s <= 0.0 {
            y.fill(0.0);
        } else if self.iso {
            for i in 0..d {
                y[i] = s * y0[i];
            }
        } else {
            let e = (-(&self.b) * (-s.ln() / self.rate)).exp();
            for i in 0..d {
                y[i] = (0..d).map(|j| e[(i, j)] * y0[j]).sum();
            }
        }
    }

    /// `z(s)` for every `s` of `ss` into `out` (`ss.len()·d`): the latent points, then their
    /// images `Φ(y)` ([`FlatChain::forward`], up to [`LANES`] points in one interleaved walk),
    /// then `z = (x* + S⁻¹Φ(y) − centre)/scale`. `ys` is work of `ss.len()·d`.
    fn at_all(&self, y0: &[f64], ss: &[f64], out: &mut [f64], ys: &mut Vec<f64>) {
        let d = y0.len();
        ys.resize(ss.len() * d, 0.0);
        for (&s, y) in ss.iter().zip(ys.chunks_exact_mut(d)) {
            self.latent(y0, s, y);
        }
        self.flat.forward(self.dm, ys);
        let goal = self.dm.goal();
        for (phi, o) in ys.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            for i in 0..d {
                let v: f64 = (0..d).map(|j| self.s_inv[(i, j)] * phi[j]).sum();
                o[i] = (goal[i] + v - self.centre[i]) / self.scale;
            }
        }
    }

    /// One row's samples, refined, appended to `points`: a round's midpoints are decided on the
    /// previous round's points only, so they are evaluated together.
    fn row(&self, y0: &[f64], opts: &LatentOptions, points: &mut Vec<f64>) {
        let d = y0.len();
        let mut ys = Vec::new();
        let mut ss: Vec<f64> = (0..opts.n)
            .map(|k| 1.0 - k as f64 / (opts.n - 1) as f64)
            .collect();
        let mut zs = vec![0.0; ss.len() * d];
        self.at_all(y0, &ss, &mut zs, &mut ys);
        for _ in 0..opts.rounds {
            let (mut at, mut mid) = (Vec::new(), Vec::new());
            for k in 0..ss.len().saturating_sub(1) {
                if gap(&zs[k * d..(k + 1) * d], &zs[(k + 1) * d..(k + 2) * d]) > opts.chord {
                    at.push(k);
                    mid.push(0.5 * (ss[k] + ss[k + 1]));
                }
            }
            if at.is_empty() {
                break;
            }
            let mut mz = vec![0.0; mid.len() * d];
            self.at_all(y0, &mid, &mut mz, &mut ys);
            let (mut ns, mut nz) = (Vec::with_capacity(ss.len() + mid.len()), Vec::new());
            let mut next = 0;
            for k in 0..ss.len() {
                ns.push(ss[k]);
                nz.extend_from_slice(&zs[k * d..(k + 1) * d]);
                if next < at.len() && at[next] == k {
                    ns.push(mid[next]);
                    nz.extend_from_slice(&mz[next * d..(next + 1) * d]);
                    next += 1;
                }
            }
            ss = ns;
            zs = nz;
        }
        points.extend_from_slice(&zs);
    }
}

/// Points walked through the chain together by [`FlatChain::forward`].
const LANES: usize = 8;
/// As in `translation.rs`: past this exponent `exp(−e)` is 0 and the translation is skipped.
const EXP_UNDERFLOW: f64 = 746.0;

/// The chain's arrays, flat and translation-major, for the interleaved walk of
/// [`FlatChain::forward`].
struct FlatChain {
    centers: Vec<f64>,
    vectors: Vec<f64>,
    rho2: Vec<f64>,
}

impl FlatChain {
    fn new(dm: &DiffeoDs) -> Self {
        let spec = dm.chain().spec();
        FlatChain {
            centers: spec.centers.concat(),
            vectors: spec.vectors.concat(),
            rho2: spec.rhos.iter().map(|r| r * r).collect(),
        }
    }

    /// `y ← Φ(y)` for every point of `ys` (row-major): for d = 2 and 3 up to [`LANES`] points
    /// walk the chain together, translation by translation, with the operations of
    /// `Chain::forward_into_full` on each (so the same bits as `Chain::forward_into`, which is
    /// that walk with the translations that cannot change the point skipped; `tests::
    /// the_interleaved_walk_is_forward_into`): their walks are independent chains of dependent
    /// steps, and interleaved they overlap. Other dimensions point by point.
    fn forward(&self, dm: &DiffeoDs, ys: &mut [f64]) {
        let d = dm.chain().dim();
        match d {
            2 => ys
                .chunks_mut(LANES * 2)
                .for_each(|b| self.forward_fixed::<2>(b)),
            3 => ys
                .chunks_mut(LANES * 3)
                .for_each(|b| self.forward_fixed::<3>(b)),
            _ => {
                let mut phi = vec![0.0; d];
                for y in ys.chunks_exact_mut(d) {
                    dm.chain().forward_into(y, &mut phi);
                    y.copy_from_slice(&phi);
                }
            }
        }
    }

    fn forward_fixed<const D: usize>(&self, block: &mut [f64]) {
        let n = (block.len() / D).min(LANES);
        let mut y = [[0.0f64; D]; LANES];
        for l in 0..n {
            y[l].copy_from_slice(&block[l * D..(l + 1) * D]);
        }
        let k = self.rho2.len();
        let (centers, vectors) = (&self.centers[..k * D], &self.vectors[..k * D]);
        for ((&r2, p), v) in self
            .rho2
            .iter()
            .zip(centers.chunks_exact(D))
            .zip(vectors.chunks_exact(D))
        {
            let mut e = [0.0f64; LANES];
            for l in 0..n {
                let mut a = 0.0;
                for i in 0..D {
                    let t = y[l][i] - p[i];
                    a += t * t;
                }
                e[l] = r2 * a;
            }
            let mut kk = [0.0f64; LANES];
            for l in 0..n {
                if !(e[l] > EXP_UNDERFLOW) {
                    kk[l] = (-e[l]).exp();
                }
            }
            for l in 0..n {
                if kk[l] != 0.0 {
                    for i in 0..D {
                        y[l][i] += kk[l] * v[i];
                    }
                }
            }
        }
        for l in 0..n {
            block[l * D..(l + 1) * D].copy_from_slice(&y[l]);
        }
    }
}

/// The options of [`dp_paths`].
#[derive(Debug, Clone, Copy)]
pub struct PathOptions {
    /// A row stops once within `tol` of the goal.
    pub tol: f64,
    /// Local error per step, relative to the distance to the goal (at least to `tol`).
    pub step_tol: f64,
    /// Most attempts (accepted and rejected steps) per row.
    pub max_steps: usize,
    /// Fewest steps over a row's span: the longest step is `span / min_points`.
    pub min_points: usize,
}

/// The path of `f` from every row of `starts` (row-major `(n, d)`) towards `goal`, up to its
/// span (`spans[i]`), within `tol` of the goal, or `max_steps` attempts: the start and the end
/// of every accepted step, all rows one after the other, and the offsets of the rows
/// (`n + 1` entries). A row whose velocity is not finite ends with a NaN point.
///
/// # Errors
/// `CoreError::InvalidInput` naming the argument: lengths, a span not positive and finite,
/// `tol` or `step_tol` negative or not finite, `min_points` 0.
pub fn dp_paths<F: VectorField + ?Sized>(
    f: &F,
    starts: &[f64],
    goal: &[f64],
    spans: &[f64],
    opts: &PathOptions,
) -> Result<(Vec<f64>, Vec<usize>)> {
    let d = f.dim();
    if goal.len() != d || starts.len() % d != 0 || starts.len() / d != spans.len() {
        return Err(CoreError::input(
            "starts",
            format!("must be (n, {d}) with n spans and a goal of length {d}"),
        ));
    }
    if spans.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(CoreError::input("spans", "must be positive and finite"));
    }
    for (name, v) in [("tol", opts.tol), ("step_tol", opts.step_tol)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(CoreError::input(
                name,
                format!("is {v} (must be finite and non-negative)"),
            ));
        }
    }
    if opts.min_points == 0 {
        return Err(CoreError::input("min_points", "is 0 (must be at least 1)"));
    }
    let mut ws = vec![0.0; 10 * d + f.scratch_len()];
    let (mut points, mut offsets) = (Vec::new(), vec![0]);
    for (x0, &span) in starts.chunks_exact(d).zip(spans) {
        if dp_row(f, x0, goal, span, opts, &mut points, &mut ws).is_err() {
            points.extend(std::iter::repeat_n(f64::NAN, d));
        }
        offsets.push(points.len() / d);
    }
    Ok((points, offsets))
}

/// One row of [`dp_paths`]; `Err` when a velocity is not finite (its points so far are kept).
fn dp_row<F: VectorField + ?Sized>(
    f: &F,
    x0: &[f64],
    goal: &[f64],
    span: f64,
    opts: &PathOptions,
    points: &mut Vec<f64>,
    ws: &mut [f64],
) -> Result<()> {
    let d = x0.len();
    let (y, rest) = ws.split_at_mut(d);
    let (kk, rest) = rest.split_at_mut(7 * d);
    let (p, scratch) = rest.split_at_mut(d);
    y.copy_from_slice(x0);
    points.extend_from_slice(y);
    if gap(y, goal) <= opts.tol {
        return Ok(());
    }
    f.velocity_into(y, &mut kk[..d], scratch)?;
    let hmax = span / opts.min_points as f64;
    let hmin = hmax / 64.0;
    let (mut t, mut h) = (0.0f64, hmax);
    for _ in 0..opts.max_steps {
        let left = span - t;
        let hh = h.min(left).max(hmin.min(left));
        for i in 1..7 {
            combine(p, y, hh, &DP_A[i][..i], kk);
            f.velocity_into(p, &mut kk[i * d..(i + 1) * d], scratch)?;
        }
        let emax = dp_error_max(kk, d);
        let (accept, next) =
            step_control(hh * emax, hh, hmin, opts.step_tol, gap(y, goal), opts.tol);
        h = next.min(hmax);
        if !accept {
            continue;
        }
        t += hh;
        y.copy_from_slice(p); // the last stage point is the 5th-order solution
        points.extend_from_slice(y);
        if gap(y, goal) <= opts.tol || t >= span - 1e-9 * hmax {
            return Ok(());
        }
        kk.copy_within(6 * d..7 * d, 0);
    }
    Ok(())
}

/// `points` (`(m, d)` row-major) thinned at `spacing` and resampled at `n` points equally spaced
/// in arc length, into `out` (`(n, d)`); a curve of no length gives `n` copies of its first
/// point. `kept` and `length` are work buffers.
fn resample(
    points: &[f64],
    d: usize,
    spacing: f64,
    out: &mut [f64],
    kept: &mut Vec<f64>,
    length: &mut Vec<f64>,
) {
    let n = out.len() / d;
    kept.clear();
    length.clear();
    kept.extend_from_slice(&points[..d]);
    length.push(0.0);
    let m = points.len() / d;
    for j in 1..m {
        let p = &points[j * d..(j + 1) * d];
        let last = &kept[kept.len() - d..];
        let step = distance(p, last);
        if step > 0.0 && (step >= spacing || j == m - 1) {
            let s = length[length.len() - 1] + step;
            kept.extend_from_slice(p);
            length.push(s);
        }
    }
    let total = length[length.len() - 1];
    if !(total > 0.0) {
        for row in out.chunks_exact_mut(d) {
            row.copy_from_slice(&points[..d]);
        }
        return;
    }
    let k_max = length.len() - 1;
    let delta = total / (n as f64 - 1.0).max(1.0);
    let mut k = 0;
    for (i, row) in out.chunks_exact_mut(d).enumerate() {
        let u = if i + 1 == n { total } else { i as f64 * delta };
        while k + 1 < k_max && length[k + 1] <= u {
            k += 1;
        }
        if u >= total {
            row.copy_from_slice(&kept[k_max * d..]);
            continue;
        }
        let (s0, s1) = (length[k], length[k + 1]);
        for c in 0..d {
            let (y0, y1) = (kept[k * d + c], kept[(k + 1) * d + c]);
            row[c] = (y1 - y0) / (s1 - s0) * (u - s0) + y0;
        }
    }
}

/// Euclidean distance, squares added in component order.
#[inline]
fn distance(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        let t = x - y;
        s += t * t;
    }
    s.sqrt()
}

/// The DTW distance between `a` (`(n, d)`) and `b` (`(m, d)`), two rows of `m + 1` values of
/// work in `prev` and `cur` (not normalised).
fn dtw(a: &[f64], b: &[f64], d: usize, prev: &mut Vec<f64>, cur: &mut Vec<f64>) -> f64 {
    let (n, m) = (a.len() / d, b.len() / d);
    prev.clear();
    prev.resize(m + 1, f64::INFINITY);
    cur.clear();
    cur.resize(m + 1, f64::INFINITY);
    // prev[j + 1] = D[i − 1, j]; index 0 is the border j = −1
    for i in 0..n {
        let ai = &a[i * d..(i + 1) * d];
        cur[0] = f64::INFINITY;
        for j in 0..m {
            let c = distance(ai, &b[j * d..(j + 1) * d]);
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                prev[j + 1].min(cur[j]).min(prev[j])
            };
            cur[j + 1] = c + best;
        }
        std::mem::swap(prev, cur);
    }
    prev[m]
}

/// The fidelity of each reproduction (module documentation): `demos` holds the demonstrations'
/// points one after the other (row-major, `d` columns), demonstration `i` in rows
/// `offsets[i]..offsets[i + 1]`; `repros` holds one reproduction of `steps` points per
/// demonstration (row-major `(len, steps, d)`). Returns DTW / `n` per demonstration (NaN when a
/// curve has a non-finite value).
///
/// # Errors
/// `CoreError::InvalidInput` naming the argument: `d` or `n` below 1 / 2, offsets that do not
/// increase from 0 to the number of rows, an empty demonstration, `repros` of the wrong length,
/// `spacing` negative or not finite.
pub fn path_distances(
    demos: &[f64],
    offsets: &[usize],
    repros: &[f64],
    steps: usize,
    d: usize,
    spacing: f64,
    n: usize,
) -> Result<Vec<f64>> {
    if d == 0 {
        return Err(CoreError::input("d", "is 0 (must be at least 1)"));
    }
    if n < 2 {
        return Err(CoreError::input(
            "n_curve",
            format!("is {n} (must be at least 2)"),
        ));
    }
    if !(spacing.is_finite() && spacing >= 0.0) {
        return Err(CoreError::input(
            "spacing",
            format!("is {spacing} (must be finite and non-negative)"),
        ));
    }
    let rows = demos.len() / d;
    if demos.len() % d != 0 || offsets.len() < 2 || offsets[0] != 0 {
        return Err(CoreError::input(
            "offsets",
            "must start at 0 and hold one more entry than there are demonstrations",
        ));
    }
    if offsets.windows(2).any(|w| w[1] <= w[0]) || offsets[offsets.len() - 1] != rows {
        return Err(CoreError::input(
            "offsets",
            format!("must increase strictly and end at the number of demonstration rows ({rows})"),
        ));
    }
    let count = offsets.len() - 1;
    if steps == 0 || repros.len() != count * steps * d {
        return Err(CoreError::input(
            "repros",
            format!(
                "has {} values, expected {count} reproductions of at least one point of {d} values",
                repros.len()
            ),
        ));
    }
    let count = offsets.len() - 1;
    let (mut a, mut b) = (vec![0.0; n * d], vec![0.0; n * d]);
    let (mut kept, mut length) = (Vec::new(), Vec::new());
    let (mut prev, mut cur) = (Vec::new(), Vec::new());
    let mut out = Vec::with_capacity(count);
    for i in 0..count {
        let demo = &demos[offsets[i] * d..offsets[i + 1] * d];
        let repro = &repros[i * steps * d..(i + 1) * steps * d];
        if !demo.iter().chain(repro).all(|v| v.is_finite()) {
            out.push(f64::NAN);
            continue;
        }
        resample(demo, d, spacing, &mut a, &mut kept, &mut length);
        resample(repro, d, spacing, &mut b, &mut kept, &mut length);
        out.push(dtw(&a, &b, d, &mut prev, &mut cur) / n as f64);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffeo::DiffeoSpec;
    use crate::linear::{LinearDs, LinearSpec};
    use crate::testing::{random_diffeo_chain, Rng};

    fn chain_model(rng: &mut Rng, k: usize, d: usize, rotating: bool) -> DiffeoDs {
        let diag = |a: f64, b: f64| -> Vec<Vec<f64>> {
            (0..d)
                .map(|i| {
                    (0..d)
                        .map(|j| if i == j { a + b * i as f64 } else { 0.0 })
                        .collect()
                })
                .collect()
        };
        let mut base = diag(1.0, 0.0);
        if rotating {
            base = diag(1.0, 0.5);
            base[0][1] = 0.7;
            base[1][0] = -0.7;
        }
        DiffeoDs::new(&DiffeoSpec {
            chain: random_diffeo_chain(rng, k, d, 0.8),
            goal: (0..d).map(|i| 0.3 - 0.2 * i as f64).collect(),
            scaling: Some(diag(0.6, 0.3)),
            base: Some(base),
        })
        .unwrap()
    }

    /// [`latent_paths`] as it was before the interleaved walk: one point at a time through
    /// `Chain::forward_into`, a round's midpoints as they come.
    fn latent_paths_point_by_point(
        map: &LatentMap<'_>,
        y0: &[f64],
        opts: &LatentOptions,
    ) -> Vec<f64> {
        let d = y0.len();
        let at = |s: f64, out: &mut [f64]| {
            let (mut y, mut phi) = (vec![0.0; d], vec![0.0; d]);
            map.latent(y0, s, &mut y);
            map.dm.chain().forward_into(&y, &mut phi);
            let goal = map.dm.goal();
            for i in 0..d {
                let v: f64 = (0..d).map(|j| map.s_inv[(i, j)] * phi[j]).sum();
                out[i] = (goal[i] + v - map.centre[i]) / map.scale;
            }
        };
        let mut ss: Vec<f64> = (0..opts.n)
            .map(|k| 1.0 - k as f64 / (opts.n - 1) as f64)
            .collect();
        let mut zs = vec![0.0; ss.len() * d];
        for (k, &s) in ss.iter().enumerate() {
            at(s, &mut zs[k * d..(k + 1) * d]);
        }
        for _ in 0..opts.rounds {
            let (mut ns, mut nz) = (Vec::new(), Vec::new());
            let mut split = false;
            for k in 0..ss.len() {
                ns.push(ss[k]);
                nz.extend_from_slice(&zs[k * d..(k + 1) * d]);
                if k + 1 < ss.len()
                    && gap(&zs[k * d..(k + 1) * d], &zs[(k + 1) * d..(k + 2) * d]) > opts.chord
                {
                    let m = 0.5 * (ss[k] + ss[k + 1]);
                    let mut z = vec![0.0; d];
                    at(m, &mut z);
                    ns.push(m);
                    nz.extend_from_slice(&z);
                    split = true;
                }
            }
            ss = ns;
            zs = nz;
            if !split {
                break;
            }
        }
        zs
    }

    #[test]
    fn the_interleaved_walk_is_forward_into() {
        let mut rng = Rng::new(31);
        for d in [1, 2, 3, 4] {
            let dm = chain_model(&mut rng, 60, d, false);
            let flat = FlatChain::new(&dm);
            // near, far (translations skipped by forward_into) and exactly at a centre
            for n in [1, 5, 8, 9, 17, 40] {
                let mut ys: Vec<f64> = (0..n * d)
                    .map(|i| [0.3, 2.0, 40.0, 1e3][i % 4] * rng.range(-1.0, 1.0))
                    .collect();
                ys[..d].copy_from_slice(&dm.chain().spec().centers[0]);
                let mut want = ys.clone();
                let mut phi = vec![0.0; d];
                for y in want.chunks_exact_mut(d) {
                    dm.chain().forward_into(y, &mut phi);
                    y.copy_from_slice(&phi);
                }
                flat.forward(&dm, &mut ys);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&ys), bits(&want), "d = {d}, n = {n}");
            }
        }
    }

    #[test]
    fn latent_paths_are_the_point_by_point_paths_bit_for_bit() {
        let mut rng = Rng::new(32);
        for (d, rotating) in [(2, false), (2, true), (3, false), (3, true), (4, false)] {
            let dm = chain_model(&mut rng, 80, d, rotating);
            let centre: Vec<f64> = (0..d).map(|i| 0.1 * i as f64).collect();
            let scale = 2.5;
            let starts: Vec<f64> = (0..5 * d).map(|_| rng.range(-1.0, 1.0)).collect();
            for opts in [
                LatentOptions {
                    n: 33,
                    chord: 0.03,
                    rounds: 4,
                },
                LatentOptions {
                    n: 5,
                    chord: 0.01,
                    rounds: 6,
                },
                LatentOptions {
                    n: 2,
                    chord: 1e9,
                    rounds: 2,
                },
            ] {
                let (points, offsets) = latent_paths(&dm, &starts, &centre, scale, &opts).unwrap();
                let map = LatentMap::new(&dm, &centre, scale).unwrap();
                for (r, z0) in starts.chunks_exact(d).enumerate() {
                    let x0: Vec<f64> = z0.iter().zip(&centre).map(|(z, c)| c + scale * z).collect();
                    let (mut y0, mut scratch) = (vec![0.0; d], vec![0.0; 2 * d]);
                    dm.latent_into(&x0, &mut y0, &mut scratch).unwrap();
                    let want = latent_paths_point_by_point(&map, &y0, &opts);
                    let got = &points[offsets[r] * d..offsets[r + 1] * d];
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(got), bits(&want), "d = {d}, row {r}");
                }
            }
        }
    }

    #[test]
    fn a_linear_sink_is_followed_to_the_goal() {
        let spec = LinearSpec {
            a: vec![vec![-1.0, 0.0], vec![0.0, -1.0]],
            goal: vec![0.0, 0.0],
        };
        let f = LinearDs::new(&spec).unwrap();
        let opts = PathOptions {
            tol: 0.01,
            step_tol: 1e-4,
            max_steps: 4000,
            min_points: 64,
        };
        let (pts, off) =
            dp_paths(&f, &[1.0, 0.0, 0.0, 2.0], &[0.0, 0.0], &[10.0, 1.0], &opts).unwrap();
        assert_eq!(off.len(), 3);
        let first = &pts[..off[1] * 2];
        let end = &first[first.len() - 2..];
        assert!(end[0] <= 0.01 && end[0] > 0.0 && end[1] == 0.0, "{end:?}");
        // 4.6 s to the tolerance at most 10/64 s a step
        assert!(
            off[1] > 29,
            "steps of at most span / min_points: {}",
            off[1]
        );
        // the second row stops at its span, 1 s: x = 2 e^{-1}
        let last = &pts[pts.len() - 2..];
        assert!((last[1] - 2.0 * (-1.0f64).exp()).abs() < 1e-6, "{last:?}");
        assert_eq!(off[2] - off[1], 65);
    }

    fn one(demo: &[f64], repro: &[f64], d: usize, spacing: f64, n: usize) -> f64 {
        let off = [0, demo.len() / d];
        path_distances(demo, &off, repro, repro.len() / d, d, spacing, n).unwrap()[0]
    }

    #[test]
    fn a_curve_is_at_distance_zero_from_itself_however_sampled() {
        let fine: Vec<f64> = (0..=100).flat_map(|i| [i as f64 / 100.0, 0.0]).collect();
        let coarse: Vec<f64> = (0..=7).flat_map(|i| [i as f64 / 7.0, 0.0]).collect();
        assert!(one(&fine, &coarse, 2, 0.0, 64) < 1e-12);
    }

    #[test]
    fn a_parallel_line_is_at_its_offset() {
        let a: Vec<f64> = (0..=50).flat_map(|i| [i as f64 / 50.0, 0.0]).collect();
        let b: Vec<f64> = (0..=30).flat_map(|i| [i as f64 / 30.0, 0.25]).collect();
        assert!((one(&a, &b, 2, 0.0, 32) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn a_resting_start_and_jitter_below_the_spacing_add_no_length() {
        let mut a: Vec<f64> = (0..40).flat_map(|i| [1e-4 * (i % 3) as f64, 0.0]).collect();
        a.extend((1..=50).flat_map(|i| [i as f64 / 50.0, 0.0]));
        let b: Vec<f64> = (0..=50).flat_map(|i| [i as f64 / 50.0, 0.0]).collect();
        assert!(one(&a, &b, 2, 0.005, 64) < 1e-3);
        assert!(
            one(&a, &b, 2, 0.0, 64) > 1e-3,
            "without thinning the jitter counts"
        );
    }

    #[test]
    fn a_curve_of_no_length_is_its_point() {
        let a = [0.5, 0.5, 0.5, 0.5];
        let b = [0.5, 0.5, 0.5, 1.5];
        // b resampled: 0.5 .. 1.5 in y; DTW matches each of its 4 points to (0.5, 0.5)
        let got = one(&a, &b, 2, 0.0, 4);
        assert!(
            (got - (0.0 + 1.0 / 3.0 + 2.0 / 3.0 + 1.0) / 4.0).abs() < 1e-12,
            "{got}"
        );
    }

    #[test]
    fn bad_arguments_are_named() {
        let a = [0.0, 0.0, 1.0, 0.0];
        let e = path_distances(&a, &[0, 3], &a, 2, 2, 0.0, 8).unwrap_err();
        assert!(format!("{e}").contains("offsets"), "{e}");
        let e = path_distances(&a, &[0, 2], &a, 3, 2, 0.0, 8).unwrap_err();
        assert!(format!("{e}").contains("repros"), "{e}");
        let e = path_distances(&a, &[0, 2], &a, 2, 2, f64::NAN, 8).unwrap_err();
        assert!(format!("{e}").contains("spacing"), "{e}");
        let e = path_distances(&a, &[0, 2], &a, 2, 2, 0.0, 1).unwrap_err();
        assert!(format!("{e}").contains("n_curve"), "{e}");
        let nan = [0.0, 0.0, f64::NAN, 0.0];
        assert!(path_distances(&a, &[0, 2], &nan, 2, 2, 0.0, 8).unwrap()[0].is_nan());
    }
}
