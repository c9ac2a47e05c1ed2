//! Unit tests of the SEDS objective kernel: the gradient against central differences, the value
//! against a direct evaluation, thread invariance and the errors.

use super::*;

/// A tiny deterministic generator (xorshift) and a normal by Box–Muller.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
    fn vec(&mut self, n: usize, s: f64) -> Vec<f64> {
        (0..n).map(|_| s * self.normal()).collect()
    }
}

fn spec(
    d: usize,
    k: usize,
    n: usize,
    objective: Objective,
    rate: bool,
    seed: u64,
) -> SedsObjectiveSpec {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let x = rng.vec(n * d, 1.0);
    let mut v: Vec<f64> = x.iter().map(|a| -0.7 * a).collect();
    v.iter_mut().for_each(|a| *a += 0.3 * rng.normal());
    // one point at rest: weight 0 for seds_error
    v[..d].fill(0.0);
    let weights = Some((0..n).map(|_| rng.uniform() + 0.5).collect());
    let rate = rate.then(|| {
        let m = 23;
        RateSpec {
            points: rng.vec(m * d, 2.0),
            far: Some((0..m).map(|j| if j % 4 == 0 { 0.0 } else { 1.0 }).collect()),
            scale: Some((0..m).map(|_| 0.5 + rng.uniform()).collect()),
            min_rate: 3.0,
            rate_weight: 0.7,
        }
    });
    SedsObjectiveSpec {
        x,
        v,
        dim: d,
        n_components: k,
        objective,
        weights,
        eps_a: 1e-2,
        eps_sigma: 1e-4,
        eps_s: 1e-4,
        tau: 1e-3,
        rate,
    }
}

fn value(ker: &mut SedsObjectiveKernel, th: &[f64]) -> f64 {
    let mut g = vec![0.0; ker.size()];
    ker.value_and_grad(th, &mut g, 1).unwrap()
}

fn fd_error(ker: &mut SedsObjectiveKernel, th: &[f64]) -> f64 {
    let mut g = vec![0.0; ker.size()];
    ker.value_and_grad(th, &mut g, 1).unwrap();
    let gmax = g.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut best = f64::INFINITY;
    for h in [1e-5, 1e-6] {
        let mut worst = 0.0f64;
        for i in 0..th.len() {
            let (mut p, mut m) = (th.to_vec(), th.to_vec());
            p[i] += h;
            m[i] -= h;
            let fd = (value(ker, &p) - value(ker, &m)) / (2.0 * h);
            worst = worst.max((fd - g[i]).abs());
        }
        best = best.min(worst / gmax);
    }
    best
}

const OBJECTIVES: [Objective; 3] = [Objective::Likelihood, Objective::Mse, Objective::SedsError];

#[test]
fn gradient_matches_central_differences() {
    for objective in OBJECTIVES {
        for (d, k) in [(1, 2), (2, 3), (3, 2), (5, 2)] {
            for rate in [false, true] {
                let sp = spec(d, k, 40, objective, rate, (d * 10 + k) as u64);
                let mut ker = SedsObjectiveKernel::new(&sp).unwrap();
                let mut rng = Rng(77 + d as u64);
                let th = rng.vec(ker.size(), 0.5);
                let err = fd_error(&mut ker, &th);
                assert!(err < 1e-6, "{objective:?} d={d} K={k} rate={rate}: {err}");
            }
        }
    }
}

