//! Any bytes as a frame's metadata, read by the real source readers with a valid depth file
//! beside it (the first byte picks): a Taskonomy `point_info` JSON, a Ken Burns `meta` JSON, a
//! 3DMatch / 7-Scenes `camera-intrinsics.txt`, or a custom layout's intrinsics file (a matrix
//! as text, or JSON). Either a frame with finite positive intrinsics or a one-line error,
//! never a panic.
#![no_main]
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use pcm_factory::factory::SourceConfig;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else { return };
    let (root, kind, meta) = &layouts()[pick as usize % 4];
    std::fs::write(root.join(meta), rest).unwrap();
    let source = kind.open();
    let frames = source.list().expect("the layout lists");
    match source.read(&frames[0], false) {
        Ok(f) => assert!(f.intrinsics.is_finite_positive() && f.depth_m.len() == f.width * f.height),
        Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
    }
});

/// One folder per source kind with an 8x6 depth file and the name of its metadata file.
fn layouts() -> &'static [(PathBuf, SourceConfig, &'static str); 4] {
    static L: OnceLock<[(PathBuf, SourceConfig, &'static str); 4]> = OnceLock::new();
    L.get_or_init(|| {
        let base = std::env::temp_dir().join(format!("pcmf-fuzz-meta-{}", std::process::id()));
        let dir = |n: &str| {
            let d = base.join(n);
            std::fs::create_dir_all(&d).unwrap();
            d
        };
        let png = |p: &Path| {
            let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(8, 6, |u, v| image::Luma([1000 + 10 * (u + v) as u16]));
            img.save(p).unwrap();
        };
        let (t, k, m, c) = (dir("taskonomy"), dir("kenburns"), dir("3dmatch"), dir("custom"));
        png(&t.join("point_0_view_0_domain_depth_zbuffer.png"));
        pcm_factory::sources::decode::write_depth_exr(&k.join("00000-tl-depth.exr"), 8, 6, &[150.0; 48]).unwrap();
        png(&m.join("frame-000000.depth.png"));
        png(&c.join("d0.png"));
        let parse = |toml: String| -> SourceConfig { toml::from_str(&toml).unwrap() };
        [
            (t.clone(), SourceConfig::parse_cli(&format!("taskonomy:{}", t.display())).unwrap(), "point_0_view_0_domain_point_info.json"),
            (k.clone(), SourceConfig::parse_cli(&format!("kenburns:{}", k.display())).unwrap(), "00000-meta.json"),
            (m.clone(), SourceConfig::parse_cli(&format!("3dmatch:{}", m.display())).unwrap(), "camera-intrinsics.txt"),
            (
                c.clone(),
                parse(format!("kind = \"custom\"\npath = \"{}\"\ndepth_glob = \"*.png\"\ndepth_scale = 0.001\nintrinsics_file = \"{{dir}}/k.txt\"\n", c.display())),
                "k.txt",
            ),
        ]
    })
}
