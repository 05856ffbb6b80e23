//! 3D extents of adjacency lines for display before assembly: the intersection line of the two
//! current planes, limited to where its boundary pixels were seen (the observed end points of
//! every view, back-projected onto the line).

use glam::{DVec2, DVec3};

use super::document::Document;
use crate::init::Adjacency;

pub fn adjacency_segment(doc: &Document, adj: &Adjacency) -> Option<(DVec3, DVec3)> {
    let line = doc.plane(adj.planes[0]).meet(&doc.plane(adj.planes[1]))?;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &adj.observations {
        let obs = doc.init.observation(*r);
        let cam = &doc.dataset.views.get(r.view)?.camera;
        for e in obs.endpoints {
            let (o, ray) = cam.ray_world(DVec2::from(e));
            if let Some(t) = line.param_nearest_ray(o, ray) {
                lo = lo.min(t);
                hi = hi.max(t);
            }
        }
    }
    (lo < hi && hi - lo < 100.0).then(|| (line.at(lo), line.at(hi)))
}
