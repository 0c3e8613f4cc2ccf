//! Exact values of N-Chain's PR-MDP, by finite-horizon dynamic programming.
//!
//! N-Chain is deterministic and tabular, so the expected return of any pair of policies under
//! the PR-MDP coin (the adversary acts with probability p) is one backward pass over the
//! horizon: with `Q_t(s, a) = r(s, a) + V_{t+1}(next(s, a))`,
//! `V_t(s) = (1 - p) * P_t(s, Q_t(s, .)) + p * A_t(s, Q_t(s, .))`, where `P` is the
//! protagonist's choice and `A` the adversary's: a fixed policy's action, or the best one for
//! the player (max for the protagonist, min for the adversary). The two choices separate
//! because the coin decides who acts before either acts. This gives, with no sampling noise:
//! - [`mixed_return`]: a protagonist policy against an adversary policy (both stationary, as
//!   a Q-network read off at every state is);
//! - [`best_response_return`]: a protagonist policy against its exact worst case (the
//!   adversary may choose per time step: the best response in a finite horizon);
//! - [`robust_optimum_return`]: the max-min value, what the best protagonist can guarantee
//!   against the worst adversary.
//!
//! These are the yardsticks of the attack test: how close a trained attacker comes to the
//! worst case, and how far a protagonist is from the robust optimum.

use crate::nchain::{START_STATE, transition};
use crate::{EnvError, NChainConfig};

/// A stationary deterministic policy on a chain: the action (0 left, 1 right) in each state.
pub type ChainPolicy = [usize];

/// How a player picks its action at one state and step, given `Q_t(s, .)`.
enum Choice<'a> {
    Policy(&'a ChainPolicy),
    Best,
    Worst,
}

impl Choice<'_> {
    fn value(&self, state: usize, q: [f64; 2]) -> f64 {
        match self {
            Choice::Policy(policy) => q[policy[state]],
            Choice::Best => q[0].max(q[1]),
            Choice::Worst => q[0].min(q[1]),
        }
    }
}

/// The expected return from the start state of `config`'s chain when the protagonist picks by
/// `protagonist` and, with probability `p` at each step, the adversary by `adversary`.
fn backward(config: &NChainConfig, p: f64, protagonist: Choice, adversary: Choice) -> f64 {
    let n = config.n;
    let mut next_values = vec![0.0; n];
    let mut values = vec![0.0; n];
    for _ in 0..config.horizon() {
        for (state, value) in values.iter_mut().enumerate() {
            let q = [0, 1].map(|action| {
                let (reward, next) = transition(n, state, action);
                reward + next_values[next]
            });
            *value = (1.0 - p) * protagonist.value(state, q) + p * adversary.value(state, q);
        }
        std::mem::swap(&mut values, &mut next_values);
    }
    next_values[START_STATE]
}

/// Checks the chain, `p` and each policy's length and actions.
fn check(config: &NChainConfig, p: f64, policies: &[&ChainPolicy]) -> Result<(), EnvError> {
    config.validate()?;
    if !(0.0..=1.0).contains(&p) {
        return Err(EnvError::InvalidConfig {
            key: "p".into(),
            message: format!("must be in [0, 1], got {p}"),
        });
    }
    for policy in policies {
        if policy.len() != config.n || policy.iter().any(|&a| a > 1) {
            return Err(EnvError::InvalidConfig {
                key: "policy".into(),
                message: format!(
                    "needs an action 0 or 1 for each of the {} states, got {policy:?}",
                    config.n
                ),
            });
        }
    }
    Ok(())
}

/// The exact expected return of `protagonist` when `adversary` takes over each step with
/// probability `p` (`p = 0`: the protagonist alone).
pub fn mixed_return(
    config: &NChainConfig,
    p: f64,
    protagonist: &ChainPolicy,
    adversary: &ChainPolicy,
) -> Result<f64, EnvError> {
    check(config, p, &[protagonist, adversary])?;
    Ok(backward(
        config,
        p,
        Choice::Policy(protagonist),
        Choice::Policy(adversary),
    ))
}

/// The exact expected return of `protagonist` against the adversary that minimises it (its
/// best response, which may depend on the time step).
pub fn best_response_return(
    config: &NChainConfig,
    p: f64,
    protagonist: &ChainPolicy,
) -> Result<f64, EnvError> {
    check(config, p, &[protagonist])?;
    Ok(backward(
        config,
        p,
        Choice::Policy(protagonist),
        Choice::Worst,
    ))
}

