//! Training batches from a sample store: each epoch draws a fresh random subset of N points
//! per sample, shuffles samples across shards, and prepares batches on background threads
//! so the trainer never waits on reading and decoding.
//!
//! Every random choice comes from a [`Stream`] keyed by (seed, epoch) for the order and by
//! (seed, epoch, sample id) for a sample's points and augmentation, so a sample's draw does
//! not depend on its batch, thread or process: the same seed gives the same batches on any
//! thread count, and `tools/store_dataset.py` (PyTorch) gives the same arrays. The
//! algorithms are spelt out on each function so that they can be reproduced elsewhere.

use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

use crate::sample::TaskConfig;
use crate::store::{StoreError, TaskSamples};
use crate::util::seed::{unit, Stream};
use crate::util::{peak_rss_mib, reset_peak_rss};

/// One batch, laid out as the network wants it.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Position of the batch in its epoch.
    pub index: usize,
    /// Sample ids in the store.
    pub samples: Vec<u64>,
    /// Points, [B, 3, N] row-major (x row, y row, z row per sample).
    pub xyz: Vec<f32>,
    /// Targets, `[B]`.
    pub target: Vec<f32>,
    /// tan(vfov / 2) of the view each cloud was unprojected with, `[B]` (after the focal
    /// redraw; [`crate::model::FocalOutput`]).
    pub view: Vec<f32>,
    /// The drawn points' surface normals, [B, 3, N] as `xyz` ([`PointDraw::normal_radius`]);
    /// empty when not asked for.
    pub normals: Vec<f32>,
    pub points: usize,
}

/// What the loader draws of each sample: `points` points, and with `normal_radius` > 0 the
/// surface normal of each from the sample's whole stored cloud
/// ([`crate::geometry::normals::voxel_normals`], within that many voxels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PointDraw {
    pub points: usize,
    pub normal_radius: usize,
}

impl PointDraw {
    /// Points only.
    pub fn points(points: usize) -> Self {
        Self { points, normal_radius: 0 }
    }
}

/// Cuts an epoch's sample ids into batches: shuffled with (seed, epoch) for training, in
/// store order for evaluation. `drop_last` drops a final partial batch (batch norm needs
/// more than one sample, and equal batches keep steps comparable).
pub fn epoch_batches(ids: &[u64], batch_size: usize, seed: u64, epoch: u64, shuffle: bool, drop_last: bool) -> Vec<Vec<u64>> {
    let mut ids = ids.to_vec();
    if shuffle {
        shuffle_ids(&mut ids, &mut Stream::new(seed, &[b"epoch-order", &epoch.to_le_bytes()]));
    }
    let mut out: Vec<Vec<u64>> = ids.chunks(batch_size.max(1)).map(|c| c.to_vec()).collect();
    if drop_last && out.last().is_some_and(|b| b.len() < batch_size) {
        out.pop();
    }
    out
}

/// Fisher-Yates: for i from len - 1 down to 1, swap item i with item `s.below(i + 1)`.
pub fn shuffle_ids(ids: &mut [u64], s: &mut Stream) {
    for i in (1..ids.len()).rev() {
        ids.swap(i, s.below(i + 1));
    }
}

/// Writes n points of a cloud (`[3][count]`) into out (`[3][n]`, x row then y then z): a random
/// subset without replacement when the cloud has at least n points; otherwise every point
/// once and the rest drawn with replacement, in random order. With key k = `s.at(k)`:
/// - count >= n: the n points with the smallest keys (point i has key i), in key order;
/// - count < n: points 0..count, then n - count points `floor(unit(key j) * count)` for
///   j = 0..n - count, ordered by key n - count + position (position in that list).
///
/// Ties between keys (one in 2^64) go to the lower index.
pub fn draw_points(xyz: &[Vec<f32>; 3], n: usize, s: &Stream, out: &mut [f32]) {
    let picks = draw_picks(xyz[0].len(), n, s);
    gather(xyz, &picks, out);
}

