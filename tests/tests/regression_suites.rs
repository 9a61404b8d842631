//! The guard of issue 51: short versions of the suites beside the thesis's tables, so that a
//! default that helps Table 5.2, 5.3 and the clutter suite but hurts the cases beside them cannot
//! land unseen again. `pushctl eval` in lockstep, in-process, seeded:
//!
//! - large turns (goals 90–150° off the start heading, both halves of the suite): every one of
//!   the first three runs a goal of `turns` and the first two of `turns-heldout` within 0.2 m.
//!   With the open-space turn limit on by default (main at `d9a2cfc`), run 2 timed out at two goals of `turns` (0.27 m beside (0, 2.5), and 1.75 m from
//!   (-2.165, -1.25) after standing still for 45 s);
//! - passages (a slalom, a door, offset gaps): no run touches an obstacle, and no fewer of the
//!   first run of each world reach the goal than today (3 of 3 in `passages`, 2 of 3 in
//!   `passages-heldout`, where `gaps-b`'s run 0 times out 5.8 m from the goal).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::Value;

/// Runs `pushctl eval --suite SUITE --runs RUNS` and returns its results.json.
fn eval(suite: &str, runs: usize) -> Value {
    push_tests::eval(suite, &["--suite", suite, "--runs", &runs.to_string()])
}

/// The runs of a results.json.
fn runs(r: &Value) -> &Vec<Value> {
    r["runs"]
        .as_array()
        .unwrap_or_else(|| panic!("results.json without runs: {r}"))
}

/// One line per run that did not succeed.
fn failures(r: &Value) -> Vec<String> {
    runs(r)
        .iter()
        .filter(|x| x["success"] != true)
        .map(|x| {
            format!(
                "goal {} run {}: {} at {:.2} m",
                x["goal"], x["run"], x["outcome"], x["accuracy_m"]
            )
        })
        .collect()
}

#[test]
fn large_turns_reach_every_goal() {
    // With the turn limit on, run 2 failed at two goals of `turns` and run 0 at (-0.93, 1.994) of
    // `turns-heldout`.
    for (suite, n) in [("turns", 3), ("turns-heldout", 2)] {
        let r = eval(suite, n);
        assert_eq!(runs(&r).len(), 4 * n, "{suite}: 4 goals, {n} runs each");
        let failed = failures(&r);
        assert!(failed.is_empty(), "{suite}: {failed:#?}");
    }
}

#[test]
fn passages_are_pushed_through_without_a_collision() {
    for (suite, least) in [("passages", 3), ("passages-heldout", 2)] {
        let r = eval(suite, 1);
        let all = runs(&r);
        assert_eq!(all.len(), 3, "{suite}: 3 worlds, 1 run each");
        let hits: Vec<&Value> = all.iter().filter(|x| x["collision"] == true).collect();
        assert!(hits.is_empty(), "{suite}: collisions {hits:#?}");
        let reached = all.iter().filter(|x| x["success"] == true).count();
        assert!(
            reached >= least,
            "{suite}: {reached} of 3 within 0.2 m, at least {least} before: {:#?}",
            failures(&r)
        );
    }
}
