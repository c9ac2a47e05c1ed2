//! Property/fuzz target over model-file parsing (`DsModel::from_json`), stable toolchain.
//!
//! A seeded mutation loop over valid model files of every type: each case mutates the JSON tree
//! (numbers set to extreme, signed, tiny or huge values, keys deleted or duplicated, arrays cut or
//! grown, types swapped) or the text (bytes flipped, cut, inserted). The oracle: `from_json` either
//! returns an `Err` (a `CoreError`, i.e. typed) or a model whose stability claims hold when
//! re-checked here independently of the core's validation code (Cholesky instead of eigenvalues,
//! `hypot` norms, Φ(0) recomputed, exact goals), and evaluating it never panics.
//!
//! `cargo test` runs `DEFAULT_CASES`; `DSMOTION_FUZZ_CASES=1000000 cargo test --release --test
//! spec_fuzz` runs more (`DSMOTION_FUZZ_SEED` picks the seed).

use dsmotion_core::testing::*;
use dsmotion_core::*;
use nalgebra::DMatrix;
use serde_json::{json, Value};

const DEFAULT_CASES: usize = 3000;

fn doc(model: Value) -> Value {
    json!({"format": FORMAT_NAME, "schema_version": SCHEMA_VERSION, "model": model, "metadata": {"k": 1}})
}

fn spec_value(spec: &ModelSpec) -> Value {
    serde_json::to_value(spec).unwrap()
}

/// One valid file of every model type (and a few nestings).
fn seeds() -> Vec<String> {
    let mut rng = Rng::new(2024);
    let lin2 = LinearSpec {
        a: stable(&mut rng, 2),
        goal: vec![0.3, -0.2],
    };
    let lin3 = LinearSpec {
        a: stable(&mut rng, 3),
        goal: vec![0.1, 0.2, 0.3],
    };
    let seds2 = random_seds(&mut rng, 3, 2);
    let seds3 = random_seds(&mut rng, 2, 3);
    let gmr = GmrSpec {
        priors: vec![0.5, 0.5],
        means: vec![vec![0.0, 1.0], vec![1.0, 0.0]],
        covariances: vec![spd(&mut rng, 2), spd(&mut rng, 2)],
        slopes: vec![vec![vec![0.1, 0.2]], vec![vec![-0.3, 0.1]]],
        offsets: vec![vec![0.5], vec![0.7]],
    };
    let diffeo = DiffeoSpec {
        chain: random_diffeo_chain(&mut rng, 4, 2, 0.8),
        goal: vec![0.3, -0.2],
        scaling: Some(vec![vec![2.0, 0.0], vec![0.0, 0.5]]),
        base: Some(vec![vec![1.0, 0.5], vec![-0.5, 2.0]]),
    };
    let diffeo3 = DiffeoSpec {
        chain: random_diffeo_chain(&mut rng, 3, 3, 0.9),
        goal: vec![0.1, 0.2, 0.3],
        scaling: None,
        base: None,
    };
    let lmds2 = LmdsSpec {
        base: Box::new(ModelSpec::Linear(lin2.clone())),
        gp: random_gp(&mut rng, 5, 2, 2),
        kind: ModulationKind::Angle,
        goal: lin2.goal.clone(),
        goal_radius: 0.05,
        blend_width: 0.1,
        kappa_min: -0.9,
        kappa_max: Some(2.0),
    };
    let lmds3 = LmdsSpec {
        base: Box::new(ModelSpec::Diffeomorphic(diffeo3.clone())),
        gp: random_gp(&mut rng, 4, 3, 4),
        kind: ModulationKind::AxisGamma,
        goal: diffeo3.goal.clone(),
        goal_radius: 0.0,
        blend_width: 0.0,
        kappa_min: -0.5,
        kappa_max: None,
    };
    let sm_const = SpeedModulatedSpec {
        base: Box::new(ModelSpec::Seds(seds2.clone())),
        speed: SpeedSpec::Constant { value: 0.4 },
        goal: seds2.goal.clone(),
        floor: 1e-3,
        epsilon: 1e-6,
        brake_radius: 0.1,
    };
    let sm_gp = SpeedModulatedSpec {
        base: Box::new(ModelSpec::Lmds(lmds3.clone())),
        speed: SpeedSpec::Gp {
            gp: random_gp(&mut rng, 4, 3, 1),
        },
        goal: diffeo3.goal.clone(),
        floor: 1e-2,
        epsilon: 1e-6,
        brake_radius: 0.0,
    };
    let sm_gmr = SpeedModulatedSpec {
        base: Box::new(ModelSpec::Diffeomorphic(diffeo.clone())),
        speed: SpeedSpec::Gmr { gmr: gmr.clone() },
        goal: diffeo.goal.clone(),
        floor: 1e-3,
        epsilon: 1e-6,
        brake_radius: 0.05,
    };
    let mut trees = vec![
        spec_value(&ModelSpec::Linear(lin2)),
        spec_value(&ModelSpec::Linear(lin3)),
        spec_value(&ModelSpec::Seds(seds2)),
        spec_value(&ModelSpec::Seds(seds3)),
        spec_value(&ModelSpec::Gmr(gmr)),
        spec_value(&ModelSpec::Diffeomorphic(diffeo)),
        spec_value(&ModelSpec::Diffeomorphic(diffeo3)),
        spec_value(&ModelSpec::Lmds(lmds2)),
        spec_value(&ModelSpec::Lmds(lmds3)),
        spec_value(&ModelSpec::SpeedModulated(sm_const.clone())),
        spec_value(&ModelSpec::SpeedModulated(sm_gp)),
        spec_value(&ModelSpec::SpeedModulated(sm_gmr)),
    ];
    // the speed limit, written by hand so that this file does not depend on its Rust names
    trees.push(json!({"type": "speed_limited", "base": spec_value(&ModelSpec::SpeedModulated(sm_const)), "max_speed": 0.7}));
    let out: Vec<String> = trees
        .into_iter()
        .map(|t| serde_json::to_string_pretty(&doc(t)).unwrap())
        .collect();
    for s in &out {
        DsModel::from_json(s).unwrap_or_else(|e| panic!("seed file does not load: {e}\n{s}"));
    }
    out
}