/// The indices [`draw_points`] draws of a cloud of `count` points.
pub fn draw_picks(count: usize, n: usize, s: &Stream) -> Vec<usize> {
    assert!(count > 0);
    if count >= n {
        let mut keyed: Vec<(u64, usize)> = (0..count).map(|i| (s.at(i as u64), i)).collect();
        if n > 0 && n < count {
            keyed.select_nth_unstable(n - 1);
        }
        keyed.truncate(n);
        sort_by_key_then_rest(&mut keyed, |k| k.0);
        keyed.into_iter().map(|(_, i)| i).collect()
    } else {
        let extra = n - count;
        let all = (0..count).chain((0..extra).map(|j| ((unit(s.at(j as u64)) * count as f64) as usize).min(count - 1)));
        let mut keyed: Vec<(u64, usize, usize)> = all.enumerate().map(|(p, i)| (s.at((extra + p) as u64), p, i)).collect();
        sort_by_key_then_rest(&mut keyed, |k| k.0);
        keyed.into_iter().map(|(_, _, i)| i).collect()
    }
}

/// Writes the rows of `rows` (`[3][count]`) at `picks` into out (`[3][picks.len()]`).
pub fn gather(rows: &[Vec<f32>; 3], picks: &[usize], out: &mut [f32]) {
    let n = picks.len();
    assert_eq!(out.len(), 3 * n);
    for a in 0..3 {
        let (row, src) = (&mut out[a * n..(a + 1) * n], &rows[a]);
        for (o, &i) in row.iter_mut().zip(picks) {
            *o = src[i];
        }
    }
}

/// Sorts as `sort_unstable` does (by the whole tuple), in the time of a three-pass radix
/// sort on the top 33 bits of the u64 key ([`crate::util::radix`]): the draw's keys are
/// random, so those bits already order all but about one pair in 40 draws of 20,000 points
/// (20,000^2 / 2 pairs over 2^33 values); runs that share them are then sorted whole.
/// (Comparison sorting was a third of the loader's time at 20,000 points, radsort's eight
/// byte passes a fifth.)
fn sort_by_key_then_rest<T: Ord + Copy + Default>(items: &mut [T], key: impl Fn(&T) -> u64) {
    const LOW: u32 = 64 - 33;
    crate::util::radix::sort_by_33_bits(items, &mut Vec::new(), |t| key(t) >> LOW);
    for run in items.chunk_by_mut(|a, b| key(a) >> LOW == key(b) >> LOW) {
        if run.len() > 1 {
            run.sort_unstable();
        }
    }
}

/// Training-time augmentations that keep both targets unchanged: a camera roll (rotation
/// about the optical axis) and a left-right mirror change neither the depth shift nor the
/// focal length, but give the networks views they have not seen.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Augment {
    /// Roll drawn from U(-roll_deg, roll_deg).
    pub roll_deg: f64,
    /// Mirror x with probability 1/2.
    pub mirror: bool,
    /// Focal samples only: a fresh focal scale per sample and epoch, drawn from the store's
    /// focal distribution (see [`Augment::redraw_focal`]).
    pub focal_redraw: Option<TaskConfig>,
}

impl Augment {
    pub const NONE: Augment = Augment { roll_deg: 0.0, mirror: false, focal_redraw: None };

    /// Applies a drawn roll and mirror to one sample's points (`[3][n]`) in place: the roll
    /// is `-r + 2 r unit(s.at(0))` degrees, the mirror is taken when the top bit of
    /// `s.at(1)` is set; x' = flip (cos t x - sin t y), y' = sin t x + cos t y in f32.
    pub fn apply(&self, s: &Stream, xyz: &mut [f32]) {
        if self.roll_deg <= 0.0 && !self.mirror {
            return;
        }
        let n = xyz.len() / 3;
        let r = self.roll_deg;
        let t = if r > 0.0 { (-r + 2.0 * r * unit(s.at(0))).to_radians() } else { 0.0 };
        let flip = if self.mirror && s.at(1) >> 63 == 1 { -1.0f32 } else { 1.0 };
        let (s, c) = (t.sin() as f32, t.cos() as f32);
        let (xs, rest) = xyz.split_at_mut(n);
        for (x, y) in xs.iter_mut().zip(&mut rest[..n]) {
            let (x0, y0) = (*x, *y);
            *x = flip * (c * x0 - s * y0);
            *y = s * x0 + c * y0;
        }
    }
}

