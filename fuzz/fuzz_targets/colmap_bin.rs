//! Any bytes split into COLMAP's cameras.bin and images.bin (the first byte says where).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&cut, rest)) = data.split_first() else {
        return;
    };
    let cut = (cut as usize * rest.len() / 255).min(rest.len());
    let dir = tempfile::tempdir().unwrap();
    let sparse = dir.path().join("sparse/0");
    std::fs::create_dir_all(&sparse).unwrap();
    std::fs::create_dir_all(dir.path().join("images")).unwrap();
    std::fs::write(sparse.join("cameras.bin"), &rest[..cut]).unwrap();
    std::fs::write(sparse.join("images.bin"), &rest[cut..]).unwrap();
    let _ = topogs::scene::Dataset::load(dir.path());
});
