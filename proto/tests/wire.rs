//! Wire behaviour: every message round-trips through prost; bad payloads are rejected (decode or
//! validation), never a panic.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use prost::Message;
use push_proto::descriptor::{file_descriptor_set, Named, MESSAGE_NAMES};
use push_proto::msg::*;
use push_proto::{decode_checked, Validate, ValidationError, WireError};

fn header() -> Option<Header> {
    Some(Header {
        stamp_ns: 1_700_000_000_000_000_123,
        seq: 42,
        frame_id: "world".into(),
    })
}

fn pose(x: f64) -> Option<Pose2D> {
    Some(Pose2D {
        x,
        y: -x,
        theta: 0.5,
    })
}

fn robot() -> RobotState {
    RobotState {
        header: header(),
        x: 1.0,
        y: 2.0,
        theta: 0.1,
        v: 0.3,
        omega: -0.2,
        covariance: vec![0.0; 25],
    }
}

fn object() -> ObjectState {
    ObjectState {
        header: header(),
        x: 1.6,
        y: 2.0,
        theta: 0.2,
        vx: 0.3,
        vy: 0.01,
        omega: 0.02,
        covariance: vec![],
    }
}

fn push_state() -> PushState {
    PushState {
        header: header(),
        robot: Some(robot()),
        object: Some(object()),
        contact: Some(ContactInfo {
            in_contact: true,
            point_x: 0.49,
            point_y: 0.02,
            bumper_angle: 0.04,
            mode: "sticking".into(),
            gap: 0.0,
        }),
        episode: 3,
    }
}

fn float_grid() -> FloatGrid {
    FloatGrid {
        resolution: 0.05,
        width: 3,
        height: 2,
        origin: pose(-1.0),
        values: vec![0.0, 0.5, 1.0, 0.2, 0.3, 2.0],
    }
}

fn rollout_request() -> RolloutRequest {
    RolloutRequest {
        header: header(),
        model: "box".into(),
        robot: Some(robot()),
        object: Some(object()),
        samples: 2,
        horizon: 3,
        dt: 0.1,
        controls: (0..12).map(|i| i as f32 * 0.01).collect(),
        substeps: 12,
        limits: Some(RobotLimits {
            v_min: 0.0,
            v_max: 0.5,
            omega_max: 0.5,
            accel_max: 1.0,
            alpha_max: 2.0,
        }),
        sampling: None,
        scoring: None,
        ..Default::default()
    }
}

#[test]
fn a_rollout_request_names_its_client_budget_and_precision_within_bounds() {
    let valid = |edit: &dyn Fn(&mut RolloutRequest)| {
        let mut r = rollout_request();
        edit(&mut r);
        r.validate().is_ok()
    };
    assert!(valid(&|r| {
        r.client = "0123456789abcdef0123456789abcdef".into();
        r.budget_ms = 66.5;
        r.precision = Precision::Bf16.into();
    }));
    assert!(!valid(&|r| r.budget_ms = -1.0), "a negative budget");
    assert!(!valid(&|r| r.budget_ms = f64::NAN), "a NaN budget");
    assert!(
        !valid(&|r| r.budget_ms = f64::INFINITY),
        "an infinite budget"
    );
    assert!(
        !valid(&|r| r.client = "x".repeat(65)),
        "a client id of 65 bytes"
    );
    assert!(!valid(&|r| r.precision = 7), "an unknown precision");
    let mut reply = RolloutReply {
        header: header(),
        error: "busy".into(),
        ..Default::default()
    };
    assert!(reply.validate().is_ok());
    reply.queue_ms = f64::NAN;
    assert!(reply.validate().is_err(), "a NaN queue time");
    reply.queue_ms = 3.0;
    reply.queued_behind_ms = f64::INFINITY;
    assert!(
        reply.validate().is_err(),
        "an infinite wait behind other queries"
    );
}