const SPECIAL: [f64; 16] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e308,
    -1e308,
    1.7976931348623157e308,
    1e-308,
    5e-324,
    -5e-324,
    1e154,
    1e-160,
    9e307,
    0.5,
    2.0,
    1e16,
];

fn numbers(v: &Value, out: &mut Vec<Vec<PathStep>>, path: &mut Vec<PathStep>) {
    match v {
        Value::Number(_) => out.push(path.clone()),
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(PathStep::Index(i));
                numbers(x, out, path);
                path.pop();
            }
        }
        Value::Object(o) => {
            for (k, x) in o {
                path.push(PathStep::Key(k.clone()));
                numbers(x, out, path);
                path.pop();
            }
        }
        _ => {}
    }
}

fn nodes(v: &Value, out: &mut Vec<Vec<PathStep>>, path: &mut Vec<PathStep>) {
    out.push(path.clone());
    match v {
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(PathStep::Index(i));
                nodes(x, out, path);
                path.pop();
            }
        }
        Value::Object(o) => {
            for (k, x) in o {
                path.push(PathStep::Key(k.clone()));
                nodes(x, out, path);
                path.pop();
            }
        }
        _ => {}
    }
}

#[derive(Clone, Debug)]
enum PathStep {
    Key(String),
    Index(usize),
}

fn at<'a>(v: &'a mut Value, path: &[PathStep]) -> &'a mut Value {
    let mut cur = v;
    for s in path {
        cur = match s {
            PathStep::Key(k) => cur.get_mut(k.as_str()).unwrap(),
            PathStep::Index(i) => cur.get_mut(*i).unwrap(),
        };
    }
    cur
}

fn pick<T: Clone>(rng: &mut Rng, xs: &[T]) -> T {
    xs[(rng.next_u64() % xs.len() as u64) as usize].clone()
}

