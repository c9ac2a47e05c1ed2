//! The linear DS `f(x) = A (x − x*)` with `A + Aᵀ ≺ 0`: the `linear` baseline and the base of
//! diffeomorphic and modulated models.

use crate::check;
use crate::error::{CoreError, Result};
use crate::field::VectorField;
use serde::{Deserialize, Serialize};

/// Parameters of [`LinearDs`] as stored in a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearSpec {
    pub a: Vec<Vec<f64>>,
    pub goal: Vec<f64>,
}

/// `ẋ = A (x − x*)`, globally asymptotically stable with `V(x) = ½‖x − x*‖²` because `A + Aᵀ ≺ 0`.
#[derive(Debug, Clone)]
pub struct LinearDs {
    d: usize,
    a: Vec<f64>,
    goal: Vec<f64>,
}

impl LinearDs {
    pub fn new(spec: &LinearSpec) -> Result<Self> {
        let d = spec.goal.len();
        if d == 0 {
            return Err(CoreError::param(
                "goal",
                "is empty (dimension must be at least 1)",
            ));
        }
        check::finite("goal", &spec.goal)?;
        let a = check::square("a", &spec.a, d)?;
        check::negative_definite("a", d, &a)?;
        Ok(LinearDs {
            d,
            a,
            goal: spec.goal.clone(),
        })
    }
    pub fn spec(&self) -> LinearSpec {
        LinearSpec {
            a: check::rows_of(self.d, self.d, &self.a),
            goal: self.goal.clone(),
        }
    }
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }
    pub fn matrix(&self) -> &[f64] {
        &self.a
    }
    /// `V(x) = ½‖x − x*‖²`.
    pub fn lyapunov(&self, x: &[f64]) -> f64 {
        0.5 * x
            .iter()
            .zip(&self.goal)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
    }
}

impl VectorField for LinearDs {
    fn dim(&self) -> usize {
        self.d
    }
    fn scratch_len(&self) -> usize {
        self.d
    }
    #[inline]
    fn eval(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) -> Result<()> {
        let e = &mut scratch[..self.d];
        for i in 0..self.d {
            e[i] = x[i] - self.goal[i];
        }
        check::matvec(self.d, self.d, &self.a, e, out);
        Ok(())
    }
}
