//! Resumable checkpoints: `TOPOGSCK`, a little-endian u64 header length, a JSON header
//! (configuration, iteration, planes, plane ids, plane Adam state, training's pose corrections
//! where it learns them), then the Gaussians and
//! their Adam moments as raw little-endian f32 in a fixed order. Binary because a JSON array of
//! a million Gaussians' SH would be ten times larger and slower to parse.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::adam::{Adam, Adam64};
use super::planes::PlaneState;
use super::trainer::GaussAdam;
use super::{TrainConfig, TrainError, Trainer};
use crate::gpu::GpuContext;
use crate::init::InitResult;
use crate::io;
use crate::scene::Dataset;
use crate::splat::{sh_coeffs, HostGaussians};

const MAGIC: &[u8; 8] = b"TOPOGSCK";
const VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct Header {
    version: u32,
    config: TrainConfig,
    iteration: u32,
    count: usize,
    sh_degree: u32,
    planes: Vec<PlaneState>,
    plane_ids: Vec<i32>,
    plane_adam: Adam64,
    /// Training's pose corrections (empty without pose refinement; absent in older files).
    #[serde(default)]
    poses: Vec<super::poses::ViewPose>,
}

fn bad(path: &Path, problem: impl Into<String>) -> TrainError {
    TrainError::Checkpoint {
        path: io::show(path),
        problem: problem.into(),
    }
}

/// What a checkpoint's header says, read without the Gaussians (to check a project's
/// checkpoint against its initialization when it opens).
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointInfo {
    pub iteration: u32,
    pub iters: u32,
    pub gaussians: usize,
    pub planes: usize,
}

fn header<'a>(bytes: &'a [u8], path: &Path) -> Result<(Header, &'a [u8]), TrainError> {
    if bytes.get(..8) != Some(MAGIC.as_slice()) {
        return Err(bad(path, "missing the TOPOGSCK signature"));
    }
    if bytes.len() < 16 {
        return Err(bad(path, "truncated header"));
    }
    let hl = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
    let end = usize::try_from(hl)
        .ok()
        .and_then(|hl| hl.checked_add(16))
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| bad(path, "truncated header"))?;
    let h: Header =
        serde_json::from_slice(&bytes[16..end]).map_err(|e| bad(path, e.to_string()))?;
    if h.version != VERSION {
        return Err(bad(
            path,
            format!("version {}, this build reads {VERSION}", h.version),
        ));
    }
    Ok((h, &bytes[end..]))
}

/// Reads a checkpoint's header; `path` only names it in errors.
pub fn checkpoint_info(bytes: &[u8], path: &Path) -> Result<CheckpointInfo, TrainError> {
    let (h, _) = header(bytes, path)?;
    Ok(info_of(&h))
}

fn info_of(h: &Header) -> CheckpointInfo {
    CheckpointInfo {
        iteration: h.iteration,
        iters: h.config.iters,
        gaussians: h.count,
        planes: h.planes.len(),
    }
}

/// Floats per Gaussian in each body section, in file order: the Gaussians' means, quats,
/// log-scales, logit opacities and SH, then each one's Adam m and v.
fn section_widths(sh_degree: u32) -> [usize; 15] {
    let k = 3 * sh_coeffs(sh_degree);
    [3, 4, 3, 1, k, 3, 3, 4, 4, 3, 3, 1, 1, k, k]
}