/// One structural mutation of the tree.
fn mutate_tree(rng: &mut Rng, v: &mut Value) {
    let mut nums = vec![];
    numbers(v, &mut nums, &mut vec![]);
    let mut all = vec![];
    nodes(v, &mut all, &mut vec![]);
    match rng.next_u64() % 10 {
        0..=4 if !nums.is_empty() => {
            let p = pick(rng, &nums);
            let x = at(v, &p);
            let old = x.as_f64().unwrap_or(0.0);
            let new = match rng.next_u64() % 5 {
                0 => pick(rng, &SPECIAL),
                1 => -old,
                2 => old * pick(rng, &[1e300, 1e-300, 1e10, -1e10, 1.0 + 1e-15, 3.0]),
                3 => old + pick(rng, &[1e-12, -1e-12, 1.0, -1.0]),
                _ => rng.normal() * 10f64.powi((rng.next_u64() % 40) as i32 - 20),
            };
            *x = serde_json::Number::from_f64(new)
                .map(Value::Number)
                .unwrap_or(Value::Null);
        }
        5 => {
            // delete a key or an array element
            let p = pick(rng, &all);
            match at(v, &p) {
                Value::Object(o) if !o.is_empty() => {
                    let k = pick(rng, &o.keys().cloned().collect::<Vec<_>>());
                    o.remove(&k);
                }
                Value::Array(a) if !a.is_empty() => {
                    let i = (rng.next_u64() % a.len() as u64) as usize;
                    a.remove(i);
                }
                _ => {}
            }
        }
        6 => {
            // grow an array by a copy of one of its elements
            let p = pick(rng, &all);
            if let Value::Array(a) = at(v, &p) {
                if !a.is_empty() {
                    let e = a[(rng.next_u64() % a.len() as u64) as usize].clone();
                    a.push(e);
                }
            }
        }
        7 => {
            // replace a node by another kind of value
            let p = pick(rng, &all);
            *at(v, &p) = pick(
                rng,
                &[
                    json!(null),
                    json!(true),
                    json!("x"),
                    json!([]),
                    json!({}),
                    json!(1.0),
                    json!([[1.0]]),
                ],
            );
        }
        8 => {
            // swap a type tag or a kind
            let p = pick(rng, &all);
            if let Value::Object(o) = at(v, &p) {
                if rng.next_u64() % 4 == 0 && (o.contains_key("type") || o.contains_key("kind")) {
                    // a numeric tag (serde would read it as a variant index): must be rejected
                    let key = if o.contains_key("type") {
                        "type"
                    } else {
                        "kind"
                    };
                    o.insert(key.into(), json!(rng.next_u64() % 7));
                } else if o.contains_key("type") {
                    o.insert(
                        "type".into(),
                        json!(pick(
                            rng,
                            &[
                                "linear",
                                "gmr",
                                "seds",
                                "diffeomorphic",
                                "lmds",
                                "speed_modulated",
                                "speed_limited",
                                "constant",
                                "gp"
                            ]
                        )),
                    );
                } else if o.contains_key("kind") {
                    o.insert(
                        "kind".into(),
                        json!(pick(rng, &["angle", "axis_angle", "axis_gamma"])),
                    );
                }
            }
        }
        _ => {
            // copy a subtree over another (shapes and dimensions mix)
            let a = pick(rng, &all);
            let b = pick(rng, &all);
            let src = at(v, &a).clone();
            if !b.is_empty() {
                *at(v, &b) = src;
            }
        }
    }
}

/// One textual mutation: duplicate a key, flip/insert/cut bytes.
fn mutate_text(rng: &mut Rng, s: &str) -> String {
    let bytes = s.as_bytes();
    match rng.next_u64() % 4 {
        0 => {
            // duplicate one `"key": value` line inside its object
            let lines: Vec<&str> = s.lines().collect();
            let i = (rng.next_u64() % lines.len() as u64) as usize;
            if lines[i].trim_start().starts_with('"') && lines[i].contains(':') {
                let mut l = lines[i].to_string();
                if !l.trim_end().ends_with(',') {
                    l.push(',');
                }
                let mut out: Vec<String> = lines.iter().map(|x| x.to_string()).collect();
                out.insert(i, l);
                return out.join("\n");
            }
            s.to_string()
        }
        1 => {
            let mut b = bytes.to_vec();
            let i = (rng.next_u64() % b.len() as u64) as usize;
            b[i] = pick(rng, b"{}[],:\"0123456789.eE-+ nx");
            String::from_utf8_lossy(&b).into_owned()
        }
        2 => {
            let i = (rng.next_u64() % bytes.len() as u64) as usize;
            String::from_utf8_lossy(&bytes[..i]).into_owned()
        }
        _ => {
            let mut b = bytes.to_vec();
            let i = (rng.next_u64() % b.len() as u64) as usize;
            let ins: &[u8] = pick(
                rng,
                &[
                    &b"1e999"[..],
                    b"-",
                    b"9",
                    b"0.",
                    b",",
                    b"\"a\":1,",
                    b"[",
                    b"NaN",
                ],
            );
            b.splice(i..i, ins.iter().cloned());
            String::from_utf8_lossy(&b).into_owned()
        }
    }
}

