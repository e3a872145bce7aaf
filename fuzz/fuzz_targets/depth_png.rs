//! Any bytes given to the 16-bit depth PNG decoder: an error or a plane, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzz.png");
    if let Ok(p) = pcm_factory::sources::decode::depth_png16(data, path) {
        assert_eq!(p.data.len(), p.width * p.height);
    }
});
