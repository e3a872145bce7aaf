//! Any bytes given to the EXR depth decoder: an error or a plane, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzz.exr");
    if let Ok(p) = pcm_factory::sources::decode::depth_exr(data, path) {
        assert_eq!(p.data.len(), p.width * p.height);
    }
});
