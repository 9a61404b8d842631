//! The non-holonomic robot: Eq 3.1 integrated with RK4, with velocity and acceleration limits.

use crate::types::{wrap_angle, wrap_angle_near, RobotState, UnicycleCommand};
use serde::{Deserialize, Serialize};

/// Velocity and acceleration limits of the base.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotLimits {
    /// Lowest forward speed, m/s (0: the pushing robot does not reverse).
    pub v_min: f64,
    /// Highest forward speed, m/s.
    pub v_max: f64,
    /// Highest |ω|, rad/s.
    pub omega_max: f64,
    /// Highest |a|, m/s².
    pub accel_max: f64,
    /// Highest |ξ| (angular acceleration), rad/s².
    pub alpha_max: f64,
}

impl Default for RobotLimits {
    /// The thesis's simulation bounds: v ∈ [0, 0.5] m/s, ω ∈ [-0.5, 0.5] rad/s.
    fn default() -> Self {
        RobotLimits {
            v_min: 0.0,
            v_max: 0.5,
            omega_max: 0.5,
            accel_max: 1.0,
            alpha_max: 2.0,
        }
    }
}

impl RobotLimits {
    /// The command clamped to the velocity bounds.
    pub fn clamp_command(&self, cmd: UnicycleCommand) -> UnicycleCommand {
        UnicycleCommand {
            v: cmd.v.clamp(self.v_min, self.v_max),
            omega: cmd.omega.clamp(-self.omega_max, self.omega_max),
        }
    }
}

/// Robot action u_r = [a, ξ]: linear and angular acceleration (Eq 3.1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotAction {
    /// Linear acceleration, m/s².
    pub a: f64,
    /// Angular acceleration, rad/s².
    pub xi: f64,
}

/// Time derivative of the robot state, Eq 3.1: ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, v̇ = a, ω̇ = ξ.
pub fn unicycle_derivative(s: &[f64; 5], u: RobotAction) -> [f64; 5] {
    let (sin, cos) = s[2].sin_cos();
    [s[3] * cos, s[3] * sin, s[4], u.a, u.xi]
}

/// One RK4 step of Eq 3.1 over `dt` with the action held constant.
pub fn rk4_step(state: &RobotState, u: RobotAction, dt: f64) -> RobotState {
    let s0 = [
        state.pose.x,
        state.pose.y,
        state.pose.theta,
        state.v,
        state.omega,
    ];
    let add = |s: &[f64; 5], k: &[f64; 5], h: f64| -> [f64; 5] {
        [
            s[0] + h * k[0],
            s[1] + h * k[1],
            s[2] + h * k[2],
            s[3] + h * k[3],
            s[4] + h * k[4],
        ]
    };
    let k1 = unicycle_derivative(&s0, u);
    let k2 = unicycle_derivative(&add(&s0, &k1, dt / 2.0), u);
    let k3 = unicycle_derivative(&add(&s0, &k2, dt / 2.0), u);
    let k4 = unicycle_derivative(&add(&s0, &k3, dt), u);
    let mut s = s0;
    for i in 0..5 {
        s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    let mut out = RobotState::default();
    out.pose.x = s[0];
    out.pose.y = s[1];
    out.pose.theta = wrap_angle(s[2]);
    out.v = s[3];
    out.omega = s[4];
    out
}

/// The action that brings the velocities to the (clamped) command within `dt`, as fast as the
/// acceleration limits allow: the base's velocity controller.
pub fn tracking_action(
    state: &RobotState,
    cmd: UnicycleCommand,
    limits: &RobotLimits,
    dt: f64,
) -> RobotAction {
    let target = limits.clamp_command(cmd);
    RobotAction {
        a: ((target.v - state.v) / dt).clamp(-limits.accel_max, limits.accel_max),
        xi: ((target.omega - state.omega) / dt).clamp(-limits.alpha_max, limits.alpha_max),
    }
}

/// Advances the robot by `dt` under a velocity command: tracking action, then RK4 of Eq 3.1.
/// The resulting velocities are snapped to the target when within rounding of it, so that a
/// constant command gives exactly constant velocities.
pub fn step_robot(
    state: &RobotState,
    cmd: UnicycleCommand,
    limits: &RobotLimits,
    dt: f64,
) -> RobotState {
    let target = limits.clamp_command(cmd);
    let u = tracking_action(state, cmd, limits, dt);
    if u.a == 0.0 && u.xi == 0.0 {
        // Velocities already at the command: Eq 3.1 with constant v, ω has the exact arc solution
        // (what RK4 approximates), at a fraction of the cost.
        let pose =
            crate::geometry::integrate_body_twist(&state.pose, state.v, 0.0, state.omega, dt);
        return RobotState {
            pose,
            v: state.v,
            omega: state.omega,
        };
    }
    let mut next = rk4_step(state, u, dt);
    if (next.v - target.v).abs() < 1e-12 {
        next.v = target.v;
    }
    if (next.omega - target.omega).abs() < 1e-12 {
        next.omega = target.omega;
    }
    next
}

/// sin δ and cos δ by their Taylor series to δ⁹ / δ¹⁰: exact to rounding for |δ| ≤ 0.05, a
/// fraction of `sin_cos`'s cost, and without a branch (so it vectorises).
#[inline(always)]
fn sin_cos_series(d: f64) -> (f64, f64) {
    let d2 = d * d;
    (
        d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0 * (1.0 - d2 / 72.0)))),
        1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0))),
    )
}

