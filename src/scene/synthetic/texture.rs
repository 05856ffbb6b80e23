//! Procedural materials for synthetic surfaces: albedo as a function of the point's plane
//! coordinates (metres), so a surface looks the same from every view (Lambertian), which is what
//! the Gaussians can represent. `plain` is deliberately textureless: photometric cues vanish
//! there and only the priors and topology constrain the plane.

use glam::{DVec2, DVec3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Plaster,
    Wood,
    Plain,
    Checker,
    Brick,
    Fabric,
    /// Black, IR-absorbing (leather, a television): the structured-light sensor sees little
    /// of it. Never drawn by `random`, so existing scenes keep their looks.
    Dark,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    pub pattern: Pattern,
    pub base: DVec3,
    pub seed: u64,
}

impl Material {
    /// Builds a named material (names are checked by the spec); `random` draws a pattern and a
    /// hue from the seed and salt so that every box looks different but reproducibly so.
    pub fn parse(name: &str, seed: u64, salt: u64) -> Material {
        let h = hash2(seed as i64, salt as i64, 0x51ed);
        let (pattern, base) = match name {
            "plaster" => (Pattern::Plaster, DVec3::new(0.86, 0.83, 0.77)),
            "wood" => (Pattern::Wood, DVec3::new(0.62, 0.43, 0.26)),
            "plain" => (Pattern::Plain, DVec3::new(0.80, 0.80, 0.82)),
            "checker" => (Pattern::Checker, DVec3::new(0.75, 0.72, 0.70)),
            "brick" => (Pattern::Brick, DVec3::new(0.66, 0.33, 0.25)),
            "fabric" => (Pattern::Fabric, DVec3::new(0.35, 0.45, 0.62)),
            "dark" => (Pattern::Dark, DVec3::new(0.06, 0.06, 0.07)),
            _ => {
                let patterns = [
                    Pattern::Checker,
                    Pattern::Fabric,
                    Pattern::Wood,
                    Pattern::Brick,
                    Pattern::Plaster,
                ];
                let pattern = patterns[(h * patterns.len() as f64) as usize % patterns.len()];
                let hue = hash2(seed as i64, salt as i64, 0xbeef);
                (pattern, hue_color(hue))
            }
        };
        Material {
            pattern,
            base,
            seed: seed ^ salt.wrapping_mul(0x9e37_79b9_7f4a_7c15),
        }
    }

    pub fn albedo(&self, q: DVec2) -> DVec3 {
        let s = self.seed as i64;
        let f = match self.pattern {
            Pattern::Plain => 1.0,
            Pattern::Plaster => {
                1.0 + 0.10 * (value_noise(q * 2.5, s) - 0.5)
                    + 0.06 * (value_noise(q * 14.0, s + 1) - 0.5)
            }
            Pattern::Wood => {
                let plank = (q.y / 0.18).floor();
                let grain =
                    (q.x * 9.0 + 4.0 * value_noise(DVec2::new(q.x * 0.8, q.y * 6.0), s)).sin();
                let seam = if (q.y / 0.18).fract().abs() < 0.06 {
                    0.7
                } else {
                    1.0
                };
                seam * (0.85 + 0.10 * grain + 0.12 * (hash2(plank as i64, s, 3) - 0.5))
            }
            Pattern::Checker => {
                let c = ((q.x / 0.2).floor() + (q.y / 0.2).floor()) as i64;
                if c.rem_euclid(2) == 0 {
                    1.1
                } else {
                    0.65
                }
            }
            Pattern::Brick => {
                let row = (q.y / 0.075).floor();
                let shift = if (row as i64).rem_euclid(2) == 0 {
                    0.0
                } else {
                    0.1
                };
                let mortar = (q.y / 0.075).fract() < 0.12 || ((q.x + shift) / 0.2).fract() < 0.06;
                if mortar {
                    1.35
                } else {
                    0.9 + 0.2 * hash2(row as i64, ((q.x + shift) / 0.2).floor() as i64, s)
                }
            }
            // A faint grain keeps some photometric texture on the otherwise black surface.
            Pattern::Dark => 1.0 + 0.4 * (value_noise(q * 12.0, s) - 0.5),
            Pattern::Fabric => {
                0.9 + 0.15 * (value_noise(q * 30.0, s) - 0.5)
                    + 0.1 * (q.x * 60.0).sin() * (q.y * 60.0).sin()
            }
        };
        (self.base * f).clamp(DVec3::ZERO, DVec3::ONE)
    }

    /// Rec. 709 luminance of the albedo: what decides whether the sensor's infrared pattern
    /// comes back (a stand-in, as the materials have no infrared reflectance of their own).
    pub fn luminance(albedo: DVec3) -> f64 {
        albedo.dot(DVec3::new(0.2126, 0.7152, 0.0722))
    }
}

fn hue_color(h: f64) -> DVec3 {
    let k = |n: f64| {
        let x = (n + h * 6.0) % 6.0;
        1.0 - x.min(4.0 - x).clamp(0.0, 1.0)
    };
    // A muted palette: saturated hues read as unrealistic and saturate after lighting.
    let rgb = DVec3::new(k(5.0), k(3.0), k(1.0));
    DVec3::splat(0.25) + 0.55 * rgb
}

/// A hash of integer coordinates to [0, 1): the lattice values of the value noise.
pub fn hash2(x: i64, y: i64, seed: i64) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (y as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f)
        ^ (seed as u64).wrapping_mul(0x1656_67b1_9e37_79f9);
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smoothly interpolated lattice noise in [0, 1].
pub fn value_noise(q: DVec2, seed: i64) -> f64 {
    let (x0, y0) = (q.x.floor(), q.y.floor());
    let (fx, fy) = (q.x - x0, q.y - y0);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let (xi, yi) = (x0 as i64, y0 as i64);
    let v00 = hash2(xi, yi, seed);
    let v10 = hash2(xi + 1, yi, seed);
    let v01 = hash2(xi, yi + 1, seed);
    let v11 = hash2(xi + 1, yi + 1, seed);
    let a = v00 + sx * (v10 - v00);
    let b = v01 + sx * (v11 - v01);
    a + sy * (b - a)
}