#[test]
fn a_sampled_scored_request_is_checked_and_a_scored_reply_has_one_cost_per_sample() {
    let limits = rollout_request().limits;
    let sampled = |edit: &dyn Fn(&mut RolloutRequest)| {
        let mut r = rollout_request();
        r.controls.clear();
        r.sampling = Some(ControlSampling {
            nominal: vec![0.1; 6],
            std_v: 0.3,
            std_omega: 1.4,
            correlation: 0.8,
            generator_lo: 7,
            generator_hi: 1,
            limits,
        });
        r.scoring = Some(ScoringRequest {
            context_id: 3,
            context: None,
            trajectory_stride: 1,
        });
        edit(&mut r);
        r.validate().is_ok()
    };
    assert!(sampled(&|_| {}));
    assert!(
        !sampled(&|r| r.controls = vec![0.0; 12]),
        "controls and sampling"
    );
    let nominal = |edit: fn(&mut ControlSampling)| {
        move |r: &mut RolloutRequest| {
            if let Some(s) = r.sampling.as_mut() {
                edit(s)
            }
        }
    };
    assert!(
        !sampled(&nominal(|s| s.nominal.truncate(5))),
        "a nominal sequence too short"
    );
    assert!(
        !sampled(&nominal(|s| s.nominal[2] = f64::NAN)),
        "NaN nominal"
    );
    assert!(!sampled(&nominal(|s| s.correlation = 1.0)), "correlation 1");
    assert!(!sampled(&nominal(|s| s.std_v = -0.1)), "negative std");
    assert!(!sampled(&nominal(|s| s.limits = None)), "no limits");
    let context = |edit: fn(&mut ScoringContext)| {
        move |r: &mut RolloutRequest| {
            let mut c = ScoringContext {
                weights_json: "{}".into(),
                robot_length: 0.99,
                robot_width: 0.67,
                bumper_half_angle_deg: 35.0,
                object_size_x: 0.32,
                object_size_y: 0.48,
                goal_x: 3.0,
                goal_y: 0.0,
                corridor: None,
            };
            edit(&mut c);
            if let Some(s) = r.scoring.as_mut() {
                s.context = Some(c);
            }
        }
    };
    assert!(sampled(&context(|_| {})));
    assert!(
        !sampled(&context(|c| c.goal_x = f64::INFINITY)),
        "goal at infinity"
    );
    assert!(!sampled(&context(|c| c.robot_width = 0.0)), "no robot");

    let scored = |edit: &dyn Fn(&mut RolloutReply)| {
        let mut r = rollout_reply();
        r.object_mean.clear();
        r.object_var.clear();
        r.robot.clear();
        r.costs = vec![1.0, 2.0];
        r.best_sample = 0;
        r.trajectories = vec![trajectory()];
        edit(&mut r);
        r.validate().is_ok()
    };
    assert!(scored(&|_| {}));
    assert!(!scored(&|r| r.costs.push(3.0)), "three costs for K = 2");
    assert!(!scored(&|r| r.costs[1] = f64::NAN), "NaN cost");
    assert!(!scored(&|r| r.best_sample = 2), "best out of range");
    assert!(
        scored(&|r| {
            r.costs.clear();
            r.context_unknown = true;
        }),
        "the server asks for the context"
    );
}

#[test]
fn a_rollout_request_carries_its_physics_whole_or_not_at_all() {
    use push_proto::validate::MAX_ROLLOUT_SUBSTEPS;
    // Whether the request, changed by `edit`, validates.
    let valid = |edit: &dyn Fn(&mut RolloutRequest)| {
        let mut r = rollout_request();
        edit(&mut r);
        r.validate().is_ok()
    };
    let limits = |edit: fn(&mut RobotLimits)| {
        move |r: &mut RolloutRequest| {
            if let Some(l) = r.limits.as_mut() {
                edit(l)
            }
        }
    };
    assert!(valid(&|_| {}));
    assert!(
        valid(&|r| {
            r.substeps = 0;
            r.limits = None;
        }),
        "an older client's request"
    );
    assert!(!valid(&|r| r.limits = None), "substeps without limits");
    assert!(!valid(&|r| r.substeps = 0), "limits without substeps");
    assert!(!valid(&|r| r.substeps = 1_000_000), "unbounded substeps");
    assert!(
        !valid(&|r| r.substeps = MAX_ROLLOUT_SUBSTEPS + 1),
        "one substep over the bound"
    );
    assert!(
        valid(&|r| r.substeps = MAX_ROLLOUT_SUBSTEPS),
        "at the bound"
    );
    assert!(!valid(&limits(|l| l.v_max = f64::NAN)), "NaN limit");
    assert!(!valid(&limits(|l| l.v_min = 0.6)), "v_min above v_max");
}

