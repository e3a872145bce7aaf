#![allow(dead_code)]
//! Helpers shared by the integration tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `../shared/data/real` beside the project (read-only in CI).
pub fn real() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real")
}

/// Every file of a store, by relative path, with its bytes.
pub fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    walkdir::WalkDir::new(dir)
        .into_iter()
        .filter_map(Result::ok)
        .filter(|e| e.file_type().is_file())
        .map(|e| (e.path().strip_prefix(dir).unwrap().display().to_string(), std::fs::read(e.path()).unwrap()))
        .collect()
}

pub fn assert_same_files(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>(), "file lists differ");
    for (k, v) in &fa {
        assert!(v == &fb[k], "{k} differs");
    }
}

/// A build config for small, fast box-room stores.
pub fn boxroom_config(count: usize, frames_per_shard: usize) -> pcm_factory::config::BuildConfig {
    pcm_factory::config::BuildConfig::from_toml(
        &format!(
            "frames_per_shard = {frames_per_shard}\nmax_voxels = 3000\n[store]\npoints_per_chunk = 1024\n\
             [[sources]]\nkind = \"boxrooms\"\ncount = {count}\nwidth = 64\nheight = 48\n"
        ),
        "test",
    )
    .unwrap()
}

pub fn copy(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.parent().unwrap()).unwrap();
    std::fs::copy(from, to).unwrap();
}

/// The project's Python (tools/setup-python.sh's venv): zarr-python and torch.
pub fn python() -> String {
    if let Ok(p) = std::env::var("PCMF_PYTHON") {
        return p;
    }
    let default = PathBuf::from(std::env::var("HOME").unwrap_or_default()).join(".cache/pcm-factory/py-venv/bin/python");
    assert!(default.is_file(), "no Python venv: run tools/test.sh (or tools/setup-python.sh) first");
    default.display().to_string()
}
