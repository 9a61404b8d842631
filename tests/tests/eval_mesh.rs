//! The evaluation harness in-process and through the services over a loopback mesh (simulator in
//! lockstep, MPPI service) give the same run for a seed, bit for bit: the in-process harness that
//! makes Table 5.2 fast stands for the services.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_tests::pushctl;
use std::path::Path;

fn eval(suite: &Path, out: &Path, mesh: bool) -> serde_json::Value {
    let model = push_tests::SIM_BOX_MODEL_DIR;
    let mut cmd = std::process::Command::new(pushctl());
    cmd.args(["eval", "--suite"])
        .arg(suite)
        .args(["--methods", "mppi", "--model", model, "--out"])
        .arg(out);
    if mesh {
        cmd.arg("--mesh");
    }
    let status = cmd
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(status.success(), "pushctl eval (mesh: {mesh}) failed");
    let text = std::fs::read_to_string(out.join("results.json")).unwrap_or_else(|e| panic!("{e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn in_process_and_mesh_runs_agree_for_a_seed() {
    let dir = std::env::temp_dir().join(format!("push-eval-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    // A rotated, off-centre start of Table 4.2 (seed 3) to a goal that needs a turn.
    let suite = dir.join("suite.toml");
    std::fs::write(
        &suite,
        "name = \"mesh-check\"\nruns = 1\nseed = 3\ntime_limit = 30.0\nthresholds = [1.0, 0.2]\ngoals = [[2.0, 1.0]]\n\
         [initial]\nobject = [0.0, 0.0]\ntheta_o_deg = [-30.0, 30.0]\ntheta_r_deg = [-5.0, 5.0]\ny_r = [-0.24, 0.24]\n",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let local = eval(&suite, &dir.join("local"), false);
    let mesh = eval(&suite, &dir.join("mesh"), true);
    let (a, b) = (&local["runs"][0], &mesh["runs"][0]);
    // A run that gets there (reached or stalled within 0.15 m: which of the two depends on the
    // rounding of the CPU's network kernels), so the comparison covers a whole push.
    assert_eq!(a["success"], true, "{a}");
    for key in [
        "outcome",
        "accuracy_m",
        "time_s",
        "path_object_m",
        "path_robot_m",
        "success_at",
    ] {
        assert_eq!(a[key], b[key], "{key}: in-process {a} vs mesh {b}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
