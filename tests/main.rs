//! The integration tests of the `real` binary, in one test executable: each module is one
//! area (training, sweeps, sweeps on SLURM, DBS, the BGM command, the strategies, REAL), and
//! `common` is the harness they share.

mod common;

mod bgm;
mod classic;
mod configs;
mod dbs;
mod robust;
mod slurm;
mod strategies;
mod sweep;
mod train;