fn rollout_reply() -> RolloutReply {
    RolloutReply {
        header: header(),
        model: "box".into(),
        samples: 2,
        horizon: 3,
        object_mean: vec![0.5; 18],
        object_var: vec![1e-4; 18],
        robot: vec![0.1; 18],
        compute_ms: 1.5,
        error: String::new(),
        ..Default::default()
    }
}

fn trajectory() -> Trajectory2D {
    Trajectory2D {
        robot: vec![Pose2D {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        }],
        object: vec![Pose2D {
            x: 0.6,
            y: 0.0,
            theta: 0.0,
        }],
        cost: 3.0,
        weight: 0.2,
        sample: 1,
    }
}

fn round_trip<M: Message + Default + PartialEq + std::fmt::Debug + Validate + Named>(m: M) {
    let bytes = m.encode_to_vec();
    let back = decode_checked::<M>(&bytes).unwrap_or_else(|e| panic!("{}: {e}", M::FULL_NAME));
    assert_eq!(back, m, "{}", M::FULL_NAME);
}

#[test]
fn every_message_round_trips() {
    round_trip(push_state());
    round_trip(robot());
    round_trip(object());
    round_trip(VelocityCommand {
        header: header(),
        v: 0.3,
        omega: -0.1,
    });
    round_trip(Goal {
        header: header(),
        x: 3.0,
        y: 0.0,
        tolerance: 0.1,
    });
    round_trip(LaserScan {
        header: header(),
        sensor_pose: pose(0.0),
        angle_min: -1.0,
        angle_max: 1.0,
        angle_increment: 0.5,
        range_min: 0.1,
        range_max: 10.0,
        ranges: vec![1.0, 2.0, f32::INFINITY, 3.0, 4.0],
    });
    round_trip(Grid {
        header: header(),
        kind: GridKind::Cost as i32,
        resolution: 0.05,
        width: 2,
        height: 2,
        origin: pose(0.0),
        cells: vec![0, 253, 254, 10],
    });
    round_trip(Corridor {
        header: header(),
        status: CorridorStatus::Ok as i32,
        message: String::new(),
        path: vec![CorridorPoint {
            x: 0.0,
            y: 0.0,
            heading: 0.1,
            radius: 0.8,
        }],
        normalized: Some(float_grid()),
        clearance: Some(float_grid()),
        goal: Some(Goal {
            header: header(),
            x: 7.5,
            y: 3.5,
            tolerance: 0.1,
        }),
        nearest: vec![0, 1, 1, 0],
    });
    round_trip(rollout_request());
    round_trip(rollout_reply());
    round_trip(ModelInfo {
        header: header(),
        name: "box".into(),
        members: 3,
        input_dim: 10,
        output_dim: 6,
        hidden: vec![128; 4],
        activation: "relu".into(),
        dataset_hash: "abc".into(),
        metrics_json: "{}".into(),
    });
    round_trip(ControllerDiagnostics {
        header: header(),
        controller: "mppi".into(),
        chosen: Some(trajectory()),
        samples: vec![trajectory(), trajectory()],
        costs: vec![CostTermStats {
            name: "terminal".into(),
            weight: 10.0,
            mean: 1.0,
            min: 0.5,
            max: 2.0,
            chosen: 0.6,
        }],
        cycle_ms: 12.0,
        missed_deadlines: 1,
        min_cost: 0.5,
        effective_samples: 30.0,
        command: Some(VelocityCommand {
            header: header(),
            v: 0.3,
            omega: 0.0,
        }),
        rollout_source: "remote".into(),
        v_max: 0.3,
        sample_count: 512,
        horizon: 40,
        fallbacks: 2,
        phase_shifts: 3,
        state_age_ms: 7.5,
        cycle_start_ns: 1_766_000_000_000_000_000,
        goal: Some(Goal {
            header: header(),
            x: 3.0,
            y: 0.0,
            tolerance: 0.03,
        }),
    });
    round_trip(EpisodeEvent {
        header: header(),
        kind: EventKind::ContactLost as i32,
        episode: 1,
        reason: "separated".into(),
        detail: "x".into(),
        robot: pose(0.0),
        object: pose(1.0),
    });
    round_trip(ResetRequest {
        header: header(),
        seed: 7,
        has_start: true,
        robot: pose(0.0),
        object: pose(0.6),
    });
    round_trip(ResetReply {
        header: header(),
        episode: 1,
        state: Some(push_state()),
        error: String::new(),
    });
}

