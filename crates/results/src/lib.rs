//! What results look like on disk, and the statistics that summarise them.
//!
//! [`layout`] names every file and folder of a run and of a sweep, and the columns of a
//! sweep's `table.csv`; [`stats`] is the statistics over seeds (mean, standard error,
//! t interval, IQM) and over time lines; [`proportions`], [`means`] and [`multiplicity`] are the
//! tests and intervals the verdicts use. The `real` binary writes with them and
//! `xtask` reads with them, so a file name or a column cannot change on one side only.
//!
//! **Architecture invariant:** this crate knows nothing of Burn, agents or environments, so
//! xtask builds without Burn.

pub mod dist;
pub mod layout;
pub mod means;
pub mod multiplicity;
pub mod proportions;
pub mod stable;
pub mod stats;
