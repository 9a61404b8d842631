//! A closed-loop push among obstacles (environment 1, goal (7.5, 3.5)): lockstep, seeded, the
//! planner building the corridor from the simulated LiDAR as the robot goes and MPPI pushing inside
//! it (`pushctl eval`, the services' code in-process). The box must reach the goal without robot
//! or box touching an obstacle, and the results must carry the collision count.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_tests::pushctl;

#[test]
fn mppi_pushes_round_the_obstacle_to_the_goal_without_collision() {
    let dir = std::env::temp_dir().join(format!("push-clutter-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let suite = dir.join("suite.toml");
    let text = "name = \"clutter-test\"\nruns = 1\nseed = 1\ntime_limit = 60.0\nthresholds = [0.2]\ngoals = [[7.5, 3.5]]\ngoal_worlds = [\"obstacles-1\"]\n\n\
        [initial]\nobject = [0.0, 0.0]\ntheta_o_deg = [-30.0, 30.0]\ntheta_r_deg = [-5.0, 5.0]\ny_r = [-0.24, 0.24]\n";
    std::fs::write(&suite, text).unwrap_or_else(|e| panic!("{e}"));
    let model = push_tests::SIM_BOX_MODEL_DIR;
    let out = dir.join("out");
    let status = std::process::Command::new(pushctl())
        .args(["eval", "--methods", "mppi", "--model", model, "--suite"])
        .arg(&suite)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(status.success());
    let r: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("results.json")).unwrap_or_else(|e| panic!("{e}")),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let run = &r["runs"][0];
    assert_eq!(run["collision"], false, "{run}");
    assert!(
        run["plans"].as_u64().unwrap_or(0) >= 1,
        "the planner made a corridor: {run}"
    );
    assert!(
        matches!(run["outcome"].as_str(), Some("reached") | Some("stalled")),
        "{run}"
    );
    assert!(run["accuracy_m"].as_f64().unwrap_or(1.0) < 0.1, "{run}");
    assert_eq!(r["results"][0]["collisions"], 0);
    assert!(
        r["planner"].is_object(),
        "the planner settings are recorded"
    );
    assert!(out.join("mppi_7.5_3.5.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
