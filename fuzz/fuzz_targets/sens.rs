//! Any bytes as a ScanNet .sens file: listing and decoding every listed frame's depth give
//! errors or frames of the header's size, never a panic or a huge allocation.
#![no_main]
use libfuzzer_sys::fuzz_target;
use pcm_factory::sources::scannet::{decode_sens_depth, list_sens_from};

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzz.sens");
    let mut r = std::io::Cursor::new(data);
    if let Ok((h, offsets)) = list_sens_from(&mut r, data.len() as u64, path) {
        let n = h.depth_size.0 as usize * h.depth_size.1 as usize;
        for at in offsets {
            let at = at as usize;
            let sizes = &data[at + 80..at + 96];
            let cs = u64::from_le_bytes(sizes[..8].try_into().unwrap()) as usize;
            let ds = u64::from_le_bytes(sizes[8..].try_into().unwrap()) as usize;
            let start = at + 96 + cs;
            if let Ok(d) = decode_sens_depth(&data[start..start + ds], h.depth_compression, n) {
                assert_eq!(d.len(), n);
            }
        }
    }
});
