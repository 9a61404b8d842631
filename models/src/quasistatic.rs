//! The analytical quasi-static pushing model: an ellipsoidal limit surface for the object on the
//! floor and a point contact with Coulomb friction (the motion cone of Lynch, Maekawa and Tanie,
//! 1992). Everything here is in the object's frame with the origin at the centre of friction.

use nalgebra::Vector2;

/// Object twist about the centre of friction, object axes: (vx, vy, ω).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObjectTwist {
    /// Velocity of the centre of friction along the object's x axis, m/s.
    pub vx: f64,
    /// Velocity of the centre of friction along the object's y axis, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
}

impl ObjectTwist {
    /// Zero twist: the object at rest.
    pub const ZERO: ObjectTwist = ObjectTwist {
        vx: 0.0,
        vy: 0.0,
        omega: 0.0,
    };

    fn scaled(self, s: f64) -> ObjectTwist {
        ObjectTwist {
            vx: self.vx * s,
            vy: self.vy * s,
            omega: self.omega * s,
        }
    }

    /// Velocity of the object's material point at `r` (relative to the centre of friction).
    pub fn point_velocity(&self, r: Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.vx - self.omega * r.y, self.vy + self.omega * r.x)
    }
}

/// How the contact behaves this instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactMode {
    /// Pusher velocity inside the motion cone: no slip at the contact.
    Sticking,
    /// Slipping along the edge of the friction cone that turns the pusher counter-clockwise
    /// relative to the normal.
    SlidingLeft,
    /// Slipping along the other edge.
    SlidingRight,
    /// The pusher moves away from (or along) the surface: no force, the object rests.
    Separating,
}

impl ContactMode {
    /// Name used on the wire (`ContactInfo.mode`).
    pub fn as_str(self) -> &'static str {
        match self {
            ContactMode::Sticking => "sticking",
            ContactMode::SlidingLeft | ContactMode::SlidingRight => "sliding",
            ContactMode::Separating => "separating",
        }
    }
}

/// Limit-surface constant c = m_max / f_max of the ellipsoidal approximation.
///
/// With uniform pressure over the footprint, f_max = μ m g and m_max = μ m g · mean|r|, so
/// c = mean|r| over the footprint about the centre of friction; the floor friction cancels.
pub fn limit_surface_c(half_x: f64, half_y: f64, centre_of_friction: Vector2<f64>) -> f64 {
    mean_distance_over_rect(half_x, half_y, centre_of_friction)
}

/// Mean distance from `p` over a rectangle [-hx, hx] × [-hy, hy], by the midpoint rule on a
/// 200 × 200 grid (error well below 1e-5 m for the thesis box). No closed form is needed here:
/// it is computed once per episode.
pub fn mean_distance_over_rect(half_x: f64, half_y: f64, p: Vector2<f64>) -> f64 {
    const N: usize = 200;
    let (dx, dy) = (2.0 * half_x / N as f64, 2.0 * half_y / N as f64);
    let mut sum = 0.0;
    for i in 0..N {
        let x = -half_x + (i as f64 + 0.5) * dx - p.x;
        for j in 0..N {
            let y = -half_y + (j as f64 + 0.5) * dy - p.y;
            sum += (x * x + y * y).sqrt();
        }
    }
    sum / (N * N) as f64
}

/// Twist produced by a force `f` applied at `r` under the ellipsoidal limit surface:
/// V ∝ ∇H(f, m) ∝ (f_x, f_y, m / c²), with m = r × f. The scale is arbitrary (quasi-static).
pub fn twist_for_force(r: Vector2<f64>, f: Vector2<f64>, c: f64) -> ObjectTwist {
    let m = r.x * f.y - r.y * f.x;
    ObjectTwist {
        vx: f.x,
        vy: f.y,
        omega: m / (c * c),
    }
}

/// Sticking contact at r = (x_c, y_c) with pusher velocity v_p (Lynch et al. 1992):
/// v_x = ((c² + x_c²) v_px + x_c y_c v_py) / d, v_y = (x_c y_c v_px + (c² + y_c²) v_py) / d,
/// ω = (x_c v_y − y_c v_x) / c², with d = c² + x_c² + y_c².
pub fn sticking_twist(r: Vector2<f64>, v_p: Vector2<f64>, c: f64) -> ObjectTwist {
    let c2 = c * c;
    let d = c2 + r.x * r.x + r.y * r.y;
    let vx = ((c2 + r.x * r.x) * v_p.x + r.x * r.y * v_p.y) / d;
    let vy = (r.x * r.y * v_p.x + (c2 + r.y * r.y) * v_p.y) / d;
    ObjectTwist {
        vx,
        vy,
        omega: (r.x * vy - r.y * vx) / c2,
    }
}

