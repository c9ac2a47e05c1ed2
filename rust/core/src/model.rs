//! Composite models and the JSON model file (format documented in `docs/model-format.md`).
//!
//! A file holds one [`ModelSpec`] tree (e.g. LMDS over a diffeomorphic DS with speed modulation).
//! Loading parses the tree and then runs the very constructors that validate new models, so a
//! file that is truncated, corrupt, of an unknown schema version, or hand-edited into an unstable
//! model is rejected. Saving writes a temporary file in the same folder, syncs it and renames it
//! over the target, so a crash never leaves a half-written model.

use crate::check;
use crate::diffeo::{DiffeoDs, DiffeoSpec};
use crate::error::{CoreError, Result};
use crate::field::VectorField;
use crate::gmm::{Gmr, GmrSpec, Seds, SedsSpec};
use crate::linear::{LinearDs, LinearSpec};
use crate::lmds::{Lmds, LmdsSpec};
use crate::modulation::{SpeedModulated, SpeedModulatedSpec};
use crate::saturation::{SpeedLimited, SpeedLimitedSpec};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// Value of the `format` field of every model file.
pub const FORMAT_NAME: &str = "dsmotion-model";
/// Schema version written by this crate; files with another version are rejected.
pub const SCHEMA_VERSION: u32 = 1;
/// Largest model file (or JSON text) accepted, in bytes: 32 MiB, about 500 times the largest model
/// the learners write on LASA (docs/model-format.md). Checked before a file is read.
pub const MAX_MODEL_FILE_BYTES: u64 = 32 << 20;

/// The parameters of any model, tagged by `"type"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ModelSpec {
    Linear(LinearSpec),
    Gmr(GmrSpec),
    Seds(SedsSpec),
    Diffeomorphic(DiffeoSpec),
    Lmds(LmdsSpec),
    SpeedModulated(SpeedModulatedSpec),
    SpeedLimited(SpeedLimitedSpec),
}

impl ModelSpec {
    pub fn type_name(&self) -> &'static str {
        match self {
            ModelSpec::Linear(_) => "linear",
            ModelSpec::Gmr(_) => "gmr",
            ModelSpec::Seds(_) => "seds",
            ModelSpec::Diffeomorphic(_) => "diffeomorphic",
            ModelSpec::Lmds(_) => "lmds",
            ModelSpec::SpeedModulated(_) => "speed_modulated",
            ModelSpec::SpeedLimited(_) => "speed_limited",
        }
    }
}

/// A validated, precomputed, immutable model.
#[derive(Debug, Clone)]
pub enum DsModel {
    Linear(LinearDs),
    Gmr(Gmr),
    Seds(Seds),
    Diffeomorphic(DiffeoDs),
    Lmds(Lmds),
    SpeedModulated(SpeedModulated),
    SpeedLimited(SpeedLimited),
}

