//! The blocked structure-of-arrays evaluation of [`super`] for d ≤ [`MAX_SOA_DIM`]: the same sums
//! as the point-by-point code, taken component by component over a block of points whose
//! coordinates lie in separate arrays, so the loops over the block run on independent points
//! (the logits vectorise) and each component's moments are summed in registers.

use super::{Acc, Data, Objective, Params, RateData, BLOCK};
use crate::gmm::{EXP_SHIFT, EXP_TAYLOR, LN2_HI, LN2_LO};

/// The largest d with a compiled blocked path (others take the point-by-point path).
pub(super) const MAX_SOA_DIM: usize = 4;

/// The coordinates of points `s..e` of a structure-of-arrays set of `n` points.
#[inline(always)]
fn cols<const D: usize>(soa: &[f64], n: usize, s: usize, e: usize) -> [&[f64]; D] {
    std::array::from_fn(|a| &soa[a * n + s..a * n + e])
}

#[inline(always)]
fn at<const D: usize>(c: &[&[f64]; D], i: usize) -> [f64; D] {
    std::array::from_fn(|a| c[a][i])
}

#[inline(always)]
fn mat<const D: usize>(m: &[f64], c: usize) -> [[f64; D]; D] {
    std::array::from_fn(|a| std::array::from_fn(|b| m[c * D * D + a * D + b]))
}

#[inline(always)]
fn matvec<const D: usize>(m: &[[f64; D]; D], x: &[f64; D]) -> [f64; D] {
    std::array::from_fn(|a| (0..D).fold(0.0, |s, b| s + m[a][b] * x[b]))
}

/// ‖T e‖² for lower-triangular T.
#[inline(always)]
fn tri_norm2<const D: usize>(t: &[[f64; D]; D], e: &[f64; D]) -> f64 {
    let mut q = 0.0;
    for a in 0..D {
        let mut z = 0.0;
        for b in 0..=a {
            z += t[a][b] * e[b];
        }
        q += z * z;
    }
    q
}

/// e^z for −708 <= z <= 0 within 2 ulp (e^0 = 1 exactly), in straight-line arithmetic that
/// vectorises: z = k ln 2 + r (Cody–Waite, |r| <= ln 2 / 2), e^r by its Taylor polynomial of
/// degree 13 (remainder < 1e-17 relative), 2^k put into the exponent bits. The same reduction
/// as [`crate::gmm::exp_weight`], restricted to normal results: that one also rounds subnormal
/// results correctly with a split scale, whose 64-bit arithmetic shift has no SSE2 form, so its
/// lane loop stays scalar here and the blocked path ran no faster than the point path with it.
#[inline(always)]
pub(super) fn exp_nonpositive(z: f64) -> f64 {
    // adding 1.5·2^52 rounds to an integer, which lands in the low bits of the mantissa
    let kf = (z * std::f64::consts::LOG2_E + EXP_SHIFT) - EXP_SHIFT;
    let r = (z - kf * LN2_HI) - kf * LN2_LO;
    // Horner over 1/13!, …, 1/2!, then 1/1! and 1/0! (gmm's form is 1 + r + r² P instead)
    let mut p = EXP_TAYLOR[0];
    for c in &EXP_TAYLOR[1..] {
        p = p * r + c;
    }
    p = p * r + 1.0;
    p = p * r + 1.0;
    let k = (kf + EXP_SHIFT).to_bits().wrapping_sub(EXP_SHIFT.to_bits());
    f64::from_bits(p.to_bits().wrapping_add(k << 52))
}

/// ℓ_{c,i} = cst_c − ½‖T_c(x_i − μ_c)‖² into `ell` (component-major, stride BLOCK).
#[inline(always)]
fn logits<const D: usize>(k: usize, prm: &Params, cst: &[f64], xs: &[&[f64]; D], ell: &mut [f64]) {
    let nb = xs[0].len();
    for c in 0..k {
        let mu: [f64; D] = std::array::from_fn(|a| prm.mu[c * D + a]);
        let t = mat::<D>(&prm.t, c);
        let out = &mut ell[c * BLOCK..c * BLOCK + nb];
        for (i, o) in out.iter_mut().enumerate() {
            let x = at(xs, i);
            let e: [f64; D] = std::array::from_fn(|a| x[a] - mu[a]);
            *o = cst[c] - 0.5 * tri_norm2(&t, &e);
        }
    }
}

