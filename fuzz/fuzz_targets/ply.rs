//! Any bytes as a 3DGS PLY (ascii or binary header, any counts).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("s.ply");
    std::fs::write(&p, data).unwrap();
    let _ = topogs::splat::ply::read_ply(&p);
});
