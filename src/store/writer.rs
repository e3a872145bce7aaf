//! Writing a store: the skeleton, then shard by shard through an in-memory zarr store
//! whose keys are committed as files (temporary name, then rename), `shards/done` last.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::Value;
use zarrs::array::Array;
use zarrs::filesystem::FilesystemStore;
use zarrs::group::{Group, GroupBuilder};
use zarrs::storage::store::MemoryStore;
use zarrs::storage::{ListableStorageTraits, ReadableStorageTraits};

use super::points;

use super::{locks::*, schema::*, Storage};
use super::{serr, StoreError};

/// Writes a store: reads what is there through zarrs' file system store, writes every key
/// through a [`Storage`]. Cheap to share between threads.
pub struct StoreWriter {
    root: PathBuf,
    layout: Layout,
    fs: Arc<FilesystemStore>,
    storage: Arc<dyn Storage>,
    /// `shards/done`, opened once (every shard of a resumed build asks it).
    done: std::sync::OnceLock<Array<FilesystemStore>>,
}

impl StoreWriter {
    /// Creates the store, or opens an existing one built with the same `attrs` (config,
    /// sources, layout) to resume it. Another build's store is an error, never overwritten.
    /// Its keys are written through `storage` (a [`super::FileStorage`] of `root`, or an
    /// adapter around one).
    pub fn create_or_open(root: &Path, layout: Layout, attrs: serde_json::Map<String, Value>, storage: Arc<dyn Storage>) -> Result<Self, StoreError> {
        std::fs::create_dir_all(root).map_err(|e| serr(root, format!("cannot create store ({})", e.kind())))?;
        let fs = Arc::new(FilesystemStore::new(root).map_err(|e| serr(root, e))?);
        let writer = Self { root: root.to_path_buf(), layout, fs, storage, done: std::sync::OnceLock::new() };
        remove_stale_temporaries(root);
        // Two builds started together on one new folder: the one that creates the claim file
        // writes the skeleton; the other waits for it and then checks it like any existing store.
        let claim = root.join(CLAIM);
        let t0 = std::time::Instant::now();
        loop {
            if root.join("zarr.json").is_file() {
                writer.check_same_build(&attrs)?;
                return Ok(writer);
            }
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&claim) {
                Ok(mut f) => {
                    use std::io::Write as _;
                    let _ = writeln!(f, "{}", std::process::id());
                    break;
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let owner = std::fs::read_to_string(&claim).ok().and_then(|t| t.trim().parse::<i32>().ok());
                    if owner.is_some_and(|pid| !process_alive(pid)) {
                        // Its creator died before finishing the skeleton: start again.
                        let _ = std::fs::remove_file(&claim);
                    } else if t0.elapsed() > std::time::Duration::from_secs(60) {
                        return Err(serr(&claim, "another process has been creating this store for a minute; if none is, remove this file"));
                    }
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
                Err(e) => return Err(serr(&claim, format!("cannot create ({})", e.kind()))),
            }
        }
        let others = std::fs::read_dir(root).map(|d| d.filter_map(Result::ok).any(|e| e.file_name() != CLAIM)).unwrap_or(false);
        if others {
            let _ = std::fs::remove_file(&claim);
            return Err(serr(root, "output folder exists and is not a store; choose a new --out"));
        }
        let mem = Arc::new(MemoryStore::new());
        let mut root_group = GroupBuilder::new().build(mem.clone(), "/").map_err(|e| serr(root, e))?;
        *root_group.attributes_mut() = attrs;
        let mut groups = vec!["/frames".to_string(), "/shards".to_string()];
        groups.extend(writer.layout.tasks().iter().map(|t| format!("/{}", t.name())));
        for g in groups {
            GroupBuilder::new().build(mem.clone(), &g).map_err(|e| serr(root, e))?.store_metadata().map_err(|e| serr(root, e))?;
        }
        for (path, b) in writer.layout.arrays() {
            b.build(mem.clone(), &path).map_err(|e| serr(root, e))?.store_metadata().map_err(|e| serr(root, e))?;
        }
        // The root metadata goes last: its presence marks a complete skeleton.
        writer.commit(&mem, |k| k != "zarr.json")?;
        root_group.store_metadata().map_err(|e| serr(root, e))?;
        writer.commit(&mem, |k| k == "zarr.json")?;
        let _ = std::fs::remove_file(&claim);
        Ok(writer)
    }

