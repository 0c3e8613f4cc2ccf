//! Closed-loop deep brain stimulation (paper section 3.2) on the basal-ganglia model of
//! [`crate::bgm`]: the controller picks the frequency of the DBS pulse train on the STN once
//! per control step and sees only the beta-band power of GPi spiking.
//!
//! One episode: a fresh network (initial state and SMC pulses drawn from the episode's seed),
//! a warm-up without stimulation that the agent does not see, then
//! [`DbsConfig::steps_per_episode`] control steps, the last reported as truncation.
//!
//! **P_beta of a step.** The beta power is estimated on a trailing window
//! ([`DbsConfig::beta_window_ms`], 500 ms), longer than a step (100 ms) because a 100 ms
//! window resolves the 13-35 Hz band into two FFT bins. The step's value P̄_t is that trailing
//! estimate evaluated at [`DbsConfig::beta_evaluations_per_step`] evenly spaced ends inside
//! the step (the last at the step's end) and averaged: the paper's "average P_beta over the
//! sampling period". Consecutive windows 20 ms apart share 96 % of their bins, so five points
//! sample this smooth curve well, and averaging them halves the estimate's step-to-step
//! noise compared with the end point alone at a cost of about 1 % of the simulation.
//! Normalised P_beta is P̄_t divided by the untreated-PD reference of [`BetaCalibration`].
//!
//! **Observation** is the last [`DbsConfig::history_len`] normalised P̄ values, oldest
//! first, optionally quantised. **Reward** is `-P̄_t/reference - C i_t` for stimulation at
//! `15 i_t` Hz. EI is never part of either; [`DbsEnv::info`] records it for evaluation.

mod cache;
mod calibration;
mod config;
mod env;
mod reading;
mod vec_env;
mod warmup;

pub use cache::{BetaReferenceCache, WarmupCache};
pub use calibration::BetaCalibration;
pub use config::{DbsConfig, FREQUENCY_STEP_HZ, N_FREQUENCIES, action_frequency_hz};
pub use env::DbsEnv;
pub use reading::{BetaNormalisation, BetaSource};
pub use vec_env::{DbsStepInfo, DbsVecEnv};

#[cfg(test)]
mod tests {
    use super::vec_env::observed_value;
    use super::warmup::{episode_seed, simulator_fingerprint, warmed_up_network, warmup_key};
    use super::*;
    use crate::bgm::{
        BatchedNetwork, BetaPowerEstimator, Condition, DT_MS, DbsTrain, ExpKind, InitialState,
        LaneSetup, Nucleus, SmcPulses, TimeWindow, error_index,
    };
    use crate::bgm::{DBS_PULSE_SAMPLES, MAX_DBS_HZ};
    use crate::{Env, EnvError, LaneStep, VecEnv};

    /// The default model with `steps` steps per episode.
    fn config(steps: usize) -> DbsConfig {
        DbsConfig {
            steps_per_episode: steps,
            ..DbsConfig::default()
        }
    }

    /// Runs `frequencies_hz` from a reset with `seed`; returns each step's reward and info and
    /// the observation after it.
    fn run(
        env: &mut DbsEnv,
        seed: u64,
        frequencies_hz: &[f64],
    ) -> Vec<(f64, DbsStepInfo, Vec<f32>)> {
        env.reset(Some(seed)).unwrap();
        frequencies_hz
            .iter()
            .map(|&hz| {
                let step = env.step_hz(hz).unwrap();
                let (reward, observation) = (step.reward, step.observation.to_vec());
                (reward, *env.info(), observation)
            })
            .collect()
    }

    fn mean_beta(steps: &[(f64, DbsStepInfo, Vec<f32>)]) -> f64 {
        steps
            .iter()
            .map(|(_, info, _)| info.beta_normalised)
            .sum::<f64>()
            / steps.len() as f64
    }

