//! Validation and construction-time linear algebra. Nothing here runs in a hot path.

use crate::error::{CoreError, Result};
use nalgebra::DMatrix;

/// `Err` naming `name` unless every value is finite.
pub fn finite(name: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(CoreError::param(
            name,
            format!("entry {i} is {} (must be finite)", values[i]),
        )),
    }
}

/// `Err` unless `len == expected`.
pub fn length(name: &str, len: usize, expected: usize, what: &str) -> Result<()> {
    if len == expected {
        Ok(())
    } else {
        Err(CoreError::param(
            name,
            format!("has length {len}, expected {expected} ({what})"),
        ))
    }
}

/// Flatten a list of rows that must all have length `cols`.
pub fn flatten_rows(name: &str, rows: &[Vec<f64>], cols: usize) -> Result<Vec<f64>> {
    let mut out = Vec::with_capacity(rows.len() * cols);
    for (i, row) in rows.iter().enumerate() {
        if row.len() != cols {
            return Err(CoreError::param(
                format!("{name}[{i}]"),
                format!("has length {}, expected {cols}", row.len()),
            ));
        }
        out.extend_from_slice(row);
    }
    finite(name, &out)?;
    Ok(out)
}

/// Flatten a square `n x n` matrix given as rows.
pub fn square(name: &str, rows: &[Vec<f64>], n: usize) -> Result<Vec<f64>> {
    if rows.len() != n {
        return Err(CoreError::param(
            name,
            format!("has {} rows, expected {n}", rows.len()),
        ));
    }
    flatten_rows(name, rows, n)
}

pub fn to_dmatrix(rows: usize, cols: usize, row_major: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, row_major)
}

/// Relative margin of the definiteness tests: `A + Aᵀ` counts as negative definite when the
/// largest eigenvalue of its rescaled symmetric part is below `−DEFINITE_RTOL` times that part's
/// largest `|entry|`. Eigenvalues are computed to about `d·ε` of that entry, so a margin of 1e-12
/// keeps the verdict out of rounding noise (the learners' margins are many orders larger).
pub const DEFINITE_RTOL: f64 = 1e-12;
/// A matrix to invert must have `σ_min > COND_RTOL · σ_max`.
pub const COND_RTOL: f64 = 1e-12;

/// The power of two `p` with `p ≤ max |v| < 2p` (1 for an empty or all-zero slice, and for a
/// subnormal maximum the smallest normal power of two). Dividing by `p` is exact in floating
/// point (barring underflow of entries far below the maximum) and cannot overflow.
pub fn pow2_scale(values: &[f64]) -> f64 {
    let m = values.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    if m == 0.0 || !m.is_finite() {
        return 1.0;
    }
    let exp_bits = (m.to_bits() >> 52) & 0x7ff;
    if exp_bits == 0 {
        f64::MIN_POSITIVE
    } else {
        f64::from_bits(exp_bits << 52)
    }
}

/// Largest eigenvalue of the symmetric part `(M + Mᵀ)/2` of a square row-major matrix, relative to
/// the largest `|entry|` of that part (0 when the part is zero). Scale-safe: `M` is divided by a
/// power of two before `M + Mᵀ` is formed (so it cannot overflow) and the symmetric part again
/// before the eigen solve. `None` when any intermediate is not finite (e.g. a non-finite entry),
/// never a NaN that a comparison would silently pass.
pub fn max_sym_eigenvalue(n: usize, m: &[f64]) -> Option<f64> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let p = pow2_scale(m);
    let mut s = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            s[i * n + j] = 0.5 * (m[i * n + j] / p + m[j * n + i] / p);
        }
    }
    let q = pow2_scale(&s);
    let smax = s.iter().fold(0.0f64, |a, v| a.max(v.abs())) / q;
    if smax == 0.0 {
        return Some(0.0);
    }
    let sm = DMatrix::from_row_slice(n, n, &s) / q;
    let eig = sm.symmetric_eigenvalues();
    let mut lam = f64::NEG_INFINITY;
    for &e in eig.iter() {
        if !e.is_finite() {
            return None;
        }
        lam = lam.max(e);
    }
    let rel = lam / smax;
    rel.is_finite().then_some(rel)
}

