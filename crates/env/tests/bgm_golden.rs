//! The BGM against the golden fixtures of `tests/fixtures/bgm/` (from the published code),
//! the behaviour `docs/bgm-model.md` describes, and the CSV loaders' errors.

use std::path::PathBuf;
use std::sync::OnceLock;

use real_env::bgm::{
    Condition, ExpKind, Nucleus, RunInputs, RunReport, RunSpec, io, simulate, simulate_batch,
};
use real_env::{CsvProblem, EnvError};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/bgm");

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(FIXTURES).join(name)
}

fn fixture_inputs(seed: u64) -> RunInputs {
    RunInputs::from_files(
        &fixture(&format!("init_seed{seed}.csv")),
        &fixture(&format!("smc_seed{seed}.csv")),
    )
    .unwrap()
}

/// A row of `expected_ei.csv`; the EI stays text, to compare at the file's precision.
struct ExpectedEi {
    seed: u64,
    condition: Condition,
    dbs_hz: f64,
    ei: String,
}

fn expected_ei_rows() -> Vec<ExpectedEi> {
    let text = std::fs::read_to_string(fixture("expected_ei.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("seed,pd,dbs_hz,ei"));
    lines
        .filter(|line| !line.trim().is_empty())
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            ExpectedEi {
                seed: cells[0].parse().unwrap(),
                condition: match cells[1] {
                    "0" => Condition::Healthy,
                    "1" => Condition::Parkinsonian,
                    other => panic!("pd must be 0 or 1, got {other}"),
                },
                dbs_hz: cells[2].parse().unwrap(),
                ei: cells[3].to_string(),
            }
        })
        .collect()
}

fn fixture_spec(row: &ExpectedEi, exp: ExpKind) -> RunSpec {
    RunSpec {
        dbs_hz: row.dbs_hz,
        exp,
        ..RunSpec::new(row.condition, fixture_inputs(row.seed))
    }
}

/// Every row of `expected_ei.csv`, run for 1000 ms as one batch with the fast exponential
/// (computed once and shared by the tests that read it).
fn fixture_runs() -> &'static [(ExpectedEi, RunReport)] {
    static RUNS: OnceLock<Vec<(ExpectedEi, RunReport)>> = OnceLock::new();
    RUNS.get_or_init(|| {
        let rows = expected_ei_rows();
        let specs: Vec<RunSpec> = rows
            .iter()
            .map(|row| fixture_spec(row, ExpKind::Fast))
            .collect();
        rows.into_iter()
            .zip(simulate_batch(&specs).unwrap())
            .collect()
    })
}

fn fixture_run(seed: u64, condition: Condition, dbs_hz: f64) -> &'static RunReport {
    fixture_runs()
        .iter()
        .find(|(row, _)| row.seed == seed && row.condition == condition && row.dbs_hz == dbs_hz)
        .map(|(_, report)| report)
        .unwrap_or_else(|| panic!("no fixture row for seed {seed}, {condition:?}, {dbs_hz} Hz"))
}

