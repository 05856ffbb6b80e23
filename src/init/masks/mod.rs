//! The mask path of the segmentation (paper 3.1): views with SAM-like instance masks, whose
//! masks are split by mean shift on the normals (`meanshift`), with normals estimated from
//! depth where the view has none (`normals`); `felzenszwalb` makes stand-in masks for views
//! without them when `InitParams::segmentation` asks for it. `segment` drives it.

pub mod felzenszwalb;
pub mod meanshift;
pub mod normals;
