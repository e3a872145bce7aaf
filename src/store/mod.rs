//! The sample store: a zarr v3 hierarchy written with zarrs (schema in `docs/store.md`).
//!
//! Every array is chunked along its first axis by shard (a run of `frames_per_shard`
//! frames), so shard g of every array is one file, written by one writer. The point arrays
//! use the sharding codec (inner chunks of `points_per_chunk` points, zstd) for per-sample
//! random access. A shard is staged in memory, each file is written to a temporary name and
//! renamed into place, and `shards/done[g]` is set last: a reader (or a resumed build) never
//! takes a half-written shard for a finished one.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::{json, Value};
use zarrs::array::codec::{ShardingCodecOptions, SubchunkWriteOrder, ZstdCodec};
use zarrs::array::{data_type, Array, ArrayBuilder, ArraySubset};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::{Group, GroupBuilder};
use zarrs::storage::store::MemoryStore;
use zarrs::storage::{ListableStorageTraits, ReadableStorageTraits};

use crate::sample::Task;

pub mod inspect;
pub mod loader;
pub mod points;

/// Written in the root attributes; a reader refuses other formats and versions.
pub const FORMAT: &str = "pcm-factory-samples";
/// Version 2 is sample contract v2 (`docs/contract.md`): shift targets after the inference
/// normalisation. Version 1 stores (targets before it) are refused with the command that
/// rebuilds them.
pub const FORMAT_VERSION: u64 = 2;
/// The sample contract the store's samples follow, recorded in the root attributes.
pub const CONTRACT_VERSION: u64 = 2;

#[derive(Debug, thiserror::Error)]
#[error("{reason}: {}", path.display())]
pub struct StoreError {
    pub reason: String,
    pub path: PathBuf,
}

fn serr(path: &Path, reason: impl std::fmt::Display) -> StoreError {
    StoreError { reason: reason.to_string(), path: path.to_path_buf() }
}

/// The shape of a store: how many frames, shards and samples, and the point capacity.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    pub n_frames: u64,
    pub frames_per_shard: u64,
    /// Samples per frame for [shift, focal] (0 = task absent).
    pub per_frame: [u64; 2],
    /// Points kept per sample at most (the voxel cap).
    pub max_points: u64,
    pub points_per_chunk: u64,
    pub zstd_level: i32,
}

impl Layout {
    pub fn n_shards(&self) -> u64 {
        self.n_frames.div_ceil(self.frames_per_shard).max(1)
    }

    pub fn tasks(&self) -> Vec<Task> {
        Task::ALL.into_iter().filter(|t| self.k(*t) > 0).collect()
    }

    pub fn k(&self, task: Task) -> u64 {
        self.per_frame[task as usize]
    }

    pub fn n_samples(&self, task: Task) -> u64 {
        self.n_frames * self.k(task)
    }

    /// Inner chunk length and the padded point axis (a multiple of it, >= max_points).
    pub fn point_chunking(&self) -> (u64, u64) {
        let n_chunks = self.max_points.div_ceil(self.points_per_chunk).max(1);
        let sub = self.max_points.div_ceil(n_chunks);
        (sub, sub * n_chunks)
    }

    /// Subchunks per sample's point axis.
    pub fn subchunks(&self) -> usize {
        let (sub, cap) = self.point_chunking();
        (cap / sub) as usize
    }

    /// A sample's coordinates compressed as its point subchunks.
    pub fn encode_cloud(&self, coords: &[Vec<u16>; 3]) -> Result<points::EncodedCloud, std::io::Error> {
        points::encode_cloud(coords, self.point_chunking().0 as usize, self.subchunks(), self.zstd_level)
    }

    /// Frames of shard g as a range of frame indices.
    pub fn shard_frames(&self, g: u64) -> std::ops::Range<u64> {
        let start = g * self.frames_per_shard;
        start..(start + self.frames_per_shard).min(self.n_frames)
    }

    fn zstd(&self) -> Vec<Arc<dyn zarrs::array::BytesToBytesCodecTraits>> {
        vec![Arc::new(ZstdCodec::new(self.zstd_level, false))]
    }

