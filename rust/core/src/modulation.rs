//! Speed modulation `g(x) = μ(x) f(x)/(‖f(x)‖ + ε)` (Ahonen 2018, Def. 2.18, Theorem 2.21) and the
//! logistic soft start `s(t) = m/(1 + e^{−k(t − t₀)})` (Eq. 2.24).

use crate::check;
use crate::error::{CoreError, Result};
use crate::field::VectorField;
use crate::gmm::{Gmr, GmrSpec};
use crate::gp::{Gp, GpSpec};
use crate::model::{DsModel, ModelSpec};
use serde::{Deserialize, Serialize};

/// Where `μ_raw(x)` comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum SpeedSpec {
    Constant { value: f64 },
    Gp { gp: GpSpec },
    Gmr { gmr: GmrSpec },
}

#[derive(Debug, Clone)]
pub enum SpeedSource {
    Constant(f64),
    Gp(Gp),
    Gmr(Gmr),
}

impl SpeedSource {
    pub fn from_spec(spec: &SpeedSpec, dim: usize) -> Result<Self> {
        let src = match spec {
            SpeedSpec::Constant { value } => {
                if !(*value > 0.0) || !value.is_finite() {
                    return Err(CoreError::param(
                        "speed",
                        format!("is {value} (a constant speed must be positive and finite)"),
                    ));
                }
                SpeedSource::Constant(*value)
            }
            SpeedSpec::Gp { gp } => SpeedSource::Gp(Gp::new(gp).map_err(|e| e.within("speed"))?),
            SpeedSpec::Gmr { gmr } => {
                SpeedSource::Gmr(Gmr::new(gmr).map_err(|e| e.within("speed"))?)
            }
        };
        SpeedSource::checked(src, dim)
    }
    /// `src` as the speed of a base of dimension `dim` (an error when its input dimension is
    /// another): a source already built (e.g. a fitted GP, its factors computed once) is taken
    /// as it is instead of being rebuilt from its spec.
    pub fn checked(src: SpeedSource, dim: usize) -> Result<Self> {
        let d_in = match &src {
            SpeedSource::Constant(_) => dim,
            SpeedSource::Gp(g) => g.input_dim(),
            SpeedSource::Gmr(g) => g.dim(),
        };
        if d_in != dim {
            return Err(CoreError::param(
                "speed",
                format!("takes inputs of dimension {d_in}, but the base has dimension {dim}"),
            ));
        }
        Ok(src)
    }
    pub fn spec(&self) -> SpeedSpec {
        match self {
            SpeedSource::Constant(v) => SpeedSpec::Constant { value: *v },
            SpeedSource::Gp(g) => SpeedSpec::Gp {
                gp: g.spec().clone(),
            },
            SpeedSource::Gmr(g) => SpeedSpec::Gmr { gmr: g.spec() },
        }
    }
    fn scratch_len(&self) -> usize {
        match self {
            SpeedSource::Constant(_) => 0,
            SpeedSource::Gp(g) => g.output_dim() + g.scratch_len(),
            SpeedSource::Gmr(g) => g.output_dim() + g.scratch_len(),
        }
    }
    /// `μ_raw(x)` (first output of a GP/GMR).
    #[inline(always)]
    fn eval(&self, x: &[f64], scratch: &mut [f64]) -> f64 {
        match self {
            SpeedSource::Constant(v) => *v,
            SpeedSource::Gp(g) => {
                let (o, rest) = scratch.split_at_mut(g.output_dim());
                g.predict_into(x, o, rest);
                o[0]
            }
            SpeedSource::Gmr(g) => {
                let (o, rest) = scratch.split_at_mut(g.output_dim());
                g.predict_into(x, o, rest);
                o[0]
            }
        }
    }
}

fn default_floor() -> f64 {
    1e-3
}
fn default_epsilon() -> f64 {
    1e-6
}

/// Parameters of a speed-modulated DS as stored in a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedModulatedSpec {
    pub base: Box<ModelSpec>,
    pub speed: SpeedSpec,
    pub goal: Vec<f64>,
    #[serde(default = "default_floor")]
    pub floor: f64,
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
    #[serde(default)]
    pub brake_radius: f64,
}

#[derive(Debug, Clone)]
pub struct SpeedModulated {
    d: usize,
    base: Box<DsModel>,
    speed: SpeedSource,
    goal: Vec<f64>,
    floor: f64,
    epsilon: f64,
    brake_radius: f64,
}

