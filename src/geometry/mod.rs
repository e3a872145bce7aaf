//! Geometry in plain, typed functions: the pinhole camera ([`camera`]), the voxeliser
//! ([`voxel`]) and the surface normals of a voxelised cloud ([`normals`]).

pub mod camera;
pub mod normals;
pub mod voxel;
