//! Tiny TUM and ScanNet folders made here, imported, and read back through `Dataset::load`.

use std::fs;
use std::path::Path;

use glam::{DMat3, DQuat, DVec3};

use super::{write, Selection};
use crate::scene::pose::orthonormality_error;
use crate::scene::{scannet, tum, Dataset};

const W: u32 = 8;
const H: u32 = 6;

/// The ground-truth motion: turning about z at 1 rad/s while moving along (1, 2, 0) m/s, so
/// that slerp and lerp between samples are exact.
fn motion(t: f64) -> (DVec3, DQuat) {
    (DVec3::new(t, 2.0 * t, 0.5), DQuat::from_rotation_z(t))
}

fn gray16(path: &Path, v: u16) {
    crate::io::write_gray16_png(path, W, H, &vec![v; (W * H) as usize]).unwrap();
}

/// rgb at 1.005, 1.105, 1.205 (depth and pose), 1.305 (no depth), 2.005 (depth, no pose).
fn tum_folder(root: &Path) {
    fs::create_dir_all(root.join("rgb")).unwrap();
    fs::create_dir_all(root.join("depth")).unwrap();
    let (mut rgb, mut depth) = (
        String::from("# color images\n# timestamp filename\n"),
        String::from("# depth maps\n"),
    );
    for t in ["1.005", "1.105", "1.205", "1.305", "2.005"] {
        let px = vec![120u8; (W * H * 3) as usize];
        crate::io::write_rgb8_png(&root.join(format!("rgb/{t}.png")), W, H, &px).unwrap();
        rgb += &format!("{t} rgb/{t}.png\n");
    }
    // Depth 12 ms after colour (within 0.02 s), none near 1.305.
    for t in ["1.017", "1.117", "1.217", "2.017"] {
        gray16(&root.join(format!("depth/{t}.png")), 5000);
        depth += &format!("{t} depth/{t}.png\n");
    }
    fs::write(root.join("rgb.txt"), rgb).unwrap();
    fs::write(root.join("depth.txt"), depth).unwrap();
    let mut gt = String::from("# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n");
    for i in 0..=40 {
        let t = 0.95 + 0.01 * i as f64;
        let (c, q) = motion(t);
        gt += &format!(
            "{t:.4} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17}\n",
            c.x, c.y, c.z, q.x, q.y, q.z, q.w
        );
    }
    fs::write(root.join("groundtruth.txt"), gt).unwrap();
}

#[test]
fn tum_frames_pair_with_depth_and_an_interpolated_pose_and_read_back_in_metres() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("tum"), dir.path().join("out"));
    tum_folder(&src);
    let source = tum::read(&src, &tum::TumOptions::default()).unwrap();
    assert_eq!(source.frames.len(), 3);
    assert!(
        source
            .notes
            .iter()
            .any(|n| n.contains("skipped 2 of 5") && n.contains("1 with no depth")),
        "{:?}",
        source.notes
    );
    assert!(source.notes.iter().any(|n| n.contains("ROS default")));
    write(&source, &out, &|| {}).unwrap();

    let d = Dataset::load(&out).unwrap();
    assert_eq!(d.views.len(), 3);
    for (v, t) in d.views.iter().zip([1.005, 1.105, 1.205]) {
        let k = v.camera.intrinsics;
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (525.0, 525.0, 319.5, 239.5));
        let (c, q) = motion(t);
        assert!((v.camera.center() - c).length() < 1e-9, "{}", v.name);
        // The camera's axes in the world are the quaternion's rotation (camera-to-world).
        let err = (v.camera.rotation.transpose() - DMat3::from_quat(q))
            .to_cols_array()
            .iter()
            .fold(0.0f64, |a, b| a.max(b.abs()));
        assert!(err < 1e-9, "{}: rotation off by {err}", v.name);
        assert!(orthonormality_error(v.camera.rotation) < 1e-12);
        let z = v.depth.as_ref().unwrap();
        assert!(z.iter().all(|&m| m == 1.0), "5000 TUM units are 1 m");
    }
}

#[test]
fn tum_stride_max_frames_and_given_intrinsics_apply() {
    let dir = tempfile::tempdir().unwrap();
    tum_folder(dir.path());
    let opts = tum::TumOptions {
        intrinsics: Some([500.0, 501.0, 3.5, 2.5]),
        selection: Selection {
            stride: 2,
            max_frames: Some(1),
        },
    };
    let s = tum::read(dir.path(), &opts).unwrap();
    assert_eq!(s.frames.len(), 1);
    let k = s.frames[0].camera.intrinsics;
    assert_eq!((k.width, k.height, k.fx, k.fy), (W, H, 500.0, 501.0));
    assert!(!s.notes.iter().any(|n| n.contains("ROS default")));
    let opts = tum::TumOptions {
        selection: Selection {
            stride: 2,
            max_frames: None,
        },
        ..Default::default()
    };
    let s = tum::read(dir.path(), &opts).unwrap();
    let colours: Vec<_> = s.frames.iter().map(|f| f.colour.clone()).collect();
    assert_eq!(
        colours,
        [
            dir.path().join("rgb/1.005.png"),
            dir.path().join("rgb/1.205.png")
        ]
    );
}

