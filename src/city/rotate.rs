//! The yaw rotation Q_θ of a city into the reference-wind frame (DESIGN.md §2), and back.
//!
//! The reference grid keeps the city's cell size and covers the rotated city's bounding box;
//! the rotation is about the city's centre, which maps to the reference grid's centre. Heights
//! are resampled by nearest cell centre so walls stay sharp; cells that fall outside the
//! original city are open ground and flagged in `inside`. θ = 0 is the identity and exact
//! multiples of 90° are exact index permutations, so those paths involve no resampling at all.

use super::HeightMap;
use serde::{Deserialize, Serialize};

/// How the reference grid relates to the city frame: p_ref = Q_θ (p − c_city) + c_ref.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindFrame {
    /// Yaw of Q_θ, radians, counter-clockwise positive.
    pub theta: f64,
    /// Rotation centre in the city frame, metres.
    pub centre_city: [f64; 2],
    /// The same point in the reference frame, metres.
    pub centre_ref: [f64; 2],
}

impl WindFrame {
    pub fn identity(centre: [f64; 2]) -> Self {
        WindFrame {
            theta: 0.0,
            centre_city: centre,
            centre_ref: centre,
        }
    }

    /// City-frame point → reference-frame point.
    pub fn to_ref(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        let (x, y) = (p[0] - self.centre_city[0], p[1] - self.centre_city[1]);
        [
            c * x - s * y + self.centre_ref[0],
            s * x + c * y + self.centre_ref[1],
        ]
    }

    /// Reference-frame point → city-frame point (Q_θᵀ).
    pub fn to_city(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        let (x, y) = (p[0] - self.centre_ref[0], p[1] - self.centre_ref[1]);
        [
            c * x + s * y + self.centre_city[0],
            -s * x + c * y + self.centre_city[1],
        ]
    }

    /// Rotate a horizontal vector from the reference frame back to the city frame (Q_θᵀ).
    pub fn vector_to_city(&self, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
    }
}

/// A city expressed in the reference-wind frame.
#[derive(Debug, Clone)]
pub struct RotatedCity {
    pub heights: HeightMap,
    /// 1 where the reference cell lies inside the original city, `[ny][nx]`.
    pub inside: Vec<u8>,
    pub frame: WindFrame,
}

fn centre_of(h: &HeightMap) -> [f64; 2] {
    [
        h.origin[0] + 0.5 * h.nx as f64 * h.dx,
        h.origin[1] + 0.5 * h.ny as f64 * h.dy,
    ]
}

/// Rotate by `quarter_turns` × 90° counter-clockwise by index permutation (exact).
pub fn rotate_quarter(h: &HeightMap, quarter_turns: i32) -> HeightMap {
    let q = quarter_turns.rem_euclid(4);
    let (nx, ny) = (h.nx, h.ny);
    let (nx2, ny2, dx2, dy2) = if q % 2 == 0 {
        (nx, ny, h.dx, h.dy)
    } else {
        (ny, nx, h.dy, h.dx)
    };
    let mut out = HeightMap::new(nx2, ny2, dx2, dy2);
    // Keep the same centre so frames agree with the general path.
    let c = centre_of(h);
    out.origin = [c[0] - 0.5 * nx2 as f64 * dx2, c[1] - 0.5 * ny2 as f64 * dy2];
    for j2 in 0..ny2 {
        for i2 in 0..nx2 {
            let (j, i) = match q {
                0 => (j2, i2),
                1 => (ny - 1 - i2, j2),
                2 => (ny - 1 - j2, nx - 1 - i2),
                _ => (i2, nx - 1 - j2),
            };
            out.heights[j2 * nx2 + i2] = h.heights[j * nx + i];
        }
    }
    out
}

/// Rotate a city by Q_θ into the reference frame.
pub fn to_reference(h: &HeightMap, theta: f64, quarter_turns: Option<i32>) -> RotatedCity {
    let c = centre_of(h);
    if let Some(q) = quarter_turns {
        let heights = rotate_quarter(h, q);
        let frame = WindFrame {
            theta: q as f64 * std::f64::consts::FRAC_PI_2,
            centre_city: c,
            centre_ref: c,
        };
        let inside = vec![1u8; heights.nx * heights.ny];
        return RotatedCity {
            heights,
            inside,
            frame,
        };
    }
    let (s, co) = theta.sin_cos();
    let (w, hgt) = (h.nx as f64 * h.dx, h.ny as f64 * h.dy);
    let w2 = (w * co).abs() + (hgt * s).abs();
    let h2 = (w * s).abs() + (hgt * co).abs();
    let nx2 = ((w2 / h.dx) - 1e-9).ceil() as usize;
    let ny2 = ((h2 / h.dy) - 1e-9).ceil() as usize;
    let mut out = HeightMap::new(nx2, ny2, h.dx, h.dy);
    out.origin = [c[0] - 0.5 * nx2 as f64 * h.dx, c[1] - 0.5 * ny2 as f64 * h.dy];
    let frame = WindFrame {
        theta,
        centre_city: c,
        centre_ref: c,
    };
    let mut inside = vec![0u8; nx2 * ny2];
    for j2 in 0..ny2 {
        for i2 in 0..nx2 {
            let p_ref = [
                out.origin[0] + (i2 as f64 + 0.5) * h.dx,
                out.origin[1] + (j2 as f64 + 0.5) * h.dy,
            ];
            let p = frame.to_city(p_ref);
            let fi = ((p[0] - h.origin[0]) / h.dx).floor();
            let fj = ((p[1] - h.origin[1]) / h.dy).floor();
            if fi >= 0.0 && fj >= 0.0 && (fi as usize) < h.nx && (fj as usize) < h.ny {
                let n = j2 * nx2 + i2;
                out.heights[n] = h.at(fj as usize, fi as usize);
                inside[n] = 1;
            }
        }
    }
    RotatedCity {
        heights: out,
        inside,
        frame,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    fn sample() -> HeightMap {
        let mut h = HeightMap::new(5, 3, 4.0, 4.0);
        for (n, v) in h.heights.iter_mut().enumerate() {
            *v = n as f32;
        }
        h
    }

    #[test]
    fn four_quarter_turns_are_identity() {
        let h = sample();
        let mut r = h.clone();
        for _ in 0..4 {
            r = rotate_quarter(&r, 1);
        }
        assert_eq!(r.heights, h.heights);
        assert_eq!((r.nx, r.ny), (h.nx, h.ny));
    }

    #[test]
    fn quarter_turn_matches_general_rotation() {
        // The general resampler at exactly 90° must agree with the permutation.
        let h = sample();
        let exact = rotate_quarter(&h, 1);
        let general = to_reference(&h, std::f64::consts::FRAC_PI_2, None);
        assert_eq!((general.heights.nx, general.heights.ny), (exact.nx, exact.ny));
        assert_eq!(general.heights.heights, exact.heights);
    }

    #[test]
    fn frame_roundtrip() {
        let f = WindFrame {
            theta: 0.7,
            centre_city: [10.0, 20.0],
            centre_ref: [3.0, -4.0],
        };
        let p = [123.0, -45.0];
        let q = f.to_city(f.to_ref(p));
        assert_abs_diff_eq!(p[0], q[0], epsilon = 1e-9);
        assert_abs_diff_eq!(p[1], q[1], epsilon = 1e-9);
    }
}
