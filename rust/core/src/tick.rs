//! The robot side of a 1 kHz tick on fixed-size arrays: the joint-limit guard, the first-order
//! low-pass filter, the jerk-limited rate limiter, the reflex check and the executed command's
//! backward-Euler state, in one call that allocates nothing.
//!
//! The equations are those of the Python reference (`dsmotion.robot.limits.RateLimiter` and
//! `LowPassFilter`, `dsmotion.robot.loop.franka_side`), evaluated with the same floating-point
//! operations in the same order, so the two agree bit for bit:
//!
//! * low-pass (libfranka's discretisation): `y ← y + α (x − y)`;
//! * rate limiter, with the state (v, b = aΔt) and per joint (Ahonen 2018, Sec. 4.4; the
//!   invariant v + max(a, 0)²/(2J) ≤ V is argued in `RateLimiter`'s docstring):
//!   `e = clip(u, lo, hi) − v`, `b* = sign(e)(√((JΔt²)² + 2JΔt²|e|) − JΔt²)`,
//!   `b' = b + clip(clip(b*, −AΔt, AΔt) − b, −JΔt², JΔt²)`, `v' = v + b'`;
//! * guard: the stopping position `q + v (|v|/(2A) + A/J)` must lie in `[q_lo, q_hi]`;
//! * reflex: the backward-Euler acceleration `(v − v₋)/Δt` and jerk `(a − a₋)/Δt` of the command
//!   within the nominal limits (×(1 + 10⁻⁶)), the command within `[lo, hi]`.
//!
//! Every `clip` is NumPy's (`min(max(x, lo), hi)`, a NaN passes through). The state lives in one
//! buffer of [`SLOTS`] rows of 7 ([`slot`]); the Python objects of the loop are views into it.

use crate::error::{CoreError, Result};
use crate::ik::NJ;

/// Rows of the state buffer, each 7 values (one per joint).
pub mod slot {
    /// The low-pass filter's state y.
    pub const LP_Y: usize = 0;
    /// The rate limiter's velocity v (its last output).
    pub const LIM_V: usize = 1;
    /// The rate limiter's velocity change b = aΔt of the last tick.
    pub const LIM_B: usize = 2;
    /// The rate limiter's lower velocity bound (≤ 0).
    pub const LIM_LO: usize = 3;
    /// The rate limiter's upper velocity bound (≥ 0).
    pub const LIM_HI: usize = 4;
    /// The executed command of the last tick.
    pub const EXEC_V: usize = 5;
    /// Its backward-Euler acceleration.
    pub const EXEC_A: usize = 6;
    /// The command last received by the robot.
    pub const RECEIVED: usize = 7;
    /// The command the PC sends (PC-side smoothing writes it).
    pub const SENT: usize = 8;
    /// The reflex's lower velocity bound (tolerance included).
    pub const REFLEX_LO: usize = 9;
    /// The reflex's upper velocity bound.
    pub const REFLEX_HI: usize = 10;
    /// The command the robot is about to execute (what the reflex checked).
    pub const CAND: usize = 11;
}

/// Number of rows of the state buffer.
pub const SLOTS: usize = 12;

/// The rows' names, in order (the Python side builds its views from them).
pub const SLOT_NAMES: [&str; SLOTS] = [
    "lp_y",
    "lim_v",
    "lim_b",
    "lim_lo",
    "lim_hi",
    "exec_v",
    "exec_a",
    "received",
    "sent",
    "reflex_lo",
    "reflex_hi",
    "cand",
];

type V7 = [f64; NJ];

/// NumPy's clip of one float: `min(max(x, lo), hi)`, a NaN `x` passes through.
#[inline(always)]
fn clip(x: f64, lo: f64, hi: f64) -> f64 {
    let m = if x.is_nan() || x > lo { x } else { lo };
    if m.is_nan() || m < hi {
        m
    } else {
        hi
    }
}

