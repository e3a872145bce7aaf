//! The factory: list the sources, cut the frame list into shards, make every shard's
//! samples in parallel (rayon) and write them to the store. Shards are independent, so a
//! build can be split over machines (`--part I/N` takes shards g with g % N == I), resumed
//! (finished shards are skipped), and run with any number of threads to the same bytes.

pub mod bench;
pub mod config;
pub mod select;
pub mod sources;
mod summary;

pub use summary::BuildSummary;

pub use sources::SourceConfig;

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::{json, Value};

use crate::factory::config::BuildConfig;
use crate::sample::{make_samples, FrameSamples};
use crate::sources::{FrameRef, Source};
use crate::store::points::EncodedCloud;
use crate::store::{Layout, ShardData, StoreError, StoreReader, StoreWriter, FORMAT, FORMAT_VERSION, STATUS_OK, STATUS_SKIPPED};

#[derive(Clone)]
pub struct BuildOptions {
    pub out: PathBuf,
    /// Worker threads (None: all cores).
    pub threads: Option<usize>,
    /// (I, N): this process builds shards g with g % N == I.
    pub part: (u64, u64),
    /// Fail on the first bad frame instead of skipping it.
    pub strict: bool,
    /// Rebuild finished shards that hold skipped frames (after their files were mended).
    pub retry_skipped: bool,
    pub progress: bool,
    /// Where the store's keys are written: files under `out` (None), or a
    /// [`crate::store::Storage`] around them (the fault tests' failing disks).
    pub storage: Option<std::sync::Arc<dyn crate::store::Storage>>,
}