    /// Refuses a store made by another build (its format, config, sources or frame count).
    fn check_same_build(&self, attrs: &serde_json::Map<String, Value>) -> Result<(), StoreError> {
        let root = &self.root;
        let existing = Group::open(self.fs.clone(), "/").map_err(|e| serr(root, format!("not a readable store ({e})")))?;
        let old = existing.attributes();
        for key in ["format", "format_version", "config", "sources", "n_frames"] {
            if old.get(key) != attrs.get(key) {
                return Err(serr(root, format!("store exists with a different '{key}' (another build?); choose a new --out")));
            }
        }
        Ok(())
    }

    /// Whether shard g was completely written (by this or an earlier run or part).
    pub fn is_done(&self, g: u64) -> Result<bool, StoreError> {
        let arr = self.done_array()?;
        if !self.root.join(arr.chunk_key(&[g]).as_str()).is_file() {
            return Ok(false);
        }
        // A marker that cannot be decoded counts as not done: the shard is rewritten.
        Ok(arr.retrieve_chunk::<Vec<u8>>(&[g]).map(|v| v.first() == Some(&1)).unwrap_or(false))
    }

    /// Whether shard g holds frames that were skipped (bad input).
    pub fn has_skipped_frames(&self, g: u64) -> Result<bool, StoreError> {
        let arr = Array::open(self.fs.clone(), "/frames/status").map_err(|e| serr(&self.root, e))?;
        let status = arr.retrieve_chunk::<Vec<u8>>(&[g]).map_err(|e| serr(&self.root, format!("frames/status: {e}")))?;
        Ok(status.contains(&STATUS_SKIPPED))
    }

    /// Marks shard g as not done (it will be rewritten).
    pub fn unmark_done(&self, g: u64) -> Result<(), StoreError> {
        self.storage.remove(self.done_array()?.chunk_key(&[g]).as_str())
    }

    fn done_array(&self) -> Result<&Array<FilesystemStore>, StoreError> {
        if let Some(a) = self.done.get() {
            return Ok(a);
        }
        let a = Array::open(self.fs.clone(), "/shards/done").map_err(|e| serr(&self.root, e))?;
        Ok(self.done.get_or_init(|| a))
    }

