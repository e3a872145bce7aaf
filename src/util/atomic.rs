//! The one way outputs are written: into a temporary file beside the destination, of a name
//! unique to the process and thread (tempfile's random names, so two runs writing one folder
//! never share one), then renamed over it. A reader sees the old file or the new one, never
//! half of one; a write that fails leaves no temporary behind.

use std::path::{Path, PathBuf};

/// An output that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write ({reason}): {}", path.display())]
pub struct WriteError {
    pub reason: String,
    pub path: PathBuf,
}

impl WriteError {
    fn new(path: &Path, reason: impl std::fmt::Display) -> Self {
        Self { reason: crate::util::one_line(&reason.to_string()), path: path.to_path_buf() }
    }
}

/// The destination's folder (created) and file name.
fn folder_and_name(dest: &Path) -> Result<(&Path, String), WriteError> {
    let dir = match dest.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(|e| WriteError::new(dest, format!("cannot create folder: {e}")))?;
    Ok((dir, dest.file_name().map_or("out".into(), |n| n.to_string_lossy().to_string())))
}

/// Writes `dest` through `write`, which is given the temporary file's path (it keeps the
/// destination's extension, for writers that choose a format by it) and may replace it.
pub fn write_via<E: std::fmt::Display>(dest: &Path, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), WriteError> {
    let (dir, name) = folder_and_name(dest)?;
    let suffix = dest.extension().map_or(String::new(), |x| format!(".{}", x.to_string_lossy()));
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(&suffix);
    // An output is a file like any other (0666 less the umask, as File::create makes it), not
    // a temporary's owner-only 0600: others on a shared machine can read the clouds and reports.
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
    let tmp = builder.tempfile_in(dir).map_err(|e| WriteError::new(dest, e))?;
    write(tmp.path()).map_err(|e| WriteError::new(dest, e))?;
    tmp.persist(dest).map_err(|e| WriteError::new(dest, e.error))?;
    Ok(())
}

/// [`write_via`] with the temporary named `.NAME.tmp-TAG` instead of a random name: the
/// store's writers put their PID and host in `TAG`, so that a later run can tell the
/// temporaries of a killed writer (which cannot remove its own) from those of a live one.
pub fn write_via_tagged<E: std::fmt::Display>(dest: &Path, tag: &str, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), WriteError> {
    let (dir, name) = folder_and_name(dest)?;
    let tmp = dir.join(format!(".{name}.tmp-{tag}"));
    if let Err(e) = write(&tmp) {
        // A half-written temporary is removed: nothing half-written is left behind.
        let _ = std::fs::remove_file(&tmp);
        return Err(WriteError::new(dest, e));
    }
    std::fs::rename(&tmp, dest).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        WriteError::new(dest, format!("cannot rename into place: {e}"))
    })
}

/// Writes `bytes` to `dest`.
pub fn write_bytes(dest: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    write_via(dest, |p| std::fs::write(p, bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_replace_whole_files_and_failures_leave_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("sub/a.json");
        write_bytes(&dest, b"one").unwrap();
        write_bytes(&dest, b"two").unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"two");
        // The writer sees a temporary path with the destination's extension.
        write_via(&dir.path().join("b.png"), |p| {
            assert!(p.extension().is_some_and(|x| x == "png") && p != dir.path().join("b.png"));
            std::fs::write(p, b"png")
        })
        .unwrap();
        // A failing writer: the old file stays, no temporary is left, the error names the file.
        let e = write_via(&dest, |p| {
            std::fs::write(p, b"half").unwrap();
            Err("disk full")
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("disk full") && e.ends_with("a.json"), "{e}");
        assert_eq!(std::fs::read(&dest).unwrap(), b"two");
        let names: Vec<String> = std::fs::read_dir(dest.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
        assert_eq!(names, ["a.json"]);
    }

    /// An output gets the mode a plain `File::create` gives (0666 less the umask), as the
    /// tagged writer's `std::fs::write` does, not a temporary's 0600.
    #[cfg(unix)]
    #[test]
    fn outputs_get_the_mode_of_a_created_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain");
        std::fs::write(&plain, b"x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        for dest in ["a.json", "b.ply"].map(|n| dir.path().join(n)) {
            write_bytes(&dest, b"x").unwrap();
            assert_eq!(mode(&dest), mode(&plain), "{}", dest.display());
        }
        assert_ne!(mode(&plain), 0o600, "this test needs a umask that leaves more than the owner's bits (here {:o})", mode(&plain));
    }

    #[test]
    fn tagged_temporaries_carry_the_tag_and_failures_leave_none() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("c.bin");
        write_via_tagged(&dest, "123-abc", |p| {
            assert_eq!(p.file_name().unwrap(), ".c.bin.tmp-123-abc");
            std::fs::write(p, b"one")
        })
        .unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"one");
        let e = write_via_tagged(&dest, "123-abc", |p| {
            std::fs::write(p, b"half").unwrap();
            Err("no space left on device")
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("no space left on device") && e.ends_with("c.bin"), "{e}");
        assert_eq!(std::fs::read(&dest).unwrap(), b"one");
        let names: Vec<String> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
        assert_eq!(names, ["c.bin"]);
    }
}