    #[test]
    fn pulse_train_stays_continuous_when_the_frequency_changes() {
        let actions = [8, 0, 11, 3, 3, 5, 1, 10, 0, 0, 7, 2];
        let mut env = DbsVecEnv::new(&config(actions.len()), 1.0, 1).unwrap();
        env.reset(&[(0, Some(11))]).unwrap();
        let first_sample = env.measured.network.sample(0) + 1;
        // Per sample: the DBS current the network got and the frequency in force.
        let mut currents = Vec::new();
        let mut in_force_hz = Vec::new();
        for &action in &actions {
            let hz = action_frequency_hz(action);
            let mut steps = [LaneStep::default()];
            env.step_hz_observed(&[Some(hz)], &mut steps, |_, current| {
                currents.push(current);
                in_force_hz.push(hz);
            })
            .unwrap();
        }
        let onsets: Vec<usize> = (0..currents.len())
            .filter(|&k| currents[k] > 0.0 && (k == 0 || currents[k - 1] == 0.0))
            .collect();
        assert_eq!(onsets[0], 0, "stimulation starts with the first step");
        assert_eq!(first_sample, env.timing.warmup_samples + 1);
        for pair in onsets.windows(2) {
            let scheduled_hz = in_force_hz[pair[0]];
            let period = (1000.0 / scheduled_hz / DT_MS).round() as usize;
            assert_eq!(
                pair[1] - pair[0],
                period,
                "pulse at {} ({scheduled_hz} Hz)",
                pair[0]
            );
        }
        // Every step boundary crossed a pulse interval rather than restarting the train.
        let step_samples = env.timing.step_samples as usize;
        let restarts = (1..actions.len())
            .filter(|&step| onsets.contains(&(step * step_samples)))
            .count();
        assert!(
            restarts <= 1,
            "{restarts} pulses fall exactly on step boundaries"
        );
        let on_samples = currents.iter().filter(|&&c| c > 0.0).count();
        assert_eq!(on_samples, onsets.len() * DBS_PULSE_SAMPLES as usize);
    }

    #[test]
    fn calibration_makes_untreated_pd_read_about_one_on_fresh_seeds() {
        let config = config(20);
        let calibration = BetaCalibration {
            n_seeds: 8,
            n_steps: 20,
        };
        let reference = calibration.run(&config).unwrap();
        let mut env = DbsEnv::new(&config, reference).unwrap();
        let per_episode: Vec<f64> = (100..106)
            .map(|seed| mean_beta(&run(&mut env, seed, &[0.0; 20])))
            .collect();
        let mean = per_episode.iter().sum::<f64>() / per_episode.len() as f64;
        assert!((0.75..1.25).contains(&mean), "{per_episode:?}");
    }

    #[test]
    fn stimulation_at_130_hz_removes_most_beta_power() {
        let mut env = DbsEnv::new(&config(30), 1.0).unwrap();
        for seed in [3, 4] {
            let untreated = mean_beta(&run(&mut env, seed, &[0.0; 30])[10..]);
            let treated = mean_beta(&run(&mut env, seed, &[130.0; 30])[10..]);
            assert!(
                treated < 0.3 * untreated,
                "seed {seed}: {treated} vs {untreated}"
            );
        }
    }

    /// Per source: the raw mean step P_beta of steps 5-20 (after the 1 s warm-up), healthy, untreated PD and
    /// PD under 45 and 130 Hz, for seeds 3 and 4 (the ordering the paper's Fig. 3 rests on).
    #[test]
    fn each_beta_source_orders_healthy_dbs_and_untreated_pd() {
        for source in [BetaSource::Spikes, BetaSource::Potential] {
            let mean_raw = |condition: Condition, hz: f64, seed: u64| {
                let config = DbsConfig {
                    condition,
                    beta_source: source,
                    ..config(20)
                };
                let mut env = DbsEnv::new(&config, 1.0).unwrap();
                mean_beta(&run(&mut env, seed, &[hz; 20])[5..])
            };
            for seed in [3, 4] {
                let healthy = mean_raw(Condition::Healthy, 0.0, seed);
                let pd = mean_raw(Condition::Parkinsonian, 0.0, seed);
                let pd_45 = mean_raw(Condition::Parkinsonian, 45.0, seed);
                let pd_130 = mean_raw(Condition::Parkinsonian, 130.0, seed);
                eprintln!(
                    "{source:?} seed {seed}: healthy {healthy:.4e}, PD {pd:.4e}, \
                     45 Hz {pd_45:.4e}, 130 Hz {pd_130:.4e}"
                );
                assert!(healthy < pd, "{source:?} seed {seed}");
                assert!(pd_130 < pd, "{source:?} seed {seed}");
            }
        }
    }

