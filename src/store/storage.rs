//! Where a store's keys go. Every metadata document and chunk a build writes passes through
//! one [`Storage`]: [`FileStorage`] in production (each key a file, written whole through a
//! temporary and a rename); tests wrap it in an adapter that fails on cue (a disk that fills,
//! a folder that turns read-only) to check that a build stops cleanly.

use std::path::{Path, PathBuf};

use super::locks::host_tag;
use super::{serr, StoreError};

/// A store's keys (zarr keys such as `zarr.json` or `shift/points/c/3/0/0`, relative to the
/// store's root), written and removed.
pub trait Storage: Send + Sync {
    /// Writes `bytes` as `key`, whole or not at all: a reader sees the old value or the new.
    fn put(&self, key: &str, bytes: &[u8]) -> Result<(), StoreError>;
    /// Removes `key`; a key that is not there is no error.
    fn remove(&self, key: &str) -> Result<(), StoreError>;
}

/// Each key a file under the store's root, written the one way outputs are written
/// ([`crate::util::atomic`]). The temporary carries this process's PID and host, so that a
/// rerun can remove those of a killed writer (`locks::remove_stale_temporaries`).
#[derive(Clone, Debug)]
pub struct FileStorage {
    root: PathBuf,
}

impl FileStorage {
    pub fn new(root: &Path) -> Self {
        Self { root: root.to_path_buf() }
    }

    /// Writes `key` through `write`, which is given the temporary file to fill: what
    /// [`Storage::put`] does with `std::fs::write`, open to adapters that fail the way a disk
    /// does (part of a file, then an error), so that the clean-up is what is tested.
    pub fn put_through(&self, key: &str, write: impl FnOnce(&Path) -> std::io::Result<()>) -> Result<(), StoreError> {
        let dest = self.root.join(key);
        let tag = format!("{}-{}-{:?}", std::process::id(), host_tag(), std::thread::current().id());
        crate::util::atomic::write_via_tagged(&dest, &tag, write).map_err(|e| serr(&dest, format!("cannot write ({})", e.reason)))
    }
}

impl Storage for FileStorage {
    fn put(&self, key: &str, bytes: &[u8]) -> Result<(), StoreError> {
        self.put_through(key, |tmp| std::fs::write(tmp, bytes))
    }

    fn remove(&self, key: &str) -> Result<(), StoreError> {
        let path = self.root.join(key);
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(serr(&path, format!("cannot remove ({})", e.kind()))),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_files_under_the_root_written_whole_and_removed() {
        let tmp = tempfile::tempdir().unwrap();
        let s = FileStorage::new(tmp.path());
        s.put("a/c/0/0", b"one").unwrap();
        s.put("a/c/0/0", b"two").unwrap();
        assert_eq!(std::fs::read(tmp.path().join("a/c/0/0")).unwrap(), b"two");
        // Nothing but the key is left in its folder (no temporary).
        assert_eq!(std::fs::read_dir(tmp.path().join("a/c/0")).unwrap().count(), 1);
        s.remove("a/c/0/0").unwrap();
        assert!(!tmp.path().join("a/c/0/0").exists());
        s.remove("a/c/0/0").unwrap();
        // A key under a file cannot be written: the error names the key's path.
        std::fs::write(tmp.path().join("f"), b"").unwrap();
        let e = s.put("f/x", b"1").unwrap_err();
        assert!(e.reason.starts_with("cannot write") && e.path.ends_with("f/x"), "{e}");
    }
}
