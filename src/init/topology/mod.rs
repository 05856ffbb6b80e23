//! The shared topology stage: the 2D adjacency graph per view, its boundary pixels B_ij, the
//! image lines l_ij and the corners (`adjacency`).

pub mod adjacency;