/// f(x) = Σ h_k A_k x by the textbook route (Σ⁻¹ by Gauss–Jordan): the mse value must agree.
#[test]
fn mse_value_matches_a_direct_evaluation() {
    let (d, k, n) = (3, 4, 30);
    let sp = spec(d, k, n, Objective::Mse, false, 5);
    let mut ker = SedsObjectiveKernel::new(&sp).unwrap();
    let th = Rng(9).vec(ker.size(), 0.5);
    let j = value(&mut ker, &th);
    let lay = ker.layout().clone();
    let (t, s) = (d * (d + 1) / 2, d * (d - 1) / 2);
    let tril: Vec<(usize, usize)> = (0..d).flat_map(|a| (0..=a).map(move |b| (a, b))).collect();
    let stril: Vec<(usize, usize)> = (0..d).flat_map(|a| (0..a).map(move |b| (a, b))).collect();
    let mat = |off: usize, idx: &[(usize, usize)]| {
        let mut m = vec![vec![0.0; d]; d];
        for (j, &(a, b)) in idx.iter().enumerate() {
            m[a][b] = th[off + j];
        }
        m
    };
    let mut logw = vec![vec![0.0; n]; k];
    let mut am = Vec::new();
    for c in 0..k {
        let l = mat(lay.l + c * t, &tril);
        let b = mat(lay.b + c * t, &tril);
        let cm = mat(lay.c + c * s, &stril);
        let mut sig = vec![vec![0.0; d]; d];
        let mut a = vec![vec![0.0; d]; d];
        for i in 0..d {
            for jj in 0..d {
                let ll: f64 = (0..d).map(|e| l[i][e] * l[jj][e]).sum();
                let bb: f64 = (0..d).map(|e| b[i][e] * b[jj][e]).sum();
                let id = if i == jj { 1.0 } else { 0.0 };
                sig[i][jj] = ll + 1e-4 * id;
                a[i][jj] = cm[i][jj] - cm[jj][i] - bb - 1e-2 * id;
            }
        }
        am.push(a);
        // Gauss–Jordan inverse and determinant
        let mut aug: Vec<Vec<f64>> = (0..d)
            .map(|i| {
                let mut r = sig[i].clone();
                r.extend((0..d).map(|j| if i == j { 1.0 } else { 0.0 }));
                r
            })
            .collect();
        let mut det = 1.0;
        for col in 0..d {
            let piv = (col..d)
                .max_by(|&x, &y| aug[x][col].abs().total_cmp(&aug[y][col].abs()))
                .unwrap();
            aug.swap(col, piv);
            if piv != col {
                det = -det;
            }
            let p = aug[col][col];
            det *= p;
            aug[col].iter_mut().for_each(|v| *v /= p);
            for r in 0..d {
                if r != col {
                    let f = aug[r][col];
                    let prow = aug[col].clone();
                    aug[r].iter_mut().zip(prow).for_each(|(v, pv)| *v -= f * pv);
                }
            }
        }
        for i in 0..n {
            let e: Vec<f64> = (0..d)
                .map(|a| sp.x[i * d + a] - th[lay.mu + c * d + a])
                .collect();
            let q: f64 = (0..d)
                .map(|a| (0..d).map(|b| e[a] * aug[a][d + b] * e[b]).sum::<f64>())
                .sum();
            logw[c][i] = th[c] - 0.5 * det.ln() - 0.5 * q;
        }
    }
    let wsum: f64 = sp.weights.as_ref().unwrap().iter().sum();
    let mut want = 0.0;
    for i in 0..n {
        let mx = (0..k).map(|c| logw[c][i]).fold(f64::NEG_INFINITY, f64::max);
        let z: f64 = (0..k).map(|c| (logw[c][i] - mx).exp()).sum();
        for a in 0..d {
            let f: f64 = (0..k)
                .map(|c| {
                    let h = (logw[c][i] - mx).exp() / z;
                    h * (0..d).map(|b| am[c][a][b] * sp.x[i * d + b]).sum::<f64>()
                })
                .sum();
            let e = f - sp.v[i * d + a];
            want += sp.weights.as_ref().unwrap()[i] / wsum * e * e;
        }
    }
    assert!((j - want).abs() <= 1e-12 * want.abs(), "{j} vs {want}");
}

#[test]
fn the_result_does_not_depend_on_the_number_of_threads() {
    for objective in OBJECTIVES {
        let sp = spec(2, 5, 1000, objective, true, 3);
        let mut ker = SedsObjectiveKernel::new(&sp).unwrap();
        let th = Rng(4).vec(ker.size(), 0.5);
        let (mut g1, mut g2, mut g3) = (
            vec![0.0; th.len()],
            vec![0.0; th.len()],
            vec![0.0; th.len()],
        );
        let j1 = ker.value_and_grad(&th, &mut g1, 1).unwrap();
        let j2 = ker.value_and_grad(&th, &mut g2, 2).unwrap();
        let j3 = ker.value_and_grad(&th, &mut g3, 3).unwrap();
        assert_eq!(j1.to_bits(), j2.to_bits());
        assert_eq!(j1.to_bits(), j3.to_bits());
        assert_eq!(g1, g2);
        assert_eq!(g1, g3);
    }
}

