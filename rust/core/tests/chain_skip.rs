//! The skipping chain evaluation is bit-identical to evaluating every translation.
//!
//! `Chain::forward_into`, `Chain::inverse_into` and the diffeomorphic DS's `eval` skip the
//! translations that provably cannot change the point (the `translation` module documentation, "Skipping translations");
//! the `*_full` twins evaluate all of them. Both are compared bit for bit (`f64::to_bits`, so a
//! −0 turned into +0 would fail) on random chains, on points near and far, on points with zero
//! and tiny coordinates, with scalings and bases that make `w` badly scaled (the Jacobian-vector
//! product's fallback), and on chains learnt from LASA shapes (`benches/data/lasa_diffeo`).

use dsmotion_core::testing::*;
use dsmotion_core::*;

#[path = "common/lasa.rs"]
mod lasa;
use lasa::lasa_models;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Query points: Gaussian at several scales, some with zero, tiny or huge coordinates.
fn points(rng: &mut Rng, d: usize, n: usize, scale: f64) -> Vec<Vec<f64>> {
    let mut xs = Vec::with_capacity(n + 8);
    for i in 0..n {
        let s = scale * [0.01, 0.3, 1.0, 3.0, 10.0][i % 5];
        xs.push(rng.vec(d, s));
    }
    let mut z = rng.vec(d, scale);
    z[0] = 0.0;
    xs.push(z.clone());
    z[d - 1] = -0.0;
    xs.push(z);
    let mut t = rng.vec(d, scale);
    t[d - 1] = 1e-300;
    xs.push(t.clone());
    t[0] = 5e-324; // subnormal
    xs.push(t);
    xs.push(vec![0.0; d]);
    xs.push(rng.vec(d, 1e6 * scale));
    xs.push(rng.vec(d, 1e-12 * scale));
    xs
}

/// Every skipping path against its full twin at every point; returns how many translations the
/// skipping inverse skipped (so a test can insist that the skip is exercised).
fn compare(model: &DiffeoDs, xs: &[Vec<f64>], what: &str) -> usize {
    let chain = model.chain();
    let d = model.dim();
    let k = chain.len();
    let mut scratch = vec![0.0; model.scratch_len()];
    let mut coef = vec![0.0; k];
    let (mut a, mut b) = (vec![0.0; d], vec![0.0; d]);
    let mut skipped = 0;
    for x in xs {
        chain.forward_into(x, &mut a);
        chain.forward_into_full(x, &mut b);
        assert_eq!(bits(&a), bits(&b), "{what}: forward at {x:?}");
        let ra = chain.inverse_into(x, &mut a);
        let rb = chain.inverse_into_full(x, &mut b);
        assert_eq!(ra.is_ok(), rb.is_ok(), "{what}: inverse result at {x:?}");
        if ra.is_ok() {
            assert_eq!(bits(&a), bits(&b), "{what}: inverse at {x:?}");
            chain
                .inverse_recording_sparse(x, &mut a, &mut coef)
                .unwrap();
            skipped += coef.iter().filter(|c| **c < 0.0).count();
            // the fixed-size walk of d = 2, 3 against the generic one: record and re-walk
            let mut coef_g = vec![0.0; k];
            chain
                .inverse_recording_sparse_generic(x, &mut b, &mut coef_g)
                .unwrap();
            assert_eq!(bits(&a), bits(&b), "{what}: recorded inverse at {x:?}");
            assert_eq!(bits(&coef), bits(&coef_g), "{what}: record at {x:?}");
            let (mut wa, mut wb) = (x.clone(), x.clone());
            wa[0] = -wa[0] * 1e-7 + 1e-300;
            wb[0] = wa[0];
            chain.jvp_recorded_sparse(&mut a, &mut wa, &coef);
            chain.jvp_recorded_sparse_generic(&mut b, &mut wb, &coef_g);
            assert_eq!(bits(&a), bits(&b), "{what}: re-walk y at {x:?}");
            assert_eq!(bits(&wa), bits(&wb), "{what}: re-walk w at {x:?}");
            // the single walk back with the Jacobian: skipping vs full, fixed-size vs generic
            let (mut ja, mut jb, mut jg) = (vec![0.0; d * d], vec![0.0; d * d], vec![0.0; d * d]);
            let mut yg = vec![0.0; d];
            let mut tmp = vec![0.0; 2 * d];
            chain
                .inverse_jacobian_into(x, &mut a, &mut ja, &mut tmp)
                .unwrap();
            chain
                .inverse_jacobian_into_full(x, &mut b, &mut jb, &mut tmp)
                .unwrap();
            chain
                .inverse_jacobian_into_generic(x, &mut yg, &mut jg, &mut tmp)
                .unwrap();
            assert_eq!(bits(&a), bits(&b), "{what}: inverse+Jacobian y at {x:?}");
            assert_eq!(bits(&ja), bits(&jb), "{what}: inverse+Jacobian J at {x:?}");
            assert_eq!(bits(&a), bits(&yg), "{what}: generic walk y at {x:?}");
            assert_eq!(bits(&ja), bits(&jg), "{what}: generic walk J at {x:?}");
            // the walk without the AVX2 dispatch (CPUs without AVX2 and FMA)
            chain
                .inverse_jacobian_into_portable(x, &mut yg, &mut jg, &mut tmp)
                .unwrap();
            assert_eq!(bits(&a), bits(&yg), "{what}: portable walk y at {x:?}");
            assert_eq!(bits(&ja), bits(&jg), "{what}: portable walk J at {x:?}");
        }
        let ea = model.eval(x, &mut a, &mut scratch);
        let eb = model.eval_full(x, &mut b, &mut scratch);
        assert_eq!(ea.is_ok(), eb.is_ok(), "{what}: eval result at {x:?}");
        if ea.is_ok() {
            assert_eq!(bits(&a), bits(&b), "{what}: velocity at {x:?}");
        }
    }
    skipped
}

