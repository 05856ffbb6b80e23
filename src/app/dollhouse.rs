//! The dollhouse view: the viewport leaves out the splats of every plane whose back faces the
//! orbit camera, so that from outside the room (the demo's default view, above it) the near
//! walls and the ceiling no longer hide the interior, its edges and its corners. A plane
//! n . x + d = 0 has n facing the side it is seen from (`init`, `model::ModelPlane`), so the
//! camera centre c is behind it when n . c + d < 0. The filtering is on the CPU, before upload:
//! it changes only when the camera crosses a plane, and the result is cached per scene and
//! hidden set.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use glam::DVec3;

use super::document::Document;
use super::splat_view::SplatScene;

/// Filtered scenes take generations from here, far above the app's own counter, so that the
/// viewport's upload cache (keyed by generation) never mistakes one for another scene.
static NEXT_GENERATION: AtomicU64 = AtomicU64::new(1 << 62);

/// Per global plane: whether `eye` is on its back side under the document's current planes.
pub fn hidden_planes(doc: &Document, eye: DVec3) -> Vec<bool> {
    doc.planes()
        .iter()
        .map(|p| p.signed_distance(eye) < 0.0)
        .collect()
}

/// Whether `eye` is outside the room the cameras stood in: further from the cameras'
/// centroid than the furthest camera, and by more than half a metre. Where the dollhouse is on
/// by default. (The box of cameras and surfaces was the test before; a capture's first camera
/// often is one of its faces, so a view from there counted as outside by rounding.)
pub fn outside_room(doc: &Document, eye: DVec3) -> bool {
    let centres: Vec<DVec3> = doc
        .dataset
        .views
        .iter()
        .map(|v| v.camera.center())
        .collect();
    if centres.is_empty() {
        return true;
    }
    let centroid = centres.iter().sum::<DVec3>() / centres.len() as f64;
    let reach = centres
        .iter()
        .map(|c| c.distance(centroid))
        .fold(0.0f64, f64::max);
    eye.distance(centroid) > reach + 0.5
}

/// The last filtered scene: what it was made from, so that it is made again only on change.
pub struct DollhouseCache {
    source: u64,
    hidden: Vec<bool>,
    scene: Arc<SplatScene>,
}

/// `scene` less the Gaussians of the `hidden` planes (free Gaussians always stay); `scene`
/// itself when nothing is hidden.
pub fn filtered(
    cache: &mut Option<DollhouseCache>,
    scene: &Arc<SplatScene>,
    hidden: Vec<bool>,
) -> Arc<SplatScene> {
    if !hidden.iter().any(|&h| h) {
        return scene.clone();
    }
    if let Some(c) = cache
        .as_ref()
        .filter(|c| c.source == scene.generation && c.hidden == hidden)
    {
        return c.scene.clone();
    }
    let keep: Vec<usize> = scene
        .plane_ids
        .iter()
        .enumerate()
        .filter(|(_, &p)| p < 0.0 || !hidden.get(p as usize).copied().unwrap_or(false))
        .map(|(g, _)| g)
        .collect();
    let out = Arc::new(SplatScene {
        generation: NEXT_GENERATION.fetch_add(1, Ordering::Relaxed),
        gaussians: scene.gaussians.select(&keep),
        by_plane: scene.by_plane.select(&keep),
        plane_ids: keep.iter().map(|&g| scene.plane_ids[g]).collect(),
    });
    *cache = Some(DollhouseCache {
        source: scene.generation,
        hidden,
        scene: out.clone(),
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::splat::HostGaussians;

    fn scene(plane_ids: &[i32]) -> Arc<SplatScene> {
        let n = plane_ids.len();
        let g = HostGaussians {
            means: (0..n).map(|i| [i as f32, 0.0, 0.0]).collect(),
            quats: vec![[1.0, 0.0, 0.0, 0.0]; n],
            log_scales: vec![[-3.0; 3]; n],
            logit_opacities: vec![0.0; n],
            sh: vec![0.0; n * 3],
            sh_degree: 0,
        };
        Arc::new(SplatScene::new(g, plane_ids, 7))
    }

    #[test]
    fn the_hidden_planes_gaussians_go_and_free_ones_stay() {
        let s = scene(&[0, 1, -1, 1, 0]);
        let mut cache = None;
        let f = filtered(&mut cache, &s, vec![false, true]);
        assert_eq!(f.plane_ids, [0.0, -1.0, 0.0]);
        assert_eq!(
            f.gaussians.means,
            [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [4.0, 0.0, 0.0]]
        );
        assert_eq!(f.by_plane.len(), 3);
        assert_ne!(f.generation, s.generation);
        // The same request is the cached scene; another hidden set is a new one.
        assert!(Arc::ptr_eq(
            &f,
            &filtered(&mut cache, &s, vec![false, true])
        ));
        let g = filtered(&mut cache, &s, vec![true, false]);
        assert_eq!(g.plane_ids, [1.0, -1.0, 1.0]);
        assert_ne!(g.generation, f.generation);
        // Nothing hidden: the scene itself, no copy.
        assert!(Arc::ptr_eq(
            &s,
            &filtered(&mut cache, &s, vec![false, false])
        ));
    }
}
