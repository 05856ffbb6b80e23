//! COLMAP sparse models (`sparse/0/cameras`, `images` as `.txt` or `.bin`): pinhole cameras
//! (PINHOLE, SIMPLE_PINHOLE) and world-to-camera poses (quaternion w x y z, translation), which
//! are OpenCV already; quaternions a little off unit length are normalized and counted. Other
//! camera models are refused by name. Writers exist so that datasets can be converted and round
//! trips tested; points are not used and written empty.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::collections::BTreeMap;
use std::path::Path;

use glam::{DQuat, DVec3};

use super::dataset::{FrameRef, Frames};
use super::pose::{self, Corrections};
use super::priors::{PriorPaths, DEFAULT_DEPTH_SCALE};
use super::{invalid, Camera, Dataset, Intrinsics, SceneError};
use crate::io::{self, IoError};

/// COLMAP's model ids and names, with parameter counts, so that a refusal can name the model.
const MODELS: &[(i32, &str, usize)] = &[
    (0, "SIMPLE_PINHOLE", 3),
    (1, "PINHOLE", 4),
    (2, "SIMPLE_RADIAL", 4),
    (3, "RADIAL", 5),
    (4, "OPENCV", 8),
    (5, "OPENCV_FISHEYE", 8),
    (6, "FULL_OPENCV", 12),
    (7, "FOV", 5),
    (8, "SIMPLE_RADIAL_FISHEYE", 4),
    (9, "RADIAL_FISHEYE", 5),
    (10, "THIN_PRISM_FISHEYE", 12),
];

struct ImageEntry {
    camera_id: i32,
    q: [f64; 4],
    t: [f64; 3],
    name: String,
}

fn intrinsics_of(
    path: &Path,
    model: &str,
    w: u64,
    h: u64,
    p: &[f64],
) -> Result<Intrinsics, SceneError> {
    let (fx, fy, cx, cy) = match (model, p) {
        ("PINHOLE", [fx, fy, cx, cy]) => (*fx, *fy, *cx, *cy),
        ("SIMPLE_PINHOLE", [f, cx, cy]) => (*f, *f, *cx, *cy),
        ("PINHOLE" | "SIMPLE_PINHOLE", _) => {
            return Err(invalid(path, format!("{model} camera has {} parameters", p.len())))
        }
        _ => {
            return Err(invalid(
                path,
                format!("camera model {model} is not supported (only PINHOLE and SIMPLE_PINHOLE; undistort the images first, e.g. with colmap image_undistorter)"),
            ))
        }
    };
    if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
        return Err(invalid(
            path,
            format!("{model} camera has non-finite or non-positive parameters {p:?}"),
        ));
    }
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(invalid(
            path,
            format!("camera size {w}x{h} is out of range (1 to 16384)"),
        ));
    }
    Ok(Intrinsics {
        width: w as u32,
        height: h as u32,
        fx,
        fy,
        cx,
        cy,
    })
}

fn read_text(dir: &Path) -> Result<(BTreeMap<i32, Intrinsics>, Vec<ImageEntry>), SceneError> {
    let cpath = dir.join("cameras.txt");
    let ctext = std::fs::read_to_string(&cpath).map_err(|e| IoError::Os {
        path: io::show(&cpath),
        source: e,
    })?;
    let mut cams = BTreeMap::new();
    for (ln, line) in ctext
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'))
    {
        let f: Vec<&str> = line.split_whitespace().collect();
        let bad = || {
            invalid(
                &cpath,
                format!(
                    "line {}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS...",
                    ln + 1
                ),
            )
        };
        let [id, model, w, h, params @ ..] = f.as_slice() else {
            return Err(bad());
        };
        let id: i32 = id.parse().map_err(|_| bad())?;
        let (w, h): (u64, u64) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
        let params: Vec<f64> = params
            .iter()
            .map(|s| s.parse())
            .collect::<Result<_, _>>()
            .map_err(|_| bad())?;
        cams.insert(id, intrinsics_of(&cpath, model, w, h, &params)?);
    }
    let ipath = dir.join("images.txt");
    let itext = std::fs::read_to_string(&ipath).map_err(|e| IoError::Os {
        path: io::show(&ipath),
        source: e,
    })?;
    let mut images = Vec::new();
    // Image lines alternate with point lines (which may be empty), so comments are dropped first
    // and the rest read in pairs.
    let lines: Vec<&str> = itext.lines().filter(|l| !l.starts_with('#')).collect();
    let mut i = 0;
    while let Some(&line) = lines.get(i) {
        i += 2;
        if line.trim().is_empty() {
            i -= 1;
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let bad = || invalid(&ipath, format!("bad image line '{line}'"));
        let [_, pose @ .., camera_id, first_name] = f.get(..10).unwrap_or_default() else {
            return Err(bad());
        };
        let mut n = [0.0; 7];
        for (v, s) in n.iter_mut().zip(pose) {
            *v = s.parse().map_err(|_| bad())?;
        }
        let [qw, qx, qy, qz, tx, ty, tz] = n;
        images.push(ImageEntry {
            camera_id: camera_id.parse().map_err(|_| bad())?,
            q: [qw, qx, qy, qz],
            t: [tx, ty, tz],
            name: std::iter::once(*first_name)
                .chain(f.iter().skip(10).copied())
                .collect::<Vec<_>>()
                .join(" "),
        });
    }
    Ok((cams, images))
}

/// A bounds-checked little-endian reader: a truncated file is an error, not a panic.
struct Bin<'a> {
    bytes: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl Bin<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], SceneError> {
        let s = self
            .bytes
            .get(self.at..self.at + n)
            .ok_or_else(|| invalid(self.path, "file is truncated"))?;
        self.at += n;
        Ok(s)
    }
    fn u64(&mut self) -> Result<u64, SceneError> {
        let mut b = [0; 8];
        b.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(b))
    }
    fn i32(&mut self) -> Result<i32, SceneError> {
        let mut b = [0; 4];
        b.copy_from_slice(self.take(4)?);
        Ok(i32::from_le_bytes(b))
    }
    fn f64(&mut self) -> Result<f64, SceneError> {
        let mut b = [0; 8];
        b.copy_from_slice(self.take(8)?);
        Ok(f64::from_le_bytes(b))
    }
    fn count(&mut self, each: usize) -> Result<usize, SceneError> {
        let n = self.u64()?;
        // A count larger than the rest of the file could hold is corruption, not a huge model.
        if n.saturating_mul(each as u64) > (self.bytes.len() - self.at) as u64 {
            return Err(invalid(
                self.path,
                format!("count {n} exceeds the file size"),
            ));
        }
        Ok(n as usize)
    }
}