// ------------------------------------------------------------------------------------------------
// The independent re-check of a loaded model's claims
// ------------------------------------------------------------------------------------------------

fn max_abs(m: &[f64]) -> f64 {
    m.iter().fold(0.0f64, |s, v| s.max(v.abs()))
}

/// `A + Aᵀ` negative definite, by Cholesky of `−(A + Aᵀ)/2` after dividing by `max |A|`.
fn sym_negative_definite(rows: &[Vec<f64>]) -> bool {
    let d = rows.len();
    let flat: Vec<f64> = rows.iter().flatten().cloned().collect();
    if flat.iter().any(|v| !v.is_finite()) {
        return false;
    }
    let s = max_abs(&flat);
    if s == 0.0 {
        return false;
    }
    let a = DMatrix::from_row_slice(d, d, &flat) / s;
    let m = -(&a + a.transpose()) * 0.5;
    m.cholesky()
        .is_some_and(|c| c.l().iter().all(|v| v.is_finite()))
}

fn hypot_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |acc, x| acc.hypot(*x))
}

fn phi0(ch: &ChainSpec) -> Vec<f64> {
    let d = ch.centers.first().map(|c| c.len()).unwrap_or(0);
    let mut y = vec![0.0; d];
    for j in 0..ch.rhos.len() {
        let dist = hypot_norm(
            &y.iter()
                .zip(&ch.centers[j])
                .map(|(a, b)| a - b)
                .collect::<Vec<_>>(),
        );
        let e = (ch.rhos[j] * dist) * (ch.rhos[j] * dist);
        let k = (-e).exp();
        for i in 0..d {
            y[i] += k * ch.vectors[j][i];
        }
    }
    y
}

/// Violations of the claims of a loaded spec; returns the spec's goal (if any).
fn recheck(spec: &ModelSpec, out: &mut Vec<String>) -> Option<Vec<f64>> {
    match spec {
        ModelSpec::Linear(s) => {
            if !sym_negative_definite(&s.a) {
                out.push("linear: A + Aᵀ not negative definite".into());
            }
            Some(s.goal.clone())
        }
        ModelSpec::Gmr(_) => None,
        ModelSpec::Seds(s) => {
            for (k, a) in s.a.iter().enumerate() {
                if !sym_negative_definite(a) {
                    out.push(format!("seds: a[{k}] + a[{k}]ᵀ not negative definite"));
                }
            }
            if s.priors.iter().any(|p| !(*p > 0.0) || !p.is_finite()) {
                out.push("seds: a prior is not positive".into());
            }
            Some(s.goal.clone())
        }
        ModelSpec::Diffeomorphic(s) => {
            for j in 0..s.chain.rhos.len() {
                let r = s.chain.rhos[j];
                if !(r > 0.0) || !(r * hypot_norm(&s.chain.vectors[j]) < INVERTIBILITY_BOUND) {
                    out.push(format!("diffeo: translation {j} violates the bound"));
                }
            }
            if !s.chain.rhos.is_empty() {
                let p = phi0(&s.chain);
                let vmax = s
                    .chain
                    .vectors
                    .iter()
                    .map(|v| hypot_norm(v))
                    .fold(0.0, f64::max);
                if !(hypot_norm(&p) <= 1e-8 * vmax) {
                    out.push(format!("diffeo: Φ(0) = {p:?} is not 0"));
                }
            }
            if let Some(b) = &s.base {
                let neg: Vec<Vec<f64>> = b.iter().map(|r| r.iter().map(|v| -v).collect()).collect();
                if !sym_negative_definite(&neg) {
                    out.push("diffeo: B + Bᵀ not positive definite".into());
                }
            }
            if let Some(sc) = &s.scaling {
                let d = sc.len();
                let flat: Vec<f64> = sc.iter().flatten().cloned().collect();
                let m = DMatrix::from_row_slice(d, d, &flat) / max_abs(&flat);
                let sv = m.singular_values();
                if !(sv.min() > 1e-13 * sv.max()) {
                    out.push("diffeo: scaling singular".into());
                }
            }
            Some(s.goal.clone())
        }
        ModelSpec::Lmds(s) => {
            let g = recheck(&s.base, out);
            if let Some(g) = g {
                if g != s.goal {
                    out.push(format!("lmds: goal {:?} is not the base's {g:?}", s.goal));
                }
            }
            if !(s.kappa_min > -1.0 && s.kappa_min <= 0.0) {
                out.push("lmds: kappa_min".into());
            }
            Some(s.goal.clone())
        }
        ModelSpec::SpeedModulated(s) => {
            let g = recheck(&s.base, out);
            if let Some(g) = g {
                if g != s.goal {
                    out.push(format!(
                        "speed_modulated: goal {:?} is not the base's {g:?}",
                        s.goal
                    ));
                }
            }
            if !(s.floor > 0.0 && s.epsilon > 0.0 && s.brake_radius >= 0.0) {
                out.push("speed_modulated: floor/epsilon/brake_radius".into());
            }
            if let SpeedSpec::Constant { value } = s.speed {
                if !(value > 0.0 && value.is_finite()) {
                    out.push("speed_modulated: constant speed".into());
                }
            }
            Some(s.goal.clone())
        }
        #[allow(unreachable_patterns)]
        other => {
            // speed_limited (and any later wrapper): re-check the base through the JSON form
            let v = serde_json::to_value(other).unwrap();
            if let Some(ms) = v.get("max_speed").and_then(|m| m.as_f64()) {
                if !(ms > 0.0 && ms.is_finite()) {
                    out.push("speed_limited: max_speed".into());
                }
            }
            let base: ModelSpec =
                serde_json::from_value(v.get("base").cloned().expect("a wrapper has a base"))
                    .unwrap();
            recheck(&base, out)
        }
    }
}

