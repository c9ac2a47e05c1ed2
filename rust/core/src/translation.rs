//! Local translations and their chains (Ahonen 2018, Def. 3.33–3.39, Eq. 3.34–3.50; Perrin &
//! Schlehüser-Caissier, "Fast diffeomorphic matching to learn globally asymptotically stable
//! nonlinear dynamical systems", Systems & Control Letters 96, 2016).
//!
//! `ψ(x) = x + k(x) v`, `k(x) = exp(−ρ²‖x − p‖²)`, invertible when `ρ‖v‖ < e^{1/2}/√2` (3.43).
//! The inverse is `x + r v` where `r ∈ [−1, 0)` solves `h(r) = r + k(x + r v) = 0` (3.45); the
//! root is found by Newton (3.46) safeguarded by a bracket with a bisection fallback.
//!
//! # Skipping translations, exactly
//!
//! A translation far from the point adds `k v` with `k = exp(−e)`, `e = ρ²‖y − p‖²`, tiny but
//! not zero, so its support is not compact in floating point. The fast paths
//! ([`Chain::forward_into`], [`Chain::inverse_into`], [`Chain::inverse_recording_sparse`] with
//! [`Chain::jvp_recorded_sparse`], used by the diffeomorphic DS) skip the exponential and the
//! Newton solve only where the full evaluation provably leaves every entry unchanged, so they
//! are bit-identical to the `*_full` twins (`tests/chain_skip.rs` compares them bit for bit):
//!
//! 1. *Rounding.* If every `y_i` is normal and nonzero with binary exponent at least `E`
//!    (`|y_i| ≥ 2^E`), the gap from `y_i` to either neighbouring double is at least `2^(E−53)`
//!    (the smaller gap, below a power of two), so `fl(y_i + δ) = y_i`, sign included, whenever
//!    `|δ| < 2^(E−54)`. A zero or subnormal entry disables the test for that point (`+0 + δ`
//!    is `δ`, and `−0 + 0` is `+0`): then only an exponent past the underflow (`e > 746`, where
//!    every path adds nothing) is skipped.
//! 2. *Forward and inverse.* With `max_i |v_i| < 2^V` (precomputed) and `e > (V + 55 − E) ln 2`
//!    the exact `exp(−e) |v_i| < 2^(E−55)`; the computed `fl(exp(−e))` (libm, within an ulp)
//!    times `v_i`, rounded, is below twice that, `2^(E−54)`. On the way back the inverse
//!    coefficient is `r = −fl(exp(−e))` exactly once `e > 40` ([`inverse_coefficient`]'s
//!    small-kernel branch, `exp(−40) < 1e-17`), so the same bound covers `y + r v`; a skip there
//!    also requires `e > 40`.
//! 3. *Jacobian-vector product.* Re-walking forward, the full path adds `k v` to `y` (bound 2,
//!    tested against the current `y`) and `−2ρ²k ((y − p)·w) v` to `w`. With `|(y − p)·w| <
//!    2^(E_dw+1)`, the smallest exponent `E_w` of the entries of `w` and `G = 2ρ² max|v_i|`,
//!    `e > ln G + (E_dw − E_w + 56) ln 2` gives an exact increment below `2^(E_w−55)` and a
//!    rounded one below `2^(E_w−54)`. A translation skipped on the way back that fails either
//!    test has its kernel value `fl(exp(−e))` recomputed from the recorded `e` and applied, as
//!    the full path does.
//!
//! 4. *The walk back with the Jacobian* ([`Chain::inverse_jacobian_into`], the diffeomorphic
//!    DS's path): a solve is skipped under the test of 2, and the skipped translation's factor
//!    of `J_Φ` is still applied with the full walk's kernel value, so the product is the full
//!    walk's bit for bit as well. That kernel value `k₀` is `fl(exp(−e))` or, where the previous
//!    solve moved the exponent by `|δ| ≤ 1/32`, `fl(exp(−e₀))·e^{−δ}` by `exp_small` (below):
//!    within a few ulps of `exp(−e)`, which the margin of 2 (a factor 2) covers; both walks form
//!    it the same way, and the full walk's root there is `−k₀`.
//!
//! The margins (one binary order of magnitude each) dwarf the few roundings involved. The
//! tests are a comparison of `e` with a precomputed threshold plus a per-point bias that is
//! refreshed only when the point moves.
//!
//! # The diffeomorphic DS's single walk
//!
//! `f = −J_Φ(y) B y` with `y = Φ⁻¹(z)` needs the inverse (a chain of dependent 1-D solves,
//! each an exponential away from the next) and `J_Φ` at the inverse's end. The previous path
//! recorded each solve's kernel value and walked forward a second time for the product with
//! `w = −B y`; [`Chain::inverse_jacobian_into`] instead multiplies the factors `J_ψj` into a
//! `d × d` product as the walk back produces them (rank-one updates that run beside the
//! solves) and solves most far translations by a series without a second exponential
//! ([`inverse_coefficient`]). What remains on the chain of dependent operations from one root
//! to the next is kept short:
//!
//! * the next translation's exponent and `β` are formed beside the current solve at the old
//!   `y` and expanded in its root `r` (`e = e₀ + r(ξ + r ρ_n²‖v‖²)`, two fused multiply-adds;
//!   formed directly from the new `y` where the expansion would cancel), and its kernel value
//!   `exp(−e₀)` at the old `y` likewise, carried over as `exp_small(−δ, exp(−e₀))` when the root
//!   moves the exponent by `|δ| ≤ 1/32` (the translation after a skipped or far one);
//! * above `k₀ = 10⁻³`, Halley's first step is a rational function of `k₀` and the root follows
//!   from one exponential at that step by the inverse series of `h` ([`halley_root`]), a few
//!   fused multiply-adds where Halley's second step needed a division.

use crate::check;
use crate::error::{CoreError, Result};
use serde::{Deserialize, Serialize};

/// The invertibility bound `e^{1/2}/√2` of Eq. 3.43.
pub const INVERTIBILITY_BOUND: f64 = 1.165_821_990_798_562;
const MAX_ITER: usize = 100;
const STEP_TOL: f64 = 1e-13;
const RESIDUAL_TOL: f64 = 1e-12;
const EXP_UNDERFLOW: f64 = 746.0;

/// Below this kernel value the root is `−k(x)` to full precision (the correction is `O(k²)`).
const SMALL_KERNEL: f64 = 1e-17;
/// A Halley step shorter than this is the last one: Halley's iteration converges cubically, so
/// the error after it is `O(step³)`, far below 1e-12.
const FINAL_STEP: f64 = 1e-5;
/// Below this kernel value one Halley step from `r = 0` is final: `r* = −k − 2ρ²b k² + O(k³)` and
/// the step matches the first two terms, so its error is below `(2ρ²b)² k³ ≈ 1e-13` here.
const ONE_STEP_KERNEL: f64 = 1e-5;

/// Below the kernel value `10⁻³` (above this exponent, `ln 10³`) the root is the Lagrange series
/// [`lagrange_root`] to degree 8 (no further exponential, no division); above it, Halley's
/// iteration. The solver tells the branches apart by the exponent, which the walk back has four
/// operations before the kernel value (`exp_small`), so that a mispredicted branch is known
/// earlier; the kernel value on either side of the boundary is within rounding of `10⁻³`.
const SERIES_EXPONENT: f64 = 6.907_755_278_982_137;
/// [`SMALL_KERNEL`] as an exponent, `−ln 10⁻¹⁷` (tested on the exponent likewise).
const SMALL_EXPONENT: f64 = 39.143_946_580_898_78;

/// Solve `h(r) = r + exp(−ρ²(a + 2 r b + r² c)) = 0` on `[−1, 0]`, where `a = ‖x − p‖²`,
/// `b = (x − p)·v`, `c = ‖v‖²` (Eq. 3.45).
///
/// With `k₀ = exp(−ρ²a)`, `β = 2ρ²b`, `γ = ρ²c`, the root is `r = −u` where
/// `u = k₀ exp(βu − γu²)`. Below `k₀ = 10⁻³` it is the Lagrange series of `u` in `k₀`
/// ([`lagrange_root`], truncation error below 3e-18); otherwise Halley's iteration
/// (Newton's method (3.46) with the second derivative, cubically convergent) starts from
/// `r = 0`, with the exponent at `r` formed as `ρ²a + r (β + r γ)`. A step that leaves the
/// bracket `[lo, hi]` (kept from the sign of `h`) falls back to Newton, and a Newton step that
/// leaves it to bisection, so the iteration always converges. It stops after a Halley step
/// shorter than 1e-5 (the error is then `O(1e-15)`); if it has to bisect, it stops when the
/// bracket is narrower than 1e-13 and reports an error unless the residual is below 1e-12.
/// Above `k₀ = 10⁻³` the second Halley step is the inverse series of [`halley_root`] where its
/// terms fall fast enough (else the loop goes on). [`inverse_coefficient_previous`] is the
/// solver before the Lagrange series (Halley from `r = 0` at every kernel value); they agree to
/// about 1e-15.
#[inline(always)]
pub fn inverse_coefficient(a: f64, b: f64, c: f64, rho2: f64) -> Result<f64> {
    solve_exponent(rho2 * a, 2.0 * rho2 * b, rho2 * c)
}

