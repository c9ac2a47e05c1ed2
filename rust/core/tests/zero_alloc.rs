//! The single-point path allocates nothing: a counting global allocator proves it.

use dsmotion_core::testing::*;
use dsmotion_core::*;
use std::sync::atomic::Ordering;

#[path = "common/counting.rs"]
mod counting;
use counting::{Counting, ALLOCS, COUNTING};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn single_point_evaluation_allocates_nothing() {
    COUNTING.with(|c| c.set(true));
    // the counter counts: this allocation on the test's thread must be seen
    let probe_before = ALLOCS.load(Ordering::SeqCst);
    let probe = std::hint::black_box(vec![1u8; 64]);
    assert!(ALLOCS.load(Ordering::SeqCst) > probe_before && probe.len() == 64);
    let mut rng = Rng::new(14);
    let seds = DsModel::Seds(Seds::new(&random_seds(&mut rng, 7, 3)).unwrap());
    let diffeo = DsModel::Diffeomorphic(
        DiffeoDs::new(&DiffeoSpec {
            chain: random_diffeo_chain(&mut rng, 150, 3, 0.9),
            goal: vec![0.0; 3],
            scaling: Some(vec![
                vec![2.0, 0.0, 0.0],
                vec![0.0, 1.0, 0.0],
                vec![0.0, 0.0, 1.0],
            ]),
            base: None,
        })
        .unwrap(),
    );
    let lmds = DsModel::Lmds(
        Lmds::new(
            seds.clone(),
            Gp::new(&random_gp(&mut rng, 200, 3, 4)).unwrap(),
            LmdsOptions {
                kind: ModulationKind::AxisAngle,
                goal: seds.goal().unwrap().to_vec(),
                goal_radius: 0.1,
                blend_width: 0.1,
                kappa_min: -0.9,
                kappa_max: None,
            },
        )
        .unwrap(),
    );
    let sm = DsModel::SpeedModulated(
        SpeedModulated::new(
            lmds.clone(),
            SpeedSource::Gp(Gp::new(&random_gp(&mut rng, 50, 3, 1)).unwrap()),
            seds.goal().unwrap().to_vec(),
            1e-3,
            1e-6,
            0.1,
        )
        .unwrap(),
    );
    // max_speed small enough that the limit is active at most points, and large enough that
    // it is inactive at some: both branches run.
    let sl = DsModel::SpeedLimited(SpeedLimited::new(lmds.clone(), 0.5).unwrap());
    let sl_seds = DsModel::SpeedLimited(SpeedLimited::new(seds.clone(), 1e-3).unwrap());
    for model in [&seds, &diffeo, &lmds, &sm, &sl, &sl_seds] {
        let mut ws = Workspace::for_field(model);
        let mut xs: Vec<Vec<f64>> = (0..100).map(|_| rng.vec(3, 1.0)).collect();
        // far away the mixture takes its scale-safe branch (every quadratic form overflows)
        xs.extend([vec![1e200, -1e200, 3e199], vec![-1e160, 0.0, 1e160]]);
        let mut out = [0.0; 3];
        let before = ALLOCS.load(Ordering::SeqCst);
        for x in &xs {
            ws.velocity(model, x, &mut out).unwrap();
        }
        let after = ALLOCS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "{} allocated {} times",
            model.type_name(),
            after - before
        );
    }
    // the one-call controller step of the 1 kHz loop (DS command + DLS IK)
    let ik = dsmotion_core::ik::DlsIk::new(
        [-2.7, -1.5, -2.7, -2.9, -2.7, 0.2, -2.7],
        [2.7, 1.5, 2.7, -0.3, 2.7, 3.5, 2.7],
        5.0,
        6.0,
        1e-4,
        [0.46, 0.46, 0.46, 0.46, 0.38, 0.38, 0.38],
        4.7,
    )
    .unwrap();
    let jacs: Vec<[f64; 42]> = (0..20)
        .map(|_| rng.vec(42, 0.5).try_into().unwrap())
        .collect();
    let mut scratch = vec![0.0; seds.scratch_len()];
    let (mut v, mut out) = ([0.0; 3], [0.0; 7]);
    let before = ALLOCS.load(Ordering::SeqCst);
    for (i, j) in jacs.iter().enumerate() {
        let x = [0.1 * i as f64, -0.2, 0.3];
        dsmotion_core::ik::command(&seds, &mut scratch, &x, 0.5, 100.0, 0.3, &mut v).unwrap();
        let task = [v[0], v[1], v[2], 0.1, 0.0, -0.1];
        let q = [0.1 * i as f64, 0.2, -0.1, -1.5, 0.0, 1.5, 0.7];
        ik.solve(j, &q, &[0.0; 7], &task, &mut out);
    }
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst) - before,
        0,
        "the controller step allocated"
    );
    assert!(out.iter().all(|o| o.is_finite()));
}
