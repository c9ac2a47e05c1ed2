//! Fixed-step integration of a vector field (used by the Rust deployment example and by the
//! core's own convergence tests; the Python package has its own, richer rollouts).

use crate::error::Result;
use crate::field::VectorField;

/// Result of [`rk4_until_goal`].
#[derive(Debug, Clone)]
pub struct RolloutEnd {
    pub state: Vec<f64>,
    pub steps: usize,
    pub reached: bool,
}

/// Integrate `ẋ = f(x)` by classical RK4 from `x0` with step `dt` until `‖x − goal‖ ≤ tol` or
/// `max_steps` steps.
pub fn rk4_until_goal<F: VectorField + ?Sized>(
    f: &F,
    x0: &[f64],
    goal: &[f64],
    dt: f64,
    tol: f64,
    max_steps: usize,
) -> Result<RolloutEnd> {
    let d = f.dim();
    let mut scratch = vec![0.0; f.scratch_len()];
    let mut x = x0.to_vec();
    let mut buf = vec![0.0; 5 * d];
    let (k1, rest) = buf.split_at_mut(d);
    let (k2, rest) = rest.split_at_mut(d);
    let (k3, rest) = rest.split_at_mut(d);
    let (k4, tmp) = rest.split_at_mut(d);
    let dist = |x: &[f64]| {
        x.iter()
            .zip(goal)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt()
    };
    for step in 0..max_steps {
        if dist(&x) <= tol {
            return Ok(RolloutEnd {
                state: x,
                steps: step,
                reached: true,
            });
        }
        f.velocity_into(&x, k1, &mut scratch)?;
        for i in 0..d {
            tmp[i] = x[i] + 0.5 * dt * k1[i];
        }
        f.velocity_into(tmp, k2, &mut scratch)?;
        for i in 0..d {
            tmp[i] = x[i] + 0.5 * dt * k2[i];
        }
        f.velocity_into(tmp, k3, &mut scratch)?;
        for i in 0..d {
            tmp[i] = x[i] + dt * k3[i];
        }
        f.velocity_into(tmp, k4, &mut scratch)?;
        for i in 0..d {
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    let reached = dist(&x) <= tol;
    Ok(RolloutEnd {
        state: x,
        steps: max_steps,
        reached,
    })
}