/// `Err` unless `M + Mᵀ` is negative definite: the largest eigenvalue of the rescaled symmetric
/// part is below `−DEFINITE_RTOL` times its largest entry (see [`max_sym_eigenvalue`]).
pub fn negative_definite(name: &str, n: usize, m: &[f64]) -> Result<()> {
    finite(name, m)?;
    match max_sym_eigenvalue(n, m) {
        Some(lam) if lam < -DEFINITE_RTOL => Ok(()),
        Some(lam) => Err(CoreError::param(
            name,
            format!(
                "A + Aᵀ is not negative definite (largest eigenvalue of the rescaled symmetric part is {lam:.6e} of its largest entry, must be below -{DEFINITE_RTOL:e}); the DS would not be stable"
            ),
        )),
        None => Err(CoreError::param(name, "the eigenvalues of A + Aᵀ are not finite, so stability cannot be checked")),
    }
}

/// Euclidean norm without overflow or underflow (scaled by the largest `|entry|`).
pub fn safe_norm(v: &[f64]) -> f64 {
    let m = v.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    let mut s = 0.0;
    for x in v {
        let t = x / m;
        s += t * t;
    }
    m * s.sqrt()
}

/// The goal of a modulated model's base, or `Err` naming `base` when it has none: a general GMR
/// (or a speed limit over one) is an unconstrained regressor with no equilibrium, and the
/// modulation theorems (Ahonen 2018, Theorem 2.21; Kronander et al. 2015) assume a stable base.
pub fn stable_base_goal<'a>(goal: Option<&'a [f64]>, base_type: &str) -> Result<&'a [f64]> {
    goal.ok_or_else(|| {
        CoreError::param(
            "base",
            format!("is a {base_type} model without a goal (a general GMR claims no stability); the base must be a stable DS (linear, seds, diffeomorphic, lmds, speed_modulated or speed_limited over one)"),
        )
    })
}

/// Relative tolerance of [`goal_of_base`]: a composite's goal may differ from its base's by this
/// much relative to their largest `|entry|` (rounding of the same point through a computation).
pub const GOAL_RTOL: f64 = 1e-12;

/// `Err` naming `name` unless `goal` equals `base_goal` to [`GOAL_RTOL`]: a modulated DS keeps its
/// base's equilibrium, so a different declared goal would be false (and, with a brake radius,
/// would add a second equilibrium). Returns the base's goal, which the caller stores.
pub fn goal_of_base(name: &str, goal: &[f64], base_goal: &[f64]) -> Result<Vec<f64>> {
    length(
        name,
        goal.len(),
        base_goal.len(),
        "the dimension of the base",
    )?;
    let size = goal
        .iter()
        .chain(base_goal)
        .fold(0.0f64, |s, v| s.max(v.abs()));
    let gap = goal
        .iter()
        .zip(base_goal)
        .fold(0.0f64, |s, (a, b)| s.max((a - b).abs()));
    if gap <= GOAL_RTOL * size {
        Ok(base_goal.to_vec())
    } else {
        Err(CoreError::param(
            name,
            format!(
                "is {goal:?}, but the base's equilibrium is {base_goal:?} (difference {gap:.3e}); a modulated DS keeps its base's goal, so omit it or give the base's"
            ),
        ))
    }
}

/// Cholesky factor of a symmetric positive definite matrix. Returns the lower factor (row-major,
/// full `n x n` storage) and `log det`. Symmetry is checked to a relative `1e-9`.
pub fn cholesky(name: &str, n: usize, m: &[f64]) -> Result<(Vec<f64>, f64)> {
    finite(name, m)?;
    let scale = m
        .iter()
        .fold(0.0f64, |s, v| s.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    for i in 0..n {
        for j in 0..i {
            if (m[i * n + j] - m[j * n + i]).abs() > 1e-9 * scale {
                return Err(CoreError::param(
                    name,
                    format!(
                        "is not symmetric (entry [{i}][{j}] = {} but [{j}][{i}] = {})",
                        m[i * n + j],
                        m[j * n + i]
                    ),
                ));
            }
        }
    }
    let a = to_dmatrix(n, n, m);
    let ch = a.cholesky().ok_or_else(|| {
        CoreError::param(
            name,
            "is not positive definite (Cholesky factorisation failed)",
        )
    })?;
    let l = ch.l();
    let mut out = vec![0.0; n * n];
    let mut logdet = 0.0;
    for i in 0..n {
        let dii = l[(i, i)];
        if !(dii > 0.0) || !dii.is_finite() {
            return Err(CoreError::param(
                name,
                "is not positive definite (non-positive Cholesky pivot)",
            ));
        }
        logdet += 2.0 * dii.ln();
        for j in 0..=i {
            out[i * n + j] = l[(i, j)];
        }
    }
    if !logdet.is_finite()
        || out.iter().any(|v| !v.is_finite())
        || out.iter().step_by(n + 1).any(|d| !(1.0 / d).is_finite())
    {
        return Err(CoreError::param(
            name,
            format!("its Cholesky factor or log-determinant ({logdet:e}) is not finite in f64"),
        ));
    }
    Ok((out, logdet))
}

/// Inverse of a square row-major matrix, checking its conditioning on the matrix rescaled by a
/// power of two (so huge or tiny but well-conditioned matrices pass, and no intermediate
/// overflows); `Err` when the inverse is not finite.
pub fn inverse(name: &str, n: usize, m: &[f64]) -> Result<Vec<f64>> {
    finite(name, m)?;
    let p = pow2_scale(m);
    let a = to_dmatrix(n, n, m) / p;
    let sv = a.clone().singular_values();
    let smax = sv.iter().cloned().fold(0.0, f64::max);
    let smin = sv.iter().cloned().fold(f64::INFINITY, f64::min);
    if sv.iter().any(|v| !v.is_finite()) || !(smin > COND_RTOL * smax) {
        return Err(CoreError::param(name, format!("is singular or ill-conditioned (rescaled singular values {smin:.3e} .. {smax:.3e})")));
    }
    let inv = a
        .try_inverse()
        .ok_or_else(|| CoreError::param(name, "is not invertible"))?;
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = inv[(i, j)] / p;
        }
    }
    if out.iter().any(|v| !v.is_finite()) {
        return Err(CoreError::param(
            name,
            "its inverse overflows (the matrix is too small to invert in f64)",
        ));
    }
    Ok(out)
}