/// Mirrors a sample's points (`[3][n]`) left-right in place: neither target changes, so a
/// mirrored copy is a second view of the same sample (test-time averaging uses it).
pub fn mirror_x(xyz: &mut [f32]) {
    let n = xyz.len() / 3;
    for x in &mut xyz[..n] {
        *x = -*x;
    }
}

impl Augment {
    /// Re-targets a focal sample: its cloud was unprojected with focal a* f (x and y are the
    /// true ones divided by a*), so scaling x and y by a* / t gives the cloud unprojected with
    /// t f, whose target is t. Each epoch then shows every view with a new focal error instead
    /// of the one drawn at build time (the voxel grid becomes slightly anisotropic, far below
    /// what the network's coarse voxels resolve). The new target is the store's focal
    /// distribution at `unit(s.at(2))` ([`TaskConfig::draw_at`]). Returns it and the view's
    /// new tan(vfov / 2) (`view` scaled as x and y are).
    pub fn redraw_focal(&self, s: &Stream, target: f32, view: f32, xyz: &mut [f32]) -> (f32, f32) {
        let Some(task) = &self.focal_redraw else { return (target, view) };
        let t = task.draw_at(unit(s.at(2)), 1.0) as f32;
        let s = target / t;
        let n = xyz.len() / 3;
        for v in &mut xyz[..2 * n] {
            *v *= s;
        }
        (t, view * s)
    }
}

/// One sample's points and target for an epoch: the draw ([`draw_points`], stream
/// (seed, "points", epoch, id)), then roll and mirror ([`Augment::apply`]) and the focal
/// redraw, both with stream (seed, "augment", epoch, id). Epoch and id are little-endian u64.
/// With `draw.normal_radius` > 0 the drawn points' normals go to `normals` (`[3][n]`), rolled
/// and mirrored with them. Returns the target and the view's tan(vfov / 2).
pub fn draw_sample(
    samples: &TaskSamples,
    id: u64,
    draw: PointDraw,
    (seed, epoch): (u64, u64),
    augment: &Augment,
    out: &mut [f32],
    normals: &mut [f32],
) -> Result<(f32, f32), StoreError> {
    let cloud = samples.cloud(id)?;
    let (e, i) = (epoch.to_le_bytes(), id.to_le_bytes());
    let picks = draw_picks(cloud.len(), draw.points, &Stream::new(seed, &[b"points", &e, &i]));
    gather(&cloud.xyz(), &picks, out);
    let aug = Stream::new(seed, &[b"augment", &e, &i]);
    augment.apply(&aug, out);
    if draw.normal_radius > 0 {
        let index = crate::geometry::normals::VoxelKeys::new(&cloud);
        crate::geometry::normals::voxel_normals(&cloud, &index, &picks, draw.normal_radius, normals);
        // The same roll and mirror: directions turn as the points do about the optical axis.
        augment.apply(&aug, normals);
    }
    Ok(augment.redraw_focal(&aug, samples.target[id as usize], samples.view[id as usize], out))
}

/// Reads and samples one batch (the work a loader thread does).
pub fn make_batch(samples: &TaskSamples, ids: &[u64], index: usize, draw: PointDraw, seed: u64, epoch: u64, augment: &Augment) -> Result<Batch, StoreError> {
    let points = draw.points;
    let mut xyz = vec![0f32; ids.len() * 3 * points];
    let mut normals = vec![0f32; if draw.normal_radius > 0 { ids.len() * 3 * points } else { 0 }];
    let (mut target, mut view) = (Vec::with_capacity(ids.len()), Vec::with_capacity(ids.len()));
    for (k, &id) in ids.iter().enumerate() {
        let nrm = if normals.is_empty() { &mut [][..] } else { &mut normals[k * 3 * points..(k + 1) * 3 * points] };
        let (t, v) = draw_sample(samples, id, draw, (seed, epoch), augment, &mut xyz[k * 3 * points..(k + 1) * 3 * points], nrm)?;
        target.push(t);
        view.push(v);
    }
    Ok(Batch { index, samples: ids.to_vec(), xyz, target, view, normals, points })
}

