//! Any bytes as a depth PNG and as a colour image: an error, never a panic or an abort.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("depth.png");
    std::fs::write(&p, data).unwrap();
    let _ = topogs::scene::priors::read_depth(&p, (32, 24), 1e-3);
    let _ = topogs::io::read_rgb8(&p);
});
