//! Order statistics of depth maps (count, range, percentiles of the positive values),
//! fast on megapixel maps: the normalisation needs a percentile of every map.

/// Count, smallest and largest of the positive values of a map (not positive or NaN = no
/// data), in eight independent lanes so the loop vectorises (a plain fold is one long
/// dependency chain).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositiveStats {
    pub n: usize,
    pub min: f32,
    pub max: f32,
}

pub fn positive_stats(v: &[f32]) -> PositiveStats {
    crate::util::simd::with_avx2(
        #[inline(always)]
        || positive_stats_lanes(v),
    )
}

#[inline(always)]
fn positive_stats_lanes(v: &[f32]) -> PositiveStats {
    let (mut lo, mut hi, mut n) = ([f32::INFINITY; 8], [0f32; 8], [0u32; 8]);
    let chunks = v.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            let pos = c[i] > 0.0;
            let v = if pos { c[i] } else { f32::INFINITY };
            lo[i] = if v < lo[i] { v } else { lo[i] };
            hi[i] = if c[i] > hi[i] { c[i] } else { hi[i] };
            n[i] += pos as u32;
        }
    }
    let mut st = PositiveStats {
        n: n.iter().map(|&c| c as usize).sum(),
        min: lo.iter().copied().fold(f32::INFINITY, f32::min),
        max: hi.iter().copied().fold(0.0, f32::max),
    };
    for &x in rest.iter().filter(|&&x| x > 0.0) {
        st = PositiveStats { n: st.n + 1, min: st.min.min(x), max: st.max.max(x) };
    }
    st
}

/// Linear-interpolated percentile (numpy's default) of the positive values of `values`,
/// `q` in [0, 1]; NaN when there are none.
pub fn percentile(values: &[f32], q: f64) -> f64 {
    percentile_in(values, &positive_stats(values), q, &mut Vec::new())
}

/// [`percentile`] given the values' stats, with a scratch buffer.
pub fn percentile_in(values: &[f32], st: &PositiveStats, q: f64, buf: &mut Vec<f32>) -> f64 {
    quantile_in(values, st, q, buf).map_or(f64::NAN, |r| r.value())
}

/// The two order statistics a percentile interpolates between, and where between them.
/// A monotone map of every value (a positive scale, a shift that keeps every value
/// positive) maps them to the order statistics of the mapped values, so the percentile of
/// the mapped values follows without selecting again ([`RankPair::mapped`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RankPair {
    /// The lower one, rank floor(q (n - 1)), and the next.
    pub a: f32,
    pub b: f32,
    pub frac: f64,
}

impl RankPair {
    /// The linear-interpolated percentile, as [`percentile_in`] returns it.
    pub fn value(&self) -> f64 {
        if self.frac == 0.0 {
            return self.a as f64;
        }
        self.a as f64 + self.frac * (self.b as f64 - self.a as f64)
    }

    /// The pair of the values mapped by a non-decreasing `f`.
    pub fn mapped(&self, f: impl Fn(f32) -> f32) -> Self {
        Self { a: f(self.a), b: f(self.b), frac: self.frac }
    }
}

/// The [`RankPair`] of the `q` percentile of the positive values; `None` when there are none.
pub fn quantile_in(values: &[f32], st: &PositiveStats, q: f64, buf: &mut Vec<f32>) -> Option<RankPair> {
    if st.n == 0 {
        return None;
    }
    let pos = q * (st.n - 1) as f64;
    let lo = pos.floor() as usize;
    let frac = pos - lo as f64;
    let (a, b) = select_rank_pair(values, st, lo, buf);
    Some(RankPair { a, b, frac })
}

/// The positive elements of rank k and k + 1 (0-based, ascending; k + 1 clamped to the
/// last). Positive floats order as their bit patterns, so a 2,048-bin histogram of the bits
/// between min and max finds the bins holding those ranks in one pass over the map, without
/// compacting it; only the values in those bins are then selected exactly.
fn select_rank_pair(values: &[f32], st: &PositiveStats, k: usize, buf: &mut Vec<f32>) -> (f32, f32) {
    let k1 = (k + 1).min(st.n - 1);
    if let Some(pair) = select_from_sampled_bounds(values, st, k, k1, buf) {
        return pair;
    }
    select_by_histogram(values, st, k, k1, buf)
}

/// The elements of rank k and k1 (k1 = k or k + 1) of `buf`.
fn select_pair_in(buf: &mut [f32], k: usize, k1: usize) -> (f32, f32) {
    let (_, &mut a, rest) = buf.select_nth_unstable_by_key(k, |x| x.to_bits());
    let b = if k1 == k { a } else { rest.iter().copied().min_by_key(|x| x.to_bits()).unwrap_or(a) };
    (a, b)
}