/// [`inverse_coefficient`] from `e₀ = ρ²a`, `β = 2ρ²b`, `γ = ρ²c` (the walk forms them
/// directly): the same branches, with Halley's second step replaced by the inverse series of
/// [`halley_root`].
#[inline(always)]
fn solve_exponent(e0: f64, beta: f64, gamma: f64) -> Result<f64> {
    if e0 > EXP_UNDERFLOW {
        // k(x) == 0 in f64: the root is 0 to the last bit.
        return Ok(0.0);
    }
    solve_kernel(e0, (-e0).exp(), beta, gamma)
}

/// [`solve_exponent`] with the kernel value `k₀ ≈ exp(−e₀)` given (the walk back forms it from
/// the previous translation's, [`exp_small`]); `e₀ ≤ 746`.
#[inline(always)]
fn solve_kernel(e0: f64, k0: f64, beta: f64, gamma: f64) -> Result<f64> {
    if e0 > SMALL_EXPONENT {
        return Ok(-k0);
    }
    if e0 > SERIES_EXPONENT {
        return Ok(-lagrange_root(k0, beta, gamma));
    }
    halley_root(e0, k0, beta, gamma)
}

/// Above this `|δ|` the walk back evaluates the next kernel value `exp(−e)` afresh; below it as
/// `exp_small(−δ, exp(−e₀))` from the exponential at the old point (`e = e₀ + δ`).
const SMALL_SHIFT: f64 = 1.0 / 32.0;

/// `k · exp(x)` for `|x| ≤ 1/32` by the Taylor polynomial of `exp` to degree 8 with its
/// coefficients scaled by `k` (Estrin's scheme): the remainder is below `(1/32)⁹/9! < 8e-20`
/// relative, the evaluation's rounding about an ulp. `k` (the kernel value at the old point) is
/// known long before `x` (the shift of the exponent by the current root), so the scaled
/// coefficients are formed off the chain of dependent operations, and the result is four fused
/// multiply-adds deep in `x`, where the polynomial then the product with `k` were six.
#[inline(always)]
fn exp_small(x: f64, k: f64) -> f64 {
    let x2 = x * x;
    let x4 = x2 * x2;
    let p01 = x.mul_add(k, k);
    let p23 = x.mul_add(k * (1.0 / 6.0), k * 0.5);
    let p45 = x.mul_add(k * (1.0 / 120.0), k * (1.0 / 24.0));
    let p67 = x.mul_add(k * (1.0 / 5040.0), k * (1.0 / 720.0));
    let p03 = x2.mul_add(p23, p01);
    let p47 = x2.mul_add(p67, p45);
    let p48 = x4.mul_add(k * (1.0 / 40320.0), p47);
    x4.mul_add(p48, p03)
}

/// The root `u` of `u = k₀ exp(βu − γu²)` as its Lagrange series (Lagrange–Bürmann inversion:
/// `u = Σₙ kₙ k₀ⁿ`, `kₙ = (1/n!) dⁿ⁻¹/dwⁿ⁻¹ e^{n(βw − γw²)}` at `w = 0`) to degree 8.
///
/// Remainder: by Cauchy's estimate on `|w| = s`, `|kₙ| ≤ (s/n) Mⁿ` with
/// `M = e^{|β|s + γs²}/s`. At the caller's `k₀ < 10⁻³` the exponent `ρ²a` exceeds 6.9, and
/// `|β| = 2ρ²|b| ≤ 2√(ρ²a)·√γ` with `γ = ρ²‖v‖² < e/2` (the invertibility bound 3.43), so at
/// `k₀ = 10⁻³` `|β| ≤ 6.14`; with `s = 1/|β|`, `M k₀ ≤ 0.018` and the terms past degree 8 sum
/// to less than `(s/9)(M k₀)⁹/(1 − M k₀) < 3e-18` (smaller still for smaller `k₀`, where
/// `M k₀` falls). The polynomial is evaluated by Estrin's scheme in fused multiply-adds.
#[inline(always)]
fn lagrange_root(k0: f64, beta: f64, gamma: f64) -> f64 {
    let (b2, g2) = (beta * beta, gamma * gamma);
    let c3 = 1.5f64.mul_add(b2, -gamma);
    let c4 = beta * (8.0 / 3.0f64).mul_add(b2, -4.0 * gamma);
    let c5 = (125.0 / 24.0 * b2).mul_add(b2, (-12.5 * b2).mul_add(gamma, 2.5 * g2));
    let c6 = beta * (10.8 * b2).mul_add(b2, (-36.0 * b2).mul_add(gamma, 18.0 * g2));
    let c7 = (16807.0 / 720.0 * b2).mul_add(
        b2 * b2,
        (-2401.0 / 24.0 * b2).mul_add(
            b2 * gamma,
            (343.0 / 4.0 * b2).mul_add(g2, -49.0 / 6.0 * g2 * gamma),
        ),
    );
    let c8 = beta
        * (16384.0 / 315.0 * b2).mul_add(
            b2 * b2,
            (-4096.0 / 15.0 * b2).mul_add(
                b2 * gamma,
                (1024.0 / 3.0 * b2).mul_add(g2, -256.0 / 3.0 * g2 * gamma),
            ),
        );
    let x2 = k0 * k0;
    let q0 = beta.mul_add(k0, 1.0);
    let q1 = c4.mul_add(k0, c3);
    let q2 = c6.mul_add(k0, c5);
    let q3 = c8.mul_add(k0, c7);
    let p = q3.mul_add(x2, q2).mul_add(x2 * x2, q1.mul_add(x2, q0));
    k0 * p
}

/// Accept the inverse series of [`halley_root`] when `|h/G₁|·(1 + |g/G₁|)` (the Newton step
/// times the scale of the series' coefficient ratios) is at most this; the neglected terms fall
/// like its sixth power: at 1e-2 the solver's worst error over the test's 200 000 random
/// problems is 6e-12, at 1e-3 it is the rounding of the rest of the solver (1.6e-15), so the
/// truncation there is of order 1e-18.
const SERIES_STEP: f64 = 1e-3;
/// ... and when `|G₁| = 1 − m g` (the slope `h'` at the first iterate) is at least this (near the
/// invertibility bound the slope falls towards 0 and the series' radius with it).
const SERIES_SLOPE: f64 = 0.125;

/// The root of `h(r) = r + exp(−(e₀ + r(β + rγ)))` on `[−1, 0]` for `k₀ = exp(−e₀) ≥ 10⁻³`.
///
/// 1. Halley's first step from `r = 0` (`h = k₀`, `h' = 1 − βk₀`, `h'' = k₀(β² − 2γ)`) as one
///    rational function of `k₀`, its coefficients formed while `k₀`'s exponential runs:
///    `r₁ = −2k₀(1 − βk₀) / (2 − 4βk₀ + (β² + 2γ)k₀²)`.
/// 2. One exponential at `r₁`, `K = exp(−(e₀ + r₁(β + r₁γ)))`, `h = r₁ + K`, and the root as the
///    inverse series in `h`: with `m = −r₁`, `g = β + 2γr₁` and `s = r − r₁`,
///    `h(r₁ + s) = 0` is `h = G(s) = (m − s) exp(gs + γs²) − m` (exact: the exponent at `r₁ + s`
///    is the one at `r₁` plus `gs + γs²`), so `s = G⁻¹(h)`, whose Taylor coefficients
///    `b₁ … b₅` follow from those of `G` by series reversion (`Gₙ = m eₙ − eₙ₋₁`, `eₙ` those of
///    `exp(gs + γs²)`). All of them are formed while the exponential runs (one division, for
///    `1/G₁`, off the chain of dependent operations); after it `r = r₁ + h(b₁ + h(b₂ + …))` is a
///    few fused multiply-adds, where Halley's second step needed a division. It is accepted when
///    `|h/G₁|(1 + |g/G₁|) ≤ 10⁻³` ([`SERIES_STEP`]) and `|G₁| ≥ 1/8`; otherwise (and when step 1
///    leaves the bracket) the safeguarded iteration continues from `r₁` ([`halley_loop`]).
#[inline(always)]
fn halley_root(e0: f64, k0: f64, beta: f64, gamma: f64) -> Result<f64> {
    let two_gamma = 2.0 * gamma;
    let hp0 = (-beta).mul_add(k0, 1.0);
    let den0 = beta
        .mul_add(beta, two_gamma)
        .mul_add(k0, -4.0 * beta)
        .mul_add(k0, 2.0);
    let r1 = -(2.0 * k0 * hp0) / den0;
    if !(hp0 > 0.0 && r1 > -1.0 && r1 < 0.0) {
        return halley_loop(e0, k0, beta, gamma, false, (-1.0, 0.0), (0.0, k0));
    }
    let kr = (-r1.mul_add(r1.mul_add(gamma, beta), e0)).exp();
    // the inverse series' coefficients (independent of kr)
    let m = -r1;
    let g = two_gamma.mul_add(r1, beta);
    let g2 = g * g;
    let ex2 = 0.5f64.mul_add(g2, gamma);
    // products with the reciprocals of the factorials (a division by a literal is a division:
    // the divider stays free for r₁ and 1/G₁)
    let ex3 = g * g2.mul_add(1.0 / 6.0, gamma);
    let ex4 = (0.5 * gamma).mul_add(gamma + g2, g2 * g2 * (1.0 / 24.0));
    let ex5 = g * (0.5 * gamma).mul_add(gamma, g2 * g2.mul_add(1.0 / 120.0, (1.0 / 6.0) * gamma));
    let c1 = m.mul_add(g, -1.0);
    let c2 = m.mul_add(ex2, -g);
    let c3 = m.mul_add(ex3, -ex2);
    let c4 = m.mul_add(ex4, -ex3);
    let c5 = m.mul_add(ex5, -ex4);
    let i1 = 1.0 / c1;
    let (i2, c12, c22) = (i1 * i1, c1 * c1, c2 * c2);
    let i3 = i2 * i1;
    let i5 = i3 * i2;
    let i7 = i5 * i2;
    let i9 = i7 * i2;
    let b2 = -c2 * i3;
    let b3 = 2.0f64.mul_add(c22, -c1 * c3) * i5;
    let b4 = (5.0 * c1 * c2).mul_add(c3, (-c12).mul_add(c4, -5.0 * c22 * c2)) * i7;
    let b5 = (6.0 * c12 * c2).mul_add(
        c4,
        (3.0 * c12).mul_add(
            c3 * c3,
            (14.0 * c22).mul_add(c22, (-c12 * c1).mul_add(c5, -21.0 * c1 * c22 * c3)),
        ),
    ) * i9;
    // r = r₁ + b₁h + … + b₅h⁵ (b₁ = 1/G₁) by Estrin's scheme: three operations deep in h
    let h = r1 + kr;
    let h2 = h * h;
    let q0 = h.mul_add(i1, r1);
    let q1 = h.mul_add(b3, b2);
    let q2 = h.mul_add(b5, b4);
    let r = (h2 * h2).mul_add(q2, h2.mul_add(q1, q0));
    if (h * i1).abs() * (1.0 + (g * i1).abs()) <= SERIES_STEP
        && c1 <= -SERIES_SLOPE
        && r > -1.0
        && r < 0.0
    {
        return Ok(r);
    }
    // as before the series: Halley's iteration goes on from r₁ (h(0) = k₀ > 0: hi = 0)
    halley_loop(e0, k0, beta, gamma, false, (-1.0, 0.0), (r1, kr))
}

