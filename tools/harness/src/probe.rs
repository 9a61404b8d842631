//! `pushctl eval --probe GOAL,RUN,T`: what each push would have cost. One MPPI run of the suite
//! runs as in the evaluation; at time T its state is held and a set of constant commands (and
//! the controller's own warm-start sequence) are rolled out through the same model and scored
//! by the same terms, term by term. The traces show the cost of the sample MPPI chose; a probe
//! shows what the alternatives it turned down cost, which is what tells why a run stands still
//! (a push forward that a term charges more than standing still).

use crate::eval::{run_episode, RunRecord, Suite};
use anyhow::{bail, Result};
use push_controller::controller::{Controller, CycleReport, MppiController};
use push_models::corridor::CorridorField;
use push_models::scoring::score_rollouts;
use push_models::{ObjectState, Pose2, RobotState, UnicycleCommand};
use push_planner::PlannerConfig;
use serde::Serialize;
use std::sync::Arc;

/// Which run to probe, and when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeAt {
    /// Index of the goal in the suite.
    pub goal: usize,
    /// Run of that goal (seed = the suite's seed + run).
    pub run: usize,
    /// Episode time of the probe, s.
    pub time: f64,
}

impl std::str::FromStr for ProbeAt {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let [g, r, t] = parts[..] else {
            return Err(format!("{s:?}: expected GOAL,RUN,T (e.g. 0,3,25)"));
        };
        let time: f64 = t.parse().map_err(|e| format!("time {t:?}: {e}"))?;
        if !(time.is_finite() && time >= 0.0) {
            return Err(format!("time {t:?} must be finite and >= 0"));
        }
        Ok(ProbeAt {
            goal: g.parse().map_err(|e| format!("goal index {g:?}: {e}"))?,
            run: r.parse().map_err(|e| format!("run {r:?}: {e}"))?,
            time,
        })
    }
}

/// One scored command sequence.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeCandidate {
    /// What it is: "v=0.20 ω=+0.00" for a constant command, "warm start" for MPPI's own.
    pub label: String,
    /// Its first command.
    pub first: [f64; 2],
    /// Its total cost (Eq 4.8: the running terms over the horizon plus the terminal cost).
    pub cost: f64,
    /// Each term's part of the cost, in [`push_controller::costs::TERMS`] order.
    pub terms: Vec<(String, f64)>,
    /// The predicted object pose at the horizon's end.
    pub object_end: Pose2,
}

/// What a probe found.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeReport {
    /// Goal of the run.
    pub goal: [f64; 2],
    /// Run of the goal.
    pub run: usize,
    /// Seed.
    pub seed: u64,
    /// Episode time of the probe, s.
    pub time_s: f64,
    /// The robot's pose then.
    pub robot: Pose2,
    /// The object's pose then.
    pub object: Pose2,
    /// Whether a corridor was set.
    pub corridor: bool,
    /// The cycle's top sampled speed, m/s.
    pub v_max: f64,
    /// The scored sequences: the warm start first, then the constant commands.
    pub candidates: Vec<ProbeCandidate>,
    /// How the run ended (it runs on after the probe).
    pub outcome: String,
    /// Its final accuracy, m.
    pub accuracy_m: f64,
}

/// The constant commands a probe scores: speeds from standing still to the cycle's top speed,
/// each straight and turning either way at half the robot's turn rate.
pub fn probe_commands(v_max: f64, omega_max: f64) -> Vec<[f64; 2]> {
    let w = omega_max / 2.0;
    [0.0, 0.25, 0.5, 1.0]
        .iter()
        .flat_map(|f| [[f * v_max, 0.0], [f * v_max, w], [f * v_max, -w]])
        .collect()
}

/// Scores a sequence of `T` commands from the state, with the controller's model and terms.
fn score_sequence(
    mppi: &MppiController,
    robot: &RobotState,
    object: &ObjectState,
    goal: [f64; 2],
    label: String,
    sequence: &[[f64; 2]],
) -> ProbeCandidate {
    let m = &mppi.mppi;
    let mut spec = m.spec(mppi.substeps);
    spec.samples = 1;
    let controls: Vec<f32> = sequence
        .iter()
        .flat_map(|u| [u[0] as f32, u[1] as f32])
        .collect();
    let out = push_models::rollout::rollout(mppi.predictor, robot, object, &controls, &spec);
    let scores = score_rollouts(
        &m.scoring_context(goal),
        object,
        &controls,
        &out,
        1,
        spec.horizon,
        1,
    );
    let n = out.object_mean.len();
    let end = |i: usize| f64::from(out.object_mean[n - 3 + i]);
    ProbeCandidate {
        label,
        first: sequence.first().copied().unwrap_or_default(),
        cost: scores.costs.first().copied().unwrap_or(f64::NAN),
        terms: scores
            .terms
            .iter()
            .map(|t| (t.name.to_string(), t.best))
            .collect(),
        object_end: Pose2::new(end(0), end(1), end(2)),
    }
}

