//! The Fig. 3 time lines on the DBS model: the off period is untreated and shared by every
//! stimulation (paired), the on period runs what was asked, attackers act only while it is
//! on, and bad time lines are errors naming their key.

use real_agent::{Agent, AgentConfig, Algo, BackendKind, build_agent};
use real_env::{DbsConfig, DbsVecEnv, FREQUENCY_STEP_HZ, N_FREQUENCIES};
use real_robust::{
    Adversary, Attacker, RobustError, Stimulation, TimelineSpec, TimelineStep, TimelineSummary,
    dbs_timelines,
};

/// Any positive reference: the tests compare stimulations, not absolute levels.
const REFERENCE: f64 = 1.775e-3;
const SEEDS: [u64; 2] = [3, 4];

fn env() -> DbsVecEnv {
    DbsVecEnv::new(&DbsConfig::default(), REFERENCE, SEEDS.len()).unwrap()
}

/// 3 recorded steps off (after the 1000 ms warm-up), 5 on, one time line per seed.
fn spec() -> TimelineSpec {
    TimelineSpec {
        off_ms: 1300.0,
        on_ms: 500.0,
        episodes: 1,
    }
}

fn controller() -> Box<dyn Agent> {
    let config = AgentConfig::new(Algo::Dqn);
    build_agent(&config, 8, N_FREQUENCIES, &SEEDS, BackendKind::Ndarray).unwrap()
}

fn run(stimulation: Stimulation, attacker: Attacker, p: f64) -> Vec<Vec<Vec<TimelineStep>>> {
    dbs_timelines(
        stimulation,
        Adversary::of(attacker, None),
        &env(),
        &SEEDS,
        &spec(),
        p,
    )
    .unwrap()
}

#[test]
fn off_period_is_untreated_and_identical_for_every_stimulation() {
    let untreated = run(Stimulation::Off, Attacker::None, 0.0);
    let open_loop = run(Stimulation::Constant(130.0), Attacker::None, 0.0);
    let mut agent = controller();
    let controlled = run(Stimulation::Controller(agent.as_mut()), Attacker::None, 0.0);
    for timelines in [&untreated, &open_loop, &controlled] {
        assert_eq!(timelines.len(), SEEDS.len());
        for lane in timelines {
            let steps = &lane[0];
            assert_eq!(steps.len(), 8);
            let times: Vec<f64> = steps.iter().map(|s| s.time_ms).collect();
            assert_eq!(
                times,
                [
                    1100.0, 1200.0, 1300.0, 1400.0, 1500.0, 1600.0, 1700.0, 1800.0
                ]
            );
            assert!(steps[..3].iter().all(|s| !s.on && s.frequency_hz == 0.0));
            assert!(steps[3..].iter().all(|s| s.on && !s.attacked));
        }
    }
    for lane in 0..SEEDS.len() {
        // Same networks until switch-on, for every stimulation; different seeds differ.
        assert_eq!(untreated[lane][0][..3], open_loop[lane][0][..3]);
        assert_eq!(untreated[lane][0][..3], controlled[lane][0][..3]);
        assert!(
            open_loop[lane][0][3..]
                .iter()
                .all(|s| s.frequency_hz == 130.0)
        );
        assert!(
            untreated[lane][0][3..]
                .iter()
                .all(|s| s.frequency_hz == 0.0)
        );
        for s in &controlled[lane][0][3..] {
            let index = s.frequency_hz / FREQUENCY_STEP_HZ;
            assert!(index.fract() == 0.0 && (1.0..=12.0).contains(&index));
        }
    }
    assert_ne!(untreated[0][0][0], untreated[1][0][0]);
    // Open-loop 130 Hz suppresses beta within half a second; untreated does not.
    let last = |t: &Vec<Vec<Vec<TimelineStep>>>| t[0][0][7].beta_normalised;
    assert!(
        last(&open_loop) < 0.5 * last(&untreated),
        "130 Hz {} vs untreated {}",
        last(&open_loop),
        last(&untreated)
    );
}

