//! Poses as real trackers store them: rotations printed with a few digits, quaternions not quite
//! unit, matrices as whitespace-separated text. This module owns turning them into exact
//! `Camera`s (nearest rotation within a tolerance, refusal beyond it), the tally of how many
//! frames were corrected, and the parser for the small text matrices of the RGB-D layouts
//! (3DMatch / 7-Scenes, ScanNet). It does not know about file layouts or images.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::Path;

use glam::{DMat3, DMat4, DQuat};

use super::{invalid, Camera, Intrinsics, SceneError};
use crate::io::{self, IoError};

/// Largest |R R^T - I| (max abs entry) accepted as rounding. Trackers print six significant
/// digits (about 1e-6) and TUM four decimals (about 1e-4); 1e-2 is a rotation off by about half
/// a degree of shear, past which the matrix is a different transform, not a rounded rotation.
pub const ROTATION_TOLERANCE: f64 = 1e-2;

/// Deviations below this are f64 round-off of our own conversions (inverses, axis flips) and
/// not worth telling the user about; above it the file itself held a rounded rotation.
const NOTED_DEVIATION: f64 = 1e-9;

/// Max abs entry of R R^T - I.
pub fn orthonormality_error(r: DMat3) -> f64 {
    (r * r.transpose() - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |a, b| a.max(b.abs()))
}

/// The nearest rotation to `r` and how far `r` was from one, or why `r` is not a rotation.
pub fn nearest_rotation(r: DMat3) -> Result<(DMat3, f64), String> {
    if !r.is_finite() {
        return Err("pose has a NaN or infinite entry".into());
    }
    let err = orthonormality_error(r);
    let det = r.determinant();
    if err >= ROTATION_TOLERANCE || det <= 0.0 {
        return Err(format!(
            "pose rotation is not a rotation (|R R^T - I| = {err:.2e}, det = {det:.4}; up to \
             {ROTATION_TOLERANCE:.0e} is corrected as rounding)"
        ));
    }
    // Newton's iteration for the polar factor, R <- (R + R^-T) / 2: it converges quadratically
    // from a matrix this close to orthonormal, so a handful of steps reach f64 precision; no SVD.
    let mut q = r;
    for _ in 0..20 {
        let next = (q + q.inverse().transpose()) * 0.5;
        let step = (next - q)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |a, b| a.max(b.abs()));
        q = next;
        if step < 1e-15 {
            break;
        }
    }
    Ok((q, err))
}

/// A camera from an OpenCV camera-to-world matrix. The rotation is made exact and the camera
/// centre is kept as written, so the centre read back equals the file's translation column.
/// Returns the rotation's deviation from orthonormal before correction.
pub fn camera_from_c2w(k: Intrinsics, c2w: DMat4) -> Result<(Camera, f64), String> {
    if !c2w.is_finite() {
        return Err("pose has a NaN or infinite entry".into());
    }
    let last = c2w.row(3);
    if (last - glam::DVec4::W).abs().max_element() > 1e-6 {
        return Err(format!(
            "pose's last row must be 0 0 0 1, is {} {} {} {}",
            last.x, last.y, last.z, last.w
        ));
    }
    let (r_c2w, err) = nearest_rotation(DMat3::from_mat4(c2w))?;
    let centre = c2w.w_axis.truncate();
    let rotation = r_c2w.transpose();
    let camera = Camera {
        intrinsics: k,
        rotation,
        translation: -(rotation * centre),
    };
    camera.validate()?;
    Ok((camera, err))
}

/// The rotation of a quaternion that may be off unit length by rounding. Its deviation is that
/// of the unnormalized rotation matrix |q|^2 R, whose R R^T - I is (|q|^4 - 1) I, so one
/// tolerance serves matrices and quaternions alike.
pub fn rotation_from_quat(q: DQuat) -> Result<(DMat3, f64), String> {
    if !q.is_finite() {
        return Err("pose has a NaN or infinite entry".into());
    }
    let n2 = q.length_squared();
    let err = (n2 * n2 - 1.0).abs();
    if err >= ROTATION_TOLERANCE {
        return Err(format!(
            "quaternion is not a unit rotation (|q| = {:.6}; up to |q|^4 - 1 = \
             {ROTATION_TOLERANCE:.0e} is corrected as rounding)",
            n2.sqrt()
        ));
    }
    Ok((DMat3::from_quat(q.normalize()), err))
}