/// h = softmax over the components for each point (log-sum-exp), into `hh`; `mx` and `tot`
/// receive max ℓ and Σ exp(ℓ − max) per point.
#[inline(always)]
fn softmax(k: usize, nb: usize, ell: &[f64], hh: &mut [f64], mx: &mut [f64], tot: &mut [f64]) {
    mx[..nb].copy_from_slice(&ell[..nb]);
    for c in 1..k {
        for (m, &l) in mx[..nb].iter_mut().zip(&ell[c * BLOCK..c * BLOCK + nb]) {
            *m = m.max(l);
        }
    }
    tot[..nb].fill(0.0);
    for c in 0..k {
        let row = c * BLOCK..c * BLOCK + nb;
        for (((h, &l), &m), t) in hh[row.clone()]
            .iter_mut()
            .zip(&ell[row])
            .zip(&mx[..nb])
            .zip(&mut tot[..nb])
        {
            // below −708 the term is subnormal against the largest (1): 0, and libm's exp is
            // spared its slow underflow path
            let z = l - m;
            let e = exp_nonpositive(z.max(-708.0));
            *h = if z > -708.0 { e } else { 0.0 };
            *t += *h;
        }
    }
    for t in &mut tot[..nb] {
        *t = 1.0 / *t;
    }
    for c in 0..k {
        for (h, &inv) in hh[c * BLOCK..c * BLOCK + nb].iter_mut().zip(&tot[..nb]) {
            *h *= inv;
        }
    }
}

/// Adds component c's moments Σ W [1, e, e eᵀ] (e eᵀ's lower triangle, packed).
#[inline(always)]
fn store<const D: usize>(
    sums: (&mut [f64], &mut [f64], &mut [f64]),
    c: usize,
    w: f64,
    se: &[f64; D],
    see: &[[f64; D]; D],
) {
    let (wk, se_out, see_out) = sums;
    wk[c] += w;
    let t = D * (D + 1) / 2;
    let mut j = 0;
    for a in 0..D {
        se_out[c * D + a] += se[a];
        for b in 0..=a {
            see_out[c * t + j] += see[a][b];
            j += 1;
        }
    }
}