/// The controller of a probed run: MPPI as in the evaluation, which at the probe's time also
/// scores the candidates.
struct Probing<'a> {
    inner: MppiController<'a>,
    at: f64,
    time: f64,
    found: Option<ProbeReport>,
}

impl Controller for Probing<'_> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn reset(&mut self) {
        self.inner.reset();
        self.time = 0.0;
    }
    fn set_corridor(&mut self, corridor: Option<Arc<CorridorField>>) {
        self.inner.set_corridor(corridor);
    }
    fn last_report(&self) -> Option<&CycleReport> {
        self.inner.last_report()
    }
    fn command(
        &mut self,
        robot: &RobotState,
        object: &ObjectState,
        goal: [f64; 2],
    ) -> UnicycleCommand {
        let dt = self.inner.mppi.config().dt;
        if self.found.is_none() && self.time + 1e-9 >= self.at {
            let m = &self.inner.mppi;
            let limits = m.sampling_limits(robot, object, goal);
            let horizon = m.config().horizon;
            let mut candidates = vec![score_sequence(
                &self.inner,
                robot,
                object,
                goal,
                "warm start".into(),
                m.nominal(),
            )];
            for c in probe_commands(limits.v_max, limits.omega_max) {
                candidates.push(score_sequence(
                    &self.inner,
                    robot,
                    object,
                    goal,
                    format!("v={:.2} ω={:+.2}", c[0], c[1]),
                    &vec![c; horizon],
                ));
            }
            self.found = Some(ProbeReport {
                goal,
                run: 0,
                seed: 0,
                time_s: self.time,
                robot: robot.pose,
                object: object.pose,
                corridor: m.corridor().is_some(),
                v_max: limits.v_max,
                candidates,
                outcome: String::new(),
                accuracy_m: f64::NAN,
            });
        }
        self.time += dt;
        self.inner.command(robot, object, goal)
    }
}

/// Runs the probed run and returns what the probe found.
pub fn probe_run(
    world: &push_models::world::WorldConfig,
    suite: &Suite,
    at: ProbeAt,
    controller: MppiController,
    planner: Option<PlannerConfig>,
) -> Result<ProbeReport> {
    let Some(&goal) = suite.goals.get(at.goal) else {
        bail!(
            "goal index {} is not in the suite ({} goals)",
            at.goal,
            suite.goals.len()
        );
    };
    let mut probing = Probing {
        inner: controller,
        at: at.time,
        time: 0.0,
        found: None,
    };
    let rec: RunRecord = run_episode(world, suite, goal, at.run, &mut probing, planner);
    let Some(mut report) = probing.found else {
        bail!(
            "the run ended ({}) at {:.1} s, before the probe's {:.1} s",
            rec.outcome,
            rec.time_s,
            at.time
        );
    };
    report.run = at.run;
    report.seed = rec.seed;
    report.outcome = rec.outcome;
    report.accuracy_m = rec.accuracy_m;
    Ok(report)
}

