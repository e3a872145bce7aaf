//! Any text as a build config (merged over the defaults and validated, as `pcmf build` does)
//! and as a scene file (parsed and its camera validated, as `pcmf render` does before any
//! rendering): an error naming the file, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Err(e) = pcm_factory::factory::config::BuildConfig::from_toml(&text, "fuzz.toml") {
        assert!(e.to_string().ends_with("fuzz.toml"), "{e}");
    }
    let dir = scratch();
    let path = dir.join("scene.toml");
    std::fs::write(&path, data).unwrap();
    if let Err(e) = pcm_factory::render::scene::Scene::load(&path) {
        assert!(!e.to_string().contains('\n'), "{e}");
    }
});

fn scratch() -> &'static std::path::Path {
    static DIR: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("pcmf-fuzz-config-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}