/// Batches of one epoch, prepared ahead on `workers` threads, `depth` batches each at most.
pub struct Prefetcher {
    receivers: Vec<Receiver<Result<Batch, StoreError>>>,
    next: usize,
    total: usize,
}

impl Prefetcher {
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        samples: Arc<TaskSamples>,
        batches: Vec<Vec<u64>>,
        draw: PointDraw,
        seed: u64,
        epoch: u64,
        augment: Augment,
        workers: usize,
        depth: usize,
    ) -> Self {
        let workers = workers.clamp(1, batches.len().max(1));
        let total = batches.len();
        let batches = Arc::new(batches);
        let receivers = (0..workers)
            .map(|w| {
                let (tx, rx) = sync_channel(depth.max(1));
                let (samples, batches) = (samples.clone(), batches.clone());
                std::thread::spawn(move || {
                    for i in (w..batches.len()).step_by(workers) {
                        let b = make_batch(&samples, &batches[i], i, draw, seed, epoch, &augment);
                        let failed = b.is_err();
                        // The receiver is gone when the trainer stopped early: just stop.
                        if tx.send(b).is_err() || failed {
                            return;
                        }
                    }
                });
                rx
            })
            .collect();
        Self { receivers, next: 0, total }
    }

    pub fn len(&self) -> usize {
        self.total
    }

    pub fn is_empty(&self) -> bool {
        self.total == 0
    }
}

impl Iterator for Prefetcher {
    type Item = Result<Batch, StoreError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.next >= self.total {
            return None;
        }
        let rx = &self.receivers[self.next % self.receivers.len()];
        self.next += 1;
        Some(rx.recv().expect("loader thread ended early"))
    }
}

/// How fast the loader delivers batches when nothing consumes them (no network): the
/// ceiling it puts on training speed.
#[derive(Clone, Debug)]
pub struct LoaderSpeed {
    pub points: usize,
    /// The radius of the voxel normals drawn with the points (0: none).
    pub normal_radius: usize,
    pub batch_size: usize,
    pub threads: usize,
    pub batches: usize,
    pub seconds: f64,
    pub samples_per_s: f64,
    pub batches_per_s: f64,
    /// Peak resident memory of the process during the measurement (VmHWM, reset first), MiB.
    pub peak_rss_mib: Option<f64>,
}

impl std::fmt::Display for LoaderSpeed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:>6} points{}, batch {:>3}, {} thread(s): {:>8.1} samples/s, {:>7.2} batches/s ({} batches in {:.2} s), peak RSS {}",
            self.points,
            if self.normal_radius > 0 { format!(" with voxel normals (r = {})", self.normal_radius) } else { String::new() },
            self.batch_size,
            self.threads,
            self.samples_per_s,
            self.batches_per_s,
            self.batches,
            self.seconds,
            self.peak_rss_mib.map_or("?".into(), |m| format!("{m:.0} MiB"))
        )
    }
}

