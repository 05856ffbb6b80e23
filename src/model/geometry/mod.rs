//! The geometry every stage shares, defined once: the plane type (`Plane`), where a pixel's
//! ray meets a plane, where two and three planes meet, the image of two planes' intersection
//! line (`LineImage`), the pixel-centre convention, and plane frames with polygon area and
//! triangulation. Initialization, training, assembly, evaluation, ground truth and the app all
//! call these, so they agree on every convention and tolerance below.
//!
//! Tolerances (one set, for every caller):
//! - `PARALLEL_EPS`: a ray is parallel to a plane when |n . dir| <= 1e-9 (pixel rays have
//!   camera z = 1, so |dir| >= 1); three planes are dependent when |det| < 1e-9.
//! - `PARALLEL_SIN`: two unit-normal planes have no intersection line when |n_a x n_b| < 1e-6.
//! - `MIN_CROSS`: below |n_i x n_j| = 1e-3 (0.06 degrees) the line's image swings with noise, so
//!   no residual is measured against it.
//! - `MIN_DEPTH_M`: a plane hit nearer than 1 mm along a pixel ray (or behind the camera) is
//!   no hit.

mod frame;
mod line_image;
mod pixel;
mod plane;

pub use frame::{shoelace, PlaneFrame};
pub use line_image::LineImage;
pub use pixel::{pixel_centre, pixel_centre_at, pixel_centre_f32, pixel_centre_of};
pub use plane::{three_plane_point, Line3, Plane};

pub const PARALLEL_EPS: f64 = 1e-9;
pub const PARALLEL_SIN: f64 = 1e-6;
pub const MIN_CROSS: f64 = 1e-3;
pub const MIN_DEPTH_M: f64 = 1e-3;