    /// Every array of the store: path, builder, and the number of trailing axes.
    fn arrays(&self) -> Vec<(String, ArrayBuilder)> {
        let s = self.frames_per_shard;
        let nf = self.n_frames.max(1);
        let mut out = Vec::new();
        let mut add = |path: String, shape: Vec<u64>, chunk: Vec<u64>, dt, fill: Value, names: Vec<&str>| {
            let fill: zarrs::array::FillValueMetadata = serde_json::from_value(fill).expect("fill value");
            let mut b = ArrayBuilder::new(shape, chunk, dt, fill);
            b.bytes_to_bytes_codecs(self.zstd()).dimension_names(Some(names));
            out.push((path, b));
        };
        add("/frames/source".into(), vec![nf], vec![s], data_type::uint16(), json!(0), vec!["frame"]);
        add("/frames/status".into(), vec![nf], vec![s], data_type::uint8(), json!(0), vec!["frame"]);
        add("/frames/size".into(), vec![nf, 2], vec![s, 2], data_type::uint16(), json!(0), vec!["frame", "wh"]);
        add("/frames/intrinsics".into(), vec![nf, 4], vec![s, 4], data_type::float32(), json!(0.0), vec!["frame", "fx_fy_cx_cy"]);
        add("/frames/window".into(), vec![nf, 4], vec![s, 4], data_type::uint16(), json!(0), vec!["frame", "x_y_w_h"]);
        add("/frames/norm".into(), vec![nf, 2], vec![s, 2], data_type::float32(), json!(0.0), vec!["frame", "offset_scale"]);
        add("/frames/valid_pixels".into(), vec![nf], vec![s], data_type::uint32(), json!(0), vec!["frame"]);
        add("/frames/split".into(), vec![nf], vec![s], data_type::uint8(), json!(0), vec!["frame"]);
        for path in ["/frames/id", "/frames/error"] {
            // vlen-utf8 (the string default) needs no bytes-to-bytes codec to be read
            // everywhere; zstd is still applied.
            add(path.into(), vec![nf], vec![s], data_type::string(), json!(""), vec!["frame"]);
        }
        add("/shards/done".into(), vec![self.n_shards()], vec![1], data_type::uint8(), json!(0), vec!["shard"]);
        let (sub, cap) = self.point_chunking();
        let mut sharded = Vec::new();
        for task in self.tasks() {
            let t = task.name();
            let (n, c) = (self.n_samples(task).max(1), s * self.k(task));
            let mut b = ArrayBuilder::new(vec![n, 3, cap], vec![c, 3, cap], data_type::uint16(), 0u16);
            // Subchunks in C order: zarrs' default (unordered) lays them out in the order
            // parallel encoding finishes, which would break byte-identical stores.
            let order = ShardingCodecOptions::default().with_subchunk_write_order(SubchunkWriteOrder::C);
            b.subchunk_shape(vec![1, 3, sub])
                .bytes_to_bytes_codecs(self.zstd())
                .codec_specific_options(zarrs::array::CodecSpecificOptions::default().with_option(order))
                .dimension_names(Some(["sample", "xyz", "point"]));
            sharded.push((format!("/{t}/points"), b));
            add(format!("/{t}/count"), vec![n], vec![c], data_type::uint32(), json!(0), vec!["sample"]);
            add(format!("/{t}/before_cap"), vec![n], vec![c], data_type::uint32(), json!(0), vec!["sample"]);
            add(format!("/{t}/dropped"), vec![n], vec![c], data_type::uint32(), json!(0), vec!["sample"]);
            add(format!("/{t}/origin"), vec![n, 3], vec![c, 3], data_type::int32(), json!(0), vec!["sample", "xyz"]);
            add(format!("/{t}/voxel_size"), vec![n], vec![c], data_type::float32(), json!(0.0), vec!["sample"]);
            add(format!("/{t}/target"), vec![n], vec![c], data_type::float32(), json!(0.0), vec!["sample"]);
            add(format!("/{t}/draw"), vec![n], vec![c], data_type::float32(), json!(0.0), vec!["sample"]);
            add(format!("/{t}/frame"), vec![n], vec![c], data_type::uint32(), json!(u32::MAX), vec!["sample"]);
            add(format!("/{t}/intrinsics"), vec![n, 4], vec![c, 4], data_type::float32(), json!(0.0), vec!["sample", "fx_fy_cx_cy"]);
            add(format!("/{t}/norm"), vec![n, 2], vec![c, 2], data_type::float32(), json!(0.0), vec!["sample", "offset_scale"]);
        }
        out.extend(sharded);
        out
    }
}