/// The safeguarded Halley iteration from `(r, k(r))` in the bracket `[lo, hi]` (a step that
/// leaves the bracket falls back to Newton, a Newton step that leaves it to bisection; the
/// bracket is kept from the sign of `h`). It stops after a Halley step shorter than 1e-5 (the
/// error is then `O(1e-15)`); if it has to bisect, it stops when the bracket is narrower than
/// 1e-13 and reports an error unless the residual is below 1e-12. With `first` the iteration
/// starts at `r = 0` with Halley's first step as the rational function of `k₀` of
/// [`halley_root`] (the solver of 446c230).
#[inline(always)]
fn halley_loop(
    e0: f64,
    k0: f64,
    beta: f64,
    gamma: f64,
    first: bool,
    (mut lo, mut hi): (f64, f64),
    (mut r, mut kr): (f64, f64),
) -> Result<f64> {
    let two_gamma = 2.0 * gamma;
    if first {
        let hp0 = (-beta).mul_add(k0, 1.0);
        let den0 = beta
            .mul_add(beta, two_gamma)
            .mul_add(k0, -4.0 * beta)
            .mul_add(k0, 2.0);
        let r1 = -(2.0 * k0 * hp0) / den0;
        if hp0 > 0.0 && r1 > -1.0 && r1 < 0.0 {
            hi = 0.0; // h(0) = k₀ > 0
            r = r1;
            kr = (-r.mul_add(r.mul_add(gamma, beta), e0)).exp();
        }
    }
    for _ in 0..MAX_ITER {
        let h = r + kr;
        if h > 0.0 {
            hi = r;
        } else if h < 0.0 {
            lo = r;
        } else {
            return Ok(r);
        }
        let g = two_gamma.mul_add(r, beta);
        let hp = (-g).mul_add(kr, 1.0);
        let hpp = kr * g.mul_add(g, -two_gamma);
        let halley = r - 2.0 * h * hp / (2.0 * hp).mul_add(hp, -(h * hpp));
        if hp > 0.0 && halley > lo && halley < hi {
            if (halley - r).abs() <= FINAL_STEP {
                return Ok(halley);
            }
            r = halley;
        } else {
            let newton = r - h / hp;
            r = if hp > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo <= STEP_TOL {
                break;
            }
        }
        kr = (-r.mul_add(r.mul_add(gamma, beta), e0)).exp();
    }
    let res = r + (-r.mul_add(r.mul_add(gamma, beta), e0)).exp();
    if res.abs() <= RESIDUAL_TOL {
        return Ok(r);
    }
    Err(CoreError::Convergence {
        what: "local translation inverse".into(),
        reason: format!(
            "no root to {RESIDUAL_TOL:e} within {MAX_ITER} iterations (bracket [{lo}, {hi}])"
        ),
    })
}

/// The solver of [`inverse_coefficient`] before the Lagrange series (the "before" path of the
/// benchmarks and its parity tests): Halley's iteration from `r = 0` at every kernel value,
/// one step final below `k₀ = 10⁻⁵`.
#[doc(hidden)]
#[inline]
pub fn inverse_coefficient_previous(a: f64, b: f64, c: f64, rho2: f64) -> Result<f64> {
    let e0 = rho2 * a;
    if e0 > EXP_UNDERFLOW {
        // k(x) == 0 in f64: the root is 0 to the last bit.
        return Ok(0.0);
    }
    let k0 = (-e0).exp();
    if k0 < SMALL_KERNEL {
        return Ok(-k0);
    }
    let two_rho2 = 2.0 * rho2;
    let (mut lo, mut hi) = (-1.0f64, 0.0f64);
    let (mut r, mut kr) = (0.0f64, k0);
    for _ in 0..MAX_ITER {
        let h = r + kr;
        if h > 0.0 {
            hi = r;
        } else if h < 0.0 {
            lo = r;
        } else {
            return Ok(r);
        }
        let g = two_rho2 * (b + r * c);
        let hp = 1.0 - g * kr;
        let hpp = kr * (g * g - two_rho2 * c);
        let halley = r - 2.0 * h * hp / (2.0 * hp * hp - h * hpp);
        if hp > 0.0 && halley > lo && halley < hi {
            let step = (halley - r).abs();
            if step <= FINAL_STEP || (r == 0.0 && k0 < ONE_STEP_KERNEL) {
                return Ok(halley);
            }
            r = halley;
        } else {
            let newton = r - h / hp;
            r = if hp > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo <= STEP_TOL {
                break;
            }
        }
        kr = (-rho2 * (a + r * (2.0 * b + r * c)).max(0.0)).exp();
    }
    let res = r + (-rho2 * (a + r * (2.0 * b + r * c)).max(0.0)).exp();
    if res.abs() <= RESIDUAL_TOL {
        return Ok(r);
    }
    Err(CoreError::Convergence {
        what: "local translation inverse".into(),
        reason: format!(
            "no root to {RESIDUAL_TOL:e} within {MAX_ITER} iterations (bracket [{lo}, {hi}])"
        ),
    })
}

/// [`inverse_coefficient`], or [`inverse_coefficient_previous`] for `PREV`.
#[inline(always)]
fn coefficient<const PREV: bool>(a: f64, b: f64, c: f64, rho2: f64) -> Result<f64> {
    if PREV {
        inverse_coefficient_previous(a, b, c, rho2)
    } else {
        inverse_coefficient(a, b, c, rho2)
    }
}

/// Parameters of one local translation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TranslationSpec {
    pub center: Vec<f64>,
    pub vector: Vec<f64>,
    pub rho: f64,
}

/// Parameters of a chain `Φ = ψ_K ∘ … ∘ ψ_1` (row `j` of each array is translation `j + 1`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainSpec {
    pub centers: Vec<Vec<f64>>,
    pub vectors: Vec<Vec<f64>>,
    pub rhos: Vec<f64>,
}

/// A chain of local translations, stored as flat arrays (translation-major) for cache locality.
/// An empty chain is the identity.
#[derive(Debug, Clone)]
pub struct Chain {
    d: usize,
    k: usize,
    centers: Vec<f64>,
    vectors: Vec<f64>,
    rhos: Vec<f64>,
    rho2: Vec<f64>,
    vv: Vec<f64>,
    /// Skip thresholds (see [`Chain::can_skip`]): `(V_j + 55) ln 2`, `max_i |v_ji| < 2^V_j`.
    skip_y: Vec<f64>,
    /// `ln(2ρ_j² max_i |v_ji|) + 56 ln 2`, for the Jacobian-vector product's `w` update.
    skip_w: Vec<f64>,
    /// `γ_j = ρ_j²‖v_j‖²`.
    gamma: Vec<f64>,
    /// `ρ_{j−1}²‖v_j‖²` and `2ρ_{j−1}² v_j·v_{j−1}` (0 for `j = 0`): the walk back's expansion of
    /// the next translation's exponent and `β` in the current root ([`Chain::expanded_terms`]).
    next_vv: Vec<f64>,
    next_vw: Vec<f64>,
}