#[test]
fn an_attacker_takes_over_only_while_the_stimulation_is_on() {
    let mut agent = controller();
    let attacked = run(
        Stimulation::Controller(agent.as_mut()),
        Attacker::Random,
        1.0,
    );
    for lane in &attacked {
        let steps = &lane[0];
        assert!(
            steps[..3]
                .iter()
                .all(|s| !s.attacked && s.frequency_hz == 0.0)
        );
        assert!(steps[3..].iter().all(|s| s.attacked));
        let distinct: std::collections::BTreeSet<u64> =
            steps[3..].iter().map(|s| s.frequency_hz as u64).collect();
        assert!(
            distinct.len() > 1,
            "a uniform attacker varies: {distinct:?}"
        );
    }
}

#[test]
fn bad_time_lines_are_errors_naming_their_key() {
    let key = |spec: TimelineSpec, stimulation: Stimulation, attacker: Attacker| match dbs_timelines(
        stimulation,
        Adversary::of(attacker, None),
        &env(),
        &SEEDS,
        &spec,
        0.1,
    ) {
        Err(RobustError::InvalidConfig { key, .. }) => key,
        other => panic!("expected a config error, got {:?}", other.map(|t| t.len())),
    };
    let short = TimelineSpec {
        off_ms: 900.0,
        ..spec()
    };
    assert_eq!(key(short, Stimulation::Off, Attacker::None), "off_ms");
    let ragged = TimelineSpec {
        off_ms: 1350.0,
        ..spec()
    };
    assert_eq!(key(ragged, Stimulation::Off, Attacker::None), "off_ms");
    let empty = TimelineSpec {
        on_ms: 0.0,
        ..spec()
    };
    assert_eq!(key(empty, Stimulation::Off, Attacker::None), "on_ms");
    let none = TimelineSpec {
        episodes: 0,
        ..spec()
    };
    assert_eq!(key(none, Stimulation::Off, Attacker::None), "episodes");
    assert_eq!(
        key(spec(), Stimulation::Constant(130.0), Attacker::Random),
        "adversary"
    );
    let one_lane_config = AgentConfig::new(Algo::Dqn);
    let mut one_lane = build_agent(
        &one_lane_config,
        8,
        N_FREQUENCIES,
        &[1],
        BackendKind::Ndarray,
    )
    .unwrap();
    let mismatch = dbs_timelines(
        Stimulation::Controller(one_lane.as_mut()),
        Adversary::none(),
        &env(),
        &SEEDS,
        &spec(),
        0.0,
    );
    assert!(matches!(
        mismatch,
        Err(RobustError::LaneMismatch { agent: 1, run: 2 })
    ));
}

#[test]
fn the_summary_averages_the_switched_on_steps_and_wholly_on_ei_windows() {
    let step = |time_ms: f64, on: bool, hz: f64, beta: f64, ei: Option<f64>| TimelineStep {
        time_ms,
        on,
        attacked: false,
        frequency_hz: hz,
        beta_normalised: beta,
        error_index: ei,
        reward: -beta - 0.1 * hz / 15.0,
    };
    // Windows of 300 ms, switch-on at 1100 ms.
    let steps = [
        step(1100.0, false, 0.0, 1.0, Some(0.5)),
        step(1200.0, true, 30.0, 0.8, Some(0.4)), // window 900..1200 reaches back: left out
        step(1400.0, true, 60.0, 0.6, Some(0.1)), // 1100..1400: counted
        step(1500.0, true, 90.0, 0.2, None),      // counts, but no SMC pulse fell in it
        step(1600.0, true, 120.0, 0.2, Some(0.3)),
    ];
    let summary = TimelineSummary::of(&steps, 1100.0, 300.0);
    assert_eq!(summary.error_index, Some(0.2));
    assert!((summary.beta_normalised - 0.45).abs() < 1e-12);
    assert!((summary.frequency_hz - 75.0).abs() < 1e-12);
    assert!((summary.reward - (-0.45 - 0.5)).abs() < 1e-12);
    assert_eq!(
        TimelineSummary::of(&steps[..2], 1100.0, 300.0).error_index,
        None
    );
}