    /// The episode recomputed from the simulator and the metrics functions alone, on the full
    /// spike record: each step's (reward, observation, EI).
    fn expected_episode(
        config: &DbsConfig,
        beta_reference: f64,
        seed: u64,
        actions: &[usize],
    ) -> Vec<(f64, Vec<f32>, Option<f64>)> {
        let total_ms = config.warmup_ms + config.step_ms * actions.len() as f64;
        let smc = SmcPulses::from_seed(seed, total_ms);
        let lane = LaneSetup {
            condition: Condition::Parkinsonian,
            initial: InitialState::from_seed(seed, config.n_neurons),
            smc: smc.clone(),
        };
        let mut network = BatchedNetwork::new(&[lane], ExpKind::Fast).unwrap();
        let mut train = DbsTrain::new(0.0).unwrap();
        let mut estimator = BetaPowerEstimator::new(config.beta_window_ms).unwrap();
        let advance = |network: &mut BatchedNetwork, train: &mut DbsTrain, ms: f64| {
            for _ in 0..(ms / DT_MS).round() as u64 {
                let current = train.current_at(network.sample(0) + 1);
                network.step(&[current]).unwrap();
            }
        };
        // The trailing 500 ms estimate ending 0, 20, 40, 60 and 80 ms before the step's end.
        let step_beta = |network: &BatchedNetwork, estimator: &mut BetaPowerEstimator| {
            let gpi: Vec<Vec<u64>> = (0..config.n_neurons)
                .map(|j| network.spike_samples(0, Nucleus::Gpi, j).to_vec())
                .collect();
            let end_ms = network.time_ms(0);
            let sum: f64 = [0.0, 20.0, 40.0, 60.0, 80.0]
                .iter()
                .map(|back_ms| {
                    estimator
                        .beta_power(&gpi, end_ms - back_ms - 500.0)
                        .unwrap()
                })
                .sum();
            sum / 5.0 / beta_reference
        };
        advance(&mut network, &mut train, config.warmup_ms);
        let mut history = vec![step_beta(&network, &mut estimator) as f32; config.history_len];
        actions
            .iter()
            .map(|&action| {
                let hz = 15.0 * (action + 1) as f64;
                train.set_frequency(hz).unwrap();
                advance(&mut network, &mut train, config.step_ms);
                let beta = step_beta(&network, &mut estimator);
                history.remove(0);
                history.push(beta as f32);
                let th: Vec<Vec<u64>> = (0..config.n_neurons)
                    .map(|j| network.spike_samples(0, Nucleus::Thalamus, j).to_vec())
                    .collect();
                let end_ms = network.time_ms(0);
                // The sliding 1000 ms, after the 200 ms transient.
                let window = TimeWindow {
                    start_ms: (end_ms - 1000.0).max(200.0),
                    end_ms,
                };
                let ei = error_index(&th, smc.onsets_ms(), window);
                let reward = -beta - config.stimulation_cost * (action + 1) as f64;
                (reward, history.clone(), ei)
            })
            .collect()
    }

