//! Any bytes given to `pcmf infer`'s map reader as a PNG, EXR or .npy file (the first byte
//! picks the format): an error naming the file, or a plane, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pcm_factory::apps::depth_map::map_from_bytes;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else { return };
    let name = ["fuzz.png", "fuzz.exr", "fuzz.npy"][pick as usize % 3];
    match map_from_bytes(rest, std::path::Path::new(name), 1.0) {
        Ok(p) => assert_eq!(p.data.len(), p.width * p.height),
        Err(e) => assert!(e.to_string().ends_with(name) && !e.to_string().contains('\n'), "{e}"),
    }
});
