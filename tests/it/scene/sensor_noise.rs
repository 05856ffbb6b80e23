//! The structured-light sensor model (`priors.depth_model: "sensor"`) against the exact render
//! it starts from: noise level and quantization at 1, 2 and 3 m, holes at grazing angles, the
//! projector's shadow, the depth-to-colour shift, the absent normal and mask priors, and
//! determinism.

use crate::support;

use glam::{DVec2, DVec3};
use topogs::scene::synthetic::render::{self, Render};
use topogs::scene::synthetic::spec::SensorSpec;
use topogs::scene::synthetic::world::World;
use topogs::scene::synthetic::{generate_full, sensor, truth, SceneSpec};
use topogs::scene::{Camera, Intrinsics};

/// A 9 x 7 m empty room with plain walls, and optionally one box (JSON) in it.
fn probe_world(boxes: &str) -> (World, truth::Truth) {
    let text = format!(
        r#"{{"name": "probe", "room": {{"footprint": [[0, 0], [9, 0], [9, 7], [0, 7]],
            "height": 3.0}}, "boxes": [{boxes}],
            "materials": {{"walls": "plain", "floor": "plain", "ceiling": "plain",
                           "boxes": "fabric"}},
            "cameras": {{"count": 1, "width": 640, "height": 480, "fov_deg": 62}}}}"#
    );
    let spec: SceneSpec = serde_json::from_str(&text).unwrap();
    spec.validate().unwrap();
    let world = World::build(&spec);
    let t = truth::build(&world);
    (world, t)
}

/// The Kinect-like camera of `sensor_room`: 640x480, 62 degrees (fx 533 px).
fn kinect() -> Intrinsics {
    Intrinsics::from_fov(640, 480, 62.0)
}

fn render_from(world: &World, t: &truth::Truth, eye: DVec3, target: DVec3) -> (Camera, Render) {
    let cam = Camera::look_at(kinect(), eye, target, DVec3::Z);
    let r = render::render(world, t, &cam, DVec3::new(4.5, 3.5, 2.9));
    (cam, r)
}

/// Two estimates of a sample's standard deviation that flying pixels do not move: 1.4826 * MAD,
/// and the RMS of the errors within 3.5 of those sigmas of the median. The first alone is
/// coarse here: quantized errors put the median deviation now on one side of a dip in the
/// error density, now on the other (0.95 or 1.10 of sigma from seed to seed, RMS 1.00).
fn robust_sigma(v: &mut [f64]) -> (f64, f64) {
    let med = median(v);
    let mut dev: Vec<f64> = v.iter().map(|e| (e - med).abs()).collect();
    let mad = 1.4826 * median(&mut dev);
    let kept: Vec<f64> = v
        .iter()
        .filter(|e| (*e - med).abs() < 3.5 * mad)
        .copied()
        .collect();
    let rms = (kept.iter().map(|e| e * e).sum::<f64>() / kept.len() as f64).sqrt();
    (mad, rms)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Pixels whose 3x3 neighbourhood lies on one plane: away from edges and flying pixels.
fn interior(r: &Render, w: usize, h: usize, x: usize, y: usize) -> bool {
    if x == 0 || y == 0 || x + 1 >= w || y + 1 >= h {
        return false;
    }
    let p = r.plane[y * w + x];
    (y - 1..=y + 1).all(|yy| (x - 1..=x + 1).all(|xx| r.plane[yy * w + xx] == p)) && p >= 0
}

/// (exact depth, sensor depth) of the interior pixels whose exact depth is within 7% of `z`,
/// each sensor pixel taken where the misregistration put it.
fn pairs_near(r: &Render, sensed: &[f32], s: &SensorSpec, z: f64) -> Vec<(f64, f64)> {
    let (w, h) = (640usize, 480usize);
    let [dx, dy] = s.misregistration_px;
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let ze = r.depth[y * w + x] as f64;
            let (sx, sy) = (x as i64 + dx as i64, y as i64 + dy as i64);
            if (ze - z).abs() > 0.07 * z || !interior(r, w, h, x, y) {
                continue;
            }
            if sx < 0 || sy < 0 || sx >= w as i64 || sy >= h as i64 {
                continue;
            }
            let zs = sensed[sy as usize * w + sx as usize] as f64;
            if zs > 0.0 {
                out.push((ze, zs));
            }
        }
    }
    out
}

