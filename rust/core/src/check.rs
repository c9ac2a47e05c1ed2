//! Validation and construction-time linear algebra. Nothing here runs in a hot path.

use crate::error::{CoreError, Result};
use nalgebra::DMatrix;

/// `Err` naming `name` unless every value is finite.
pub fn finite(name: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(CoreError::param(name, format!("entry {i} is {} (must be finite)", values[i]))),
    }
}

/// `Err` unless `len == expected`.
pub fn length(name: &str, len: usize, expected: usize, what: &str) -> Result<()> {
    if len == expected {
        Ok(())
    } else {
        Err(CoreError::param(name, format!("has length {len}, expected {expected} ({what})")))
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
        return Err(CoreError::param(name, format!("has {} rows, expected {n}", rows.len())));
    }
    flatten_rows(name, rows, n)
}

pub fn to_dmatrix(rows: usize, cols: usize, row_major: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, row_major)
}

/// Largest eigenvalue of the symmetric part `(M + Mᵀ)/2` of a square row-major matrix.
pub fn max_sym_eigenvalue(n: usize, m: &[f64]) -> f64 {
    let a = to_dmatrix(n, n, m);
    let s = (&a + a.transpose()) * 0.5;
    s.symmetric_eigenvalues().iter().cloned().fold(f64::NEG_INFINITY, f64::max)
}

/// `Err` unless `M + Mᵀ` is negative definite (largest eigenvalue of the symmetric part `< 0`).
pub fn negative_definite(name: &str, n: usize, m: &[f64]) -> Result<()> {
    let lam = max_sym_eigenvalue(n, m);
    if lam < 0.0 {
        Ok(())
    } else {
        Err(CoreError::param(
            name,
            format!("A + Aᵀ is not negative definite (largest eigenvalue of the symmetric part is {lam:.6e}); the DS would not be stable"),
        ))
    }
}

/// Cholesky factor of a symmetric positive definite matrix. Returns the lower factor (row-major,
/// full `n x n` storage) and `log det`. Symmetry is checked to a relative `1e-9`.
pub fn cholesky(name: &str, n: usize, m: &[f64]) -> Result<(Vec<f64>, f64)> {
    let scale = m.iter().fold(0.0f64, |s, v| s.max(v.abs())).max(f64::MIN_POSITIVE);
    for i in 0..n {
        for j in 0..i {
            if (m[i * n + j] - m[j * n + i]).abs() > 1e-9 * scale {
                return Err(CoreError::param(name, format!("is not symmetric (entry [{i}][{j}] = {} but [{j}][{i}] = {})", m[i * n + j], m[j * n + i])));
            }
        }
    }
    let a = to_dmatrix(n, n, m);
    let ch = a.cholesky().ok_or_else(|| CoreError::param(name, "is not positive definite (Cholesky factorisation failed)"))?;
    let l = ch.l();
    let mut out = vec![0.0; n * n];
    let mut logdet = 0.0;
    for i in 0..n {
        let dii = l[(i, i)];
        if !(dii > 0.0) || !dii.is_finite() {
            return Err(CoreError::param(name, "is not positive definite (non-positive Cholesky pivot)"));
        }
        logdet += 2.0 * dii.ln();
        for j in 0..=i {
            out[i * n + j] = l[(i, j)];
        }
    }
    Ok((out, logdet))
}

/// Inverse of a square row-major matrix, checking its conditioning.
pub fn inverse(name: &str, n: usize, m: &[f64]) -> Result<Vec<f64>> {
    let a = to_dmatrix(n, n, m);
    let sv = a.clone().singular_values();
    let smax = sv.iter().cloned().fold(0.0, f64::max);
    let smin = sv.iter().cloned().fold(f64::INFINITY, f64::min);
    if !(smin > 1e-12 * smax) {
        return Err(CoreError::param(name, format!("is singular or ill-conditioned (singular values {smin:.3e} .. {smax:.3e})")));
    }
    let inv = a.try_inverse().ok_or_else(|| CoreError::param(name, "is not invertible"))?;
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = inv[(i, j)];
        }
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
    (0..n_rows).map(|i| flat[i * n_cols..(i + 1) * n_cols].to_vec()).collect()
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
