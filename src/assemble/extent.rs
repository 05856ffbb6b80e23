//! The observed extent of an intersection line: which parameter intervals of the 3D line its
//! adjacency's boundary pixels B_ij cover, over all views, and where its open ends lie.
//!
//! Each view gives spans: its B_ij pixels near the projected line, back-projected onto the
//! line and split where consecutive pixels are further apart than a few pixel footprints (an
//! occluder, or the end). The union of the spans says what was seen. An outer end of the union
//! is not the outermost span end, though: every view's end is off by its segmentation's error,
//! and the maximum of N noisy ends creeps outward as N grows. The end is instead the median of
//! the views' own ends near it (within `end_window_m` of the outermost), counting only ends
//! that a view observed, not ends where the line leaves that view's image.

use glam::DVec2;

use super::AssembleParams;
use crate::init::InitResult;
use crate::model::geometry::{pixel_centre_of, Line3, LineImage, Plane};
use crate::scene::Camera;

/// One view's run of boundary pixels along the line. An end is `free` when the line goes on
/// inside the view's image past it, so the view saw the boundary stop there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    pub lo: f64,
    pub hi: f64,
    pub lo_free: bool,
    pub hi_free: bool,
}

/// Spans of `line`, the intersection of `planes`, in every view that observed the adjacency.
pub fn view_spans(
    line: &Line3,
    planes: [&Plane; 2],
    init: &InitResult,
    cameras: &[Camera],
    adjacency: usize,
    params: &AssembleParams,
) -> Vec<Span> {
    let mut spans = Vec::new();
    for &r in &init.adjacencies[adjacency].observations {
        let camera = &cameras[r.view];
        let Some(l) = LineImage::of_planes(camera, planes[0], planes[1]) else {
            continue;
        };
        let along = l.direction();
        let back = |c: DVec2| {
            let (o, d) = camera.ray_world(c);
            line.param_nearest_ray(o, d)
        };
        let mut samples: Vec<(f64, f64)> = init
            .observation(r)
            .boundary
            .iter()
            .filter_map(|&p| {
                let c = pixel_centre_of(p);
                if l.distance_to(c).abs() > params.extent_max_dist_px {
                    return None;
                }
                let t = back(c)?;
                let step = (back(c + along)? - t).abs();
                Some((t, step))
            })
            .collect();
        samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        // The line is seen past t when a point a few pixel footprints beyond projects inside
        // the image, in front of the camera.
        let (w, h) = (
            camera.intrinsics.width as f64,
            camera.intrinsics.height as f64,
        );
        let margin = params.extent_gap_px;
        let inside = |t: f64| {
            camera.project(line.at(t)).is_some_and(|(q, _)| {
                q.x >= margin && q.y >= margin && q.x <= w - margin && q.y <= h - margin
            })
        };
        let mut start: Option<(f64, f64)> = None;
        for k in 0..samples.len() {
            let (t, step) = samples[k];
            let (s, s_step) = *start.get_or_insert((t, step));
            let split = samples
                .get(k + 1)
                .is_none_or(|&(tn, sn)| tn - t > params.extent_gap_px * step.max(sn));
            if split {
                spans.push(Span {
                    lo: s,
                    hi: t,
                    lo_free: inside(s - params.extent_gap_px * s_step),
                    hi_free: inside(t + params.extent_gap_px * step),
                });
                start = None;
            }
        }
    }
    spans
}

/// The observed intervals of the line: the union of the spans, each outer end moved to the
/// median of the free span ends within `window` of it (see the module note).
pub fn robust_extent(spans: &[Span], window: f64) -> Vec<(f64, f64)> {
    let union = merge_intervals(spans.iter().map(|s| (s.lo, s.hi)).collect());
    union
        .into_iter()
        .filter_map(|(a, b)| {
            let members: Vec<&Span> = spans.iter().filter(|s| s.lo >= a && s.hi <= b).collect();
            let hi = robust_end(&members, b, window, |s| (s.hi, s.hi_free), 1.0);
            let lo = robust_end(&members, a, window, |s| (s.lo, s.lo_free), -1.0);
            (hi > lo).then_some((lo, hi))
        })
        .collect()
}

/// One outer end: `sign` +1 for the upper end, -1 for the lower. Spans cut by the image border
/// are evidence that the line goes at least that far, so the end never retreats past them.
fn robust_end(
    members: &[&Span],
    outer: f64,
    window: f64,
    end: impl Fn(&Span) -> (f64, bool),
    sign: f64,
) -> f64 {
    let mut free: Vec<f64> = Vec::new();
    let mut cut_reach = f64::NEG_INFINITY;
    for s in members {
        let (t, is_free) = end(s);
        if is_free {
            free.push(sign * t);
        } else {
            cut_reach = cut_reach.max(sign * t);
        }
    }
    let Some(far) = free.iter().copied().reduce(f64::max) else {
        return outer;
    };
    let mut near: Vec<f64> = free.into_iter().filter(|&t| t >= far - window).collect();
    near.sort_by(f64::total_cmp);
    let n = near.len();
    let median = if n % 2 == 1 {
        near[n / 2]
    } else {
        0.5 * (near[n / 2 - 1] + near[n / 2])
    };
    sign * median.max(cut_reach)
}

pub fn merge_intervals(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (a, b) in v {
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

/// The parts of `intervals` inside [lo, hi].
pub fn covered(intervals: &[(f64, f64)], lo: f64, hi: f64) -> Vec<(f64, f64)> {
    intervals
        .iter()
        .filter_map(|&(a, b)| {
            let (a, b) = (a.max(lo), b.min(hi));
            (b > a).then_some((a, b))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn span(lo: f64, hi: f64) -> Span {
        Span {
            lo,
            hi,
            lo_free: true,
            hi_free: true,
        }
    }

    #[test]
    fn an_outlying_view_does_not_move_the_end() {
        let mut spans: Vec<Span> = (0..9).map(|k| span(0.0, 1.0 + 0.001 * k as f64)).collect();
        spans.push(span(0.0, 1.06));
        let e = robust_extent(&spans, 0.1);
        assert_eq!(e.len(), 1);
        assert!((e[0].1 - 1.0045).abs() < 1e-9, "{e:?}");
        assert!(e[0].0.abs() < 1e-12);
    }

    #[test]
    fn ends_cut_by_the_image_border_are_not_end_observations() {
        // One view saw the true end at 1.0; two views' spans stop at 0.95 where the line
        // leaves their images, and one sees past the end through noise to 1.08.
        let mut cut = span(0.0, 0.95);
        cut.hi_free = false;
        let spans = [span(0.0, 1.0), cut, cut, span(0.5, 1.02), span(0.5, 1.08)];
        let e = robust_extent(&spans, 0.1);
        assert!((e[0].1 - 1.02).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn a_border_cut_span_reaching_further_keeps_its_reach() {
        let mut cut = span(0.0, 1.5);
        cut.hi_free = false;
        let e = robust_extent(&[span(0.0, 1.0), cut], 0.1);
        assert!((e[0].1 - 1.5).abs() < 1e-12, "{e:?}");
    }

    #[test]
    fn separate_pieces_stay_separate() {
        let e = robust_extent(&[span(0.0, 1.0), span(2.0, 3.0), span(2.1, 3.01)], 0.1);
        assert_eq!(e.len(), 2);
        assert!((e[1].0 - 2.05).abs() < 1e-9, "{e:?}");
    }
}