impl BuildOptions {
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self { out: out.into(), threads: None, part: (0, 1), strict: false, retry_skipped: false, progress: false, storage: None }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Source(#[from] crate::sources::SourceError),
    /// A file that cannot be read or written: the store's, a frame's, the config.
    #[error(transparent)]
    File(#[from] StoreError),
    #[error("bad frame (--strict): {0}")]
    Strict(String),
    /// A frame whose samples could not be encoded (the build stops: it is not the frame's fault).
    #[error("{0}")]
    Encode(String),
    #[error(transparent)]
    Sample(#[from] crate::sample::SampleError),
    #[error("no sources: add [[sources]] to the config or pass --source KIND:PATH")]
    NoSources,
    #[error("too many sources ({0}; at most 65535)")]
    TooManySources(usize),
    /// A source's frame selection (list, step, fraction, cap) that cannot be applied.
    #[error("{0}")]
    Selection(String),
    #[error("--part {part}/{parts}: want I/N with 0 <= I < N")]
    Part { part: u64, parts: u64 },
    #[error("thread pool: {0}")]
    ThreadPool(String),
}

/// One listed frame of the whole build.
#[derive(Clone, Debug)]
pub struct Listed {
    pub source: u16,
    pub frame: FrameRef,
    /// In the held-out (validation) split.
    pub held_out: bool,
}

/// The opened sources of a config and their listed, selected frames.
pub type Listing = (Vec<Box<dyn Source>>, Vec<Listed>);

/// Opens and lists every source of the config, in order, and applies the selection
/// (list, step, fraction, cap), the mix and the held-out split.
pub fn list_sources(cfg: &BuildConfig, progress: bool) -> Result<Listing, BuildError> {
    if cfg.sources.is_empty() {
        return Err(BuildError::NoSources);
    }
    if cfg.sources.len() > u16::MAX as usize {
        return Err(BuildError::TooManySources(cfg.sources.len()));
    }
    let spinner = if progress { ProgressBar::new_spinner() } else { ProgressBar::hidden() };
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let mut sources = Vec::new();
    let mut per_source = Vec::new();
    for entry in &cfg.sources {
        let s = entry.open_with_sensor(cfg.seed);
        // A watcher shows the files seen so far while a big folder is walked.
        let (done, seen) = (std::sync::atomic::AtomicBool::new(false), std::sync::atomic::AtomicU64::new(0));
        let frames = std::thread::scope(|scope| {
            scope.spawn(|| {
                while !done.load(std::sync::atomic::Ordering::Relaxed) {
                    let n = seen.load(std::sync::atomic::Ordering::Relaxed);
                    spinner.set_message(format!("listing {}: {n} files seen", s.name()));
                    std::thread::sleep(std::time::Duration::from_millis(100));
                }
            });
            let r = s.list_counting(&seen);
            done.store(true, std::sync::atomic::Ordering::Relaxed);
            r
        })?;
        if frames.is_empty() {
            if let Some((path, names)) = s.looks_for() {
                return Err(crate::sources::SourceError::Empty { source_name: s.name().to_string(), path, names }.into());
            }
        }
        let listed = frames.len();
        let frames = crate::factory::select::select(frames, &entry.select, cfg.seed, s.name()).map_err(BuildError::Selection)?;
        spinner.println(format!("{}: {listed} frames listed, {} selected", s.name(), frames.len()));
        per_source.push(frames);
        sources.push(s);
    }
    if cfg.mix_frames > 0 {
        let names: Vec<String> = sources.iter().map(|s| s.name().to_string()).collect();
        let weights: Vec<f64> = cfg.sources.iter().map(|e| e.select.weight).collect();
        per_source = crate::factory::select::mix(per_source, &weights, cfg.mix_frames, cfg.seed, &names);
    }
    spinner.finish_and_clear();
    let mut listed = Vec::new();
    for (i, frames) in per_source.into_iter().enumerate() {
        let name = sources[i].name().to_string();
        let sel = &cfg.sources[i].select;
        let frames = crate::factory::select::repeat(frames, sel.repeat);
        let before = listed.len();
        listed.extend(
            frames
                .into_iter()
                .map(|frame| Listed {
                    source: i as u16,
                    held_out: crate::factory::select::held_out_by(sel, cfg.seed, &name, &frame.id, cfg.split.held_out_fraction),
                    frame,
                })
                .filter(|l| l.held_out || !sel.held_out_only),
        );
        if let Some(scenes) = &sel.held_out_scenes {
            // A named scene that matches nothing is a typo, not an empty validation set.
            for s in scenes {
                if !listed[before..].iter().any(|l| crate::factory::select::in_scene(&l.frame.id, s)) {
                    return Err(BuildError::Selection(format!("source '{name}': held_out_scenes names '{s}', which holds no selected frame")));
                }
            }
        }
    }
    Ok((sources, listed))
}

/// What `pcmf build --dry-run` prints: frames per source after selection, and how many of
/// them are held out.
#[derive(Clone, Debug)]
pub struct DryRun {
    /// (source name, frames, held out).
    pub sources: Vec<(String, usize, usize)>,
    pub frames: usize,
    pub seconds: f64,
}

impl std::fmt::Display for DryRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (name, n, held) in &self.sources {
            writeln!(f, "{name}: {n} frames ({held} held out)")?;
        }
        write!(f, "{} frames in {:.2} s (nothing built)", self.frames, self.seconds)
    }
}

/// Lists and selects the config's frames without building anything.
pub fn dry_run(cfg: &BuildConfig, progress: bool) -> Result<DryRun, BuildError> {
    let t0 = Instant::now();
    let (sources, listed) = list_sources(cfg, progress)?;
    let per_source = sources
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let mine = listed.iter().filter(|l| l.source as usize == i);
            let (n, held) = mine.fold((0, 0), |(n, h), l| (n + 1, h + l.held_out as usize));
            (s.name().to_string(), n, held)
        })
        .collect();
    Ok(DryRun { sources: per_source, frames: listed.len(), seconds: t0.elapsed().as_secs_f64() })
}

/// Lists the config's sources and builds the store.
pub fn build(cfg: &BuildConfig, opts: &BuildOptions) -> Result<BuildSummary, BuildError> {
    let (sources, listed) = list_sources(cfg, opts.progress)?;
    build_listed(cfg, &sources, &listed, opts)
}

fn layout_of(cfg: &BuildConfig, n_frames: u64) -> Layout {
    Layout {
        n_frames,
        frames_per_shard: cfg.frames_per_shard as u64,
        per_frame: [cfg.shift.per_frame() as u64, cfg.focal.per_frame() as u64],
        max_points: cfg.max_voxels as u64,
        points_per_chunk: cfg.store.points_per_chunk as u64,
        zstd_level: cfg.store.zstd_level,
    }
}