/// One shard's content, in the arrays' order (all vectors cover the full shard; slots of
/// frames that were skipped keep fill values).
#[derive(Clone, Debug, Default)]
pub struct ShardData {
    pub source: Vec<u16>,
    pub status: Vec<u8>,
    pub size: Vec<u16>,
    pub intrinsics: Vec<f32>,
    /// The window of the source frame the samples were made from: x, y, width, height
    /// (the whole frame unless its source is cropped).
    pub window: Vec<u16>,
    pub norm: Vec<f32>,
    pub valid_pixels: Vec<u32>,
    /// 0 train, 1 held out (validation).
    pub split: Vec<u8>,
    pub id: Vec<String>,
    pub error: Vec<String>,
    pub tasks: Vec<(Task, TaskShard)>,
}

#[derive(Clone, Debug, Default)]
pub struct TaskShard {
    /// Each sample's compressed point subchunks (None: an empty slot).
    pub points: Vec<Option<points::EncodedCloud>>,
    pub count: Vec<u32>,
    pub before_cap: Vec<u32>,
    pub dropped: Vec<u32>,
    pub origin: Vec<i32>,
    pub voxel_size: Vec<f32>,
    pub target: Vec<f32>,
    /// D* (shift) or a* (focal).
    pub draw: Vec<f32>,
    pub frame: Vec<u32>,
    pub intrinsics: Vec<f32>,
    /// The inference normalisation of the sample's map: offset, scale.
    pub norm: Vec<f32>,
}

/// Frame status codes in `frames/status`.
pub const STATUS_PENDING: u8 = 0;
pub const STATUS_OK: u8 = 1;
pub const STATUS_SKIPPED: u8 = 2;

impl ShardData {
    /// An empty shard of `n` frame slots (fill values everywhere).
    pub fn empty(layout: &Layout) -> Self {
        let s = layout.frames_per_shard as usize;
        let tasks = layout
            .tasks()
            .into_iter()
            .map(|t| {
                let c = s * layout.k(t) as usize;
                (
                    t,
                    TaskShard {
                        points: vec![None; c],
                        count: vec![0; c],
                        before_cap: vec![0; c],
                        dropped: vec![0; c],
                        origin: vec![0; c * 3],
                        voxel_size: vec![0.0; c],
                        target: vec![0.0; c],
                        draw: vec![0.0; c],
                        frame: vec![u32::MAX; c],
                        intrinsics: vec![0.0; c * 4],
                        norm: vec![0.0; c * 2],
                    },
                )
            })
            .collect();
        Self {
            source: vec![0; s],
            status: vec![STATUS_PENDING; s],
            size: vec![0; 2 * s],
            intrinsics: vec![0.0; 4 * s],
            window: vec![0; 4 * s],
            norm: vec![0.0; 2 * s],
            valid_pixels: vec![0; s],
            split: vec![0; s],
            id: vec![String::new(); s],
            error: vec![String::new(); s],
            tasks,
        }
    }
}

/// Writes a store. Cheap to share between threads.
pub struct StoreWriter {
    root: PathBuf,
    layout: Layout,
    fs: Arc<FilesystemStore>,
}

