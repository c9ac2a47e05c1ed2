//! Locally modulated DS: `ẋ = (1 + κ̃(x)) R(x) f(x)` over any base evaluator (Ahonen 2018,
//! Sec. 3.3, Eq. 3.55–3.63; Kronander, Khansari-Zadeh & Billard, "Incremental motion learning
//! with locally modulated dynamical systems", Robotics and Autonomous Systems 70, 2015).
//!
//! The GP predicts the rotation parameter (2-D angle φ, 3-D compact axis-angle ω, or the thesis's
//! axis `v` and angle `γ`) and optionally the speed factor κ. Both are multiplied by a smoothstep of
//! the distance to the goal, so `M = I` in a ball of radius `goal_radius` around it, and κ is
//! clipped to `[κ_min, κ_max]` with `κ_min > −1`, so `M` stays full rank.

use crate::check;
use crate::error::{CoreError, Result};
use crate::field::VectorField;
use crate::gp::{Gp, GpSpec};
use crate::model::{DsModel, ModelSpec};
use crate::rotation;
use serde::{Deserialize, Serialize};

/// Which rotation the GP's outputs describe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModulationKind {
    /// 2-D: outputs `[φ]` or `[φ, κ]`.
    Angle,
    /// 3-D: outputs `[ω₁, ω₂, ω₃]` or `[ω₁, ω₂, ω₃, κ]`.
    AxisAngle,
    /// 3-D, the thesis's form (3.61–3.62): `[v₁, v₂, v₃, γ]` or `[v₁, v₂, v₃, γ, κ]`.
    AxisGamma,
}

impl ModulationKind {
    pub fn name(self) -> &'static str {
        match self {
            ModulationKind::Angle => "angle",
            ModulationKind::AxisAngle => "axis_angle",
            ModulationKind::AxisGamma => "axis_gamma",
        }
    }
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "angle" => Ok(ModulationKind::Angle),
            "axis_angle" => Ok(ModulationKind::AxisAngle),
            "axis_gamma" => Ok(ModulationKind::AxisGamma),
            _ => Err(CoreError::param(
                "kind",
                format!(
                    "is {s:?}; expected \"angle\" (2-D), \"axis_angle\" or \"axis_gamma\" (3-D)"
                ),
            )),
        }
    }
    fn dim(self) -> usize {
        match self {
            ModulationKind::Angle => 2,
            _ => 3,
        }
    }
    /// Number of rotation outputs.
    fn n_rot(self) -> usize {
        match self {
            ModulationKind::Angle => 1,
            ModulationKind::AxisAngle => 3,
            ModulationKind::AxisGamma => 4,
        }
    }
}

fn default_kappa_min() -> f64 {
    -0.9
}

/// Parameters of an LMDS model as stored in a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LmdsSpec {
    pub base: Box<ModelSpec>,
    pub gp: GpSpec,
    pub kind: ModulationKind,
    pub goal: Vec<f64>,
    #[serde(default)]
    pub goal_radius: f64,
    #[serde(default)]
    pub blend_width: f64,
    #[serde(default = "default_kappa_min")]
    pub kappa_min: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kappa_max: Option<f64>,
}

/// Options of an LMDS model other than its base and GP.
#[derive(Debug, Clone, PartialEq)]
pub struct LmdsOptions {
    pub kind: ModulationKind,
    pub goal: Vec<f64>,
    pub goal_radius: f64,
    pub blend_width: f64,
    pub kappa_min: f64,
    pub kappa_max: Option<f64>,
}

#[derive(Debug, Clone)]
pub struct Lmds {
    d: usize,
    base: Box<DsModel>,
    gp: Gp,
    opts: LmdsOptions,
    has_kappa: bool,
}