/// `true` when the row-major square matrix is exactly the identity.
pub fn is_identity(n: usize, m: &[f64]) -> bool {
    (0..n).all(|i| (0..n).all(|j| m[i * n + j] == if i == j { 1.0 } else { 0.0 }))
}

pub fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

pub fn rows_of(n_rows: usize, n_cols: usize, flat: &[f64]) -> Vec<Vec<f64>> {
    (0..n_rows)
        .map(|i| flat[i * n_cols..(i + 1) * n_cols].to_vec())
        .collect()
}

/// `y = M x` for a row-major `rows x cols` matrix.
#[inline(always)]
pub fn matvec(rows: usize, cols: usize, m: &[f64], x: &[f64], y: &mut [f64]) {
    for i in 0..rows {
        let row = &m[i * cols..(i + 1) * cols];
        let mut s = 0.0;
        for j in 0..cols {
            s += row[j] * x[j];
        }
        y[i] = s;
    }
}

#[inline(always)]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for i in 0..a.len() {
        s += a[i] * b[i];
    }
    s
}

#[inline(always)]
pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// A JSON value walked only to reject duplicate object keys (nothing is stored but each object's
/// keys while it is read). `serde_json` keeps the last of duplicate keys silently, so a file with
/// two `"type"` or `"a"` fields would mean whatever its last one says; model files must not.
/// Inside the top-level `"model"` it also requires every `"type"` and `"kind"` tag to be a
/// string: serde reads a nested tag from a number as the variant's index (`"type": 0` would be a
/// `linear` model), which no writer produces.
pub struct NoDuplicateKeys;

impl<'de> serde::Deserialize<'de> for NoDuplicateKeys {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        serde::de::DeserializeSeed::deserialize(
            Walk {
                depth: 0,
                in_model: false,
            },
            d,
        )?;
        Ok(NoDuplicateKeys)
    }
}

#[derive(Clone, Copy)]
struct Walk {
    depth: usize,
    in_model: bool,
}

impl<'de> serde::de::DeserializeSeed<'de> for Walk {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

/// A tag value that must be a JSON string.
struct Tag<'a>(&'a str);

impl<'de> serde::de::DeserializeSeed<'de> for Tag<'_> {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> serde::de::Visitor<'de> for Tag<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "a string for \"{}\"", self.0)
    }
    fn visit_str<E>(self, _: &str) -> std::result::Result<(), E> {
        Ok(())
    }
}

impl<'de> serde::de::Visitor<'de> for Walk {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_none<E>(self) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<(), A::Error> {
        let inner = Walk {
            depth: self.depth + 1,
            ..self
        };
        while seq.next_element_seed(inner)?.is_some() {}
        Ok(())
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(
        self,
        mut map: A,
    ) -> std::result::Result<(), A::Error> {
        let mut seen = std::collections::HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            if seen.contains(&key) {
                return Err(serde::de::Error::custom(format!("duplicate key {key:?}")));
            }
            if self.in_model && (key == "type" || key == "kind") {
                map.next_value_seed(Tag(&key))?;
            } else {
                let in_model = self.in_model || (self.depth == 0 && key == "model");
                map.next_value_seed(Walk {
                    depth: self.depth + 1,
                    in_model,
                })?;
            }
            seen.insert(key);
        }
        Ok(())
    }
}
