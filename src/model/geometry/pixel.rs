//! The pixel convention, written once: pixel (x, y) covers [x, x+1) x [y, y+1) in image
//! coordinates (x right, y down) and is sampled at its centre (x + 0.5, y + 0.5), as OpenCV,
//! COLMAP and the rasterizer's shaders do. Images are stored row-major, index = y * width + x.

use glam::DVec2;

/// The centre of pixel (x, y).
pub fn pixel_centre(x: usize, y: usize) -> DVec2 {
    DVec2::new(x as f64 + 0.5, y as f64 + 0.5)
}

/// The centre of the pixel at row-major `index` in an image `width` pixels wide.
pub fn pixel_centre_at(index: usize, width: usize) -> DVec2 {
    pixel_centre(index % width, index / width)
}

/// The centre of a pixel stored as [x, y] (boundary pixels B_ij, corners).
pub fn pixel_centre_of(p: [u32; 2]) -> DVec2 {
    pixel_centre(p[0] as usize, p[1] as usize)
}

/// The centre of pixel (x, y) in f32, for the CPU rasterizer's pixel loops (the same
/// convention as `pixel_centre` in `shaders/common.wgsl`).
#[inline(always)]
pub fn pixel_centre_f32(x: u32, y: u32) -> glam::Vec2 {
    glam::Vec2::new(x as f32 + 0.5, y as f32 + 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_forms_name_the_same_centre() {
        assert_eq!(pixel_centre(3, 2), DVec2::new(3.5, 2.5));
        assert_eq!(pixel_centre_at(2 * 10 + 3, 10), pixel_centre(3, 2));
        assert_eq!(pixel_centre_of([3, 2]), pixel_centre(3, 2));
        assert_eq!(pixel_centre_f32(3, 2).as_dvec2(), pixel_centre(3, 2));
    }
}