/// The walk back takes the next translation's exponent from the expansion in the current root
/// ([`Chain::expanded_terms`]) while the expansion's magnitude is at most this multiple of
/// `max(e, 1)`, so its rounding stays within a few ulps of the direct form's.
const EXPANSION_SPREAD: f64 = 4.0;

/// `ln 2`.
const LN2: f64 = std::f64::consts::LN_2;
/// Above this exponent `ρ²‖y − p‖²` the inverse coefficient is exactly `−exp(−e)` (or 0):
/// `exp(−40) ≈ 4.2e-18 < SMALL_KERNEL`.
const SKIP_MIN_EXPONENT: f64 = 40.0;

/// Unbiased binary exponent `E` of `|v|` for a normal `v` (`2^E ≤ |v| < 2^(E+1)`); `None` for
/// zero and subnormals.
#[inline(always)]
fn binary_exponent(v: f64) -> Option<i32> {
    let field = ((v.to_bits() >> 52) & 0x7ff) as i32;
    if field == 0 {
        None
    } else {
        Some(field - 1023)
    }
}

/// `−E ln 2` with `E` the smallest binary exponent over the entries of `y`, so that
/// `|y_i| ≥ 2^E` for every `i`; `+∞` when an entry is zero or subnormal (then only an exact
/// zero increment leaves it unchanged, and the relative skip test below never passes).
#[inline(always)]
fn exponent_bias(y: &[f64]) -> f64 {
    let mut field = 0x7ffu64;
    for v in y {
        field = field.min((v.to_bits() >> 52) & 0x7ff);
    }
    if field == 0 {
        f64::INFINITY
    } else {
        -((field as i32 - 1023) as f64) * LN2
    }
}

fn check_bound(name: &str, rho: f64, v: &[f64]) -> Result<()> {
    if !(rho > 0.0) || !rho.is_finite() {
        return Err(CoreError::param(
            name,
            format!("rho = {rho} (must be positive and finite)"),
        ));
    }
    // ρ² and ‖v‖² are precomputed and used by every evaluation: both must be finite, and ρ² > 0.
    if !(rho * rho > 0.0) || !(rho * rho).is_finite() {
        return Err(CoreError::param(
            name,
            format!("rho = {rho:e}: rho² is not a positive finite f64"),
        ));
    }
    if !check::dot(v, v).is_finite() {
        return Err(CoreError::param(name, "|v|² overflows f64"));
    }
    // ‖v‖ scaled by its largest entry, so neither overflow nor underflow hides a violation.
    let prod = rho * check::safe_norm(v);
    if !(prod < INVERTIBILITY_BOUND) {
        return Err(CoreError::param(
            name,
            format!("rho*|v| = {prod:.6} violates the invertibility bound rho*|v| < e^(1/2)/sqrt(2) = {INVERTIBILITY_BOUND:.6} (Eq. 3.43)"),
        ));
    }
    Ok(())
}

impl Chain {
    /// Build from a spec; `dim` is required so that an empty chain still has a dimension.
    pub fn new(spec: &ChainSpec, dim: usize) -> Result<Self> {
        let k = spec.rhos.len();
        if dim == 0 {
            return Err(CoreError::param("dim", "must be at least 1"));
        }
        check::length("centers", spec.centers.len(), k, "one center per rho")?;
        check::length("vectors", spec.vectors.len(), k, "one vector per rho")?;
        let centers = check::flatten_rows("centers", &spec.centers, dim)?;
        let vectors = check::flatten_rows("vectors", &spec.vectors, dim)?;
        check::finite("rhos", &spec.rhos)?;
        for j in 0..k {
            check_bound(
                &format!("translation {j}"),
                spec.rhos[j],
                &vectors[j * dim..(j + 1) * dim],
            )?;
        }
        let rho2: Vec<f64> = spec.rhos.iter().map(|r| r * r).collect();
        let vv: Vec<f64> = (0..k)
            .map(|j| {
                check::dot(
                    &vectors[j * dim..(j + 1) * dim],
                    &vectors[j * dim..(j + 1) * dim],
                )
            })
            .collect();
        let (mut skip_y, mut skip_w) = (Vec::with_capacity(k), Vec::with_capacity(k));
        for j in 0..k {
            let vmax = vectors[j * dim..(j + 1) * dim]
                .iter()
                .fold(0.0f64, |m, v| m.max(v.abs()));
            if vmax == 0.0 {
                // ψ_j is the identity, but `y + 0·v` turns −0 into +0: never skipped (−∞ + ∞
                // is NaN, and the comparison with NaN is false).
                skip_y.push(f64::NEG_INFINITY);
                skip_w.push(f64::NEG_INFINITY);
                continue;
            }
            // vmax < 2^V: V = E + 1 for a normal vmax, −1022 for a subnormal one.
            let v_exp = binary_exponent(vmax).map_or(-1022, |e| e + 1);
            skip_y.push(f64::from(v_exp + 55) * LN2);
            let g: f64 = 2.0 * spec.rhos[j] * spec.rhos[j] * vmax;
            skip_w.push(g.ln() + 56.0 * LN2);
        }
        let gamma: Vec<f64> = (0..k).map(|j| rho2[j] * vv[j]).collect();
        let (mut next_vv, mut next_vw) = (vec![0.0; k], vec![0.0; k]);
        for j in 1..k {
            let (v, vn) = (
                &vectors[j * dim..(j + 1) * dim],
                &vectors[(j - 1) * dim..j * dim],
            );
            next_vv[j] = rho2[j - 1] * vv[j];
            next_vw[j] = 2.0 * rho2[j - 1] * check::dot(v, vn);
        }
        Ok(Chain {
            d: dim,
            k,
            centers,
            vectors,
            rhos: spec.rhos.clone(),
            rho2,
            vv,
            skip_y,
            skip_w,
            gamma,
            next_vv,
            next_vw,
        })
    }

    pub fn from_translation(t: &TranslationSpec) -> Result<Self> {
        let d = t.center.len();
        check::length("vector", t.vector.len(), d, "the length of center")?;
        let spec = ChainSpec {
            centers: vec![t.center.clone()],
            vectors: vec![t.vector.clone()],
            rhos: vec![t.rho],
        };
        Chain::new(&spec, d).map_err(|e| match e {
            CoreError::InvalidParameter { name, reason } => {
                let name = match name.as_str() {
                    "centers" | "centers[0]" => "center".to_string(),
                    "vectors" | "vectors[0]" => "vector".to_string(),
                    "rhos" | "translation 0" => "rho".to_string(),
                    _ => name,
                };
                CoreError::InvalidParameter { name, reason }
            }
            other => other,
        })
    }

    pub fn spec(&self) -> ChainSpec {
        ChainSpec {
            centers: check::rows_of(self.k, self.d, &self.centers),
            vectors: check::rows_of(self.k, self.d, &self.vectors),
            rhos: self.rhos.clone(),
        }
    }
    pub fn dim(&self) -> usize {
        self.d
    }
    pub fn len(&self) -> usize {
        self.k
    }
    pub fn is_empty(&self) -> bool {
        self.k == 0
    }
    /// Largest `ρ_j‖v_j‖` over the chain (0 for an empty chain).
    pub fn max_bound_ratio(&self) -> f64 {
        (0..self.k)
            .map(|j| self.rhos[j] * self.vv[j].sqrt())
            .fold(0.0, f64::max)
    }

    #[inline(always)]
    fn kernel_at(&self, j: usize, y: &[f64]) -> f64 {
        let p = &self.centers[j * self.d..(j + 1) * self.d];
        let mut a = 0.0;
        for i in 0..self.d {
            let t = y[i] - p[i];
            a += t * t;
        }
        let e = self.rho2[j] * a;
        if e > EXP_UNDERFLOW {
            0.0
        } else {
            (-e).exp()
        }
    }

    /// `y ← ψ_j(y)` in place.
    #[inline(always)]
    fn apply(&self, j: usize, y: &mut [f64]) {
        let kk = self.kernel_at(j, y);
        if kk != 0.0 {
            let v = &self.vectors[j * self.d..(j + 1) * self.d];
            for i in 0..self.d {
                y[i] += kk * v[i];
            }
        }
    }

    /// True when adding `k v_j` to `y`, with `k = fl(exp(−e))` (or `−r` of the inverse, equal to
    /// it for `e > 40`), cannot change any entry of `y`; `bias = exponent_bias(y)`.
    ///
    /// The exact argument (module documentation, "Skipping translations"): let `E` be the smallest
    /// binary exponent of the entries of `y` (all normal and nonzero, else `bias = +∞` and the
    /// test fails), so the gap from each `y_i` to either neighbouring double is at least
    /// `2^(E−53)`; an increment `|δ| < 2^(E−54)` (half of it) therefore rounds back to `y_i`
    /// under round-to-nearest, sign included. With `max_i |v_i| < 2^V` and
    /// `e > (V + 55 − E) ln 2` the exact `exp(−e) |v_i| < 2^(E−55)`; the computed `fl(exp(−e))`
    /// (within an ulp) and the rounded product stay below twice that, `2^(E−54)`.
    #[inline(always)]
    fn can_skip(&self, j: usize, e: f64, bias: f64) -> bool {
        e > self.skip_y[j] + bias
    }

