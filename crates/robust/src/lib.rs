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
    AttackSchedule, Attacker, AttackerEval, AttackerTraining, TestOutcome, test_protagonist,
    train_attacker,
};
pub use config::{DelayConfig, RobustConfig, TrainConfig};
pub use delay::{DelayRecord, DelayedFeedback, Trajectory};
pub use error::RobustError;
pub use final_test::{
    ExactAttack, FinalTestSetup, FinalTests, LaneTimelines, RunEnv, TrainedAttacker,
    attack_outcomes, final_tests, train_fresh_attacker,
};
pub use rollout::{LearningRule, Opponent, Side, StepOptions, agent_seeds, play_episodes};
pub use timeline::{
    LabelledSummary, Stimulation, TimelineReport, TimelineSpec, TimelineStep, TimelineSummary,
    dbs_timelines,
};
pub use trainer::{
    AdversarySetup, AdversaryState, EvalRecord, Event, LaneReport, Phase, Trainer, TrainerState,
};

#[cfg(test)]
mod tests {
    use rand::Rng;

    /// `real-results` seeds its bootstrap with a constant, not with an agent stream (it builds
    /// without Burn); the constant must be the start of the stream the bootstrap drew from
    /// before, so intervals in committed tables stay reproducible.
    #[test]
    fn the_bootstrap_generator_is_the_stats_bootstrap_stream() {
        let mut old = real_agent::rng::stream(0, "stats/bootstrap");
        let mut new = real_results::stats::bootstrap_rng();
        for _ in 0..4 {
            assert_eq!(old.next_u64(), new.next_u64());
        }
    }
}
