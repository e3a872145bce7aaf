//! Small things every stage uses: seed derivation ([`seed`]), SIMD dispatch ([`simd`]), a radix sort ([`radix`]),
//! PNG plots ([`plot`]), atomic output writes ([`atomic`]), one-line error text, pixel
//! neighbourhoods, the process's allocator settings and the project's tool paths. It
//! imports no other stage.

pub mod atomic;
pub mod plot;
pub mod progress;
pub mod radix;
pub mod seed;
pub mod simd;

/// What is wrong and the file (or folder) to blame, on one line: `reason: path`. The error of
/// every stage whose failures are all of that form (frames, scenes, meshes, the store).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{reason}: {}", path.display())]
pub struct PathError {
    pub reason: String,
    pub path: std::path::PathBuf,
}

impl PathError {
    /// The reason is put on one line (libraries' messages can span several).
    pub fn new(path: impl AsRef<std::path::Path>, reason: impl std::fmt::Display) -> Self {
        Self { reason: one_line(&reason.to_string()), path: path.as_ref().to_path_buf() }
    }
}

/// `text` with every run of whitespace that holds a line break replaced by one space: error
/// messages stay one line however a library formats its own.
pub fn one_line(text: &str) -> String {
    if !text.contains(['\n', '\r']) {
        return text.to_string();
    }
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Whether `f` holds for one of the (up to 8) neighbours of pixel (x, y) of a `w` x `h`
/// image, given as row-major indices; the pixel itself is not asked.
pub fn any_neighbour(w: usize, h: usize, x: usize, y: usize, mut f: impl FnMut(usize) -> bool) -> bool {
    (y.saturating_sub(1)..(y + 2).min(h)).any(|yy| (x.saturating_sub(1)..(x + 2).min(w)).any(|xx| (xx, yy) != (x, y) && f(yy * w + xx)))
}

/// Keeps freed tensor memory in the process for reuse. libtorch's CPU tensors come from
/// malloc, and glibc serves blocks above its mmap threshold (at most 32 MB) with fresh
/// mappings, returned on free: every training step then page-faults its activations in
/// again (a third of a step here). With mmap off and a high trim threshold, a step reuses
/// the previous step's memory. Called once by the commands that run networks.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; called before the heavy allocations.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
}

/// A script of the project's `tools/` folder: under `$PCMF_TOOLS`, else `tools/` of the
/// current folder, else `tools/` two levels above the running binary (`target/release/pcmf`
/// in a checkout). Looked up at run time, so an installed binary finds a checkout's tools.
pub fn tool_script(name: &str) -> Result<std::path::PathBuf, ToolNotFound> {
    let mut places: Vec<std::path::PathBuf> = Vec::new();
    if let Some(d) = std::env::var_os("PCMF_TOOLS") {
        places.push(d.into());
    }
    places.push("tools".into());
    if let Some(root) = std::env::current_exe().ok().and_then(|e| e.parent()?.parent()?.parent().map(|p| p.to_path_buf())) {
        places.push(root.join("tools"));
    }
    places.iter().map(|d| d.join(name)).find(|p| p.is_file()).ok_or_else(|| ToolNotFound { name: name.to_string() })
}

/// A script of `tools/` that [`tool_script`] cannot find.
#[derive(Debug, thiserror::Error)]
#[error("cannot find tools/{name}: run from the project's folder or set PCMF_TOOLS to its tools/ folder")]
pub struct ToolNotFound {
    pub name: String,
}

/// The Python of the project's venv (`tools/setup-python.sh`: zarr-python and torch):
/// `$PCMF_PY_VENV/bin/python`, by default under `$HOME/.cache/pcm-factory/py-venv`.
pub fn venv_python() -> std::path::PathBuf {
    let venv = match std::env::var_os("PCMF_PY_VENV") {
        Some(v) => std::path::PathBuf::from(v),
        None => std::path::PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/pcm-factory/py-venv"),
    };
    venv.join("bin/python")
}

/// Linux: writing 5 to /proc/self/clear_refs resets the peak resident size (VmHWM).
pub fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident size of the process since start or the last reset, MiB (Linux).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = status.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