/// The object's twist when a point pusher touching it at `r` with inward unit normal `n` moves
/// with velocity `v_p`, friction coefficient `mu` at the contact.
///
/// Inside the motion cone the contact sticks ([`sticking_twist`]); outside, the object moves with
/// the twist of the violated friction-cone edge, scaled so that the normal velocity of the contact
/// point matches the pusher's; a non-positive normal velocity separates.
pub fn pushed_object_twist(
    r: Vector2<f64>,
    n: Vector2<f64>,
    mu: f64,
    v_p: Vector2<f64>,
    c: f64,
) -> (ObjectTwist, ContactMode) {
    let v_n = v_p.dot(&n);
    if v_n <= 0.0 {
        return (ObjectTwist::ZERO, ContactMode::Separating);
    }
    let t = Vector2::new(-n.y, n.x);
    let edge_left = twist_for_force(r, n + mu * t, c);
    let edge_right = twist_for_force(r, n - mu * t, c);
    let angle_from_normal = |v: Vector2<f64>| (n.x * v.y - n.y * v.x).atan2(v.dot(&n));
    let a_left = angle_from_normal(edge_left.point_velocity(r));
    let a_right = angle_from_normal(edge_right.point_velocity(r));
    let a_p = angle_from_normal(v_p);
    let (lo, hi) = (a_left.min(a_right), a_left.max(a_right));
    if (lo..=hi).contains(&a_p) {
        return (sticking_twist(r, v_p, c), ContactMode::Sticking);
    }
    // Outside the cone: slide along the nearer edge (the one on the side of v_p).
    let (edge, mode) = if a_p > hi {
        if a_left >= a_right {
            (edge_left, ContactMode::SlidingLeft)
        } else {
            (edge_right, ContactMode::SlidingRight)
        }
    } else if a_left <= a_right {
        (edge_left, ContactMode::SlidingLeft)
    } else {
        (edge_right, ContactMode::SlidingRight)
    };
    let edge_n = edge.point_velocity(r).dot(&n);
    if edge_n <= 1e-15 {
        return (ObjectTwist::ZERO, ContactMode::Separating);
    }
    (edge.scaled(v_n / edge_n), mode)
}

/// An ellipsoidal limit surface with its own resistance on each axis of the object frame:
/// H(f) = (f_x / f_x,max)² + (f_y / f_y,max)² + (m / m_max)², so a wrench w moves the object
/// with V ∝ ∇H = (f_x / f_x,max², f_y / f_y,max², m / m_max²). Only the ratios matter
/// (quasi-static), so it is stored as weights of ∇H relative to one reference force.
///
/// The box's limit surface is the isotropic one, (1, 1, 1/c²) ([`LimitSurface::isotropic`]).
/// A cylinder lying on its side rolls along its x axis at the cost of rolling resistance only,
/// while sliding along its axis and yawing cost floor friction ([`LimitSurface::rolling`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitSurface {
    /// f_ref² / f_x,max².
    pub wx: f64,
    /// f_ref² / f_y,max² (1 when y is the reference axis).
    pub wy: f64,
    /// f_ref² / m_max², 1/m².
    pub wm: f64,
}

impl LimitSurface {
    /// The box's: f_x,max = f_y,max = μ m g, m_max = c f_max.
    pub fn isotropic(c: f64) -> Self {
        LimitSurface {
            wx: 1.0,
            wy: 1.0,
            wm: 1.0 / (c * c),
        }
    }

    /// A cylinder on its side, axis along the object's y: rolling along x resists with the
    /// rolling-resistance coefficient `mu_roll`, sliding along the axis with the floor friction
    /// `mu_floor`, and yaw with m_max = μ m g · c, c the mean distance over its line contact.
    pub fn rolling(mu_roll: f64, mu_floor: f64, c: f64) -> Self {
        let ratio = mu_floor / mu_roll;
        LimitSurface {
            wx: ratio * ratio,
            wy: 1.0,
            wm: 1.0 / (c * c),
        }
    }

    /// The same surface with the object's x and y axes exchanged: a cylinder whose axis lies
    /// along x rolls along y.
    pub fn with_axes_swapped(self) -> Self {
        LimitSurface {
            wx: self.wy,
            wy: self.wx,
            wm: self.wm,
        }
    }

    /// The twist (up to scale) of a force `f` applied at `r`: V ∝ ∇H.
    pub fn twist_for_force(&self, r: Vector2<f64>, f: Vector2<f64>) -> ObjectTwist {
        let m = r.x * f.y - r.y * f.x;
        ObjectTwist {
            vx: self.wx * f.x,
            vy: self.wy * f.y,
            omega: self.wm * m,
        }
    }