impl DsModel {
    pub fn from_spec(spec: &ModelSpec) -> Result<Self> {
        Ok(match spec {
            ModelSpec::Linear(s) => DsModel::Linear(LinearDs::new(s)?),
            ModelSpec::Gmr(s) => DsModel::Gmr(Gmr::new(s)?),
            ModelSpec::Seds(s) => DsModel::Seds(Seds::new(s)?),
            ModelSpec::Diffeomorphic(s) => DsModel::Diffeomorphic(DiffeoDs::new(s)?),
            ModelSpec::Lmds(s) => DsModel::Lmds(Lmds::from_spec(s)?),
            ModelSpec::SpeedModulated(s) => DsModel::SpeedModulated(SpeedModulated::from_spec(s)?),
            ModelSpec::SpeedLimited(s) => DsModel::SpeedLimited(SpeedLimited::from_spec(s)?),
        })
    }
    pub fn spec(&self) -> ModelSpec {
        match self {
            DsModel::Linear(m) => ModelSpec::Linear(m.spec()),
            DsModel::Gmr(m) => ModelSpec::Gmr(m.spec()),
            DsModel::Seds(m) => ModelSpec::Seds(m.spec()),
            DsModel::Diffeomorphic(m) => ModelSpec::Diffeomorphic(m.spec()),
            DsModel::Lmds(m) => ModelSpec::Lmds(m.spec()),
            DsModel::SpeedModulated(m) => ModelSpec::SpeedModulated(m.spec()),
            DsModel::SpeedLimited(m) => ModelSpec::SpeedLimited(m.spec()),
        }
    }
    pub fn type_name(&self) -> &'static str {
        match self {
            DsModel::Linear(_) => "linear",
            DsModel::Gmr(_) => "gmr",
            DsModel::Seds(_) => "seds",
            DsModel::Diffeomorphic(_) => "diffeomorphic",
            DsModel::Lmds(_) => "lmds",
            DsModel::SpeedModulated(_) => "speed_modulated",
            DsModel::SpeedLimited(_) => "speed_limited",
        }
    }
    /// The equilibrium the model is built around (`None` for a general GMR).
    pub fn goal(&self) -> Option<&[f64]> {
        match self {
            DsModel::Linear(m) => Some(m.goal()),
            DsModel::Gmr(_) => None,
            DsModel::Seds(m) => Some(m.goal()),
            DsModel::Diffeomorphic(m) => Some(m.goal()),
            DsModel::Lmds(m) => Some(m.goal()),
            DsModel::SpeedModulated(m) => Some(m.goal()),
            DsModel::SpeedLimited(m) => m.goal(),
        }
    }
    /// Scratch for [`DsModel::lyapunov`].
    pub fn lyapunov_scratch_len(&self) -> usize {
        3 * self.dim()
    }
    /// The model's own Lyapunov function where it has one (linear, SEDS: `½‖x − x*‖²`;
    /// diffeomorphic: `½‖Φ⁻¹(S(x − x*))‖²`; speed modulation and the speed limit keep their base's).
    pub fn lyapunov(&self, x: &[f64], scratch: &mut [f64]) -> Result<Option<f64>> {
        // ½‖·‖² without overflow where the value is representable, else a typed error.
        Ok(match self {
            DsModel::Linear(m) => Some(crate::field::half_squared_distance(x, Some(m.goal()))?),
            DsModel::Seds(m) => Some(crate::field::half_squared_distance(x, Some(m.goal()))?),
            DsModel::Diffeomorphic(m) => {
                let (y, rest) = scratch.split_at_mut(m.dim());
                m.latent_into(x, y, rest)?;
                Some(crate::field::half_squared_distance(y, None)?)
            }
            DsModel::SpeedModulated(m) => m.base().lyapunov(x, scratch)?,
            DsModel::SpeedLimited(m) => m.base().lyapunov(x, scratch)?,
            DsModel::Gmr(_) | DsModel::Lmds(_) => None,
        })
    }
    /// Parse a model document (see [`ModelDocument`]) and validate it.
    pub fn from_json(text: &str) -> Result<(Self, serde_json::Value)> {
        let doc = ModelDocument::parse(text)?;
        let model = DsModel::from_spec(&doc.model)
            .map_err(|e| CoreError::file(format!("the model in the file is invalid: {e}")))?;
        Ok((model, doc.metadata))
    }
    /// Serialise to a model document with the given metadata (a JSON object or null).
    pub fn to_json(&self, metadata: serde_json::Value) -> Result<String> {
        ModelDocument::new(self.spec(), metadata).to_string_pretty()
    }
    pub fn load(path: &Path) -> Result<(Self, serde_json::Value)> {
        let text = read_model_text(path)?;
        DsModel::from_json(&text).map_err(|e| match e {
            CoreError::ModelFile { reason } => {
                CoreError::file(format!("{}: {reason}", path.display()))
            }
            other => other,
        })
    }
    pub fn save(&self, path: &Path, metadata: serde_json::Value) -> Result<()> {
        write_atomic(path, self.to_json(metadata)?.as_bytes())
    }
}

macro_rules! dispatch {
    ($self:expr, $m:ident => $body:expr) => {
        match $self {
            DsModel::Linear($m) => $body,
            DsModel::Gmr($m) => $body,
            DsModel::Seds($m) => $body,
            DsModel::Diffeomorphic($m) => $body,
            DsModel::Lmds($m) => $body,
            DsModel::SpeedModulated($m) => $body,
            DsModel::SpeedLimited($m) => $body,
        }
    };
}

impl VectorField for DsModel {
    fn dim(&self) -> usize {
        dispatch!(self, m => m.dim())
    }
    fn scratch_len(&self) -> usize {
        dispatch!(self, m => m.scratch_len())
    }
    #[inline]
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        dispatch!(self, m => m.eval(x, out, scratch))
    }
    fn velocity_batch(&self, xs: &[f64], out: &mut [f64]) -> Result<()> {
        dispatch!(self, m => m.velocity_batch(xs, out))
    }
    /// Measured orders of magnitude (see `cargo bench`): ~12 ns per mixture component, ~60 ns per
    /// translation, ~8 ns per GP point.
    fn cost_hint_ns(&self) -> f64 {
        let d = self.dim() as f64;
        match self {
            DsModel::Linear(_) => 5.0 + d * d,
            DsModel::Gmr(m) => 12.0 * m.mixture().n_components() as f64 * d.max(2.0) / 2.0,
            DsModel::Seds(m) => 12.0 * m.mixture().n_components() as f64 * d.max(2.0) / 2.0,
            DsModel::Diffeomorphic(m) => 60.0 * m.chain().len() as f64 + 10.0,
            DsModel::Lmds(m) => m.base().cost_hint_ns() + 8.0 * m.gp().n_points() as f64,
            DsModel::SpeedModulated(m) => m.base().cost_hint_ns() + 200.0,
            DsModel::SpeedLimited(m) => m.cost_hint_ns(),
        }
    }
}

/// The whole file: `{"format": "dsmotion-model", "schema_version": 1, "model": {...}, "metadata": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelDocument {
    pub format: String,
    pub schema_version: u32,
    pub model: ModelSpec,
    #[serde(default)]
    pub metadata: serde_json::Value,
}