/// A view of the x = 9 wall, turned 35 degrees away from it so that depth varies across the
/// image, with the optical axis meeting the wall at depth `z`.
fn oblique_wall_view(world: &World, t: &truth::Truth, z: f64) -> (Camera, Render) {
    let a = 35f64.to_radians();
    let eye = DVec3::new(9.0 - z * a.cos(), 2.0, 1.5);
    render_from(world, t, eye, eye + DVec3::new(a.cos(), a.sin(), 0.0))
}

#[test]
fn noise_matches_sigma_of_z_and_sits_on_quantization_levels_at_1_2_3_m() {
    let (world, t) = probe_world("");
    let s = SensorSpec::default();
    for z in [1.0, 2.0, 3.0] {
        let (cam, r) = oblique_wall_view(&world, &t, z);
        let sensed = sensor::depth(&r, &cam, &s, 17);
        let pairs = pairs_near(&r, &sensed, &s, z);
        assert!(pairs.len() > 5000, "{z} m: only {} pixels", pairs.len());
        // Each error in units of its own sigma(z), as depth varies over the window.
        let mut e: Vec<f64> = pairs
            .iter()
            .map(|(ze, zs)| (zs - ze) / (s.noise_1m_m * ze * ze))
            .collect();
        let (mad, rms) = robust_sigma(&mut e);
        let sigma_mm = s.noise_1m_m * z * z * 1e3;
        println!(
            "{z} m: sigma(z) {sigma_mm:.2} mm; 1.4826 MAD {:.2} mm ({mad:.3}), clipped RMS \
             {:.2} mm ({rms:.3}); {} px",
            mad * sigma_mm,
            rms * sigma_mm,
            pairs.len()
        );
        assert!((mad - 1.0).abs() < 0.3, "{z} m: MAD ratio {mad}");
        assert!((rms - 1.0).abs() < 0.1, "{z} m: RMS ratio {rms}");
        // Every value is a disparity level: 1/z a whole number of steps.
        for (_, zs) in &pairs {
            let k = 1.0 / (zs * s.step_1m_m);
            assert!((k - k.round()).abs() < 1e-3, "{zs} m is not on a level");
        }
        // Adjacent levels are q z^2 apart.
        let mut levels: Vec<f64> = pairs.iter().map(|p| p.1).collect();
        levels.sort_by(f64::total_cmp);
        levels.dedup();
        let mut gaps: Vec<f64> = levels
            .windows(2)
            .map(|l| (l[1] - l[0]) / (s.step_1m_m * l[0] * l[1]))
            .collect();
        let step = median(&mut gaps) * s.step_1m_m * z * z;
        println!(
            "{z} m: {} levels, step {:.2} mm (q z^2 = {:.2} mm)",
            levels.len(),
            step * 1e3,
            s.step_1m_m * z * z * 1e3
        );
        assert!(gaps.iter().all(|g| (g - 1.0).abs() < 1e-3), "uneven levels");
    }
}

#[test]
fn without_quantization_the_noise_is_the_configured_sigma() {
    let (world, t) = probe_world("");
    let s = SensorSpec {
        step_1m_m: 0.0,
        ..SensorSpec::default()
    };
    let (cam, r) = oblique_wall_view(&world, &t, 2.0);
    let sensed = sensor::depth(&r, &cam, &s, 5);
    let mut e: Vec<f64> = pairs_near(&r, &sensed, &s, 2.0)
        .iter()
        .map(|(ze, zs)| (zs - ze) / (s.noise_1m_m * ze * ze))
        .collect();
    let (mad, rms) = robust_sigma(&mut e);
    println!("without quantization, 2 m: MAD {mad:.3}, clipped RMS {rms:.3} of sigma(z)");
    assert!((mad - 1.0).abs() < 0.1 && (rms - 1.0).abs() < 0.1);
}

