//! `pcmf bench`: the factory's speed on one Taskonomy frame, repeated (decode only, the
//! sample maker only, and the whole path through a real store build per thread count).
//! Each figure is measured `repeat` times, interleaved, and the best is reported: this
//! machine is shared, and the minimum is the figure least disturbed by neighbours.

use std::path::Path;
use std::time::Instant;

use super::{build_listed, BuildError, BuildOptions, Listed};
use crate::factory::config::BuildConfig;
use crate::factory::SourceConfig;
use crate::sources::{FrameRef, Source};
use crate::store::StoreReader;

/// The speed target per frame and core, and the PNG decode time it was set against (both
/// measured on one 2-core machine). Their ratio is a yardstick
/// that does not move with the host's load: a busy neighbour slows the PNG decode as much as the
/// whole path.
pub const TARGET_MS_PER_CORE: f64 = 5.0;
pub const REFERENCE_PNG_MS: f64 = 2.3;

/// Best-of-`repeat` milliseconds per frame.
#[derive(Clone, Debug)]
pub struct FactoryBench {
    pub frame: String,
    pub frames: usize,
    pub decode_ms: f64,
    /// The depth PNG alone: the fast path (libdeflate, wavefront Paeth) and the general
    /// decoder (image/png), in the same rounds.
    pub png_fast_ms: f64,
    pub png_general_ms: f64,
    pub samples_ms: f64,
    /// (threads, wall ms per frame) for each thread count.
    pub whole_ms: Vec<(usize, f64)>,
    pub bytes_per_frame: f64,
}

impl FactoryBench {
    /// Runs the measurements; `cfg`'s sources are replaced by the Taskonomy folder `dir`.
    pub fn run(mut cfg: BuildConfig, dir: &Path, frames: usize, threads: &[usize], repeat: usize) -> Result<Self, BuildError> {
        let SourceConfig::Taskonomy(src_cfg) = SourceConfig::parse_cli(&format!("taskonomy:{}", dir.display()))? else { unreachable!("parsed as taskonomy") };
        cfg.sources = vec![SourceConfig::Taskonomy(src_cfg).into()];
        let source: Box<dyn Source> = cfg.sources[0].open();
        let first = source.list()?.into_iter().next().ok_or_else(|| crate::sources::SourceError::Empty {
            source_name: "taskonomy".into(),
            path: dir.to_path_buf(),
            names: "depth_zbuffer PNGs".into(),
        })?;
        let frame = source.read(&first, false)?;
        let listed: Vec<Listed> = (0..frames)
            .map(|i| Listed {
                source: 0,
                held_out: false,
                frame: FrameRef { id: format!("{}#{i:06}", first.id), path: first.path.clone(), offset: first.offset },
            })
            .collect();
        let sources = vec![source];
        let small = frames.min(64);
        let (mut decode_ms, mut samples_ms) = (f64::INFINITY, f64::INFINITY);
        let (mut png_fast_ms, mut png_general_ms) = (f64::INFINITY, f64::INFINITY);
        let png = crate::sources::decode::read_file(&first.path)?;
        let mut whole_ms: Vec<(usize, f64)> = threads.iter().map(|&n| (n, f64::INFINITY)).collect();
        let mut bytes_per_frame = 0.0;
        for _ in 0..repeat.max(1) {
            // Decode only: read + validate, one thread.
            let t = Instant::now();
            for _ in 0..small {
                std::hint::black_box(sources[0].read(&first, false)?);
            }
            decode_ms = decode_ms.min(t.elapsed().as_secs_f64() * 1e3 / small as f64);
            let t = Instant::now();
            for _ in 0..small {
                std::hint::black_box(crate::sources::decode::depth_png16(&png, &first.path)?);
            }
            png_fast_ms = png_fast_ms.min(t.elapsed().as_secs_f64() * 1e3 / small as f64);
            let t = Instant::now();
            for _ in 0..small {
                std::hint::black_box(crate::sources::decode::depth_png16_general(&png, &first.path)?);
            }
            png_general_ms = png_general_ms.min(t.elapsed().as_secs_f64() * 1e3 / small as f64);
            // The sample maker only (normalise, both tasks' clouds), one thread.
            let t = Instant::now();
            for _ in 0..small {
                std::hint::black_box(crate::sample::make_samples(&frame, &cfg)?);
            }
            samples_ms = samples_ms.min(t.elapsed().as_secs_f64() * 1e3 / small as f64);
            for (n, best) in whole_ms.iter_mut() {
                let out = std::env::temp_dir().join(format!("pcmf-bench-{}-{n}", std::process::id()));
                let _ = std::fs::remove_dir_all(&out);
                let mut opts = BuildOptions::new(&out);
                opts.threads = Some(*n);
                let s = build_listed(&cfg, &sources, &listed, &opts)?;
                *best = best.min(s.seconds * 1e3 / frames as f64);
                bytes_per_frame = StoreReader::open(&out)?.total_bytes() as f64 / frames as f64;
                let _ = std::fs::remove_dir_all(&out);
            }
        }
        Ok(Self { frame: first.path.display().to_string(), frames, decode_ms, png_fast_ms, png_general_ms, samples_ms, whole_ms, bytes_per_frame })
    }

