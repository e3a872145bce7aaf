//! The decoded image every codec returns.

/// A decoded single-channel image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane<T> {
    pub width: usize,
    pub height: usize,
    pub data: Vec<T>,
}

/// Largest image side a depth decoder accepts (16K).
pub(crate) const MAX_SIDE: usize = 16384;
