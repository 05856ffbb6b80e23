//! Views and datasets: what every later stage reads. Loading from disk dispatches to the
//! format loaders, then reads priors and ground truth and validates sizes.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::PathBuf;

use image::RgbImage;

use super::Camera;
use crate::model::mesh::PlaneMesh;
use crate::model::StructuredModel;

/// One input photo with its camera and the optional priors matched to it by file stem.
#[derive(Clone, Debug)]
pub struct View {
    /// File stem of the image, used to match priors and name outputs.
    pub name: String,
    pub image_path: Option<PathBuf>,
    pub camera: Camera,
    pub image: RgbImage,
    /// Depth prior in metres, row-major, 0 where unknown.
    pub depth: Option<Vec<f32>>,
    /// Normal prior in the camera frame (OpenCV axes), unit length, zero where unknown.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Instance labels of a SAM-like segmenter, 0 where unlabelled.
    pub mask: Option<Vec<u16>>,
}

/// The file in `gt/` that says what the views observe of the ground truth.
pub const OBSERVED_FILE: &str = "observed.json";
/// The file in `gt/` with the views' true cameras, in the views' order.
pub const CAMERAS_FILE: &str = "cameras.json";

/// Exact geometry of a synthetic scene, or whatever `gt/` holds for a real one.
#[derive(Clone, Debug)]
pub struct GroundTruth {
    pub model: StructuredModel,
    pub mesh: Option<PlaneMesh>,
    /// Per view (same order as `Dataset::views`), the model plane id per pixel, -1 for none.
    pub plane_ids: Vec<Option<Vec<i32>>>,
    /// What the views observe of `model` (`gt/observed.json`); None for a dataset written
    /// before it existed, which evaluation then scores against all of the truth.
    pub observed: Option<super::Observed>,
    /// The views' true cameras (`gt/cameras.json`), where the dataset's poses are not exact
    /// (a synthetic room with `priors.pose_noise_deg`): what pose refinement is scored against.
    pub cameras: Option<Vec<super::Camera>>,
}

#[derive(Clone, Debug)]
pub struct Dataset {
    pub name: String,
    /// The folder it was read from; None for a dataset generated in memory.
    pub root: Option<PathBuf>,
    pub views: Vec<View>,
    pub gt: Option<GroundTruth>,
    /// What the loader did that the user should hear about, one line each: rotations made
    /// exact, frames skipped, defaults assumed. `topogs info` prints them.
    pub notes: Vec<String>,
}

impl Dataset {
    /// The built-in demo room, generated in memory.
    pub fn demo() -> Result<Dataset, super::SceneError> {
        super::synthetic::generate(
            &super::synthetic::SceneSpec::builtin("demo_room").expect("demo spec is built in"),
        )
    }
}

/// A frame as a format loader describes it, before its image and priors are read.
#[derive(Clone, Debug)]
pub struct FrameRef {
    pub name: String,
    pub image_path: PathBuf,
    pub camera: super::Camera,
    pub priors: super::priors::PriorPaths,
    /// Metres per unit of a 16-bit depth PNG.
    pub depth_scale: f64,
}

/// What a format loader read: its frames in order and its notes for `Dataset::notes`.
#[derive(Clone, Debug, Default)]
pub struct Frames {
    pub frames: Vec<FrameRef>,
    pub notes: Vec<String>,
}

/// The on-disk layouts `Dataset::load` reads, in the order it tries them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    Nerfstudio,
    Colmap,
    ThreeDMatch,
}

impl Layout {
    /// Which layout a folder holds, if any; the one test both `load` and `topogs info` use.
    pub fn detect(root: &Path) -> Option<Layout> {
        if root.join("transforms.json").is_file() {
            Some(Layout::Nerfstudio)
        } else if root.join("sparse").join("0").is_dir() {
            Some(Layout::Colmap)
        } else if threedmatch::is_layout(root) {
            Some(Layout::ThreeDMatch)
        } else {
            None
        }
    }

    pub fn describe(self) -> &'static str {
        match self {
            Layout::Nerfstudio => "nerfstudio transforms.json",
            Layout::Colmap => "COLMAP sparse/0",
            Layout::ThreeDMatch => "3DMatch / 7-Scenes (frame-*.color, .depth.png, .pose.txt)",
        }
    }
}

use std::path::Path;

use rayon::prelude::*;

use super::{colmap, invalid, nerfstudio, priors, threedmatch, SceneError};
use crate::io;
use crate::model::geometry::pixel_centre_at;

const NOT_A_DATASET: &str = "not a dataset: expected transforms.json (nerfstudio), sparse/0/ \
     (COLMAP) or frame-XXXXXX.color.png with .pose.txt (3DMatch / 7-Scenes) in this folder";

/// Refuse images whose decoded size would exhaust memory before trying to decode them.
pub const MAX_PIXELS: usize = 64 << 20;