    /// `y ← ψ_j(y)` skipping the exponential when [`Chain::can_skip`] proves it changes nothing;
    /// returns whether `y` may have changed.
    #[inline(always)]
    fn apply_sparse(&self, j: usize, y: &mut [f64], bias: f64) -> bool {
        let d = self.d;
        let p = &self.centers[j * d..(j + 1) * d];
        let mut a = 0.0;
        for i in 0..d {
            let t = y[i] - p[i];
            a += t * t;
        }
        let e = self.rho2[j] * a;
        if e > EXP_UNDERFLOW || self.can_skip(j, e, bias) {
            return false;
        }
        let kk = (-e).exp();
        let v = &self.vectors[j * d..(j + 1) * d];
        for i in 0..d {
            y[i] += kk * v[i];
        }
        true
    }

    /// `(a, b) = (‖y − p_j‖², (y − p_j)·v_j)`.
    #[inline(always)]
    fn inverse_terms(&self, j: usize, y: &[f64]) -> (f64, f64) {
        let d = self.d;
        let p = &self.centers[j * d..(j + 1) * d];
        let v = &self.vectors[j * d..(j + 1) * d];
        let (mut a, mut b) = (0.0, 0.0);
        for i in 0..d {
            let t = y[i] - p[i];
            a += t * t;
            b += t * v[i];
        }
        (a, b)
    }

    /// `y ← ψ_j⁻¹(y)` in place; returns the coefficient `r` (so `k_j(ψ_j⁻¹(y)) = −r`).
    #[inline(always)]
    pub fn inverse_step(&self, j: usize, y: &mut [f64]) -> Result<f64> {
        let (a, b) = self.inverse_terms(j, y);
        let r = inverse_coefficient(a, b, self.vv[j], self.rho2[j])?;
        self.shift(j, y, r);
        Ok(r)
    }

    /// `y ← y + r v_j` (nothing for `r = 0`, as every path does).
    #[inline(always)]
    fn shift(&self, j: usize, y: &mut [f64], r: f64) {
        if r != 0.0 {
            let v = &self.vectors[j * self.d..(j + 1) * self.d];
            for i in 0..self.d {
                y[i] += r * v[i];
            }
        }
    }

    /// One step of the inverse walk that skips the Newton solve where it cannot change `y`.
    /// Returns the coefficient to record: `−r ∈ [0, 1]` when solved, `−e < 0` (the exponent
    /// `e = ρ²‖y − p‖² > 40`) when skipped; `bias` is updated when `y` changes.
    #[inline(always)]
    fn inverse_step_sparse<const PREV: bool>(
        &self,
        j: usize,
        y: &mut [f64],
        bias: &mut f64,
    ) -> Result<f64> {
        let (a, b) = self.inverse_terms(j, y);
        let e = self.rho2[j] * a;
        if e > SKIP_MIN_EXPONENT && self.can_skip(j, e, *bias) {
            // The full path returns r = −fl(exp(−e)) here (or 0 past the underflow) and adds
            // r v to y, which leaves y unchanged (`can_skip`).
            return Ok(-e);
        }
        let r = coefficient::<PREV>(a, b, self.vv[j], self.rho2[j])?;
        if r != 0.0 {
            self.shift(j, y, r);
            *bias = exponent_bias(y);
        }
        Ok(-r)
    }

    /// `out = Φ(x)`, skipping the translations that cannot change the point (bit-identical to
    /// [`Chain::forward_into_full`]).
    pub fn forward_into(&self, x: &[f64], out: &mut [f64]) {
        out.copy_from_slice(x);
        let mut bias = exponent_bias(out);
        for j in 0..self.k {
            if self.apply_sparse(j, out, bias) {
                bias = exponent_bias(out);
            }
        }
    }

    /// `out = Φ(x)` evaluating every translation (the reference for [`Chain::forward_into`]).
    #[doc(hidden)]
    pub fn forward_into_full(&self, x: &[f64], out: &mut [f64]) {
        out.copy_from_slice(x);
        for j in 0..self.k {
            self.apply(j, out);
        }
    }

    /// `out = Φ⁻¹(x)` (3.35), inverting the translations in reverse order and skipping those
    /// that cannot change the point (bit-identical to [`Chain::inverse_into_full`]).
    pub fn inverse_into(&self, x: &[f64], out: &mut [f64]) -> Result<()> {
        out.copy_from_slice(x);
        let mut bias = exponent_bias(out);
        for j in (0..self.k).rev() {
            self.inverse_step_sparse::<false>(j, out, &mut bias)?;
        }
        Ok(())
    }

    /// `out = Φ⁻¹(x)` solving every translation's inverse (the reference for
    /// [`Chain::inverse_into`]).
    #[doc(hidden)]
    pub fn inverse_into_full(&self, x: &[f64], out: &mut [f64]) -> Result<()> {
        out.copy_from_slice(x);
        for j in (0..self.k).rev() {
            self.inverse_step(j, out)?;
        }
        Ok(())
    }

    /// `out = Φ⁻¹(x)`, recording each translation's coefficient: `coef[j] = k_j(y_{j−1})`, the
    /// kernel value of translation `j` at its own input on the way forward from `out`. Every
    /// translation is solved; [`Chain::inverse_recording_sparse`] is the fast twin.
    #[inline]
    pub fn inverse_recording(&self, x: &[f64], out: &mut [f64], coef: &mut [f64]) -> Result<()> {
        out.copy_from_slice(x);
        for j in (0..self.k).rev() {
            coef[j] = -self.inverse_step(j, out)?;
        }
        Ok(())
    }

    /// [`Chain::inverse_recording`] skipping the translations that cannot change the point:
    /// `out` is bit-identical, and `coef[j]` is the kernel value where the translation was
    /// solved and `−e_j < 0` (its exponent `ρ_j²‖y − p_j‖²`) where it was skipped. Such a
    /// record is only meaningful to [`Chain::jvp_recorded_sparse`].
    ///
    /// Dimensions 2 and 3 take a path with the point in a fixed-size array and the loops over
    /// its entries unrolled at compile time (no bounds checks in the walk); the arithmetic is
    /// that of [`Chain::inverse_recording_sparse_generic`] operation for operation, so the two
    /// agree bit for bit (`tests/chain_skip.rs`).
    #[inline]
    pub fn inverse_recording_sparse(
        &self,
        x: &[f64],
        out: &mut [f64],
        coef: &mut [f64],
    ) -> Result<()> {
        match self.d {
            2 => self.inverse_recording_sparse_fixed::<2, false>(x, out, coef),
            3 => self.inverse_recording_sparse_fixed::<3, false>(x, out, coef),
            _ => self.inverse_recording_sparse_with::<false>(x, out, coef),
        }
    }

    /// [`Chain::inverse_recording_sparse`] on the solver before the Lagrange series
    /// ([`inverse_coefficient_previous`]): the walk of the diffeomorphic DS's previous path
    /// ([`crate::DiffeoDs::eval_previous`], the "before" of the benchmarks).
    #[doc(hidden)]
    #[inline]
    pub fn inverse_recording_sparse_previous(
        &self,
        x: &[f64],
        out: &mut [f64],
        coef: &mut [f64],
    ) -> Result<()> {
        match self.d {
            2 => self.inverse_recording_sparse_fixed::<2, true>(x, out, coef),
            3 => self.inverse_recording_sparse_fixed::<3, true>(x, out, coef),
            _ => self.inverse_recording_sparse_with::<true>(x, out, coef),
        }
    }

    /// [`Chain::inverse_recording_sparse`] for any dimension (the path of dimensions other than
    /// 2 and 3, and the reference of their fixed-size twin).
    #[doc(hidden)]
    #[inline]
    pub fn inverse_recording_sparse_generic(
        &self,
        x: &[f64],
        out: &mut [f64],
        coef: &mut [f64],
    ) -> Result<()> {
        self.inverse_recording_sparse_with::<false>(x, out, coef)
    }

    #[inline(always)]
    fn inverse_recording_sparse_with<const PREV: bool>(
        &self,
        x: &[f64],
        out: &mut [f64],
        coef: &mut [f64],
    ) -> Result<()> {
        out.copy_from_slice(x);
        let mut bias = exponent_bias(out);
        for j in (0..self.k).rev() {
            coef[j] = self.inverse_step_sparse::<PREV>(j, out, &mut bias)?;
        }
        Ok(())
    }