/// A block of data or rate points of a regression objective (mse, seds_error, the regulariser):
/// f_i = Σ_c h_{c,i} A_c x_i, J_i and G_i = ∂J_i/∂f_i from `loss(i, f_i, G_i)`, and the reverse
/// pass through h.
#[inline(always)]
fn regression<const D: usize, L: FnMut(usize, &[f64; D], &mut [f64; D]) -> f64>(
    k: usize,
    prm: &Params,
    cst: &[f64],
    xs: [&[f64]; D],
    mut loss: L,
    acc: &mut Acc,
) {
    let nb = xs[0].len();
    let (ell, hh) = (&mut acc.kb1, &mut acc.kb2);
    logits::<D>(k, prm, cst, &xs, ell);
    let (mx, rest) = acc.pb.split_at_mut(BLOCK);
    let (tot, rest) = rest.split_at_mut(BLOCK);
    let (gbar, rest) = rest.split_at_mut(BLOCK);
    let (fs, gs) = rest.split_at_mut(D * BLOCK);
    softmax(k, nb, ell, hh, mx, tot);
    fs[..D * BLOCK].fill(0.0);
    for c in 0..k {
        let am = mat::<D>(&prm.a, c);
        let h = &hh[c * BLOCK..c * BLOCK + nb];
        for i in 0..nb {
            let y = matvec(&am, &at(&xs, i));
            for a in 0..D {
                fs[a * BLOCK + i] += h[i] * y[a];
            }
        }
    }
    for i in 0..nb {
        let f: [f64; D] = std::array::from_fn(|a| fs[a * BLOCK + i]);
        let mut g = [0.0; D];
        acc.j += loss(i, &f, &mut g);
        for a in 0..D {
            gs[a * BLOCK + i] = g[a];
        }
    }
    // ∂J/∂h_{c,i} = G_iᵀ A_c x_i (into ell), its h-weighted mean per point
    gbar[..nb].fill(0.0);
    for c in 0..k {
        let am = mat::<D>(&prm.a, c);
        for i in 0..nb {
            let y = matvec(&am, &at(&xs, i));
            let g = (0..D).fold(0.0, |s, a| s + gs[a * BLOCK + i] * y[a]);
            ell[c * BLOCK + i] = g;
            gbar[i] += hh[c * BLOCK + i] * g;
        }
    }
    for c in 0..k {
        let mu: [f64; D] = std::array::from_fn(|a| prm.mu[c * D + a]);
        let (mut ws, mut se, mut see, mut ga) = (0.0, [0.0; D], [[0.0; D]; D], [[0.0; D]; D]);
        for i in 0..nb {
            let h = hh[c * BLOCK + i];
            let w = h * (ell[c * BLOCK + i] - gbar[i]);
            let x = at(&xs, i);
            ws += w;
            for a in 0..D {
                let e = x[a] - mu[a];
                let we = w * e;
                se[a] += we;
                for b in 0..=a {
                    see[a][b] += we * (x[b] - mu[b]);
                }
                let hg = h * gs[a * BLOCK + i];
                for b in 0..D {
                    ga[a][b] += hg * x[b];
                }
            }
        }
        store((&mut acc.wk, &mut acc.se, &mut acc.see), c, ws, &se, &see);
        for a in 0..D {
            for b in 0..D {
                acc.ga[c * D * D + a * D + b] += ga[a][b];
            }
        }
    }
}

/// A block of data points of the likelihood: ℓ adds −½ log|S_c| − ½‖T_{S,c}(ẋ − A_c x)‖², and
/// W = −w h.
#[inline(always)]
fn likelihood<const D: usize>(
    k: usize,
    prm: &Params,
    xs: [&[f64]; D],
    vs: [&[f64]; D],
    w: &[f64],
    acc: &mut Acc,
) {
    let nb = xs[0].len();
    let (ell, hh) = (&mut acc.kb1, &mut acc.kb2);
    logits::<D>(k, prm, &prm.cst, &xs, ell);
    for c in 0..k {
        let am = mat::<D>(&prm.a, c);
        let ts = mat::<D>(&prm.ts, c);
        for i in 0..nb {
            let y = matvec(&am, &at(&xs, i));
            let v = at(&vs, i);
            let r: [f64; D] = std::array::from_fn(|a| v[a] - y[a]);
            ell[c * BLOCK + i] -= 0.5 * tri_norm2(&ts, &r);
        }
    }
    let (mx, rest) = acc.pb.split_at_mut(BLOCK);
    let tot = &mut rest[..BLOCK];
    softmax(k, nb, ell, hh, mx, tot);
    for i in 0..nb {
        // tot holds 1/Σ exp(ℓ − max)
        acc.j += w[i] * (tot[i].ln() - mx[i]);
    }
    for c in 0..k {
        let mu: [f64; D] = std::array::from_fn(|a| prm.mu[c * D + a]);
        let am = mat::<D>(&prm.a, c);
        let (mut ws, mut se, mut see) = (0.0, [0.0; D], [[0.0; D]; D]);
        let (mut srx, mut srr) = ([[0.0; D]; D], [[0.0; D]; D]);
        for i in 0..nb {
            let wt = -w[i] * hh[c * BLOCK + i];
            let x = at(&xs, i);
            let y = matvec(&am, &x);
            let v = at(&vs, i);
            ws += wt;
            for a in 0..D {
                let we = wt * (x[a] - mu[a]);
                se[a] += we;
                let wr = wt * (v[a] - y[a]);
                for b in 0..=a {
                    see[a][b] += we * (x[b] - mu[b]);
                    srr[a][b] += wr * (v[b] - y[b]);
                }
                for b in 0..D {
                    srx[a][b] += wr * x[b];
                }
            }
        }
        acc.wkd[c] += ws;
        store((&mut acc.wk, &mut acc.se, &mut acc.see), c, ws, &se, &see);
        let t = D * (D + 1) / 2;
        let mut j = 0;
        for a in 0..D {
            for b in 0..D {
                acc.srx[c * D * D + a * D + b] += srx[a][b];
            }
            for b in 0..=a {
                acc.srr[c * t + j] += srr[a][b];
                j += 1;
            }
        }
    }
}

