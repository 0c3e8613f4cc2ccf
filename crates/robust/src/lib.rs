//! Training loops for REAL.
//!
//! [`Trainer`] runs the standard loop (act, step, remember, train, evaluate, checkpoint) for
//! one agent over one environment per lane. Loops emit [`Event`]s; the caller (the `real`
//! binary) turns them into files, so this crate does no IO.

mod config;
mod error;
pub mod stats;
mod trainer;

pub use config::TrainConfig;
pub use error::RobustError;
pub use trainer::{EvalRecord, Event, Trainer, TrainerState};
