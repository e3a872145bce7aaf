//! An LSD radix sort on keys of up to 33 bits, for the two sorts that dominated their
//! stages: the voxel keys of every cloud (u32) and the loader's point draw (the top bits of
//! random u64 keys).

/// Sorts `items` ascending by `key` (values below 2^33), stably: three 11-bit digits whose
/// histograms are counted in one read, a digit that every item shares skipped (the high one,
/// for the usual voxel grids of under 23 bits), `tmp` scratch the caller keeps (a fresh
/// buffer per cloud cost page faults on every sample).
pub fn sort_by_33_bits<T: Copy + Default>(items: &mut [T], tmp: &mut Vec<T>, key: impl Fn(&T) -> u64) {
    const BITS: u32 = 11;
    const BUCKETS: usize = 1 << BITS;
    const MASK: u64 = BUCKETS as u64 - 1;
    let n = items.len();
    if n < 2 {
        return;
    }
    let mut hist = [[0u32; BUCKETS]; 3];
    for t in items.iter() {
        let k = key(t);
        debug_assert!(k >> (3 * BITS) == 0, "a key of more than 33 bits");
        hist[0][(k & MASK) as usize] += 1;
        hist[1][((k >> BITS) & MASK) as usize] += 1;
        hist[2][(k >> (2 * BITS)) as usize & (BUCKETS - 1)] += 1;
    }
    if tmp.len() < n {
        tmp.resize(n, T::default());
    }
    let tmp = &mut tmp[..n];
    // Whether the items now lie in `tmp`.
    let mut in_tmp = false;
    for (pass, h) in hist.iter_mut().enumerate() {
        if h.iter().any(|&c| c as usize == n) {
            continue;
        }
        let mut sum = 0u32;
        for c in h.iter_mut() {
            (*c, sum) = (sum, sum + *c);
        }
        let shift = pass as u32 * BITS;
        let (src, dst): (&[T], &mut [T]) = if in_tmp { (tmp, items) } else { (items, tmp) };
        for t in src {
            let b = &mut h[((key(t) >> shift) & MASK) as usize];
            // SAFETY: the offsets of a digit's buckets partition 0..n, and each item takes
            // the next slot of its bucket, so every index written is below n = dst.len().
            unsafe { *dst.get_unchecked_mut(*b as usize) = *t };
            *b += 1;
        }
        in_tmp = !in_tmp;
    }
    if in_tmp {
        items.copy_from_slice(tmp);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn sorts_keys_of_every_width_as_a_stable_sort_does() {
        let mut rng = crate::util::seed::rng(13, &[]);
        let mut tmp = Vec::new();
        // Widths that leave one, two or no digit shared; lengths below and above the scratch's.
        for (bits, n) in [(4u32, 1000usize), (11, 3), (12, 5000), (22, 20_000), (23, 777), (32, 9000), (33, 4000), (26, 0), (26, 1)] {
            // (key, position): a stable sort keeps equal keys in their order.
            let items: Vec<(u64, u32)> = (0..n).map(|i| (rng.random_range(0..1u64 << bits), i as u32)).collect();
            let mut got = items.clone();
            sort_by_33_bits(&mut got, &mut tmp, |t| t.0);
            let mut want = items;
            want.sort_by_key(|t| t.0);
            assert_eq!(got, want, "{bits} bits, {n} keys");
        }
    }
}