/// Reads, draws and batches up to `max_batches` training batches of `ids` (epoch 0, the
/// trainer's augmentations) on `threads` loader threads and drops them.
pub fn measure_speed(
    samples: Arc<TaskSamples>,
    ids: &[u64],
    draw: PointDraw,
    batch_size: usize,
    threads: usize,
    max_batches: usize,
    augment: Augment,
) -> Result<LoaderSpeed, StoreError> {
    let mut batches = epoch_batches(ids, batch_size, 0, 0, true, true);
    batches.truncate(max_batches.max(1));
    let n = batches.len();
    reset_peak_rss();
    let t0 = std::time::Instant::now();
    let mut delivered = 0usize;
    for b in Prefetcher::start(samples, batches, draw, 0, 0, augment, threads, 4) {
        delivered += b?.samples.len();
    }
    let seconds = t0.elapsed().as_secs_f64();
    Ok(LoaderSpeed {
        points: draw.points,
        normal_radius: draw.normal_radius,
        batch_size,
        threads,
        batches: n,
        seconds,
        samples_per_s: delivered as f64 / seconds,
        batches_per_s: n as f64 / seconds,
        peak_rss_mib: peak_rss_mib(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_distinct_points_or_every_point_then_repeats() {
        let cloud: [Vec<f32>; 3] = std::array::from_fn(|a| (0..10).map(|i| (i * 3 + a) as f32).collect());
        let s = Stream::new(1, &[]);
        let mut out = vec![0f32; 3 * 6];
        draw_points(&cloud, 6, &s, &mut out);
        let mut xs: Vec<i32> = out[..6].iter().map(|&x| x as i32).collect();
        // Rows stay aligned: y = x + 1, z = x + 2 for every drawn point.
        for k in 0..6 {
            assert_eq!(out[6 + k], out[k] + 1.0);
            assert_eq!(out[12 + k], out[k] + 2.0);
        }
        xs.sort();
        xs.dedup();
        assert_eq!(xs.len(), 6, "no repeats when the cloud is large enough");

        let mut out = vec![0f32; 3 * 25];
        draw_points(&cloud, 25, &Stream::new(2, &[]), &mut out);
        let mut xs: Vec<i32> = out[..25].iter().map(|&x| x as i32).collect();
        xs.sort();
        xs.dedup();
        assert_eq!(xs.len(), 10, "every point at least once");
    }

    #[test]
    fn the_radix_sort_of_the_draw_orders_as_sort_unstable_even_on_equal_keys() {
        let s = Stream::new(7, &[b"ties"]);
        // Keys equal in their top bits, or whole (the rest of the tuple decides), and random.
        let kinds: [(&str, fn(u64, u64) -> u64); 4] = [
            ("three values", |a, _| a % 3),
            ("random top 12 bits only", |a, _| a & (0xFFF << 52)),
            ("equal top bits, distinct low ones", |a, b| (a & (0xFF << 56)) | (b >> 40)),
            ("random", |a, _| a),
        ];
        for (what, kind) in kinds {
            let mut items: Vec<(u64, usize, usize)> =
                (0..5000).map(|i| (kind(s.at(i), s.at(i + 5000)), (s.at(i + 10_000) % 50) as usize, i as usize)).collect();
            let mut want = items.clone();
            want.sort_unstable();
            sort_by_key_then_rest(&mut items, |t| t.0);
            assert_eq!(items, want, "{what}");
        }
    }

    #[test]
    fn the_point_draw_is_the_n_smallest_keys_in_key_order() {
        // The written-out algorithm, directly: every key, sorted, the first n.
        for (count, n, seed) in [(50_000, 20_000, 1), (20_001, 20_000, 2), (1000, 10, 3), (64, 63, 4), (300, 1, 5), (5000, 4999, 6)] {
            let cloud: [Vec<f32>; 3] = std::array::from_fn(|a| (0..count).map(|i| (i * 3 + a) as f32).collect());
            let s = Stream::new(seed, &[b"t"]);
            let mut out = vec![0f32; 3 * n];
            draw_points(&cloud, n, &s, &mut out);
            let mut keyed: Vec<(u64, usize)> = (0..count).map(|i| (s.at(i as u64), i)).collect();
            keyed.sort_unstable();
            let want: Vec<f32> = keyed[..n].iter().map(|&(_, i)| (i * 3) as f32).collect();
            assert_eq!(&out[..n], &want[..], "count {count}, n {n}");
        }
    }

    #[test]
    fn augmentation_is_a_rigid_roll_or_mirror_about_the_optical_axis() {
        let pts: Vec<f32> = vec![1.0, 0.0, 2.0, /* y */ 0.0, 1.0, 3.0, /* z */ 5.0, 6.0, 7.0];
        for k in 0..20u64 {
            let mut p = pts.clone();
            Augment { roll_deg: 30.0, mirror: true, focal_redraw: None }.apply(&Stream::new(k, &[]), &mut p);
            assert_eq!(&p[6..], &pts[6..], "depth untouched");
            for i in 0..3 {
                let r0 = (pts[i].powi(2) + pts[3 + i].powi(2)).sqrt();
                assert!(((p[i].powi(2) + p[3 + i].powi(2)).sqrt() - r0).abs() < 1e-5, "distance from the axis kept");
            }
            // Angles between points are kept up to sign (mirror): |cross| and dot of 0 and 1.
            let dot = |a: &[f32]| a[0] * a[1] + a[3] * a[4];
            assert!((dot(&p) - dot(&pts)).abs() < 1e-5);
        }
        let mut p = pts.clone();
        Augment::NONE.apply(&Stream::new(0, &[]), &mut p);
        assert_eq!(p, pts);
    }

    #[test]
    fn focal_redraw_rescales_x_and_y_to_the_new_target() {
        use crate::sample::Distribution;
        // A cloud unprojected with focal 0.8 f: x_true = 0.8 x, y_true = 0.8 y.
        let pts: Vec<f32> = vec![1.0, -2.0, /* y */ 0.5, 3.0, /* z */ 4.0, 5.0];
        let task = TaskConfig {
            enabled: true,
            samples_per_frame: 1,
            distribution: Distribution::Uniform,
            range: [0.6, 1.25],
            voxel_size: 0.005,
            jitter: [0.0, 0.0],
            jitter_share: 1.0,
            identity_share: 0.0,
        };
        let aug = Augment { focal_redraw: Some(task), ..Augment::NONE };
        let mut seen = Vec::new();
        for k in 0..50u64 {
            let mut p = pts.clone();
            let (t, view) = aug.redraw_focal(&Stream::new(k, &[]), 0.8, 0.5, &mut p);
            assert!((0.6..1.25).contains(&t), "{t}");
            // The true view's tangent is the input's times a: 0.5 * 0.8 before, view * t after.
            assert!((view * t - 0.4).abs() < 1e-6, "{view} at {t}");
            assert_eq!(&p[4..], &pts[4..], "depth untouched");
            // Unprojected with focal t f: x * t is the true x again.
            for i in 0..4 {
                assert!((p[i] * t - pts[i] * 0.8).abs() < 1e-5, "{} vs {}", p[i] * t, pts[i] * 0.8);
            }
            seen.push(t);
        }
        seen.sort_by(f32::total_cmp);
        assert!(seen[0] < 0.7 && seen[49] > 1.15, "draws cover the range: {:?}", (seen[0], seen[49]));
        let mut p = pts.clone();
        assert_eq!(Augment::NONE.redraw_focal(&Stream::new(0, &[]), 0.8, 0.5, &mut p), (0.8, 0.5));
        assert_eq!(p, pts);
    }

    #[test]
    fn batches_cover_each_id_once_and_shuffle_per_epoch() {
        let ids: Vec<u64> = (0..103).collect();
        let e0 = epoch_batches(&ids, 10, 7, 0, true, false);
        let e1 = epoch_batches(&ids, 10, 7, 1, true, false);
        assert_eq!(e0.len(), 11);
        let mut all: Vec<u64> = e0.concat();
        all.sort();
        assert_eq!(all, ids);
        assert_ne!(e0, e1);
        assert_eq!(e0, epoch_batches(&ids, 10, 7, 0, true, false));
        let dropped = epoch_batches(&ids, 10, 7, 0, true, true);
        assert_eq!(dropped.len(), 10);
        assert_eq!(epoch_batches(&ids, 10, 7, 0, false, false)[0], (0..10).collect::<Vec<_>>());
    }
}