fn check7(name: &str, v: &V7, positive: bool) -> Result<()> {
    for (i, x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(CoreError::param(
                name,
                format!("entry {i} is {x} (must be finite)"),
            ));
        }
        if positive && !(*x > 0.0) {
            return Err(CoreError::param(
                name,
                format!("entry {i} is {x} (must be > 0)"),
            ));
        }
    }
    Ok(())
}

fn positive(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(CoreError::param(
            name,
            format!("is {v} (must be positive and finite)"),
        ))
    }
}

/// Where the filter and the limiter run, and which checks apply (the loop's `FrankaConfig`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// Filter and limiter after the transport (`limiter_side="robot"`).
    pub robot_side: bool,
    /// Run the low-pass filter.
    pub lowpass: bool,
    /// Run the rate limiter.
    pub rate_limit: bool,
    /// Check the executed command (the reflex).
    pub reflex: bool,
    /// Keep the executed command's state (`EXEC_V`, `EXEC_A`) every tick.
    pub track: bool,
}

/// What a robot-side step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The command was smoothed into `qd_cmd` (and tracked).
    Executed,
    /// The guard's stopping position leaves the joint range: nothing after the transport ran
    /// (the caller stops the arm).
    JointLimit,
    /// The reflex rejects the command in `CAND` (filter and limiter have advanced; `qd_cmd`
    /// and the executed state are untouched: the caller brakes).
    Reflex,
}

/// The constants of the robot-side step (precomputed once per run).
#[derive(Debug, Clone)]
pub struct RobotSide {
    opts: Options,
    alpha: f64,
    bmax: V7,
    jh2: V7,
    jh2_sq: V7,
    two_jh2: V7,
    q_lo: V7,
    q_hi: V7,
    inv2a: V7,
    a_over_j: V7,
    alim: V7,
    jlim: V7,
    inv_dt: f64,
}

/// The row's views one step reads and writes.
pub struct Io<'a> {
    /// Measured joint positions.
    pub q: &'a V7,
    /// The command the PC sends on the robot side (`qd_ik`); ignored with `robot_side` off
    /// (the command is then the state's `SENT`).
    pub sent: &'a V7,
    /// After the filter (written on the robot side).
    pub qd_lp: &'a mut V7,
    /// What the robot executes.
    pub qd_cmd: &'a mut V7,
}

/// Row `i` of the state buffer.
#[inline(always)]
fn row(st: &[[f64; NJ]; SLOTS], i: usize) -> V7 {
    st[i]
}

