//! A map's depth noise, read off the map itself.

use crate::sample::NetworkMap;

/// The depth noise of a map as a function of its depth, estimated from the map itself: the
/// median absolute second difference of depth over `h` pixels (rows and columns; zero on a
/// plane up to its tiny perspective curvature, sqrt(6) sigma for independent noise), in four
/// depth quartiles, interpolated between them. Medians ignore the depth edges. Any sensor's
/// own noise model (Kinect-class ~ z^2, stereo, LiDAR) is read off the data, not assumed.
#[derive(Clone, Debug, Default)]
pub struct Noise {
    /// Bin centres (median normalised depth) and the sd there.
    pub(super) depth: Vec<f64>,
    pub(super) sigma: Vec<f64>,
}

impl Noise {
    pub fn of(map: &NetworkMap, h: usize) -> Self {
        let (w, hgt) = (map.width, map.height);
        let h = h.max(1);
        if w <= 2 * h || hgt <= 2 * h {
            return Self::default();
        }
        let at = |u: usize, v: usize| map.dn[v * w + u] as f64;
        // (depth, |second difference|) on a sparse lattice: enough for medians, cheap.
        let stride = (w.max(hgt) / 160).max(1);
        let mut obs: Vec<(f64, f64)> = Vec::new();
        for v in (h..hgt - h).step_by(stride) {
            for u in (h..w - h).step_by(stride) {
                let z = at(u, v);
                if !z.is_finite() {
                    continue;
                }
                for (a, b) in [(at(u - h, v), at(u + h, v)), (at(u, v - h), at(u, v + h))] {
                    if a.is_finite() && b.is_finite() {
                        obs.push((z, (a - 2.0 * z + b).abs()));
                    }
                }
            }
        }
        if obs.len() < 40 {
            return Self::default();
        }
        obs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let bins = 4;
        let (mut depth, mut sigma) = (Vec::new(), Vec::new());
        for b in 0..bins {
            let part = &obs[b * obs.len() / bins..(b + 1) * obs.len() / bins];
            let mut d: Vec<f64> = part.iter().map(|o| o.1).collect();
            d.sort_by(f64::total_cmp);
            depth.push(part[part.len() / 2].0);
            // median |N(0, 6 sigma^2)| = 0.6745 sqrt(6) sigma.
            sigma.push(d[d.len() / 2] / (0.6745 * 6f64.sqrt()));
        }
        Self { depth, sigma }
    }

    /// The noise sd at normalised depth `z` (0 when unknown).
    pub fn at(&self, z: f64) -> f64 {
        let (d, s) = (&self.depth, &self.sigma);
        if d.is_empty() {
            return 0.0;
        }
        if z <= d[0] {
            return s[0];
        }
        for i in 1..d.len() {
            if z <= d[i] {
                let f = if d[i] > d[i - 1] { (z - d[i - 1]) / (d[i] - d[i - 1]) } else { 1.0 };
                return s[i - 1] + f * (s[i] - s[i - 1]);
            }
        }
        s[s.len() - 1]
    }

    /// Relative noise (sd / depth) at the median depth.
    pub fn relative(&self) -> f64 {
        if self.depth.len() < 2 {
            return 0.0;
        }
        let m = self.depth.len() / 2;
        self.sigma[m] / self.depth[m].abs().max(1e-12)
    }
}
