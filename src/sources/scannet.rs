//! ScanNet v2: the SensReader export (`<scene>/depth/<i>.png`, `color/<i>.jpg`,
//! `pose/<i>.txt`, `intrinsic/intrinsic_depth.txt`) and `.sens` files read directly.
//!
//! `.sens` (version 4, little-endian; checked against ScanNet's `SensReader/python/
//! SensorData.py`): version u32; sensor name (u64 length + bytes); intrinsic_color,
//! extrinsic_color, intrinsic_depth, extrinsic_depth (16 f32 each, row-major 4x4); colour
//! and depth compression (i32 each); colour width, height, depth width, height (u32 each);
//! depth_shift (f32); frame count (u64); then per frame camera_to_world (16 f32),
//! timestamp_color, timestamp_depth, color_size_bytes, depth_size_bytes (u64 each), colour
//! bytes, depth bytes. Files are gigabytes: listing reads only the frame headers (seeking
//! over the payloads) and a frame read seeks straight to its offset. Poses of frames where
//! tracking was lost (-inf) are ignored: the PCM needs no pose.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use super::decode;
use super::{FrameRef, Source, SourceError};
use crate::geometry::camera::Intrinsics;
use crate::sources::frame::{Frame, FrameError};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScanNetConfig {
    /// An export folder (a scene or a folder of scenes), a .sens file, or a folder of them.
    pub path: PathBuf,
    #[serde(default = "default_name")]
    pub name: String,
    /// Depth units per metre for exports (.sens files carry their own).
    #[serde(default = "default_shift")]
    pub depth_shift: f64,
    /// Depth at or beyond this (metres) is no data.
    #[serde(default = "default_far")]
    pub far_m: f64,
    #[serde(default)]
    pub near_m: f64,
}

fn default_name() -> String {
    "scannet".into()
}
fn default_shift() -> f64 {
    1000.0
}
fn default_far() -> f64 {
    10.0
}

/// The parts of a .sens header the PCM needs.
#[derive(Clone, Debug, PartialEq)]
pub struct SensHeader {
    pub intrinsic_depth: Intrinsics,
    pub color_compression: i32,
    pub depth_compression: i32,
    pub color_size: (u32, u32),
    pub depth_size: (u32, u32),
    pub depth_shift: f32,
    pub n_frames: u64,
    /// Byte offset of the first frame.
    pub frames_start: u64,
}