    #[test]
    fn reward_and_observation_follow_the_definition_on_a_short_episode() {
        let config = DbsConfig {
            history_len: 3,
            stimulation_cost: 0.1,
            ..config(14)
        };
        let beta_reference = 2.5e-3;
        let actions = [8, 2, 11, 0, 5, 5, 9, 1, 0, 11, 4, 8, 8, 3];
        let mut env = DbsEnv::new(&config, beta_reference).unwrap();
        env.reset(Some(5)).unwrap();
        let seed = env.episode_seed();
        let expected = expected_episode(&config, beta_reference, seed, &actions);
        for (step_index, (&action, (reward, observation, ei))) in
            actions.iter().zip(&expected).enumerate()
        {
            let step = env.step(action).unwrap();
            assert_eq!(step.reward, *reward, "step {step_index}");
            assert_eq!(
                step.observation,
                observation.as_slice(),
                "step {step_index}"
            );
            assert_eq!(step.truncated, step_index + 1 == actions.len());
            assert!(!step.terminated);
            let info = env.info();
            assert_eq!(info.error_index, *ei, "step {step_index}");
            assert_eq!(info.frequency_hz, action_frequency_hz(action));
            let beta_power = info.beta_normalised * beta_reference;
            assert!((beta_power - info.beta_power).abs() <= 1e-15 * info.beta_power);
        }
        // By hand, from the last two steps: C i costs 0.1 * 9 and 0.1 * 4.
        let last = &expected[expected.len() - 1];
        assert!((last.0 + 0.1 * 4.0 + last.1[2] as f64).abs() < 1e-6);
        assert!(expected.iter().all(|(_, _, ei)| ei.is_some()));
    }

    #[test]
    fn quantised_observations_take_the_nearest_level() {
        let config = DbsConfig {
            observation_levels: Some(5),
            observation_max: 2.0,
            ..config(3)
        };
        let observed: Vec<f32> = [0.0, 0.24, 0.26, 0.74, 1.0, 1.9, 7.0, -0.1]
            .iter()
            .map(|&x| observed_value(&config, x))
            .collect();
        assert_eq!(observed, [0.0, 0.0, 0.5, 0.5, 1.0, 2.0, 2.0, 0.0]);
    }

    #[test]
    fn the_same_seed_reproduces_an_episode_and_none_continues_the_stream() {
        let actions = [11.0 * 15.0, 45.0, 90.0, 15.0];
        let mut env = DbsEnv::new(&config(4), 1.0).unwrap();
        let first = run(&mut env, 9, &actions);
        let first_seed = env.episode_seed();
        assert_eq!(run(&mut env, 9, &actions), first);
        env.reset(None).unwrap();
        let second_seed = env.episode_seed();
        assert_ne!(second_seed, first_seed);
        let mut other = DbsEnv::new(&config(4), 1.0).unwrap();
        other.reset(Some(9)).unwrap();
        other.reset(None).unwrap();
        assert_eq!(other.episode_seed(), second_seed);
        assert_ne!(run(&mut env, 10, &actions), first);
    }

    #[test]
    fn each_lane_of_a_batch_is_the_env_alone() {
        // Lane 1 sits out some steps and lane 2 restarts its episode in the middle, so the
        // lanes' networks are at different samples.
        let steps_per_episode = 4;
        let mut batch = DbsVecEnv::new(&config(steps_per_episode), 2e-3, 3).unwrap();
        batch
            .reset(&[(0, Some(5)), (1, Some(6)), (2, Some(7))])
            .unwrap();
        let mut alone: Vec<DbsEnv> = (5..8)
            .map(|seed| {
                let mut env = DbsEnv::new(&config(steps_per_episode), 2e-3).unwrap();
                env.reset(Some(seed)).unwrap();
                env
            })
            .collect();
        let mut steps = [LaneStep::default(); 3];
        for t in 0..steps_per_episode {
            let actions = [Some(t), (t != 1).then_some(8), Some(11 - t)];
            if t == 2 {
                batch.reset(&[(2, None)]).unwrap();
                alone[2].reset(None).unwrap();
            }
            batch.step(&actions, &mut steps).unwrap();
            for (lane, env) in alone.iter_mut().enumerate() {
                let Some(action) = actions[lane] else {
                    continue;
                };
                let step = env.step(action).unwrap();
                assert_eq!(
                    batch.observation(lane),
                    step.observation,
                    "lane {lane}, t {t}"
                );
                assert_eq!(steps[lane].reward, step.reward, "lane {lane}, t {t}");
                assert_eq!(steps[lane].truncated, step.truncated);
                assert_eq!(batch.info(lane), env.info());
            }
        }
        assert!(steps[0].truncated && !steps[1].truncated && !steps[2].truncated);
        let finished = batch.step(&[Some(0), None, None], &mut steps);
        assert_eq!(finished.unwrap_err(), EnvError::EpisodeOver);
    }

