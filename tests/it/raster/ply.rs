//! The 3DGS PLY reader and writer: round trips, the layout other tools write (ascii, extra
//! properties, doubles), NaN/degenerate vertices dropped, malformed files rejected with a
//! message that names the file and the problem.

use crate::support::raster as raster_common;

use raster_common::random_scene;
use std::path::Path;
use topogs::splat::ply::{read_ply, write_ply};

fn err_of(path: &Path) -> String {
    read_ply(path)
        .expect_err("a malformed PLY must be rejected")
        .to_string()
}

#[test]
fn binary_round_trip_keeps_every_value_for_each_sh_degree() {
    let dir = tempfile::tempdir().unwrap();
    for degree in 0..=3 {
        let (g, _) = random_scene(50, 32, 32, degree, degree as u64);
        let path = dir.path().join(format!("g{degree}.ply"));
        let ids: Vec<f32> = (0..g.len()).map(|i| i as f32).collect();
        write_ply(&path, &g, &[("plane_id", &ids)]).unwrap();
        let back = read_ply(&path).unwrap();
        assert_eq!(back.culled, 0);
        assert_eq!(back.gaussians, g, "degree {degree}");
    }
}

/// A file as another tool writes it: ascii, normals and a plane id first, a double opacity.
#[test]
fn ascii_file_with_extra_properties_loads() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.ply");
    let header = "ply\r\nformat ascii 1.0\r\ncomment other tool\r\nelement vertex 2\r\nproperty float nx\r\nproperty float ny\r\nproperty float nz\r\nproperty int plane_id\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\nproperty float f_dc_0\r\nproperty float f_dc_1\r\nproperty float f_dc_2\r\nproperty double opacity\r\nproperty float scale_0\r\nproperty float scale_1\r\nproperty float scale_2\r\nproperty float rot_0\r\nproperty float rot_1\r\nproperty float rot_2\r\nproperty float rot_3\r\nend_header\r\n";
    let body = "0 0 1 7 1 2 3 0.1 0.2 0.3 0.5 -3 -3 -5 1 0 0 0\r\n0 0 1 7 -1 2 3 0.1 0.2 0.3 -0.5 -3 -3 -5 0 1 0 0\r\n";
    std::fs::write(&path, format!("{header}{body}")).unwrap();
    let p = read_ply(&path).unwrap().gaussians;
    assert_eq!(p.len(), 2);
    assert_eq!(p.sh_degree, 0);
    assert_eq!(p.means[1], [-1.0, 2.0, 3.0]);
    assert_eq!(p.sh[..3], [0.1, 0.2, 0.3]);
    assert_eq!(p.logit_opacities, vec![0.5, -0.5]);
    assert_eq!(p.quats[1], [0.0, 1.0, 0.0, 0.0]);
}

#[test]
fn nan_and_degenerate_vertices_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let (mut g, _) = random_scene(10, 32, 32, 1, 9);
    g.means[2][1] = f32::NAN;
    g.quats[4] = [0.0; 4];
    g.log_scales[6][0] = f32::NEG_INFINITY;
    g.sh[7 * 12 + 5] = f32::INFINITY;
    let path = dir.path().join("bad.ply");
    write_ply(&path, &g, &[]).unwrap();
    let back = read_ply(&path).unwrap();
    assert_eq!(back.culled, 4);
    assert_eq!(back.gaussians, g.select(&[0, 1, 3, 5, 8, 9]));
}

