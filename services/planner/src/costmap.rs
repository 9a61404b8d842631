//! Step 2 of Sec 4.1.3: the costmap with an inflation layer, Nav2's formula over the Euclidean
//! distance map: 254 on an obstacle, 253 within the inscribed radius, ⌊252 · exp(−k (d − r_ins))⌋
//! up to the inflation radius, 0 beyond; 255 where no beam has looked.

use serde::{Deserialize, Serialize};

/// Nav2's cost values.
pub const LETHAL: u8 = 254;
/// Within the inscribed radius of an obstacle.
pub const INSCRIBED: u8 = 253;
/// No information.
pub const UNKNOWN: u8 = 255;

/// Inflation settings (Nav2's defaults, the inscribed radius of the Husky).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InflationConfig {
    /// Inscribed radius: half the robot's width, m (the Husky: 0.67 / 2).
    pub inscribed_radius: f64,
    /// Inflation radius, m (Nav2: 0.55).
    pub inflation_radius: f64,
    /// Cost scaling factor k, 1/m (Nav2: 10).
    pub cost_scaling_factor: f64,
}

impl Default for InflationConfig {
    fn default() -> Self {
        InflationConfig {
            inscribed_radius: 0.335,
            inflation_radius: 0.55,
            cost_scaling_factor: 10.0,
        }
    }
}

/// Nav2's inflation cost of a cell at distance `d` (m) from the nearest obstacle.
pub fn inflation_cost(d: f64, cfg: &InflationConfig) -> u8 {
    if d <= 0.0 {
        LETHAL
    } else if d <= cfg.inscribed_radius {
        INSCRIBED
    } else if d <= cfg.inflation_radius {
        (252.0 * (-cfg.cost_scaling_factor * (d - cfg.inscribed_radius)).exp())
            .floor()
            .clamp(0.0, 252.0) as u8
    } else {
        0
    }
}

/// The costmap of a distance map (`distance(i)` in m, 0 on obstacles) and the known flags.
pub fn costmap(
    n: usize,
    distance: impl Fn(usize) -> f64,
    known: impl Fn(usize) -> bool,
    cfg: &InflationConfig,
) -> Vec<u8> {
    (0..n)
        .map(|i| {
            let c = inflation_cost(distance(i), cfg);
            if c == 0 && !known(i) {
                UNKNOWN
            } else {
                c
            }
        })
        .collect()
}