/// The blocked structure-of-arrays path (d <= 4) and the point-by-point path (every d) are two
/// summation orders of the same sums.
#[test]
fn the_blocked_path_matches_the_point_path() {
    for objective in OBJECTIVES {
        for d in 1..=soa::MAX_SOA_DIM {
            for rate in [false, true] {
                let sp = spec(d, 5, 300, objective, rate, 17 + d as u64);
                let mut blocked = SedsObjectiveKernel::new(&sp).unwrap();
                let mut points = SedsObjectiveKernel::new(&sp).unwrap();
                assert!(blocked.data.soa);
                points.data.soa = false;
                let th = Rng(5 + d as u64).vec(blocked.size(), 0.5);
                let (mut g1, mut g2) = (vec![0.0; th.len()], vec![0.0; th.len()]);
                let j1 = blocked.value_and_grad(&th, &mut g1, 1).unwrap();
                let j2 = points.value_and_grad(&th, &mut g2, 1).unwrap();
                let gmax = g2.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                let gerr = g1
                    .iter()
                    .zip(&g2)
                    .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                assert!(
                    (j1 - j2).abs() <= 1e-12 * j2.abs(),
                    "{objective:?} d={d}: {j1} {j2}"
                );
                assert!(
                    gerr <= 1e-11 * gmax,
                    "{objective:?} d={d} rate={rate}: {gerr} / {gmax}"
                );
            }
        }
    }
}

/// The blocked path's AVX2 build gives the SSE2 build's values and gradients bit for bit (no
/// FMA, no reordering), for every objective, d = 1..4, with and without rate points, at sizes
/// that leave partial blocks, on one and two threads.
#[test]
fn the_avx2_blocks_give_the_generic_blocks_bits() {
    for objective in OBJECTIVES {
        for d in 1..=soa::MAX_SOA_DIM {
            for rate in [false, true] {
                let sp = spec(d, 7, 301, objective, rate, 41 + d as u64);
                let mut simd = SedsObjectiveKernel::new(&sp).unwrap();
                let mut plain = SedsObjectiveKernel::new(&sp).unwrap();
                if !simd.set_simd(true) {
                    return; // no AVX2 here: nothing to compare
                }
                assert!(!plain.set_simd(false));
                for (seed, threads) in [(6, 1), (7, 2)] {
                    let th = Rng(seed + d as u64).vec(simd.size(), 0.5);
                    let (mut g1, mut g2) = (vec![0.0; th.len()], vec![0.0; th.len()]);
                    let j1 = simd.value_and_grad(&th, &mut g1, threads).unwrap();
                    let j2 = plain.value_and_grad(&th, &mut g2, threads).unwrap();
                    assert_eq!(
                        j1.to_bits(),
                        j2.to_bits(),
                        "{objective:?} d={d} rate={rate}"
                    );
                    assert_eq!(g1, g2, "{objective:?} d={d} rate={rate}");
                }
            }
        }
    }
}

#[test]
fn the_blocked_exponential_is_within_two_ulp() {
    assert_eq!(soa::exp_nonpositive(0.0), 1.0);
    let mut worst = 0.0f64;
    let mut z: f64 = -708.0;
    while z <= 0.0 {
        for dz in [0.0, 1e-9, 0.3466, 0.5] {
            let x = (z + dz).min(0.0);
            let (want, got) = (x.exp(), soa::exp_nonpositive(x));
            worst = worst.max(((got - want) / want).abs());
        }
        z += 0.0137;
    }
    assert!(worst <= 2.0 * f64::EPSILON, "{worst}");
}

#[test]
fn the_weights_are_normalised_and_zero_at_rest_for_seds_error() {
    let sp = spec(2, 2, 10, Objective::SedsError, false, 1);
    let ker = SedsObjectiveKernel::new(&sp).unwrap();
    assert_eq!(ker.weights()[0], 0.0);
    assert!((ker.weights().iter().sum::<f64>() - 1.0).abs() < 1e-15);
    let sp = spec(2, 2, 10, Objective::Mse, false, 1);
    assert!(SedsObjectiveKernel::new(&sp).unwrap().weights()[0] > 0.0);
}

#[test]
fn a_rate_term_without_weight_or_points_is_off() {
    let mut sp = spec(2, 2, 10, Objective::Mse, true, 1);
    assert_eq!(SedsObjectiveKernel::new(&sp).unwrap().n_rate_points(), 23);
    sp.rate.as_mut().unwrap().rate_weight = 0.0;
    assert_eq!(SedsObjectiveKernel::new(&sp).unwrap().n_rate_points(), 0);
}