impl SpeedModulated {
    pub fn from_spec(spec: &SpeedModulatedSpec) -> Result<Self> {
        let base = DsModel::from_spec(&spec.base).map_err(|e| e.within("base"))?;
        let speed = SpeedSource::from_spec(&spec.speed, base.dim())?;
        SpeedModulated::new(
            base,
            speed,
            spec.goal.clone(),
            spec.floor,
            spec.epsilon,
            spec.brake_radius,
        )
    }
    pub fn new(
        base: DsModel,
        speed: SpeedSource,
        goal: Vec<f64>,
        floor: f64,
        epsilon: f64,
        brake_radius: f64,
    ) -> Result<Self> {
        let d = base.dim();
        check::length("goal", goal.len(), d, "the dimension of the base")?;
        check::finite("goal", &goal)?;
        let goal = check::goal_of_base(
            "goal",
            &goal,
            check::stable_base_goal(base.goal(), base.type_name())?,
        )?;
        if !(floor > 0.0) || !floor.is_finite() {
            return Err(CoreError::param("floor", format!("is {floor} (must be positive: μ > 0 keeps the base's Lyapunov function, Theorem 2.21)")));
        }
        if floor < f64::MIN_POSITIVE {
            return Err(CoreError::param("floor", format!("is {floor:e}, below the smallest normal f64 {:e}: the speed μ·f/‖f‖ would underflow to 0 (a false equilibrium)", f64::MIN_POSITIVE)));
        }
        if !(epsilon > 0.0) || !epsilon.is_finite() {
            return Err(CoreError::param(
                "epsilon",
                format!("is {epsilon} (must be positive and finite)"),
            ));
        }
        if !(brake_radius >= 0.0) || !brake_radius.is_finite() {
            return Err(CoreError::param(
                "brake_radius",
                format!("is {brake_radius} (must be finite and >= 0)"),
            ));
        }
        Ok(SpeedModulated {
            d,
            base: Box::new(base),
            speed,
            goal,
            floor,
            epsilon,
            brake_radius,
        })
    }
    pub fn spec(&self) -> SpeedModulatedSpec {
        SpeedModulatedSpec {
            base: Box::new(self.base.spec()),
            speed: self.speed.spec(),
            goal: self.goal.clone(),
            floor: self.floor,
            epsilon: self.epsilon,
            brake_radius: self.brake_radius,
        }
    }
    pub fn base(&self) -> &DsModel {
        &self.base
    }
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }
    /// `μ(x) = max(μ_raw(x), floor) · tanh(‖x − x*‖/r_b)`.
    #[inline(always)]
    fn mu(&self, x: &[f64], scratch: &mut [f64]) -> f64 {
        let raw = self.speed.eval(x, scratch).max(self.floor);
        if self.brake_radius > 0.0 {
            // ‖x − x*‖ without under- or overflow: divide by the largest |entry| m first (a plain
            // sum of squares underflowed to 0 at 1e-200 units, stopping the DS everywhere, and
            // overflowed at 1e200, switching braking off).
            let mut m = 0.0f64;
            for i in 0..self.d {
                m = m.max((x[i] - self.goal[i]).abs());
            }
            if m == 0.0 || !m.is_finite() {
                return raw * (m / self.brake_radius).tanh();
            }
            let mut r2 = 0.0;
            for i in 0..self.d {
                let t = (x[i] - self.goal[i]) / m;
                r2 += t * t;
            }
            raw * ((m / self.brake_radius) * r2.sqrt()).tanh()
        } else {
            raw
        }
    }
    /// Speed `μ(x)` at one point. Scratch: `scratch_len()`.
    pub fn speed_at(&self, x: &[f64], scratch: &mut [f64]) -> f64 {
        self.mu(x, scratch)
    }
}

impl VectorField for SpeedModulated {
    fn dim(&self) -> usize {
        self.d
    }
    fn scratch_len(&self) -> usize {
        self.d + self.base.scratch_len().max(self.speed.scratch_len())
    }
    #[inline]
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        let (fb, rest) = scratch.split_at_mut(self.d);
        self.base.eval(x, fb, rest)?;
        self.modulate_into(x, fb, out, rest).map(|_| ())
    }
}

impl SpeedModulated {
    /// `out = μ(x) f_b/(‖f_b‖ + ε)` for the base's velocity `fb` at `x` (the arithmetic of
    /// [`VectorField::eval`], which calls it); returns the positive scalar `c` with
    /// `out ≈ c · fb` (`out = c · fb` exactly but in the overflow branch), for the latent
    /// integration (`crate::latent`). Scratch: `scratch_len() − dim()`.
    #[inline]
    pub fn modulate_into(
        &self,
        x: &[f64],
        fb: &[f64],
        out: &mut [f64],
        rest: &mut [f64],
    ) -> Result<f64> {
        if !fb.iter().all(|v| v.is_finite()) {
            // The base's velocity overflowed: its direction is unknown, so g is not defined
            // here (normalising ±inf would give NaN or a spurious 0, a false equilibrium).
            return Err(CoreError::input(
                "x",
                "the base's velocity overflows at this point (a non-finite result)",
            ));
        }
        let mu = self.mu(x, rest);
        let n = check::norm(fb);
        if !n.is_finite() || n < 1e-150 {
            // ‖f‖² over- or underflowed: take ‖f‖ = m‖f/m‖ with m the largest |entry| of f.
            let m = fb.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if m == 0.0 {
                out[..self.d].fill(0.0);
                return Ok(0.0);
            }
            let mut r2 = 0.0;
            for v in fb.iter() {
                let t = v / m;
                r2 += t * t;
            }
            let r = r2.sqrt();
            if !n.is_finite() {
                // |f| ≳ 1e154 and ‖f‖ may exceed f64::MAX: g = μ (f/m) / (‖f/m‖ + ε/m), so no
                // intermediate overflows (else μ/‖f‖ would be 0: a false equilibrium far away).
                let scale = mu / (r + self.epsilon / m);
                for i in 0..self.d {
                    out[i] = scale * (fb[i] / m);
                }
                return Ok(scale / m);
            }
            // |f| ≲ 1e-150 (data in tiny units): ‖f‖ = m·r is exact where Σf² underflowed
            // (else ‖f‖ ≈ 0 would inflate g); ε/m may overflow here, so divide by m·r + ε.
            let scale = mu / (m * r + self.epsilon);
            for i in 0..self.d {
                out[i] = scale * fb[i];
            }
            return Ok(scale);
        }
        let scale = mu / (n + self.epsilon);
        for i in 0..self.d {
            out[i] = scale * fb[i];
        }
        Ok(scale)
    }
}

/// Logistic soft start (2.24): `m / (1 + exp(−k (t − t₀)))`.
#[inline]
pub fn logistic_start(t: f64, m: f64, k: f64, t0: f64) -> f64 {
    m / (1.0 + (-k * (t - t0)).exp())
}
