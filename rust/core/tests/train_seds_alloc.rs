//! A call of the SEDS objective kernel on one thread allocates nothing (a counting global
//! allocator, counting on the test's own thread only).

use dsmotion_core::train_seds::{Objective, RateSpec, SedsObjectiveKernel, SedsObjectiveSpec};
use std::sync::atomic::Ordering;

#[path = "common/counting.rs"]
mod counting;
use counting::{Counting, ALLOCS, COUNTING};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_call_allocates_nothing() {
    COUNTING.with(|c| c.set(true));
    let probe_before = ALLOCS.load(Ordering::SeqCst);
    let probe = std::hint::black_box(vec![1u8; 64]);
    assert!(ALLOCS.load(Ordering::SeqCst) > probe_before && probe.len() == 64);
    // d = 2, 3 take the blocked path, d = 6 the point-by-point one
    for (d, objective) in [
        (2, Objective::SedsError),
        (3, Objective::Likelihood),
        (2, Objective::Mse),
        (6, Objective::Likelihood),
        (6, Objective::SedsError),
    ] {
        let n = 300;
        let x: Vec<f64> = (0..n * d)
            .map(|i| ((i * 7919) % 101) as f64 / 50.0 - 1.0)
            .collect();
        let v: Vec<f64> = x.iter().map(|a| -0.5 * a + 0.01).collect();
        let spec = SedsObjectiveSpec {
            x,
            v,
            dim: d,
            n_components: 4,
            objective,
            weights: None,
            eps_a: 1e-2,
            eps_sigma: 1e-4,
            eps_s: 1e-4,
            tau: 1e-3,
            rate: Some(RateSpec {
                points: (0..20 * d).map(|i| 1.0 + (i % 3) as f64).collect(),
                far: None,
                scale: None,
                min_rate: 1.0,
                rate_weight: 0.5,
            }),
        };
        let mut ker = SedsObjectiveKernel::new(&spec).unwrap();
        let theta: Vec<f64> = (0..ker.size())
            .map(|i| ((i % 5) as f64 - 2.0) * 0.1)
            .collect();
        let mut grad = vec![0.0; ker.size()];
        let before = ALLOCS.load(Ordering::SeqCst);
        let j = ker.value_and_grad(&theta, &mut grad, 1).unwrap();
        let j2 = ker.value_and_grad(&theta, &mut grad, 1).unwrap();
        assert_eq!(ALLOCS.load(Ordering::SeqCst), before, "d={d} {objective:?}");
        assert!(j.is_finite() && j == j2);
    }
}
