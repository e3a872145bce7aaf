//! Geometry in plain, typed functions: the pinhole camera ([`camera`]) and the voxeliser
//! ([`voxel`]).

pub mod camera;
pub mod voxel;
