//! Every config under configs/ parses, and configs/reference.toml shows every key.

use std::collections::BTreeSet;
use std::path::Path;

use pcm_factory::factory::config::{BuildConfig, DEFAULTS};

fn key_paths(prefix: &str, t: &toml::Table, out: &mut BTreeSet<String>) {
    for (k, v) in t {
        let p = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(sub) => key_paths(&p, sub, out),
            toml::Value::Array(items) if items.iter().all(|i| i.is_table()) && !items.is_empty() => {
                for i in items {
                    let t = i.as_table().unwrap();
                    let kind = t.get("kind").and_then(|k| k.as_str()).unwrap_or("?");
                    key_paths(&format!("{p}[{kind}]"), t, out);
                }
            }
            _ => {
                out.insert(p);
            }
        }
    }
}

/// The .toml files of a folder under configs/ (not its subfolders).
fn tomls(sub: &str) -> Vec<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(sub);
    let mut v: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|x| x == "toml")).collect();
    v.sort();
    v
}

#[test]
fn every_config_parses() {
    let files = tomls("");
    let is_study = |p: &std::path::PathBuf| p.file_name().unwrap().to_str().unwrap().starts_with("study-");
    for p in files.iter().filter(|p| !is_study(p)) {
        BuildConfig::from_file(p).unwrap_or_else(|e| panic!("{e}"));
    }
    assert!(files.len() >= 3);
    #[cfg(feature = "train")]
    for p in files.iter().filter(|p| is_study(p)) {
        let s = pcm_factory::workflows::study::StudyConfig::from_file(p).unwrap_or_else(|e| panic!("{e}"));
        for v in &s.variants {
            s.variant_configs(v).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

#[test]
fn reference_config_lists_every_key_at_its_default() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/reference.toml");
    let reference: toml::Table = std::fs::read_to_string(&path).unwrap().parse().unwrap();
    let mut have = BTreeSet::new();
    key_paths("", &reference, &mut have);
    let mut want = BTreeSet::new();
    key_paths("", &DEFAULTS.parse().unwrap(), &mut want);
    // Every source kind with all of its keys, as serialised from its defaults.
    let cfg = BuildConfig::from_file(&path).unwrap();
    for s in &cfg.sources {
        let t = toml::Table::try_from(&s.config).unwrap();
        let kind = t["kind"].as_str().unwrap().to_string();
        key_paths(&format!("sources[{kind}]"), &t, &mut want);
    }
    // The selection keys appear in at least one source example.
    for k in ["step", "list", "max_frames", "fraction", "weight", "repeat", "held_out_scenes", "held_out_only"] {
        assert!(have.iter().any(|p| p.starts_with("sources[") && p.ends_with(&format!("].{k}"))), "no source example shows '{k}'");
    }
    // So does every sensor parameter, at the value of the preset it names.
    let sensor = cfg.sources.iter().find(|s| !s.sensor.0.is_none()).expect("a source example with a sensor");
    let preset = pcm_factory::sources::sensor::SensorModel::preset(&sensor.sensor.0.preset).unwrap();
    assert_eq!(sensor.sensor.0, preset, "the sensor example shows its preset's values");
    for k in toml::Table::try_from(&preset).unwrap().keys() {
        assert!(have.iter().any(|p| p.ends_with(&format!("].sensor.{k}"))), "no source example shows sensor key '{k}'");
    }
    let missing: Vec<_> = want.difference(&have).collect();
    assert!(missing.is_empty(), "configs/reference.toml lacks {missing:?}");
    // And the values are the defaults (sources aside).
    let mut no_sources = cfg.clone();
    no_sources.sources.clear();
    assert_eq!(no_sources, BuildConfig::defaults());
    for s in &cfg.sources {
        let kind = toml::Table::try_from(&s.config).unwrap()["kind"].as_str().unwrap().to_string();
        if kind == "custom" {
            continue; // has required keys without defaults (depth_glob)
        }
        let defaults = if kind == "boxrooms" {
            pcm_factory::factory::SourceConfig::parse_cli("boxrooms:200").unwrap()
        } else {
            let path = toml::Table::try_from(&s.config).unwrap()["path"].as_str().unwrap().to_string();
            pcm_factory::factory::SourceConfig::parse_cli(&format!("{kind}:{path}")).unwrap()
        };
        assert_eq!(&s.config, &defaults, "{kind} example is not at its defaults");
    }
}

#[cfg(feature = "train")]
#[test]
fn training_configs_parse_and_the_reference_lists_every_key() {
    use pcm_factory::train::config::{TrainConfig, TINY};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/train");
    let files = tomls("train");
    for p in &files {
        TrainConfig::from_file(p).unwrap_or_else(|e| panic!("{e}"));
    }
    assert!(files.len() >= 2);
    let reference: toml::Table = std::fs::read_to_string(dir.join("reference.toml")).unwrap().parse().unwrap();
    let (mut have, mut want) = (BTreeSet::new(), BTreeSet::new());
    key_paths("", &reference, &mut have);
    key_paths("", &TINY.parse().unwrap(), &mut want);
    assert_eq!(have, want);
    // At its defaults: the reference file is the tiny preset.
    assert_eq!(TrainConfig::from_file(&dir.join("reference.toml")).unwrap(), TrainConfig::preset(pcm_factory::train::Preset::Tiny).unwrap());
    assert_eq!(TrainConfig::from_file(&dir.join("paper.toml")).unwrap(), TrainConfig::preset(pcm_factory::train::Preset::Paper).unwrap());
}

/// The real-mix job holds out whole scene groups of the real frames, uses each training frame
/// three times, and the sources study's variants keep the same held-out frames while they
/// drop the real or the rendered training frames.
#[cfg(feature = "train")]
#[test]
fn the_real_mix_holds_out_whole_groups_and_its_study_keeps_the_held_out_set() {
    use std::collections::{BTreeMap, BTreeSet};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let s = pcm_factory::workflows::study::StudyConfig::from_file(&root.join("configs/study-real-sources.toml")).unwrap();
    let mut held_sets = Vec::new();
    for v in &s.variants {
        let (b, _) = s.variant_configs(v).unwrap();
        let (sources, listed) = pcm_factory::factory::list_sources(&b, false).unwrap();
        let name = |l: &pcm_factory::factory::Listed| sources[l.source as usize].name().to_string();
        let held: BTreeSet<(String, String)> = listed.iter().filter(|l| l.held_out).map(|l| (name(l), l.frame.id.clone())).collect();
        // Train frames by kind (real or rendered), and each real group's side of the split.
        let mut train = BTreeMap::<bool, usize>::new();
        let mut side = BTreeMap::<String, BTreeSet<bool>>::new();
        for l in &listed {
            let real = name(l) == "real";
            if !l.held_out {
                *train.entry(real).or_default() += 1;
            }
            if real {
                side.entry(l.frame.id.split('/').next().unwrap().to_string()).or_default().insert(l.held_out);
            }
        }
        assert!(side.values().all(|s| s.len() == 1), "{}: a real group on both sides: {side:?}", v.name);
        let held_groups: BTreeSet<&str> = side.iter().filter(|(_, s)| s.contains(&true)).map(|(g, _)| g.as_str()).collect();
        assert_eq!(
            held_groups,
            BTreeSet::from(["eth3d-playground", "gqcnn-phoxi", "graspnet-example", "tri-dgp-scene02", "tum-fr1xyz", "uoc-tabletopdemo"]),
            "{}",
            v.name
        );
        let real_train = train.get(&true).copied().unwrap_or(0);
        let render_train = train.get(&false).copied().unwrap_or(0);
        match v.name.as_str() {
            // 313 frames, 76 of them in the held-out groups (37 + 9 + 10 + 1 + 1 + 18), three copies each.
            "renders-real" => assert_eq!((real_train, render_train > 800), (3 * (313 - 76), true)),
            "renders-only" => assert_eq!((real_train, render_train > 800), (0, true)),
            "real-only" => assert_eq!((real_train, render_train), (3 * (313 - 76), 0)),
            other => panic!("unexpected variant {other}"),
        }
        held_sets.push(held);
    }
    assert!(held_sets.windows(2).all(|w| w[0] == w[1]), "the variants' held-out frames differ");
    // Held-out copies are listed (the trainer validates on them) but scored once.
    let copies = held_sets[0].iter().filter(|(_, id)| pcm_factory::factory::select::is_copy(id)).count();
    assert_eq!(copies, 2 * 76);
}

/// The demo evaluates a mixed job's held-out renders and real frames apart, and trains a depth
/// job's frames as disparity maps under `--map disparity` (the disparity job's normalisation
/// and shift range, the same sources).
#[cfg(feature = "train")]
#[test]
fn the_demo_splits_a_mixed_jobs_evaluation_and_turns_a_depth_job_to_disparity() {
    use pcm_factory::sample::{MapKind, NormMode};
    use pcm_factory::workflows::demo::{eval_sets, for_map};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mix = BuildConfig::from_file(&root.join("configs/real-mix.toml")).unwrap();
    let sets = eval_sets(&mix).unwrap();
    assert_eq!(sets.iter().map(|(n, _)| *n).collect::<Vec<_>>(), ["renders", "real-frames"]);
    assert_eq!(sets[0].1.sources.len(), 5);
    assert!(sets[0].1.sources.iter().all(|s| s.config.is_rendered()));
    assert!(sets[1].1.sources.len() == 1 && !sets[1].1.sources[0].config.is_rendered());
    let renders = BuildConfig::from_file(&root.join("configs/default.toml")).unwrap();
    assert_eq!(eval_sets(&renders).unwrap().len(), 1);
    let d = for_map(mix.clone(), MapKind::Disparity);
    let job = BuildConfig::from_file(&root.join("configs/disparity.toml")).unwrap();
    assert_eq!((d.normalisation.map, d.normalisation.mode, d.shift.range), (MapKind::Disparity, NormMode::Median, job.shift.range));
    assert_eq!((job.normalisation.mode, d.sources.clone()), (NormMode::Median, mix.sources.clone()));
    assert_eq!(for_map(job.clone(), MapKind::Disparity), job);
    assert_eq!(for_map(mix.clone(), MapKind::Depth), mix);
}

/// A study variant's `[variants.train.focal]` changes the focal network's config only: the
/// grids study's two variants train the same shift network on the same store, and focal
/// networks whose grids differ by the paper's factor; a network's own seed is refused.
#[cfg(feature = "train")]
#[test]
fn a_variant_can_change_one_networks_training_only() {
    use pcm_factory::workflows::study::StudyConfig;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = root.join("configs/study-focal-grids.toml");
    let s = StudyConfig::from_file(&path).unwrap();
    let [(b16, t16), (b32, t32)] = [0, 1].map(|i| s.variant_configs(&s.variants[i]).unwrap());
    assert_eq!(b16, b32);
    assert_eq!(b16.focal.jitter_share, 0.5);
    assert_eq!(t16.shift, t32.shift);
    assert_eq!((t16.shift.model.resolution_multiplier, t16.focal.model.resolution_multiplier, t32.focal.model.resolution_multiplier), (0.5, 0.5, 1.0));
    let grids = |t: &pcm_factory::train::TrainConfig| t.model.voxel_grids().filter(|&r| r > 0).collect::<Vec<_>>();
    assert_eq!((grids(&t16.focal), grids(&t32.focal)), (vec![16, 8, 4], vec![32, 16, 8]));
    // Everything else of the focal network is the preset's.
    let mut same = t32.focal.clone();
    same.model.resolution_multiplier = 0.5;
    assert_eq!(same, t16.focal);

    let dir = tempfile::tempdir().unwrap();
    let study = std::fs::read_to_string(&path).unwrap().replace("base = \"real-mix.toml\"", &format!("base = {:?}", root.join("configs/real-mix.toml")));
    for (extra, why) in
        [("[variants.train.focal]\nseed = 3\n", "train.focal sets seed or preset"), ("[variants.train]\nshift = 1\n", "train.shift must be a table")]
    {
        let p = dir.path().join("study.toml");
        std::fs::write(&p, format!("{study}\n[[variants]]\nname = \"bad\"\n{extra}")).unwrap();
        let s = StudyConfig::from_file(&p).unwrap();
        let e = s.variant_configs(&s.variants[2]).unwrap_err().to_string();
        assert!(e.contains(why) && e.contains("variant bad"), "{e}");
    }
}