    /// The force at `r` (up to scale) whose twist moves the contact point with `v_p`: the
    /// solution of J H Jᵀ f = v_p, J the contact point's velocity map. For the isotropic surface
    /// this is Lynch et al.'s sticking contact ([`sticking_twist`]).
    pub fn sticking_force(&self, r: Vector2<f64>, v_p: Vector2<f64>) -> Vector2<f64> {
        // J = [[1, 0, -r_y], [0, 1, r_x]]; A = J diag(wx, wy, wm) Jᵀ (symmetric 2 × 2).
        let a11 = self.wx + self.wm * r.y * r.y;
        let a12 = -self.wm * r.x * r.y;
        let a22 = self.wy + self.wm * r.x * r.x;
        let det = a11 * a22 - a12 * a12;
        Vector2::new(
            (a22 * v_p.x - a12 * v_p.y) / det,
            (a11 * v_p.y - a12 * v_p.x) / det,
        )
    }
}

/// [`pushed_object_twist`] on any ellipsoidal limit surface: inside the friction cone at the
/// contact the contact point sticks to the pusher; outside it the force lies on the violated
/// cone edge, scaled so the contact point's normal velocity matches the pusher's; a pusher that
/// does not move into the surface separates.
pub fn pushed_twist_on(
    ls: &LimitSurface,
    r: Vector2<f64>,
    n: Vector2<f64>,
    mu: f64,
    v_p: Vector2<f64>,
) -> (ObjectTwist, ContactMode) {
    let v_n = v_p.dot(&n);
    if v_n <= 0.0 {
        return (ObjectTwist::ZERO, ContactMode::Separating);
    }
    let t = Vector2::new(-n.y, n.x);
    let f = ls.sticking_force(r, v_p);
    let (f_n, f_t) = (f.dot(&n), f.dot(&t));
    if f_n > 0.0 && f_t.abs() <= mu * f_n {
        return (ls.twist_for_force(r, f), ContactMode::Sticking);
    }
    // Outside the cone: the edge on the side the sticking force leans to.
    let (edge, mode) = if f_t > 0.0 {
        (n + mu * t, ContactMode::SlidingLeft)
    } else {
        (n - mu * t, ContactMode::SlidingRight)
    };
    let tw = ls.twist_for_force(r, edge);
    let edge_n = tw.point_velocity(r).dot(&n);
    if edge_n <= 1e-15 {
        return (ObjectTwist::ZERO, ContactMode::Separating);
    }
    (tw.scaled(v_n / edge_n), mode)
}