impl Dataset {
    /// `demo` or another built-in scene name or a generated room `random:SEED` (generated in
    /// memory, unless a folder of that name exists), a scene spec `.json` (generated in memory), or a dataset folder
    /// (nerfstudio `transforms.json`, COLMAP `sparse/0`, or 3DMatch / 7-Scenes).
    pub fn open(arg: &str) -> Result<Dataset, SceneError> {
        if arg == "demo" {
            return Dataset::demo();
        }
        let path = Path::new(arg);
        if !path.exists() {
            if let Some(spec) = super::synthetic::SceneSpec::builtin(arg) {
                return super::synthetic::generate(&spec);
            }
            if super::synthetic::parse_random(arg).is_some() {
                let spec = super::synthetic::SceneSpec::resolve(arg)?;
                return super::synthetic::generate(&spec);
            }
        }
        if path.is_file() && path.extension().is_some_and(|e| e == "json") {
            if path.file_name().is_some_and(|n| n == "transforms.json") {
                return Dataset::load(path.parent().unwrap_or(Path::new(".")));
            }
            let spec = super::synthetic::SceneSpec::load(path)?;
            return super::synthetic::generate(&spec);
        }
        Dataset::load(path)
    }

    /// Reads a dataset folder, its priors and its `gt/` if present, validating sizes and poses.
    pub fn load(root: &Path) -> Result<Dataset, SceneError> {
        if !root.is_dir() {
            return Err(invalid(root, "no such dataset folder"));
        }
        let Frames { frames, notes } = match Layout::detect(root) {
            Some(Layout::Nerfstudio) => nerfstudio::read(&root.join("transforms.json"))?,
            Some(Layout::Colmap) => colmap::read(root, &root.join("sparse").join("0"))?,
            Some(Layout::ThreeDMatch) => threedmatch::read(root)?,
            None => return Err(invalid(root, NOT_A_DATASET)),
        };
        let views: Vec<View> = frames
            .into_par_iter()
            .map(|f| load_view(root, f))
            .collect::<Result<_, _>>()?;
        let gt = load_gt(root, &views)?;
        let name = root
            .canonicalize()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "dataset".into());
        Ok(Dataset {
            name,
            root: Some(root.to_path_buf()),
            views,
            gt,
            notes,
        })
    }

    /// Writes the dataset as a folder that `load` reads back: `transforms.json`, `images/`,
    /// priors by stem, and `gt/` when ground truth is present.
    pub fn save(&self, root: &Path) -> Result<(), SceneError> {
        io::create_dir_all(&root.join("images"))?;
        self.views
            .par_iter()
            .try_for_each(|v| -> Result<(), SceneError> {
                let (w, h) = v.image.dimensions();
                io::write_rgb8_png(
                    &root.join("images").join(format!("{}.png", v.name)),
                    w,
                    h,
                    v.image.as_raw(),
                )?;
                priors::write_view_priors(root, v)
            })?;
        nerfstudio::write(&root.join("transforms.json"), self)?;
        if let Some(gt) = &self.gt {
            let g = root.join("gt");
            io::create_dir_all(&g.join("planes"))?;
            gt.model.save(&g.join("model.json"))?;
            if let Some(mesh) = &gt.mesh {
                mesh.save_ply(&g.join("mesh.ply"))?;
            }
            if let Some(observed) = &gt.observed {
                observed.save(&g.join(OBSERVED_FILE))?;
            }
            if let Some(cameras) = &gt.cameras {
                io::write_json_atomic(&g.join(CAMERAS_FILE), cameras)?;
            }
            for (v, ids) in self.views.iter().zip(&gt.plane_ids) {
                if let Some(ids) = ids {
                    // Stored as id + 1 so that 0 can mean "no surface".
                    let px: Vec<u16> = ids
                        .iter()
                        .map(|&p| (p + 1).clamp(0, 65535) as u16)
                        .collect();
                    let (w, h) = v.image.dimensions();
                    io::write_gray16_png(
                        &g.join("planes").join(format!("{}.png", v.name)),
                        w,
                        h,
                        &px,
                    )?;
                }
            }
        }
        Ok(())
    }

    /// The keyframes `rule` picks of the views (`scene::keyframes`), and the dataset reduced
    /// to them: views, their ground-truth plane ids and true cameras. The observed truth stays
    /// the whole sequence's, so scores with and without selection are against one truth.
    pub fn select_keyframes(
        &mut self,
        rule: super::keyframes::KeyframeRule,
    ) -> super::keyframes::KeyframeSelection {
        let views: Vec<super::keyframes::KeyframeView> = self
            .views
            .iter()
            .map(|v| super::keyframes::KeyframeView {
                camera: v.camera,
                depth: v.depth.as_deref(),
            })
            .collect();
        let sel = super::keyframes::select(&views, rule);
        sel.retain(&mut self.views);
        if let Some(gt) = &mut self.gt {
            if gt.plane_ids.len() == sel.views {
                sel.retain(&mut gt.plane_ids);
            }
            if let Some(c) = &mut gt.cameras {
                if c.len() == sel.views {
                    sel.retain(c);
                }
            }
        }
        self.notes.push(sel.describe());
        sel
    }

    /// World points of every `step`-th pixel of each view's depth prior (where it has depth),
    /// through the views' cameras: what the views see, sampled.
    pub fn depth_points(&self, step: usize) -> impl Iterator<Item = glam::DVec3> + '_ {
        self.views.iter().flat_map(move |v| {
            let w = v.camera.intrinsics.width as usize;
            v.depth.iter().flat_map(move |d| {
                d.iter()
                    .enumerate()
                    .step_by(step.max(1))
                    .filter(|(_, z)| z.is_finite() && **z > 0.0)
                    .map(move |(i, z)| {
                        let (o, dir) = v.camera.ray_world(pixel_centre_at(i, w));
                        o + dir * *z as f64
                    })
            })
        })
    }

    /// Axis-aligned bounds of the camera centres and, when present, the ground-truth geometry.
    pub fn bounds(&self) -> (glam::DVec3, glam::DVec3) {
        let mut lo = glam::DVec3::splat(f64::INFINITY);
        let mut hi = glam::DVec3::splat(f64::NEG_INFINITY);
        let mut add = |p: glam::DVec3| {
            lo = lo.min(p);
            hi = hi.max(p);
        };
        for v in &self.views {
            add(v.camera.center());
        }
        // Depth priors reach the surfaces the cameras see.
        self.depth_points(97).for_each(&mut add);
        if let Some(gt) = &self.gt {
            for v in &gt.model.vertices {
                add(v.position.into());
            }
        }
        (lo, hi)
    }
}

