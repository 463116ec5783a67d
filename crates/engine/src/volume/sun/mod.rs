//! Sunlight through the clouds: the optical depth toward the sun by a march per sample
//! ([`march`](crate::volume::sun::march)) or looked up on a precomputed grid ([`depth_grid`](crate::volume::sun::depth_grid)) whose nodes hold τ in 16-bit
//! codes ([`depth_code`](crate::volume::sun::depth_code)).

pub mod depth_code;
pub mod depth_grid;
pub mod march;

pub use depth_code::DepthCode;
pub use depth_grid::SunDepthGrid;
pub use march::{FineMarch, OpticalDepth, march_equal_steps, march_fine, sun_segment};
