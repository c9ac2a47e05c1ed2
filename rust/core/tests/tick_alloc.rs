//! The robot side of the 1 kHz tick allocates nothing: a counting global allocator sees no
//! allocation over 5000 robot-side and PC-side steps (guard, filter, limiter, reflex, tracking;
//! the test's own thread).

use dsmotion_core::tick::{slot, Io, Options, Outcome, RobotSide, SLOTS};

#[path = "common/counting.rs"]
mod counting;
use counting::{allocations, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_robot_side_step_allocates_nothing() {
    let a = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0].map(|x| x * 0.98);
    let j = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0].map(|x| x * 0.98);
    let opts = Options {
        robot_side: true,
        lowpass: true,
        rate_limit: true,
        reflex: true,
        track: true,
    };
    let side = RobotSide::new(
        opts,
        0.386,
        a,
        j,
        1e-3,
        [-2.8; 7],
        [2.8; 7],
        a.map(|x| 0.5 / x),
        [0.002; 7],
        a.map(|x| x / 0.98 * (1.0 + 1e-6)),
        j.map(|x| x / 0.98 * (1.0 + 1e-6)),
    )
    .unwrap();
    let mut st = [[0.0; 7]; SLOTS];
    st[slot::LIM_LO] = [-2.0; 7];
    st[slot::LIM_HI] = [2.0; 7];
    st[slot::REFLEX_LO] = [-2.2; 7];
    st[slot::REFLEX_HI] = [2.2; 7];
    let mut pc = st; // the PC side's own limiter and filter
    let (mut lp, mut cmd) = ([0.0; 7], [0.0; 7]);
    let mut executed = 0;
    let n = allocations(|| {
        for k in 0..5000 {
            let u = if (k / 500) % 2 == 0 { 3.0 } else { -3.0 };
            let sent = [u * 0.1 * ((k % 13) as f64); 7];
            side.pc_step(&mut pc, &sent, &mut lp);
            let io = Io {
                q: &[0.1; 7],
                sent: &sent,
                qd_lp: &mut lp,
                qd_cmd: &mut cmd,
            };
            if side.step(&mut st, io, k % 10 != 0).unwrap() == Outcome::Executed {
                executed += 1;
            }
        }
    });
    assert_eq!(n, 0, "allocations in 5000 steps");
    assert!(executed > 4000);
}