/// The share of pixels without depth among those seen at more than 75 degrees and at less
/// than 45 degrees from the surface normal, over views of `sensor_room`.
#[test]
fn holes_gather_at_grazing_angles() {
    let spec = support::small_spec("sensor_room", 6, 320, 240);
    let s = &spec.priors.sensor;
    let g = generate_full(&spec).unwrap();
    let [dx, dy] = s.misregistration_px;
    let (mut lo, mut hi) = ([0usize; 2], [0usize; 2]);
    for (v, r) in g.dataset.views.iter().zip(&g.exact) {
        let depth = v.depth.as_ref().unwrap();
        let k = v.camera.intrinsics;
        let (w, h) = (k.width as i64, k.height as i64);
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let (sx, sy) = (x + dx as i64, y + dy as i64);
                if sx < 0 || sy < 0 || sx >= w || sy >= h || (r.albedo[i] as f64) < s.dark_albedo {
                    continue;
                }
                let (_, dir) = v
                    .camera
                    .ray_world(DVec2::new(x as f64 + 0.5, y as f64 + 0.5));
                let theta = (r.normal[i].dot(dir).abs() / dir.length())
                    .acos()
                    .to_degrees();
                let hole = depth[(sy * w + sx) as usize] == 0.0;
                let bin = if theta > 75.0 {
                    &mut hi
                } else if theta < 45.0 {
                    &mut lo
                } else {
                    continue;
                };
                bin[0] += hole as usize;
                bin[1] += 1;
            }
        }
    }
    let (share_lo, share_hi) = (lo[0] as f64 / lo[1] as f64, hi[0] as f64 / hi[1] as f64);
    println!(
        "holes: {:.1}% of {} px above 75 degrees, {:.2}% of {} px below 45",
        100.0 * share_hi,
        hi[1],
        100.0 * share_lo,
        lo[1]
    );
    assert!(hi[1] > 1000 && lo[1] > 10000);
    assert!(share_hi > 0.3 && share_hi > 10.0 * share_lo);
}

