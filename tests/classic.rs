//! Gymnasium's classic control environments end to end (their step parity with Gymnasium:
//! `tests/python/test_classic_parity.py`): each lane of a batch equals its seed alone, a
//! killed run resumes to the same evaluations, and DQN with CleanRL's settings learns
//! CartPole.

use crate::common::{alone_evals, batched_evals, final_return, train, uninterrupted_and_resumed};

/// The environments whose greedy evaluations differ between seeds after a short run.
/// MountainCar's do not (every greedy episode of a short run times out at -200), so a test
/// of it here could not fail; it runs through the same `EnvLanes` code as these two.
const ENVS: [&str; 2] = ["cartpole", "acrobot"];

/// Short runs that learn from step 1000 and evaluate often, so that the seeds' curves
/// differ and training shapes them.
const SHORT: [&str; 12] = [
    "--set",
    "train.env_steps=30000",
    "--set",
    "train.eval_every=3000",
    "--set",
    "train.eval_episodes=2",
    "--set",
    "train.checkpoint_every=3000",
    "--set",
    "agent.learning_starts=1000",
    "--set",
    "agent.dqn.epsilon_decay_steps=10000",
];

#[test]
fn a_seed_in_a_batch_equals_the_seed_alone_and_resumes_to_the_same_evals() {
    let tmp = tempfile::tempdir().unwrap();
    for env in ENVS {
        let config = format!("classic/dqn-{env}.toml");
        let dir = tmp.path().join(env);
        let batched = batched_evals(
            &config,
            &format!("{env}-dqn"),
            &dir.join("group"),
            &SHORT,
            1..=3,
        );
        let alone = alone_evals(&config, &dir.join("alone"), &SHORT, 2);
        assert_eq!(alone, batched[1], "{env}: seed 2");
        assert!(
            batched[0] != batched[1] || batched[1] != batched[2],
            "{env}: seeds should differ"
        );
        let (full, resumed) = uninterrupted_and_resumed(&config, &dir.join("resume"), &SHORT);
        assert_eq!(full, resumed, "{env}: resumed");
    }
}

/// CleanRL's DQN settings on a fifth of its budget (epsilon decaying over half of it):
/// seed 1's greedy policy balances the pole for at least 300 of 500 steps on average over
/// its last five evaluations; a policy that learned nothing falls in about 10.
#[test]
fn dqn_learns_cartpole() {
    let tmp = tempfile::tempdir().unwrap();
    let args = [
        "--set",
        "train.env_steps=100000",
        "--set",
        "agent.dqn.epsilon_decay_steps=50000",
    ];
    train("classic/dqn-cartpole.toml", tmp.path(), &args);
    let score = final_return(tmp.path());
    assert!(score >= 300.0, "{score}");
}