    /// The report `pcmf bench` prints.
    pub fn report(&self, repeat: usize) -> String {
        let mut s = format!("frame: {} ({} frames per measurement, best of {repeat})\n", self.frame, self.frames);
        s += &format!("decode only:            {:7.2} ms/frame (1 thread)\n", self.decode_ms);
        s += &format!("  depth PNG alone:      {:7.2} ms/frame (general decoder, image/png: {:.2} ms)\n", self.png_fast_ms, self.png_general_ms);
        s += &format!("samples only:           {:7.2} ms/frame (1 thread: normalise, both clouds)\n", self.samples_ms);
        if let Some(&(1, whole)) = self.whole_ms.first() {
            s += &format!("store writing (rest):   {:7.2} ms/frame (1 thread: whole path - decode - samples)\n", whole - self.decode_ms - self.samples_ms);
        }
        let base = self.whole_ms.first().map(|w| w.1);
        for &(n, ms) in &self.whole_ms {
            s += &format!(
                "whole path, {n:>2} thread(s): {ms:7.2} ms/frame, {:7.2} ms/frame per core, {:.2}x vs first, {:.0} bytes/frame\n",
                ms * n as f64,
                base.map_or(1.0, |b| b / ms),
                self.bytes_per_frame
            );
        }
        if let Some(worst) = self.whole_ms.iter().map(|&(n, ms)| ms * n as f64).reduce(f64::max) {
            s += &format!(
                "host-independent:       {:7.2}x image/png's decode of the same PNG per frame and core (target {:.2}x)\n",
                worst / self.png_general_ms,
                TARGET_MS_PER_CORE / REFERENCE_PNG_MS
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_divides_the_worst_per_core_figure_by_the_png_decode() {
        let b = FactoryBench {
            frame: "f.png".into(),
            frames: 8,
            decode_ms: 1.0,
            png_fast_ms: 0.8,
            png_general_ms: 2.5,
            samples_ms: 1.5,
            whole_ms: vec![(1, 4.0), (2, 2.5)],
            bytes_per_frame: 100.0,
        };
        let r = b.report(3);
        assert!(r.contains("store writing (rest):      1.50 ms/frame"), "{r}");
        assert!(r.contains("2 thread(s):    2.50 ms/frame,    5.00 ms/frame per core, 1.60x"), "{r}");
        // max(4.0, 2 x 2.5) / 2.5 = 2.00; the target 5 / 2.3 = 2.17.
        assert!(r.contains("host-independent:          2.00x image/png's decode of the same PNG per frame and core (target 2.17x)"), "{r}");
    }
}