    /// [`Chain::inverse_recording_sparse_generic`] with `d = D` known at compile time: the same
    /// steps as [`Chain::inverse_step_sparse`] in the same order.
    #[inline(always)]
    fn inverse_recording_sparse_fixed<const D: usize, const PREV: bool>(
        &self,
        x: &[f64],
        out: &mut [f64],
        coef: &mut [f64],
    ) -> Result<()> {
        let mut y: [f64; D] = x[..D].try_into().expect("x has length d");
        let mut bias = exponent_bias(&y);
        let coef = &mut coef[..self.k];
        let walk = self
            .centers
            .chunks_exact(D)
            .zip(self.vectors.chunks_exact(D))
            .zip(self.rho2.iter().zip(&self.vv))
            .zip(self.skip_y.iter().zip(coef.iter_mut()))
            .rev();
        for (((p, v), (&rho2, &vv)), (&skip_y, c)) in walk {
            let (mut a, mut b) = (0.0, 0.0);
            for i in 0..D {
                let t = y[i] - p[i];
                a += t * t;
                b += t * v[i];
            }
            let e = rho2 * a;
            if e > SKIP_MIN_EXPONENT && e > skip_y + bias {
                *c = -e; // skipped: `can_skip` (see `inverse_step_sparse`)
                continue;
            }
            let r = coefficient::<PREV>(a, b, vv, rho2)?;
            if r != 0.0 {
                for i in 0..D {
                    y[i] += r * v[i];
                }
                bias = exponent_bias(&y);
            }
            *c = -r;
        }
        out[..D].copy_from_slice(&y);
        Ok(())
    }

    /// [`Chain::jvp_in_place`] with the kernel values known from [`Chain::inverse_recording`]
    /// (no exponential is evaluated): `w ← J_Φ(y_0) w`, `y ← Φ(y_0)`.
    #[inline]
    pub fn jvp_recorded(&self, y: &mut [f64], w: &mut [f64], coef: &[f64]) {
        for j in 0..self.k {
            let kk = coef[j];
            if kk == 0.0 {
                continue;
            }
            let dw = self.dot_shifted(j, y, w);
            self.jvp_update(j, y, w, kk, dw);
        }
    }

    /// `(y − p_j)·w`.
    #[inline(always)]
    fn dot_shifted(&self, j: usize, y: &[f64], w: &[f64]) -> f64 {
        let p = &self.centers[j * self.d..(j + 1) * self.d];
        let mut dw = 0.0;
        for i in 0..self.d {
            dw += (y[i] - p[i]) * w[i];
        }
        dw
    }

    /// `w ← J_ψj(y) w = w − 2ρ²k ((y − p)·w) v`, `y ← y + k v`.
    #[inline(always)]
    fn jvp_update(&self, j: usize, y: &mut [f64], w: &mut [f64], kk: f64, dw: f64) {
        let v = &self.vectors[j * self.d..(j + 1) * self.d];
        let s = -2.0 * self.rho2[j] * kk * dw;
        for i in 0..self.d {
            w[i] += s * v[i];
            y[i] += kk * v[i];
        }
    }

    /// [`Chain::jvp_recorded`] for a record of [`Chain::inverse_recording_sparse`]: `y` and `w`
    /// end bit-identical to the full pair's. A translation skipped on the way back (`coef[j] =
    /// −e < 0`) is skipped again when neither update can change `y` or `w`: for `y` the test of
    /// [`Chain::can_skip`]; for `w` the increment `|2ρ² k ((y − p)·w) v_i|` is below half the
    /// gap around every `w_i` when `e > ln(2ρ² max|v|) + (E_dw − E_w + 56) ln 2` (`E_dw`, `E_w`:
    /// binary exponents of `|(y − p)·w|` and of the smallest `|w_i|`). Otherwise the kernel
    /// value the full path recorded, `fl(exp(−e))`, is recomputed and applied.
    ///
    /// Dimensions 2 and 3 take a fixed-size path with the same arithmetic (bit-identical to
    /// [`Chain::jvp_recorded_sparse_generic`]).
    #[inline]
    pub fn jvp_recorded_sparse(&self, y: &mut [f64], w: &mut [f64], coef: &[f64]) {
        match self.d {
            2 => self.jvp_recorded_sparse_fixed::<2>(y, w, coef),
            3 => self.jvp_recorded_sparse_fixed::<3>(y, w, coef),
            _ => self.jvp_recorded_sparse_generic(y, w, coef),
        }
    }

    /// [`Chain::jvp_recorded_sparse_generic`] with `d = D` known at compile time: the same
    /// steps in the same order.
    #[inline(always)]
    fn jvp_recorded_sparse_fixed<const D: usize>(
        &self,
        y_out: &mut [f64],
        w_out: &mut [f64],
        coef: &[f64],
    ) {
        let mut y: [f64; D] = y_out[..D].try_into().expect("y has length d");
        let mut w: [f64; D] = w_out[..D].try_into().expect("w has length d");
        let mut ybias = exponent_bias(&y);
        let mut wbias = exponent_bias(&w);
        let walk = self
            .centers
            .chunks_exact(D)
            .zip(self.vectors.chunks_exact(D))
            .zip(self.rho2.iter().zip(&coef[..self.k]))
            .zip(self.skip_y.iter().zip(&self.skip_w));
        for (((p, v), (&rho2, &c)), (&skip_y, &skip_w)) in walk {
            let mut kk = c;
            if kk == 0.0 {
                continue;
            }
            let mut dw = 0.0;
            for i in 0..D {
                dw += (y[i] - p[i]) * w[i];
            }
            if kk < 0.0 {
                let e = -kk;
                let dw_exp = binary_exponent(dw).unwrap_or(-1023);
                if e > skip_y + ybias && e > skip_w + f64::from(dw_exp) * LN2 + wbias {
                    continue;
                }
                if e > EXP_UNDERFLOW {
                    continue;
                }
                kk = (-e).exp();
            }
            let s = -2.0 * rho2 * kk * dw;
            for i in 0..D {
                w[i] += s * v[i];
                y[i] += kk * v[i];
            }
            ybias = exponent_bias(&y);
            wbias = exponent_bias(&w);
        }
        y_out[..D].copy_from_slice(&y);
        w_out[..D].copy_from_slice(&w);
    }

    /// [`Chain::jvp_recorded_sparse`] for any dimension (the path of dimensions other than 2
    /// and 3, and the reference of their fixed-size twin).
    #[doc(hidden)]
    #[inline]
    pub fn jvp_recorded_sparse_generic(&self, y: &mut [f64], w: &mut [f64], coef: &[f64]) {
        let mut ybias = exponent_bias(y);
        let mut wbias = exponent_bias(w);
        for j in 0..self.k {
            let mut kk = coef[j];
            if kk == 0.0 {
                continue;
            }
            let dw = self.dot_shifted(j, y, w);
            if kk < 0.0 {
                let e = -kk;
                // |dw| < 2^(E_dw + 1); a zero or subnormal dw is below 2^(−1022).
                let dw_exp = binary_exponent(dw).unwrap_or(-1023);
                if self.can_skip(j, e, ybias)
                    && e > self.skip_w[j] + f64::from(dw_exp) * LN2 + wbias
                {
                    continue;
                }
                if e > EXP_UNDERFLOW {
                    continue; // the full path's coefficient is exactly 0
                }
                kk = (-e).exp();
            }
            self.jvp_update(j, y, w, kk, dw);
            ybias = exponent_bias(y);
            wbias = exponent_bias(w);
        }
    }

    /// `y = Φ⁻¹(x)` (3.35) and `jac = J_Φ(y)` (row-major `d × d`, the product (3.38)) in one
    /// walk back through the chain, skipping the translations that cannot change the point:
    /// bit-identical to [`Chain::inverse_jacobian_into_full`]. Scratch: `2d` (used for
    /// dimensions other than 2 and 3).
    ///
    /// Going back from `y_K = x`, translation `j` gives `y_{j−1} = ψ_j⁻¹(y_j)` and its kernel
    /// value there, `k_j = −r_j`; its factor `J_ψj(y_{j−1}) = I − 2ρ_j² k_j v_j (y_{j−1} − p_j)ᵀ`
    /// multiplies the product from the right, `J ← J J_ψj(y_{j−1})` (a rank-one update), so
    /// after translation 1 it is `J_ψK ⋯ J_ψ1 = J_Φ(y_0)`. The product does not lie on the
    /// walk's chain of dependent solves, so it costs little time, and no second walk forward is
    /// needed. A translation skipped on the way back (`y` provably unchanged, as in
    /// [`Chain::inverse_into`]) still contributes its factor with the kernel value the full walk
    /// records there, `fl(exp(−e))` (`e = ρ²‖y − p‖² > 40`; nothing past the underflow).
    ///
    /// On a CPU with AVX2 and FMA the walk is compiled for them (runtime check); the values are
    /// the same either way (`f64::mul_add` rounds once on both paths).
    pub fn inverse_jacobian_into(
        &self,
        x: &[f64],
        y: &mut [f64],
        jac: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        self.inverse_jacobian_dispatch::<true>(x, y, jac, scratch)
    }

    /// [`Chain::inverse_jacobian_into`] solving every translation (its reference).
    #[doc(hidden)]
    pub fn inverse_jacobian_into_full(
        &self,
        x: &[f64],
        y: &mut [f64],
        jac: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        self.inverse_jacobian_dispatch::<false>(x, y, jac, scratch)
    }

