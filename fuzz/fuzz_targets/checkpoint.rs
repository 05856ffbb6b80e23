//! Any bytes as a trainer checkpoint for an initialization of 0 to 7 planes (the first byte).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&planes, rest)) = data.split_first() else {
        return;
    };
    let path = std::path::Path::new("checkpoint.bin");
    let _ = topogs::train::validate_checkpoint(rest, path, (planes % 8) as usize);
});
