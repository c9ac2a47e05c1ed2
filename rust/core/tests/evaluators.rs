//! Properties of every evaluator, checked without Python.

use dsmotion_core::testing::*;
use dsmotion_core::*;

#[test]
fn translation_inverse_round_trip_and_bound() {
    let mut rng = Rng::new(1);
    for d in [1, 2, 3, 5] {
        for _ in 0..200 {
            let frac = rng.range(0.05, 0.999);
            let spec = random_chain(&mut rng, 1, d, frac);
            let t = LocalTranslation::new(&TranslationSpec {
                center: spec.centers[0].clone(),
                vector: spec.vectors[0].clone(),
                rho: spec.rhos[0],
            })
            .unwrap();
            let x = rng.vec(d, 1.5);
            let mut y = vec![0.0; d];
            let mut back = vec![0.0; d];
            t.inverse_into(&x, &mut y).unwrap();
            t.forward_into(&y, &mut back);
            assert!(
                max_abs_diff(&back, &x) < 1e-12,
                "d={d} x={x:?} back={back:?}"
            );
        }
    }
    // the bound itself is rejected, just below it is accepted
    let v = vec![1.0, 0.0];
    let at = TranslationSpec {
        center: vec![0.0, 0.0],
        vector: v.clone(),
        rho: INVERTIBILITY_BOUND,
    };
    let err = LocalTranslation::new(&at).unwrap_err();
    assert!(
        matches!(err, CoreError::InvalidParameter { ref name, .. } if name == "rho"),
        "{err}"
    );
    assert!(err.to_string().contains("invertibility bound"));
    let below = TranslationSpec {
        rho: INVERTIBILITY_BOUND * (1.0 - 1e-9),
        ..at
    };
    let t = LocalTranslation::new(&below).unwrap();
    // worst case for Newton: near the point where h' is smallest
    let mut y = vec![0.0; 2];
    for i in 0..2001 {
        let x = [-2.0 + 4.0 * i as f64 / 2000.0, 0.0];
        t.inverse_into(&x, &mut y).unwrap();
        let mut back = vec![0.0; 2];
        t.forward_into(&y, &mut back);
        assert!(max_abs_diff(&back, &x) < 1e-10, "x={x:?}");
    }
}

