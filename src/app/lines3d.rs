//! 3D extents of adjacency lines for display before assembly: the intersection line of the two
//! current planes, limited to where its boundary pixels were seen (the observed end points of
//! every view, back-projected onto the line).

use glam::{DVec2, DVec3};

use super::document::Document;
use crate::init::Adjacency;
use crate::model::geometry::two_plane_line;

/// The closest point of the line (p, d) to the ray (o, r), as a parameter along the line.
fn line_param_of_ray(p: DVec3, d: DVec3, o: DVec3, r: DVec3) -> Option<f64> {
    let r = r.normalize();
    let w = p - o;
    let (b, dd, e) = (d.dot(r), d.dot(w), r.dot(w));
    let denom = 1.0 - b * b;
    (denom.abs() > 1e-9).then(|| (b * e - dd) / denom)
}

pub fn adjacency_segment(doc: &Document, adj: &Adjacency) -> Option<(DVec3, DVec3)> {
    let (a, b) = (
        &doc.init.planes[adj.planes[0]],
        &doc.init.planes[adj.planes[1]],
    );
    let (p, d) = two_plane_line((DVec3::from(a.normal), a.d), (DVec3::from(b.normal), b.d))?;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &adj.observations {
        let obs = doc.init.observation(*r);
        let cam = &doc.dataset.views.get(r.view)?.camera;
        for e in obs.endpoints {
            let (o, ray) = cam.ray_world(DVec2::from(e));
            if let Some(t) = line_param_of_ray(p, d, o, ray) {
                lo = lo.min(t);
                hi = hi.max(t);
            }
        }
    }
    (lo < hi && hi - lo < 100.0).then(|| (p + d * lo, p + d * hi))
}