fn u32_le(r: &mut impl Read) -> std::io::Result<u32> {
    let mut b = [0u8; 4];
    r.read_exact(&mut b)?;
    Ok(u32::from_le_bytes(b))
}
fn u64_le(r: &mut impl Read) -> std::io::Result<u64> {
    let mut b = [0u8; 8];
    r.read_exact(&mut b)?;
    Ok(u64::from_le_bytes(b))
}
fn f32s(r: &mut impl Read, n: usize) -> std::io::Result<Vec<f32>> {
    let mut b = vec![0u8; 4 * n];
    r.read_exact(&mut b)?;
    Ok(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}

const FRAME_HEADER: u64 = 16 * 4 + 4 * 8;

impl SensHeader {
    pub fn read(r: &mut (impl Read + Seek), path: &Path) -> Result<Self, FrameError> {
        let io = |e: std::io::Error| FrameError::new(path, format!("truncated .sens header ({})", e.kind()));
        let version = u32_le(r).map_err(io)?;
        if version != 4 {
            return Err(FrameError::new(path, format!("not a version-4 .sens file (version {version})")));
        }
        let name_len = u64_le(r).map_err(io)?;
        if name_len > 4096 {
            return Err(FrameError::new(path, format!("bad .sens header (sensor name of {name_len} bytes)")));
        }
        r.seek(SeekFrom::Current(name_len as i64)).map_err(io)?;
        let mats = f32s(r, 64).map_err(io)?;
        let kd = &mats[32..48];
        let intrinsic_depth = Intrinsics { fx: kd[0] as f64, fy: kd[5] as f64, cx: kd[2] as f64, cy: kd[6] as f64 };
        let color_compression = u32_le(r).map_err(io)? as i32;
        let depth_compression = u32_le(r).map_err(io)? as i32;
        let (cw, ch, dw, dh) = (u32_le(r).map_err(io)?, u32_le(r).map_err(io)?, u32_le(r).map_err(io)?, u32_le(r).map_err(io)?);
        let depth_shift = f32::from_le_bytes(u32_le(r).map_err(io)?.to_le_bytes());
        let n_frames = u64_le(r).map_err(io)?;
        let frames_start = r.stream_position().map_err(io)?;
        if !intrinsic_depth.is_finite_positive() {
            return Err(FrameError::new(path, format!("bad .sens depth intrinsics {intrinsic_depth:?}")));
        }
        if dw == 0 || dh == 0 || dw > 8192 || dh > 8192 {
            return Err(FrameError::new(path, format!("bad .sens depth size {dw}x{dh}")));
        }
        if !(depth_shift.is_finite() && depth_shift > 0.0) {
            return Err(FrameError::new(path, format!("bad .sens depth_shift {depth_shift}")));
        }
        if !(0..=1).contains(&depth_compression) {
            return Err(FrameError::new(path, format!("unsupported .sens depth compression {depth_compression} (want 0 raw or 1 zlib)")));
        }
        Ok(Self { intrinsic_depth, color_compression, depth_compression, color_size: (cw, ch), depth_size: (dw, dh), depth_shift, n_frames, frames_start })
    }

    fn max_depth_bytes(&self) -> u64 {
        let raw = self.depth_size.0 as u64 * self.depth_size.1 as u64 * 2;
        raw + raw / 100 + 1024 // zlib never grows data by more than a few bytes per block
    }
}

/// Offsets of every frame of a .sens file, reading only frame headers.
pub fn list_sens(path: &Path) -> Result<(SensHeader, Vec<u64>), FrameError> {
    let f = File::open(path).map_err(|e| FrameError::new(path, format!("cannot read ({})", e.kind())))?;
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    list_sens_from(&mut BufReader::new(f), len, path)
}

/// [`list_sens`] over any seekable reader of `len` bytes (fuzzing, tests).
pub fn list_sens_from(r: &mut (impl Read + Seek), len: u64, path: &Path) -> Result<(SensHeader, Vec<u64>), FrameError> {
    let h = SensHeader::read(r, path)?;
    let mut offsets = Vec::with_capacity(h.n_frames.min(1 << 20) as usize);
    let mut at = h.frames_start;
    for i in 0..h.n_frames {
        let short = |why: &str| FrameError::new(path, format!(".sens header says {} frames but frame {i} {why}", h.n_frames));
        if at + FRAME_HEADER > len {
            return Err(short("is missing (file ends)"));
        }
        r.seek(SeekFrom::Start(at + 16 * 4 + 2 * 8)).map_err(|_| short("cannot be reached"))?;
        let (cs, ds) = (u64_le(r).map_err(|_| short("is cut"))?, u64_le(r).map_err(|_| short("is cut"))?);
        if ds == 0 || ds > h.max_depth_bytes() || cs > 64 << 20 {
            return Err(short(&format!("has implausible sizes (colour {cs}, depth {ds} bytes)")));
        }
        if at.saturating_add(FRAME_HEADER).saturating_add(cs).saturating_add(ds) > len {
            return Err(short("is cut short (file ends)"));
        }
        offsets.push(at);
        at += FRAME_HEADER + cs + ds;
    }
    Ok((h, offsets))
}

/// Decodes one frame at `offset`: depth in metres (row-major) and, if asked, the colour bytes.
pub fn read_sens_frame(path: &Path, h: &SensHeader, offset: u64, with_colour: bool) -> Result<(Vec<f32>, Option<Vec<u8>>), FrameError> {
    let err = |why: String| FrameError::new(path, format!("frame at byte {offset}: {why}"));
    let mut f = File::open(path).map_err(|e| FrameError::new(path, format!("cannot read ({})", e.kind())))?;
    f.seek(SeekFrom::Start(offset + 16 * 4 + 2 * 8)).map_err(|e| err(e.to_string()))?;
    let (cs, ds) = (u64_le(&mut f).map_err(|e| err(e.to_string()))?, u64_le(&mut f).map_err(|e| err(e.to_string()))?);
    if ds > h.max_depth_bytes() || cs > 64 << 20 {
        return Err(err(format!("implausible sizes (colour {cs}, depth {ds} bytes)")));
    }
    let colour = if with_colour {
        let mut c = vec![0u8; cs as usize];
        f.read_exact(&mut c).map_err(|e| err(format!("colour cut short ({})", e.kind())))?;
        Some(c)
    } else {
        f.seek(SeekFrom::Current(cs as i64)).map_err(|e| err(e.to_string()))?;
        None
    };
    let mut packed = vec![0u8; ds as usize];
    f.read_exact(&mut packed).map_err(|e| err(format!("depth cut short ({})", e.kind())))?;
    let n = h.depth_size.0 as usize * h.depth_size.1 as usize;
    let raw = decode_sens_depth(&packed, h.depth_compression, n).map_err(err)?;
    let s = 1.0 / h.depth_shift;
    Ok((raw.iter().map(|&d| d as f32 * s).collect(), colour))
}

/// Depth payload to u16 values: raw or zlib; must hold exactly `n` values.
pub fn decode_sens_depth(bytes: &[u8], compression: i32, n: usize) -> Result<Vec<u16>, String> {
    let raw = match compression {
        0 => bytes.to_vec(),
        1 => {
            let mut out = Vec::with_capacity(2 * n);
            flate2::read::ZlibDecoder::new(bytes).take(2 * n as u64 + 1).read_to_end(&mut out).map_err(|e| format!("bad zlib depth ({e})"))?;
            out
        }
        c => return Err(format!("unsupported depth compression {c}")),
    };
    if raw.len() != 2 * n {
        return Err(format!("depth holds {} bytes, expected {} for the header's size", raw.len(), 2 * n));
    }
    Ok(raw.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect())
}

pub struct ScanNet {
    cfg: ScanNetConfig,
    headers: Mutex<HashMap<PathBuf, Arc<SensHeader>>>,
    intrinsics: decode::IntrinsicsCache,
}

impl ScanNet {
    pub fn new(cfg: ScanNetConfig) -> Self {
        Self { cfg, headers: Mutex::new(HashMap::new()), intrinsics: decode::IntrinsicsCache::default() }
    }

    fn header(&self, path: &Path) -> Result<Arc<SensHeader>, FrameError> {
        if let Some(h) = self.headers.lock().expect("lock").get(path) {
            return Ok(h.clone());
        }
        let f = File::open(path).map_err(|e| FrameError::new(path, format!("cannot read ({})", e.kind())))?;
        let h = Arc::new(SensHeader::read(&mut BufReader::new(f), path)?);
        self.headers.lock().expect("lock").insert(path.to_path_buf(), h.clone());
        Ok(h)
    }

    fn read_export(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError> {
        let path = &frame.path;
        let scene = path.parent().and_then(Path::parent).unwrap_or(Path::new("."));
        let k = self.intrinsics.matrix_file(&scene.join("intrinsic/intrinsic_depth.txt"), 4)?;
        let png = decode::depth_png16(&decode::read_file(path)?, path)?;
        let (w, h) = (png.width, png.height);
        let depth = decode::png16_to_metres(&png, 1.0 / self.cfg.depth_shift, &[0]);
        let mut f = Frame::from_depth(&self.cfg.name, &frame.id, w, h, depth, k, self.cfg.near_m as f32, self.cfg.far_m as f32, path)?;
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        let colour = scene.join("color").join(format!("{stem}.jpg"));
        if with_rgb && colour.is_file() {
            // Colour is 1296x968, registered to depth: resized to the depth size.
            f.rgb = Some(resized_rgb(&decode::read_file(&colour)?, w, h, &colour)?);
        }
        Ok(f)
    }
}

fn resized_rgb(bytes: &[u8], w: usize, h: usize, path: &Path) -> Result<Vec<[u8; 3]>, FrameError> {
    let img = image::load_from_memory(bytes).map_err(|e| FrameError::new(path, format!("bad colour image ({e})")))?.into_rgb8();
    let img = if (img.width() as usize, img.height() as usize) == (w, h) {
        img
    } else {
        image::imageops::resize(&img, w as u32, h as u32, image::imageops::FilterType::Triangle)
    };
    Ok(img.pixels().map(|p| p.0).collect())
}

/// Sorts `<scene>/<i>` ids numerically within a scene.
fn numeric_key(id: &str) -> (String, u64) {
    match id.rsplit_once('/') {
        Some((scene, i)) => (scene.to_string(), i.parse().unwrap_or(u64::MAX)),
        None => (String::new(), id.parse().unwrap_or(u64::MAX)),
    }
}

impl Source for ScanNet {
    fn name(&self) -> &str {
        &self.cfg.name
    }

    fn looks_for(&self) -> Option<(PathBuf, String)> {
        Some((self.cfg.path.clone(), "files named *.sens (or frames in them)".into()))
    }

    fn list_counting(&self, seen: &std::sync::atomic::AtomicU64) -> Result<Vec<FrameRef>, SourceError> {
        let root = &self.cfg.path;
        let bad = |e: FrameError| SourceError::Config(e.to_string());
        let sens_files: Vec<PathBuf> = if root.is_file() { vec![root.clone()] } else { super::walk_sorted(root, seen, |n| n.ends_with(".sens"))? };
        let mut frames = Vec::new();
        for sens in &sens_files {
            let (h, offsets) = list_sens(sens).map_err(bad)?;
            self.headers.lock().expect("lock").insert(sens.clone(), Arc::new(h));
            let scene = sens.file_stem().map_or("scene".into(), |s| s.to_string_lossy().to_string());
            let base = if root.is_file() { scene } else { super::relative_id(root, sens.parent().unwrap_or(root)) };
            let base = if base.is_empty() { sens.file_stem().map_or("scene".into(), |s| s.to_string_lossy().to_string()) } else { base };
            frames.extend(offsets.into_iter().enumerate().map(|(i, offset)| FrameRef { id: format!("{base}/{i}"), path: sens.clone(), offset }));
        }
        if root.is_dir() {
            let exported = super::walk_sorted(root, seen, |n| n.ends_with(".png"))?;
            for path in exported {
                let in_depth = path.parent().and_then(|p| p.file_name()).is_some_and(|n| n == "depth");
                let numeric = path.file_stem().and_then(|s| s.to_str()).is_some_and(|s| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()));
                if in_depth && numeric {
                    let scene_dir = path.parent().and_then(Path::parent).unwrap_or(root);
                    let scene = super::relative_id(root, scene_dir);
                    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
                    let id = if scene.is_empty() { stem.to_string() } else { format!("{scene}/{stem}") };
                    frames.push(FrameRef { id, path, offset: 0 });
                }
            }
        }
        frames.sort_by_key(|f| numeric_key(&f.id));
        Ok(frames)
    }

    fn read(&self, frame: &FrameRef, with_rgb: bool) -> Result<Frame, FrameError> {
        if frame.path.extension().is_some_and(|e| e == "sens") {
            let h = self.header(&frame.path)?;
            let (depth, colour) = read_sens_frame(&frame.path, &h, frame.offset, with_rgb)?;
            let (w, hh) = (h.depth_size.0 as usize, h.depth_size.1 as usize);
            let mut f =
                Frame::from_depth(&self.cfg.name, &frame.id, w, hh, depth, h.intrinsic_depth, self.cfg.near_m as f32, self.cfg.far_m as f32, &frame.path)?;
            if let Some(c) = colour {
                if h.color_compression == 2 || h.color_compression == 1 {
                    f.rgb = Some(resized_rgb(&c, w, hh, &frame.path)?);
                }
            }
            Ok(f)
        } else {
            self.read_export(frame, with_rgb)
        }
    }
}