/// Simpson's rule over an interval of length `h` from the integrand at its start, middle and
/// end: exact for cubics; on a substep of Eq 3.1 (1/120 s, |ω| ≤ 4.8 rad/s) its error is below
/// 1e-15 m.
#[inline(always)]
fn simpson(h: f64, start: f64, mid: f64, end: f64) -> f64 {
    h / 6.0 * (start + 4.0 * mid + end)
}

/// Robots advanced together, [`LANES`] at a time.
const LANES: usize = 8;

/// Advances every robot `robots[i]` over one control period `dt` of `substeps` equal substeps
/// under its command `commands[i]`: what [`step_robot`] computes `substeps` times (the tracking
/// action, then Eq 3.1 over the substep), [`LANES`] robots at a time in vector lanes. Within a
/// substep the action is constant, so the heading is an exact quadratic in time and the position
/// is its integral by Simpson's rule (the heading's sine and cosine at the substep's middle and
/// end by rotation through small angles: one `sin_cos` a period instead of four a substep, and
/// two rotations a substep where RK4 needs three and a fourth for the heading). `step_robot`'s
/// RK4 and exact arc and this rule each stay within 1e-15 m of Eq 3.1's solution on a substep.
/// A robot whose heading turns by more than 0.04 rad in a substep goes through `step_robot`
/// itself. Each robot's result depends on its own state and command only (the last group is
/// padded), and agrees with the simulator's substeps to 1e-9 m (tested); the rollouts' robot
/// model.
pub fn step_robots_period(
    robots: &mut [RobotState],
    commands: &[UnicycleCommand],
    limits: &RobotLimits,
    dt: f64,
    substeps: usize,
) {
    let n = robots.len().min(commands.len());
    for start in (0..n).step_by(LANES) {
        let end = (start + LANES).min(n);
        let mut group = [robots[start]; LANES];
        let mut cmds = [commands[start]; LANES];
        group[..end - start].copy_from_slice(&robots[start..end]);
        cmds[..end - start].copy_from_slice(&commands[start..end]);
        let ok = step_lanes_dispatch(&mut group, &cmds, limits, dt, substeps);
        for l in 0..end - start {
            if ok[l] {
                robots[start + l] = group[l];
            } else {
                let n = substeps.max(1);
                for _ in 0..n {
                    robots[start + l] =
                        step_robot(&robots[start + l], cmds[l], limits, dt / n as f64);
                }
            }
        }
    }
}

/// [`step_lanes`] compiled for AVX-512 or AVX2 where the CPU has it (the same operations in the
/// same order, so the same bits on every instruction set).
#[allow(unsafe_code)]
fn step_lanes_dispatch(
    group: &mut [RobotState; LANES],
    cmds: &[UnicycleCommand; LANES],
    limits: &RobotLimits,
    dt: f64,
    substeps: usize,
) -> [bool; LANES] {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f")]
        fn step_lanes_avx512(
            group: &mut [RobotState; LANES],
            cmds: &[UnicycleCommand; LANES],
            limits: &RobotLimits,
            dt: f64,
            substeps: usize,
        ) -> [bool; LANES] {
            step_lanes(group, cmds, limits, dt, substeps)
        }
        #[target_feature(enable = "avx2")]
        fn step_lanes_avx2(
            group: &mut [RobotState; LANES],
            cmds: &[UnicycleCommand; LANES],
            limits: &RobotLimits,
            dt: f64,
            substeps: usize,
        ) -> [bool; LANES] {
            step_lanes(group, cmds, limits, dt, substeps)
        }
        if is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked on the line above).
            return unsafe { step_lanes_avx512(group, cmds, limits, dt, substeps) };
        }
        if is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            return unsafe { step_lanes_avx2(group, cmds, limits, dt, substeps) };
        }
    }
    step_lanes(group, cmds, limits, dt, substeps)
}

