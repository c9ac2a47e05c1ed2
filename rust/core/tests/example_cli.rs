//! The `realtime_loop` example never panics on a bad command line (issue 11, F11): every bad
//! SECONDS or start value exits with code 2 and a message on stderr.
//!
//! `cargo test` builds the examples before it runs the tests; the binary is found beside the
//! test executable (`target/<profile>/examples/`).

use dsmotion_core::{DsModel, LinearDs, LinearSpec};
use std::path::PathBuf;
use std::process::Command;

fn example() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe
        .parent()
        .and_then(|p| p.parent())
        .expect("target/<profile>");
    let name = if cfg!(windows) {
        "realtime_loop.exe"
    } else {
        "realtime_loop"
    };
    let path = profile_dir.join("examples").join(name);
    assert!(
        path.is_file(),
        "{} not built (cargo test builds the examples)",
        path.display()
    );
    path
}

fn model_file() -> PathBuf {
    let m = DsModel::Linear(
        LinearDs::new(&LinearSpec {
            a: vec![vec![-1.0, 0.0], vec![0.0, -1.0]],
            goal: vec![0.0, 0.0],
        })
        .unwrap(),
    );
    let path =
        std::env::temp_dir().join(format!("dsmotion_example_cli_{}.json", std::process::id()));
    m.save(&path, serde_json::Value::Null).unwrap();
    path
}

#[test]
fn bad_command_lines_exit_2_with_a_message() {
    let exe = example();
    let model = model_file();
    let cases: &[(&[&str], &str)] = &[
        (&["0"], "finite number > 0"),
        (&["-1"], "finite number > 0"),
        (&["nan"], "finite number > 0"),
        (&["inf"], "finite number > 0"),
        (&["1e30"], "at most 3600"),
        (&["abc"], "not a number"),
        (&["0.0001"], "at least one 1 ms tick"),
        (&["0.01", "1,abc"], "not a number"),
        (&["0.01", "1,2,3"], "3 coordinates"),
        (&["0.01", "1,1e999"], "not finite"),
        (&["0.01", "1,2", "extra"], "at most 3 arguments"),
    ];
    for (args, msg) in cases {
        let out = Command::new(&exe)
            .arg(&model)
            .args(*args)
            .output()
            .expect("run the example");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: status {:?}, stderr {stderr}",
            out.status
        );
        assert!(
            stderr.contains(msg),
            "{args:?}: stderr {stderr:?} lacks {msg:?}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
    let out = Command::new(&exe)
        .arg(&model)
        .args(["0.01", "1,2"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("deadline misses"));
    let out = Command::new(&exe)
        .arg(model.with_extension("missing"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let _ = std::fs::remove_file(&model);
}
