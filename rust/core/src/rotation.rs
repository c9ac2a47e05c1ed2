//! Rotations for LMDS: the 2-D rotation by an angle and Rodrigues' closed form of `exp([ω]×)`
//! (Ahonen 2018, Eq. 3.62; e.g. Murray, Li & Sastry, "A Mathematical Introduction to Robotic
//! Manipulation", 1994, Eq. 2.14).

/// Below this angle Rodrigues' coefficients come from their Taylor series.
pub const SERIES_THRESHOLD: f64 = 1e-4;

/// `(a, b)` with `exp([ω]×) = I + a [ω]× + b [ω]×²`, `a = sin θ/θ`, `b = (1 − cos θ)/θ²`.
#[inline(always)]
pub fn rodrigues_coefficients(theta: f64) -> (f64, f64) {
    if theta < SERIES_THRESHOLD {
        let t2 = theta * theta;
        (
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
        )
    } else {
        let h = 0.5 * theta;
        let sh = h.sin() / h;
        (theta.sin() / theta, 0.5 * sh * sh)
    }
}

/// `R(φ)` as a row-major 2x2 matrix.
pub fn matrix_from_angle(phi: f64) -> [f64; 4] {
    let (s, c) = phi.sin_cos();
    [c, -s, s, c]
}

/// Above this angle Rodrigues' formula is evaluated with the unit axis (`θ²` and the coefficients
/// `a`, `b` would overflow or underflow).
pub const LARGE_ANGLE: f64 = 1e150;

/// Overflow-safe `θ = ‖ω‖` and the unit axis `u = ω/θ` (for `θ > 0`).
fn angle_axis(w: &[f64]) -> (f64, [f64; 3]) {
    let m = w[0].abs().max(w[1].abs()).max(w[2].abs());
    if m == 0.0 {
        return (0.0, [0.0; 3]);
    }
    let v = [w[0] / m, w[1] / m, w[2] / m];
    let r = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (m * r, [v[0] / r, v[1] / r, v[2] / r])
}

/// `exp(θ[u]×) = I + sin θ [u]× + (1 − cos θ)(u uᵀ − I)` for a unit axis `u` (the large-angle path).
#[cold]
fn matrix_from_unit_axis(theta: f64, u: &[f64; 3]) -> [f64; 9] {
    let (s, c) = theta.sin_cos();
    let k = [0.0, -u[2], u[1], u[2], 0.0, -u[0], -u[1], u[0], 0.0];
    let mut r = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            let delta = if i == j { 1.0 } else { 0.0 };
            r[i * 3 + j] = delta + s * k[i * 3 + j] + (1.0 - c) * (u[i] * u[j] - delta);
        }
    }
    r
}

/// `exp([ω]×)` as a row-major 3x3 matrix. For `‖ω‖ > LARGE_ANGLE` (where `θ²` overflows from
/// about `1.3e154`) the unit-axis form is used, with `θ = ‖ω‖` computed without overflow, so the
/// result is a rotation for every finite `ω`.
pub fn matrix_from_compact_axis_angle(w: &[f64; 3]) -> [f64; 9] {
    let theta = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    if !(theta <= LARGE_ANGLE) {
        let (theta, u) = angle_axis(w);
        return matrix_from_unit_axis(theta, &u);
    }
    let (a, b) = rodrigues_coefficients(theta);
    // [ω]× and [ω]×² = ω ωᵀ − θ² I
    let k = [0.0, -w[2], w[1], w[2], 0.0, -w[0], -w[1], w[0], 0.0];
    let mut r = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            let k2 = w[i] * w[j] - if i == j { theta * theta } else { 0.0 };
            r[i * 3 + j] = if i == j { 1.0 } else { 0.0 } + a * k[i * 3 + j] + b * k2;
        }
    }
    r
}

/// `out = R(φ) f` in 2-D.
#[inline(always)]
pub fn rotate_2d(phi: f64, f: &[f64], out: &mut [f64]) {
    let (s, c) = phi.sin_cos();
    out[0] = c * f[0] - s * f[1];
    out[1] = s * f[0] + c * f[1];
}

/// `out = exp([ω]×) f = f + a (ω × f) + b ω × (ω × f)` in 3-D, without forming the matrix.
#[inline(always)]
pub fn rotate_3d(w: &[f64], f: &[f64], out: &mut [f64]) {
    let theta = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    if !(theta <= LARGE_ANGLE) {
        let (theta, u) = angle_axis(w);
        let r = matrix_from_unit_axis(theta, &u);
        for i in 0..3 {
            out[i] = r[i * 3] * f[0] + r[i * 3 + 1] * f[1] + r[i * 3 + 2] * f[2];
        }
        return;
    }
    let (a, b) = rodrigues_coefficients(theta);
    let c1 = [
        w[1] * f[2] - w[2] * f[1],
        w[2] * f[0] - w[0] * f[2],
        w[0] * f[1] - w[1] * f[0],
    ];
    let c2 = [
        w[1] * c1[2] - w[2] * c1[1],
        w[2] * c1[0] - w[0] * c1[2],
        w[0] * c1[1] - w[1] * c1[0],
    ];
    for i in 0..3 {
        out[i] = f[i] + a * c1[i] + b * c2[i];
    }
}