    /// [`Chain::inverse_jacobian_into`] on the walk for any dimension (the path of dimensions
    /// other than 2 and 3, and the reference of their fixed-size twin), without the AVX2 path.
    #[doc(hidden)]
    pub fn inverse_jacobian_into_generic(
        &self,
        x: &[f64],
        y: &mut [f64],
        jac: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        self.inverse_jacobian_generic::<true>(x, y, jac, scratch)
    }

    /// [`Chain::inverse_jacobian_into`] without the AVX2 dispatch (the path of CPUs without
    /// AVX2 and FMA, where `f64::mul_add` is the library's fused multiply-add): the same values
    /// bit for bit (`tests/chain_skip.rs`).
    #[doc(hidden)]
    pub fn inverse_jacobian_into_portable(
        &self,
        x: &[f64],
        y: &mut [f64],
        jac: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        self.inverse_jacobian_walk::<true>(x, y, jac, scratch)
    }

    #[inline(always)]
    fn inverse_jacobian_dispatch<const SPARSE: bool>(
        &self,
        x: &[f64],
        y: &mut [f64],
        jac: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the one requirement of calling a `#[target_feature(enable = "avx2,fma")]`
            // function is that the CPU running it has those features, checked just above.
            #[allow(unsafe_code)]
            return unsafe { self.inverse_jacobian_avx2::<SPARSE>(x, y, jac, scratch) };
        }
        self.inverse_jacobian_walk::<SPARSE>(x, y, jac, scratch)
    }

    /// The walk compiled for AVX2 + FMA (the caller checks the CPU).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn inverse_jacobian_avx2<const SPARSE: bool>(
        &self,
        x: &[f64],
        y: &mut [f64],
        jac: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        self.inverse_jacobian_walk::<SPARSE>(x, y, jac, scratch)
    }

    #[inline(always)]
    fn inverse_jacobian_walk<const SPARSE: bool>(
        &self,
        x: &[f64],
        y: &mut [f64],
        jac: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        match self.d {
            2 => self.inverse_jacobian_fixed::<2, SPARSE>(x, y, jac),
            3 => self.inverse_jacobian_fixed::<3, SPARSE>(x, y, jac),
            _ => self.inverse_jacobian_generic::<SPARSE>(x, y, jac, scratch),
        }
    }

    /// One translation of the walk back: the kernel value of translation `j` at its input and
    /// whether some entry of `y` changed, from its exponent `e = ρ²‖y − p‖²`, the kernel value
    /// `k₀ ≈ exp(−e)` the walk formed for it (within a few ulps) and `β = 2ρ²(y − p)·v`. Solved
    /// (`y ← y + r v`, `k = −r`) unless `SPARSE` and [`Chain::can_skip`] proves that the full
    /// walk's `y + r v` (with `r = −k₀` for `e > 40`) leaves every entry unchanged; then
    /// `k = k₀`, the full walk's value, and `y` is unchanged on both walks (past the underflow
    /// `k = 0` on both).
    #[inline(always)]
    fn back_step<const SPARSE: bool>(
        (e, k0, beta): (f64, f64, f64),
        (gamma, skip_y): (f64, f64),
        bias: f64,
        y: &mut [f64],
        v: &[f64],
    ) -> Result<(f64, bool)> {
        if e > EXP_UNDERFLOW {
            return Ok((0.0, false)); // k == 0 in f64: r = 0 on both walks
        }
        if SPARSE && e > SKIP_MIN_EXPONENT && e > skip_y + bias {
            return Ok((k0, false));
        }
        let r = solve_kernel(e, k0, beta, gamma)?;
        let mut moved = false;
        if r != 0.0 {
            for i in 0..y.len() {
                let yi = y[i] + r * v[i];
                moved |= yi != y[i];
                y[i] = yi;
            }
        }
        Ok((-r, moved))
    }

    /// `(‖t‖², t·u, t·w)`.
    #[inline(always)]
    fn dots(t: &[f64], u: &[f64], w: &[f64]) -> (f64, f64, f64) {
        let (mut a, mut b, mut c) = (t[0] * t[0], t[0] * u[0], t[0] * w[0]);
        for i in 1..t.len() {
            a += t[i] * t[i];
            b += t[i] * u[i];
            c += t[i] * w[i];
        }
        (a, b, c)
    }

    /// The next translation's `(e, β)` after the current one moved `y` by `r v` (`v = v_j`;
    /// `(e₀, β₀, ξ)` = `ρ_n²‖t‖²`, `2ρ_n² t·v_n`, `2ρ_n² t·v` with `t = y − p_n` at the old `y`,
    /// formed beside the current solve): `e = e₀ + δ`, `δ = r(ξ + r ρ_n²‖v‖²)`,
    /// `β = β₀ + r·2ρ_n² v·v_n`, two fused multiply-adds after `r` where the direct form waits
    /// for `y`'s update and three products. The expansion's rounding is a few ulps of
    /// `e₀ + |rξ| + r²ρ_n²‖v‖²`; where that exceeds [`EXPANSION_SPREAD`] × `max(e, 1)` (the step
    /// cancels most of the distance to the next centre) `(e, β)` are formed directly from the
    /// new `y` (`None`). The kernel value: `exp_small(−δ, k_old)` for `|δ| ≤ 1/32`, from
    /// `k_old = exp(−e₀)` (evaluated beside the current solve), so the exponential is off the
    /// chain of dependent operations; `exp(−e)` otherwise.
    #[inline(always)]
    fn expanded_terms(
        &self,
        j: usize,
        r: f64,
        (e0, beta0, xi): (f64, f64, f64),
        k_old: f64,
    ) -> Option<(f64, f64, f64)> {
        let gx = self.next_vv[j];
        let q = r.mul_add(gx, xi);
        let (e, delta) = (r.mul_add(q, e0), r * q);
        let spread = e0 + (r * xi).abs() + r * r * gx;
        if spread <= EXPANSION_SPREAD * e.max(1.0) {
            let k0 = if delta.abs() <= SMALL_SHIFT {
                exp_small(-delta, k_old)
            } else {
                (-e).exp()
            };
            Some((e, k0, r.mul_add(self.next_vw[j], beta0)))
        } else {
            None
        }
    }

    /// [`Chain::inverse_jacobian_generic`] with `d = D` known at compile time (`J` by columns,
    /// each in four lanes, so its rank-one update is a few vector operations; rows past `D`
    /// stay 0): the same operations on every entry in the same order.
    ///
    /// Each translation's `(e, β)` come from the previous translation's solve by
    /// [`Chain::expanded_terms`] (the terms at the old `y` are formed beside that solve), so the
    /// chain of dependent operations from one root to the next exponential is two fused
    /// multiply-adds; where the previous translation left `y` unchanged they are the terms at
    /// the old `y` themselves (on the skipping and the full walk alike).
    #[inline(always)]
    fn inverse_jacobian_fixed<const D: usize, const SPARSE: bool>(
        &self,
        x: &[f64],
        y_out: &mut [f64],
        jac: &mut [f64],
    ) -> Result<()> {
        let mut y: [f64; D] = x[..D].try_into().expect("x has length d");
        let mut cols = [[0.0f64; 4]; D];
        for i in 0..D {
            cols[i][i] = 1.0;
        }
        let mut bias = exponent_bias(&y);
        let center = |j: usize| &self.centers[j * D..(j + 1) * D];
        let vector = |j: usize| &self.vectors[j * D..(j + 1) * D];
        let terms_at = |j: usize, y: &[f64; D]| {
            let (p, v) = (center(j), vector(j));
            let mut t = [0.0f64; D];
            for i in 0..D {
                t[i] = y[i] - p[i];
            }
            let (a, b, _) = Self::dots(&t, v, v);
            let e = self.rho2[j] * a;
            (e, (-e).exp(), 2.0 * self.rho2[j] * b)
        };
        let mut eb = if self.k > 0 {
            terms_at(self.k - 1, &y)
        } else {
            (0.0, 1.0, 0.0)
        };
        for j in (0..self.k).rev() {
            let (p, v) = (center(j), vector(j));
            // the next translation's terms at the current y, off the chain of dependent solves
            let jn = j.saturating_sub(1);
            let (pn, vn, rho2n) = (center(jn), vector(jn), self.rho2[jn]);
            let mut t = [0.0f64; D];
            for i in 0..D {
                t[i] = y[i] - pn[i];
            }
            let (an, bn, xn) = Self::dots(&t, vn, v);
            let old = (rho2n * an, 2.0 * rho2n * bn, 2.0 * rho2n * xn);
            let k_old = (-old.0).exp();
            let consts = (self.gamma[j], self.skip_y[j]);
            let (kk, moved) = Self::back_step::<SPARSE>(eb, consts, bias, &mut y, v)?;
            eb = if moved {
                if SPARSE {
                    bias = exponent_bias(&y);
                }
                match self.expanded_terms(j, -kk, old, k_old) {
                    Some(t) => t,
                    None => terms_at(jn, &y),
                }
            } else {
                (old.0, k_old, old.1)
            };
            if kk == 0.0 {
                continue;
            }
            jacobian_step::<D>(&mut cols, -2.0 * self.rho2[j] * kk, v, &y, p);
        }
        y_out[..D].copy_from_slice(&y);
        columns_out::<D>(&cols, jac);
        Ok(())
    }

    /// [`Chain::inverse_jacobian_into`] for any dimension (`scratch`: `2d`, holds the next
    /// translation's `y − p` and the current one's).
    #[inline(always)]
    fn inverse_jacobian_generic<const SPARSE: bool>(
        &self,
        x: &[f64],
        y: &mut [f64],
        jac: &mut [f64],
        scratch: &mut [f64],
    ) -> Result<()> {
        let d = self.d;
        let (y, m) = (&mut y[..d], &mut jac[..d * d]);
        let (t, u) = scratch[..2 * d].split_at_mut(d);
        y.copy_from_slice(&x[..d]);
        m.fill(0.0);
        for i in 0..d {
            m[i * d + i] = 1.0;
        }
        let mut bias = exponent_bias(y);
        let terms_at = |j: usize, y: &[f64], t: &mut [f64]| {
            let (p, v) = (
                &self.centers[j * d..(j + 1) * d],
                &self.vectors[j * d..(j + 1) * d],
            );
            for i in 0..d {
                t[i] = y[i] - p[i];
            }
            let (a, b, _) = Self::dots(t, v, v);
            let e = self.rho2[j] * a;
            (e, (-e).exp(), 2.0 * self.rho2[j] * b)
        };
        let mut eb = if self.k > 0 {
            terms_at(self.k - 1, y, t)
        } else {
            (0.0, 1.0, 0.0)
        };
        for j in (0..self.k).rev() {
            let v = &self.vectors[j * d..(j + 1) * d];
            let jn = j.saturating_sub(1);
            let pn = &self.centers[jn * d..(jn + 1) * d];
            let vn = &self.vectors[jn * d..(jn + 1) * d];
            let rho2n = self.rho2[jn];
            for i in 0..d {
                t[i] = y[i] - pn[i];
            }
            let (an, bn, xn) = Self::dots(t, vn, v);
            let old = (rho2n * an, 2.0 * rho2n * bn, 2.0 * rho2n * xn);
            let k_old = (-old.0).exp();
            let consts = (self.gamma[j], self.skip_y[j]);
            let (kk, moved) = Self::back_step::<SPARSE>(eb, consts, bias, y, v)?;
            eb = if moved {
                if SPARSE {
                    bias = exponent_bias(y);
                }
                match self.expanded_terms(j, -kk, old, k_old) {
                    Some(e) => e,
                    None => terms_at(jn, y, t),
                }
            } else {
                (old.0, k_old, old.1)
            };
            if kk == 0.0 {
                continue;
            }
            let p = &self.centers[j * d..(j + 1) * d];
            for c in 0..d {
                u[c] = y[c] - p[c];
            }
            let s = -2.0 * self.rho2[j] * kk;
            for row in m.chunks_exact_mut(d) {
                let mut jv = 0.0;
                for c in 0..d {
                    jv += row[c] * v[c];
                }
                for c in 0..d {
                    row[c] += s * jv * u[c];
                }
            }
        }
        Ok(())
    }

    /// Given `y = y_0`, walk the chain forward applying each `J_ψj(y_{j−1})` to `w` (in place), so
    /// `w ← J_Φ(y_0) w` in `O(K d)`; `y` ends as `Φ(y_0)`.
    #[inline]
    pub fn jvp_in_place(&self, y: &mut [f64], w: &mut [f64]) {
        let d = self.d;
        for j in 0..self.k {
            let p = &self.centers[j * d..(j + 1) * d];
            let v = &self.vectors[j * d..(j + 1) * d];
            let (mut a, mut dw) = (0.0, 0.0);
            for i in 0..d {
                let t = y[i] - p[i];
                a += t * t;
                dw += t * w[i];
            }
            let e = self.rho2[j] * a;
            if e > EXP_UNDERFLOW {
                continue;
            }
            let kk = (-e).exp();
            let s = -2.0 * self.rho2[j] * kk * dw;
            for i in 0..d {
                w[i] += s * v[i];
                y[i] += kk * v[i];
            }
        }
    }

    /// Full Jacobian `J_Φ(x)` (row-major `d x d`) by the product (3.38). Scratch: `2d`.
    pub fn jacobian_into(&self, x: &[f64], jac: &mut [f64], scratch: &mut [f64]) {
        let d = self.d;
        let (y, rest) = scratch.split_at_mut(d);
        let row = &mut rest[..d];
        y.copy_from_slice(x);
        jac[..d * d].fill(0.0);
        for i in 0..d {
            jac[i * d + i] = 1.0;
        }
        for j in 0..self.k {
            let p = &self.centers[j * d..(j + 1) * d];
            let v = &self.vectors[j * d..(j + 1) * d];
            let kk = self.kernel_at(j, y);
            if kk != 0.0 {
                // row = (y − p)ᵀ J;  J ← J − 2ρ²k v rowᵀ
                for c in 0..d {
                    let mut s = 0.0;
                    for i in 0..d {
                        s += (y[i] - p[i]) * jac[i * d + c];
                    }
                    row[c] = s;
                }
                let s = -2.0 * self.rho2[j] * kk;
                for i in 0..d {
                    for c in 0..d {
                        jac[i * d + c] += s * v[i] * row[c];
                    }
                }
                for i in 0..d {
                    y[i] += kk * v[i];
                }
            }
        }
    }

    /// `det J_Φ(x) = Π_j (1 − 2ρ_j² k_j(y_{j−1}) v_jᵀ(y_{j−1} − p_j))`. Scratch: `d`.
    pub fn jacobian_determinant(&self, x: &[f64], scratch: &mut [f64]) -> f64 {
        let d = self.d;
        let y = &mut scratch[..d];
        y.copy_from_slice(x);
        let mut det = 1.0;
        for j in 0..self.k {
            let p = &self.centers[j * d..(j + 1) * d];
            let v = &self.vectors[j * d..(j + 1) * d];
            let kk = self.kernel_at(j, y);
            let mut b = 0.0;
            for i in 0..d {
                b += v[i] * (y[i] - p[i]);
            }
            det *= 1.0 - 2.0 * self.rho2[j] * kk * b;
            for i in 0..d {
                y[i] += kk * v[i];
            }
        }
        det
    }
}

