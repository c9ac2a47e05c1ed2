//! The diffeomorphic DS learnt on LASA shapes that `benches/make_lasa_chains.py` saved in
//! `benches/data/lasa_diffeo`, for the chain tests (`chain_skip.rs`, `chain_walk.rs`).

use dsmotion_core::{DiffeoDs, DsModel};
use std::path::PathBuf;

/// Every model file of `benches/data/lasa_diffeo` that holds a diffeomorphic DS, with its path;
/// panics if the folder or a file cannot be read.
pub fn lasa_models() -> Vec<(String, DiffeoDs)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../benches/data/lasa_diffeo");
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("benches/data/lasa_diffeo") {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            if let (DsModel::Diffeomorphic(m), _) = DsModel::load(&path).unwrap() {
                out.push((path.display().to_string(), m));
            }
        }
    }
    out
}
