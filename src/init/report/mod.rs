//! What the initialization reports about itself: `quality` (how well the planes explain the
//! input, no ground truth needed), `gt_report` (against synthetic ground truth) and `overlay`
//! (a picture of each view's initialization).

pub mod gt_report;
pub mod overlay;
pub mod quality;
