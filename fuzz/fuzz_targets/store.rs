//! A store damaged the way copies between machines damage it: one of its files (metadata or
//! shard, picked by the first two bytes) replaced by the rest of the input, truncated, or with
//! bytes flipped. Opening it, summarising it (`pcmf inspect`), reading every sample and
//! making a training batch of every sample (the loader `pcmf train` uses) and reading the
//! held-out frames of its recorded build config (what `pcmf eval --store` evaluates) give
//! values or one-line errors, never a panic (and, under libFuzzer's limits, no allocation far beyond
//! the files' size).
#![no_main]
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use pcm_factory::sample::Task;
use pcm_factory::store::StoreReader;

fuzz_target!(|data: &[u8]| {
    if data.len() < 3 {
        return;
    }
    let (template, files) = template();
    let work = template.with_file_name(format!("work-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    copy_dir(template, &work);
    let rel = &files[u16::from_le_bytes([data[0], data[1]]) as usize % files.len()];
    let target = work.join(rel);
    let rest = &data[3..];
    let mut bytes = std::fs::read(&target).unwrap();
    match data[2] % 3 {
        0 => bytes = rest.to_vec(),
        1 => bytes.truncate(rest.iter().map(|&b| b as usize).sum::<usize>() % (bytes.len() + 1)),
        _ => {
            for pair in rest.chunks(3) {
                if let [a, b, x] = pair {
                    let n = bytes.len().max(1);
                    let i = u16::from_le_bytes([*a, *b]) as usize % n;
                    if let Some(v) = bytes.get_mut(i) {
                        *v ^= x;
                    }
                }
            }
        }
    }
    std::fs::write(&target, &bytes).unwrap();
    let one_line = |e: &dyn std::fmt::Display| assert!(!e.to_string().contains('\n'), "{e}");
    // `pcmf eval --store`: the recorded build config, then its held-out frames.
    match pcm_factory::factory::store_build_config(&work) {
        Ok(cfg) => match pcm_factory::factory::frame_readers(&cfg, true, Some(4)) {
            Ok(readers) => {
                for read in readers {
                    if let Err(e) = read() {
                        one_line(&e);
                    }
                }
            }
            Err(e) => one_line(&e),
        },
        Err(e) => one_line(&e),
    }
    let r = match StoreReader::open(&work) {
        Ok(r) => r,
        Err(e) => return one_line(&e),
    };
    if let Err(e) = pcm_factory::store::inspect::report(&r) {
        one_line(&e);
    }
    for task in [Task::Shift, Task::Focal] {
        match r.task_samples(task) {
            Ok(samples) => {
                let ids: Vec<u64> = (0..samples.len() as u64).collect();
                match pcm_factory::store::loader::make_batch(&samples, &ids, 0, 64, 0, 0, &pcm_factory::store::loader::Augment::NONE) {
                    Ok(b) => assert_eq!((b.xyz.len(), b.target.len()), (ids.len() * 3 * 64, ids.len())),
                    Err(e) => one_line(&e),
                }
            }
            Err(e) => one_line(&e),
        }
        for i in 0..4 {
            match r.sample(task, i) {
                Ok(Some(s)) => assert!(s.xyz.iter().all(|c| c.len() == s.xyz[0].len())),
                Ok(None) => {}
                Err(e) => one_line(&e),
            }
        }
    }
});

/// A four-frame store built once per process, and its files (relative paths, sorted).
fn template() -> &'static (PathBuf, Vec<PathBuf>) {
    static T: OnceLock<(PathBuf, Vec<PathBuf>)> = OnceLock::new();
    T.get_or_init(|| {
        let base = std::env::temp_dir().join(format!("pcmf-fuzz-store-{}", std::process::id()));
        let out = base.join("template.zarr");
        let cfg = pcm_factory::factory::config::BuildConfig::from_toml(
            "frames_per_shard = 2\nmax_voxels = 300\n[split]\nheld_out_fraction = 0.5\n[store]\npoints_per_chunk = 128\n[[sources]]\nkind = \"boxrooms\"\ncount = 4\nwidth = 32\nheight = 24\n",
            "fuzz",
        )
        .unwrap();
        let mut o = pcm_factory::factory::BuildOptions::new(&out);
        o.threads = Some(1);
        pcm_factory::factory::build(&cfg, &o).unwrap();
        // The undamaged store has held-out frames for the eval path to read.
        assert!(!pcm_factory::factory::frame_readers(&pcm_factory::factory::store_build_config(&out).unwrap(), true, None).unwrap().is_empty());
        let mut files: Vec<PathBuf> = walkdir::WalkDir::new(&out).into_iter().filter_map(|e| e.ok()).filter(|e| e.file_type().is_file()).map(|e| e.path().strip_prefix(&out).unwrap().to_path_buf()).collect();
        files.sort();
        (out, files)
    })
}

fn copy_dir(from: &Path, to: &Path) {
    for e in walkdir::WalkDir::new(from).into_iter().filter_map(|e| e.ok()) {
        let dest = to.join(e.path().strip_prefix(from).unwrap());
        if e.file_type().is_dir() {
            std::fs::create_dir_all(&dest).unwrap();
        } else {
            std::fs::copy(e.path(), &dest).unwrap();
        }
    }
}
