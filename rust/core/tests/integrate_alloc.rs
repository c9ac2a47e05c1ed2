//! The batch integrators allocate only when a call starts, never per step: a counting global
//! allocator sees the same number of allocations for 10 steps as for 1000 (one thread, the
//! test's own; a SEDS model and a diffeomorphic one, in units of the data).

use dsmotion_core::integrate::{dp_arrivals, rk4_reach, DpOptions, Scaled, Step};
use dsmotion_core::testing::*;
use dsmotion_core::*;

#[path = "common/counting.rs"]
mod counting;
use counting::{allocations, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_integrators_allocate_per_call_not_per_step() {
    let mut rng = Rng::new(3);
    let seds = DsModel::Seds(Seds::new(&random_seds(&mut rng, 5, 3)).unwrap());
    let diffeo = DsModel::Diffeomorphic(
        DiffeoDs::new(&DiffeoSpec {
            chain: random_diffeo_chain(&mut rng, 40, 3, 0.9),
            goal: vec![0.0; 3],
            scaling: None,
            base: None,
        })
        .unwrap(),
    );
    let starts: Vec<f64> = (0..12).map(|i| 0.3 + 0.1 * (i % 5) as f64).collect();
    let goal = vec![0.0; 3];
    for model in [&seds, &diffeo] {
        let g = model.goal().unwrap().to_vec();
        let unit = Scaled::new(model, &g, 2.0).unwrap();
        let rk = |n: usize| {
            allocations(|| {
                let r = rk4_reach(&unit, &starts, &goal, 1e-9, Step::All(1e-3), n, 8, 1).unwrap();
                assert!(r.reached.iter().all(|r| !r));
            })
        };
        assert_eq!(rk(10), rk(1000));
        let dp = |horizon: f64| {
            allocations(|| {
                let opts = DpOptions {
                    tol: 1e-9,
                    dt: 1e-3,
                    step_tol: 1e-4,
                    speed_box: Some((&[-1.0; 3], &[1.0; 3])),
                    threads: 1,
                    max_steps: None,
                };
                let out = dp_arrivals(&unit, &starts, &goal, &[horizon; 4], &opts).unwrap();
                assert!(out.evaluations > 0);
            })
        };
        assert_eq!(dp(0.01), dp(2.0));
    }
}