/// The report as Markdown: the state, then one row per candidate with its nonzero terms.
pub fn probe_markdown(r: &ProbeReport) -> String {
    let mut names: Vec<&str> = Vec::new();
    for c in &r.candidates {
        for (n, v) in &c.terms {
            if v.abs() > 1e-9 && !names.contains(&n.as_str()) {
                names.push(n);
            }
        }
    }
    let mut md = format!(
        "# Probe: goal ({}, {}), run {} (seed {}), t = {:.1} s\n\n\
         Robot ({:.3}, {:.3}, {:.1}°), object ({:.3}, {:.3}, {:.1}°), {}, top sampled speed \
         {:.2} m/s. The run went on to end {} at {:.3} m.\n\n\
         | sequence | cost | object at the horizon's end |",
        r.goal[0],
        r.goal[1],
        r.run,
        r.seed,
        r.time_s,
        r.robot.x,
        r.robot.y,
        r.robot.theta.to_degrees(),
        r.object.x,
        r.object.y,
        r.object.theta.to_degrees(),
        if r.corridor {
            "in a corridor"
        } else {
            "open space"
        },
        r.v_max,
        r.outcome,
        r.accuracy_m
    );
    for n in &names {
        md.push_str(&format!(" {n} |"));
    }
    md.push_str("\n|---|---|---|");
    md.push_str(&"---|".repeat(names.len()));
    md.push('\n');
    for c in &r.candidates {
        md.push_str(&format!(
            "| {} | {:.1} | ({:.3}, {:.3}, {:.1}°) |",
            c.label,
            c.cost,
            c.object_end.x,
            c.object_end.y,
            c.object_end.theta.to_degrees()
        ));
        for n in &names {
            let v = c
                .terms
                .iter()
                .find(|(m, _)| m == n)
                .map_or(0.0, |(_, v)| *v);
            md.push_str(&format!(" {v:.1} |"));
        }
        md.push('\n');
    }
    md
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::eval::load_suite;
    use push_controller::{Mppi, MppiConfig};
    use push_models::inference::{Precision, Predictor};
    use push_models::world::WorldConfig;

    fn controller<'a>(world: &WorldConfig, predictor: &'a Predictor) -> MppiController<'a> {
        MppiController {
            mppi: Mppi::new(
                MppiConfig::default(),
                world.robot.limits,
                world.push_geometry(),
            ),
            predictor,
            substeps: world.physics.substeps as usize,
            last: None,
        }
    }

    #[test]
    fn a_probe_scores_the_turned_down_pushes_term_by_term_and_leaves_the_run_as_it_was() {
        let suite = load_suite("smoke").unwrap();
        let world = WorldConfig::default_world();
        let (ensemble, _) = push_models::ensemble::load(&suite.model_dir()).unwrap();
        let predictor = Predictor::new(&ensemble, Precision::F32);
        let at = ProbeAt {
            goal: 0,
            run: 0,
            time: 1.0,
        };
        let r = probe_run(&world, &suite, at, controller(&world, &predictor), None).unwrap();
        assert!((r.time_s - 1.0).abs() < 1e-6, "{}", r.time_s);
        assert!(!r.corridor);
        // The warm start, then 4 speeds × straight and both turns.
        assert_eq!(r.candidates.len(), 13);
        assert_eq!(r.candidates[0].label, "warm start");
        for c in &r.candidates {
            let sum: f64 = c.terms.iter().map(|(_, v)| v).sum();
            assert!((sum - c.cost).abs() < 1e-6 * c.cost.abs().max(1.0), "{c:?}");
            assert!(c.cost.is_finite() && c.object_end.x.is_finite());
            for (name, v) in &c.terms {
                if name.starts_with("corridor") || name == "path_heading" {
                    assert_eq!(*v, 0.0, "{name} in open space");
                }
            }
        }
        let still = &r.candidates[1];
        assert_eq!(still.first, [0.0, 0.0]);
        let fastest = &r.candidates[10];
        assert_eq!(fastest.first, [r.v_max, 0.0]);
        // One second in, with the goal 1.5 m ahead, a straight push beats standing still (the
        // fastest overshoots within the 4 s horizon), and the model moves the box when pushed.
        let best_straight = [4, 7, 10]
            .iter()
            .map(|&i| r.candidates[i].cost)
            .fold(f64::INFINITY, f64::min);
        assert!(
            best_straight < still.cost,
            "{best_straight} vs {}",
            still.cost
        );
        assert!(fastest.object_end.x > still.object_end.x + 0.5);
        // The probe only looks: the run ends as the same run without it.
        let mut plain = controller(&world, &predictor);
        let rec = run_episode(&world, &suite, suite.goals[0], 0, &mut plain, None);
        assert_eq!(
            (r.outcome.as_str(), r.accuracy_m),
            (rec.outcome.as_str(), rec.accuracy_m)
        );
        // A probe after the run's end says so.
        let late = ProbeAt { time: 1e3, ..at };
        let err = probe_run(&world, &suite, late, controller(&world, &predictor), None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("before the probe"), "{err}");
        let md = probe_markdown(&r);
        assert!(
            md.contains("| warm start |") && md.contains("| v=0.00 ω=+0.00 |"),
            "{md}"
        );
    }

    #[test]
    fn a_probe_is_named_by_goal_run_and_time() {
        assert_eq!(
            "1, 3, 25.5".parse::<ProbeAt>(),
            Ok(ProbeAt {
                goal: 1,
                run: 3,
                time: 25.5
            })
        );
        for bad in ["0,3", "0,3,-1", "a,3,1", "0,3,inf", "0,3,1,2"] {
            assert!(bad.parse::<ProbeAt>().is_err(), "{bad}");
        }
    }
}