fn read_binary(dir: &Path) -> Result<(BTreeMap<i32, Intrinsics>, Vec<ImageEntry>), SceneError> {
    let cpath = dir.join("cameras.bin");
    let cbytes = std::fs::read(&cpath).map_err(|e| IoError::Os {
        path: io::show(&cpath),
        source: e,
    })?;
    let mut b = Bin {
        bytes: &cbytes,
        at: 0,
        path: &cpath,
    };
    let mut cams = BTreeMap::new();
    for _ in 0..b.count(24)? {
        let id = b.i32()?;
        let model_id = b.i32()?;
        let (w, h) = (b.u64()?, b.u64()?);
        let &(_, name, np) = MODELS
            .iter()
            .find(|m| m.0 == model_id)
            .ok_or_else(|| invalid(&cpath, format!("unknown camera model id {model_id}")))?;
        let params: Vec<f64> = (0..np).map(|_| b.f64()).collect::<Result<_, _>>()?;
        cams.insert(id, intrinsics_of(&cpath, name, w, h, &params)?);
    }
    let ipath = dir.join("images.bin");
    let ibytes = std::fs::read(&ipath).map_err(|e| IoError::Os {
        path: io::show(&ipath),
        source: e,
    })?;
    let mut b = Bin {
        bytes: &ibytes,
        at: 0,
        path: &ipath,
    };
    let mut images = Vec::new();
    for _ in 0..b.count(64)? {
        let _image_id = b.i32()?;
        let q = [b.f64()?, b.f64()?, b.f64()?, b.f64()?];
        let t = [b.f64()?, b.f64()?, b.f64()?];
        let camera_id = b.i32()?;
        let mut name = Vec::new();
        loop {
            match b.take(1)? {
                [0] => break,
                c => name.extend_from_slice(c),
            }
        }
        let npts = b.count(24)?;
        b.take(npts * 24)?;
        images.push(ImageEntry {
            camera_id,
            q,
            t,
            name: String::from_utf8_lossy(&name).into_owned(),
        });
    }
    Ok((cams, images))
}

