//! Any bytes as an OBJ or PLY mesh (the first byte picks): an error naming the file, or a
//! mesh whose triangles index its vertices, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else { return };
    let path = scratch().join(if pick % 2 == 0 { "m.obj" } else { "m.ply" });
    std::fs::write(&path, rest).unwrap();
    match pcm_factory::render::mesh::Mesh::load(&path) {
        Ok(m) => assert!(m.triangles.iter().flatten().all(|&i| (i as usize) < m.vertices.len())),
        Err(e) => assert!(!e.to_string().contains('\n'), "{e}"),
    }
});

fn scratch() -> &'static std::path::Path {
    static DIR: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("pcmf-fuzz-mesh-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}