#[test]
fn garbage_does_not_decode() {
    let garbage = [0xff_u8, 0xff, 0xff, 0xff, 0x0f, 0x12, 0x99];
    assert!(matches!(
        decode_checked::<PushState>(&garbage),
        Err(WireError::Decode { .. })
    ));
    // A valid message of another type whose field numbers clash is caught by validation or decoding.
    let truncated = &push_state().encode_to_vec()[..20];
    assert!(decode_checked::<PushState>(truncated).is_err());
}

#[test]
fn invalid_content_is_rejected() {
    let mut s = push_state();
    if let Some(r) = s.robot.as_mut() {
        r.x = f64::NAN;
    }
    assert_eq!(s.validate(), Err(ValidationError::NonFinite("robot")));
    let mut s = push_state();
    s.header = None;
    assert_eq!(s.validate(), Err(ValidationError::Missing("header")));
    let mut s = push_state();
    s.object = None;
    assert_eq!(s.validate(), Err(ValidationError::Missing("object")));
    let c = VelocityCommand {
        header: header(),
        v: f64::INFINITY,
        omega: 0.0,
    };
    assert!(matches!(
        decode_checked::<VelocityCommand>(&c.encode_to_vec()),
        Err(WireError::Invalid { .. })
    ));
    let mut r = rollout_request();
    r.controls.pop();
    assert!(matches!(r.validate(), Err(ValidationError::Size(_))));
    let mut r = rollout_reply();
    r.object_var.truncate(5);
    assert!(matches!(r.validate(), Err(ValidationError::Size(_))));
    let mut g = float_grid();
    g.width = 4;
    assert!(matches!(g.validate(), Err(ValidationError::Size(_))));
    let mut robot_cov = robot();
    robot_cov.covariance = vec![0.0; 7];
    assert!(matches!(
        robot_cov.validate(),
        Err(ValidationError::Size(_))
    ));
    let e = EpisodeEvent {
        header: header(),
        kind: 999,
        ..Default::default()
    };
    assert!(e.validate().is_err());
    let scan = LaserScan {
        header: header(),
        sensor_pose: pose(0.0),
        angle_min: -1.0,
        angle_max: 1.0,
        angle_increment: 0.5,
        range_min: 0.1,
        range_max: 10.0,
        ranges: vec![1.0; 3],
    };
    assert!(matches!(scan.validate(), Err(ValidationError::Size(_))));
}

#[test]
fn descriptor_set_names_every_message() {
    let fds = file_descriptor_set().unwrap_or_else(|e| panic!("{e}"));
    let file = fds
        .file
        .iter()
        .find(|f| f.package() == "push.v1")
        .unwrap_or_else(|| panic!("no push.v1 file"));
    let names: Vec<String> = file
        .message_type
        .iter()
        .map(|m| format!("push.v1.{}", m.name()))
        .collect();
    for n in MESSAGE_NAMES {
        assert!(
            names.iter().any(|x| x == n),
            "{n} missing from the descriptor"
        );
    }
    assert_eq!(names.len(), MESSAGE_NAMES.len());
}
