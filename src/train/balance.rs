//! Loss weights that make the focal target independent of the FOV a cloud shows.
//!
//! A focal sample's cloud shows the FOV it was unprojected with, tan(vfov_input / 2) =
//! tan(vfov_true / 2) / a*, so over a training set of unevenly spread true FOVs the input FOV
//! predicts a* (on the mixed job's samples it alone gives 0.82 of the mean predictor's error,
//! `tools/focal_shortcut.py`). At inference, from a fixed initial guess, that part of an answer
//! is a constant. Weighting each sample by p(x) p(r) / p(x, r), with x = ln tan(vfov_input / 2)
//! and r = ln a*, gives a weighted training set in which the two are independent, so the loss
//! can only be lowered by what the scene shows.

/// Independence weights for pairs (x_i, r_i), in quantile bins of each (`bins` a side).
///
/// Where x and r cannot be independent the pairs are left out (weight 0): the pairs cover a
/// band, not a rectangle (a narrow input FOV arises only with a large a*), so an x bin in which
/// some r bin holds fewer than a quarter of its share (and at least 2) has no weighting that
/// makes r independent of x there.
/// The others get (m_j m_k / m) / m_jk, what cell (j, k) would hold were x and r independent
/// over what it holds (m counting the pairs kept), capped at `cap` (a nearly empty cell would
/// otherwise carry the loss), and all weights are scaled to a mean of 1 over every pair, so
/// an epoch's loss keeps its size.
pub fn independence_weights(x: &[f64], r: &[f64], bins: usize, cap: f64) -> Vec<f64> {
    let n = x.len().min(r.len());
    if n == 0 {
        return Vec::new();
    }
    let bins = bins.clamp(1, n);
    let (bx, br) = (quantile_bins(&x[..n], bins), quantile_bins(&r[..n], bins));
    let mut cells = vec![0usize; bins * bins];
    for i in 0..n {
        cells[bx[i] * bins + br[i]] += 1;
    }
    let complete: Vec<bool> = (0..bins)
        .map(|j| {
            let row = &cells[j * bins..(j + 1) * bins];
            let least = (row.iter().sum::<usize>() / bins / 4).max(2);
            row.iter().all(|&c| c >= least)
        })
        .collect();
    let (mut mx, mut mr, mut m) = (vec![0usize; bins], vec![0usize; bins], 0usize);
    for i in (0..n).filter(|&i| complete[bx[i]]) {
        mx[bx[i]] += 1;
        mr[br[i]] += 1;
        m += 1;
    }
    let mut w: Vec<f64> =
        (0..n).map(|i| if complete[bx[i]] { ((mx[bx[i]] * mr[br[i]]) as f64 / m as f64 / cells[bx[i] * bins + br[i]] as f64).min(cap) } else { 0.0 }).collect();
    let mean = w.iter().sum::<f64>() / n as f64;
    if mean > 0.0 {
        w.iter_mut().for_each(|v| *v /= mean);
    }
    w
}

/// Each value's bin among `bins` bins of equal counts (ties share the bin of their first
/// rank, so equal values never split).
fn quantile_bins(v: &[f64], bins: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut out = vec![0; v.len()];
    let mut first = 0;
    for (rank, &i) in order.iter().enumerate() {
        if rank == 0 || v[i] != v[order[rank - 1]] {
            first = rank;
        }
        out[i] = first * bins / v.len();
    }
    out
}

/// The effective number of samples of weights: (sum w)^2 / sum w^2.
pub fn effective_samples(w: &[f64]) -> f64 {
    let (s, s2) = w.iter().fold((0.0, 0.0), |(s, s2), v| (s + v, s2 + v * v));
    if s2 > 0.0 {
        s * s / s2
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    fn weighted_corr(x: &[f64], r: &[f64], w: &[f64]) -> f64 {
        let s: f64 = w.iter().sum();
        let mean = |v: &[f64]| v.iter().zip(w).map(|(a, b)| a * b).sum::<f64>() / s;
        let (mx, mr) = (mean(x), mean(r));
        let cov = |a: &[f64], ma: f64, b: &[f64], mb: f64| a.iter().zip(b).zip(w).map(|((p, q), k)| k * (p - ma) * (q - mb)).sum::<f64>() / s;
        cov(x, mx, r, mr) / (cov(x, mx, x, mx) * cov(r, mr, r, mr)).sqrt()
    }

    /// The focal samples' structure: true views from a lopsided prior, r = ln a* uniform,
    /// x = ln tan(true / 2) - r. Weighted, the input view no longer tells r.
    #[test]
    fn weights_take_out_the_dependence_of_the_target_on_the_input_view() {
        let mut rng = crate::util::seed::rng(1, &[]);
        let (mut x, mut r) = (Vec::new(), Vec::new());
        for _ in 0..20_000 {
            let t: f64 = if rng.random::<f64>() < 0.7 { rng.random_range(-1.0..-0.6) } else { rng.random_range(-0.6..0.2) };
            let ri: f64 = rng.random_range(0.6f64.ln()..1.25f64.ln());
            x.push(t - ri);
            r.push(ri);
        }
        let ones = vec![1.0; x.len()];
        let before = weighted_corr(&x, &r, &ones);
        let w = independence_weights(&x, &r, 8, 10.0);
        let after = weighted_corr(&x, &r, &w);
        assert!(before < -0.3, "the samples' own dependence: {before}");
        assert!((w.iter().sum::<f64>() / w.len() as f64 - 1.0).abs() < 1e-9);
        // The band's ends are left out: input views past what every a* reaches.
        let kept: Vec<usize> = (0..x.len()).filter(|&i| w[i] > 0.0).collect();
        assert!(kept.len() > x.len() / 4 && kept.len() < x.len(), "{} of {}", kept.len(), x.len());
        let (lo, hi) = kept.iter().fold((f64::MAX, f64::MIN), |(a, b), &i| (a.min(x[i]), b.max(x[i])));
        // (within a bin's width, 0.25 here, of where every a* can reach)
        assert!(lo > -1.0 - 0.6f64.ln() - 0.25 && hi < 0.2 - 1.25f64.ln() + 0.25, "kept x in [{lo}, {hi}]");
        assert!(after.abs() < 0.05, "weighted: {after} (before {before})");
        assert!(effective_samples(&w) < x.len() as f64);
        // Independent pairs keep weights near 1.
        let shuffled: Vec<f64> = (0..x.len()).map(|i| r[(i * 7919) % r.len()]).collect();
        let w = independence_weights(&x, &shuffled, 8, 10.0);
        assert!(effective_samples(&w) > 0.97 * x.len() as f64, "{}", effective_samples(&w));
    }

    #[test]
    fn quantile_bins_have_equal_counts_and_keep_ties_together() {
        let v: Vec<f64> = (0..100).map(|i| (i % 50) as f64).collect();
        let b = quantile_bins(&v, 4);
        assert!((0..100).all(|i| b[i] == b[(i + 50) % 100]), "ties share a bin");
        assert_eq!((0..4).map(|k| b.iter().filter(|&&x| x == k).count()).collect::<Vec<_>>(), [26, 24, 26, 24]);
        assert_eq!(independence_weights(&[], &[], 8, 10.0), Vec::<f64>::new());
    }
}
