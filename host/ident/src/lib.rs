//! Host-side model work for the sledge (f64, never on the MCU): the
//! parameter file, the sampled linear loop, controller design by pole
//! placement (Sec. 6.2), and the fits of the identification experiments
//! (Sec. 4).
#![forbid(unsafe_code)]

pub mod design;
pub mod fit;
pub mod identify;
pub mod linear;
pub mod params;
pub mod stop;

pub use params::{Estimate, ParamFile, Plant};