/// One period for [`LANES`] robots in lanes; false for a lane whose heading turns too fast for
/// the small-angle series (its result is not to be used).
#[inline(always)]
fn step_lanes(
    group: &mut [RobotState; LANES],
    cmds: &[UnicycleCommand; LANES],
    limits: &RobotLimits,
    dt: f64,
    substeps: usize,
) -> [bool; LANES] {
    let n = substeps.max(1);
    let h = dt / n as f64;
    let inv_h = 1.0 / h;
    let mut x = [0.0; LANES];
    let mut y = [0.0; LANES];
    let mut th = [0.0; LANES];
    let mut v = [0.0; LANES];
    let mut w = [0.0; LANES];
    let mut s = [0.0; LANES];
    let mut c = [0.0; LANES];
    let mut tv = [0.0; LANES];
    let mut tw = [0.0; LANES];
    let mut ok = [true; LANES];
    for l in 0..LANES {
        let t = limits.clamp_command(cmds[l]);
        // |ω| moves from the start towards the command: the largest turn per substep.
        ok[l] = h * group[l].omega.abs().max(t.omega.abs()) <= 0.04;
        (x[l], y[l], th[l]) = (group[l].pose.x, group[l].pose.y, group[l].pose.theta);
        (v[l], w[l]) = (group[l].v, group[l].omega);
        (s[l], c[l]) = th[l].sin_cos();
        (tv[l], tw[l]) = (t.v, t.omega);
    }
    for _ in 0..n {
        for l in 0..LANES {
            let a = ((tv[l] - v[l]) * inv_h).clamp(-limits.accel_max, limits.accel_max);
            let xi = ((tw[l] - w[l]) * inv_h).clamp(-limits.alpha_max, limits.alpha_max);
            // Eq 3.1 with the action held over the substep: v and ω are linear in time and the
            // heading is exactly θ + ω τ + ξ τ² / 2, so only ∫ v cos θ and ∫ v sin θ need a rule.
            let mid = h / 2.0 * w[l] + h * h / 8.0 * xi;
            let end = h * w[l] + h * h / 2.0 * xi;
            let rot = |d: f64| {
                let (sd, cd) = sin_cos_series(d);
                (s[l] * cd + c[l] * sd, c[l] * cd - s[l] * sd)
            };
            let (sm, cm) = rot(mid);
            let (se, ce) = rot(end);
            let (vm, ve) = (v[l] + h / 2.0 * a, v[l] + h * a);
            x[l] += simpson(h, v[l] * c[l], vm * cm, ve * ce);
            y[l] += simpson(h, v[l] * s[l], vm * sm, ve * se);
            let nw = w[l] + h * xi;
            v[l] = if (ve - tv[l]).abs() < 1e-12 {
                tv[l]
            } else {
                ve
            };
            w[l] = if (nw - tw[l]).abs() < 1e-12 {
                tw[l]
            } else {
                nw
            };
            (s[l], c[l]) = (se, ce);
            th[l] = wrap_angle_near(th[l] + end);
        }
    }
    for l in 0..LANES {
        group[l].pose.x = x[l];
        group[l].pose.y = y[l];
        group[l].pose.theta = th[l];
        group[l].v = v[l];
        group[l].omega = w[l];
    }
    ok
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Pose2;

    #[test]
    fn straight_line_at_constant_speed() {
        let mut s = RobotState {
            pose: Pose2::new(0.0, 0.0, 0.0),
            v: 0.3,
            omega: 0.0,
        };
        let lim = RobotLimits::default();
        for _ in 0..100 {
            s = step_robot(&s, UnicycleCommand::new(0.3, 0.0), &lim, 0.01);
        }
        assert!((s.pose.x - 0.3).abs() < 1e-12);
        assert_eq!(s.pose.y, 0.0);
    }

    #[test]
    fn rk4_follows_a_circle() {
        // v = 0.5, ω = 0.5: a circle of radius 1; after π/ω seconds the robot is at (0, 2).
        let mut s = RobotState {
            pose: Pose2::new(0.0, 0.0, 0.0),
            v: 0.5,
            omega: 0.5,
        };
        let n = 1000;
        let dt = std::f64::consts::PI / 0.5 / n as f64;
        for _ in 0..n {
            s = rk4_step(&s, RobotAction::default(), dt);
        }
        assert!(
            s.pose.x.abs() < 1e-9 && (s.pose.y - 2.0).abs() < 1e-9,
            "{s:?}"
        );
    }

    #[test]
    fn acceleration_is_limited() {
        let lim = RobotLimits::default();
        let s = step_robot(
            &RobotState::default(),
            UnicycleCommand::new(0.5, -0.5),
            &lim,
            0.1,
        );
        assert!((s.v - 0.1).abs() < 1e-12, "a_max 1 m/s² for 0.1 s");
        assert!((s.omega + 0.2).abs() < 1e-12, "α_max 2 rad/s² for 0.1 s");
        let clamped = lim.clamp_command(UnicycleCommand::new(-1.0, 9.0));
        assert_eq!(clamped, UnicycleCommand::new(0.0, 0.5));
    }

    #[test]
    fn a_period_at_once_is_the_simulators_substeps_to_1e_9_m() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let lim = RobotLimits::default();
        for episode in 0..200 {
            let mut a = RobotState {
                pose: Pose2::new(
                    0.0,
                    0.0,
                    rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                ),
                v: rng.random_range(0.0..0.5),
                omega: rng.random_range(-0.5..0.5),
            };
            let mut b = a;
            // Held commands and repeated ones (the exact arc), across the ±π seam.
            for step in 0..60 {
                let cmd = if step % 3 == 0 && episode % 2 == 0 {
                    UnicycleCommand::new(a.v, a.omega)
                } else {
                    UnicycleCommand::new(rng.random_range(-0.2..0.7), rng.random_range(-1.5..1.5))
                };
                for _ in 0..12 {
                    a = step_robot(&a, cmd, &lim, 0.1 / 12.0);
                }
                let mut one = [b];
                step_robots_period(&mut one, &[cmd], &lim, 0.1, 12);
                b = one[0];
                let d = (a.pose.x - b.pose.x).hypot(a.pose.y - b.pose.y);
                let dth = wrap_angle(a.pose.theta - b.pose.theta).abs();
                assert!(
                    d < 1e-9 && dth < 1e-9,
                    "episode {episode} step {step}: {d} m, {dth} rad"
                );
                assert!((a.v - b.v).abs() < 1e-12 && (a.omega - b.omega).abs() < 1e-12);
                assert!(
                    b.pose.theta > -std::f64::consts::PI && b.pose.theta <= std::f64::consts::PI
                );
            }
        }
    }

    #[test]
    fn robots_in_lanes_are_the_simulators_substeps_to_1e_9_m() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(11);
        let lim = RobotLimits::default();
        // 8 lanes twice and a remainder of 5; one robot that turns fast (one by one).
        let n = 21;
        let mut sim: Vec<RobotState> = (0..n)
            .map(|i| RobotState {
                pose: Pose2::new(0.0, 0.0, rng.random_range(-3.0..3.0)),
                v: rng.random_range(0.0..0.5),
                omega: if i == 3 {
                    6.0
                } else {
                    rng.random_range(-0.5..0.5)
                },
            })
            .collect();
        let mut lanes = sim.clone();
        for step in 0..50 {
            let cmds: Vec<UnicycleCommand> = (0..n)
                .map(|i| {
                    if step % 4 == 0 {
                        UnicycleCommand::new(sim[i].v, sim[i].omega)
                    } else {
                        UnicycleCommand::new(
                            rng.random_range(-0.2..0.7),
                            rng.random_range(-1.0..1.0),
                        )
                    }
                })
                .collect();
            for (r, c) in sim.iter_mut().zip(&cmds) {
                for _ in 0..12 {
                    *r = step_robot(r, *c, &lim, 0.1 / 12.0);
                }
            }
            step_robots_period(&mut lanes, &cmds, &lim, 0.1, 12);
            for (i, (a, b)) in sim.iter().zip(&lanes).enumerate() {
                let d = (a.pose.x - b.pose.x).hypot(a.pose.y - b.pose.y);
                let dth = wrap_angle(a.pose.theta - b.pose.theta).abs();
                assert!(
                    d < 1e-9 && dth < 1e-9,
                    "robot {i} step {step}: {d} m, {dth} rad"
                );
                assert!((a.v - b.v).abs() < 1e-12 && (a.omega - b.omega).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn small_angle_sine_and_cosine_are_exact_to_rounding() {
        for i in -100..=100 {
            let d = i as f64 * 0.0006;
            let (s, c) = sin_cos_series(d);
            assert!(
                (s - d.sin()).abs() < 1e-16 && (c - d.cos()).abs() < 1e-16,
                "{d}"
            );
        }
    }
}
