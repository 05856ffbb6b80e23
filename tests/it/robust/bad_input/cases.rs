//! The cases of `bad_input` added for issue 16: every malformed input the issue lists (COLMAP
//! binary counts and text lines, image and `.npy` headers, non-finite depth, priors of the
//! wrong size, lens distortion, mixed view sizes, a PLY claiming 4e9 vertices, outputs that
//! cannot be written even by root, a hand-edited `init_full.json`).

use std::fs;
use std::path::Path;

use super::{edit_json, Break, Expect};
use topogs::scene::{colmap, Dataset};

type Case = (&'static str, Break, &'static [&'static str], Expect);

/// The dataset as COLMAP (text or binary) instead of transforms.json.
fn to_colmap(d: &Path, binary: bool) -> std::path::PathBuf {
    let ds = Dataset::load(d).unwrap();
    fs::remove_file(d.join("transforms.json")).unwrap();
    let sparse = d.join("sparse/0");
    if binary {
        colmap::write_binary(&sparse, &ds).unwrap();
    } else {
        colmap::write_text(&sparse, &ds).unwrap();
    }
    sparse
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A PNG whose IHDR (with a valid CRC) claims `w` x `h`.
fn claim_png_size(p: &Path, w: u32, h: u32) {
    let mut b = fs::read(p).unwrap();
    b[16..20].copy_from_slice(&w.to_be_bytes());
    b[20..24].copy_from_slice(&h.to_be_bytes());
    let crc = crc32(&b[12..29]);
    b[29..33].copy_from_slice(&crc.to_be_bytes());
    fs::write(p, b).unwrap();
}

/// transforms.json names each depth file: point frame 0 at the .npy instead.
fn frame0_depth_is_npy(d: &Path) {
    let _ = fs::remove_file(d.join("depth/frame_0000.png"));
    edit_json(&d.join("transforms.json"), |v| {
        v["frames"][0]["depth_file_path"] = "depth/frame_0000.npy".into()
    });
}

fn npy_with_header(p: &Path, header: &str, data_bytes: usize) {
    let mut h = header.to_string();
    let unpadded = 10 + h.len() + 1;
    h.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend(std::iter::repeat_n(0u8, data_bytes));
    fs::write(p, out).unwrap();
}

/// Depth as a float32 .npy in place of the PNG.
fn depth_npy(d: &Path, values: &[f32]) {
    frame0_depth_is_npy(d);
    let z: Vec<f32> = (0..32 * 24).map(|i| values[i % values.len()]).collect();
    topogs::io::write_npy_f32(&d.join("depth/frame_0000.npy"), &[24, 32], &z).unwrap();
}

pub fn cases() -> Vec<Case> {
    vec![
        (
            "8-bit depth PNG",
            |d| {
                image::GrayImage::from_pixel(32, 24, image::Luma([90]))
                    .save(d.join("depth/frame_0000.png"))
                    .unwrap()
            },
            &["info", "DIR"],
            Expect::Fails(&["depth/frame_0000.png", "8-bit", "16-bit", "millimetres"]),
        ),
        (
            "image header claiming 100000 x 24",
            |d| claim_png_size(&d.join("images/frame_0000.png"), 100_000, 24),
            &["info", "DIR"],
            Expect::Fails(&["frame_0000.png", "100000"]),
        ),
        (
            "depth header claiming 60000 x 60000",
            |d| claim_png_size(&d.join("depth/frame_0001.png"), 60_000, 60_000),
            &["info", "DIR"],
            Expect::Fails(&["depth/frame_0001.png"]),
        ),
        (
            "float64 depth .npy",
            |d| {
                frame0_depth_is_npy(d);
                npy_with_header(
                    &d.join("depth/frame_0000.npy"),
                    "{'descr': '<f8', 'fortran_order': False, 'shape': (24, 32), }",
                    8 * 24 * 32,
                );
            },
            &["info", "DIR"],
            Expect::Fails(&["depth/frame_0000.npy", "<f4"]),
        ),
        (
            "Fortran-ordered depth .npy",
            |d| {
                frame0_depth_is_npy(d);
                npy_with_header(
                    &d.join("depth/frame_0000.npy"),
                    "{'descr': '<f4', 'fortran_order': True, 'shape': (24, 32), }",
                    4 * 24 * 32,
                );
            },
            &["info", "DIR"],
            Expect::Fails(&["depth/frame_0000.npy", "Fortran"]),
        ),
        (
            "depth .npy of the wrong shape",
            |d| {
                frame0_depth_is_npy(d);
                topogs::io::write_npy_f32(&d.join("depth/frame_0000.npy"), &[24, 31], &[1.0; 744])
                    .unwrap();
            },
            &["info", "DIR"],
            Expect::Fails(&["depth/frame_0000.npy", "31x24", "32x24"]),
        ),
        (
            "depth .npy claiming a huge shape",
            |d| {
                frame0_depth_is_npy(d);
                npy_with_header(
                    &d.join("depth/frame_0000.npy"),
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (4000000000, 4000000000), }",
                    64,
                );
            },
            &["info", "DIR"],
            Expect::Fails(&["depth/frame_0000.npy", "shape"]),
        ),
        (
            "NaN, inf and negative depth are no depth",
            |d| depth_npy(d, &[f32::NAN, f32::INFINITY, -2.0, 1.5]),
            &["info", "DIR"],
            Expect::Loads,
        ),
        (
            "normals of the wrong size",
            |d| {
                topogs::io::write_npy_f32(
                    &d.join("normals/frame_0001.npy"),
                    &[12, 16, 3],
                    &[0.0; 576],
                )
                .unwrap()
            },
            &["info", "DIR"],
            Expect::Fails(&["normals/frame_0001.npy", "16x12", "32x24"]),
        ),
        (
            "mask of the wrong size",
            |d| {
                topogs::io::write_gray16_png(&d.join("masks/frame_0001.png"), 16, 12, &[1; 192])
                    .unwrap()
            },
            &["info", "DIR"],
            Expect::Fails(&["masks/frame_0001.png", "16x12", "32x24"]),
        ),
        (
            "lens distortion in transforms.json",
            |d| {
                edit_json(&d.join("transforms.json"), |v| {
                    v["frames"][0]["k1"] = 0.1.into()
                })
            },
            &["info", "DIR"],
            Expect::Fails(&["transforms.json", "distortion"]),
        ),
        (
            "views of mixed sizes",
            second_view_smaller,
            &["info", "DIR"],
            Expect::Loads,
        ),
        (
            "views of mixed sizes initialize",
            second_view_smaller,
            &["init", "DIR", "--out", "DIR/init"],
            Expect::Loads,
        ),
        (
            "truncated cameras.bin",
            |d| {
                let s = to_colmap(d, true);
                let b = fs::read(s.join("cameras.bin")).unwrap();
                fs::write(s.join("cameras.bin"), &b[..b.len() - 9]).unwrap();
            },
            &["info", "DIR"],
            Expect::Fails(&["cameras.bin", "truncated"]),
        ),
        (
            "cameras.bin claiming 2^64-1 cameras",
            |d| {
                let s = to_colmap(d, true);
                let mut b = fs::read(s.join("cameras.bin")).unwrap();
                b[..8].copy_from_slice(&u64::MAX.to_le_bytes());
                fs::write(s.join("cameras.bin"), b).unwrap();
            },
            &["info", "DIR"],
            Expect::Fails(&["cameras.bin", "exceeds the file size"]),
        ),
        (
            "images.bin claiming 4e9 points of an image",
            |d| {
                let s = to_colmap(d, true);
                let mut b = fs::read(s.join("images.bin")).unwrap();
                // After the count (8), the id (4), q and t (56), the camera id (4) and the name.
                let name_end = 72 + b[72..].iter().position(|&c| c == 0).unwrap() + 1;
                b[name_end..name_end + 8].copy_from_slice(&4_000_000_000u64.to_le_bytes());
                fs::write(s.join("images.bin"), b).unwrap();
            },
            &["info", "DIR"],
            Expect::Fails(&["images.bin", "exceeds the file size"]),
        ),
        (
            "bad cameras.txt line",
            |d| {
                let s = to_colmap(d, false);
                let t = fs::read_to_string(s.join("cameras.txt")).unwrap();
                fs::write(
                    s.join("cameras.txt"),
                    t.replace("PINHOLE 32", "PINHOLE thirty-two"),
                )
                .unwrap();
            },
            &["info", "DIR"],
            Expect::Fails(&["cameras.txt", "line"]),
        ),
        (
            "images.txt naming an unknown camera",
            |d| {
                let s = to_colmap(d, false);
                let t = fs::read_to_string(s.join("images.txt")).unwrap();
                let lines: Vec<String> = t
                    .lines()
                    .map(|l| {
                        let mut f: Vec<&str> = l.split(' ').collect();
                        if !l.starts_with('#') && f.len() >= 10 {
                            f[8] = "77";
                        }
                        f.join(" ")
                    })
                    .collect();
                fs::write(s.join("images.txt"), lines.join("\n") + "\n").unwrap();
            },
            &["info", "DIR"],
            Expect::Fails(&["images.txt", "camera 77", "cameras.txt"]),
        ),
        (
            "images.txt naming a file outside images/",
            |d| {
                let s = to_colmap(d, false);
                let t = fs::read_to_string(s.join("images.txt")).unwrap();
                fs::write(
                    s.join("images.txt"),
                    t.replace("frame_0000.png", "../transforms.json"),
                )
                .unwrap();
            },
            &["info", "DIR"],
            Expect::Fails(&["images.txt", "not a path under images/"]),
        ),
        (
            "PLY claiming 4e9 vertices",
            |d| {
                let mut s = String::from(
                    "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n",
                );
                for p in [
                    "x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1",
                    "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
                ] {
                    s += &format!("property float {p}\n");
                }
                s += "end_header\n";
                let mut b = s.into_bytes();
                b.extend([0u8; 56]);
                fs::write(d.join("huge.ply"), b).unwrap();
            },
            &[
                "render",
                "--ply",
                "DIR/huge.ply",
                "--dataset",
                "DIR",
                "--view",
                "0",
                "--out",
                "DIR/r.png",
            ],
            Expect::Fails(&["huge.ply", "4000000000"]),
        ),
        (
            "output folder below a regular file (fails as root too)",
            |d| fs::write(d.join("a_file"), b"x").unwrap(),
            &["synth", "demo", "--out", "DIR/a_file/out"],
            Expect::Fails(&["a_file/out"]),
        ),
        (
            "output into /proc (fails as root too)",
            |_| {},
            &["init", "DIR", "--out", "/proc/topogs-out"],
            Expect::Fails(&["/proc/topogs-out"]),
        ),
        (
            "init_full.json with a label naming no region",
            |d| {
                let ds = Dataset::load(d).unwrap();
                let init = topogs::init::run(&ds, &Default::default(), &|_| {}).unwrap();
                let state = topogs::assemble::state::AssembleState {
                    init,
                    cameras: ds.views.iter().map(|v| v.camera).collect(),
                    planes: None,
                    trained: None,
                };
                state.save(d).unwrap();
                edit_json(&d.join("init_full.json"), |v| {
                    v["init"]["views"][0]["labels"][5] = 999.into()
                });
            },
            &["assemble", "DIR", "--out", "DIR/asm"],
            Expect::Fails(&["init_full.json", "views[0].labels[5] is 999"]),
        ),
    ]
}

/// The second view made 40x30 (its image, its size in transforms.json) and left without
/// depth and the other per-view files, which are of the first size.
fn second_view_smaller(d: &Path) {
    edit_json(&d.join("transforms.json"), |v| {
        let f = &mut v["frames"][1];
        f["w"] = 40.into();
        f["h"] = 30.into();
        f["depth_file_path"] = serde_json::Value::Null;
    });
    for (dir, ext) in [
        ("depth", "png"),
        ("normals", "npy"),
        ("masks", "png"),
        ("gt/planes", "png"),
    ] {
        let _ = fs::remove_file(d.join(format!("{dir}/frame_0001.{ext}")));
    }
    topogs::io::write_rgb8_png(&d.join("images/frame_0001.png"), 40, 30, &[9; 3600]).unwrap();
}
