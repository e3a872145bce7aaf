//! What users run on the trained networks: reading their depth maps ([`depth_map`]),
//! recovering focal and shift ([`infer`], with the plane solver [`planes`]), the paper's
//! evaluations ([`eval`]), augmentation-range studies ([`study`]) and the demo ([`demo`]).

#[cfg(feature = "train")]
pub mod demo;
pub mod depth_map;
#[cfg(feature = "train")]
pub mod eval;
#[cfg(feature = "train")]
pub mod infer;
pub mod planes;
#[cfg(feature = "train")]
pub mod study;
