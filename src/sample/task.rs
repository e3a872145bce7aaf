//! The two networks' tasks and how each draws its perturbation.

use rand::RngExt;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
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

    /// A jitter value (no draw when the interval is a point, so such configs keep the
    /// random stream of the main draws).
    pub fn draw_jitter(&self, rng: &mut impl rand::Rng) -> f64 {
        let [lo, hi] = self.jitter;
        if lo == hi {
            lo
        } else {
            rng.random_range(lo..hi)
        }
    }

    /// The distribution's value at quantile u in [0, 1) (inverse CDF): how the training
    /// loader redraws focal targets from a portable uniform draw.
    pub fn draw_at(&self, u: f64) -> f64 {
        let [lo, hi] = self.range;
        if lo == hi {
            return lo;
        }
        match self.distribution {
            Distribution::Uniform => lo + (hi - lo) * u,
            Distribution::LogUniform => (lo.ln() + (hi.ln() - lo.ln()) * u).exp(),
        }
    }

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
