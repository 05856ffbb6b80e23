//! Any bytes as a float32 `.npy`, a depth map and a normal map.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.npy");
    std::fs::write(&p, data).unwrap();
    let _ = topogs::io::read_npy_f32(&p);
    if let Ok(z) = topogs::scene::priors::read_depth(&p, (32, 24), 1e-3) {
        assert!(z.iter().all(|v| v.is_finite() && *v >= 0.0));
    }
    let _ = topogs::scene::priors::read_normals(&p, (32, 24));
});
