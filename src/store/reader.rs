//! Reading a store: its attributes, arrays, samples and the per-task sample tables.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::Value;
use zarrs::array::{Array, ArraySubset};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::Group;

use crate::geometry::voxel::VoxelCloud;
use crate::sample::Task;

use super::{serr, StoreError, FORMAT, FORMAT_VERSION};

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
    /// Points (voxel centres) in normalised-depth units, `[3][n]`.
    pub xyz: [Vec<f32>; 3],
}

/// Reads a store written by [`super::StoreWriter`].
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

    /// The build config the store was made from (its `config` attribute; null if absent).
    pub fn build_config(&self) -> Value {
        self.attrs.get("config").cloned().unwrap_or_default()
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
        let (size, k): (Vec<u16>, Vec<f32>) = (self.read_all("/frames/size")?, self.read_all(&format!("/{t}/intrinsics"))?);
        let view = frame
            .iter()
            .enumerate()
            .map(|(i, &f)| match size.get(2 * f as usize + 1) {
                Some(&h) if k[4 * i + 1] > 0.0 => crate::geometry::camera::view_tangent(h as f64, k[4 * i + 1] as f64) as f32,
                _ => 0.0,
            })
            .collect();
        Ok(TaskSamples {
            task,
            count: self.read_all(&format!("/{t}/count"))?,
            target: self.read_all(&format!("/{t}/target"))?,
            frame,
            held_out,
            view,
            origin: self.read_all(&format!("/{t}/origin"))?,
            voxel_size: self.read_all(&format!("/{t}/voxel_size"))?,
            points: self.array(&format!("/{t}/points"))?,
            root: self.root.clone(),
        })
    }
}

pub(super) fn dir_bytes(dir: &Path) -> u64 {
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
    /// tan(vfov / 2) of the view the sample's cloud was unprojected with: (height / 2) / fy
    /// of `<task>/intrinsics` and the frame's `frames/size` (0 for an empty slot).
    pub view: Vec<f32>,
    origin: Vec<i32>,
    voxel_size: Vec<f32>,
    points: Array<FilesystemStore>,
    root: PathBuf,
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

    /// Sample i's voxelised cloud as stored (voxel indices, grid corner and voxel edge).
    pub fn cloud(&self, i: u64) -> Result<VoxelCloud, StoreError> {
        let n = self.count[i as usize] as u64;
        let subset = ArraySubset::new_with_ranges(&[i..i + 1, 0..3, 0..n]);
        let pts: Vec<u16> =
            self.points.retrieve_array_subset::<Vec<u16>>(&subset).map_err(|e| serr(&self.root, format!("{}/points sample {i}: {e}", self.task.name())))?;
        let o = &self.origin[i as usize * 3..i as usize * 3 + 3];
        let n = n as usize;
        Ok(VoxelCloud {
            voxel_size: self.voxel_size[i as usize],
            origin: [o[0], o[1], o[2]],
            coords: std::array::from_fn(|a| pts[a * n..(a + 1) * n].to_vec()),
            before_cap: n,
        })
    }

    /// Sample i's points (voxel centres, normalised-depth units) as `[3][count]`.
    pub fn xyz(&self, i: u64) -> Result<[Vec<f32>; 3], StoreError> {
        Ok(self.cloud(i)?.xyz())
    }
}