/// The frames of a COLMAP model folder (`sparse/0`), images under `<root>/images/`, by name.
pub fn read(root: &Path, model_dir: &Path) -> Result<Frames, SceneError> {
    let (cams, mut images) = if model_dir.join("cameras.bin").is_file() {
        read_binary(model_dir)?
    } else {
        read_text(model_dir)?
    };
    let images_file = model_dir.join(if model_dir.join("images.bin").is_file() {
        "images.bin"
    } else {
        "images.txt"
    });
    let cameras_file = model_dir.join(if model_dir.join("cameras.bin").is_file() {
        "cameras.bin"
    } else {
        "cameras.txt"
    });
    if images.is_empty() {
        return Err(invalid(&images_file, "the model has no images"));
    }
    images.sort_by(|a, b| a.name.cmp(&b.name));
    let mut corrections = Corrections::default();
    let frames = images
        .into_iter()
        .map(|e| {
            let k = *cams.get(&e.camera_id).ok_or_else(|| {
                invalid(
                    &images_file,
                    format!(
                        "image {} names camera {}, which {} does not have",
                        e.name,
                        e.camera_id,
                        cameras_file.display()
                    ),
                )
            })?;
            let [w, x, y, z] = e.q;
            let (rotation, deviation) = pose::rotation_from_quat(DQuat::from_xyzw(x, y, z, w))
                .map_err(|p| invalid(&images_file, format!("image {}: {p}", e.name)))?;
            corrections.add(deviation);
            let camera = Camera {
                intrinsics: k,
                rotation,
                translation: DVec3::from(e.t),
            };
            camera
                .validate()
                .map_err(|p| invalid(&images_file, format!("image {}: {p}", e.name)))?;
            // A name is a path under images/: an absolute one or one climbing out with `..`
            // would read a file outside the dataset.
            let relative = Path::new(&e.name);
            if e.name.is_empty()
                || relative.is_absolute()
                || relative
                    .components()
                    .any(|c| !matches!(c, std::path::Component::Normal(_)))
            {
                return Err(invalid(
                    &images_file,
                    format!("image name '{}' is not a path under images/", e.name),
                ));
            }
            let image_path = root.join("images").join(&e.name);
            let name = image_path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            Ok(FrameRef {
                name,
                image_path,
                camera,
                priors: PriorPaths::default(),
                depth_scale: DEFAULT_DEPTH_SCALE,
            })
        })
        .collect::<Result<_, SceneError>>()?;
    Ok(Frames {
        frames,
        notes: corrections.note().into_iter().collect(),
    })
}

fn quat_of(c: &Camera) -> [f64; 4] {
    let q = DQuat::from_mat3(&c.rotation).normalize();
    [q.w, q.x, q.y, q.z]
}

/// Writes `cameras.txt`, `images.txt`, `points3D.txt` (one camera per view).
pub fn write_text(dir: &Path, dataset: &Dataset) -> Result<(), SceneError> {
    io::create_dir_all(dir)?;
    let mut cams = String::from("# CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]\n");
    let mut imgs = String::from(
        "# IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME\n# POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    for (i, v) in dataset.views.iter().enumerate() {
        let k = v.camera.intrinsics;
        cams += &format!(
            "{} PINHOLE {} {} {:.17} {:.17} {:.17} {:.17}\n",
            i + 1,
            k.width,
            k.height,
            k.fx,
            k.fy,
            k.cx,
            k.cy
        );
        let [qw, qx, qy, qz] = quat_of(&v.camera);
        let t = v.camera.translation;
        imgs += &format!(
            "{} {qw:.17} {qx:.17} {qy:.17} {qz:.17} {:.17} {:.17} {:.17} {} {}.png\n\n",
            i + 1,
            t.x,
            t.y,
            t.z,
            i + 1,
            v.name
        );
    }
    io::write_atomic(&dir.join("cameras.txt"), cams.as_bytes())?;
    io::write_atomic(&dir.join("images.txt"), imgs.as_bytes())?;
    io::write_atomic(
        &dir.join("points3D.txt"),
        b"# POINT3D_ID X Y Z R G B ERROR TRACK[]\n",
    )?;
    Ok(())
}

/// Writes `cameras.bin`, `images.bin`, `points3D.bin` (one camera per view).
pub fn write_binary(dir: &Path, dataset: &Dataset) -> Result<(), SceneError> {
    io::create_dir_all(dir)?;
    let n = dataset.views.len() as u64;
    let (mut cams, mut imgs) = (n.to_le_bytes().to_vec(), n.to_le_bytes().to_vec());
    for (i, v) in dataset.views.iter().enumerate() {
        let k = v.camera.intrinsics;
        let id = (i + 1) as i32;
        cams.extend(id.to_le_bytes());
        cams.extend(1i32.to_le_bytes());
        cams.extend((k.width as u64).to_le_bytes());
        cams.extend((k.height as u64).to_le_bytes());
        for p in [k.fx, k.fy, k.cx, k.cy] {
            cams.extend(p.to_le_bytes());
        }
        imgs.extend(id.to_le_bytes());
        for q in quat_of(&v.camera) {
            imgs.extend(q.to_le_bytes());
        }
        for t in v.camera.translation.to_array() {
            imgs.extend(t.to_le_bytes());
        }
        imgs.extend(id.to_le_bytes());
        imgs.extend(format!("{}.png", v.name).as_bytes());
        imgs.push(0);
        imgs.extend(0u64.to_le_bytes());
    }
    io::write_atomic(&dir.join("cameras.bin"), &cams)?;
    io::write_atomic(&dir.join("images.bin"), &imgs)?;
    io::write_atomic(&dir.join("points3D.bin"), &0u64.to_le_bytes())?;
    Ok(())
}