fn load_view(root: &Path, f: FrameRef) -> Result<View, SceneError> {
    let k = f.camera.intrinsics;
    if k.pixel_count() > MAX_PIXELS {
        return Err(invalid(
            &f.image_path,
            format!(
                "{}x{} is too large (limit {} pixels)",
                k.width, k.height, MAX_PIXELS
            ),
        ));
    }
    if !f.image_path.is_file() {
        return Err(invalid(&f.image_path, "image file is missing"));
    }
    let image = io::read_rgb8(&f.image_path)?;
    if image.dimensions() != (k.width, k.height) {
        return Err(invalid(
            &f.image_path,
            format!(
                "expected {}x{} (from the camera intrinsics), found {}x{}",
                k.width,
                k.height,
                image.width(),
                image.height()
            ),
        ));
    }
    let size = (k.width, k.height);
    let p = priors::PriorPaths::find(root, &f.name, f.priors);
    Ok(View {
        depth: p
            .depth
            .as_deref()
            .map(|p| priors::read_depth(p, size, f.depth_scale))
            .transpose()?,
        normals: p
            .normals
            .as_deref()
            .map(|p| priors::read_normals(p, size))
            .transpose()?,
        mask: p
            .mask
            .as_deref()
            .map(|p| priors::read_mask(p, size))
            .transpose()?,
        name: f.name,
        image_path: Some(f.image_path),
        camera: f.camera,
        image,
    })
}

fn load_gt(root: &Path, views: &[View]) -> Result<Option<GroundTruth>, SceneError> {
    let g = root.join("gt");
    let model_path = g.join("model.json");
    if !model_path.is_file() {
        return Ok(None);
    }
    let model = StructuredModel::load(&model_path)?;
    let mesh_path = g.join("mesh.ply");
    let mesh = if mesh_path.is_file() {
        Some(PlaneMesh::load_ply(&mesh_path)?)
    } else {
        None
    };
    let plane_ids = views
        .iter()
        .map(|v| {
            let p = g.join("planes").join(format!("{}.png", v.name));
            if !p.is_file() {
                return Ok(None);
            }
            let (w, h, px) = io::read_gray16(&p)?;
            if (w, h) != v.image.dimensions() {
                return Err(invalid(
                    &p,
                    format!(
                        "plane-id image is {w}x{h}, its view is {}x{}",
                        v.image.width(),
                        v.image.height()
                    ),
                ));
            }
            Ok(Some(px.into_iter().map(|x| x as i32 - 1).collect()))
        })
        .collect::<Result<_, SceneError>>()?;
    let observed_path = g.join(OBSERVED_FILE);
    let observed = if observed_path.is_file() {
        Some(super::Observed::load(&observed_path)?)
    } else {
        None
    };
    let cameras_path = g.join(CAMERAS_FILE);
    let cameras = if cameras_path.is_file() {
        let cameras: Vec<super::Camera> = io::read_json(&cameras_path)?;
        if cameras.len() != views.len() {
            return Err(invalid(
                &cameras_path,
                format!("has {} cameras for {} views", cameras.len(), views.len()),
            ));
        }
        if let Some((i, e)) = cameras
            .iter()
            .enumerate()
            .find_map(|(i, c)| c.validate().err().map(|e| (i, e)))
        {
            return Err(invalid(&cameras_path, format!("camera {i}: {e}")));
        }
        Some(cameras)
    } else {
        None
    };
    Ok(Some(GroundTruth {
        model,
        mesh,
        plane_ids,
        observed,
        cameras,
    }))
}