/// A 0.8 m wide box 1.5 m in front of the camera, the wall 3 m away.
fn box_view() -> (Camera, Render) {
    let (world, t) = probe_world(r#"{"center": [7.75, 3.5], "size": [0.5, 0.8, 1.2], "z": 0.9}"#);
    let eye = DVec3::new(6.0, 3.5, 1.5);
    render_from(&world, &t, eye, DVec3::new(9.0, 3.5, 1.5))
}

#[test]
fn the_projector_shadows_a_band_left_of_a_foreground_edge() {
    let (cam, r) = box_view();
    let s = SensorSpec {
        misregistration_px: [0, 0],
        flying_pixels: 0.0,
        ..SensorSpec::default()
    };
    let sensed = sensor::depth(&r, &cam, &s, 9);
    let w = 640;
    let expect = s.baseline_m * cam.intrinsics.fx * (1.0 / 1.5 - 1.0 / 3.0);
    let (mut left, mut right) = (Vec::new(), Vec::new());
    for y in 150..330 {
        let row = |x: usize| r.depth[y * w + x];
        let first = (0..w).find(|&x| row(x) < 2.0).unwrap();
        let last = (0..w).rev().find(|&x| row(x) < 2.0).unwrap();
        let holes = |xs: &mut dyn Iterator<Item = usize>| {
            xs.take_while(|&x| sensed[y * w + x] == 0.0).count() as f64
        };
        left.push(holes(&mut (0..first).rev()));
        right.push(holes(&mut (last + 1..w)));
    }
    let (l, rr) = (median(&mut left), median(&mut right));
    println!("shadow band: {l} px left of the box (expected {expect:.1}), {rr} px right");
    assert!((l - expect).abs() <= 1.5 && rr == 0.0);
}

#[test]
fn misregistration_shifts_depth_edges_against_colour_edges() {
    let (cam, r) = box_view();
    let w = 640;
    // The box is blue fabric, the walls plain grey: its colour edge is where blue takes over.
    let blue = |x: usize, y: usize| {
        let [red, _, b] = r.rgb[y * w + x];
        b as i32 - red as i32 > 25
    };
    for shift in [[2, 1], [-3, 2]] {
        let s = SensorSpec {
            misregistration_px: shift,
            ..SensorSpec::default()
        };
        let sensed = sensor::depth(&r, &cam, &s, 3);
        // Halfway between the box (1.5 m) and the wall (3 m); flying pixels mix across it only
        // at random, so medians over many rows and columns find the edge.
        let near = |x: usize, y: usize| sensed[y * w + x] > 0.0 && sensed[y * w + x] < 2.25;
        let mut dx: Vec<f64> = (150..330)
            .map(|y| {
                let colour = (0..w).find(|&x| blue(x, y)).unwrap() as f64;
                let depth = (0..w - 3)
                    .find(|&x| (x..x + 3).all(|x| near(x, y)))
                    .unwrap();
                depth as f64 - colour
            })
            .collect();
        let mut dy: Vec<f64> = (250..400)
            .map(|x| {
                let colour = (0..480).find(|&y| blue(x, y)).unwrap() as f64;
                let depth = (0..477).find(|&y| (y..y + 3).all(|y| near(x, y))).unwrap();
                depth as f64 - colour
            })
            .collect();
        let found = [median(&mut dx), median(&mut dy)];
        println!("misregistration {shift:?}: depth edges moved by {found:?} px");
        assert_eq!(found, [shift[0] as f64, shift[1] as f64]);
    }
}

#[test]
fn normals_false_and_masks_false_leave_the_priors_out() {
    let spec = support::small_spec("sensor_room", 2, 64, 48);
    assert!(!spec.priors.normals && !spec.priors.masks);
    let g = generate_full(&spec).unwrap();
    assert!(g
        .dataset
        .views
        .iter()
        .all(|v| v.normals.is_none() && v.mask.is_none() && v.depth.is_some()));

    let mut spec = support::small_spec("demo_room", 2, 64, 48);
    spec.priors.normals = false;
    let g = generate_full(&spec).unwrap();
    assert!(g
        .dataset
        .views
        .iter()
        .all(|v| v.normals.is_none() && v.mask.is_some()));
}

#[test]
fn sensor_depth_is_deterministic_in_the_seed() {
    let spec = support::small_spec("sensor_room", 3, 160, 120);
    let (a, b) = (generate_full(&spec).unwrap(), generate_full(&spec).unwrap());
    for (va, vb) in a.dataset.views.iter().zip(&b.dataset.views) {
        let bits = |d: &Option<Vec<f32>>| -> Vec<u32> {
            d.as_ref().unwrap().iter().map(|z| z.to_bits()).collect()
        };
        assert_eq!(bits(&va.depth), bits(&vb.depth), "{}", va.name);
    }
    let (cam, r) = box_view();
    let s = SensorSpec::default();
    assert_eq!(
        sensor::depth(&r, &cam, &s, 1),
        sensor::depth(&r, &cam, &s, 1)
    );
    assert_ne!(
        sensor::depth(&r, &cam, &s, 1),
        sensor::depth(&r, &cam, &s, 2)
    );
}

#[test]
fn spec_refuses_bad_sensor_fields_by_name() {
    let parse = |priors: &str| -> Result<SceneSpec, String> {
        let text = format!(
            r#"{{"name": "x", "room": {{"footprint": [[0, 0], [4, 0], [4, 4], [0, 4]],
                "height": 2.5}}, "cameras": {{"count": 2, "width": 32, "height": 24,
                "fov_deg": 60}}, "priors": {priors}}}"#
        );
        let spec: SceneSpec = serde_json::from_str(&text).map_err(|e| e.to_string())?;
        spec.validate()?;
        Ok(spec)
    };
    let ok = parse(r#"{"depth_model": "sensor", "sensor": {"baseline_m": 0.05}}"#).unwrap();
    assert_eq!(ok.priors.sensor.baseline_m, 0.05);
    assert_eq!(ok.priors.sensor.max_range_m, 6.0);
    for (priors, names) in [
        (r#"{"sensor": {"baseline": 0.05}}"#, "baseline"),
        (r#"{"depth_model": "lidar"}"#, "priors.depth_model"),
        (r#"{"sensor": {"grazing_deg": [80, 70]}}"#, "grazing_deg"),
        (r#"{"sensor": {"max_range_m": 0.2}}"#, "max_range_m"),
        (r#"{"sensor": {"dark_dropout": 1.5}}"#, "dark_dropout"),
        (
            r#"{"sensor": {"misregistration_px": [100, 0]}}"#,
            "misregistration_px",
        ),
    ] {
        let e = parse(priors).unwrap_err();
        assert!(e.contains(names), "{priors}: {e}");
    }
}