impl Lmds {
    pub fn from_spec(spec: &LmdsSpec) -> Result<Self> {
        let base = DsModel::from_spec(&spec.base).map_err(|e| e.within("base"))?;
        let gp = Gp::new(&spec.gp).map_err(|e| e.within("gp"))?;
        let opts = LmdsOptions {
            kind: spec.kind,
            goal: spec.goal.clone(),
            goal_radius: spec.goal_radius,
            blend_width: spec.blend_width,
            kappa_min: spec.kappa_min,
            kappa_max: spec.kappa_max,
        };
        Lmds::new(base, gp, opts)
    }

    /// Compose an already validated base and GP.
    pub fn new(base: DsModel, gp: Gp, opts: LmdsOptions) -> Result<Self> {
        let d = opts.kind.dim();
        if base.dim() != d {
            return Err(CoreError::param(
                "base",
                format!(
                    "has dimension {}, but kind {:?} needs {d}",
                    base.dim(),
                    opts.kind.name()
                ),
            ));
        }
        if gp.input_dim() != d {
            return Err(CoreError::param(
                "gp",
                format!("has input dimension {}, expected {d}", gp.input_dim()),
            ));
        }
        let nr = opts.kind.n_rot();
        let has_kappa = match gp.output_dim() {
            m if m == nr => false,
            m if m == nr + 1 => true,
            m => {
                return Err(CoreError::param(
                    "gp",
                    format!(
                    "has {m} outputs; kind {:?} needs {nr} (rotation) or {} (rotation and kappa)",
                    opts.kind.name(),
                    nr + 1
                ),
                ))
            }
        };
        check::length("goal", opts.goal.len(), d, "the dimension")?;
        check::finite("goal", &opts.goal)?;
        let mut opts = opts;
        opts.goal = check::goal_of_base(
            "goal",
            &opts.goal,
            check::stable_base_goal(base.goal(), base.type_name())?,
        )?;
        if !(opts.goal_radius >= 0.0) || !opts.goal_radius.is_finite() {
            return Err(CoreError::param(
                "goal_radius",
                format!("is {} (must be finite and >= 0)", opts.goal_radius),
            ));
        }
        if !(opts.blend_width >= 0.0) || !opts.blend_width.is_finite() {
            return Err(CoreError::param(
                "blend_width",
                format!("is {} (must be finite and >= 0)", opts.blend_width),
            ));
        }
        if !(opts.kappa_min > -1.0 && opts.kappa_min <= 0.0) {
            return Err(CoreError::param(
                "kappa_min",
                format!(
                    "is {} (must be in (-1, 0] so that M stays full rank)",
                    opts.kappa_min
                ),
            ));
        }
        if let Some(kmax) = opts.kappa_max {
            if !(kmax >= 0.0) || !kmax.is_finite() {
                return Err(CoreError::param(
                    "kappa_max",
                    format!("is {kmax} (must be finite and >= 0)"),
                ));
            }
        }
        Ok(Lmds {
            d,
            base: Box::new(base),
            gp,
            opts,
            has_kappa,
        })
    }

    pub fn spec(&self) -> LmdsSpec {
        LmdsSpec {
            base: Box::new(self.base.spec()),
            gp: self.gp.spec().clone(),
            kind: self.opts.kind,
            goal: self.opts.goal.clone(),
            goal_radius: self.opts.goal_radius,
            blend_width: self.opts.blend_width,
            kappa_min: self.opts.kappa_min,
            kappa_max: self.opts.kappa_max,
        }
    }
    pub fn base(&self) -> &DsModel {
        &self.base
    }
    pub fn gp(&self) -> &Gp {
        &self.gp
    }
    /// This model with its GP predicting along [`Gp::predict_reference`] (the path before the
    /// structure-of-arrays predictor), for the benchmarks' before/after columns and the parity
    /// tests; `false` restores the default.
    #[doc(hidden)]
    pub fn with_reference_gp(mut self, on: bool) -> Self {
        self.gp.set_reference_path(on);
        self
    }
    pub fn options(&self) -> &LmdsOptions {
        &self.opts
    }
    pub fn goal(&self) -> &[f64] {
        &self.opts.goal
    }