fn root_attributes(cfg: &BuildConfig, sources: &[Box<dyn Source>], listed: &[Listed], layout: &Layout) -> serde_json::Map<String, Value> {
    let mut per_source = vec![0u64; sources.len()];
    for l in listed {
        per_source[l.source as usize] += 1;
    }
    let srcs: Vec<Value> = cfg.sources.iter().zip(sources).zip(&per_source).map(|((sc, s), n)| json!({"name": s.name(), "config": sc, "frames": n})).collect();
    let mut config = serde_json::to_value(cfg).expect("config serialises");
    // The sources are recorded one by one below; what the demo trains on the store is not
    // the store's business (a job's [demo] can change and keep its store).
    let recorded = config.as_object_mut().expect("object");
    recorded.remove("sources");
    recorded.remove("demo");
    let tasks: serde_json::Map<String, Value> =
        layout.tasks().into_iter().map(|t| (t.name().to_string(), json!({"samples_per_frame": layout.k(t), "n_samples": layout.n_samples(t)}))).collect();
    let (sub, cap) = layout.point_chunking();
    let mut m = serde_json::Map::new();
    m.insert("format".into(), json!(FORMAT));
    m.insert("format_version".into(), json!(FORMAT_VERSION));
    m.insert("contract".into(), json!({"version": crate::store::CONTRACT_VERSION, "normalisation": cfg.normalisation, "shift_target": "T = (D* - offset) / scale of N(p), p = d*_n + D*: N(p) - T is proportional to the true depth"}));
    m.insert("tool".into(), json!(format!("pcm-factory {}", env!("CARGO_PKG_VERSION"))));
    m.insert("config".into(), config);
    m.insert("sources".into(), Value::Array(srcs));
    m.insert("n_frames".into(), json!(layout.n_frames));
    m.insert("n_frames_held_out".into(), json!(listed.iter().filter(|l| l.held_out).count()));
    m.insert("frames_per_shard".into(), json!(layout.frames_per_shard));
    m.insert("n_shards".into(), json!(layout.n_shards()));
    m.insert("tasks".into(), Value::Object(tasks));
    m.insert("points_capacity".into(), json!(cap));
    m.insert("points_per_chunk".into(), json!(sub));
    m.insert("point_units".into(), json!("normalised depth; xyz = (origin + points) * voxel_size"));
    m
}

/// Outcome of one frame: its samples (their coordinates dropped) and their compressed points.
enum FrameOutcome {
    Ok(Box<(FrameInfo, FrameSamples, Vec<EncodedCloud>)>),
    Skipped {
        reason: String,
        line: String,
    },
    /// Not the frame's fault (the compressor failed): the build stops.
    Failed(String),
}

/// What a shard keeps of a frame once its samples are made: the depth itself (a megabyte and
/// more) is dropped at once, so its buffer is reused by the next frame instead of 64 of them
/// living, freshly page-faulted, until the shard is written.
struct FrameInfo {
    width: usize,
    height: usize,
    intrinsics: crate::geometry::camera::Intrinsics,
    /// The window of the source frame the samples were made from (x, y, width, height).
    window: [u16; 4],
}

fn process(sources: &[Box<dyn Source>], cfg: &BuildConfig, layout: &Layout, l: &Listed) -> FrameOutcome {
    let src = &sources[l.source as usize];
    let frame = match src.read(&l.frame, false) {
        Ok(f) => f,
        Err(e) => return FrameOutcome::Skipped { reason: e.reason.clone(), line: e.to_string() },
    };
    let (frame, window) = match cfg.sources[l.source as usize].select.crop_window(frame.width, frame.height, cfg.seed, src.name(), &l.frame.id) {
        Some(w) => (frame.cropped(w.x, w.y, w.width, w.height), [w.x, w.y, w.width, w.height]),
        None => {
            let (w, h) = (frame.width, frame.height);
            (frame, [0, 0, w, h])
        }
    };
    let at = || if l.frame.path.as_os_str().is_empty() { format!("{}/{}", src.name(), l.frame.id) } else { l.frame.path.display().to_string() };
    match make_samples(&frame, cfg) {
        Ok(mut s) => {
            let mut encoded = Vec::with_capacity(s.samples.len());
            for smp in &mut s.samples {
                match layout.encode_cloud(&smp.cloud.coords) {
                    Ok(c) => encoded.push(c),
                    Err(e) => return FrameOutcome::Failed(format!("cannot compress points (zstd: {e}): {}", at())),
                }
                smp.cloud.coords = Default::default();
            }
            FrameOutcome::Ok(Box::new((
                FrameInfo { width: frame.width, height: frame.height, intrinsics: frame.intrinsics, window: window.map(|v| v as u16) },
                s,
                encoded,
            )))
        }
        Err(e) => FrameOutcome::Skipped { reason: e.to_string(), line: format!("{e}: {}", at()) },
    }
}