/// Mean distance from `p` over a line segment along y, [-half_length, half_length] at x = 0
/// (the line a cylinder on its side touches the floor with), by the midpoint rule.
pub fn mean_distance_over_line(half_length: f64, p: Vector2<f64>) -> f64 {
    const N: usize = 2000;
    let dy = 2.0 * half_length / N as f64;
    (0..N)
        .map(|j| {
            let y = -half_length + (j as f64 + 0.5) * dy - p.y;
            (p.x * p.x + y * y).sqrt()
        })
        .sum::<f64>()
        / N as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    const C: f64 = 0.155;

    #[test]
    fn thesis_box_limit_surface() {
        // DESIGN.md reference: c ≈ 0.155 m for the 0.48 × 0.32 footprint.
        let c = limit_surface_c(0.16, 0.24, Vector2::zeros());
        assert!((c - 0.155).abs() < 0.002, "c = {c}");
    }

    #[test]
    fn sticking_contact_point_moves_with_the_pusher() {
        let r = Vector2::new(-0.16, 0.07);
        let v_p = Vector2::new(0.3, 0.02);
        let tw = sticking_twist(r, v_p, C);
        assert!((tw.point_velocity(r) - v_p).norm() < 1e-12);
    }

    #[test]
    fn centred_push_translates() {
        let (tw, mode) = pushed_object_twist(
            Vector2::new(-0.16, 0.0),
            Vector2::x(),
            0.4,
            Vector2::new(0.3, 0.0),
            C,
        );
        assert_eq!(mode, ContactMode::Sticking);
        assert_eq!(
            tw,
            ObjectTwist {
                vx: 0.3,
                vy: 0.0,
                omega: 0.0
            }
        );
    }

    #[test]
    fn sliding_keeps_the_normal_velocity() {
        // Pushing steeply sideways on the back face slides.
        let r = Vector2::new(-0.16, 0.0);
        let v_p = Vector2::new(0.1, 0.3);
        let (tw, mode) = pushed_object_twist(r, Vector2::x(), 0.4, v_p, C);
        assert_ne!(mode, ContactMode::Sticking);
        assert!((tw.point_velocity(r).x - 0.1).abs() < 1e-12);
    }

    #[test]
    fn pulling_separates() {
        let (tw, mode) = pushed_object_twist(
            Vector2::new(-0.16, 0.1),
            Vector2::x(),
            0.4,
            Vector2::new(-0.1, 0.0),
            C,
        );
        assert_eq!((tw, mode), (ObjectTwist::ZERO, ContactMode::Separating));
    }

    #[test]
    fn the_isotropic_surface_is_lynchs_motion_cone() {
        let ls = LimitSurface::isotropic(C);
        let n = Vector2::x();
        for (r, v_p) in [
            (Vector2::new(-0.16, 0.07), Vector2::new(0.3, 0.02)),
            (Vector2::new(-0.16, 0.0), Vector2::new(0.1, 0.3)),
            (Vector2::new(-0.16, -0.2), Vector2::new(0.25, -0.1)),
            (Vector2::new(-0.16, 0.23), Vector2::new(0.2, 0.15)),
            (Vector2::new(-0.16, 0.1), Vector2::new(-0.1, 0.0)),
        ] {
            let (a, ma) = pushed_object_twist(r, n, 0.4, v_p, C);
            let (b, mb) = pushed_twist_on(&ls, r, n, 0.4, v_p);
            assert_eq!(ma, mb, "{r:?} {v_p:?}");
            for (x, y) in [(a.vx, b.vx), (a.vy, b.vy), (a.omega, b.omega)] {
                assert!((x - y).abs() < 1e-12, "{r:?} {v_p:?}: {a:?} against {b:?}");
            }
        }
    }

    #[test]
    fn a_rolling_surface_rolls_straight_and_lets_the_pusher_slide() {
        // A cylinder, rolling 15 times easier than sliding: a pusher moving a little sideways
        // slides along it and the cylinder rolls along its own x axis.
        let c = mean_distance_over_line(0.225, Vector2::zeros());
        assert!((c - 0.225 / 2.0).abs() < 1e-6, "c = {c}");
        let ls = LimitSurface::rolling(0.02, 0.3, c);
        let r = Vector2::new(-0.15, 0.0);
        let (tw, mode) = pushed_twist_on(&ls, r, Vector2::x(), 0.4, Vector2::new(0.3, 0.1));
        assert_ne!(mode, ContactMode::Sticking);
        assert!((tw.vx - 0.3).abs() < 1e-3 && tw.vy.abs() < 0.01, "{tw:?}");
        // Off centre it yaws, but far less than the box does for the same push.
        let r = Vector2::new(-0.15, 0.1);
        let (cyl, _) = pushed_twist_on(&ls, r, Vector2::x(), 0.4, Vector2::new(0.3, 0.0));
        let (boxed, _) = pushed_object_twist(r, Vector2::x(), 0.4, Vector2::new(0.3, 0.0), C);
        assert!(cyl.omega < 0.0 && boxed.omega < 0.0);
        assert!(
            cyl.omega.abs() < boxed.omega.abs() / 5.0,
            "{cyl:?} {boxed:?}"
        );
    }

    #[test]
    fn a_cylinder_pushed_at_its_end_slides_on_and_rolls_sideways_with_the_pusher() {
        // Axis along x: the push along it slides it (floor friction, as a box), and the pusher's
        // sideways drift, which a box would resist as much, rolls it along with the contact.
        let c = mean_distance_over_line(0.225, Vector2::zeros());
        let ls = LimitSurface::rolling(0.02, 0.3, c).with_axes_swapped();
        let r = Vector2::new(-0.225, 0.0);
        let (tw, mode) = pushed_twist_on(&ls, r, Vector2::x(), 0.4, Vector2::new(0.3, 0.1));
        assert_ne!(mode, ContactMode::Separating);
        let v = tw.point_velocity(r);
        assert!(
            (v.x - 0.3).abs() < 1e-9 && (v.y - 0.1).abs() < 1e-9,
            "{tw:?}"
        );
        assert!(
            tw.vy > 0.095 && tw.omega.abs() < 0.01,
            "it rolls, barely turning: {tw:?}"
        );
        // The same drift against a box slides the pusher along its face instead.
        let (boxed, _) = pushed_object_twist(r, Vector2::x(), 0.4, Vector2::new(0.3, 0.1), C);
        assert!(boxed.vy.abs() < tw.vy.abs(), "{boxed:?}");
    }
}
