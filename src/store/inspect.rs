//! Summaries of a store: counts, target histograms, points per sample, bytes per sample.

use serde_json::{json, Value};

use crate::sample::Task;
use crate::store::{StoreError, StoreReader, STATUS_OK, STATUS_PENDING, STATUS_SKIPPED};

/// Counts recorded in the root attributes of a complete store.
pub fn counts(r: &StoreReader) -> Result<Value, StoreError> {
    let status: Vec<u8> = r.read_all("/frames/status")?;
    let n = |s: u8| status.iter().filter(|&&x| x == s).count();
    let mut tasks = serde_json::Map::new();
    for task in Task::ALL.into_iter().filter(|t| r.has_task(*t)) {
        let t = task.name();
        let count: Vec<u32> = r.read_all(&format!("/{t}/count"))?;
        let dropped: Vec<u32> = r.read_all(&format!("/{t}/dropped"))?;
        tasks.insert(
            t.into(),
            json!({
                "samples": count.iter().filter(|&&c| c > 0).count(),
                "points": count.iter().map(|&c| c as u64).sum::<u64>(),
                "points_dropped": dropped.iter().map(|&c| c as u64).sum::<u64>(),
            }),
        );
    }
    Ok(json!({"frames_ok": n(STATUS_OK), "frames_skipped": n(STATUS_SKIPPED), "frames_pending": n(STATUS_PENDING), "tasks": tasks}))
}

/// Per-task statistics.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TaskReport {
    pub task: String,
    pub samples: u64,
    pub slots: u64,
    pub target_min: f64,
    pub target_mean: f64,
    pub target_max: f64,
    /// (bin start, bin end, samples), 10 equal bins over [min, max].
    pub target_histogram: Vec<(f64, f64, u64)>,
    pub points_min: u64,
    pub points_median: u64,
    pub points_mean: f64,
    pub points_max: u64,
    /// Samples whose cloud was cut by the voxel cap.
    pub capped: u64,
    pub bytes: u64,
    pub bytes_per_sample: f64,
    /// Stored bytes as a fraction of the same points as raw float32 xyz.
    pub fraction_of_raw_xyz: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    pub store: String,
    pub frames: u64,
    pub frames_ok: u64,
    pub frames_skipped: u64,
    pub frames_pending: u64,
    pub skip_examples: Vec<String>,
    pub tasks: Vec<TaskReport>,
    pub total_bytes: u64,
    pub attributes: Value,
}

pub fn report(r: &StoreReader) -> Result<Report, StoreError> {
    let status: Vec<u8> = r.read_all("/frames/status")?;
    let errors: Vec<String> = r.read_all("/frames/error")?;
    let n = |s: u8| status.iter().filter(|&&x| x == s).count() as u64;
    let mut tasks = Vec::new();
    for task in Task::ALL.into_iter().filter(|t| r.has_task(*t)) {
        let t = task.name();
        let count: Vec<u32> = r.read_all(&format!("/{t}/count"))?;
        let before: Vec<u32> = r.read_all(&format!("/{t}/before_cap"))?;
        let target: Vec<f32> = r.read_all(&format!("/{t}/target"))?;
        let present: Vec<usize> = (0..count.len()).filter(|&i| count[i] > 0).collect();
        let mut pts: Vec<u64> = present.iter().map(|&i| count[i] as u64).collect();
        pts.sort_unstable();
        let tg: Vec<f64> = present.iter().map(|&i| target[i] as f64).collect();
        let (lo, hi) = tg.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        let mut hist = [0u64; 10];
        for &x in &tg {
            let b = if hi > lo { (((x - lo) / (hi - lo)) * 10.0).floor() as usize } else { 0 };
            hist[b.min(9)] += 1;
        }
        let width = (hi - lo) / 10.0;
        let bytes = r.task_bytes(task);
        let total_points: u64 = pts.iter().sum();
        let samples = present.len() as u64;
        tasks.push(TaskReport {
            task: t.into(),
            samples,
            slots: count.len() as u64,
            target_min: lo,
            target_mean: tg.iter().sum::<f64>() / samples.max(1) as f64,
            target_max: hi,
            target_histogram: hist.iter().enumerate().map(|(i, &c)| (lo + i as f64 * width, lo + (i + 1) as f64 * width, c)).collect(),
            points_min: pts.first().copied().unwrap_or(0),
            points_median: pts.get(pts.len() / 2).copied().unwrap_or(0),
            points_mean: total_points as f64 / samples.max(1) as f64,
            points_max: pts.last().copied().unwrap_or(0),
            capped: present.iter().filter(|&&i| before[i] > count[i]).count() as u64,
            bytes,
            bytes_per_sample: bytes as f64 / samples.max(1) as f64,
            fraction_of_raw_xyz: bytes as f64 / (12 * total_points).max(1) as f64,
        });
    }
    Ok(Report {
        store: r.root().display().to_string(),
        frames: status.len() as u64,
        frames_ok: n(STATUS_OK),
        frames_skipped: n(STATUS_SKIPPED),
        frames_pending: n(STATUS_PENDING),
        skip_examples: errors.into_iter().filter(|e| !e.is_empty()).take(10).collect(),
        tasks,
        total_bytes: r.total_bytes(),
        attributes: Value::Object(r.attributes().clone()),
    })
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "store: {}", self.store)?;
        writeln!(f, "frames: {} ({} ok, {} skipped, {} not built yet)", self.frames, self.frames_ok, self.frames_skipped, self.frames_pending)?;
        for e in &self.skip_examples {
            writeln!(f, "  skipped: {e}")?;
        }
        for t in &self.tasks {
            writeln!(f, "\n[{}] {} samples of {} slots", t.task, t.samples, t.slots)?;
            writeln!(f, "  target: min {:.4}, mean {:.4}, max {:.4}", t.target_min, t.target_mean, t.target_max)?;
            let peak = t.target_histogram.iter().map(|b| b.2).max().unwrap_or(1).max(1);
            for (a, b, c) in &t.target_histogram {
                writeln!(f, "  {a:>8.4} .. {b:>8.4} | {:<30} {c}", "#".repeat((30 * c / peak) as usize))?;
            }
            writeln!(
                f,
                "  points per sample: min {}, median {}, mean {:.0}, max {} ({} capped)",
                t.points_min, t.points_median, t.points_mean, t.points_max, t.capped
            )?;
            writeln!(f, "  bytes: {} ({:.0} per sample, {:.1} % of raw float32 xyz)", t.bytes, t.bytes_per_sample, 100.0 * t.fraction_of_raw_xyz)?;
        }
        writeln!(f, "\ntotal bytes: {}", self.total_bytes)?;
        let cfg = self.attributes.get("config").map(|c| serde_json::to_string_pretty(c).unwrap_or_default()).unwrap_or_default();
        write!(f, "config: {cfg}")
    }
}