impl ModelDocument {
    pub fn new(model: ModelSpec, metadata: serde_json::Value) -> Self {
        ModelDocument {
            format: FORMAT_NAME.into(),
            schema_version: SCHEMA_VERSION,
            model,
            metadata,
        }
    }
    pub fn parse(text: &str) -> Result<Self> {
        if text.trim().is_empty() {
            return Err(CoreError::file("the file is empty"));
        }
        if text.len() as u64 > MAX_MODEL_FILE_BYTES {
            return Err(too_big(text.len() as u64));
        }
        // One pass over the syntax that rejects duplicate keys anywhere (serde_json would keep the
        // last silently) and stores nothing.
        serde_json::from_str::<check::NoDuplicateKeys>(text).map_err(|e| {
            if e.is_eof() {
                CoreError::file(format!("truncated JSON ({e})"))
            } else if e.is_data() && e.to_string().starts_with("duplicate key") {
                CoreError::file(format!("{e}: a key may appear only once in each object"))
            } else if e.is_data() {
                CoreError::file(format!("a model tag is not a string ({e})"))
            } else {
                CoreError::file(format!("not valid JSON ({e})"))
            }
        })?;
        if !text.trim_start().starts_with('{') {
            return Err(CoreError::file("the top level is not a JSON object"));
        }
        // Check the envelope first, so a wrong format or version is reported as such rather than
        // as whatever field of a future schema fails to parse. Only the two envelope fields are
        // kept; the model is parsed straight into its typed spec below (no JSON value tree).
        #[derive(Deserialize)]
        struct Envelope {
            format: Option<serde_json::Value>,
            schema_version: Option<serde_json::Value>,
        }
        let env: Envelope = serde_json::from_str(text)
            .map_err(|e| CoreError::file(format!("not valid JSON ({e})")))?;
        let mut obj = serde_json::Map::new();
        if let Some(v) = env.format {
            obj.insert("format".into(), v);
        }
        if let Some(v) = env.schema_version {
            obj.insert("schema_version".into(), v);
        }
        match obj.get("format").and_then(|v| v.as_str()) {
            Some(FORMAT_NAME) => {}
            Some(other) => {
                return Err(CoreError::file(format!(
                    "format is {other:?}, expected {FORMAT_NAME:?}"
                )))
            }
            None => {
                return Err(CoreError::file(format!(
                "no \"format\" field (expected {FORMAT_NAME:?}); this is not a dsmotion model file"
            )))
            }
        }
        match obj.get("schema_version").and_then(|v| v.as_u64()) {
            Some(v) if v == SCHEMA_VERSION as u64 => {}
            Some(v) => {
                return Err(CoreError::file(format!(
                "schema_version {v} is not supported (this build reads version {SCHEMA_VERSION})"
            )))
            }
            None => return Err(CoreError::file("no integer \"schema_version\" field")),
        }
        serde_json::from_str(text).map_err(|e| {
            CoreError::file(format!(
                "the model parameters do not match the schema ({e})"
            ))
        })
    }
    pub fn to_string_pretty(&self) -> Result<String> {
        serde_json::to_string_pretty(self)
            .map_err(|e| CoreError::file(format!("cannot serialise the model: {e}")))
    }
}

fn too_big(size: u64) -> CoreError {
    CoreError::file(format!(
        "the model is {size} bytes, more than the cap of {MAX_MODEL_FILE_BYTES} bytes ({} MiB) for model files",
        MAX_MODEL_FILE_BYTES >> 20
    ))
}

/// Read a model file as UTF-8, refusing one larger than [`MAX_MODEL_FILE_BYTES`] before reading
/// it (and stopping at the cap if the file grows, or is not a regular file, while being read).
fn read_model_text(path: &Path) -> Result<String> {
    use std::io::Read;
    let cannot =
        |e: std::io::Error| CoreError::file(format!("cannot read {}: {e}", path.display()));
    let file = std::fs::File::open(path).map_err(cannot)?;
    let size = file.metadata().map_err(cannot)?.len();
    if size > MAX_MODEL_FILE_BYTES {
        return Err(CoreError::file(format!(
            "{}: {}",
            path.display(),
            too_big(size).to_string().trim_start_matches("model file: ")
        )));
    }
    let mut bytes = Vec::with_capacity(size as usize);
    file.take(MAX_MODEL_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(cannot)?;
    if bytes.len() as u64 > MAX_MODEL_FILE_BYTES {
        return Err(CoreError::file(format!(
            "{}: grew past the cap of {MAX_MODEL_FILE_BYTES} bytes while being read",
            path.display()
        )));
    }
    String::from_utf8(bytes)
        .map_err(|e| CoreError::file(format!("cannot read {}: not UTF-8 ({e})", path.display())))
}

/// Write `bytes` to `path` atomically: a temporary file in the same folder, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(CoreError::file(format!(
            "cannot write {}: folder {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    let name = path
        .file_name()
        .ok_or_else(|| CoreError::file(format!("{} is not a file path", path.display())))?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let tmp = dir.join(format!(
        ".{}.{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id(),
        nanos
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(CoreError::file(format!(
            "cannot write {}: {e}",
            path.display()
        )));
    }
    Ok(())
}
