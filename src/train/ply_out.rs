//! The trained Gaussians as a standard 3DGS PLY (binary little endian: x y z, nx ny nz, f_dc,
//! f_rest channel-major, opacity, scale, rot wxyz, as the reference viewers read it) plus an
//! int `plane_id` per vertex. A stand-in until `splat::ply` (another helper's) has a writer.

use std::path::Path;

use crate::io::{self, IoError};
use crate::splat::HostGaussians;

pub fn write_gaussians_ply(
    path: &Path,
    g: &HostGaussians,
    plane_ids: &[i32],
) -> Result<(), IoError> {
    let coeffs = g.coeffs();
    let rest = 3 * (coeffs - 1);
    let mut head = String::from("ply\nformat binary_little_endian 1.0\n");
    head += &format!("element vertex {}\n", g.len());
    for p in [
        "x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2",
    ] {
        head += &format!("property float {p}\n");
    }
    for k in 0..rest {
        head += &format!("property float f_rest_{k}\n");
    }
    for p in [
        "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
    ] {
        head += &format!("property float {p}\n");
    }
    head += "property int plane_id\nend_header\n";
    let mut out = head.into_bytes();
    let mut f = |v: f32| out.extend_from_slice(&v.to_le_bytes());
    for i in 0..g.len() {
        g.means[i].iter().for_each(|&v| f(v));
        (0..3).for_each(|_| f(0.0));
        let sh = &g.sh[i * 3 * coeffs..(i + 1) * 3 * coeffs];
        (0..3).for_each(|c| f(sh[c]));
        for c in 0..3 {
            for k in 1..coeffs {
                f(sh[k * 3 + c]);
            }
        }
        f(g.logit_opacities[i]);
        g.log_scales[i].iter().for_each(|&v| f(v));
        g.quats[i].iter().for_each(|&v| f(v));
        f(f32::from_le_bytes(
            plane_ids.get(i).copied().unwrap_or(-1).to_le_bytes(),
        ));
    }
    // (plane_id goes through `f` as its bit pattern, so one closure owns the buffer.)
    io::write_atomic(path, &out)
}