#[test]
fn malformed_files_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (g, _) = random_scene(5, 32, 32, 0, 1);
    let good = dir.path().join("good.ply");
    write_ply(&good, &g, &[]).unwrap();
    let bytes = std::fs::read(&good).unwrap();

    let trunc = dir.path().join("truncated.ply");
    std::fs::write(&trunc, &bytes[..bytes.len() - 10]).unwrap();
    let e = err_of(&trunc);
    assert!(
        e.contains("truncated.ply") && e.contains("truncated"),
        "{e}"
    );

    let text = String::from_utf8_lossy(&bytes[..200]).to_string();
    let no_opacity = dir.path().join("no_opacity.ply");
    let header_end = bytes.windows(10).position(|w| w == b"end_header").unwrap();
    let header = String::from_utf8(bytes[..header_end].to_vec())
        .unwrap()
        .replace("property float opacity\n", "");
    std::fs::write(&no_opacity, format!("{header}end_header\n")).unwrap();
    let e = err_of(&no_opacity);
    assert!(
        e.contains("no_opacity.ply") && e.contains("'opacity'"),
        "{e}"
    );
    assert!(text.starts_with("ply"));

    let not_ply = dir.path().join("mesh.obj");
    std::fs::write(&not_ply, "v 0 0 0\n").unwrap();
    assert!(
        err_of(&not_ply).contains("not a valid PLY"),
        "{}",
        err_of(&not_ply)
    );

    let big_endian = dir.path().join("be.ply");
    std::fs::write(
        &big_endian,
        "ply\nformat binary_big_endian 1.0\nelement vertex 0\nend_header\n",
    )
    .unwrap();
    assert!(err_of(&big_endian).contains("binary_big_endian"));

    let bad_rest = dir.path().join("rest.ply");
    let header = String::from_utf8(bytes[..header_end].to_vec())
        .unwrap()
        .replace(
            "property float opacity\n",
            "property float f_rest_0\nproperty float opacity\n",
        );
    std::fs::write(&bad_rest, format!("{header}end_header\n")).unwrap();
    assert!(
        err_of(&bad_rest).contains("f_rest"),
        "{}",
        err_of(&bad_rest)
    );

    let bad_number = dir.path().join("ascii.ply");
    std::fs::write(&bad_number, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty float f_dc_0\nproperty float f_dc_1\nproperty float f_dc_2\nproperty float opacity\nproperty float scale_0\nproperty float scale_1\nproperty float scale_2\nproperty float rot_0\nproperty float rot_1\nproperty float rot_2\nproperty float rot_3\nend_header\n1 2 x 0 0 0 0 0 0 0 1 0 0 0\n").unwrap();
    assert!(
        err_of(&bad_number).contains("'x' is not a number"),
        "{}",
        err_of(&bad_number)
    );

    let missing = dir.path().join("missing.ply");
    assert!(err_of(&missing).contains("missing.ply"));
}

/// Binary with mixed property types (uchar colours, a double, an int), as some tools write.
#[test]
fn binary_file_with_mixed_property_types_loads() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mixed.ply");
    let mut f = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty float f_dc_0\nproperty float f_dc_1\nproperty float f_dc_2\nproperty float opacity\nproperty float scale_0\nproperty float scale_1\nproperty float scale_2\nproperty float rot_0\nproperty float rot_1\nproperty float rot_2\nproperty float rot_3\nproperty int plane_id\nend_header\n".to_vec();
    for v in 0..2 {
        f.extend_from_slice(&(v as f64 + 0.25).to_le_bytes());
        for x in [2.0f32, 3.0] {
            f.extend_from_slice(&x.to_le_bytes());
        }
        f.extend_from_slice(&[255, 0, 7]);
        for x in [0.1f32, 0.2, 0.3, 1.5, -2.0, -2.5, -3.0, 0.0, 0.0, 1.0, 0.0] {
            f.extend_from_slice(&x.to_le_bytes());
        }
        f.extend_from_slice(&(-4i32).to_le_bytes());
    }
    std::fs::write(&path, f).unwrap();
    let g = read_ply(&path).unwrap().gaussians;
    assert_eq!(g.means, vec![[0.25, 2.0, 3.0], [1.25, 2.0, 3.0]]);
    assert_eq!(g.log_scales[1], [-2.0, -2.5, -3.0]);
    assert_eq!(g.quats[0], [0.0, 0.0, 1.0, 0.0]);
    assert_eq!(g.logit_opacities, vec![1.5, 1.5]);
}