    /// Locality weight `s(x)`: 0 inside `goal_radius`, a C¹ smoothstep over `blend_width`, then 1.
    #[inline(always)]
    pub fn locality(&self, x: &[f64]) -> f64 {
        let (r0, w) = (self.opts.goal_radius, self.opts.blend_width);
        if r0 == 0.0 && w == 0.0 {
            return 1.0;
        }
        let mut r2 = 0.0;
        for i in 0..self.d {
            let t = x[i] - self.opts.goal[i];
            r2 += t * t;
        }
        let r = r2.sqrt();
        if r <= r0 {
            return 0.0;
        }
        if w == 0.0 {
            return 1.0;
        }
        let t = ((r - r0) / w).min(1.0);
        t * t * (3.0 - 2.0 * t)
    }

    #[inline(always)]
    fn clip_kappa(&self, k: f64) -> f64 {
        let k = k.max(self.opts.kappa_min);
        match self.opts.kappa_max {
            Some(m) => k.min(m),
            None => k,
        }
    }

    /// The modulation matrix `M(x)` (row-major `d x d`) given the GP output `xi` at `x`.
    pub fn modulation_from_output(&self, x: &[f64], xi: &[f64], mmat: &mut [f64]) {
        let s = self.locality(x);
        let kappa = if self.has_kappa {
            self.clip_kappa(s * xi[self.opts.kind.n_rot()])
        } else {
            0.0
        };
        let scale = 1.0 + kappa;
        match self.opts.kind {
            ModulationKind::Angle => {
                let r = rotation::matrix_from_angle(s * xi[0]);
                for i in 0..4 {
                    mmat[i] = scale * r[i];
                }
            }
            ModulationKind::AxisAngle | ModulationKind::AxisGamma => {
                let w = self.omega(s, xi);
                let r = rotation::matrix_from_compact_axis_angle(&w);
                for i in 0..9 {
                    mmat[i] = scale * r[i];
                }
            }
        }
    }

    #[inline(always)]
    fn omega(&self, s: f64, xi: &[f64]) -> [f64; 3] {
        match self.opts.kind {
            ModulationKind::AxisGamma => {
                let g = s * xi[3];
                [g * xi[0], g * xi[1], g * xi[2]]
            }
            _ => [s * xi[0], s * xi[1], s * xi[2]],
        }
    }

    /// Scratch for [`Lmds::modulation_into`].
    pub fn modulation_scratch_len(&self) -> usize {
        self.gp.output_dim() + self.gp.scratch_len()
    }

    /// `M(x)` into `mmat`.
    pub fn modulation_into(&self, x: &[f64], mmat: &mut [f64], scratch: &mut [f64]) {
        let (xi, rest) = scratch.split_at_mut(self.gp.output_dim());
        self.gp.predict_into(x, xi, rest);
        self.modulation_from_output(x, xi, mmat);
    }
}

impl VectorField for Lmds {
    fn dim(&self) -> usize {
        self.d
    }
    fn scratch_len(&self) -> usize {
        self.d + self.gp.output_dim() + self.gp.scratch_len().max(self.base.scratch_len())
    }
    #[inline]
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        let (fb, rest) = scratch.split_at_mut(self.d);
        let (xi, rest) = rest.split_at_mut(self.gp.output_dim());
        self.base.eval(x, fb, rest)?;
        self.gp.predict_into(x, xi, rest);
        let s = self.locality(x);
        let kappa = if self.has_kappa {
            self.clip_kappa(s * xi[self.opts.kind.n_rot()])
        } else {
            0.0
        };
        let scale = 1.0 + kappa;
        match self.opts.kind {
            ModulationKind::Angle => rotation::rotate_2d(s * xi[0], fb, out),
            _ => {
                let w = self.omega(s, xi);
                rotation::rotate_3d(&w, fb, out);
            }
        }
        for v in out[..self.d].iter_mut() {
            *v *= scale;
        }
        Ok(())
    }
}
