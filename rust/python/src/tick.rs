//! `RobotSideKernel`: the robot side of the 1 kHz tick (`dsmotion_core::tick`) over the loop's
//! preallocated NumPy buffers — the tick's row and the (12, 7) state buffer whose rows the
//! Python objects (rate limiter, low-pass filter, executed command, transport) are views of.
//! Built by `dsmotion.robot.loop.core_tick`; not a public API.

use crate::convert::{self, input_error, scalar, IntoPyResult};
use crate::models::array7;
use dsmotion_core::ik::NJ;
use dsmotion_core::tick::{self, Io, Options, Outcome, RobotSide, SLOTS};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

fn part(r: &[f64], at: usize) -> [f64; NJ] {
    r[at..at + NJ].try_into().unwrap_or([0.0; NJ])
}

/// The robot-side step of a tick in one call, and the PC-side smoothing (`limiter_side="pc"`).
#[pyclass(frozen, module = "dsmotion._core")]
pub struct RobotSideKernel {
    core: RobotSide,
    /// Offsets into the row: q, qd_ik, qd_lp, qd_cmd (7 each).
    offsets: [usize; 4],
}

/// Borrow the row (checked length) and the state buffer (shape (SLOTS, 7), C-contiguous),
/// copy the state in, run `f`, copy it back when `f` asks (returns `(result, write_back)`).
fn with_buffers<R>(
    row: &Bound<'_, PyArray1<f64>>,
    state: &Bound<'_, PyArray2<f64>>,
    need: usize,
    f: impl FnOnce(&mut [f64], &mut [[f64; NJ]; SLOTS]) -> PyResult<(R, bool)>,
) -> PyResult<R> {
    convert::with_row_mut(row, "row", need, |r| {
        if state.shape() != [SLOTS, NJ] {
            return Err(input_error(
                "state",
                format!("has shape {:?}, expected ({SLOTS}, {NJ})", state.shape()),
            ));
        }
        let mut sw = state
            .try_readwrite()
            .map_err(|_| input_error("state", "is borrowed elsewhere"))?;
        let s = sw
            .as_slice_mut()
            .map_err(|_| input_error("state", "must be C-contiguous"))?;
        let mut st = [[0.0; NJ]; SLOTS];
        for (i, rowv) in st.iter_mut().enumerate() {
            rowv.copy_from_slice(&s[i * NJ..(i + 1) * NJ]);
        }
        let (out, write) = f(r, &mut st)?;
        if write {
            for (i, rowv) in st.iter().enumerate() {
                s[i * NJ..(i + 1) * NJ].copy_from_slice(rowv);
            }
        }
        Ok(out)
    })
}

#[pymethods]
impl RobotSideKernel {
    #[new]
    #[pyo3(signature = (options, alpha, a_max, j_max, dt, q_lo, q_hi, inv2a, a_over_j, alim, jlim, offsets))]
    fn new(
        options: (bool, bool, bool, bool, bool),
        alpha: &Bound<'_, PyAny>,
        a_max: &Bound<'_, PyAny>,
        j_max: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
        q_lo: &Bound<'_, PyAny>,
        q_hi: &Bound<'_, PyAny>,
        inv2a: &Bound<'_, PyAny>,
        a_over_j: &Bound<'_, PyAny>,
        alim: &Bound<'_, PyAny>,
        jlim: &Bound<'_, PyAny>,
        offsets: (usize, usize, usize, usize),
    ) -> PyResult<Self> {
        let (robot_side, lowpass, rate_limit, reflex, track) = options;
        let core = RobotSide::new(
            Options {
                robot_side,
                lowpass,
                rate_limit,
                reflex,
                track,
            },
            scalar(alpha, "alpha")?,
            array7(a_max, "a_max")?,
            array7(j_max, "j_max")?,
            scalar(dt, "dt")?,
            array7(q_lo, "q_lo")?,
            array7(q_hi, "q_hi")?,
            array7(inv2a, "inv2a")?,
            array7(a_over_j, "a_over_j")?,
            array7(alim, "alim")?,
            array7(jlim, "jlim")?,
        )
        .py()?;
        Ok(RobotSideKernel {
            core,
            offsets: [offsets.0, offsets.1, offsets.2, offsets.3],
        })
    }

    /// The names of the state buffer's rows, in order.
    #[classattr]
    #[allow(non_snake_case)]
    fn SLOTS() -> Vec<&'static str> {
        tick::SLOT_NAMES.to_vec()
    }

    /// One robot-side step while not stopping (`fresh`: a new command arrived). Returns 0 (the
    /// command executed, in `qd_cmd`), 1 (the joint-limit guard tripped: nothing after the
    /// transport ran) or 2 (the reflex rejects the command in the state's `cand` row). A
    /// non-finite q or command raises InvalidInputError naming it, and nothing is written.
    fn step(
        &self,
        row: &Bound<'_, PyArray1<f64>>,
        state: &Bound<'_, PyArray2<f64>>,
        fresh: bool,
    ) -> PyResult<u8> {
        let [oq, oik, olp, ocmd] = self.offsets;
        let need = oq.max(oik).max(olp).max(ocmd) + NJ;
        with_buffers(row, state, need, |r, st| {
            let (q, sent) = (part(r, oq), part(r, oik));
            let (mut lp, mut cmd) = (part(r, olp), part(r, ocmd));
            let io = Io {
                q: &q,
                sent: &sent,
                qd_lp: &mut lp,
                qd_cmd: &mut cmd,
            };
            let out = self.core.step(st, io, fresh).py()?;
            r[olp..olp + NJ].copy_from_slice(&lp);
            r[ocmd..ocmd + NJ].copy_from_slice(&cmd);
            let code = match out {
                Outcome::Executed => 0,
                Outcome::JointLimit => 1,
                Outcome::Reflex => 2,
            };
            Ok((code, true))
        })
    }

    /// The PC-side smoothing: `qd_ik` → filter → `qd_lp` → limiter → the state's `sent` row.
    /// A non-finite `qd_ik` raises InvalidInputError naming it.
    fn pc_step(
        &self,
        row: &Bound<'_, PyArray1<f64>>,
        state: &Bound<'_, PyArray2<f64>>,
    ) -> PyResult<()> {
        let [_, oik, olp, _] = self.offsets;
        let need = oik.max(olp) + NJ;
        with_buffers(row, state, need, |r, st| {
            let qd_ik = part(r, oik);
            convert::finite_point("qd_ik", &qd_ik)?;
            let mut lp = part(r, olp);
            self.core.pc_step(st, &qd_ik, &mut lp);
            r[olp..olp + NJ].copy_from_slice(&lp);
            Ok(((), true))
        })
    }
}
