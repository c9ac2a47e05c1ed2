//! Issue 11 regressions on the Rust side: the stability checks are scale-safe (F1), goals are
//! consistent (F6), duplicate keys are refused (F8) and model files have a size cap. Each case
//! is the finding's example, through the constructors and the loader (`from_json` and `load`).

use dsmotion_core::testing::*;
use dsmotion_core::*;
use serde_json::{json, Value};

fn doc(model: Value) -> String {
    serde_json::to_string_pretty(
        &json!({"format": FORMAT_NAME, "schema_version": SCHEMA_VERSION, "model": model}),
    )
    .unwrap()
}

fn param_name(e: CoreError) -> String {
    match e {
        CoreError::InvalidParameter { name, .. } => name,
        other => panic!("expected InvalidParameter, got {other:?}"),
    }
}

/// Both loaders reject `text`; returns the two reasons.
fn rejected(text: &str) -> Vec<String> {
    let dir = std::env::temp_dir().join(format!(
        "dsmotion-file-safety-{}-{}",
        std::process::id(),
        text.len()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.json");
    std::fs::write(&path, text).unwrap();
    let out = [
        DsModel::from_json(text).map(|_| ()),
        DsModel::load(&path).map(|_| ()),
    ]
    .into_iter()
    .map(|r| match r {
        Err(CoreError::ModelFile { reason }) => reason,
        other => panic!("expected a ModelFile error, got {other:?}"),
    })
    .collect();
    let _ = std::fs::remove_dir_all(&dir);
    out
}

fn empty_chain() -> ChainSpec {
    ChainSpec {
        centers: vec![],
        vectors: vec![],
        rhos: vec![],
    }
}

#[test]
fn f1_linear_overflowing_entries() {
    let e = LinearDs::new(&LinearSpec {
        a: vec![vec![1e308]],
        goal: vec![0.0],
    })
    .unwrap_err();
    assert_eq!(param_name(e), "a");
    let text =
        doc(json!({"type": "linear", "a": [[1.0, 1e308], [1e308, -1e308]], "goal": [0.0, 0.0]}));
    for r in rejected(&text) {
        assert!(
            r.contains("`a`") && r.contains("not negative definite"),
            "{r}"
        );
    }
    // huge and tiny but stable matrices are accepted: the test is relative to the scale
    for s in [1e308, 1e-300, 5e-324] {
        LinearDs::new(&LinearSpec {
            a: vec![vec![-s, 0.0], vec![0.0, -s]],
            goal: vec![0.0, 0.0],
        })
        .unwrap();
    }
    // rotation-dominated: skew part 1e13 times the symmetric part
    LinearDs::new(&LinearSpec {
        a: vec![vec![-1.0, 1e13], vec![-1e13, -1.0]],
        goal: vec![0.0, 0.0],
    })
    .unwrap();
}

#[test]
fn f1_seds_overflowing_component() {
    let mut rng = Rng::new(3);
    let mut spec = random_seds(&mut rng, 2, 2);
    spec.a[0] = vec![vec![1e308, 0.0], vec![0.0, 1e308]];
    assert_eq!(param_name(Seds::new(&spec).unwrap_err()), "a[0]");
    let text = doc(serde_json::to_value(ModelSpec::Seds(spec)).unwrap());
    for r in rejected(&text) {
        assert!(r.contains("a[0]"), "{r}");
    }
}

#[test]
fn f1_diffeo_overflowing_base_and_huge_scaling() {
    let base = DiffeoSpec {
        chain: empty_chain(),
        goal: vec![0.0, 0.0],
        scaling: None,
        base: Some(vec![vec![-1e308, 0.0], vec![0.0, -1e308]]),
    };
    assert_eq!(param_name(DiffeoDs::new(&base).unwrap_err()), "base");
    for r in rejected(&doc(
        serde_json::to_value(ModelSpec::Diffeomorphic(base)).unwrap()
    )) {
        assert!(
            r.contains("`base`") && r.contains("not positive definite"),
            "{r}"
        );
    }
    // S = 1e308·I is well conditioned; f = −(x − x*) where S(x − x*) is finite
    let sc = DiffeoSpec {
        chain: empty_chain(),
        goal: vec![0.0, 0.0],
        scaling: Some(vec![vec![1e308, 0.0], vec![0.0, 1e308]]),
        base: None,
    };
    let m = DiffeoDs::new(&sc).unwrap();
    let v = m.velocity(&[1e-300, 0.5e-300]).unwrap();
    assert!(v[0] < 0.0 && v[1] < 0.0, "{v:?}");
    // a scaling whose inverse overflows is refused
    let tiny = DiffeoSpec {
        chain: empty_chain(),
        goal: vec![0.0],
        scaling: Some(vec![vec![5e-324]]),
        base: None,
    };
    assert_eq!(param_name(DiffeoDs::new(&tiny).unwrap_err()), "scaling");
}

#[test]
fn f1_translation_bound_is_overflow_and_underflow_safe() {
    // ρ‖v‖ = √2 > bound although ‖v‖² underflows to 0
    let c = ChainSpec {
        centers: vec![vec![9.0, 0.0]],
        vectors: vec![vec![1e-200, 1e-200]],
        rhos: vec![1e200],
    };
    assert!(Chain::new(&c, 2).is_err());
    // ‖v‖² overflows
    let c = ChainSpec {
        centers: vec![vec![9.0, 0.0]],
        vectors: vec![vec![1e160, 0.0]],
        rhos: vec![1e-161],
    };
    assert!(Chain::new(&c, 2).is_err());
}

#[test]
fn f6_diffeo_chain_must_fix_the_origin() {
    let chain = ChainSpec {
        centers: vec![vec![0.5, 0.0]],
        vectors: vec![vec![0.5, 0.0]],
        rhos: vec![1.0],
    };
    let spec = DiffeoSpec {
        chain: chain.clone(),
        goal: vec![0.0, 0.0],
        scaling: None,
        base: None,
    };
    assert_eq!(param_name(DiffeoDs::new(&spec).unwrap_err()), "chain");
    for r in rejected(&doc(
        serde_json::to_value(ModelSpec::Diffeomorphic(spec)).unwrap()
    )) {
        assert!(r.contains("`chain`") && r.contains("Φ(0)"), "{r}");
    }
    let fixed = DiffeoSpec {
        chain: zero_corrected(chain),
        goal: vec![0.0, 0.0],
        scaling: None,
        base: None,
    };
    let m = DiffeoDs::new(&fixed).unwrap();
    // Φ⁻¹(0) is a Newton solve, so the velocity at the goal is 0 to its tolerance
    assert!(norm(&m.velocity(&[0.0, 0.0]).unwrap()) < 1e-12);
    // a far translation moves the origin by exp(−42) of its vector: accepted
    let far = ChainSpec {
        centers: vec![vec![6.5, 0.0]],
        vectors: vec![vec![1.0, 0.0]],
        rhos: vec![1.0],
    };
    DiffeoDs::new(&DiffeoSpec {
        chain: far,
        goal: vec![0.0, 0.0],
        scaling: None,
        base: None,
    })
    .unwrap();
}

/// The fuzzer's C2: a scaling so small that the model's own length ‖S⁻¹‖·L leaves the float
/// range, so every representable point maps to the goal's latent point and the field is the
/// constant f(x*) ≠ 0. Refused; the same chain at a length of 1e292 is accepted.
#[test]
fn c2_diffeo_scaling_must_keep_the_model_length_representable() {
    let chain = ChainSpec {
        centers: vec![vec![50.0, 0.0]],
        vectors: vec![vec![1.0, 0.0]],
        rhos: vec![0.3],
    };
    let scaled = |s: f64| DiffeoSpec {
        chain: chain.clone(),
        goal: vec![0.0, 0.0],
        scaling: Some(vec![vec![s, 0.0], vec![0.0, s]]),
        base: None,
    };
    assert_eq!(
        param_name(DiffeoDs::new(&scaled(1e-300)).unwrap_err()),
        "scaling"
    );
    for r in rejected(&doc(serde_json::to_value(ModelSpec::Diffeomorphic(
        scaled(1e-300),
    ))
    .unwrap()))
    {
        assert!(r.contains("`scaling`") && r.contains("length"), "{r}");
    }
    DiffeoDs::new(&scaled(1e-290)).unwrap();
}

#[test]
fn f6_modulated_goal_must_be_the_base_goal() {
    let lin = json!({"type": "linear", "a": [[-1.0, 0.0], [0.0, -1.0]], "goal": [0.0, 0.0]});
    let gp = json!({"inputs": [[1.0, 1.0]], "outputs": [[0.1]], "length_scales": [1.0, 1.0], "signal_variance": 1.0, "noise_variance": 1e-4});
    let lmds = json!({"type": "lmds", "base": lin, "gp": gp, "kind": "angle", "goal": [1.0, 0.0]});
    let sm = json!({"type": "speed_modulated", "base": lin, "speed": {"type": "constant", "value": 1.0}, "goal": [0.0, 1e-3]});
    for m in [lmds, sm] {
        for r in rejected(&doc(m)) {
            assert!(r.contains("`goal`") && r.contains("base"), "{r}");
        }
    }
    let base = DsModel::Linear(
        LinearDs::new(&LinearSpec {
            a: vec![vec![-1.0, 0.0], vec![0.0, -1.0]],
            goal: vec![2.0, 3.0],
        })
        .unwrap(),
    );
    let e = SpeedModulated::new(
        base.clone(),
        SpeedSource::Constant(1.0),
        vec![2.0, 3.1],
        1e-3,
        1e-6,
        0.0,
    )
    .unwrap_err();
    assert_eq!(param_name(e), "goal");
    // a rounding-level difference is the base's goal, which is stored
    let m = SpeedModulated::new(
        base,
        SpeedSource::Constant(1.0),
        vec![2.0 + 4e-16, 3.0],
        1e-3,
        1e-6,
        0.1,
    )
    .unwrap();
    assert_eq!(m.goal(), &[2.0, 3.0]);
}

#[test]
fn f8_duplicate_keys_anywhere() {
    let good = doc(json!({"type": "linear", "a": [[-1.0, 0.0], [0.0, -1.0]], "goal": [0.0, 0.0]}));
    DsModel::from_json(&good).unwrap();
    let cases = [
        (
            "type",
            good.replacen(
                "\"type\": \"linear\"",
                "\"type\": \"seds\", \"type\": \"linear\"",
                1,
            ),
        ),
        (
            "schema_version",
            good.replacen(
                "\"schema_version\": 1",
                "\"schema_version\": 1, \"schema_version\": 1",
                1,
            ),
        ),
        (
            "a",
            good.replacen("\"goal\": [", "\"a\": [[1.0]], \"goal\": [", 1),
        ),
        (
            "model",
            good.replacen("\"format\"", "\"model\": {}, \"format\"", 1),
        ),
    ];
    for (key, text) in cases {
        assert_ne!(text, good);
        for r in rejected(&text) {
            assert!(
                r.contains(&format!("duplicate key \"{key}\"")),
                "{key}: {r}"
            );
        }
    }
}

#[test]
fn model_files_have_a_size_cap() {
    let cap = model::MAX_MODEL_FILE_BYTES as usize;
    let good = doc(json!({"type": "linear", "a": [[-1.0]], "goal": [0.0]}));
    let pad = |n: usize| {
        format!(
            "{}{}}}",
            &good[..good.len() - 1],
            " ".repeat(n - good.len())
        )
    };
    let over = pad(cap + 1);
    assert_eq!(over.len(), cap + 1);
    for r in rejected(&over) {
        assert!(
            r.contains(&format!("{} bytes", cap + 1)) && r.contains(&format!("cap of {cap} bytes")),
            "{r}"
        );
    }
    let at = pad(cap);
    DsModel::from_json(&at).unwrap();
}

#[test]
fn gp_size_is_capped() {
    let mut rng = Rng::new(5);
    let n = gp::MAX_GP_POINTS + 1;
    let spec = GpSpec {
        inputs: (0..n).map(|_| rng.vec(2, 1.0)).collect(),
        outputs: vec![vec![0.0]; n],
        length_scales: vec![1.0, 1.0],
        signal_variance: 1.0,
        noise_variance: 0.1,
    };
    match Gp::new(&spec) {
        Err(CoreError::InvalidParameter { name, reason }) => assert!(
            name == "inputs" && reason.contains(&format!("{n} points")),
            "{reason}"
        ),
        other => panic!("{other:?}"),
    }
}

#[test]
fn speed_modulation_has_no_false_equilibrium_where_the_norm_overflows() {
    // f_b = A (x − x*) is finite, but ‖f_b‖ > f64::MAX: g must still have speed μ along f_b
    let base = DsModel::Linear(
        LinearDs::new(&LinearSpec {
            a: vec![vec![-1e308, 0.0], vec![0.0, -1e308]],
            goal: vec![0.0, 0.0],
        })
        .unwrap(),
    );
    let m = SpeedModulated::new(
        base.clone(),
        SpeedSource::Constant(0.3),
        vec![0.0, 0.0],
        1e-3,
        1e-6,
        0.0,
    )
    .unwrap();
    let x = [1.5, 1.2];
    let fb = base.velocity(&x).unwrap();
    assert!(fb.iter().all(|v| v.is_finite()) && !norm(&fb).is_finite());
    let g = m.velocity(&x).unwrap();
    assert!(
        (norm(&g) - 0.3).abs() < 1e-12 && g[0] < 0.0 && g[1] < 0.0,
        "{g:?}"
    );
    assert!((g[0] / g[1] - 1.5 / 1.2).abs() < 1e-12);
    // a floor that is not a normal f64 would make μ·f/‖f‖ underflow to an exact 0
    let e = SpeedModulated::new(
        base,
        SpeedSource::Constant(0.3),
        vec![0.0, 0.0],
        5e-324,
        1e-6,
        0.0,
    )
    .unwrap_err();
    assert_eq!(param_name(e), "floor");
}

#[test]
fn model_tags_must_be_strings() {
    // serde reads a nested tag from a number as the variant index: "type": 0 was a linear model
    let lin = json!({"type": 0, "a": [[-1.0]], "goal": [0.0]});
    let ok_lin = json!({"type": "linear", "a": [[-1.0]], "goal": [0.0]});
    let gp = json!({"inputs": [[1.0, 1.0]], "outputs": [[0.1]], "length_scales": [1.0, 1.0], "signal_variance": 1.0, "noise_variance": 0.01});
    let lin2 = json!({"type": "linear", "a": [[-1.0, 0.0], [0.0, -1.0]], "goal": [0.0, 0.0]});
    let cases = [
        json!({"type": "speed_modulated", "base": lin, "speed": {"type": "constant", "value": 1.0}, "goal": [0.0]}),
        json!({"type": "speed_limited", "base": lin, "max_speed": 1.0}),
        json!({"type": "speed_modulated", "base": ok_lin, "speed": {"type": 0, "value": 1.0}, "goal": [0.0]}),
        json!({"type": "lmds", "base": lin2, "gp": gp, "kind": 0, "goal": [0.0, 0.0]}),
    ];
    for m in cases {
        for r in rejected(&doc(m.clone())) {
            assert!(r.contains("not a string"), "{m}: {r}");
        }
    }
    // metadata is free-form
    let text = serde_json::to_string(&json!({"format": FORMAT_NAME, "schema_version": 1, "model": ok_lin, "metadata": {"type": 0, "kind": [1]}})).unwrap();
    DsModel::from_json(&text).unwrap();
}

#[test]
fn modulated_models_need_a_base_with_a_goal() {
    let gmr = json!({"type": "gmr", "priors": [1.0], "means": [[0.0, 0.0]], "covariances": [[[1.0, 0.0], [0.0, 1.0]]], "slopes": [[[1.0, 0.0], [0.0, 1.0]]], "offsets": [[1.0, 0.0]]});
    let gp = json!({"inputs": [[1.0, 1.0]], "outputs": [[0.1]], "length_scales": [1.0, 1.0], "signal_variance": 1.0, "noise_variance": 0.01});
    let cases = [
        json!({"type": "lmds", "base": gmr, "gp": gp, "kind": "angle", "goal": [0.0, 0.0]}),
        json!({"type": "speed_modulated", "base": {"type": "speed_limited", "base": gmr, "max_speed": 1.0}, "speed": {"type": "constant", "value": 1.0}, "goal": [0.0, 0.0]}),
    ];
    for m in cases {
        for r in rejected(&doc(m.clone())) {
            assert!(r.contains("`base`") && r.contains("without a goal"), "{r}");
        }
    }
}
