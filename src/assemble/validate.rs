//! Checks of assembly's inputs as they come back from files (`init_full.json`, a project's
//! `init.json` and trained planes) before any stage indexes by their numbers: the
//! initialization against itself (`InitResult::validate`), its views against the cameras they
//! are assembled with, and the plane parameters against the initialization. Errors name the
//! field and the index; the caller adds the file.

use crate::init::InitResult;
use crate::model::geometry::Plane;
use crate::scene::Camera;

/// Every view of `init` has a camera of its own size, and every camera is finite.
pub fn check_cameras(init: &InitResult, cameras: &[Camera]) -> Result<(), String> {
    for v in &init.views {
        let c = cameras.get(v.view).ok_or_else(|| {
            format!(
                "views[{}] has no camera ({} cameras given)",
                v.view,
                cameras.len()
            )
        })?;
        let k = c.intrinsics;
        if (k.width, k.height) != (v.width, v.height) {
            return Err(format!(
                "views[{}] is {}x{} but its camera is {}x{}",
                v.view, v.width, v.height, k.width, k.height
            ));
        }
    }
    for (i, c) in cameras.iter().enumerate() {
        let k = c.intrinsics;
        let nums = [k.fx, k.fy, k.cx, k.cy];
        let ok = nums.iter().all(|x| x.is_finite())
            && k.fx > 0.0
            && k.fy > 0.0
            && c.rotation.is_finite()
            && c.translation.is_finite();
        if !ok {
            return Err(format!(
                "cameras[{i}] has a non-finite or non-positive number"
            ));
        }
    }
    Ok(())
}

/// One finite plane with a unit normal per global plane of `init`.
pub fn check_planes(init: &InitResult, planes: &[Plane]) -> Result<(), String> {
    if planes.len() != init.planes.len() {
        return Err(format!(
            "has {} planes but its initialization has {} global planes",
            planes.len(),
            init.planes.len()
        ));
    }
    for (i, p) in planes.iter().enumerate() {
        if !p.is_unit(1e-3) {
            return Err(format!(
                "planes[{i}] has a non-unit or non-finite normal or offset"
            ));
        }
    }
    Ok(())
}

/// All of `init_full.json`: the initialization, its cameras and its planes.
pub fn check_state(
    init: &InitResult,
    cameras: &[Camera],
    planes: Option<&[Plane]>,
) -> Result<(), String> {
    init.validate().map_err(|e| format!("init.{e}"))?;
    check_cameras(init, cameras)?;
    if let Some(p) = planes {
        check_planes(init, p)?;
    }
    Ok(())
}