/// The data points `s..e` of the block, for every objective.
#[inline(always)]
pub(super) fn data_block<const D: usize>(
    data: &Data,
    prm: &Params,
    s: usize,
    e: usize,
    acc: &mut Acc,
) {
    let n = data.n;
    let k = data.k;
    let xs = cols::<D>(&data.x_soa, n, s, e);
    let vs = cols::<D>(&data.v_soa, n, s, e);
    let w = &data.w[s..e];
    match data.objective {
        Objective::Likelihood => likelihood::<D>(k, prm, xs, vs, w, acc),
        Objective::Mse => {
            let loss = |i: usize, f: &[f64; D], g: &mut [f64; D]| {
                let v = at(&vs, i);
                let mut j = 0.0;
                for a in 0..D {
                    let r = f[a] - v[a];
                    j += w[i] * r * r;
                    g[a] = 2.0 * w[i] * r;
                }
                j
            };
            regression::<D, _>(k, prm, &prm.cst, xs, loss, acc)
        }
        Objective::SedsError => {
            let vh = cols::<D>(&data.vhat_soa, n, s, e);
            let loss = |i: usize, f: &[f64; D], g: &mut [f64; D]| {
                super::error_loss_at(
                    &at(&vh, i),
                    &at(&vs, i),
                    w[i],
                    data.inv_v2[s + i],
                    data.tau,
                    f,
                    g,
                )
            };
            regression::<D, _>(k, prm, &prm.cst, xs, loss, acc)
        }
    }
}

/// The rate points `s..e` of the block.
#[inline(always)]
pub(super) fn rate_block<const D: usize>(
    data: &Data,
    r: &RateData,
    prm: &Params,
    s: usize,
    e: usize,
    acc: &mut Acc,
) {
    let us = cols::<D>(&r.u_soa, r.lam.len(), s, e);
    let loss = |i: usize, f: &[f64; D], g: &mut [f64; D]| {
        let u = at(&us, i);
        super::rate_loss_at(r, s + i, &u, f, g)
    };
    regression::<D, _>(data.k, prm, &prm.cst_u, us, loss, acc)
}

/// One block: the rate points `s..e` of `rate` when given, else the data points `s..e`.
#[inline(always)]
pub(super) fn block<const D: usize>(
    data: &Data,
    rate: Option<&RateData>,
    prm: &Params,
    s: usize,
    e: usize,
    acc: &mut Acc,
) {
    match rate {
        Some(r) => rate_block::<D>(data, r, prm, s, e, acc),
        None => data_block::<D>(data, prm, s, e, acc),
    }
}

/// [`block`] compiled for AVX2: four lanes per vector instead of SSE2's two. No FMA is enabled
/// and LLVM neither contracts nor reorders floating-point operations, so every lane computes
/// the same operations in the same order as the SSE2 build: the same bits
/// (`train_seds_tests.rs`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) fn block_avx2<const D: usize>(
    data: &Data,
    rate: Option<&RateData>,
    prm: &Params,
    s: usize,
    e: usize,
    acc: &mut Acc,
) {
    block::<D>(data, rate, prm, s, e, acc)
}

/// Whether this CPU runs the AVX2 blocks.
pub(super) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