#[test]
fn first_200_ms_of_th_and_gpi_potentials_match_the_published_trace() {
    let spec = RunSpec {
        tmax_ms: 200.0,
        trace_every_ms: Some(0.1),
        ..RunSpec::new(Condition::Parkinsonian, fixture_inputs(1))
    };
    let report = simulate(&spec).unwrap();
    let trace = report.trace.unwrap();
    let text = std::fs::read_to_string(fixture("trace_seed1_pd.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let n_neurons = (header.len() - 1) / 2;
    assert_eq!(header[1], "v_th0");
    assert_eq!(header[1 + n_neurons], "v_gpi0");
    let mut max_error: f64 = 0.0;
    let mut n_rows = 0;
    for (row, line) in lines.filter(|line| !line.is_empty()).enumerate() {
        let values: Vec<f64> = line.split(',').map(|cell| cell.parse().unwrap()).collect();
        assert!((trace.time_ms()[row] - values[0]).abs() < 1e-9, "row {row}");
        let simulated = [
            trace.potentials(Nucleus::Thalamus, row),
            trace.potentials(Nucleus::Gpi, row),
        ];
        for (expected, got) in values[1..].iter().zip(simulated.concat()) {
            max_error = max_error.max((expected - got).abs());
        }
        n_rows += 1;
    }
    assert_eq!(n_rows, 2001);
    assert_eq!(trace.time_ms().len(), n_rows);
    println!("max |V - V_published| over 200 ms of TH and GPi: {max_error:e} mV");
    assert!(max_error < 1e-4, "max error {max_error} mV");
}

#[test]
fn error_index_matches_every_fixture_row() {
    let mut mismatches = Vec::new();
    for (row, report) in fixture_runs() {
        let ei = report.ei.expect("the fixture runs have counted pulses");
        println!(
            "seed {} {:?} {} Hz: EI {ei:.6} (expected {})",
            row.seed, row.condition, row.dbs_hz, row.ei
        );
        if format!("{ei:.6}") != row.ei {
            mismatches.push((row.seed, row.condition, row.dbs_hz, ei, row.ei.clone()));
        }
    }
    assert!(mismatches.is_empty(), "EI differs: {mismatches:?}");
}

#[test]
fn fast_exp_changes_no_spike_of_the_golden_runs() {
    // Libm against the fast exponential on the four seed-1 rows, over the full 1000 ms.
    let rows: Vec<ExpectedEi> = expected_ei_rows()
        .into_iter()
        .filter(|row| row.seed == 1)
        .collect();
    let run = |exp| {
        let specs: Vec<RunSpec> = rows
            .iter()
            .map(|row| RunSpec {
                trace_every_ms: Some(1.0),
                ..fixture_spec(row, exp)
            })
            .collect();
        simulate_batch(&specs).unwrap()
    };
    let (fast, libm) = (run(ExpKind::Fast), run(ExpKind::Libm));
    let mut max_difference: f64 = 0.0;
    for (fast, libm) in fast.iter().zip(&libm) {
        assert_eq!(fast.spikes, libm.spikes);
        assert_eq!(fast.ei, libm.ei);
        let (fast, libm) = (fast.trace.as_ref().unwrap(), libm.trace.as_ref().unwrap());
        for row in 0..fast.time_ms().len() {
            for nucleus in Nucleus::ALL {
                for (a, b) in fast
                    .potentials(nucleus, row)
                    .iter()
                    .zip(libm.potentials(nucleus, row))
                {
                    max_difference = max_difference.max((a - b).abs());
                }
            }
        }
    }
    // Rounding-level differences grow in this chaotic network (to ~1e-6 mV by 1000 ms);
    // what matters is that they stay far below the ~1 mV per sample that V moves at a spike,
    // so that no spike moves (checked above). 1e-4 mV is the golden tolerance.
    println!("max |V_fast - V_libm| over 4 x 1000 ms, all nuclei: {max_difference:e} mV");
    assert!(max_difference < 1e-4, "{max_difference} mV");
}

#[test]
fn a_lane_of_a_batch_computes_what_it_computes_alone() {
    let alone = simulate(&fixture_spec(
        &ExpectedEi {
            seed: 2,
            condition: Condition::Parkinsonian,
            dbs_hz: 45.0,
            ei: String::new(),
        },
        ExpKind::Fast,
    ))
    .unwrap();
    assert_eq!(&alone, fixture_run(2, Condition::Parkinsonian, 45.0));
}

#[test]
fn parkinsonian_relay_is_worse_than_healthy_and_dbs_restores_it() {
    for seed in [1, 2] {
        let healthy = fixture_run(seed, Condition::Healthy, 0.0).ei.unwrap();
        let pd = fixture_run(seed, Condition::Parkinsonian, 0.0).ei.unwrap();
        let dbs_130 = fixture_run(seed, Condition::Parkinsonian, 130.0)
            .ei
            .unwrap();
        let dbs_45 = fixture_run(seed, Condition::Parkinsonian, 45.0).ei.unwrap();
        assert!(pd > healthy, "seed {seed}: PD {pd} vs healthy {healthy}");
        assert!(
            dbs_130 <= 0.05,
            "seed {seed}: 130 Hz DBS leaves EI {dbs_130}"
        );
        assert!(
            dbs_130 < dbs_45 && dbs_45 < pd,
            "seed {seed}: 45 Hz EI {dbs_45} should lie between {dbs_130} and {pd}"
        );
    }
}

#[test]
fn parkinsonian_gpi_has_more_beta_power_than_healthy() {
    for seed in [1, 2] {
        let beta = |condition, dbs_hz| {
            fixture_run(seed, condition, dbs_hz)
                .beta_power
                .expect("800 ms after the transient")
        };
        let pd = beta(Condition::Parkinsonian, 0.0);
        let healthy = beta(Condition::Healthy, 0.0);
        let dbs_130 = beta(Condition::Parkinsonian, 130.0);
        println!(
            "seed {seed}: beta power PD {pd:.4e}, healthy/PD {:.3}, 130 Hz/PD {:.3}, 45 Hz/PD {:.3}",
            healthy / pd,
            dbs_130 / pd,
            beta(Condition::Parkinsonian, 45.0) / pd
        );
        assert!(pd > healthy, "seed {seed}: PD {pd} vs healthy {healthy}");
        assert!(dbs_130 < pd, "seed {seed}: 130 Hz {dbs_130} vs PD {pd}");
    }
}

#[test]
fn seeded_runs_show_the_same_ordering() {
    let seeds = [11, 12, 13];
    let specs: Vec<RunSpec> = [Condition::Healthy, Condition::Parkinsonian]
        .into_iter()
        .flat_map(|condition| {
            seeds.map(|seed| {
                RunSpec::new(
                    condition,
                    RunInputs::Seeded {
                        seed,
                        n_neurons: 10,
                    },
                )
            })
        })
        .collect();
    let reports = simulate_batch(&specs).unwrap();
    let mean = |reports: &[RunReport], metric: fn(&RunReport) -> Option<f64>| {
        reports.iter().map(|r| metric(r).unwrap()).sum::<f64>() / reports.len() as f64
    };
    let (healthy, pd) = reports.split_at(seeds.len());
    let (ei_healthy, ei_pd) = (mean(healthy, |r| r.ei), mean(pd, |r| r.ei));
    let (beta_healthy, beta_pd) = (mean(healthy, |r| r.beta_power), mean(pd, |r| r.beta_power));
    println!(
        "seeded: EI healthy {ei_healthy:.3}, PD {ei_pd:.3}; beta healthy/PD {:.3}",
        beta_healthy / beta_pd
    );
    assert!(ei_pd > ei_healthy);
    assert!(beta_pd > beta_healthy);
}

/// The error of parsing `text` as an SMC file (`smc == true`) or an initial state.
fn parse_error(text: &str, smc: bool) -> EnvError {
    let result = if smc {
        io::parse_smc_pulses(text, "bad.csv").map(|_| ())
    } else {
        io::parse_initial_state(text, "bad.csv").map(|_| ())
    };
    result.expect_err("the text is malformed")
}

fn check_csv_error(text: &str, smc: bool, line: usize, problem: CsvProblem) {
    let error = parse_error(text, smc);
    let expected = EnvError::Csv {
        file: "bad.csv".into(),
        line,
        problem,
    };
    assert_eq!(error, expected);
    assert!(
        error.to_string().starts_with(&format!("bad.csv:{line}: ")),
        "{error}"
    );
}

#[test]
fn csv_errors_name_the_file_and_line() {
    let header = "v_th,v_stn,v_gpe,v_gpi,r_gpe\n";
    check_csv_error(
        &format!("{header}-60,-61,-62,-63,0.5\n-60,-61,-62,-63\n"),
        false,
        3,
        CsvProblem::ColumnCount {
            expected: 5,
            found: 4,
        },
    );
    // NaN equals nothing, so this one is matched rather than compared.
    let error = parse_error(&format!("{header}-60,-61,NaN,-63,0.5\n"), false);
    assert!(
        matches!(
            &error,
            EnvError::Csv { file, line: 2, problem: CsvProblem::NotFinite { column, value } }
                if file == "bad.csv" && column == "v_gpe" && value.is_nan()
        ),
        "{error:?}"
    );
    assert!(error.to_string().starts_with("bad.csv:2: "), "{error}");
    check_csv_error(
        "onset_ms\n67.91\n130.61\n130.61\n",
        true,
        4,
        CsvProblem::OnsetNotIncreasing {
            previous_ms: 130.61,
            onset_ms: 130.61,
        },
    );
    check_csv_error(
        "onset_ms\n67.91\nabc\n",
        true,
        3,
        CsvProblem::NotANumber {
            column: "onset_ms".into(),
            text: "abc".into(),
        },
    );
    check_csv_error(
        "time\n67.91\n",
        true,
        1,
        CsvProblem::Header {
            expected: "onset_ms".into(),
            found: "time".into(),
        },
    );
    check_csv_error(header, false, 1, CsvProblem::NoRows);
    let missing = fixture("no_such_file.csv");
    match io::load_smc_pulses(&missing) {
        Err(EnvError::ReadFile { file, .. }) => assert!(file.ends_with("no_such_file.csv")),
        other => panic!("{other:?}"),
    }
}

#[test]
fn fixture_files_load() {
    let initial = io::load_initial_state(&fixture("init_seed1.csv")).unwrap();
    assert_eq!(initial.n_neurons(), 10);
    assert_eq!(initial.v_th[0], -60.272_079_039_676_07);
    let smc = io::load_smc_pulses(&fixture("smc_seed2.csv")).unwrap();
    assert_eq!(smc.onsets_ms().len(), 14);
    assert_eq!(smc.onsets_ms()[0], 59.19);
}