/// Builds the store from an explicit frame list (the benchmark repeats one frame).
pub fn build_listed(cfg: &BuildConfig, sources: &[Box<dyn Source>], listed: &[Listed], opts: &BuildOptions) -> Result<BuildSummary, BuildError> {
    let t0 = Instant::now();
    let (part, parts) = opts.part;
    if parts == 0 || part >= parts {
        return Err(BuildError::Part { part, parts });
    }
    let layout = layout_of(cfg, listed.len() as u64);
    let storage = opts.storage.clone().unwrap_or_else(|| std::sync::Arc::new(crate::store::FileStorage::new(&opts.out)));
    let writer = StoreWriter::create_or_open(&opts.out, layout.clone(), root_attributes(cfg, sources, listed, &layout), storage)?;
    let _lock = crate::store::PartLock::acquire(&opts.out, part, parts)?;
    let mine: Vec<u64> = (0..layout.n_shards()).filter(|g| g % parts == part).collect();
    let todo = shards_to_build(&writer, &mine, opts.retry_skipped)?;
    let frames_todo: u64 = todo.iter().map(|&g| layout.shard_frames(g).count() as u64).sum();
    let bar = crate::util::progress::bar(frames_todo, opts.progress);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} frames {per_sec} ETA {eta} {msg}")
            .expect("template")
            .progress_chars("=> "),
    );
    let summary = Mutex::new(BuildSummary {
        frames_total: layout.n_frames,
        shards_total: layout.n_shards(),
        shards_in_part: mine.len() as u64,
        shards_already_done: (mine.len() - todo.len()) as u64,
        ..Default::default()
    });
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.threads.unwrap_or(0)).build().map_err(|e| BuildError::ThreadPool(e.to_string()))?;
    pool.install(|| {
        todo.par_iter().try_for_each(|&g| -> Result<(), BuildError> {
            let counted = build_shard(g, cfg, sources, listed, &layout, &writer, opts.strict, &bar)?;
            summary.lock().expect("summary lock").add(counted);
            Ok(())
        })
    })?;
    bar.finish_and_clear();
    let mut summary = summary.into_inner().expect("summary lock");
    summary.store_complete = finish_if_complete(&writer, &layout, &opts.out)?;
    summary.seconds = t0.elapsed().as_secs_f64();
    Ok(summary)
}

/// The shards of this part still to build: those not done, and with `retry_skipped` the
/// done ones holding skipped frames (unmarked first: a rewrite cut short must not leave a
/// shard marked done with files of two builds).
fn shards_to_build(writer: &StoreWriter, mine: &[u64], retry_skipped: bool) -> Result<Vec<u64>, BuildError> {
    let mut todo = Vec::new();
    for &g in mine {
        if !writer.is_done(g)? {
            todo.push(g);
        } else if retry_skipped && writer.has_skipped_frames(g)? {
            writer.unmark_done(g)?;
            todo.push(g);
        }
    }
    Ok(todo)
}

/// Reads, samples and writes shard g (its frames in parallel); returns what it counted.
#[allow(clippy::too_many_arguments)]
fn build_shard(
    g: u64,
    cfg: &BuildConfig,
    sources: &[Box<dyn Source>],
    listed: &[Listed],
    layout: &Layout,
    writer: &StoreWriter,
    strict: bool,
    bar: &ProgressBar,
) -> Result<BuildSummary, BuildError> {
    let range = layout.shard_frames(g);
    let frames = &listed[range.start as usize..range.end as usize];
    let outcomes: Vec<FrameOutcome> = frames
        .par_iter()
        .map(|l| {
            let o = process(sources, cfg, layout, l);
            bar.inc(1);
            o
        })
        .collect();
    if let Some(FrameOutcome::Failed(e)) = outcomes.iter().find(|o| matches!(o, FrameOutcome::Failed(_))) {
        return Err(BuildError::Encode(e.clone()));
    }
    if strict {
        if let Some(FrameOutcome::Skipped { line, .. }) = outcomes.iter().find(|o| matches!(o, FrameOutcome::Skipped { .. })) {
            return Err(BuildError::Strict(line.clone()));
        }
    }
    // Counted before the shard is written (assembling moves the clouds out); the caller adds
    // the count only once the shard is written.
    let counted = count_outcomes(&outcomes);
    writer.write_shard(g, &assemble(layout, range.start, frames, outcomes))?;
    Ok(counted)
}