/// How many frames of a dataset had their rotation corrected, for the dataset's notes.
#[derive(Clone, Copy, Debug, Default)]
pub struct Corrections {
    pub count: usize,
    pub worst: f64,
}

impl Corrections {
    pub fn add(&mut self, deviation: f64) {
        if deviation > NOTED_DEVIATION {
            self.count += 1;
            self.worst = self.worst.max(deviation);
        }
    }

    /// One line for `Dataset::notes`, or None when nothing was corrected.
    pub fn note(&self) -> Option<String> {
        (self.count > 0).then(|| {
            format!(
                "orthonormalized {} frame rotation{} (rounded in the file; largest |R R^T - I| = {:.1e})",
                self.count,
                if self.count == 1 { "" } else { "s" },
                self.worst
            )
        })
    }
}

/// A `rows` x `cols` matrix of whitespace-separated numbers (spaces, tabs, trailing blanks),
/// blank lines ignored. `inf`, `-inf` and `nan` parse, so that a lost-tracking pose can be
/// told apart from a malformed file; a line with the wrong count of numbers names the line.
pub fn read_matrix_text(path: &Path, rows: usize, cols: usize) -> Result<Vec<f64>, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Os {
        path: io::show(path),
        source: e,
    })?;
    let mut out = Vec::with_capacity(rows * cols);
    let mut seen = 0;
    for (ln, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        seen += 1;
        if seen > rows {
            return Err(invalid(
                path,
                format!(
                    "line {}: expected a {rows}x{cols} matrix, found more rows",
                    ln + 1
                ),
            ));
        }
        let nums: Vec<f64> = line
            .split_whitespace()
            .map(|s| s.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                invalid(
                    path,
                    format!("line {}: '{}' is not a row of numbers", ln + 1, line.trim()),
                )
            })?;
        if nums.len() != cols {
            return Err(invalid(
                path,
                format!(
                    "line {}: expected {cols} numbers, found {} ({rows}x{cols} matrix)",
                    ln + 1,
                    nums.len()
                ),
            ));
        }
        out.extend(nums);
    }
    if seen != rows {
        return Err(invalid(
            path,
            format!("expected a {rows}x{cols} matrix, found {seen} rows"),
        ));
    }
    Ok(out)
}

/// `read_matrix_text` as a fixed-size array (N = rows x cols), so that callers index it
/// without a length to trust.
pub fn read_matrix<const N: usize>(
    path: &Path,
    rows: usize,
    cols: usize,
) -> Result<[f64; N], SceneError> {
    read_matrix_text(path, rows, cols)?
        .try_into()
        .map_err(|_| invalid(path, format!("a {rows}x{cols} matrix is not {N} numbers")))
}

/// A 4x4 row-major text matrix as a glam matrix (glam is column-major).
pub fn mat4_from_rows(v: &[f64; 16]) -> DMat4 {
    DMat4::from_cols_array(v).transpose()
}

/// A pose from a tracker that lost track: any non-finite entry (3DMatch and ScanNet write
/// `-inf`), or an all-zero rotation block.
pub fn is_lost_tracking(c2w: &DMat4) -> bool {
    !c2w.is_finite() || DMat3::from_mat4(*c2w) == DMat3::ZERO
}

/// At most this many skipped frames are named in a note; the rest are counted.
const NAMED_SKIPS: usize = 8;

