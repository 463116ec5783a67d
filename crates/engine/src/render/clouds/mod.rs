//! The cloud layer and how it is filled: the layer itself and its compositing ([`layer`]), the
//! per-pixel march ([`march`]), adaptive sampling of a still frame ([`adaptive`]) and temporal
//! reuse between previews ([`temporal`]).

pub mod adaptive;
pub mod layer;
pub mod march;
pub mod temporal;