fn diffeo(
    chain: ChainSpec,
    d: usize,
    scaling: Option<Vec<f64>>,
    base: Option<Vec<f64>>,
) -> DiffeoDs {
    let diag = |v: Vec<f64>| {
        (0..d)
            .map(|i| (0..d).map(|j| if i == j { v[i] } else { 0.0 }).collect())
            .collect()
    };
    DiffeoDs::new(&DiffeoSpec {
        chain,
        goal: vec![0.0; d],
        scaling: scaling.map(diag),
        base: base.map(diag),
    })
    .unwrap()
}

#[test]
fn skipping_is_bit_identical_on_random_chains() {
    let mut rng = Rng::new(1414);
    let mut skipped = 0;
    for d in [1, 2, 3, 5] {
        for k in [1, 10, 150] {
            for frac in [0.3, 0.9, 0.999] {
                for rho_scale in [1.0, 10.0] {
                    let mut spec = random_chain(&mut rng, k, d, frac);
                    // ρ·‖v‖ is kept at `frac` of the bound: scale ρ up and v down together
                    for (r, v) in spec.rhos.iter_mut().zip(spec.vectors.iter_mut()) {
                        *r *= rho_scale;
                        v.iter_mut().for_each(|x| *x /= rho_scale);
                    }
                    let spec = zero_corrected(spec);
                    let xs = points(&mut rng, d, 60, 1.0);
                    let what = format!("d={d} K={k} frac={frac} rho x{rho_scale}");
                    skipped += compare(&diffeo(spec.clone(), d, None, None), &xs, &what);
                    // badly scaled w (the Jacobian-vector product's fallback) and a scaling
                    let mut w = vec![1.0; d];
                    w[0] = 1e-10;
                    let s: Vec<f64> = (0..d).map(|i| [2.0, 0.5, 1e3][i % 3]).collect();
                    compare(&diffeo(spec, d, Some(s), Some(w)), &xs, &what);
                }
            }
        }
    }
    assert!(
        skipped > 10_000,
        "the skip was hardly exercised ({skipped} skipped)"
    );
}

#[test]
fn skipping_is_bit_identical_on_lasa_learnt_chains() {
    let models = lasa_models();
    assert!(
        models.len() >= 3,
        "expected the LASA chains in benches/data/lasa_diffeo"
    );
    let mut rng = Rng::new(7);
    for (name, m) in &models {
        // LASA models work in mm: the demonstrations span a few hundred mm around the goal.
        let xs = points(&mut rng, m.dim(), 2000, 100.0);
        let skipped = compare(m, &xs, name);
        assert!(skipped > 0, "{name}: nothing skipped");
    }
}
