//! The passes of a frame, one file each, in the order `render/frame.rs` runs them.

pub mod aerial;
pub mod antialias;
pub mod clouds;
pub mod estimate;
pub mod horizon;
pub mod light;
pub mod sky;
pub mod terrain;