#[test]
fn translation_rejects_bad_parameters() {
    let ok = TranslationSpec {
        center: vec![0.0, 0.0],
        vector: vec![0.1, 0.0],
        rho: 1.0,
    };
    for (spec, name) in [
        (
            TranslationSpec {
                rho: 0.0,
                ..ok.clone()
            },
            "rho",
        ),
        (
            TranslationSpec {
                rho: -1.0,
                ..ok.clone()
            },
            "rho",
        ),
        (
            TranslationSpec {
                rho: f64::NAN,
                ..ok.clone()
            },
            "rho",
        ),
        (
            TranslationSpec {
                center: vec![0.0, f64::INFINITY],
                ..ok.clone()
            },
            "center",
        ),
        (
            TranslationSpec {
                vector: vec![0.1],
                ..ok.clone()
            },
            "vector",
        ),
    ] {
        match LocalTranslation::new(&spec) {
            Err(CoreError::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{spec:?} gave {other:?}"),
        }
    }
}

#[test]
fn chain_jacobian_matches_finite_differences_and_det_is_positive() {
    let mut rng = Rng::new(2);
    for d in [2, 3, 4] {
        let spec = random_chain(&mut rng, 20, d, 0.9);
        let chain = Chain::new(&spec, d).unwrap();
        for _ in 0..20 {
            let x = rng.vec(d, 1.0);
            let mut jac = vec![0.0; d * d];
            let mut s = vec![0.0; 2 * d];
            chain.jacobian_into(&x, &mut jac, &mut s);
            let f = |x: &[f64]| {
                let mut o = vec![0.0; x.len()];
                chain.forward_into(x, &mut o);
                o
            };
            let fd = fd_jacobian(&f, &x, 1e-6);
            assert!(
                max_abs_diff(&jac, &fd) < 1e-6 * (1.0 + norm(&fd)),
                "{jac:?} vs {fd:?}"
            );
            let det = chain.jacobian_determinant(&x, &mut s);
            assert!(det > 0.0);
            let m = nalgebra::DMatrix::from_row_slice(d, d, &jac);
            assert!((m.determinant() - det).abs() < 1e-9 * det.abs().max(1.0));
            let mut y = vec![0.0; d];
            let mut back = vec![0.0; d];
            chain.inverse_into(&x, &mut y).unwrap();
            chain.forward_into(&y, &mut back);
            assert!(max_abs_diff(&back, &x) < 1e-10);
        }
    }
}

#[test]
fn gmr_jacobian_matches_finite_differences() {
    let mut rng = Rng::new(3);
    for d in [1, 2, 3, 6] {
        let spec = random_seds(&mut rng, 4, d);
        let seds = Seds::new(&spec).unwrap();
        let mix = seds.mixture();
        for _ in 0..10 {
            let x = rng.vec(d, 1.5);
            let mut jac = vec![0.0; d * d];
            let mut s = vec![0.0; mix.jacobian_scratch_len()];
            mix.jacobian_into(&x, &mut jac, &mut s);
            let f = |x: &[f64]| seds.velocity(x).unwrap();
            let fd = fd_jacobian(&f, &x, 1e-6);
            assert!(
                max_abs_diff(&jac, &fd) < 1e-5 * (1.0 + norm(&fd)),
                "d={d}: {jac:?} vs {fd:?}"
            );
        }
    }
}

#[test]
fn seds_far_points_are_finite_and_follow_the_dominant_component() {
    let mut rng = Rng::new(4);
    let spec = random_seds(&mut rng, 7, 3);
    let seds = Seds::new(&spec).unwrap();
    for scale in [1e3, 1e6] {
        let x: Vec<f64> = rng.vec(3, scale);
        let v = seds.velocity(&x).unwrap();
        assert!(v.iter().all(|c| c.is_finite()));
        let mut h = vec![0.0; 7];
        let mut z = vec![0.0; 3];
        seds.mixture().responsibilities(&x, &mut h, &mut z);
        let s: f64 = h.iter().sum();
        assert!((s - 1.0).abs() < 1e-12);
        // the velocity is a convex combination of the experts
        let e: Vec<f64> = (0..3).map(|i| x[i] - spec.goal[i]).collect();
        let mut expect = [0.0; 3];
        for k in 0..7 {
            for i in 0..3 {
                expect[i] += h[k] * (0..3).map(|j| spec.a[k][i][j] * e[j]).sum::<f64>();
            }
        }
        assert!(max_abs_diff(&v, &expect) <= 1e-9 * norm(&expect));
    }
}

#[test]
fn seds_rejects_unstable_and_malformed_parameters() {
    let mut rng = Rng::new(5);
    let good = random_seds(&mut rng, 2, 2);
    let mut bad_a = good.clone();
    bad_a.a[1] = vec![vec![0.1, 0.0], vec![0.0, -1.0]];
    let cases: Vec<(SedsSpec, &str)> = vec![
        (bad_a, "a[1]"),
        (
            SedsSpec {
                priors: vec![1.0, -0.5],
                ..good.clone()
            },
            "priors",
        ),
        (
            SedsSpec {
                priors: vec![],
                ..good.clone()
            },
            "priors",
        ),
        (
            SedsSpec {
                covariances: vec![
                    good.covariances[0].clone(),
                    vec![vec![1.0, 2.0], vec![2.0, 1.0]],
                ],
                ..good.clone()
            },
            "covariances[1]",
        ),
        (
            SedsSpec {
                covariances: vec![
                    good.covariances[0].clone(),
                    vec![vec![1.0, 0.5], vec![0.0, 1.0]],
                ],
                ..good.clone()
            },
            "covariances[1]",
        ),
        (
            SedsSpec {
                goal: vec![0.0, f64::NAN],
                ..good.clone()
            },
            "goal",
        ),
        (
            SedsSpec {
                means: vec![vec![0.0, 0.0]],
                ..good.clone()
            },
            "means",
        ),
    ];
    for (spec, name) in cases {
        match Seds::new(&spec) {
            Err(CoreError::InvalidParameter { name: n, .. }) => assert_eq!(n, name, "{spec:?}"),
            other => panic!("expected an error for {name}, got {other:?}"),
        }
    }
}

#[test]
fn lyapunov_decreases_along_seds_and_diffeomorphic_fields() {
    let mut rng = Rng::new(6);
    for d in [2, 3, 5] {
        let seds = Seds::new(&random_seds(&mut rng, 5, d)).unwrap();
        let chain = random_diffeo_chain(&mut rng, 30, d, 0.9);
        let diffeo = DiffeoDs::new(&DiffeoSpec {
            chain,
            goal: rng.vec(d, 0.3),
            scaling: None,
            base: None,
        })
        .unwrap();
        let mut s = vec![0.0; 3 * d];
        for _ in 0..200 {
            let x = rng.vec(d, 2.0);
            let f = seds.velocity(&x).unwrap();
            let e: Vec<f64> = x.iter().zip(seds.goal()).map(|(a, b)| a - b).collect();
            assert!(e.iter().zip(&f).map(|(a, b)| a * b).sum::<f64>() < 0.0);
            // diffeomorphic: dV/dt along f by a small step must be negative
            let f = diffeo.velocity(&x).unwrap();
            let h = 1e-6;
            let xp: Vec<f64> = x.iter().zip(&f).map(|(a, b)| a + h * b).collect();
            let xm: Vec<f64> = x.iter().zip(&f).map(|(a, b)| a - h * b).collect();
            let dv = (diffeo.lyapunov(&xp, &mut s).unwrap()
                - diffeo.lyapunov(&xm, &mut s).unwrap())
                / (2.0 * h);
            let v = diffeo.lyapunov(&x, &mut s).unwrap();
            // dV/dt = −‖y‖² = −2V for the base −y
            assert!(
                dv < 0.0 && (dv + 2.0 * v).abs() < 1e-5 * (1.0 + v),
                "dv={dv} v={v}"
            );
        }
    }
}

#[test]
fn rollouts_converge_from_random_starts() {
    let mut rng = Rng::new(7);
    let seds = Seds::new(&random_seds(&mut rng, 3, 2)).unwrap();
    let goal = seds.goal().to_vec();
    for _ in 0..20 {
        let x0 = rng.vec(2, 3.0);
        let end = rollout::rk4_until_goal(&seds, &x0, &goal, 0.01, 1e-3, 200_000).unwrap();
        assert!(end.reached, "from {x0:?}");
    }
    let chain = random_diffeo_chain(&mut rng, 20, 2, 0.9);
    let diffeo = DiffeoDs::new(&DiffeoSpec {
        chain,
        goal: vec![0.0, 0.0],
        scaling: None,
        base: None,
    })
    .unwrap();
    let mut fixed = [0.0; 2];
    diffeo.chain().forward_into(&[0.0, 0.0], &mut fixed);
    for _ in 0..20 {
        let x0 = rng.vec(2, 3.0);
        let end = rollout::rk4_until_goal(&diffeo, &x0, &fixed, 0.01, 1e-3, 200_000).unwrap();
        assert!(end.reached, "from {x0:?}");
    }
}

#[test]
fn gp_matches_a_hand_computed_case() {
    // one training point: mean(x) = σ_f² k(x, x₁) y / (σ_f² + σ_n²)
    let spec = GpSpec {
        inputs: vec![vec![1.0, 2.0]],
        outputs: vec![vec![3.0, -1.0]],
        length_scales: vec![2.0, 0.5],
        signal_variance: 1.5,
        noise_variance: 0.5,
    };
    let gp = Gp::new(&spec).unwrap();
    let x = [0.0, 2.5];
    let mut out = [0.0; 2];
    let mut s = [0.0; 2];
    gp.predict_into(&x, &mut out, &mut s);
    let k = 1.5 * (-0.5f64 * ((1.0 / 2.0f64).powi(2) + (0.5 / 0.5f64).powi(2))).exp();
    assert!((out[0] - k * 3.0 / 2.0).abs() < 1e-15);
    assert!((out[1] + k / 2.0).abs() < 1e-15);
    let mut s2 = [0.0; 3];
    let var = gp.variance(&x, &mut s2);
    assert!((var - (1.5 - k * k / 2.0)).abs() < 1e-14);
    // bad hyperparameters
    for (bad, name) in [
        (
            GpSpec {
                length_scales: vec![1.0, 0.0],
                ..spec.clone()
            },
            "length_scales",
        ),
        (
            GpSpec {
                signal_variance: -1.0,
                ..spec.clone()
            },
            "signal_variance",
        ),
        (
            GpSpec {
                noise_variance: f64::NAN,
                ..spec.clone()
            },
            "noise_variance",
        ),
        (
            GpSpec {
                inputs: vec![vec![0.0, 0.0], vec![0.0, 0.0]],
                outputs: vec![vec![1.0, 1.0], vec![1.0, 1.0]],
                noise_variance: 0.0,
                ..spec.clone()
            },
            "noise_variance",
        ),
        (
            GpSpec {
                outputs: vec![],
                ..spec.clone()
            },
            "outputs",
        ),
    ] {
        match Gp::new(&bad) {
            Err(CoreError::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn rodrigues_is_a_rotation_and_continuous_at_the_series_threshold() {
    let mut rng = Rng::new(8);
    for _ in 0..500 {
        let sc = rng.range(1e-9, 3.0);
        let w = rng.vec(3, sc);
        let r = rotation::matrix_from_compact_axis_angle(&[w[0], w[1], w[2]]);
        let m = nalgebra::Matrix3::from_row_slice(&r);
        assert!((m.transpose() * m - nalgebra::Matrix3::identity()).norm() < 1e-13);
        assert!((m.determinant() - 1.0).abs() < 1e-13);
        // the axis is fixed
        let rw = m * nalgebra::Vector3::new(w[0], w[1], w[2]);
        assert!((rw - nalgebra::Vector3::new(w[0], w[1], w[2])).norm() < 1e-13 * (1.0 + norm(&w)));
    }
    let th = rotation::SERIES_THRESHOLD;
    let (a1, b1) = rotation::rodrigues_coefficients(th * (1.0 - 1e-12));
    let (a2, b2) = rotation::rodrigues_coefficients(th * (1.0 + 1e-12));
    assert!((a1 - a2).abs() < 1e-15 && (b1 - b2).abs() < 1e-14);
}

fn lmds_over_linear(goal_radius: f64) -> Lmds {
    let base = DsModel::Linear(
        LinearDs::new(&LinearSpec {
            a: vec![
                vec![-1.0, 0.0, 0.0],
                vec![0.0, -1.0, 0.0],
                vec![0.0, 0.0, -1.0],
            ],
            goal: vec![0.0; 3],
        })
        .unwrap(),
    );
    let mut rng = Rng::new(9);
    let mut gp = random_gp(&mut rng, 30, 3, 4);
    for row in gp.inputs.iter_mut() {
        for v in row.iter_mut() {
            *v += 2.0;
        }
    }
    for row in gp.outputs.iter_mut() {
        row[3] = -5.0; // κ far below −1: must be clipped
    }
    let gp = Gp::new(&gp).unwrap();
    Lmds::new(
        base,
        gp,
        LmdsOptions {
            kind: ModulationKind::AxisAngle,
            goal: vec![0.0; 3],
            goal_radius,
            blend_width: 0.2,
            kappa_min: -0.9,
            kappa_max: None,
        },
    )
    .unwrap()
}

#[test]
fn lmds_is_identity_at_the_goal_and_keeps_full_rank() {
    let lmds = lmds_over_linear(0.3);
    let mut m = [0.0; 9];
    let mut s = vec![0.0; lmds.modulation_scratch_len()];
    lmds.modulation_into(&[0.1, -0.1, 0.2], &mut m, &mut s);
    assert_eq!(m, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let mut rng = Rng::new(10);
    for _ in 0..300 {
        let x: Vec<f64> = rng.vec(3, 1.0).iter().map(|v| v + 2.0).collect();
        lmds.modulation_into(&x, &mut m, &mut s);
        let mm = nalgebra::Matrix3::from_row_slice(&m);
        let scale = mm.determinant().cbrt();
        assert!(scale >= 0.1 - 1e-12, "1 + κ̃ = {scale} fell below 1 + κ_min");
        let r = mm / scale;
        assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-12);
        let v = lmds.velocity(&x).unwrap();
        let f: Vec<f64> = x.iter().map(|c| -c).collect();
        let expect = mm * nalgebra::Vector3::from_row_slice(&f);
        assert!(max_abs_diff(&v, expect.as_slice()) < 1e-12 * (1.0 + norm(&v)));
    }
    // far from the data the modulation vanishes
    lmds.modulation_into(&[-40.0, 40.0, -40.0], &mut m, &mut s);
    assert!(max_abs_diff(&m, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]) < 1e-12);
}

#[test]
fn speed_modulation_has_the_requested_speed_and_keeps_direction() {
    let base = DsModel::Linear(
        LinearDs::new(&LinearSpec {
            a: vec![vec![-2.0, 1.0], vec![-1.0, -2.0]],
            goal: vec![1.0, 1.0],
        })
        .unwrap(),
    );
    let sm = SpeedModulated::new(
        base.clone(),
        SpeedSource::Constant(0.25),
        vec![1.0, 1.0],
        1e-3,
        1e-9,
        0.0,
    )
    .unwrap();
    let x = [3.0, -1.0];
    let v = sm.velocity(&x).unwrap();
    let f = base.velocity(&x).unwrap();
    assert!((norm(&v) - 0.25).abs() < 1e-8);
    assert!(((v[0] * f[0] + v[1] * f[1]) / (norm(&v) * norm(&f)) - 1.0).abs() < 1e-14);
    assert!(SpeedModulated::new(
        base.clone(),
        SpeedSource::Constant(0.25),
        vec![1.0, 1.0],
        0.0,
        1e-9,
        0.0
    )
    .is_err());
    assert!((logistic_start(0.5, 2.0, 10.0, 0.5) - 1.0).abs() < 1e-15);
}

#[test]
fn parallel_batch_equals_serial_batch_and_names_the_failing_row() {
    let mut rng = Rng::new(15);
    // an expensive model, so that the batch is really split (a cheap one stays on one thread)
    let m = DsModel::Diffeomorphic(
        DiffeoDs::new(&DiffeoSpec {
            chain: random_diffeo_chain(&mut rng, 40, 3, 0.8),
            goal: vec![0.0; 3],
            scaling: None,
            base: None,
        })
        .unwrap(),
    );
    assert!(5000.0 * m.cost_hint_ns() / 2e6 >= 2.0);
    let xs: Vec<f64> = rng.vec(3 * 5000, 1.0);
    let mut a = vec![0.0; xs.len()];
    let mut b = vec![0.0; xs.len()];
    m.velocity_batch(&xs, &mut a).unwrap();
    m.velocity_batch_parallel(&xs, &mut b, 3).unwrap();
    assert_eq!(a, b);
    let mut bad = xs.clone();
    bad[3 * 4321 + 1] = f64::NAN;
    match m.velocity_batch_parallel(&bad, &mut b, 3) {
        Err(CoreError::InvalidInput { name, .. }) => assert_eq!(name, "x[4321]"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn speed_limit_bounds_the_speed_keeps_the_direction_and_round_trips() {
    let mut rng = Rng::new(21);
    let seds = DsModel::Seds(Seds::new(&random_seds(&mut rng, 5, 3)).unwrap());
    // the median base speed at the test points: about half of them are limited
    let xs: Vec<Vec<f64>> = (0..500).map(|_| rng.vec(3, 4.0)).collect();
    let mut speeds: Vec<f64> = xs
        .iter()
        .map(|x| {
            seds.velocity(x)
                .unwrap()
                .iter()
                .map(|v| v * v)
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    speeds.sort_by(f64::total_cmp);
    let v_max = speeds[250];
    let m = DsModel::SpeedLimited(SpeedLimited::new(seds.clone(), v_max).unwrap());
    let (mut limited, mut equal) = (0, 0);
    for x in &xs {
        let fb = seds.velocity(x).unwrap();
        let f = m.velocity(x).unwrap();
        let (nb, n) = (
            fb.iter().map(|v| v * v).sum::<f64>().sqrt(),
            f.iter().map(|v| v * v).sum::<f64>().sqrt(),
        );
        assert!(n <= v_max * (1.0 + 1e-15), "speed {n} > {v_max}");
        if nb <= v_max {
            assert_eq!(f, fb);
            equal += 1;
        } else {
            assert!((n - v_max).abs() < 1e-14 * v_max);
            let cos: f64 = f.iter().zip(&fb).map(|(a, b)| a * b).sum::<f64>() / (n * nb);
            assert!(cos > 1.0 - 1e-14);
            limited += 1;
        }
    }
    assert!(
        limited > 50 && equal > 50,
        "both branches: {limited} limited, {equal} not"
    );
    // the Lyapunov function is the base's
    let mut s = vec![0.0; m.lyapunov_scratch_len()];
    assert_eq!(
        m.lyapunov(&[1.0, 2.0, 3.0], &mut s).unwrap(),
        seds.lyapunov(&[1.0, 2.0, 3.0], &mut s).unwrap()
    );
    // file round trip, bit for bit
    let text = m.to_json(serde_json::Value::Null).unwrap();
    assert!(text.contains("\"speed_limited\""));
    let (back, _) = DsModel::from_json(&text).unwrap();
    let x = [0.3, -2.0, 5.0];
    assert_eq!(back.velocity(&x).unwrap(), m.velocity(&x).unwrap());
    assert_eq!(back.type_name(), "speed_limited");
    // a bad limit in a file is rejected
    let mut doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    doc["model"]["max_speed"] = serde_json::json!(-0.7);
    let bad = doc.to_string();
    assert!(matches!(
        DsModel::from_json(&bad),
        Err(CoreError::ModelFile { .. })
    ));
}

#[test]
fn far_away_values_are_finite_or_typed_errors() {
    // a SEDS velocity at |x| = 1e200 is the dominant component's A_k x (was "velocity overflows")
    let spec = SedsSpec {
        priors: vec![0.5, 0.5],
        means: vec![vec![0.0, 0.0], vec![1.0, 1.0]],
        covariances: vec![
            vec![vec![1.0, 0.0], vec![0.0, 1.0]],
            vec![vec![2.0, 0.0], vec![0.0, 2.0]],
        ],
        a: vec![
            vec![vec![-1.0, 0.0], vec![0.0, -1.0]],
            vec![vec![-1.0, 2.0], vec![-2.0, -1.0]],
        ],
        goal: vec![0.0, 0.0],
    };
    let m = DsModel::Seds(Seds::new(&spec).unwrap());
    for s in [1e155, 1e200, 1e300] {
        let v = m.velocity(&[s, s]).unwrap();
        assert_eq!(v, vec![-s + 2.0 * s, -2.0 * s - s]);
    }
    let mut sc = vec![0.0; m.lyapunov_scratch_len()];
    assert_eq!(
        m.lyapunov(&[1.5e154, 0.0], &mut sc).unwrap(),
        Some(0.5 * 1.5e154 * 1.5e154)
    );
    assert!(matches!(
        m.lyapunov(&[1e160, 1e160], &mut sc),
        Err(CoreError::InvalidInput { .. })
    ));
    let r = rotation::matrix_from_compact_axis_angle(&[1e308, 1e308, 0.0]);
    assert!(r.iter().all(|v| v.is_finite()));
}