/// The fast path: bounds around rank k from a strided sample of about 8,000 values, then
/// one pass that counts the values below the bounds and collects those between them
/// (a few percent). `None` when the ranks fall outside (then the histogram decides).
fn select_from_sampled_bounds(values: &[f32], st: &PositiveStats, k: usize, k1: usize, buf: &mut Vec<f32>) -> Option<(f32, f32)> {
    let stride = (values.len() / 8192).max(1);
    let mut sample: Vec<u32> = values.iter().step_by(stride).filter(|&&x| x > 0.0).map(|x| x.to_bits()).collect();
    let m = sample.len();
    if m < 256 {
        return None;
    }
    let q = (k as f64 + 0.5) / st.n as f64;
    // Five standard deviations of a sample quantile's rank, and a little more.
    let margin = (5.0 * (m as f64 * q * (1.0 - q)).sqrt()) as usize + 4;
    let i = (q * m as f64) as usize;
    let lo = if i > margin { f32::from_bits(*sample.select_nth_unstable(i - margin).1) } else { 0.0 };
    let hi = if i + margin < m { f32::from_bits(*sample.select_nth_unstable(i + margin).1) } else { f32::INFINITY };
    let (below, inside) = count_below_inside(values, lo, hi);
    if k < below || k1 >= below + inside {
        return None;
    }
    gather_inside(values, lo, hi, buf);
    Some(select_pair_in(buf, k - below, k1 - below))
}

/// The few values inside [lo, hi] (positive ones), in order: blocks of 16 without one are
/// skipped after a vectorised test (most blocks; the inside ones come in runs of pixels).
fn gather_inside(values: &[f32], lo: f32, hi: f32, buf: &mut Vec<f32>) {
    #[inline(always)]
    fn run(values: &[f32], lo: f32, hi: f32, buf: &mut Vec<f32>) {
        let inside = |x: f32| x > 0.0 && x >= lo && x <= hi;
        buf.clear();
        let chunks = values.chunks_exact(16);
        let rest = chunks.remainder();
        for c in chunks {
            if c.iter().fold(false, |any, &x| any | inside(x)) {
                buf.extend(c.iter().copied().filter(|&x| inside(x)));
            }
        }
        buf.extend(rest.iter().copied().filter(|&x| inside(x)));
    }
    crate::util::simd::with_avx2(
        #[inline(always)]
        || run(values, lo, hi, buf),
    )
}

/// How many positive values lie below `lo`, and how many in [lo, hi] (vectorised).
fn count_below_inside(values: &[f32], lo: f32, hi: f32) -> (usize, usize) {
    #[inline(always)]
    fn lanes(values: &[f32], lo: f32, hi: f32) -> (usize, usize) {
        let (mut below, mut inside) = ([0u32; 8], [0u32; 8]);
        let chunks = values.chunks_exact(8);
        let rest = chunks.remainder();
        for c in chunks {
            for i in 0..8 {
                let pos = c[i] > 0.0;
                below[i] += (pos & (c[i] < lo)) as u32;
                inside[i] += (pos & (c[i] >= lo) & (c[i] <= hi)) as u32;
            }
        }
        let sum = |l: [u32; 8]| l.iter().map(|&c| c as usize).sum::<usize>();
        let (b, i) = (sum(below), sum(inside));
        (b + rest.iter().filter(|&&x| x > 0.0 && x < lo).count(), i + rest.iter().filter(|&&x| x > 0.0 && x >= lo && x <= hi).count())
    }
    crate::util::simd::with_avx2(
        #[inline(always)]
        || lanes(values, lo, hi),
    )
}

/// The general path: a 2,048-bin histogram of the bits between min and max.
fn select_by_histogram(values: &[f32], st: &PositiveStats, k: usize, k1: usize, buf: &mut Vec<f32>) -> (f32, f32) {
    const BINS: usize = 2048;
    let base = st.min.to_bits();
    let range = st.max.to_bits() - base;
    let shift = (32 - range.leading_zeros()).saturating_sub(BINS.trailing_zeros());
    // Not positive -> the extra bin BINS; chosen without a branch.
    let bin = |x: f32| if x > 0.0 { ((x.to_bits().wrapping_sub(base) >> shift) as usize).min(BINS - 1) } else { BINS };
    // Four histograms: neighbouring pixels often share a bin, and one counter would make
    // every increment wait for the previous one.
    let mut hist = vec![[0u32; BINS + 1]; 4];
    let chunks = values.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for (h, &x) in hist.iter_mut().zip(c) {
            h[bin(x)] += 1;
        }
    }
    for &x in rest {
        hist[0][bin(x)] += 1;
    }
    let find = |rank: usize| {
        let mut below = 0usize;
        for i in 0..BINS {
            let c: usize = hist.iter().map(|h| h[i] as usize).sum();
            if below + c > rank {
                return (i, below);
            }
            below += c;
        }
        unreachable!("rank {rank} < n")
    };
    let ((b0, below0), (b1, _)) = (find(k), find(k1));
    buf.clear();
    buf.extend(values.iter().copied().filter(|&x| (b0..=b1).contains(&bin(x))));
    select_pair_in(buf, k - below0, k1 - below0)
}
