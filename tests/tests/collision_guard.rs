//! The collision guard (issue 51): a command whose own path (one period held, then braking)
//! would bring the robot or the box into an obstacle of the planner's map never goes out.
//!
//! The positive control is a controller that ignores obstacles: C_exit 0, and λ = 50 so that the
//! weighted average spreads over many samples. Without the guard it hits an obstacle in every run
//! (9 of 9 runs of `slalom-a`, `door-a` and `gaps-a`, seeds 5-7, 40 s, on 2026-12-25; in `slalom-a`
//! seed 7 after 10.6 s); with the guard the same controller touched nothing in the same 9 runs,
//! stopping instead (1851 guarded cycles).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::Value;

/// One run of `slalom-a` (seed 7, 15 s) with the obstacle-blind settings, the guard on or off.
fn slalom_run(guard: bool) -> Value {
    let dir = std::env::temp_dir().join(format!("push-guard-slalom-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let suite = dir.join(format!("suite-{guard}.toml"));
    let text = "name = \"guard-slalom\"\nruns = 1\nseed = 7\ntime_limit = 15.0\nthresholds = [0.2]\ngoals = [[8.0, 0.0]]\ngoal_worlds = [\"slalom-a\"]\n\n\
        [initial]\nobject = [0.0, 0.0]\ntheta_o_deg = [-30.0, 30.0]\ntheta_r_deg = [-5.0, 5.0]\ny_r = [-0.24, 0.24]\n";
    std::fs::write(&suite, text).unwrap_or_else(|e| panic!("{e}"));
    let config = dir.join(format!("mppi-{guard}.toml"));
    let settings =
        format!("collision_guard = {guard}\nlambda = 50.0\n\n[weights]\ncorridor_exit = 0.0\n");
    std::fs::write(&config, settings).unwrap_or_else(|e| panic!("{e}"));
    let (suite, config) = (suite.display().to_string(), config.display().to_string());
    let r = push_tests::eval(
        &format!("guard-{guard}"),
        &["--suite", &suite, "--mppi-config", &config],
    );
    r["runs"][0].clone()
}

#[test]
fn an_obstacle_blind_controller_hits_an_obstacle_without_the_guard_and_never_with_it() {
    let off = slalom_run(false);
    assert_eq!(off["collision"], true, "positive control: {off}");
    let on = slalom_run(true);
    assert_eq!(on["collision"], false, "{on}");
    assert!(on["guarded_cycles"].as_u64().unwrap_or(0) > 0, "{on}");
}
