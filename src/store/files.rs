//! The store's own small files, written whole through a temporary name, and the
//! fault-injection hooks the build's fault tests set.

use std::path::Path;

use super::locks::*;
use super::{serr, StoreError};

/// Writes `bytes` to `dest` the one way outputs are written ([`crate::util::atomic`]:
/// through a temporary file beside it and a rename; a failed write leaves nothing behind),
/// through the fault-injection hooks below. The temporary carries this process's PID and
/// host, so that a rerun can remove those of a killed writer
/// (`locks::remove_stale_temporaries`).
pub fn write_atomic(dest: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let tag = format!("{}-{}-{:?}", std::process::id(), host_tag(), std::thread::current().id());
    crate::util::atomic::write_via_tagged(dest, &tag, |tmp| write_checked(tmp, bytes)).map_err(|e| serr(dest, format!("cannot write ({})", e.reason)))
}

/// The environment variable that makes this process's store writes fail once they have
/// written more than its value in bytes, as a full disk does: the fault-injection hook of
/// the build's fault tests (a size-limited file system needs privileges CI does not have).
pub const FAULT_DISK_FULL_ENV: &str = "PCMF_FAULT_DISK_FULL_AFTER_BYTES";

/// The same for an output folder that becomes read-only (remounted, or its permissions
/// changed: root, as CI runs, is not stopped by permissions): past the limit every write is
/// refused before it writes anything.
pub const FAULT_READ_ONLY_ENV: &str = "PCMF_FAULT_READ_ONLY_AFTER_BYTES";

pub(super) fn write_checked(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static WRITTEN: AtomicU64 = AtomicU64::new(0);
    static LIMITS: std::sync::OnceLock<[Option<u64>; 2]> = std::sync::OnceLock::new();
    let [full, read_only] = *LIMITS.get_or_init(|| {
        let var = |name| std::env::var(name).ok().and_then(|v: String| v.parse().ok());
        [var(FAULT_DISK_FULL_ENV), var(FAULT_READ_ONLY_ENV)]
    });
    if full.is_some() || read_only.is_some() {
        let after = WRITTEN.fetch_add(bytes.len() as u64, Ordering::SeqCst) + bytes.len() as u64;
        if read_only.is_some_and(|limit| after > limit) {
            return Err(std::io::Error::new(std::io::ErrorKind::ReadOnlyFilesystem, "read-only file system"));
        }
        if full.is_some_and(|limit| after > limit) {
            // What a full disk leaves: part of the file, then ENOSPC.
            std::fs::write(path, &bytes[..bytes.len() / 2])?;
            return Err(std::io::Error::new(std::io::ErrorKind::StorageFull, "no space left on device"));
        }
    }
    std::fs::write(path, bytes)
}