#[test]
fn bad_problems_and_calls_are_typed_errors() {
    let good = spec(2, 2, 10, Objective::Likelihood, true, 1);
    let param = |sp: &SedsObjectiveSpec, name: &str| match SedsObjectiveKernel::new(sp) {
        Err(CoreError::InvalidParameter { name: n, .. }) => assert!(n.starts_with(name), "{n}"),
        other => panic!(
            "expected InvalidParameter({name}), got {:?}",
            other.map(|_| ())
        ),
    };
    let mut sp = good.clone();
    sp.v.pop();
    param(&sp, "V");
    let mut sp = good.clone();
    sp.x[3] = f64::NAN;
    param(&sp, "X");
    let mut sp = good.clone();
    sp.weights = Some(vec![0.0; 10]);
    param(&sp, "weights");
    let mut sp = good.clone();
    sp.weights.as_mut().unwrap()[2] = -1.0;
    param(&sp, "weights");
    let mut sp = good.clone();
    sp.n_components = 0;
    param(&sp, "n_components");
    let mut sp = good.clone();
    sp.eps_sigma = 0.0;
    param(&sp, "eps_sigma");
    let mut sp = good.clone();
    sp.rate.as_mut().unwrap().points[2..4].fill(0.0);
    param(&sp, "rate_points[1]");
    let mut sp = good.clone();
    sp.rate.as_mut().unwrap().scale.as_mut().unwrap()[0] = 0.0;
    param(&sp, "rate_scale");
    let mut sp = good.clone();
    sp.rate.as_mut().unwrap().far = Some(vec![1.0; 3]);
    param(&sp, "far");
    assert!(matches!(
        Objective::parse("nll"),
        Err(CoreError::InvalidParameter { .. })
    ));

    let mut ker = SedsObjectiveKernel::new(&good).unwrap();
    let n = ker.size();
    let mut g = vec![0.0; n];
    let mut th = vec![0.1; n];
    assert!(matches!(
        ker.value_and_grad(&th[1..], &mut g, 1),
        Err(CoreError::InvalidInput { .. })
    ));
    assert!(matches!(
        ker.value_and_grad(&th, &mut g[1..], 1),
        Err(CoreError::InvalidInput { .. })
    ));
    th[n - 1] = f64::INFINITY;
    assert!(matches!(
        ker.value_and_grad(&th, &mut g, 1),
        Err(CoreError::InvalidInput { .. })
    ));
    // a factor so large that Σ = L Lᵀ + ε I loses definiteness numerically: J = +∞, no NaN
    th.fill(0.0);
    let l = ker.layout().l;
    th[l] = 1e200;
    let j = ker.value_and_grad(&th, &mut g, 1).unwrap();
    assert!(j == f64::INFINITY && g.iter().all(|x| *x == 0.0));
}

/// Side-by-side timing of the two paths at LASA size (`cargo test --release -p dsmotion-core
/// --lib train_seds::tests::timing -- --ignored --nocapture`); they must agree too.
#[test]
#[ignore]
fn timing() {
    for objective in OBJECTIVES {
        let sp = spec(2, 16, 1459, objective, false, 3);
        let mut kers = [
            SedsObjectiveKernel::new(&sp).unwrap(),
            SedsObjectiveKernel::new(&sp).unwrap(),
        ];
        if std::env::var("SEDS_TIMING_SIMD").is_ok() {
            kers[1].set_simd(false); // the AVX2 blocks against the SSE2 blocks
        } else {
            kers[1].data.soa = false;
        }
        let th = Rng(4).vec(kers[0].size(), 0.5);
        let mut g = vec![0.0; th.len()];
        let mut best = [f64::INFINITY; 2];
        for _ in 0..10 {
            for (b, ker) in best.iter_mut().zip(kers.iter_mut()) {
                let t = std::time::Instant::now();
                for _ in 0..50 {
                    ker.value_and_grad(&th, &mut g, 1).unwrap();
                }
                *b = b.min(t.elapsed().as_secs_f64() / 50.0);
            }
        }
        let (mut g0, mut g1) = (vec![0.0; th.len()], vec![0.0; th.len()]);
        let j0 = kers[0].value_and_grad(&th, &mut g0, 1).unwrap();
        let j1 = kers[1].value_and_grad(&th, &mut g1, 1).unwrap();
        assert!((j0 - j1).abs() <= 1e-12 * j1.abs(), "{j0} {j1}");
        println!(
            "{objective:?}: blocked {:.1} us, points {:.1} us",
            best[0] * 1e6,
            best[1] * 1e6
        );
    }
}
