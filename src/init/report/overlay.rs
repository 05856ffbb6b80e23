//! A picture of one view's initialization, for people: the photo dimmed, each region tinted by
//! its global plane (one colour per plane id in every view, so identity across views shows),
//! B_ij boundary pixels in white, fitted lines in red, the adjacency graph as yellow nodes at
//! region centroids joined by cyan edges, and 2D corners as green rings. Drawing only.

use glam::DVec2;
use image::{Rgb, RgbImage};

use crate::init::ViewInit;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const RED: Rgb<u8> = Rgb([255, 40, 40]);
const YELLOW: Rgb<u8> = Rgb([255, 230, 0]);
const CYAN: Rgb<u8> = Rgb([0, 220, 255]);
const GREEN: Rgb<u8> = Rgb([40, 255, 80]);

/// The overlay of `init` drawn over `photo` (same size as the view, else a grey canvas).
pub fn render(photo: &RgbImage, init: &ViewInit) -> RgbImage {
    let (w, h) = (init.width, init.height);
    let same_size = photo.width() == w && photo.height() == h;
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let base = if same_size {
            *photo.get_pixel(x, y)
        } else {
            Rgb([128, 128, 128])
        };
        let grey = (base.0.iter().map(|&c| c as u32).sum::<u32>() / 3) as u8;
        let label = init.labels.get((y * w + x) as usize).copied().unwrap_or(-1);
        match (label >= 0)
            .then(|| init.regions[label as usize].plane)
            .flatten()
        {
            Some(plane) => {
                let c = plane_colour(plane);
                Rgb([0, 1, 2].map(|i| ((grey as u32 + 2 * c[i] as u32) / 3) as u8))
            }
            None => Rgb([grey / 2; 3]),
        }
    });
    for o in &init.observations {
        for &[x, y] in &o.boundary {
            img.put_pixel(x, y, WHITE);
        }
    }
    for o in &init.observations {
        draw_line(
            &mut img,
            DVec2::from(o.endpoints[0]),
            DVec2::from(o.endpoints[1]),
            RED,
        );
    }
    for o in &init.observations {
        let [a, b] = o.regions.map(|r| DVec2::from(init.regions[r].centroid));
        draw_line(&mut img, a, b, CYAN);
    }
    for r in init.regions.iter().filter(|r| r.plane.is_some()) {
        let c = DVec2::from(r.centroid);
        for dy in -2..=2 {
            for dx in -2..=2 {
                put(&mut img, c.x as i64 + dx, c.y as i64 + dy, YELLOW);
            }
        }
    }
    for c in &init.corners {
        draw_ring(&mut img, DVec2::from(c.position), 4.0, GREEN);
    }
    img
}

/// A saturated colour per plane id, spread by the golden angle so neighbours differ.
pub fn plane_colour(plane: usize) -> [u8; 3] {
    let hue = (plane as f64 * 0.618_033_988_75).fract() * 6.0;
    let x = 1.0 - (hue % 2.0 - 1.0).abs();
    let (r, g, b) = match hue as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [r, g, b].map(|c: f64| (40.0 + 215.0 * c) as u8)
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// Continuous coordinates (centres at +0.5) to pixels, one dot per pixel step.
fn draw_line(img: &mut RgbImage, a: DVec2, b: DVec2, c: Rgb<u8>) {
    let steps = (b - a).abs().max_element().ceil().max(1.0) as usize;
    for i in 0..=steps {
        let p = a + (b - a) * (i as f64 / steps as f64);
        put(img, p.x.floor() as i64, p.y.floor() as i64, c);
    }
}

fn draw_ring(img: &mut RgbImage, centre: DVec2, radius: f64, c: Rgb<u8>) {
    let n = (radius * 8.0) as usize;
    for i in 0..n {
        let t = i as f64 / n as f64 * std::f64::consts::TAU;
        let p = centre + DVec2::new(t.cos(), t.sin()) * radius;
        put(img, p.x.floor() as i64, p.y.floor() as i64, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbouring_plane_ids_get_distinct_colours() {
        for p in 0..20 {
            let (a, b) = (plane_colour(p), plane_colour(p + 1));
            let diff: i32 = (0..3).map(|i| (a[i] as i32 - b[i] as i32).abs()).sum();
            assert!(
                diff > 60,
                "planes {p} and {} look alike: {a:?} {b:?}",
                p + 1
            );
        }
    }
}
