//! What a build did, counted per shard and added up: printed by `pcmf build`, written as
//! JSON with `--json`.

use std::collections::BTreeMap;

/// What a build did (this process only; `pcmf inspect` reports the whole store).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct BuildSummary {
    pub frames_total: u64,
    pub shards_total: u64,
    pub shards_in_part: u64,
    pub shards_already_done: u64,
    pub shards_written: u64,
    pub frames_read: u64,
    pub frames_skipped: u64,
    /// Skip reason kind (the reason without the file and with its numbers as `#`, so
    /// "only 3.2 % valid" and "only 4.1 % valid" are one line) -> frames.
    pub skip_reasons: BTreeMap<String, u64>,
    /// First few skipped frames, full one-line errors.
    pub skip_examples: Vec<String>,
    pub samples_written: BTreeMap<String, u64>,
    pub points_written: u64,
    pub points_dropped: u64,
    pub seconds: f64,
    pub store_complete: bool,
}

impl BuildSummary {
    /// Adds one shard's counts (frames, samples, points, skips; the first 5 examples kept).
    pub(super) fn add(&mut self, o: BuildSummary) {
        self.shards_written += o.shards_written;
        self.frames_read += o.frames_read;
        self.frames_skipped += o.frames_skipped;
        for (r, n) in o.skip_reasons {
            *self.skip_reasons.entry(r).or_default() += n;
        }
        let room = 5usize.saturating_sub(self.skip_examples.len());
        self.skip_examples.extend(o.skip_examples.into_iter().take(room));
        for (t, n) in o.samples_written {
            *self.samples_written.entry(t).or_default() += n;
        }
        self.points_written += o.points_written;
        self.points_dropped += o.points_dropped;
    }

    pub fn frames_per_second(&self) -> f64 {
        (self.frames_read + self.frames_skipped) as f64 / self.seconds.max(1e-9)
    }
}

impl std::fmt::Display for BuildSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "shards: {} in store, {} in this part, {} already done, {} written",
            self.shards_total, self.shards_in_part, self.shards_already_done, self.shards_written
        )?;
        writeln!(f, "frames: {} listed, {} read, {} skipped", self.frames_total, self.frames_read, self.frames_skipped)?;
        for (reason, n) in &self.skip_reasons {
            writeln!(f, "  skipped {n:>6} x {reason}")?;
        }
        for e in &self.skip_examples {
            writeln!(f, "  e.g. {e}")?;
        }
        let samples: Vec<String> = self.samples_written.iter().map(|(t, n)| format!("{n} {t}")).collect();
        writeln!(f, "samples written: {}", if samples.is_empty() { "none".into() } else { samples.join(", ") })?;
        writeln!(f, "points written: {}, dropped (non-positive depth): {}", self.points_written, self.points_dropped)?;
        write!(f, "time: {:.1} s, {:.1} frames/s{}", self.seconds, self.frames_per_second(), if self.store_complete { ", store complete" } else { "" })
    }
}