    /// Two episodes per lane of a batch of two (the second lane restarts alone), stepped at
    /// a few frequencies: every lane's observations, rewards and infos.
    fn two_episodes_each(env: &mut DbsVecEnv) -> Vec<(Vec<f32>, f64, DbsStepInfo)> {
        let steps_per_episode = env.config().steps_per_episode;
        let mut seen = Vec::new();
        let mut steps = [LaneStep::default(); 2];
        env.reset(&[(0, Some(3)), (1, Some(4))]).unwrap();
        for episode in 0..2 {
            if episode == 1 {
                env.reset(&[(1, None)]).unwrap();
                env.reset(&[(0, None)]).unwrap();
            }
            for t in 0..steps_per_episode {
                env.step(&[Some(t), Some(11 - t)], &mut steps).unwrap();
                for (lane, step) in steps.iter().enumerate() {
                    let observation = env.observation(lane).to_vec();
                    seen.push((observation, step.reward, *env.info(lane)));
                }
            }
        }
        seen
    }

    #[test]
    fn the_simulator_fingerprint_sees_a_few_ulp_of_difference() {
        // The two exponentials differ by a few ulp; 200 ms of simulation show it.
        let fast = simulator_fingerprint(ExpKind::Fast);
        assert_eq!(simulator_fingerprint(ExpKind::Fast), fast);
        assert_ne!(simulator_fingerprint(ExpKind::Libm), fast);
    }

