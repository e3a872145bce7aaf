//! One shard of a task's `points` array, encoded straight from the samples' voxel lists.
//!
//! The array is `[samples, 3, capacity]` uint16 with subchunks `[1, 3, sub]`, bytes (little
//! endian) then zstd inside, and the shard index (offset, length as uint64 pairs, `u64::MAX`
//! for a missing subchunk) at the end with a crc32c. zarrs' own sharding encoder wants the
//! dense shard, padding included: 64 frames x 2 tasks x 3 x 100,352 zeros (77 MB) zeroed,
//! copied and scanned per shard, more than the whole sample maker costs. This writes the
//! same bytes (tested against zarrs in `tests`) from the occupied subchunks only.

/// One sample's point subchunks, compressed: made by the worker that made the sample, while
/// its coordinates are still in cache (a shard's raw clouds were 77 MB, read back from memory
/// when the shard was written), and a few kilobytes to hold until then.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EncodedCloud {
    /// Points in the cloud.
    pub points: usize,
    /// Subchunk j's zstd frame, or `None` when it is all fill (left out, as zarrs does).
    pub subchunks: Vec<Option<Vec<u8>>>,
}

/// Compresses a cloud's `[x, y, z]` voxel indices (all the same length) into subchunks of
/// `sub` points, at most `n_sub` of them.
pub fn encode_cloud(cloud: &[Vec<u16>; 3], sub: usize, n_sub: usize, zstd_level: i32) -> Result<EncodedCloud, std::io::Error> {
    let n = cloud[0].len();
    let subchunks = (0..n.div_ceil(sub).min(n_sub))
        .map(|j| {
            let (start, end) = (j * sub, n.min((j + 1) * sub));
            // The subchunk [1, 3, sub] in C order: x then y then z, each zero-padded.
            let mut raw = vec![0u8; 3 * sub * 2];
            for (a, axis) in cloud.iter().enumerate() {
                let dst = &mut raw[a * sub * 2..];
                for (k, &v) in axis[start..end].iter().enumerate() {
                    dst[2 * k..2 * k + 2].copy_from_slice(&v.to_le_bytes());
                }
            }
            // An all-fill subchunk is left out, as zarrs does (one point at the origin).
            if raw.iter().all(|&b| b == 0) {
                return Ok(None);
            }
            COMPRESSOR.with(|cell| {
                let mut slot = cell.borrow_mut();
                if slot.as_ref().is_none_or(|(level, _)| *level != zstd_level) {
                    let mut c = zstd::bulk::Compressor::new(zstd_level)?;
                    c.include_checksum(false)?;
                    *slot = Some((zstd_level, c));
                }
                slot.as_mut().expect("set above").1.compress(&raw).map(Some)
            })
        })
        .collect::<Result<_, std::io::Error>>()?;
    Ok(EncodedCloud { points: n, subchunks })
}

/// Lays out the shard from its samples' compressed subchunks (`None`: an empty slot).
/// Returns `None` when every subchunk is fill (zarrs then writes no chunk at all).
pub fn assemble_shard(clouds: &[Option<&EncodedCloud>], n_sub: usize) -> Option<Vec<u8>> {
    let total_sub = clouds.len() * n_sub;
    let mut index = vec![u64::MAX; 2 * total_sub];
    let bytes: usize = clouds.iter().flatten().flat_map(|c| c.subchunks.iter().flatten()).map(Vec::len).sum();
    if bytes == 0 {
        return None;
    }
    let mut shard = Vec::with_capacity(bytes + 16 * total_sub + 4);
    for (s, c) in clouds.iter().enumerate() {
        for (j, sc) in c.iter().flat_map(|c| c.subchunks.iter().enumerate()) {
            if let Some(b) = sc {
                let i = s * n_sub + j;
                index[2 * i] = shard.len() as u64;
                index[2 * i + 1] = b.len() as u64;
                shard.extend_from_slice(b);
            }
        }
    }
    let index_bytes: Vec<u8> = index.iter().flat_map(|v| v.to_le_bytes()).collect();
    shard.extend_from_slice(&index_bytes);
    shard.extend_from_slice(&crc32c::crc32c(&index_bytes).to_le_bytes());
    Some(shard)
}

thread_local! {
    // A zstd context per thread: creating one per subchunk (as zarrs does) allocates and
    // clears its tables every time; reuse gives the same bytes.
    static COMPRESSOR: std::cell::RefCell<Option<(i32, zstd::bulk::Compressor<'static>)>> = const { std::cell::RefCell::new(None) };
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use zarrs::storage::store::MemoryStore;
    use zarrs::storage::ReadableStorageTraits;

    use super::*;
    use crate::store::Layout;

    /// The bytes zarrs writes for the dense shard, and ours, for the same samples.
    fn both(layout: &Layout, clouds: &[Option<[Vec<u16>; 3]>]) -> (Option<Vec<u8>>, Option<Vec<u8>>) {
        let (sub, cap) = layout.point_chunking();
        let (sub, cap) = (sub as usize, cap as usize);
        let mem = Arc::new(MemoryStore::new());
        let (path, builder) = layout.arrays().into_iter().find(|(p, _)| p == "/shift/points").expect("points array");
        let array = builder.build(mem.clone(), &path).unwrap();
        let mut dense = vec![0u16; clouds.len() * 3 * cap];
        for (s, c) in clouds.iter().enumerate() {
            for (a, axis) in c.iter().flatten().enumerate() {
                dense[(s * 3 + a) * cap..][..axis.len()].copy_from_slice(axis);
            }
        }
        array.store_chunk(&[0, 0, 0], &dense[..]).unwrap();
        let theirs = mem.get(&array.chunk_key(&[0, 0, 0])).unwrap().map(|b| b.to_vec());
        let encoded: Vec<Option<EncodedCloud>> =
            clouds.iter().map(|c| c.as_ref().map(|c| encode_cloud(c, sub, cap / sub, layout.zstd_level).unwrap())).collect();
        let refs: Vec<Option<&EncodedCloud>> = encoded.iter().map(Option::as_ref).collect();
        let ours = assemble_shard(&refs, cap / sub);
        (theirs, ours)
    }

    #[test]
    fn same_bytes_as_zarrs_dense_encoding() {
        let layout = Layout { n_frames: 6, frames_per_shard: 6, per_frame: [1, 0], max_points: 20, points_per_chunk: 8, zstd_level: 3 };
        assert_eq!(layout.point_chunking(), (7, 21));
        let mut rng = crate::util::seed::rng(5, &[]);
        let mut cloud =
            |n: usize| -> Option<[Vec<u16>; 3]> { Some(std::array::from_fn(|_| (0..n).map(|_| rand::RngExt::random_range(&mut rng, 0..4000u16)).collect())) };
        let origin_only = Some([vec![0u16], vec![0], vec![0]]);
        // Empty slots, one point at the origin (all fill: left out), one subchunk exactly,
        // one point past it, the full capacity.
        let clouds = vec![None, origin_only.clone(), cloud(7), cloud(8), cloud(20), cloud(3)];
        let (theirs, ours) = both(&layout, &clouds);
        assert!(theirs.is_some());
        assert_eq!(theirs, ours);
        // Every subchunk fill: no chunk at all, from either.
        assert_eq!(both(&layout, &[None, origin_only, None, None, None, None]), (None, None));
        let layout = Layout { zstd_level: 1, ..layout };
        let clouds = vec![cloud(1), cloud(14), None, cloud(15), cloud(2), cloud(9)];
        let (theirs, ours) = both(&layout, &clouds);
        assert_eq!(theirs, ours);
    }
}
