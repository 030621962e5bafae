//! Background wind and the yaw rotation into the reference-wind frame (DESIGN.md §2).
//! DIR is meteorological: the direction the wind comes FROM, degrees clockwise from north.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Reference inflow the model is trained for: 4 m/s from 270° (blowing toward +x).
pub const U_REF: f64 = 4.0;
pub const DIR_REF: f64 = 270.0;
/// Reference height of the inflow speed, metres.
pub const Z_REF: f64 = 10.0;
/// Power-law exponent of the inflow profile U(z) = U (z/z_ref)^α.
pub const PROFILE_ALPHA: f64 = 0.15;
/// Fastest background wind accepted (m/s at 10 m): above the strongest gust on record
/// (113 m/s, Barrow Island 1996), so a larger value is a unit mix-up or a typo.
pub const MAX_SPEED: f64 = 100.0;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wind {
    /// Inflow speed at z_ref = 10 m, m/s.
    pub speed: f64,
    /// Direction the wind comes from, degrees clockwise from north, in [0, 360).
    pub dir_deg: f64,
}

impl Wind {
    /// Parse `SPEED,DIR` as given to `--wind`.
    pub fn parse(flag: &str, text: &str) -> Result<Self> {
        let fix =
            "give the wind as SPEED,DIR, e.g. --wind 4,270 (4 m/s at 10 m, coming from the west)";
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 2 {
            return Err(Error::bad_arg(
                flag,
                format!("'{text}' is not two comma-separated numbers"),
                fix,
            ));
        }
        let num = |s: &str, what: &str| -> Result<f64> {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    Error::bad_arg(flag, format!("{what} '{s}' is not a finite number"), fix)
                })
        };
        let speed = num(parts[0], "speed")?;
        let dir = num(parts[1], "direction")?;
        if speed < 0.0 {
            return Err(Error::bad_arg(
                flag,
                format!("speed {speed} m/s is negative"),
                "give a speed ≥ 0; to reverse the wind add 180 to DIR instead",
            ));
        }
        if speed > MAX_SPEED {
            return Err(Error::bad_arg(
                flag,
                format!(
                    "speed {} m/s is above {MAX_SPEED} m/s, faster than any wind on record",
                    crate::error::show_number(speed)
                ),
                "give the speed at 10 m in m/s (1 knot = 0.514 m/s, 1 km/h = 0.278 m/s)",
            ));
        }
        if dir.abs() > 360.0 {
            return Err(Error::bad_arg(
                flag,
                format!(
                    "direction {}° is not within −360…360°",
                    crate::error::show_number(dir)
                ),
                "give the direction the wind comes from in degrees clockwise from north, e.g. 270 for a westerly",
            ));
        }
        Ok(Wind {
            speed,
            dir_deg: dir.rem_euclid(360.0),
        })
    }

    /// Unit vector the wind blows toward: d = (−sin DIR, −cos DIR, 0).
    pub fn toward(&self) -> [f64; 3] {
        let r = self.dir_deg.to_radians();
        [-r.sin(), -r.cos(), 0.0]
    }

    /// Yaw angle θ (radians, counter-clockwise positive) of the rotation Q_θ with Q_θ d = e1.
    /// DIR 270 gives exactly 0.
    pub fn yaw_to_reference(&self) -> f64 {
        // d makes the angle φ = 270° − DIR (counter-clockwise from +x); Q_θ rotates by −φ.
        let phi = (DIR_REF - self.dir_deg).rem_euclid(360.0);
        let theta = -phi;
        // Wrap into (−180°, 180°] so small turns stay small.
        let t = if theta <= -180.0 {
            theta + 360.0
        } else {
            theta
        };
        t.to_radians()
    }

    /// The rotation in whole quarter turns, when θ is an exact multiple of 90°.
    /// Such rotations are done by index permutation, without resampling.
    pub fn quarter_turns(&self) -> Option<i32> {
        let phi = (DIR_REF - self.dir_deg).rem_euclid(360.0);
        let q = phi / 90.0;
        if (q - q.round()).abs() < 1e-12 {
            Some((-(q.round() as i32)).rem_euclid(4))
        } else {
            None
        }
    }

    /// Inflow speed at height z (m) from the power-law profile, m/s.
    pub fn profile_speed(&self, z: f64) -> f64 {
        if z <= 0.0 {
            0.0
        } else {
            self.speed * (z / Z_REF).powf(PROFILE_ALPHA)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn westerly_blows_east() {
        let w = Wind::parse("--wind", "4,270").unwrap();
        let d = w.toward();
        assert_abs_diff_eq!(d[0], 1.0, epsilon = 1e-12);
        assert_abs_diff_eq!(d[1], 0.0, epsilon = 1e-12);
        assert_eq!(w.yaw_to_reference(), 0.0);
        assert_eq!(w.quarter_turns(), Some(0));
    }

    #[test]
    fn yaw_maps_toward_onto_e1() {
        for dir in [0.0, 17.0, 90.0, 135.0, 180.0, 269.0, 300.0, 359.5] {
            let w = Wind {
                speed: 3.0,
                dir_deg: dir,
            };
            let d = w.toward();
            let t = w.yaw_to_reference();
            let (s, c) = t.sin_cos();
            let rx = c * d[0] - s * d[1];
            let ry = s * d[0] + c * d[1];
            assert_abs_diff_eq!(rx, 1.0, epsilon = 1e-12);
            assert_abs_diff_eq!(ry, 0.0, epsilon = 1e-12);
        }
    }

    #[test]
    fn quarter_turns_for_cardinal_directions() {
        // Wind from the south blows north (+y); rotating −90° brings it to +x: 3 CCW quarter turns.
        assert_eq!(
            Wind {
                speed: 1.0,
                dir_deg: 180.0
            }
            .quarter_turns(),
            Some(3)
        );
        assert_eq!(
            Wind {
                speed: 1.0,
                dir_deg: 0.0
            }
            .quarter_turns(),
            Some(1)
        );
        assert_eq!(
            Wind {
                speed: 1.0,
                dir_deg: 90.0
            }
            .quarter_turns(),
            Some(2)
        );
        assert_eq!(
            Wind {
                speed: 1.0,
                dir_deg: 100.0
            }
            .quarter_turns(),
            None
        );
    }

    #[test]
    fn bad_wind_is_an_error() {
        for bad in [
            "4",
            "4,x",
            "nan,270",
            "-1,270",
            "4,270,3",
            "",
            "1e300,270",
            "101,270",
            "4,1e300",
            "4,-361",
        ] {
            let e = Wind::parse("--wind", bad).unwrap_err().to_string();
            assert!(e.contains("--wind"), "{e}");
        }
        // The edges of the ranges are accepted; −90 is 270.
        assert_eq!(Wind::parse("--wind", "100,-90").unwrap().dir_deg, 270.0);
        assert_eq!(Wind::parse("--wind", "0,360").unwrap().dir_deg, 0.0);
    }
}