impl RobotSide {
    /// `alpha`: the filter's factor (ignored without `opts.lowpass`); `a_max`, `j_max`: the
    /// commanded acceleration and jerk limits (the limiter's); `dt`: the tick; `q_lo`/`q_hi`:
    /// the joint range minus the guard's margin; `inv2a = 1/(2A)` and `a_over_j = A/J` of the
    /// guard; `alim`/`jlim`: the reflex's acceleration and jerk bounds.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        opts: Options,
        alpha: f64,
        a_max: V7,
        j_max: V7,
        dt: f64,
        q_lo: V7,
        q_hi: V7,
        inv2a: V7,
        a_over_j: V7,
        alim: V7,
        jlim: V7,
    ) -> Result<Self> {
        let h = positive("dt", dt)?;
        if opts.lowpass && !(alpha > 0.0 && alpha <= 1.0) {
            return Err(CoreError::param(
                "alpha",
                format!("is {alpha} (the filter's factor must be in (0, 1])"),
            ));
        }
        check7("a_max", &a_max, true)?;
        check7("j_max", &j_max, true)?;
        check7("q_lo", &q_lo, false)?;
        check7("q_hi", &q_hi, false)?;
        check7("inv2a", &inv2a, true)?;
        check7("a_over_j", &a_over_j, true)?;
        check7("alim", &alim, true)?;
        check7("jlim", &jlim, true)?;
        if let Some(i) = (0..NJ).find(|&i| !(q_lo[i] <= q_hi[i])) {
            return Err(CoreError::param(
                "q_lo",
                format!("entry {i} is above q_hi[{i}]"),
            ));
        }
        let mut s = RobotSide {
            opts,
            alpha,
            bmax: [0.0; NJ],
            jh2: [0.0; NJ],
            jh2_sq: [0.0; NJ],
            two_jh2: [0.0; NJ],
            q_lo,
            q_hi,
            inv2a,
            a_over_j,
            alim,
            jlim,
            inv_dt: 1.0 / h,
        };
        for i in 0..NJ {
            // as RateLimiter computes them: A Δt, (J Δt) Δt, its square and double
            s.bmax[i] = a_max[i] * h;
            s.jh2[i] = j_max[i] * h * h;
            s.jh2_sq[i] = s.jh2[i] * s.jh2[i];
            s.two_jh2[i] = 2.0 * s.jh2[i];
        }
        Ok(s)
    }

    /// The options it was built with.
    pub fn options(&self) -> Options {
        self.opts
    }

    /// One filter step: `y ← y + α (x − y)`, returns y.
    #[inline]
    pub fn lowpass(&self, y: &mut V7, x: &V7) -> V7 {
        for i in 0..NJ {
            y[i] += (x[i] - y[i]) * self.alpha;
        }
        *y
    }

    /// One rate-limiter step towards `target` with the bounds `[lo, hi]`: updates `v`, `b`,
    /// returns the new v.
    #[inline]
    pub fn limit(&self, v: &mut V7, b: &mut V7, lo: &V7, hi: &V7, target: &V7) -> V7 {
        for i in 0..NJ {
            let e = clip(target[i], lo[i], hi[i]) - v[i];
            let t = ((e.abs() * self.two_jh2[i] + self.jh2_sq[i]).sqrt() - self.jh2[i]).copysign(e);
            let t = clip(t, -self.bmax[i], self.bmax[i]) - b[i];
            b[i] += clip(t, -self.jh2[i], self.jh2[i]);
            v[i] += b[i];
        }
        *v
    }

    /// The guard: true when the stopping position from `v` at `q` leaves `[q_lo, q_hi]` (a NaN
    /// does not trip it, as in the reference).
    #[inline]
    pub fn joint_limit_hit(&self, q: &V7, v: &V7) -> bool {
        (0..NJ).any(|i| {
            let s = (v[i].abs() * self.inv2a[i] + self.a_over_j[i]) * v[i] + q[i];
            s > self.q_hi[i] || s < self.q_lo[i]
        })
    }

    /// The reflex: true when `v` after the executed `prev_v` (acceleration `prev_a`) exceeds the
    /// acceleration or jerk bound, or leaves `[lo, hi]`.
    #[inline]
    pub fn reflex_trips(&self, v: &V7, prev_v: &V7, prev_a: &V7, lo: &V7, hi: &V7) -> bool {
        (0..NJ).any(|i| {
            let a = (v[i] - prev_v[i]) * self.inv_dt;
            let j = (a - prev_a[i]) * self.inv_dt;
            j.abs() > self.jlim[i] || a.abs() > self.alim[i] || v[i] > hi[i] || v[i] < lo[i]
        })
    }

    /// The PC-side smoothing (`limiter_side="pc"`): `qd_ik` → filter → `qd_lp` → limiter →
    /// the state's `SENT`.
    pub fn pc_step(&self, st: &mut [[f64; NJ]; SLOTS], qd_ik: &V7, qd_lp: &mut V7) {
        *qd_lp = if self.opts.lowpass {
            let mut y = row(st, slot::LP_Y);
            let out = self.lowpass(&mut y, qd_ik);
            st[slot::LP_Y] = y;
            out
        } else {
            *qd_ik
        };
        st[slot::SENT] = if self.opts.rate_limit {
            self.limit_state(st, qd_lp)
        } else {
            *qd_lp
        };
    }

    fn limit_state(&self, st: &mut [[f64; NJ]; SLOTS], target: &V7) -> V7 {
        let (mut v, mut b) = (row(st, slot::LIM_V), row(st, slot::LIM_B));
        let out = self.limit(&mut v, &mut b, &st[slot::LIM_LO], &st[slot::LIM_HI], target);
        st[slot::LIM_V] = v;
        st[slot::LIM_B] = b;
        out
    }

    /// One robot-side step while not stopping: the transport's copy (`fresh`: a new command
    /// arrived), the guard, the filter and limiter (robot side), the reflex, `qd_cmd` and the
    /// executed state. `q` and the command must be finite (`InvalidInput` naming them, nothing
    /// written).
    pub fn step(&self, st: &mut [[f64; NJ]; SLOTS], io: Io<'_>, fresh: bool) -> Result<Outcome> {
        let src = if self.opts.robot_side {
            *io.sent
        } else {
            st[slot::SENT]
        };
        if let Some(i) = io.q.iter().position(|x| !x.is_finite()) {
            return Err(CoreError::input("q", format!("entry {i} is {}", io.q[i])));
        }
        if fresh {
            if let Some(i) = src.iter().position(|x| !x.is_finite()) {
                return Err(CoreError::input(
                    "command",
                    format!("entry {i} is {} (must be finite)", src[i]),
                ));
            }
            st[slot::RECEIVED] = src;
        }
        if self.joint_limit_hit(io.q, io.qd_cmd) {
            return Ok(Outcome::JointLimit);
        }
        let rx = st[slot::RECEIVED];
        let o = self.opts;
        let cand = if o.robot_side {
            *io.qd_lp = if o.lowpass {
                let mut y = row(st, slot::LP_Y);
                let out = self.lowpass(&mut y, &rx);
                st[slot::LP_Y] = y;
                out
            } else {
                rx
            };
            if o.rate_limit {
                self.limit_state(st, &*io.qd_lp)
            } else {
                *io.qd_lp
            }
        } else {
            rx
        };
        if o.reflex
            && self.reflex_trips(
                &cand,
                &st[slot::EXEC_V],
                &st[slot::EXEC_A],
                &st[slot::REFLEX_LO],
                &st[slot::REFLEX_HI],
            )
        {
            st[slot::CAND] = cand;
            return Ok(Outcome::Reflex);
        }
        *io.qd_cmd = cand;
        if o.track {
            for i in 0..NJ {
                st[slot::EXEC_A][i] = (cand[i] - st[slot::EXEC_V][i]) * self.inv_dt;
            }
            st[slot::EXEC_V] = cand;
        }
        Ok(Outcome::Executed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panda(opts: Options) -> RobotSide {
        let a = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0].map(|x| x * 0.98);
        let j = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0].map(|x| x * 0.98);
        RobotSide::new(
            opts,
            0.386,
            a,
            j,
            1e-3,
            [-2.8; NJ],
            [2.8; NJ],
            a.map(|x| 0.5 / x),
            [0.002; NJ],
            a.map(|x| x / 0.98 * (1.0 + 1e-6)),
            j.map(|x| x / 0.98 * (1.0 + 1e-6)),
        )
        .unwrap()
    }

    const ALL: Options = Options {
        robot_side: true,
        lowpass: true,
        rate_limit: true,
        reflex: true,
        track: true,
    };

    #[test]
    fn clip_is_numpys() {
        assert_eq!(clip(3.0, -1.0, 1.0), 1.0);
        assert_eq!(clip(-3.0, -1.0, 1.0), -1.0);
        assert!(clip(f64::NAN, -1.0, 1.0).is_nan());
        assert_eq!(clip(-0.0, 0.0, 1.0).to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn limiter_keeps_the_limits_on_a_step() {
        let s = panda(ALL);
        let (mut v, mut b) = ([0.0; NJ], [0.0; NJ]);
        let (lo, hi) = ([-2.0; NJ], [2.0; NJ]);
        let (mut pv, mut pa) = ([0.0; NJ], [0.0; NJ]);
        for k in 0..3000 {
            let u = if k < 1500 { [5.0; NJ] } else { [-5.0; NJ] };
            let out = s.limit(&mut v, &mut b, &lo, &hi, &u);
            for i in 0..NJ {
                let a = (out[i] - pv[i]) * 1e3;
                let j = (a - pa[i]) * 1e3;
                assert!(out[i].abs() <= 2.0 * (1.0 + 1e-12));
                assert!(a.abs() <= s.bmax[i] * 1e3 * (1.0 + 1e-9));
                assert!(j.abs() <= s.jh2[i] * 1e6 * (1.0 + 1e-9));
                pa[i] = a;
            }
            pv = out;
        }
        assert!((v[0] + 2.0).abs() < 1e-12);
    }

    #[test]
    fn step_rejects_bad_inputs_and_writes_nothing() {
        let s = panda(ALL);
        let mut st = [[0.0; NJ]; SLOTS];
        st[slot::LIM_LO] = [-2.0; NJ];
        st[slot::LIM_HI] = [2.0; NJ];
        let before = st;
        let (mut lp, mut cmd) = ([0.0; NJ], [0.0; NJ]);
        let mut bad = [0.1; NJ];
        bad[3] = f64::NAN;
        let io = Io {
            q: &[0.0; NJ],
            sent: &bad,
            qd_lp: &mut lp,
            qd_cmd: &mut cmd,
        };
        let e = s.step(&mut st, io, true).unwrap_err();
        assert!(e.to_string().contains("`command`"), "{e}");
        assert_eq!(st, before);
        let io = Io {
            q: &bad,
            sent: &[0.0; NJ],
            qd_lp: &mut lp,
            qd_cmd: &mut cmd,
        };
        assert!(s
            .step(&mut st, io, true)
            .unwrap_err()
            .to_string()
            .contains("`q`"));
        let r = RobotSide::new(
            ALL, 0.3, [1.0; NJ], [1.0; NJ], 0.0, [0.0; NJ], [1.0; NJ], [1.0; NJ], [1.0; NJ],
            [1.0; NJ], [1.0; NJ],
        );
        assert!(r.unwrap_err().to_string().contains("`dt`"));
    }

    #[test]
    fn guard_and_reflex_trip() {
        let s = panda(ALL);
        let mut st = [[0.0; NJ]; SLOTS];
        st[slot::LIM_LO] = [-2.0; NJ];
        st[slot::LIM_HI] = [2.0; NJ];
        st[slot::REFLEX_LO] = [-2.2; NJ];
        st[slot::REFLEX_HI] = [2.2; NJ];
        let (mut lp, mut cmd) = ([0.0; NJ], [0.0; NJ]);
        cmd[2] = 2.0; // stopping distance from 2.7 rad beyond 2.8
        let io = Io {
            q: &[2.7; NJ],
            sent: &[0.0; NJ],
            qd_lp: &mut lp,
            qd_cmd: &mut cmd,
        };
        assert_eq!(s.step(&mut st, io, true).unwrap(), Outcome::JointLimit);
        // without the limiter a step of 1 rad/s is a reflex
        let s = panda(Options {
            rate_limit: false,
            lowpass: false,
            ..ALL
        });
        let (mut lp, mut cmd) = ([0.0; NJ], [0.0; NJ]);
        let io = Io {
            q: &[0.0; NJ],
            sent: &[1.0; NJ],
            qd_lp: &mut lp,
            qd_cmd: &mut cmd,
        };
        assert_eq!(s.step(&mut st, io, true).unwrap(), Outcome::Reflex);
        assert_eq!(st[slot::CAND], [1.0; NJ]);
        assert_eq!(cmd, [0.0; NJ]);
    }
}
