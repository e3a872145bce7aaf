//! The store's shape ([`Layout`]) and one shard's data as the build stages it.

use std::sync::Arc;

use serde_json::{json, Value};
use zarrs::array::codec::{ShardingCodecOptions, SubchunkWriteOrder, ZstdCodec};
use zarrs::array::{data_type, ArrayBuilder};

use super::points;
use crate::sample::Task;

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
    pub(super) fn arrays(&self) -> Vec<(String, ArrayBuilder)> {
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