/// One written shard's frames, samples, points and skip reasons.
fn count_outcomes(outcomes: &[FrameOutcome]) -> BuildSummary {
    let mut s = BuildSummary { shards_written: 1, ..Default::default() };
    for o in outcomes {
        match o {
            FrameOutcome::Ok(b) => {
                s.frames_read += 1;
                for (smp, points) in b.1.samples.iter().zip(&b.2) {
                    *s.samples_written.entry(smp.task.name().to_string()).or_default() += 1;
                    s.points_written += points.points as u64;
                    s.points_dropped += smp.dropped as u64;
                }
            }
            FrameOutcome::Skipped { reason, line } => {
                s.frames_skipped += 1;
                *s.skip_reasons.entry(reason_kind(reason)).or_default() += 1;
                s.skip_examples.push(line.clone());
            }
            FrameOutcome::Failed(_) => unreachable!("a shard with a failed frame stops before counting"),
        }
    }
    s
}

/// The store is complete when every shard (of every part) is done; then the root gets its
/// counts, computed from the store itself so that a resumed build writes the same bytes.
fn finish_if_complete(writer: &StoreWriter, layout: &Layout, out: &std::path::Path) -> Result<bool, BuildError> {
    let all_done = (0..layout.n_shards()).try_fold(true, |acc, g| writer.is_done(g).map(|d| acc && d))?;
    if all_done {
        let counts = crate::store::inspect::counts(&StoreReader::open(out)?)?;
        let mut extra = serde_json::Map::new();
        extra.insert("counts".into(), counts);
        writer.update_root_attributes(extra)?;
    }
    Ok(all_done)
}

/// A skip reason with every number replaced by `#`: the summary counts reasons by kind,
/// and each frame's own reason, numbers included, stays in `frames/error`.
pub fn reason_kind(reason: &str) -> String {
    let mut out = String::with_capacity(reason.len());
    let mut chars = reason.chars().peekable();
    while let Some(c) = chars.next() {
        if c.is_ascii_digit() {
            while chars.peek().is_some_and(|d| d.is_ascii_digit() || *d == '.') {
                chars.next();
            }
            out.push('#');
        } else {
            out.push(c);
        }
    }
    out
}

/// Lays one shard's outcomes out in store order.
fn assemble(layout: &Layout, first_frame: u64, listed: &[Listed], outcomes: Vec<FrameOutcome>) -> ShardData {
    let mut d = ShardData::empty(layout);
    for (j, (l, o)) in listed.iter().zip(outcomes).enumerate() {
        d.source[j] = l.source;
        d.id[j] = l.frame.id.clone();
        d.split[j] = l.held_out as u8;
        match o {
            FrameOutcome::Skipped { line, .. } => {
                d.status[j] = STATUS_SKIPPED;
                d.error[j] = line;
            }
            FrameOutcome::Failed(_) => unreachable!("the shard stopped before assembling"),
            FrameOutcome::Ok(b) => {
                let (frame, fs, encoded) = *b;
                d.status[j] = STATUS_OK;
                d.size[2 * j] = frame.width as u16;
                d.size[2 * j + 1] = frame.height as u16;
                d.window[4 * j..4 * j + 4].copy_from_slice(&frame.window);
                let k = frame.intrinsics;
                d.intrinsics[4 * j..4 * j + 4].copy_from_slice(&[k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32]);
                d.norm[2 * j..2 * j + 2].copy_from_slice(&[fs.norm.offset as f32, fs.norm.scale as f32]);
                d.valid_pixels[j] = fs.valid_pixels as u32;
                for (smp, points) in fs.samples.into_iter().zip(encoded) {
                    let kt = layout.k(smp.task) as usize;
                    let t = &mut d.tasks.iter_mut().find(|(t, _)| *t == smp.task).expect("task present").1;
                    let s = j * kt + smp.index;
                    t.count[s] = points.points as u32;
                    t.before_cap[s] = smp.cloud.before_cap as u32;
                    t.dropped[s] = smp.dropped;
                    t.origin[3 * s..3 * s + 3].copy_from_slice(&smp.cloud.origin);
                    t.voxel_size[s] = smp.cloud.voxel_size;
                    t.target[s] = smp.target;
                    t.draw[s] = smp.draw;
                    t.frame[s] = (first_frame + j as u64) as u32;
                    let k = smp.intrinsics;
                    t.intrinsics[4 * s..4 * s + 4].copy_from_slice(&[k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32]);
                    t.norm[2 * s..2 * s + 2].copy_from_slice(&[smp.norm.offset as f32, smp.norm.scale as f32]);
                    t.points[s] = Some(points);
                }
            }
        }
    }
    d
}

