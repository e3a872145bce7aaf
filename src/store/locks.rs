//! Who may write what: the claim file of a new store's skeleton, per-part locks, host
//! tags and the temporaries dead writers left behind.

use std::path::{Path, PathBuf};

use super::{serr, StoreError};

/// Removes temporary files a killed writer left behind (they are never read).
/// The file a process holds while it creates a new store's skeleton (its PID inside).
pub(super) const CLAIM: &str = ".pcmf-creating";

/// Removes temporaries left by processes of this host that died; those of live processes
/// (other parts writing into the same store right now) are theirs to rename, and those of
/// other hosts (a store on a shared file system) cannot be checked from here and are left.
pub(super) fn remove_stale_temporaries(root: &Path) {
    let host = host_tag();
    for e in walkdir::WalkDir::new(root).into_iter().filter_map(Result::ok) {
        let name = e.file_name().to_string_lossy();
        if e.file_type().is_file() && name.starts_with('.') && name.contains(".tmp-") {
            let mut fields = name.rsplit_once(".tmp-").map(|(_, rest)| rest.split('-')).into_iter().flatten();
            let pid = fields.next().and_then(|p| p.parse::<i32>().ok());
            let same_host = fields.next() == Some(host);
            if same_host && !pid.is_some_and(process_alive) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// This host, as 8 hex digits of a hash of its name (temporaries carry it beside the PID).
pub(super) fn host_tag() -> &'static str {
    static TAG: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TAG.get_or_init(|| {
        let mut buf = [0u8; 256];
        // SAFETY: gethostname writes at most buf.len() bytes into buf.
        let n = if unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0 { buf.iter().position(|&b| b == 0).unwrap_or(buf.len()) } else { 0 };
        format!("{:08x}", crate::util::seed::derive(0, &[&buf[..n]]) as u32)
    })
}

/// Held while a process builds one part (`--part I/N`) of a store: an advisory lock
/// (flock) on `.pcmf-part-I-of-N` in the store's root. The kernel drops it when the
/// process ends, however it ends, so a killed part can be restarted at once; while it is
/// held, another process given the same part refuses. The file is removed on release.
pub struct PartLock {
    path: PathBuf,
    _file: std::fs::File,
}

impl PartLock {
    pub fn acquire(root: &Path, part: u64, parts: u64) -> Result<Self, StoreError> {
        let path = root.join(format!(".pcmf-part-{part}-of-{parts}"));
        loop {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
                .map_err(|e| serr(&path, format!("cannot create the part lock ({})", e.kind())))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    return Err(serr(
                        &path,
                        format!("part {part}/{parts} is being built by another process right now (its lock is held); give each process its own --part"),
                    ));
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(serr(&path, format!("cannot lock ({})", e.kind()))),
            }
            // A holder that finished removed the file after this one opened it: lock the new one.
            use std::os::unix::fs::MetadataExt;
            let (held, now) = (file.metadata().map(|m| m.ino()), std::fs::metadata(&path).map(|m| m.ino()));
            if matches!((held, now), (Ok(a), Ok(b)) if a == b) {
                return Ok(Self { path, _file: file });
            }
        }
    }
}

impl Drop for PartLock {
    fn drop(&mut self) {
        // Removed while still locked, so no other process can lock this file after it.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether a process with this id exists (signal 0 checks without sending anything).
pub(super) fn process_alive(pid: i32) -> bool {
    if pid as u32 == std::process::id() {
        return true;
    }
    // SAFETY: kill with signal 0 only checks for the process; it has no effect on it.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}
