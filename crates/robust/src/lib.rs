//! Training loops for REAL.
//!
//! [`Trainer`] runs the standard loop (act, step, remember, train, evaluate, checkpoint) for
//! one agent over one environment per lane, or, given an adversary, REAL's alternation of
//! adversary and protagonist phases on a PR-MDP (paper Algorithm 1), with optional episodic
//! delayed feedback ([`DelayedFeedback`]). [`train_attacker`] and [`test_protagonist`] are the
//! attack test of paper Fig. 1, and [`final_tests`] everything a run tests after training.
//! Loops emit [`Event`]s; the caller (the `real` binary) turns them into files, so this crate
//! does no IO.

mod attack;
mod config;
mod delay;
mod error;
mod final_test;
mod rollout;
mod timeline;
mod trainer;

pub use attack::{
    Adversary, AttackSchedule, Attacker, AttackerEval, AttackerTraining, TestOutcome,
    test_protagonist, train_attacker,
};
pub use config::{DelayConfig, RobustConfig, TrainConfig};
pub use delay::{DelayRecord, DelayedFeedback, Trajectory};
pub use error::RobustError;
pub use final_test::{
    Adversaries, ExactAttack, FinalTestSetup, FinalTests, LaneTimelines, RunEnv, TrainedAttacker,
    attack_outcomes, final_tests, train_fresh_attacker,
};
pub use rollout::{
    EpisodeLog, LearningRule, Opponent, Side, StepOptions, TrainingEpisode, agent_seeds,
    play_episodes,
};
pub use timeline::{
    LabelledSummary, Stimulation, TimelineReport, TimelineSpec, TimelineStep, TimelineSummary,
    dbs_timelines,
};
pub use trainer::{
    AdversarySetup, AdversaryState, EvalRecord, Event, LaneReport, Phase, Trainer, TrainerState,
};