impl StoreWriter {
    /// Creates the store, or opens an existing one built with the same `attrs` (config,
    /// sources, layout) to resume it. Another build's store is an error, never overwritten.
    pub fn create_or_open(root: &Path, layout: Layout, attrs: serde_json::Map<String, Value>) -> Result<Self, StoreError> {
        std::fs::create_dir_all(root).map_err(|e| serr(root, format!("cannot create store ({})", e.kind())))?;
        let fs = Arc::new(FilesystemStore::new(root).map_err(|e| serr(root, e))?);
        let writer = Self { root: root.to_path_buf(), layout, fs };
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
        let key = self.root.join(format!("shards/done/c/{g}"));
        if !key.is_file() {
            return Ok(false);
        }
        let arr = Array::open(self.fs.clone(), "/shards/done").map_err(|e| serr(&self.root, e))?;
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
        let key = self.root.join(format!("shards/done/c/{g}"));
        match std::fs::remove_file(&key) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(serr(&key, format!("cannot remove ({})", e.kind()))),
            _ => Ok(()),
        }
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
        for (path, a) in arrays.iter().filter(|(p, _)| p.as_str() != "/shards/done") {
            let key = format!("{}/c/{g}{}", path.trim_start_matches('/'), "/0".repeat(a.dimensionality() - 1));
            let stored = mem.get(&zarrs::storage::StoreKey::new(key.clone()).map_err(|e| serr(root, e))?).map_err(|e| serr(root, e))?;
            if stored.is_none() {
                let stale = self.root.join(&key);
                match std::fs::remove_file(&stale) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(serr(&stale, format!("cannot remove ({})", e.kind()))),
                    _ => {}
                }
            }
        }
        // The marker is written only once everything else is in place.
        let done = Arc::new(MemoryStore::new());
        let arr = self.layout.arrays().into_iter().find(|(p, _)| p == "/shards/done").expect("done array").1;
        arr.build(done.clone(), "/shards/done").map_err(|e| serr(root, e))?.store_chunk(&[g], &[1u8][..]).map_err(|e| serr(root, e))?;
        self.commit(&done, |_| true)
    }

    /// Copies every chunk/metadata key of `mem` that `keep` accepts to disk, each by
    /// write-to-temporary then rename (atomic on POSIX file systems).
    fn commit(&self, mem: &MemoryStore, keep: impl Fn(&str) -> bool) -> Result<(), StoreError> {
        let keys = mem.list().map_err(|e| serr(&self.root, e))?;
        for key in keys {
            if !keep(key.as_str()) {
                continue;
            }
            let bytes = mem.get(&key).map_err(|e| serr(&self.root, e))?.unwrap_or_default();
            let dest = self.root.join(key.as_str());
            write_atomic(&dest, &bytes)?;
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
trait PutData {
    fn put(&self, array: &Array<MemoryStore>, idx: &[u64]) -> Result<(), zarrs::array::ArrayError>;
}

impl<T: zarrs::array::Element> PutData for Vec<T> {
    fn put(&self, array: &Array<MemoryStore>, idx: &[u64]) -> Result<(), zarrs::array::ArrayError> {
        array.store_chunk(idx, &self[..])
    }
}

/// Removes temporary files a killed writer left behind (they are never read).
/// The file a process holds while it creates a new store's skeleton (its PID inside).
const CLAIM: &str = ".pcmf-creating";

/// Removes temporaries left by processes of this host that died; those of live processes
/// (other parts writing into the same store right now) are theirs to rename, and those of
/// other hosts (a store on a shared file system) cannot be checked from here and are left.
fn remove_stale_temporaries(root: &Path) {
    let host = host_tag();
    for e in walkdir::WalkDir::new(root).into_iter().filter_map(Result::ok) {
        let name = e.file_name().to_string_lossy();
        if e.file_type().is_file() && name.starts_with('.') && name.contains(".tmp-") {
            let mut fields = name.rsplit_once(".tmp-").map(|(_, rest)| rest.split('-')).into_iter().flatten();
            let pid = fields.next().and_then(|p| p.parse::<i32>().ok());
            let same_host = fields.next() == Some(host.as_str());
            if same_host && !pid.is_some_and(process_alive) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// This host, as 8 hex digits of a hash of its name (temporaries carry it beside the PID).
fn host_tag() -> String {
    static TAG: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TAG.get_or_init(|| {
        let mut buf = [0u8; 256];
        // SAFETY: gethostname writes at most buf.len() bytes into buf.
        let n = if unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0 { buf.iter().position(|&b| b == 0).unwrap_or(buf.len()) } else { 0 };
        format!("{:08x}", crate::util::seed::derive(0, &[&buf[..n]]) as u32)
    })
    .clone()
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
fn process_alive(pid: i32) -> bool {
    if pid as u32 == std::process::id() {
        return true;
    }
    // SAFETY: kill with signal 0 only checks for the process; it has no effect on it.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Writes `bytes` to `dest` through a temporary file in the same folder and a rename.
pub fn write_atomic(dest: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let dir = dest.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| serr(dir, format!("cannot create folder ({})", e.kind())))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}-{}-{:?}",
        dest.file_name().and_then(|n| n.to_str()).unwrap_or("x"),
        std::process::id(),
        host_tag(),
        std::thread::current().id()
    ));
    if let Err(e) = write_checked(&tmp, bytes) {
        // A half-written temporary is removed: nothing half-written is left behind.
        let _ = std::fs::remove_file(&tmp);
        return Err(serr(dest, format!("cannot write ({})", e.kind())));
    }
    std::fs::rename(&tmp, dest).map_err(|e| serr(dest, format!("cannot rename into place ({})", e.kind())))
}

/// The environment variable that makes this process's store writes fail once they have
/// written more than its value in bytes, as a full disk does: the fault-injection hook of
/// the build's fault tests (a size-limited file system needs privileges CI does not have).
pub const FAULT_DISK_FULL_ENV: &str = "PCMF_FAULT_DISK_FULL_AFTER_BYTES";
/// The same for an output folder that becomes read-only (remounted, or its permissions
/// changed: root, as CI runs, is not stopped by permissions): past the limit every write is
/// refused before it writes anything.
pub const FAULT_READ_ONLY_ENV: &str = "PCMF_FAULT_READ_ONLY_AFTER_BYTES";

fn write_checked(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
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

/// One stored sample, decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredSample {
    pub target: f32,
    /// D* (shift) or a* (focal).
    pub draw: f32,
    pub frame: u32,
    pub voxel_size: f32,
    pub origin: [i32; 3],
    pub intrinsics: [f32; 4],
    /// The inference normalisation of the sample's map: offset, scale.
    pub norm: [f32; 2],
    pub before_cap: u32,
    pub dropped: u32,
    /// Points (voxel centres) in normalised-depth units, [3][n].
    pub xyz: [Vec<f32>; 3],
}

/// Reads a store written by [`StoreWriter`].
pub struct StoreReader {
    root: PathBuf,
    fs: Arc<FilesystemStore>,
    attrs: serde_json::Map<String, Value>,
}

impl StoreReader {
    pub fn open(root: &Path) -> Result<Self, StoreError> {
        if !root.join("zarr.json").is_file() {
            return Err(serr(root, "not a store (no zarr.json)"));
        }
        let fs = Arc::new(FilesystemStore::new(root).map_err(|e| serr(root, e))?);
        let g = Group::open(fs.clone(), "/").map_err(|e| serr(root, format!("not a readable store ({e})")))?;
        let attrs = g.attributes().clone();
        if attrs.get("format").and_then(|v| v.as_str()) != Some(FORMAT) {
            return Err(serr(root, format!("not a {FORMAT} store")));
        }
        match attrs.get("format_version").and_then(|v| v.as_u64()) {
            Some(FORMAT_VERSION) => {}
            Some(1) => {
                return Err(serr(
                    root,
                    format!(
                        "store format version 1 (sample contract v1: shift targets before the inference normalisation, which a network can read off the cloud's size), this tool reads version {FORMAT_VERSION}; rebuild it with `pcmf build --config <its config> --out <new folder>`"
                    ),
                ))
            }
            v => return Err(serr(root, format!("store format version {v:?}, this tool reads {FORMAT_VERSION}"))),
        }
        Ok(Self { root: root.to_path_buf(), fs, attrs })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn attributes(&self) -> &serde_json::Map<String, Value> {
        &self.attrs
    }

    pub fn has_task(&self, task: Task) -> bool {
        self.root.join(task.name()).join("zarr.json").is_file()
    }

    fn array(&self, path: &str) -> Result<Array<FilesystemStore>, StoreError> {
        Array::open(self.fs.clone(), path).map_err(|e| serr(&self.root, format!("{path}: {e}")))
    }

    /// A whole 1-D or 2-D per-frame/per-sample array, flattened.
    pub fn read_all<T: zarrs::array::ElementOwned>(&self, path: &str) -> Result<Vec<T>, StoreError> {
        let a = self.array(path)?;
        a.retrieve_array_subset::<Vec<T>>(&a.subset_all()).map_err(|e| serr(&self.root, format!("{path}: {e}")))
    }

    fn read_range<T: zarrs::array::ElementOwned>(&self, path: &str, i: u64, trailing: &[u64]) -> Result<Vec<T>, StoreError> {
        let a = self.array(path)?;
        let ranges: Vec<std::ops::Range<u64>> = std::iter::once(i..i + 1).chain(trailing.iter().map(|&n| 0..n)).collect();
        a.retrieve_array_subset::<Vec<T>>(&ArraySubset::new_with_ranges(&ranges)).map_err(|e| serr(&self.root, format!("{path}: {e}")))
    }

    /// Sample i of a task, or None for an empty slot (skipped frame or unbuilt shard).
    pub fn sample(&self, task: Task, i: u64) -> Result<Option<StoredSample>, StoreError> {
        let t = task.name();
        let count = self.read_range::<u32>(&format!("/{t}/count"), i, &[])?[0] as u64;
        if count == 0 {
            return Ok(None);
        }
        let pts = self.read_range::<u16>(&format!("/{t}/points"), i, &[3, count])?;
        let one_f = |name: &str| self.read_range::<f32>(&format!("/{t}/{name}"), i, &[]).map(|v| v[0]);
        let one_u = |name: &str| self.read_range::<u32>(&format!("/{t}/{name}"), i, &[]).map(|v| v[0]);
        let o = self.read_range::<i32>(&format!("/{t}/origin"), i, &[3])?;
        let k = self.read_range::<f32>(&format!("/{t}/intrinsics"), i, &[4])?;
        let norm = self.read_range::<f32>(&format!("/{t}/norm"), i, &[2])?;
        let vs = one_f("voxel_size")?;
        let n = count as usize;
        let xyz = std::array::from_fn(|a| pts[a * n..(a + 1) * n].iter().map(|&c| (o[a] as f32 + c as f32) * vs).collect());
        Ok(Some(StoredSample {
            target: one_f("target")?,
            draw: one_f("draw")?,
            frame: one_u("frame")?,
            voxel_size: vs,
            origin: [o[0], o[1], o[2]],
            intrinsics: [k[0], k[1], k[2], k[3]],
            norm: [norm[0], norm[1]],
            before_cap: one_u("before_cap")?,
            dropped: one_u("dropped")?,
            xyz,
        }))
    }

    /// Bytes on disk under a task's group (all its arrays).
    pub fn task_bytes(&self, task: Task) -> u64 {
        dir_bytes(&self.root.join(task.name()))
    }

    pub fn total_bytes(&self) -> u64 {
        dir_bytes(&self.root)
    }
}

fn dir_bytes(dir: &Path) -> u64 {
    walkdir::WalkDir::new(dir).into_iter().filter_map(Result::ok).filter(|e| e.file_type().is_file()).filter_map(|e| e.metadata().ok()).map(|m| m.len()).sum()
}

/// Everything a trainer needs of one task of a store: the per-sample table in memory (small)
/// and the point array kept open for per-sample reads (large, read on demand).
pub struct TaskSamples {
    pub task: Task,
    /// Points per sample (0 = empty slot: a skipped frame or an unbuilt shard).
    pub count: Vec<u32>,
    pub target: Vec<f32>,
    pub frame: Vec<u32>,
    /// 1 when the sample's frame is held out for validation.
    pub held_out: Vec<bool>,
    origin: Vec<i32>,
    voxel_size: Vec<f32>,
    points: Array<FilesystemStore>,
    root: PathBuf,
}

impl StoreReader {
    /// Opens one task for training; errors name the store when the task is absent.
    pub fn task_samples(&self, task: Task) -> Result<TaskSamples, StoreError> {
        if !self.has_task(task) {
            let have: Vec<_> = Task::ALL.into_iter().filter(|t| self.has_task(*t)).map(|t| t.name()).collect();
            return Err(serr(&self.root, format!("store has no {} samples (it has: {})", task.name(), have.join(", "))));
        }
        let t = task.name();
        let frame: Vec<u32> = self.read_all(&format!("/{t}/frame"))?;
        let split: Vec<u8> = self.read_all("/frames/split")?;
        let held_out = frame.iter().map(|&f| split.get(f as usize).copied().unwrap_or(0) == 1).collect();
        Ok(TaskSamples {
            task,
            count: self.read_all(&format!("/{t}/count"))?,
            target: self.read_all(&format!("/{t}/target"))?,
            frame,
            held_out,
            origin: self.read_all(&format!("/{t}/origin"))?,
            voxel_size: self.read_all(&format!("/{t}/voxel_size"))?,
            points: self.array(&format!("/{t}/points"))?,
            root: self.root.clone(),
        })
    }
}

impl TaskSamples {
    pub fn len(&self) -> usize {
        self.count.len()
    }

    pub fn is_empty(&self) -> bool {
        self.count.is_empty()
    }

    /// Sample ids with points, in the training (false) or held-out (true) split.
    pub fn ids(&self, held_out: bool) -> Vec<u64> {
        (0..self.len()).filter(|&i| self.count[i] > 0 && self.held_out[i] == held_out).map(|i| i as u64).collect()
    }

    /// Sample i's points (voxel centres, normalised-depth units) as [3][count].
    pub fn xyz(&self, i: u64) -> Result<[Vec<f32>; 3], StoreError> {
        let n = self.count[i as usize] as u64;
        let subset = ArraySubset::new_with_ranges(&[i..i + 1, 0..3, 0..n]);
        let pts: Vec<u16> =
            self.points.retrieve_array_subset::<Vec<u16>>(&subset).map_err(|e| serr(&self.root, format!("{}/points sample {i}: {e}", self.task.name())))?;
        let (o, vs) = (&self.origin[i as usize * 3..i as usize * 3 + 3], self.voxel_size[i as usize]);
        let n = n as usize;
        Ok(std::array::from_fn(|a| pts[a * n..(a + 1) * n].iter().map(|&c| (o[a] as f32 + c as f32) * vs).collect()))
    }
}