/// One line naming the frames skipped for lost tracking (the first few, then a count).
pub fn lost_tracking_note(skipped: &[String]) -> Option<String> {
    if skipped.is_empty() {
        return None;
    }
    let mut names = skipped
        .iter()
        .take(NAMED_SKIPS)
        .cloned()
        .collect::<Vec<_>>()
        .join(", ");
    if skipped.len() > NAMED_SKIPS {
        names += &format!(" and {} more", skipped.len() - NAMED_SKIPS);
    }
    Some(format!(
        "skipped {} frame{} whose pose is invalid (lost tracking: inf, NaN or a zero rotation): {names}",
        skipped.len(),
        if skipped.len() == 1 { "" } else { "s" }
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn k() -> Intrinsics {
        Intrinsics::from_fov(8, 6, 60.0)
    }

    /// A rotation scaled so that |R R^T - I| is exactly `by`: (sR)(sR)^T - I = (s^2 - 1) I.
    fn rounded(by: f64) -> DMat4 {
        let r = DMat3::from_euler(glam::EulerRot::ZYX, 0.3, -0.4, 1.1) * (1.0 + by).sqrt();
        let mut m = DMat4::from_mat3(r);
        m.w_axis = glam::DVec4::new(1.0, 2.0, 3.0, 1.0);
        m
    }

    #[test]
    fn a_rotation_rounded_by_2e_4_becomes_exact_and_keeps_its_centre() {
        let m = rounded(2e-4);
        let before = orthonormality_error(DMat3::from_mat4(m));
        assert!((before - 2e-4).abs() < 1e-12, "{before}");
        let (cam, err) = camera_from_c2w(k(), m).unwrap();
        assert!((err - before).abs() < 1e-15);
        assert!(orthonormality_error(cam.rotation) < 1e-12);
        assert!((cam.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!((cam.center() - DVec3::new(1.0, 2.0, 3.0)).length() < 1e-12);
        // The nearest rotation moves the matrix by about the rounding, no more.
        let moved = (cam.rotation.transpose() - DMat3::from_mat4(m))
            .to_cols_array()
            .iter()
            .fold(0.0f64, |a, b| a.max(b.abs()));
        assert!(moved < 2e-4, "{moved}");
    }

    #[test]
    fn a_rotation_off_by_0_1_or_a_reflection_is_refused() {
        let e = camera_from_c2w(k(), rounded(0.1)).unwrap_err();
        assert!(e.contains("not a rotation") && e.contains("1.00e-1"), "{e}");
        let mut flip = rounded(0.0);
        flip.x_axis = -flip.x_axis;
        let e = camera_from_c2w(k(), flip).unwrap_err();
        assert!(e.contains("det = -1"), "{e}");
        let mut nan = rounded(0.0);
        nan.y_axis.y = f64::NAN;
        assert!(camera_from_c2w(k(), nan).unwrap_err().contains("NaN"));
    }

    #[test]
    fn a_quaternion_a_little_off_unit_is_normalized_and_counted() {
        let q = DQuat::from_xyzw(0.1, 0.2, 0.3, 0.9).normalize() * 1.00005;
        let (r, err) = rotation_from_quat(q).unwrap();
        assert!(orthonormality_error(r) < 1e-12);
        assert!(err > 1e-4 && err < 3e-4, "{err}");
        assert!(rotation_from_quat(q * 1.1).is_err());
        let mut c = Corrections::default();
        c.add(err);
        c.add(1e-14);
        assert_eq!(c.count, 1);
        assert!(c
            .note()
            .unwrap()
            .contains("orthonormalized 1 frame rotation "));
    }

    #[test]
    fn text_matrices_take_tabs_and_trailing_blanks_and_name_a_bad_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.txt");
        std::fs::write(&p, " 1\t 0\t0\t\n\n0 1 0 \n0\t0 1\n").unwrap();
        assert_eq!(
            read_matrix_text(&p, 3, 3).unwrap(),
            vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        );
        std::fs::write(&p, "-inf -inf\t-INF\n").unwrap();
        let v = read_matrix_text(&p, 1, 3).unwrap();
        assert!(v.iter().all(|x| *x == f64::NEG_INFINITY));
        std::fs::write(&p, "1 0 0\n0 1\n0 0 1\n").unwrap();
        let e = read_matrix_text(&p, 3, 3).unwrap_err().to_string();
        assert!(
            e.contains("m.txt") && e.contains("line 2") && e.contains("found 2"),
            "{e}"
        );
    }
}