/// Everything in the header that the trainer later indexes by, checked against itself and
/// the `planes` global planes of the initialization it is resumed for.
fn check_header(h: &Header, path: &Path, planes: usize) -> Result<(), TrainError> {
    if h.planes.len() != planes {
        return Err(bad(
            path,
            format!(
                "written for another initialization ({} planes, this one has {planes})",
                h.planes.len()
            ),
        ));
    }
    if h.plane_ids.len() != h.count {
        return Err(bad(
            path,
            format!("{} plane ids for {} Gaussians", h.plane_ids.len(), h.count),
        ));
    }
    if h.sh_degree > 3 {
        return Err(bad(path, format!("SH degree {} (at most 3)", h.sh_degree)));
    }
    if let Some((g, id)) = h
        .plane_ids
        .iter()
        .enumerate()
        .find(|(_, &id)| id < -1 || id >= 0 && id as usize >= planes)
    {
        return Err(bad(
            path,
            format!("plane_ids[{g}] is {id}, there are {planes} planes"),
        ));
    }
    for (i, p) in h.planes.iter().enumerate() {
        let finite = p.plane.is_finite();
        if p.id != i || !finite || p.merged_into.is_some_and(|m| m >= planes) {
            return Err(bad(
                path,
                format!("planes[{i}] has a wrong id, a non-finite number or a merge into no plane"),
            ));
        }
    }
    let adam_len = 4 * planes;
    if h.plane_adam.m.len() != adam_len || h.plane_adam.v.len() != adam_len {
        return Err(bad(
            path,
            format!(
                "plane_adam holds {} and {} moments, expected {adam_len}",
                h.plane_adam.m.len(),
                h.plane_adam.v.len()
            ),
        ));
    }
    let moments_ok = h.plane_adam.m.iter().all(|x| x.is_finite())
        && h.plane_adam.v.iter().all(|x| x.is_finite() && *x >= 0.0);
    if !moments_ok {
        return Err(bad(
            path,
            "plane_adam holds a non-finite or negative moment",
        ));
    }
    Ok(())
}

/// The body as its 15 sections of floats, after checking its size and that every value is
/// finite (and every second moment non-negative): a flipped bit in an exponent would
/// otherwise resume training on NaN.
fn body_sections(h: &Header, blob: &[u8], path: &Path) -> Result<Vec<Vec<f32>>, TrainError> {
    let n = h.count;
    let widths = section_widths(h.sh_degree);
    let need = widths
        .iter()
        .sum::<usize>()
        .checked_mul(n)
        .and_then(|x| x.checked_mul(4))
        .ok_or_else(|| bad(path, format!("{n} Gaussians is not a plausible count")))?;
    if blob.len() != need {
        return Err(bad(
            path,
            format!("{} data bytes, expected {need}", blob.len()),
        ));
    }
    let mut off = 0;
    let mut out = Vec::with_capacity(widths.len());
    for (s, &w) in widths.iter().enumerate() {
        let bytes = &blob[off..off + 4 * w * n];
        off += 4 * w * n;
        let vals: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        // Sections 6, 8, ... are the second moments v.
        let second_moment = s >= 5 && (s - 5) % 2 == 1;
        if let Some(i) = vals
            .iter()
            .position(|v| !v.is_finite() || second_moment && *v < 0.0)
        {
            return Err(bad(
                path,
                format!(
                    "body section {s} value {i} is {}, not a usable number",
                    vals[i]
                ),
            ));
        }
        out.push(vals);
    }
    Ok(out)
}

/// Checks a whole checkpoint, header and body, for an initialization of `planes` global
/// planes, without a GPU (a project checks the checkpoint it holds when it opens).
pub fn validate_checkpoint(
    bytes: &[u8],
    path: &Path,
    planes: usize,
) -> Result<CheckpointInfo, TrainError> {
    let (h, blob) = header(bytes, path)?;
    check_header(&h, path, planes)?;
    body_sections(&h, blob, path)?;
    Ok(info_of(&h))
}

/// Training's pose corrections, where the checkpoint has them: one per view, finite.
fn check_poses(
    poses: &[super::poses::ViewPose],
    views: usize,
    path: &Path,
) -> Result<(), TrainError> {
    if poses.is_empty() {
        return Ok(());
    }
    if poses.len() != views {
        return Err(bad(
            path,
            format!(
                "has pose corrections for {} views, the dataset has {views}",
                poses.len()
            ),
        ));
    }
    for p in poses {
        if !p.turn.iter().chain(&p.shift).all(|x| x.is_finite()) {
            return Err(bad(
                path,
                format!("view {}'s pose correction is not finite", p.view),
            ));
        }
    }
    Ok(())
}

impl Trainer {
    /// Writes a checkpoint atomically.
    pub fn save(&self, path: &Path) -> Result<(), TrainError> {
        let out = self.checkpoint_bytes().map_err(|e| bad(path, e))?;
        io::write_atomic(path, &out)?;
        Ok(())
    }

