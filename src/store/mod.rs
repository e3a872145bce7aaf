//! The sample store: a zarr v3 hierarchy written with zarrs (schema in `docs/store.md`).
//!
//! Every array is chunked along its first axis by shard (a run of `frames_per_shard`
//! frames), so shard g of every array is one file, written by one writer. The point arrays
//! use the sharding codec (inner chunks of `points_per_chunk` points, zstd) for per-sample
//! random access. A shard is staged in memory, each file is written to a temporary name and
//! renamed into place, and `shards/done[g]` is set last: a reader (or a resumed build) never
//! takes a half-written shard for a finished one.
//!
//! `schema` holds the shape and a shard's data, `writer` and `reader` the two directions,
//! `locks` the claim and part-lock protocol, `storage` where the keys are written.

use std::path::Path;

pub mod inspect;
pub mod loader;
pub mod points;

mod locks;
mod reader;
mod schema;
mod storage;
mod writer;

pub use locks::PartLock;
pub use reader::{StoreReader, StoredSample, TaskSamples};
pub use schema::{Layout, ShardData, TaskShard, STATUS_OK, STATUS_PENDING, STATUS_SKIPPED};
pub use storage::{FileStorage, Storage};
pub use writer::StoreWriter;

/// Written in the root attributes; a reader refuses other formats and versions.
pub const FORMAT: &str = "pcm-factory-samples";

/// Version 2 is sample contract v2 (`docs/contract.md`): shift targets after the inference
/// normalisation. Version 1 stores (targets before it) are refused with the command that
/// rebuilds them.
pub const FORMAT_VERSION: u64 = 2;

/// The sample contract the store's samples follow, recorded in the root attributes.
pub const CONTRACT_VERSION: u64 = 2;

/// A store that cannot be read or written (one line: `reason: path`).
pub type StoreError = crate::util::PathError;

fn serr(path: &Path, reason: impl std::fmt::Display) -> StoreError {
    StoreError { reason: reason.to_string(), path: path.to_path_buf() }
}