#[test]
fn a_malformed_tum_list_line_names_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    tum_folder(dir.path());
    fs::write(dir.path().join("depth.txt"), "# x\n1.0 depth/a.png extra\n").unwrap();
    let e = tum::read(dir.path(), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("depth.txt") && e.contains("line 2"), "{e}");
}

fn k4(fx: f64, fy: f64, cx: f64, cy: f64) -> String {
    format!("{fx} 0 {cx} 0\n0 {fy} {cy} 0\n0 0 1 0\n0 0 0 1\n")
}

/// Frames 0, 1, 2, 10 with colour at twice the depth's size; frame 1 lost tracking.
fn scannet_folder(root: &Path) {
    for d in ["color", "depth", "pose", "intrinsic"] {
        fs::create_dir_all(root.join(d)).unwrap();
    }
    for n in [0u32, 1, 2, 10] {
        let img = image::RgbImage::from_pixel(2 * W, 2 * H, image::Rgb([200, 100, 50]));
        img.save(root.join(format!("color/{n}.jpg"))).unwrap();
        gray16(&root.join(format!("depth/{n}.png")), 1234);
        let pose = if n == 1 {
            "-inf -inf -inf -inf\n".repeat(4)
        } else {
            format!("1 0 0 {n}\n0 1 0 0.5\n0 0 1 0.25\n0 0 0 1\n")
        };
        fs::write(root.join(format!("pose/{n}.txt")), pose).unwrap();
    }
    fs::write(
        root.join("intrinsic/intrinsic_color.txt"),
        k4(20.0, 20.0, 8.0, 6.0),
    )
    .unwrap();
    fs::write(
        root.join("intrinsic/intrinsic_depth.txt"),
        k4(10.2, 10.1, 4.0, 3.0),
    )
    .unwrap();
}

#[test]
fn scannet_imports_at_the_depth_size_skips_lost_tracking_and_reads_back_in_metres() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("scene"), dir.path().join("out"));
    scannet_folder(&src);
    let source = scannet::read(&src, &Selection::default()).unwrap();
    assert!(
        source
            .notes
            .iter()
            .any(|n| n.contains("skipped 1 frame ") && n.ends_with(": 1")),
        "{:?}",
        source.notes
    );
    assert!(
        source
            .notes
            .iter()
            .any(|n| n.contains("resized") && n.contains("0.2 px")),
        "{:?}",
        source.notes
    );
    write(&source, &out, &|| {}).unwrap();
    let d = Dataset::load(&out).unwrap();
    let names: Vec<&str> = d.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["frame-000000", "frame-000002", "frame-000010"]);
    for (v, n) in d.views.iter().zip([0.0, 2.0, 10.0]) {
        let k = v.camera.intrinsics;
        assert_eq!(
            (k.width, k.height, k.fx, k.fy, k.cx, k.cy),
            (W, H, 10.2, 10.1, 4.0, 3.0)
        );
        assert!((v.camera.center() - DVec3::new(n, 0.5, 0.25)).length() < 1e-12);
        assert!(v
            .depth
            .as_ref()
            .unwrap()
            .iter()
            .all(|&z| (z - 1.234).abs() < 1e-6));
        let p = v.image.get_pixel(3, 3);
        assert!(
            (p[0] as i32 - 200).abs() <= 4 && (p[2] as i32 - 50).abs() <= 4,
            "{p:?}"
        );
    }
}

#[test]
fn a_scannet_frame_without_depth_names_the_missing_file() {
    let dir = tempfile::tempdir().unwrap();
    scannet_folder(dir.path());
    fs::remove_file(dir.path().join("depth/2.png")).unwrap();
    let e = scannet::read(dir.path(), &Selection::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("depth/2.png") && e.contains("missing"), "{e}");
}

#[test]
fn a_tum_quaternion_rounded_by_2e_4_is_made_exact_and_one_off_by_0_1_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    tum_folder(dir.path());
    let gt = dir.path().join("groundtruth.txt");
    let text = fs::read_to_string(&gt).unwrap();
    // |R R^T - I| of a quaternion's matrix is |q|^4 - 1: scale every quaternion to it.
    let scaled = |by: f64| -> String {
        let s = (1.0 + by).powf(0.25);
        text.lines()
            .map(|l| {
                if l.starts_with('#') {
                    return l.to_string();
                }
                let f: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
                let q: Vec<String> = f[4..].iter().map(|x| format!("{:.17}", s * x)).collect();
                format!("{:.4} {} {} {} {}", f[0], f[1], f[2], f[3], q.join(" "))
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    fs::write(&gt, scaled(2e-4)).unwrap();
    let s = tum::read(dir.path(), &Default::default()).unwrap();
    assert!(orthonormality_error(s.frames[0].camera.rotation) < 1e-12);
    assert!(
        s.notes
            .iter()
            .any(|n| n.contains("orthonormalized 3 frame rotations") && n.contains("2.0e-4")),
        "{:?}",
        s.notes
    );
    fs::write(&gt, scaled(0.1)).unwrap();
    let e = tum::read(dir.path(), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("groundtruth.txt: timestamp 0.95") && e.contains("not a unit rotation"),
        "{e}"
    );
}
