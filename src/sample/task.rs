//! The two networks' tasks and how each draws its perturbation.

use rand::RngExt;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    Shift,
    Focal,
}

impl Task {
    pub const ALL: [Task; 2] = [Task::Shift, Task::Focal];

    pub fn name(self) -> &'static str {
        match self {
            Task::Shift => "shift",
            Task::Focal => "focal",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Distribution {
    Uniform,
    LogUniform,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    pub enabled: bool,
    pub samples_per_frame: usize,
    pub distribution: Distribution,
    pub range: [f64; 2],
    pub voxel_size: f32,
    /// The other unknown, drawn uniformly per sample, so a network learns its own target
    /// under the conditions its inference pass meets: for shift samples the focal scale the
    /// cloud is unprojected with (the shift pass sees the first focal pass's estimate, not
    /// the true focal; [1, 1] = the true focal); for focal samples a shift D added to the
    /// scale-free truth before N (the first focal pass sees a still-shifted map; [0, 0] =
    /// the true shape).
    pub jitter: [f64; 2],
    /// The share of the samples given a jitter from `jitter`; the others get the identity
    /// (the true focal for shift samples, the true shape for focal samples), so one network
    /// learns both the first pass's still-shifted map and the later passes' corrected one.
    /// 1 (the default): every sample.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub jitter_share: f64,
    /// The share of the samples drawn as the identity instead: D* = 0 for the shift task (a
    /// map that needs no correction, so the network learns to leave such maps alone), a* = 1
    /// for the focal task. 0 (the default, the paper's) draws every sample from `range`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub identity_share: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn one() -> f64 {
    1.0
}

fn is_one(x: &f64) -> bool {
    *x == 1.0
}

impl TaskConfig {
    pub(crate) fn validate(&self, name: &str) -> Result<(), String> {
        let [lo, hi] = self.range;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(format!("{name}.range {:?} is not an interval", self.range));
        }
        if self.distribution == Distribution::LogUniform && lo <= 0.0 {
            return Err(format!("{name}.range {:?} must be positive for log-uniform", self.range));
        }
        if !(self.voxel_size > 0.0 && self.voxel_size.is_finite()) {
            return Err(format!("{name}.voxel_size {} must be positive", self.voxel_size));
        }
        let [a, b] = self.jitter;
        if !(a.is_finite() && b.is_finite() && a <= b) {
            return Err(format!("{name}.jitter {:?} is not an interval", self.jitter));
        }
        if !(self.jitter_share > 0.0 && self.jitter_share <= 1.0) {
            return Err(format!("{name}.jitter_share {} is not a share in (0, 1]", self.jitter_share));
        }
        if !(0.0..1.0).contains(&self.identity_share) {
            return Err(format!("{name}.identity_share {} is not a share in [0, 1)", self.identity_share));
        }
        if self.enabled && self.samples_per_frame == 0 {
            return Err(format!("{name}.samples_per_frame must be positive"));
        }
        Ok(())
    }

    /// Samples per frame in the store (0 when the task is disabled).
    pub fn per_frame(&self) -> usize {
        if self.enabled {
            self.samples_per_frame
        } else {
            0
        }
    }

    /// A jitter value: `identity` for the samples `jitter_share` leaves out, else a draw from
    /// `jitter` (no draw when the interval is a point and every sample is jittered, so such
    /// configs keep the random stream of the main draws).
    pub fn draw_jitter(&self, identity: f64, rng: &mut impl rand::Rng) -> f64 {
        if self.jitter_share < 1.0 && rng.random::<f64>() >= self.jitter_share {
            return identity;
        }
        let [lo, hi] = self.jitter;
        if lo == hi {
            lo
        } else {
            rng.random_range(lo..hi)
        }
    }

    /// The distribution's value at quantile u in [0, 1) (inverse CDF, `identity_share` of it
    /// at `identity`): how the training loader redraws focal targets from a portable uniform
    /// draw.
    pub fn draw_at(&self, u: f64, identity: f64) -> f64 {
        let share = self.identity_share;
        if u < share {
            return identity;
        }
        // The quantiles above the share spread over the whole range.
        let u = if share > 0.0 { (u - share) / (1.0 - share) } else { u };
        let [lo, hi] = self.range;
        if lo == hi {
            return lo;
        }
        match self.distribution {
            Distribution::Uniform => lo + (hi - lo) * u,
            Distribution::LogUniform => (lo.ln() + (hi.ln() - lo.ln()) * u).exp(),
        }
    }

    /// A sample's draw: `identity` for `identity_share` of the samples, else [`Self::draw`]
    /// (without a share no extra random number is taken, so such configs keep their stream).
    pub fn draw_sample(&self, identity: f64, rng: &mut impl rand::Rng) -> f64 {
        if self.identity_share > 0.0 && rng.random::<f64>() < self.identity_share {
            return identity;
        }
        self.draw(rng)
    }

    /// A draw from `range` by `distribution`.
    pub fn draw(&self, rng: &mut impl rand::Rng) -> f64 {
        let [lo, hi] = self.range;
        if lo == hi {
            return lo;
        }
        match self.distribution {
            Distribution::Uniform => rng.random_range(lo..hi),
            Distribution::LogUniform => rng.random_range(lo.ln()..hi.ln()).exp(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shift(share: f64) -> TaskConfig {
        TaskConfig {
            enabled: true,
            samples_per_frame: 1,
            distribution: Distribution::Uniform,
            range: [-0.25, 0.8],
            voxel_size: 0.01,
            jitter: [1.0, 1.0],
            jitter_share: 1.0,
            identity_share: share,
        }
    }

    #[test]
    fn a_jitter_share_gives_the_identity_to_the_others_and_keeps_the_stream_at_one() {
        let mut c = shift(0.0);
        c.jitter = [-0.25, 0.8];
        c.jitter_share = 0.5;
        let mut rng = crate::util::seed::rng(4, &[b"jitter share"]);
        let draws: Vec<f64> = (0..20_000).map(|_| c.draw_jitter(0.0, &mut rng)).collect();
        let plain = draws.iter().filter(|&&d| d == 0.0).count() as f64 / draws.len() as f64;
        assert!((plain - 0.5).abs() < 0.015, "{plain}");
        let rest: Vec<f64> = draws.iter().copied().filter(|&d| d != 0.0).collect();
        assert!(rest.iter().all(|d| (-0.25..0.8).contains(d)));
        assert!((rest.iter().sum::<f64>() / rest.len() as f64 - 0.275).abs() < 0.015);
        // At share 1 the draws are those of the jitter alone, number for number, and a point
        // jitter takes no random number at all.
        c.jitter_share = 1.0;
        let (mut a, mut b) = (crate::util::seed::rng(5, &[b"x"]), crate::util::seed::rng(5, &[b"x"]));
        assert!((0..100).all(|_| c.draw_jitter(0.0, &mut a) == b.random_range(-0.25..0.8)));
        c.jitter = [1.0, 1.0];
        let (mut a, mut b) = (crate::util::seed::rng(6, &[b"y"]), crate::util::seed::rng(6, &[b"y"]));
        assert_eq!(c.draw_jitter(0.0, &mut a), 1.0);
        assert_eq!(a.random::<u64>(), b.random::<u64>());
        for bad in [0.0, 1.5, f64::NAN] {
            c.jitter_share = bad;
            assert!(c.validate("focal").unwrap_err().contains("jitter_share"), "{bad}");
        }
    }

    #[test]
    fn an_identity_share_draws_exactly_the_identity_that_often() {
        let mut rng = crate::util::seed::rng(3, &[b"identity"]);
        let c = shift(0.25);
        let draws: Vec<f64> = (0..20_000).map(|_| c.draw_sample(0.0, &mut rng)).collect();
        let zeros = draws.iter().filter(|&&d| d == 0.0).count() as f64 / draws.len() as f64;
        assert!((zeros - 0.25).abs() < 0.01, "{zeros}");
        assert!(draws.iter().all(|d| (-0.25..0.8).contains(d)));
        // The others stay uniform over the range: their mean is the range's centre.
        let rest: Vec<f64> = draws.iter().copied().filter(|&d| d != 0.0).collect();
        assert!((rest.iter().sum::<f64>() / rest.len() as f64 - 0.275).abs() < 0.01);
        // Without a share, the draws are the plain ones, number for number.
        let (mut a, mut b) = (crate::util::seed::rng(5, &[b"x"]), crate::util::seed::rng(5, &[b"x"]));
        assert!((0..100).all(|_| shift(0.0).draw_sample(0.0, &mut a) == shift(0.0).draw(&mut b)));
        // The inverse CDF: the share's quantiles give the identity, the rest map onto the range.
        assert_eq!(c.draw_at(0.1, 1.0), 1.0);
        assert!((c.draw_at(0.25, 1.0) + 0.25).abs() < 1e-12 && (c.draw_at(0.625, 1.0) - 0.275).abs() < 1e-12);
        assert_eq!(shift(0.0).draw_at(0.5, 1.0), 0.275);
        assert!(shift(1.0).validate("shift").unwrap_err().contains("identity_share"));
    }
}