    /// Encodes and writes shard g, then marks it done.
    pub fn write_shard(&self, g: u64, d: &ShardData) -> Result<(), StoreError> {
        let mem = Arc::new(MemoryStore::new());
        let root = &self.root;
        let arrays: std::collections::HashMap<String, Array<MemoryStore>> =
            self.layout.arrays().into_iter().map(|(p, b)| b.build(mem.clone(), &p).map(|a| (p, a)).map_err(|e| serr(root, e))).collect::<Result<_, _>>()?;
        let put = |path: &str, data: &dyn PutData| -> Result<(), StoreError> {
            let a = &arrays[path];
            let mut idx = vec![0u64; a.dimensionality()];
            idx[0] = g;
            data.put(a, &idx).map_err(|e| serr(root, format!("{path}: {e}")))
        };
        put("/frames/source", &d.source)?;
        put("/frames/status", &d.status)?;
        put("/frames/size", &d.size)?;
        put("/frames/intrinsics", &d.intrinsics)?;
        put("/frames/window", &d.window)?;
        put("/frames/norm", &d.norm)?;
        put("/frames/valid_pixels", &d.valid_pixels)?;
        put("/frames/split", &d.split)?;
        put("/frames/id", &d.id)?;
        put("/frames/error", &d.error)?;
        for (task, t) in &d.tasks {
            let n = task.name();
            let a = &arrays[&format!("/{n}/points")];
            let clouds: Vec<Option<&points::EncodedCloud>> = t.points.iter().map(Option::as_ref).collect();
            if let Some(bytes) = points::assemble_shard(&clouds, self.layout.subchunks()) {
                // SAFETY: encode_cloud + assemble_shard write the array's own codec chain (tested against zarrs).
                unsafe { a.store_encoded_chunk(&[g, 0, 0], zarrs::storage::Bytes::from(bytes)) }.map_err(|e| serr(root, format!("/{n}/points: {e}")))?;
            }
            put(&format!("/{n}/count"), &t.count)?;
            put(&format!("/{n}/before_cap"), &t.before_cap)?;
            put(&format!("/{n}/dropped"), &t.dropped)?;
            put(&format!("/{n}/origin"), &t.origin)?;
            put(&format!("/{n}/voxel_size"), &t.voxel_size)?;
            put(&format!("/{n}/target"), &t.target)?;
            put(&format!("/{n}/draw"), &t.draw)?;
            put(&format!("/{n}/frame"), &t.frame)?;
            put(&format!("/{n}/intrinsics"), &t.intrinsics)?;
            put(&format!("/{n}/norm"), &t.norm)?;
        }
        self.commit(&mem, |_| true)?;
        // A chunk left all fill values is not written at all; one on disk from an earlier
        // write of this shard (a retry of skipped frames) is stale and goes.
        for (_, a) in arrays.iter().filter(|(p, _)| p.as_str() != "/shards/done") {
            let mut idx = vec![0u64; a.dimensionality()];
            idx[0] = g;
            let key = a.chunk_key(&idx);
            if mem.get(&key).map_err(|e| serr(root, e))?.is_none() {
                self.storage.remove(key.as_str())?;
            }
        }
        // The marker is written only once everything else is in place.
        let done = Arc::new(MemoryStore::new());
        let arr = self.layout.arrays().into_iter().find(|(p, _)| p == "/shards/done").expect("done array").1;
        arr.build(done.clone(), "/shards/done").map_err(|e| serr(root, e))?.store_chunk(&[g], &[1u8][..]).map_err(|e| serr(root, e))?;
        self.commit(&done, |_| true)
    }

    /// Copies every chunk/metadata key of `mem` that `keep` accepts to the storage, each
    /// whole or not at all.
    fn commit(&self, mem: &MemoryStore, keep: impl Fn(&str) -> bool) -> Result<(), StoreError> {
        let keys = mem.list().map_err(|e| serr(&self.root, e))?;
        for key in keys {
            if !keep(key.as_str()) {
                continue;
            }
            let bytes = mem.get(&key).map_err(|e| serr(&self.root, e))?.unwrap_or_default();
            self.storage.put(key.as_str(), &bytes)?;
        }
        Ok(())
    }

    /// Rewrites the root attributes with `extra` merged in (e.g. final counts).
    pub fn update_root_attributes(&self, extra: serde_json::Map<String, Value>) -> Result<(), StoreError> {
        let mem = Arc::new(MemoryStore::new());
        let existing = Group::open(self.fs.clone(), "/").map_err(|e| serr(&self.root, e))?;
        let mut attrs = existing.attributes().clone();
        attrs.extend(extra);
        let mut g = GroupBuilder::new().build(mem.clone(), "/").map_err(|e| serr(&self.root, e))?;
        *g.attributes_mut() = attrs;
        g.store_metadata().map_err(|e| serr(&self.root, e))?;
        self.commit(&mem, |k| k == "zarr.json")
    }
}

/// A column of shard data that can be stored as one chunk (erases the element type).
pub(super) trait PutData {
    fn put(&self, array: &Array<MemoryStore>, idx: &[u64]) -> Result<(), zarrs::array::ArrayError>;
}

impl<T: zarrs::array::Element> PutData for Vec<T> {
    fn put(&self, array: &Array<MemoryStore>, idx: &[u64]) -> Result<(), zarrs::array::ArrayError> {
        array.store_chunk(idx, &self[..])
    }
}
