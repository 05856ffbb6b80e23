//! The named bindings of every splat stage, one table per file in `shaders/`: every bind group
//! the rasterizer makes names its bindings from here, and the test below holds each table
//! against its stage's WGSL both ways (nothing missing, nothing extra, the same index), so a
//! binding renumbered on one side is caught before it binds the wrong buffer.

use crate::gpu::layout::bindings;

bindings! {
    /// `shaders/project.wgsl`.
    pub(crate) mod project {
        FRAME: frame = 0,
        MEANS: means = 1,
        QUATS: quats = 2,
        LOG_SCALES: log_scales = 3,
        LOGIT_OPACITIES: logit_opacities = 4,
        SH: sh = 5,
        FEATURE_NORMALS: feature_normals = 6,
        PROJECTED: projected = 7,
        TILES_HIT: tiles_hit = 8,
    }
}

bindings! {
    /// `shaders/prepare.wgsl`: the depth sort's keys.
    pub(crate) mod prepare {
        FRAME: frame = 0,
        PROJECTED: projected = 1,
        TILES_HIT: tiles_hit = 2,
        KEYS: keys = 3,
        VALS: vals = 4,
    }
}

bindings! {
    /// `shaders/emit.wgsl`: tile counts in depth order, and the (tile, Gaussian) pairs.
    pub(crate) mod emit {
        FRAME: frame = 0,
        PROJECTED: projected = 1,
        TILES_HIT: tiles_hit = 2,
        GLOBAL_FROM_DEPTH_RANK: global_from_depth_rank = 3,
        HITS_IN_DEPTH_ORDER: hits_in_depth_order = 4,
        ISECT_TILES: isect_tiles = 5,
        ISECT_GAUSSIANS: isect_gaussians = 6,
    }
}

bindings! {
    /// `shaders/tile_ranges.wgsl`.
    pub(crate) mod tile_ranges {
        FRAME: frame = 0,
        ISECT_TILES: isect_tiles = 1,
        TILE_RANGES: tile_ranges = 2,
    }
}

bindings! {
    /// What both tile passes bind, at the same indices (`slicing::tile_pass` binds them for
    /// either); `shaders/rasterize.wgsl` binds only these.
    pub(crate) mod tile {
        FRAME: frame = 0,
        TILE_RANGES: tile_ranges = 1,
        ISECT_GAUSSIANS: isect_gaussians = 2,
        PROJECTED: projected = 3,
        IMAGE: image = 4,
        RASTER_STATE: raster_state = 5,
    }
}

bindings! {
    /// `shaders/rasterize_backward.wgsl` beyond the `tile` bindings.
    pub(crate) mod rasterize_backward {
        UPSTREAM: upstream = 6,
        GRAD_ATOMIC: grad_atomic = 7,
    }
}

bindings! {
    /// `shaders/project_backward.wgsl`.
    pub(crate) mod project_backward {
        FRAME: frame = 0,
        MEANS: means = 1,
        QUATS: quats = 2,
        LOG_SCALES: log_scales = 3,
        SH: sh = 4,
        PROJECTED: projected = 5,
        GRAD2D: grad2d = 6,
        GRADS: grads = 7,
        DENSIFY: densify = 8,
    }
}

bindings! {
    /// `shaders/scan.wgsl`.
    pub(crate) mod scan {
        PARAMS: params = 0,
        DATA: data = 1,
        BLOCK_SUMS: block_sums = 2,
    }
}

bindings! {
    /// `shaders/sort.wgsl`.
    pub(crate) mod sort {
        PARAMS: params = 0,
        KEYS_IN: keys_in = 1,
        VALS_IN: vals_in = 2,
        KEYS_OUT: keys_out = 3,
        VALS_OUT: vals_out = 4,
        HIST: hist = 5,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::layout::{check, Binding, Wgsl};
    use crate::gpu::ShaderSource;
    use crate::splat::kernels::{
        EMIT, PREPARE, PROJECT, PROJECT_BACKWARD, RASTERIZE, RASTERIZE_BACKWARD, SCAN, SORT,
        TILE_RANGES,
    };

    #[test]
    fn every_stage_binds_what_its_wgsl_declares() {
        let stages: [(&'static ShaderSource, &[&[Binding]]); 9] = [
            (&PROJECT, &[project::ALL]),
            (&PREPARE, &[prepare::ALL]),
            (&EMIT, &[emit::ALL]),
            (&TILE_RANGES, &[tile_ranges::ALL]),
            (&RASTERIZE, &[tile::ALL]),
            (&RASTERIZE_BACKWARD, &[tile::ALL, rasterize_backward::ALL]),
            (&PROJECT_BACKWARD, &[project_backward::ALL]),
            (&SCAN, &[scan::ALL]),
            (&SORT, &[sort::ALL]),
        ];
        let errors: Vec<String> = stages
            .iter()
            .filter_map(|(stage, tables)| check::bindings(Wgsl::Stage(stage), tables).err())
            .collect();
        assert!(errors.is_empty(), "{}", errors.join("\n"));
    }
}
