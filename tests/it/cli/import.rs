//! `topogs import tum`: a tiny TUM sequence on disk becomes a dataset that `topogs info` reads,
//! and the command says which intrinsics it assumed.

use std::fs;

use crate::support;

#[test]
fn import_tum_writes_a_dataset_that_info_reads_and_says_it_assumed_intrinsics() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("tum"), dir.path().join("out"));
    fs::create_dir_all(src.join("rgb")).unwrap();
    fs::create_dir_all(src.join("depth")).unwrap();
    let (mut rgb, mut depth, mut gt) = (String::new(), String::new(), String::new());
    for i in 0..3 {
        let t = 10.0 + 0.1 * i as f64;
        topogs::io::write_rgb8_png(&src.join(format!("rgb/{i}.png")), 8, 6, &[99; 144]).unwrap();
        topogs::io::write_gray16_png(&src.join(format!("depth/{i}.png")), 8, 6, &[10000; 48])
            .unwrap();
        rgb += &format!("{t:.6} rgb/{i}.png\n");
        depth += &format!("{:.6} depth/{i}.png\n", t + 0.005);
        gt += &format!("{t:.4} {} 0 1.5 0 0 0 1\n", 0.1 * i as f64);
    }
    fs::write(src.join("rgb.txt"), rgb).unwrap();
    fs::write(src.join("depth.txt"), depth).unwrap();
    fs::write(src.join("groundtruth.txt"), gt).unwrap();

    let stdout = support::stdout_of(
        support::topogs(["import", "tum"])
            .arg(&src)
            .arg("--out")
            .arg(&out),
    );
    assert!(stdout.contains("ROS default"), "{stdout}");
    assert!(stdout.contains("imported 3 TUM frames (8x6)"), "{stdout}");

    let text = support::stdout_of(support::topogs(["info"]).arg(&out));
    assert!(
        text.contains("views      3") && text.contains("depth 3/3") && text.contains("nerfstudio"),
        "{text}"
    );
    let d = topogs::scene::Dataset::load(&out).unwrap();
    assert!(d.views[2].depth.as_ref().unwrap().iter().all(|&z| z == 2.0));
    assert!((d.views[2].camera.center().x - 0.2).abs() < 1e-9);
}