    #[test]
    fn a_warm_up_cache_that_cannot_be_written_or_read_is_an_error_naming_the_file() {
        let root = std::env::temp_dir().join(format!("real-warmup-io-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let mut env = DbsVecEnv::new(&config(3), 2e-3, 1).unwrap();
        let total = env.timing.episode_samples(env.config.steps_per_episode);
        let key = warmup_key(
            &env.config,
            env.config.condition,
            episode_seed(1, 0),
            env.timing,
            total,
        );
        let cache = WarmupCache::new(&root);
        // The warm-up is not cached, and its temporary file's name is taken by a folder:
        // the write fails, naming the file.
        let file = cache.file(&key);
        let name = file.file_name().unwrap().to_str().unwrap().to_string();
        std::fs::create_dir_all(
            root.join(format!(".{name}.tmp-{}", std::process::id()))
                .join("x"),
        )
        .unwrap();
        env.set_warmup_cache(Some(cache.clone()));
        let err = env.reset(&[(0, Some(1))]).unwrap_err();
        assert!(matches!(err, EnvError::WriteFile { .. }), "{err}");
        assert!(err.to_string().contains(&name), "{err}");
        // A cache entry that is a folder cannot be read: an error naming it, not a miss.
        std::fs::create_dir_all(&file).unwrap();
        let err = env.reset(&[(0, Some(1))]).unwrap_err();
        assert!(matches!(err, EnvError::ReadFile { .. }), "{err}");
        assert!(err.to_string().contains(&name), "{err}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn cached_warm_ups_give_the_same_episodes_and_are_read_back() {
        let dir = std::env::temp_dir().join(format!("real-warmup-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cache = WarmupCache::new(&dir);
        let env_with = |cache: Option<WarmupCache>| {
            let mut env = DbsVecEnv::new(&config(3), 2e-3, 2).unwrap();
            env.set_warmup_cache(cache);
            env
        };
        let uncached = two_episodes_each(&mut env_with(None));
        // The first run fills the cache (four warm-ups), the second reads it.
        assert_eq!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|entry| entry.unwrap().path())
            .collect();
        files.sort();
        assert_eq!(files.len(), 4, "{files:?}");
        assert_eq!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );

        // The cache is read: an entry whose network is another seed's changes the episode.
        let env = env_with(None);
        let key = |seed| {
            let total = env.timing.episode_samples(env.config.steps_per_episode);
            warmup_key(&env.config, env.config.condition, seed, env.timing, total)
        };
        let first_seed = episode_seed(3, 0);
        let other = warmed_up_network(&env.config, env.config.condition, &[99], env.timing, {
            env.timing.episode_samples(env.config.steps_per_episode)
        })
        .unwrap();
        cache.store(&key(first_seed), other).unwrap();
        assert_ne!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );

        // A damaged file, or one written for another key, is simulated again and replaced.
        let path = cache.file(&key(first_seed));
        std::fs::write(&path, b"not a warm-up").unwrap();
        assert_eq!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );
        let second_seed = episode_seed(4, 0);
        std::fs::copy(cache.file(&key(second_seed)), &path).unwrap();
        assert_eq!(
            two_episodes_each(&mut env_with(Some(cache.clone()))),
            uncached
        );
        assert!(cache.load(&key(first_seed)).unwrap().is_some());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_checkpointed_env_continues_identically() {
        let mut env = DbsEnv::new(&config(8), 3e-3).unwrap();
        env.reset(Some(21)).unwrap();
        for action in [8, 3, 11] {
            env.step(action).unwrap();
        }
        let bytes = postcard::to_stdvec(&env).unwrap();
        let mut restored: DbsEnv = postcard::from_bytes(&bytes).unwrap();
        for action in [0, 5, 9, 9, 2] {
            let expected = env.step(action).unwrap();
            let (reward, observation) = (expected.reward, expected.observation.to_vec());
            let got = restored.step(action).unwrap();
            assert_eq!(
                (got.reward, got.observation),
                (reward, observation.as_slice())
            );
            assert_eq!(restored.info(), env.info());
        }
        assert_eq!(restored.reset(None), env.reset(None));
    }

    #[test]
    fn stepping_outside_an_episode_or_the_action_space_is_an_error() {
        let mut env = DbsEnv::new(&config(2), 1.0).unwrap();
        assert_eq!(env.step(0).unwrap_err(), EnvError::EpisodeOver);
        env.reset(Some(1)).unwrap();
        assert_eq!(
            env.step(N_FREQUENCIES).unwrap_err(),
            EnvError::InvalidAction {
                action: 12,
                n_actions: 12
            }
        );
        assert!(matches!(
            env.step_hz(MAX_DBS_HZ + 1.0),
            Err(EnvError::InvalidDbsFrequency { .. })
        ));
        assert!(!env.step(0).unwrap().truncated);
        assert!(env.step(11).unwrap().truncated);
        assert_eq!(env.step(0).unwrap_err(), EnvError::EpisodeOver);
        assert_eq!((env.observation_dim(), env.n_actions()), (8, 12));
    }

    #[test]
    fn config_errors_name_the_key() {
        let cases: [(&str, DbsConfig); 11] = [
            (
                "n_neurons",
                DbsConfig {
                    n_neurons: 0,
                    ..DbsConfig::default()
                },
            ),
            (
                "step_ms",
                DbsConfig {
                    step_ms: 0.0,
                    ..DbsConfig::default()
                },
            ),
            (
                "step_ms",
                DbsConfig {
                    step_ms: 100.005,
                    ..DbsConfig::default()
                },
            ),
            ("steps_per_episode", config(0)),
            (
                "warmup_ms",
                DbsConfig {
                    warmup_ms: 700.0,
                    ..DbsConfig::default()
                },
            ),
            (
                "stimulation_cost",
                DbsConfig {
                    stimulation_cost: -0.1,
                    ..DbsConfig::default()
                },
            ),
            (
                "history_len",
                DbsConfig {
                    history_len: 0,
                    ..DbsConfig::default()
                },
            ),
            (
                "observation_levels",
                DbsConfig {
                    observation_levels: Some(1),
                    ..DbsConfig::default()
                },
            ),
            (
                "beta_window_ms",
                DbsConfig {
                    beta_window_ms: 50.0,
                    ..DbsConfig::default()
                },
            ),
            (
                "beta_evaluations_per_step",
                DbsConfig {
                    beta_evaluations_per_step: 7,
                    ..DbsConfig::default()
                },
            ),
            (
                "ei_window_ms",
                DbsConfig {
                    ei_window_ms: f64::NAN,
                    ..DbsConfig::default()
                },
            ),
        ];
        for (key, config) in cases {
            match DbsEnv::new(&config, 1.0) {
                Err(EnvError::InvalidConfig { key: found, .. }) => assert_eq!(found, key),
                other => panic!("{key}: {other:?}"),
            }
        }
        let reference_error = DbsEnv::new(&DbsConfig::default(), 0.0).unwrap_err();
        assert!(reference_error.to_string().contains("`beta_reference`"));
        let typo = serde_json::from_str::<DbsConfig>(r#"{"stimulation_cots": 0.1}"#);
        assert!(typo.unwrap_err().to_string().contains("stimulation_cots"));
        let partial: DbsConfig = serde_json::from_str(r#"{"step_ms": 50.0}"#).unwrap();
        assert_eq!(
            partial,
            DbsConfig {
                step_ms: 50.0,
                ..DbsConfig::default()
            }
        );
    }

    #[test]
    fn the_calibration_key_names_exactly_what_the_constant_depends_on() {
        let calibration = BetaCalibration::default();
        let base = DbsConfig::default();
        assert_eq!(
            calibration.key(&base),
            "dbs-beta-reference-v1;n_neurons=10;step_ms=100;warmup_ms=1000;beta_window_ms=500;\
             beta_evaluations_per_step=5;exp=fast;n_seeds=16;n_steps=50;beta_source=spikes;\
             beta_normalisation=untreated"
        );
        let unaffected = DbsConfig {
            stimulation_cost: 0.17,
            steps_per_episode: 60,
            history_len: 4,
            observation_levels: Some(10),
            ei_window_ms: 500.0,
            condition: Condition::Healthy,
            ..base.clone()
        };
        assert_eq!(
            calibration.key_hash(&unaffected),
            calibration.key_hash(&base)
        );
        for affected in [
            DbsConfig {
                step_ms: 50.0,
                ..base.clone()
            },
            DbsConfig {
                beta_source: BetaSource::Potential,
                ..base.clone()
            },
            DbsConfig {
                beta_normalisation: BetaNormalisation::Healthy,
                ..base.clone()
            },
        ] {
            assert_ne!(calibration.key_hash(&affected), calibration.key_hash(&base));
        }
        let raw = DbsConfig {
            beta_normalisation: BetaNormalisation::None,
            ..base.clone()
        };
        assert_eq!(calibration.run(&raw).unwrap(), 1.0, "nothing to divide by");
        let misaligned = DbsConfig {
            beta_source: BetaSource::Potential,
            step_ms: 100.5,
            beta_evaluations_per_step: 1,
            ..base.clone()
        };
        let error = misaligned.validate().unwrap_err().to_string();
        assert!(error.contains("`beta_source`"), "{error}");
        assert!(
            BetaCalibration {
                n_seeds: 0,
                n_steps: 1
            }
            .run(&base)
            .is_err()
        );
    }
}
