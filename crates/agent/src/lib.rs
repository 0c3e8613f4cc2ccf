//! Agents for REAL: Burn Q-networks, replay, the Adam SGLD optimizer and the exploration
//! strategies, behind one [`Agent`] trait.
//!
//! Architecture invariant: this crate knows nothing of adversaries, PR-MDPs or delays; it
//! sees transitions and trains on them. It does no file IO: checkpoints leave it as
//! serialisable [`AgentSnapshot`]s.

pub mod backend;
pub mod config;
mod error;
mod fused;
mod gemm;
pub mod learner;
pub mod optim;
pub mod qnet;
pub mod replay;
pub mod rng;
pub mod strategy;
pub mod td;
mod widest;

pub use backend::{BackendKind, flush_denormals};
pub use config::{AgentConfig, Algo};
pub use error::AgentError;
pub use learner::{AgentSnapshot, Counters};
pub use replay::Transition;
pub use strategy::{Agent, build_agent};
pub use td::Bootstrap;