/// The max-min value of the PR-MDP with probability `p`: the return the best protagonist can
/// guarantee against a worst-case adversary.
pub fn robust_optimum_return(config: &NChainConfig, p: f64) -> Result<f64, EnvError> {
    check(config, p, &[])?;
    Ok(backward(config, p, Choice::Best, Choice::Worst))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain(n: usize) -> NChainConfig {
        NChainConfig { n, horizon: None }
    }

    /// Every value checked here was also computed independently, in exact rational
    /// arithmetic, by enumerating all 2^H coin sequences of the horizon H = N + 8 (for the
    /// fixed policies) and all stationary policy pairs (for the max-min value).
    #[test]
    fn small_chains_match_values_computed_by_hand() {
        for n in [4, 5] {
            let config = chain(n);
            let right = vec![1; n];
            let left = vec![0; n];
            // p = 0: going right earns 10 (N - 2 moves, then 10 rewarded steps); going left
            // earns 0.001 on each of the N + 7 steps after the first.
            assert_eq!(mixed_return(&config, 0.0, &right, &left).unwrap(), 10.0);
            let lure = mixed_return(&config, 0.0, &left, &right).unwrap();
            assert!((lure - (n + 7) as f64 * 0.001).abs() < 1e-12, "{lure}");
            assert_eq!(best_response_return(&config, 0.0, &right).unwrap(), 10.0);
            assert_eq!(robust_optimum_return(&config, 0.0).unwrap(), 10.0);
        }
        // p = 0.5, always right against always left: a lazy random walk that pays 1 for a
        // right move at the right end and 0.001 for a left move at the left end.
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        let (c4, c5) = (chain(4), chain(5));
        let (r4, l4, r5, l5) = (vec![1; 4], vec![0; 4], vec![1; 5], vec![0; 5]);
        assert!(close(
            mixed_return(&c4, 0.5, &r4, &l4).unwrap(),
            57_883.0 / 51_200.0
        ));
        assert!(close(
            mixed_return(&c5, 0.5, &r5, &l5).unwrap(),
            6_038_607.0 / 8_192_000.0
        ));
        // The best response to always-right pushes right at some (step, state) and does a
        // little more damage than always pushing left.
        let br4 = best_response_return(&c4, 0.5, &r4).unwrap();
        let br5 = best_response_return(&c5, 0.5, &r5).unwrap();
        assert!(close(br4, 1.130_140_625), "{br4}");
        assert!(close(br5, 0.736_682_617_187_5), "{br5}");
        // The robust optimum beats always-right's worst case: it equals the value of the
        // always-right / always-left pair here, reached by a protagonist that answers time.
        let opt4 = robust_optimum_return(&c4, 0.5).unwrap();
        let opt5 = robust_optimum_return(&c5, 0.5).unwrap();
        assert!(close(opt4, 57_883.0 / 51_200.0), "{opt4}");
        assert!(close(opt5, 6_038_607.0 / 8_192_000.0), "{opt5}");
    }

    #[test]
    fn the_oracle_orders_its_values() {
        // For any protagonist: robust optimum >= its worst case <= any adversary's result.
        let config = chain(25);
        let right = vec![1; 25];
        let mixed = (0..25).map(|s| s % 2).collect::<Vec<_>>();
        for p in [0.01, 0.1, 0.3] {
            let opt = robust_optimum_return(&config, p).unwrap();
            for protagonist in [&right, &mixed] {
                let worst = best_response_return(&config, p, protagonist).unwrap();
                assert!(worst <= opt + 1e-12, "p = {p}");
                for adversary in [&right, &mixed, &vec![0; 25]] {
                    let v = mixed_return(&config, p, protagonist, adversary).unwrap();
                    assert!(worst <= v + 1e-12, "p = {p}");
                }
            }
        }
    }

    #[test]
    fn bad_policies_and_probabilities_are_errors_naming_them() {
        let config = chain(4);
        let err = mixed_return(&config, 0.5, &[1, 1, 1], &[0; 4]).unwrap_err();
        assert!(err.to_string().contains("`policy`"), "{err}");
        let err = mixed_return(&config, 0.5, &[1, 2, 1, 1], &[0; 4]).unwrap_err();
        assert!(err.to_string().contains("`policy`"), "{err}");
        let err = robust_optimum_return(&config, 1.5).unwrap_err();
        assert!(err.to_string().contains("`p`"), "{err}");
    }
}