    /// The checkpoint [`Trainer::save`] writes, in memory (the app's trainer thread hands it
    /// to a project save).
    pub fn checkpoint_bytes(&self) -> Result<Vec<u8>, String> {
        let h = Header {
            version: VERSION,
            config: self.config.clone(),
            iteration: self.iteration,
            count: self.host.len(),
            sh_degree: self.host.sh_degree,
            planes: self.planes.clone(),
            plane_ids: self.plane_ids.clone(),
            plane_adam: self.plane_adam.clone(),
            poses: self.poses.clone(),
        };
        let json = serde_json::to_vec(&h).map_err(|e| e.to_string())?;
        let mut out = Vec::new();
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(json.len() as u64).to_le_bytes());
        out.extend_from_slice(&json);
        let g = &self.host;
        let a = &self.adam;
        let sections: [&[f32]; 15] = [
            bytemuck::cast_slice(&g.means),
            bytemuck::cast_slice(&g.quats),
            bytemuck::cast_slice(&g.log_scales),
            &g.logit_opacities,
            &g.sh,
            &a.means.m,
            &a.means.v,
            &a.quats.m,
            &a.quats.v,
            &a.scales.m,
            &a.scales.v,
            &a.opacity.m,
            &a.opacity.v,
            &a.sh.m,
            &a.sh.v,
        ];
        for s in sections {
            for v in s {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        Ok(out)
    }

    /// Resumes from a checkpoint written by [`Trainer::save`] for the same dataset and init.
    pub fn load(
        ctx: impl Into<Option<GpuContext>>,
        dataset: &Dataset,
        init: &InitResult,
        path: &Path,
    ) -> Result<Trainer, TrainError> {
        let bytes = std::fs::read(path).map_err(|e| bad(path, e.to_string()))?;
        Trainer::from_checkpoint(ctx, dataset, init, &bytes, path)
    }

    /// Resumes from checkpoint bytes; `path` only names them in errors.
    pub fn from_checkpoint(
        ctx: impl Into<Option<GpuContext>>,
        dataset: &Dataset,
        init: &InitResult,
        bytes: &[u8],
        path: &Path,
    ) -> Result<Trainer, TrainError> {
        let (h, blob) = header(bytes, path)?;
        check_header(&h, path, init.planes.len())?;
        check_poses(&h.poses, dataset.views.len(), path)?;
        let k = 3 * sh_coeffs(h.sh_degree);
        let mut sections = body_sections(&h, blob, path)?.into_iter();
        let mut take = |_w: usize| sections.next().unwrap_or_default();
        let host = HostGaussians {
            means: bytemuck::cast_slice(&take(3)).to_vec(),
            quats: bytemuck::cast_slice(&take(4)).to_vec(),
            log_scales: bytemuck::cast_slice(&take(3)).to_vec(),
            logit_opacities: take(1),
            sh: take(k),
            sh_degree: h.sh_degree,
        };
        let mut moments = |w: usize| Adam {
            width: w,
            m: take(w),
            v: take(w),
            touched: w,
        };
        let adam = GaussAdam {
            means: moments(3),
            quats: moments(4),
            scales: moments(3),
            opacity: moments(1),
            sh: moments(k),
        };
        let mut t = Trainer::new(ctx, dataset, init, h.config)?;
        t.host = host;
        t.adam = adam;
        t.plane_ids = h.plane_ids;
        t.planes = h.planes;
        t.plane_adam = h.plane_adam;
        t.set_poses(h.poses);
        t.iteration = h.iteration;
        t.rebuild_buffers();
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::poses::ViewPose;

    #[test]
    fn pose_corrections_must_match_the_views_and_be_finite() {
        let path = Path::new("ck.bin");
        assert!(
            check_poses(&[], 3, path).is_ok(),
            "none: training learned no poses"
        );
        let poses: Vec<ViewPose> = (0..3).map(ViewPose::new).collect();
        assert!(check_poses(&poses, 3, path).is_ok());
        let e = check_poses(&poses, 4, path).unwrap_err().to_string();
        assert!(
            e.contains("ck.bin") && e.contains("3 views, the dataset has 4"),
            "{e}"
        );
        let mut bad_pose = poses.clone();
        bad_pose[1].shift[2] = f64::NAN;
        let e = check_poses(&bad_pose, 3, path).unwrap_err().to_string();
        assert!(e.contains("view 1's pose correction is not finite"), "{e}");
    }
}