/// One local translation: a chain of length one with its own name in the API.
#[derive(Debug, Clone)]
pub struct LocalTranslation {
    chain: Chain,
}

impl LocalTranslation {
    pub fn new(spec: &TranslationSpec) -> Result<Self> {
        Ok(LocalTranslation {
            chain: Chain::from_translation(spec)?,
        })
    }
    pub fn spec(&self) -> TranslationSpec {
        let s = self.chain.spec();
        TranslationSpec {
            center: s.centers[0].clone(),
            vector: s.vectors[0].clone(),
            rho: s.rhos[0],
        }
    }
    pub fn as_chain(&self) -> &Chain {
        &self.chain
    }
    pub fn dim(&self) -> usize {
        self.chain.d
    }
    /// `k(x) = exp(−ρ²‖x − p‖²)`.
    pub fn kernel(&self, x: &[f64]) -> f64 {
        self.chain.kernel_at(0, x)
    }
    pub fn forward_into(&self, x: &[f64], out: &mut [f64]) {
        self.chain.forward_into(x, out)
    }
    pub fn inverse_into(&self, x: &[f64], out: &mut [f64]) -> Result<()> {
        self.chain.inverse_into(x, out)
    }
    /// `J_ψ(x) = I − 2ρ²k(x) v (x − p)ᵀ` (3.42), row-major.
    pub fn jacobian_into(&self, x: &[f64], jac: &mut [f64]) {
        let d = self.chain.d;
        let p = &self.chain.centers[..d];
        let v = &self.chain.vectors[..d];
        let s = -2.0 * self.chain.rho2[0] * self.kernel(x);
        for i in 0..d {
            for c in 0..d {
                jac[i * d + c] = if i == c { 1.0 } else { 0.0 } + s * v[i] * (x[c] - p[c]);
            }
        }
    }
}

/// J ← J + s (J v)(y − p)ᵀ on the columns of J (padded to 4 rows), with s = −2ρ²k: the Jacobian
/// of one local translation applied on the right (the walks of [`Chain::inverse_jacobian_into`]).
#[inline(always)]
fn jacobian_step<const D: usize>(
    cols: &mut [[f64; 4]; D],
    s: f64,
    v: &[f64],
    y: &[f64; D],
    p: &[f64],
) {
    let mut jv = [0.0f64; 4];
    for c in 0..D {
        for i in 0..4 {
            jv[i] += cols[c][i] * v[c];
        }
    }
    for c in 0..D {
        let u = y[c] - p[c];
        for i in 0..4 {
            cols[c][i] += s * jv[i] * u;
        }
    }
}

/// The columns of J into `jac`, row-major (d, d).
#[inline(always)]
fn columns_out<const D: usize>(cols: &[[f64; 4]; D], jac: &mut [f64]) {
    for i in 0..D {
        for c in 0..D {
            jac[i * D + c] = cols[c][i];
        }
    }
}
