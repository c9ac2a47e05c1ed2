//! The JSON model file: round trips, and rejection of bad files.

use dsmotion_core::testing::*;
use dsmotion_core::*;

fn composite(rng: &mut Rng) -> DsModel {
    let chain = random_diffeo_chain(rng, 10, 3, 0.8);
    let diffeo = DiffeoSpec {
        chain,
        goal: vec![0.1, 0.2, 0.3],
        scaling: Some(vec![
            vec![2.0, 0.0, 0.0],
            vec![0.0, 1.0, 0.0],
            vec![0.0, 0.0, 0.5],
        ]),
        base: None,
    };
    let lmds = LmdsSpec {
        base: Box::new(ModelSpec::Diffeomorphic(diffeo)),
        gp: random_gp(rng, 20, 3, 4),
        kind: ModulationKind::AxisAngle,
        goal: vec![0.1, 0.2, 0.3],
        goal_radius: 0.05,
        blend_width: 0.1,
        kappa_min: -0.9,
        kappa_max: Some(2.0),
    };
    let spec = ModelSpec::SpeedModulated(SpeedModulatedSpec {
        base: Box::new(ModelSpec::Lmds(lmds)),
        speed: SpeedSpec::Gp {
            gp: random_gp(rng, 10, 3, 1),
        },
        goal: vec![0.1, 0.2, 0.3],
        floor: 0.01,
        epsilon: 1e-6,
        brake_radius: 0.05,
    });
    DsModel::from_spec(&spec).unwrap()
}

#[test]
fn round_trip_is_bit_identical() {
    let mut rng = Rng::new(11);
    let m = composite(&mut rng);
    let text = m
        .to_json(serde_json::json!({"trained_on": "test"}))
        .unwrap();
    let (back, meta) = DsModel::from_json(&text).unwrap();
    assert_eq!(meta["trained_on"], "test");
    for _ in 0..200 {
        let x = rng.vec(3, 1.0);
        let a = m.velocity(&x).unwrap();
        let b = back.velocity(&x).unwrap();
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }
    let seds = DsModel::Seds(Seds::new(&random_seds(&mut rng, 7, 2)).unwrap());
    let (back, _) = DsModel::from_json(&seds.to_json(serde_json::Value::Null).unwrap()).unwrap();
    assert_eq!(back.spec(), seds.spec());
}

#[test]
fn bad_files_are_rejected_with_a_reason() {
    let mut rng = Rng::new(12);
    let seds = DsModel::Seds(Seds::new(&random_seds(&mut rng, 2, 2)).unwrap());
    let text = seds.to_json(serde_json::Value::Null).unwrap();
    let cases: Vec<(String, &str)> = vec![
        (String::new(), "empty"),
        (text[..text.len() / 2].to_string(), "truncated"),
        ("{not json".into(), "not valid JSON"),
        ("[1, 2]".into(), "not a JSON object"),
        (text.replace("dsmotion-model", "other-model"), "format"),
        (
            text.replace("\"schema_version\": 1", "\"schema_version\": 99"),
            "schema_version 99",
        ),
        (text.replace("\"seds\"", "\"sedz\""), "schema"),
    ];
    for (t, what) in cases {
        match DsModel::from_json(&t) {
            Err(CoreError::ModelFile { reason }) => {
                assert!(reason.contains(what), "{what}: {reason}")
            }
            other => panic!("{what}: {other:?}"),
        }
    }
    // hand-edited into an unstable model: A_0 = +I
    let mut doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    doc["model"]["a"][0] = serde_json::json!([[1.0, 0.0], [0.0, 1.0]]);
    match DsModel::from_json(&doc.to_string()) {
        Err(CoreError::ModelFile { reason }) => assert!(
            reason.contains("a[0]") && reason.contains("negative definite"),
            "{reason}"
        ),
        other => panic!("{other:?}"),
    }
}

#[test]
fn save_is_atomic_and_load_reads_it_back() {
    let dir = std::env::temp_dir().join(format!("dsmotion-core-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.json");
    let mut rng = Rng::new(13);
    let m = composite(&mut rng);
    m.save(&path, serde_json::Value::Null).unwrap();
    let (back, _) = DsModel::load(&path).unwrap();
    assert_eq!(back.spec(), m.spec());
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
    // a missing folder is an error, not a panic, and leaves nothing behind
    assert!(matches!(
        m.save(&dir.join("nope/m.json"), serde_json::Value::Null),
        Err(CoreError::ModelFile { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}