/// `true` when a `"type"` or `"kind"` inside the model is a number (metadata has no such keys here).
fn numeric_tag(text: &str) -> bool {
    fn walk(v: &Value) -> bool {
        match v {
            Value::Object(o) => o
                .iter()
                .any(|(k, x)| ((k == "type" || k == "kind") && x.is_number()) || walk(x)),
            Value::Array(a) => a.iter().any(walk),
            _ => false,
        }
    }
    serde_json::from_str::<Value>(text)
        .map(|v| v.get("model").is_some_and(walk))
        .unwrap_or(false)
}

fn run_cases(n: usize, seed: u64) -> (usize, usize) {
    let files = seeds();
    let trees: Vec<Value> = files
        .iter()
        .map(|f| serde_json::from_str(f).unwrap())
        .collect();
    let mut rng = Rng::new(seed);
    let (mut loaded, mut rejected) = (0, 0);
    for case in 0..n {
        let i = (rng.next_u64() % files.len() as u64) as usize;
        let text = if rng.next_u64() % 4 == 0 {
            mutate_text(&mut rng, &files[i])
        } else {
            let mut t = trees[i].clone();
            for _ in 0..1 + rng.next_u64() % 3 {
                mutate_tree(&mut rng, &mut t);
            }
            serde_json::to_string_pretty(&t).unwrap()
        };
        let res = std::panic::catch_unwind(|| DsModel::from_json(&text));
        let Ok(res) = res else {
            panic!("case {case}: from_json panicked on\n{text}")
        };
        match res {
            Err(CoreError::ModelFile { .. }) => rejected += 1,
            Ok(_) if numeric_tag(&text) => {
                panic!("case {case}: a numeric model tag was accepted\n{text}")
            }
            Err(e) => panic!("case {case}: from_json returned a non-file error {e:?}"),
            Ok((model, _)) => {
                loaded += 1;
                let mut v = vec![];
                recheck(&model.spec(), &mut v);
                assert!(
                    v.is_empty(),
                    "case {case}: a loaded model violates its claims: {v:?}\n{text}"
                );
                let d = model.dim();
                let ok = std::panic::catch_unwind(|| {
                    let mut r = Rng::new(case as u64);
                    for scale in [1e-3, 1.0, 1e3, 1e100] {
                        let x = r.vec(d, scale);
                        let _ = model.velocity(&x);
                    }
                });
                assert!(
                    ok.is_ok(),
                    "case {case}: evaluating a loaded model panicked\n{text}"
                );
            }
        }
    }
    (loaded, rejected)
}

#[test]
fn mutated_model_files_are_rejected_or_stable() {
    let n = std::env::var("DSMOTION_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_CASES);
    let seed = std::env::var("DSMOTION_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7);
    let (loaded, rejected) = run_cases(n, seed);
    eprintln!("spec_fuzz: {n} cases, {loaded} loaded (all re-checked stable), {rejected} rejected");
    // the loop must exercise both outcomes, or it tests nothing
    assert!(
        loaded > n / 20 && rejected > n / 5,
        "loaded {loaded}, rejected {rejected}"
    );
}
