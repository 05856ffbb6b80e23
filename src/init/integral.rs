//! Summed-area tables of a view's back-projected points (camera frame): count, first and
//! second moments over any pixel rectangle in constant time. Normals from depth and the
//! planar-cell test read windows of many sizes from them, which is what makes a fixed metric
//! window affordable at 640x480.

use glam::{DMat3, DVec3};

use crate::init::planes::plane_fit::Moments;
use crate::model::geometry::pixel_centre_at;
use crate::scene::Camera;

/// Camera-frame point of every pixel with depth (zero where there is none).
pub fn camera_points(camera: &Camera, depth: &[f32]) -> Vec<DVec3> {
    let w = camera.intrinsics.width as usize;
    depth
        .iter()
        .enumerate()
        .map(|(p, &z)| {
            if z > 0.0 {
                let pixel = pixel_centre_at(p, w);
                camera.ray_camera(pixel) * z as f64
            } else {
                DVec3::ZERO
            }
        })
        .collect()
}

/// A view's camera-frame points and their table, every pixel with depth counting.
pub fn view_table(camera: &Camera, depth: &[f32]) -> (Vec<DVec3>, PointIntegral) {
    let k = camera.intrinsics;
    let points = camera_points(camera, depth);
    let valid: Vec<bool> = depth.iter().map(|&z| z > 0.0).collect();
    let table = PointIntegral::new(&points, &valid, k.width as usize, k.height as usize);
    (points, table)
}

/// Ten running sums per table entry: count, x, y, z, xx, xy, xz, yy, yz, zz.
pub struct PointIntegral {
    stride: usize,
    width: usize,
    height: usize,
    sums: Vec<[f64; 10]>,
}

impl PointIntegral {
    /// `valid[p]` says whether pixel p's point counts.
    pub fn new(points: &[DVec3], valid: &[bool], width: usize, height: usize) -> Self {
        let stride = width + 1;
        let mut sums = vec![[0.0f64; 10]; stride * (height + 1)];
        for y in 0..height {
            let mut row = [0.0f64; 10];
            for x in 0..width {
                let p = y * width + x;
                if valid[p] {
                    let v = points[p];
                    let terms = [
                        1.0,
                        v.x,
                        v.y,
                        v.z,
                        v.x * v.x,
                        v.x * v.y,
                        v.x * v.z,
                        v.y * v.y,
                        v.y * v.z,
                        v.z * v.z,
                    ];
                    for (r, t) in row.iter_mut().zip(terms) {
                        *r += t;
                    }
                }
                let above = sums[y * stride + x + 1];
                let out = &mut sums[(y + 1) * stride + x + 1];
                for k in 0..10 {
                    out[k] = above[k] + row[k];
                }
            }
        }
        PointIntegral {
            stride,
            width,
            height,
            sums,
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Moments of the valid points in columns x0..x1 and rows y0..y1 (half-open, clamped to
    /// the image); the count is the weight.
    pub fn rect(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> Moments {
        let (x1, y1) = (x1.min(self.width), y1.min(self.height));
        if x0 >= x1 || y0 >= y1 {
            return Moments::default();
        }
        let at = |x: usize, y: usize| &self.sums[y * self.stride + x];
        let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
        let s: [f64; 10] = std::array::from_fn(|k| d[k] - b[k] - c[k] + a[k]);
        Moments {
            weight: s[0],
            sum: DVec3::new(s[1], s[2], s[3]),
            outer: DMat3::from_cols(
                DVec3::new(s[4], s[5], s[6]),
                DVec3::new(s[5], s[7], s[8]),
                DVec3::new(s[6], s[8], s[9]),
            ),
        }
    }

    /// The square window of half-size `r` around pixel (x, y).
    pub fn window(&self, x: usize, y: usize, r: usize) -> Moments {
        self.rect(
            x.saturating_sub(r),
            y.saturating_sub(r),
            x + r + 1,
            y + r + 1,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rectangle_sums_what_a_loop_sums() {
        let (w, h) = (7usize, 5usize);
        let points: Vec<DVec3> = (0..w * h)
            .map(|p| DVec3::new(p as f64 * 0.1, (p % 3) as f64, 1.0 + (p % 5) as f64 * 0.2))
            .collect();
        let valid: Vec<bool> = (0..w * h).map(|p| p % 4 != 1).collect();
        let table = PointIntegral::new(&points, &valid, w, h);
        let got = table.rect(2, 1, 6, 4);
        let mut want = Moments::default();
        for y in 1..4 {
            for x in 2..6 {
                if valid[y * w + x] {
                    want.add(points[y * w + x], 1.0);
                }
            }
        }
        assert_eq!(got.weight, want.weight);
        assert!((got.sum - want.sum).length() < 1e-12);
        let diff = (got.outer - want.outer)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(diff < 1e-12);
        assert_eq!(table.rect(5, 3, 5, 9).weight, 0.0);
    }
}
