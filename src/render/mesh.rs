//! Triangle meshes from OBJ (tobj) and PLY (ply-rs-bw) files, normalised to rest on y = 0,
//! centred in x and z.

use std::path::Path;

use parry3d::math::Vector;
use parry3d::shape::SharedShape;

/// A mesh file that cannot be used (one line: `reason: path`).
pub type MeshError = crate::util::PathError;

#[derive(Clone, Debug)]
pub struct Mesh {
    pub vertices: Vec<Vector>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    pub fn load(path: &Path) -> Result<Self, MeshError> {
        let err = |reason: String| MeshError { reason: crate::util::one_line(&reason), path: path.to_path_buf() };
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        let (vertices, triangles) = match ext.as_str() {
            "obj" => load_obj(path).map_err(err)?,
            "ply" => load_ply(path).map_err(err)?,
            _ => return Err(err("unknown mesh format (want .obj or .ply)".into())),
        };
        Self::new(vertices, triangles).map_err(err)
    }

    /// Checks indices and re-centres the mesh on the floor.
    pub(crate) fn new(mut vertices: Vec<Vector>, triangles: Vec<[u32; 3]>) -> Result<Self, String> {
        if vertices.is_empty() || triangles.is_empty() {
            return Err("mesh has no triangles".into());
        }
        if let Some(t) = triangles.iter().find(|t| t.iter().any(|&i| i as usize >= vertices.len())) {
            return Err(format!("triangle {t:?} indexes past {} vertices", vertices.len()));
        }
        if vertices.iter().any(|v| !v.is_finite()) {
            return Err("mesh has non-finite vertices".into());
        }
        let lo = vertices.iter().copied().fold(Vector::splat(f32::INFINITY), Vector::min);
        let hi = vertices.iter().copied().fold(Vector::splat(f32::NEG_INFINITY), Vector::max);
        let shift = Vector::new(-(lo.x + hi.x) / 2.0, -lo.y, -(lo.z + hi.z) / 2.0);
        for v in &mut vertices {
            *v += shift;
        }
        Ok(Self { vertices, triangles })
    }

    /// A parry trimesh of this mesh scaled by `s`.
    pub fn scaled_shape(&self, s: f32) -> SharedShape {
        let v = self.vertices.iter().map(|&p| p * s).collect();
        SharedShape::trimesh(v, self.triangles.clone()).expect("validated mesh")
    }
}

fn load_obj(path: &Path) -> Result<(Vec<Vector>, Vec<[u32; 3]>), String> {
    let opts = tobj::LoadOptions { triangulate: true, single_index: false, ..Default::default() };
    let (models, _) = tobj::load_obj(path, &opts).map_err(|e| format!("bad OBJ ({e})"))?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for m in models {
        let base = vertices.len() as u32;
        let p = &m.mesh.positions;
        vertices.extend(p.chunks_exact(3).map(|c| Vector::new(c[0], c[1], c[2])));
        triangles.extend(m.mesh.indices.chunks_exact(3).map(|t| [base + t[0], base + t[1], base + t[2]]));
    }
    Ok((vertices, triangles))
}

fn load_ply(path: &Path) -> Result<(Vec<Vector>, Vec<[u32; 3]>), String> {
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Property};
    let f = std::fs::File::open(path).map_err(|e| format!("cannot read ({})", e.kind()))?;
    let mut reader = std::io::BufReader::new(f);
    let ply = Parser::<DefaultElement>::new().read_ply(&mut reader).map_err(|e| format!("bad PLY ({e})"))?;
    let num = |p: Option<&Property>| -> Option<f32> {
        match p? {
            Property::Float(x) => Some(*x),
            Property::Double(x) => Some(*x as f32),
            Property::Int(x) => Some(*x as f32),
            Property::UInt(x) => Some(*x as f32),
            Property::Short(x) => Some(*x as f32),
            Property::UShort(x) => Some(*x as f32),
            Property::Char(x) => Some(*x as f32),
            Property::UChar(x) => Some(*x as f32),
            _ => None,
        }
    };
    let verts = ply.payload.get("vertex").ok_or("PLY has no vertex element")?;
    let mut vertices = Vec::with_capacity(verts.len());
    for v in verts {
        match (num(v.get("x")), num(v.get("y")), num(v.get("z"))) {
            (Some(x), Some(y), Some(z)) => vertices.push(Vector::new(x, y, z)),
            _ => return Err("PLY vertex without numeric x, y, z".into()),
        }
    }
    let faces = ply.payload.get("face").ok_or("PLY has no face element")?;
    let mut triangles = Vec::new();
    for f in faces {
        let idx: Vec<u32> = match f.get("vertex_indices").or_else(|| f.get("vertex_index")) {
            Some(Property::ListInt(v)) => v.iter().map(|&i| i as u32).collect(),
            Some(Property::ListUInt(v)) => v.clone(),
            Some(Property::ListUChar(v)) => v.iter().map(|&i| i as u32).collect(),
            Some(Property::ListShort(v)) => v.iter().map(|&i| i as u32).collect(),
            Some(Property::ListUShort(v)) => v.iter().map(|&i| i as u32).collect(),
            _ => return Err("PLY face without vertex_indices".into()),
        };
        for k in 1..idx.len().saturating_sub(1) {
            triangles.push([idx[0], idx[k], idx[k + 1]]);
        }
    }
    Ok((vertices, triangles))
}
