//! Which networks a run folder's PCM is made of: `models.json`, written by `pcmf demo` beside
//! the trainings, read by `pcmf infer --run` and `pcmf eval --run` (and tools/bench-focal.sh;
//! `Pcm::load_ensembles` loads the set),
//! so an ensemble is named once, by the job that trained it, instead of being worked out from
//! whatever folders happen to lie there.
//!
//! ```json
//! { "shift": ["shift"], "focal": ["focal", "focal-seed-1", "focal-seed-2"] }
//! ```
//! Paths are relative to the run folder (or absolute); each is a checkpoint as
//! `--shift-model` / `--focal-model` take it.

use std::path::{Path, PathBuf};

use crate::util::PathError;

/// The record's file name in a run folder.
pub const MODELS_FILE: &str = "models.json";

/// The shift and focal checkpoints of one PCM; more than one of a task is an ensemble.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSet {
    pub shift: Vec<PathBuf>,
    pub focal: Vec<PathBuf>,
}

impl ModelSet {
    /// Writes `run/models.json` (atomically), each path inside `run` stored relative to it so
    /// the folder can be moved whole.
    pub fn write(&self, run: &Path) -> Result<(), crate::util::atomic::WriteError> {
        let rel = |ps: &[PathBuf]| ps.iter().map(|p| p.strip_prefix(run).map_or_else(|_| p.clone(), Path::to_path_buf)).collect();
        let record = ModelSet { shift: rel(&self.shift), focal: rel(&self.focal) };
        // A path that is not UTF-8 cannot be stored in JSON: an error naming the file, not a panic.
        crate::util::atomic::write_via(&run.join(MODELS_FILE), |tmp| match serde_json::to_string_pretty(&record) {
            Ok(text) => std::fs::write(tmp, text + "\n").map_err(|e| e.to_string()),
            Err(e) => Err(format!("a network's path cannot be stored as JSON: {e}")),
        })
    }

    /// Reads `run/models.json`, its relative paths resolved against `run`. A missing or
    /// unreadable record, or one without a network of each task, is refused naming the file.
    pub fn read(run: &Path) -> Result<Self, PathError> {
        let file = run.join(MODELS_FILE);
        let text = std::fs::read_to_string(&file).map_err(|e| {
            let why = if e.kind() == std::io::ErrorKind::NotFound {
                "missing (pcmf demo writes it; name other networks with --shift-model and --focal-model)".to_string()
            } else {
                e.to_string()
            };
            PathError::new(&file, why)
        })?;
        let set: ModelSet = serde_json::from_str(&text).map_err(|e| PathError::new(&file, format!("not a models record ({e})")))?;
        for (task, ps) in [("shift", &set.shift), ("focal", &set.focal)] {
            if ps.is_empty() {
                return Err(PathError::new(&file, format!("names no {task} network")));
            }
        }
        let abs = |ps: Vec<PathBuf>| ps.into_iter().map(|p| if p.is_absolute() { p } else { run.join(p) }).collect();
        Ok(ModelSet { shift: abs(set.shift), focal: abs(set.focal) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_round_trips_with_paths_inside_the_run_relative() {
        let tmp = tempfile::tempdir().unwrap();
        let run = tmp.path().join("run");
        std::fs::create_dir(&run).unwrap();
        let elsewhere = tmp.path().join("other/focal");
        let set = ModelSet { shift: vec![run.join("shift")], focal: vec![run.join("focal"), run.join("focal-seed-1"), elsewhere.clone()] };
        set.write(&run).unwrap();
        let stored: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join(MODELS_FILE)).unwrap()).unwrap();
        assert_eq!(stored["shift"], serde_json::json!(["shift"]));
        assert_eq!(stored["focal"], serde_json::json!(["focal", "focal-seed-1", elsewhere.to_str().unwrap()]));
        assert_eq!(ModelSet::read(&run).unwrap(), set);
        // Moved whole, the record follows the folder.
        let moved = tmp.path().join("moved");
        std::fs::rename(&run, &moved).unwrap();
        assert_eq!(ModelSet::read(&moved).unwrap().focal[..2], [moved.join("focal"), moved.join("focal-seed-1")]);
    }

    #[test]
    fn missing_broken_or_empty_records_are_refused_naming_the_file() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join(MODELS_FILE);
        let e = ModelSet::read(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("missing") && e.contains(&file.display().to_string()), "{e}");
        for (text, why) in [
            ("{\"shift\": [\"shift\"]", "not a models record"),
            ("{\"shift\": [\"s\"], \"focal\": []}", "names no focal network"),
            ("{\"shift\": [\"s\"], \"focal\": [\"f\"], \"extra\": 1}", "unknown field"),
        ] {
            std::fs::write(&file, text).unwrap();
            let e = ModelSet::read(tmp.path()).unwrap_err().to_string();
            assert!(e.contains(why) && e.contains(&file.display().to_string()) && !e.contains('\n'), "{text}: {e}");
        }
        // A path JSON cannot hold is refused naming the record, and the old record stays.
        #[cfg(unix)]
        {
            use std::os::unix::ffi::OsStrExt;
            let before = std::fs::read(&file).unwrap();
            let odd = PathBuf::from(std::ffi::OsStr::from_bytes(b"focal-\xff"));
            let e = ModelSet { shift: vec!["shift".into()], focal: vec![odd] }.write(tmp.path()).unwrap_err().to_string();
            assert!(e.contains("cannot be stored as JSON") && e.contains(&file.display().to_string()), "{e}");
            assert_eq!(std::fs::read(&file).unwrap(), before);
        }
    }
}