/// The build config a store was made with (its sources included), from its attributes:
/// what `pcmf eval --store` reads the held-out frames with.
pub fn store_build_config(store: &std::path::Path) -> Result<BuildConfig, BuildError> {
    let r = StoreReader::open(store)?;
    let attrs = r.attributes();
    let other = |why: &str| BuildError::File(StoreError { reason: why.to_string(), path: store.join("zarr.json") });
    let mut cfg = attrs.get("config").cloned().ok_or_else(|| other("store has no recorded config"))?;
    let sources: Vec<Value> =
        attrs.get("sources").and_then(|s| s.as_array()).map(|a| a.iter().filter_map(|s| s.get("config").cloned()).collect()).unwrap_or_default();
    cfg.as_object_mut().ok_or_else(|| other("store config is not a table"))?.insert("sources".into(), sources.into());
    drop_nulls(&mut cfg);
    let text = toml::to_string(&cfg).map_err(|e| other(&format!("store config cannot be re-read ({e})")))?;
    Ok(BuildConfig::from_toml(&text, &store.display().to_string())?)
}

/// Removes JSON nulls (unset optional keys), which TOML cannot hold.
fn drop_nulls(v: &mut Value) {
    match v {
        Value::Object(m) => {
            m.retain(|_, x| !x.is_null());
            m.values_mut().for_each(drop_nulls);
        }
        Value::Array(a) => a.iter_mut().for_each(drop_nulls),
        _ => {}
    }
}

/// A reader of one listed frame.
pub type FrameReader = Box<dyn Fn() -> Result<crate::sources::frame::Frame, crate::sources::frame::FrameError> + Send + Sync>;

/// Readers for the frames of a build config: the held-out ones only (`held_out_only`), at
/// most `max_frames`, in listing order.
pub fn frame_readers(cfg: &BuildConfig, held_out_only: bool, max_frames: Option<usize>) -> Result<Vec<FrameReader>, BuildError> {
    let (sources, listed) = list_sources(cfg, false)?;
    let sources: std::sync::Arc<Vec<Box<dyn Source>>> = std::sync::Arc::new(sources);
    let mut out: Vec<FrameReader> = Vec::new();
    // Copies of a frame (`repeat`, a mix's repeats) are the same depth: scored once.
    for l in listed.into_iter().filter(|l| (!held_out_only || l.held_out) && !crate::factory::select::is_copy(&l.frame.id)) {
        if max_frames.is_some_and(|m| out.len() >= m) {
            break;
        }
        let sources = sources.clone();
        let min_valid = cfg.min_valid_fraction;
        out.push(Box::new(move || {
            let f = sources[l.source as usize].read(&l.frame, false)?;
            // A frame the build skips (a sparse LiDAR projection, say) is no test map either.
            crate::sample::valid_stats(&f.depth_m, min_valid).map_err(|e| crate::sources::frame::FrameError::new(&l.frame.path, e.to_string()))?;
            Ok(f)
        }));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skip_reasons_are_counted_by_kind_not_by_their_numbers() {
        assert_eq!(reason_kind("only 3.2 % of pixels have valid depth (at least 10 %)"), "only # % of pixels have valid depth (at least # %)");
        assert_eq!(reason_kind("only 41 % of pixels have valid depth (at least 10 %)"), reason_kind("only 3.25 % of pixels have valid depth (at least 10 %)"));
        assert_eq!(reason_kind("bad depth PNG (wrong bit depth)"), "bad depth PNG (wrong bit depth)");
        assert_eq!(reason_kind("depth 320x240, image 640x480"), "depth #x#, image #x#");
    }
}
