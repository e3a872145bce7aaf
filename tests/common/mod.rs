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
pub fn boxroom_config(count: usize, frames_per_shard: usize) -> pcm_factory::factory::config::BuildConfig {
    pcm_factory::factory::config::BuildConfig::from_toml(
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
    let default = pcm_factory::util::venv_python();
    assert!(default.is_file(), "no Python venv: run tools/test.sh (or tools/setup-python.sh) first");
    default.display().to_string()
}

/// A network small enough to train in seconds on 2 cores.
#[cfg(feature = "train")]
pub const SMALL: &str = r#"
[model]
blocks = [[16, 1, 8], [32, 1, 4], [64, 1, 0]]
width = 1.0
resolution_multiplier = 1.0
pool = "max-mean"
head = [32]
[data]
points = 256
batch_size = 8
loader_threads = 2
[optim]
epochs = 2
lr = 0.02
warmup_epochs = 0
"#;

#[cfg(feature = "train")]
pub fn small() -> pcm_factory::train::TrainConfig {
    pcm_factory::train::TrainConfig::from_toml(SMALL, "test").unwrap()
}

/// The device the trainer's and the recovery's tests run on: the CPU, or the one that
/// `PCMF_TEST_DEVICE` names (cpu, cuda, cuda:N), as tools/gpu-check.sh sets it on a CUDA
/// machine.
#[cfg(feature = "train")]
pub fn device() -> tch::Device {
    match std::env::var("PCMF_TEST_DEVICE") {
        Ok(s) => {
            let d = pcm_factory::train::parse_device(&s).unwrap_or_else(|e| panic!("PCMF_TEST_DEVICE: {e}"));
            assert!(d == tch::Device::Cpu || tch::Cuda::is_available(), "PCMF_TEST_DEVICE={s} but CUDA is not available");
            d
        }
        Err(_) => tch::Device::Cpu,
    }
}

/// A box-room store with a held-out split (built once per test binary).
#[cfg(feature = "train")]
pub fn store() -> PathBuf {
    static ONCE: std::sync::OnceLock<(tempfile::TempDir, PathBuf)> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let mut cfg = boxroom_config(60, 16);
        cfg.split.held_out_fraction = 0.25;
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("s.zarr");
        pcm_factory::factory::build(&cfg, &pcm_factory::factory::BuildOptions::new(&out)).unwrap();
        (dir, out)
    })
    .1
    .clone()
}

/// A store's files that start failing once more than `limit` bytes have been written through
/// them, the way a disk fails: `StorageFull` writes half the temporary, then reports "no space
/// left on device"; `ReadOnlyFilesystem` refuses every write and removal past the limit.
pub struct FailingDisk {
    pub files: pcm_factory::store::FileStorage,
    pub fault: std::io::ErrorKind,
    pub limit: u64,
    pub written: std::sync::atomic::AtomicU64,
}

impl FailingDisk {
    pub fn new(root: &Path, fault: std::io::ErrorKind, limit: u64) -> Self {
        Self { files: pcm_factory::store::FileStorage::new(root), fault, limit, written: Default::default() }
    }

    fn failing(&self, more: u64) -> bool {
        self.written.fetch_add(more, std::sync::atomic::Ordering::SeqCst) + more > self.limit
    }
}

impl pcm_factory::store::Storage for FailingDisk {
    fn put(&self, key: &str, bytes: &[u8]) -> Result<(), pcm_factory::store::StoreError> {
        if !self.failing(bytes.len() as u64) {
            return self.files.put(key, bytes);
        }
        let fault = self.fault;
        self.files.put_through(key, |tmp| match fault {
            std::io::ErrorKind::StorageFull => {
                std::fs::write(tmp, &bytes[..bytes.len() / 2])?;
                Err(std::io::Error::new(fault, "no space left on device"))
            }
            _ => Err(std::io::Error::new(fault, "read-only file system")),
        })
    }

    fn remove(&self, key: &str) -> Result<(), pcm_factory::store::StoreError> {
        if self.fault == std::io::ErrorKind::ReadOnlyFilesystem && self.failing(0) {
            return Err(pcm_factory::store::StoreError { reason: "cannot remove (read-only file system)".into(), path: key.into() });
        }
        self.files.remove(key)
    }
}
