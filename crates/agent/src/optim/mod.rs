//! Optimizers of our own, as Burn optimizers.

mod adam_sgld;
mod normals;

pub use adam_sgld::{AdamSgld, AdamSgldConfig, AdamSgldState, NoiseStreams};
