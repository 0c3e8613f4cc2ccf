use super::*;
use crate::FIG1_ALGOS;
use crate::fig3::{BASELINES, real_sweep};
use crate::figures::tests::png_size;
use crate::tables::{
    ADVERSARIAL_TRAINING, CHAIN_LENGTH, DELAY_LAMBDA, STIMULATION_COST, SweepTable, TRAINED,
    UNATTACKED, baseline_stem, combination_dir, dbs_run_name, seed_dir, sweep_table,
};
use real_results::layout::columns::{
    BETA, CI95_HIGH, CI95_LOW, EI, ENV_STEPS_PER_CPU_S, HZ, IQM, MEAN, REWARD, SE, SEEDS, STATUS,
};
use real_results::layout::{
    CHECKPOINT, EVALS, SEEDS as SEEDS_JSON, SUMMARY, TABLE, columns, group_dir_name, timeline_stem,
};
use serde_json::{Value, json};

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
}

/// A sweep's `table.csv` header as `real sweep` writes it: the axis, the statistics of
/// the seeds' final returns, per attacker those of the attack test, per adversary the DBS
/// time lines' metrics, then each seed's final return.
fn table_header(axis: &str, attackers: &[&str], adversaries: &[&str], seeds: &[u64]) -> String {
    let mut header = vec![axis.to_string()];
    let stats = [
        STATUS,
        SEEDS,
        MEAN,
        SE,
        CI95_LOW,
        CI95_HIGH,
        IQM,
        ENV_STEPS_PER_CPU_S,
    ];
    header.extend(stats.map(String::from));
    for attacker in attackers {
        for stat in [MEAN, SE, CI95_LOW, CI95_HIGH] {
            header.push(columns::attack(attacker, stat));
        }
    }
    for adversary in adversaries {
        for metric in [EI, HZ, BETA, REWARD] {
            for stat in [MEAN, SE] {
                header.push(columns::timeline(adversary, metric, stat));
            }
        }
    }
    header.extend(seeds.iter().map(|&seed| columns::seed(seed)));
    header.join(",") + "\n"
}

/// The `robust.p` of the synthetic REAL runs: not the configs' 0.1, so that a time-line
/// file name built by hand instead of read from summary.json fails the test.
const P: f64 = 0.2;

/// A time-line report as `real` writes it (`<stem>.json`, and without `per_timeline` in
/// summary.json): two time lines after switch-on.
fn report(stimulation: &str, adversary: &str, ei: f64, hz: f64) -> Value {
    json!({
        "stimulation": stimulation,
        "adversary": adversary,
        "p": if adversary == UNATTACKED { 0.0 } else { P },
        "off_ms": 1000.0,
        "on_ms": 1000.0,
        "ei_window_ms": 1000.0,
        "timelines": 2,
        "error_index": {"mean": ei, "se": 0.01},
        "beta_normalised": {"mean": 0.5, "se": 0.1},
        "frequency_hz": {"mean": hz, "se": 1.0},
        "reward": {"mean": -1.0, "se": 0.1},
    })
}

/// `<stem>.csv` of two time lines (10 control steps each, switched on at step 5) around
/// `level`.
fn timeline_csv(level: f64) -> String {
    let mut s = String::from(
        "seed,episode,time_ms,on,attacked,frequency_hz,beta_normalised,error_index,reward\n",
    );
    for episode in 0..2 {
        for t in 0..10 {
            let on = u8::from(t >= 5);
            let v = level + 0.1 * episode as f64 + 0.01 * t as f64;
            s += &format!(
                "1,{episode},{},{on},0,60,{v},{},-1\n",
                1100 + 100 * t,
                v / 2.0
            );
        }
    }
    s
}

/// Writes the time lines `tests` (report, level of its CSV) into `dir` under their stems.
fn write_timelines(dir: &Path, tests: &[(Value, f64)]) {
    for (report, level) in tests {
        let stem = timeline_stem(
            report["stimulation"].as_str().unwrap(),
            report["adversary"].as_str().unwrap(),
            report["p"].as_f64().unwrap(),
        );
        // The two time lines' own means, around the report's.
        let line = |episode: u64, shift: f64| {
            let mean = |field: &str| report[field]["mean"].as_f64().unwrap() + shift;
            json!({"seed": 1, "episode": episode, "error_index": mean("error_index"),
                   "frequency_hz": mean("frequency_hz"),
                   "beta_normalised": mean("beta_normalised"), "reward": mean("reward")})
        };
        let mut full = report.clone();
        full["per_timeline"] = json!([line(0, -0.01), line(1, 0.01)]);
        write(&dir.join(format!("{stem}.json")), &full.to_string());
        write(&dir.join(format!("{stem}.csv")), &timeline_csv(*level));
    }
}

/// A finished seed's summary.json (the fields the tasks read, and the tests after
/// training: the attack test's return, for DBS runs the time lines).
fn summary(name: &str, seed: u64, final_return: f64, timeline: &[(Value, f64)]) -> String {
    let mut s = json!({
        "name": name,
        "seed": seed,
        "lanes": 1,
        "env_steps": 2000,
        "cpu_s": 10.0 + seed as f64,
        "env_steps_per_cpu_s": 1000.0,
        "final_return": final_return,
        "attack": [{"attacker": UNATTACKED, "p": 0.0, "episodes": 10,
                    "mean_return": final_return, "std_err": 0.0},
                   {"attacker": TRAINED, "p": P, "episodes": 10,
                    "mean_return": final_return - 1.0, "std_err": 0.5}],
    });
    if !timeline.is_empty() {
        s["timeline"] = timeline.iter().map(|(r, _)| r.clone()).collect();
    }
    s.to_string()
}

/// A results folder with every kind of input the figures read, named as `real` names
/// them: sweep tables for Fig. 1, the C tuning and the delays, learning curves, and the
/// DBS runs' time lines with their reports and the summaries that list them.
fn synthetic_results(root: &Path) {
    let sweeps = root.join("sweeps");
    let fig1_header = table_header(CHAIN_LENGTH, &[TRAINED], &[], &[1, 2]);
    for algo in FIG1_ALGOS {
        let run = format!("nchain-real-{algo}");
        for (k, sweep) in ["fig1b", "fig1c"].iter().enumerate() {
            let c = k as f64;
            let table = format!(
                "{fig1_header}25,ok,2,9,0.5,8,10,9,1000,{},0.5,7,9,8.5,9.5\n\
                 50,ok,2,6,1,4,8,6,1000,{},1,3,7,5,7\n",
                8.0 + c,
                5.0 + c
            );
            let sweep = sweeps.join(format!("{sweep}-{algo}"));
            write(&sweep.join(TABLE), &table);
            for seed in [1, 2] {
                let evals = format!(
                    "env_step,grad_step,mean_return,return_0\n1000,1,0,0\n2000,1001,{seed},{seed}\n"
                );
                let dir = seed_dir(&sweep, CHAIN_LENGTH, "25", &run, seed);
                write(&dir.join(EVALS), &evals);
                // Standard training solves the chain with seed 1 only, REAL with both.
                let solved = seed == 1 || k == 1;
                let mut json: Value =
                    serde_json::from_str(&summary(&run, seed, seed as f64, &[])).unwrap();
                json["exact"] = json!({
                    "unattacked_return": if solved { 10.0 } else { 0.033 },
                    "best_response_return": if solved { 9.35 } else { 0.032 },
                    "trained_attacker_return": if solved { 9.36 } else { 0.032 },
                    "robust_optimum_return": 9.35,
                });
                write(&dir.join(SUMMARY), &json.to_string());
            }
        }
    }
    // DBS: two training seeds per C. At C = 0.09 every strategy's seeds have EI 0.05 and
    // 0.06 (mean 0.055 < 0.1, the only C below the threshold: chosen), 0.01 more under
    // attack; REAL at that C has EI 0.09 and 0.11 under attack.
    let dbs_seeds = [1, 2];
    let dbs_header = table_header(
        STIMULATION_COST,
        &[TRAINED],
        &[UNATTACKED, TRAINED],
        &dbs_seeds,
    );
    let tests_of = |ei: f64, hz: f64, level: f64| {
        [
            (report("agent", UNATTACKED, ei, hz), level),
            (report("agent", TRAINED, ei + 0.05, hz), 0.5),
        ]
    };
    for (i, algo) in FIG3_ALGOS.iter().enumerate() {
        let run = dbs_run_name(algo);
        let tuning = tuning_sweep(&sweeps, algo);
        let mut table = dbs_header.clone();
        for (cost, ei, hz) in [("0.09", 0.05, 120.0), ("0.17", 0.3, 40.0)] {
            let none = format!("{ei},0.01,{hz},1,0.5,0.1,-1,0.1");
            let trained = format!("{},0.01,{hz},1,0.6,0.1,-1.1,0.1", ei + 0.05);
            table += &format!(
                "{cost},ok,2,-90,0,-90,-90,-90,50,-95,0,-95,-95,{none},{trained},-90,-90\n"
            );
            for seed in dbs_seeds {
                let dir = seed_dir(&tuning, STIMULATION_COST, cost, &run, seed);
                let shift = 0.01 * (seed - 1) as f64;
                let tests = tests_of(ei + shift, hz, 0.3 + 0.1 * i as f64);
                write_timelines(&dir, &tests);
                write(&dir.join(SUMMARY), &summary(&run, seed, -90.0, &tests));
            }
        }
        write(&tuning.join(TABLE), &table);
        let fig3 = real_sweep(&sweeps, algo);
        let mut table = table_header(
            ADVERSARIAL_TRAINING,
            &[TRAINED],
            &[UNATTACKED, TRAINED],
            &dbs_seeds,
        );
        table += "true,ok,2,-95,0,-95,-95,-95,40,-96,0,-96,-96,\
                  0.08,0.01,90,1,0.5,0.1,-1,0.1,0.1,0.01,100,1,0.5,0.1,-1,0.1,-95,-95\n";
        write(&fig3.join(TABLE), &table);
        for (seed, attacked) in [(1, 0.09), (2, 0.11)] {
            let real = seed_dir(&fig3, ADVERSARIAL_TRAINING, "true", &run, seed);
            let tests = [
                (report("agent", UNATTACKED, 0.08, 90.0), 0.35),
                (report("agent", TRAINED, attacked, 100.0), 0.4),
            ];
            write_timelines(&real, &tests);
            write(&real.join(SUMMARY), &summary(&run, seed, -95.0, &tests));
        }
        // The seeds' checkpoint folder, where `real eval --timeline --stimulation <name>`
        // records the baselines of the first chosen run.
        let group = combination_dir(&tuning, STIMULATION_COST, "0.09")
            .join(group_dir_name(&run, &dbs_seeds));
        write(&group.join(CHECKPOINT), "");
        write(&group.join(SEEDS_JSON), "[1,2]");
        write(
            &group.join(real_results::layout::CONFIG),
            "[env]\nbeta_source = \"spikes\"\nbeta_normalisation = \"untreated\"\n",
        );
        if i == 0 {
            for (name, _) in BASELINES {
                write_timelines(&group, &[(report(name, UNATTACKED, 0.4, 0.0), 1.0)]);
                assert!(
                    group
                        .join(format!("{}.json", baseline_stem(name)))
                        .is_file()
                );
            }
        }
    }
    // The reward landscape: the best constant policy earns -0.8 per step at C = 0.09,
    // open-loop 130 Hz's P_beta 0.13 earns -0.13 - 0.09 x 130 / 15 = -0.91.
    write(
        &root.join("tables/dbs-landscape-optima.csv"),
        "beta_source,beta_normalisation,stimulation_cost,optimal_hz,optimal_beta,optimal_ei,\
         optimal_reward\nspikes,untreated,0.09,120,0.08,0.0002,-0.8\n",
    );
    write(
        &root.join("tables/dbs-landscape.csv"),
        "beta_source,beta_normalisation,stimulation,frequency_hz,timelines,beta_mean,beta_se,\
         ei_mean,ei_se\nspikes,untreated,constant,130,10,0.13,0.01,0.001,0.0005\n",
    );
    let delay_header = table_header(DELAY_LAMBDA, &[], &[], &[1, 2]);
    for (name, shift) in [("delay-lmcdqn", 0.0), ("delay-real-lmcdqn", 1.0)] {
        let mut table = delay_header.clone();
        for (lambda, mean) in [(1, 9.0), (5, 7.0)] {
            let m = mean + shift;
            let (lo, hi) = (m - 1.0, m + 1.0);
            table += &format!("{lambda},ok,2,{m},0.5,{lo},{hi},{m},1000,{lo},{hi}\n");
        }
        write(&sweep_table(&sweeps, name), &table);
        // Each delayed run's last evaluation: both seeds solve at lambda 1, one at 5.
        for (lambda, solved) in [("1", [true, true]), ("5", [true, false])] {
            for (seed, solved) in [1u64, 2].into_iter().zip(solved) {
                let dir = seed_dir(&sweeps.join(name), DELAY_LAMBDA, lambda, "delay", seed);
                let last = if solved { 10.0 } else { 0.03 };
                write(
                    &dir.join(EVALS),
                    &format!("env_step,grad_step,mean_return\n1000,1,0\n2000,2,{last}\n"),
                );
                write(&dir.join(SUMMARY), &summary("delay", seed, last, &[]));
            }
        }
    }
}

#[test]
fn every_figure_renders_from_a_synthetic_results_folder() {
    let tmp = tempfile::tempdir().unwrap();
    synthetic_results(tmp.path());
    let written = render_figures(tmp.path(), &[25, 50]).unwrap();
    let names: Vec<String> = written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().to_string())
        .collect();
    let expected = [
        "fig1a.png",
        "fig1b.png",
        "fig1c.png",
        "fig3a.png",
        "fig3b.png",
        "fig3c.png",
        "fig3d.png",
        "delay.png",
        "dbs-landscape.png",
    ];
    assert_eq!(names, expected);
    let (w, h) = crate::figures::PANEL_SIZE;
    let sizes: Vec<(u32, u32)> = written.iter().map(|p| png_size(p)).collect();
    // Fig. 1 (a) and (c): the return panel and one learning-curve panel per N, two columns.
    assert_eq!(sizes[0], (2 * w, 2 * h));
    assert_eq!(sizes[1], (w, h));
    assert_eq!(sizes[2], (2 * w, 2 * h));
    assert!(sizes[3..8].iter().all(|&s| s == (w, h)), "{sizes:?}");

    // The tables behind them: over training seeds for the controllers, over test
    // networks for the baselines.
    let fig3 = SweepTable::read(&tmp.path().join("tables/fig3.csv"))
        .unwrap()
        .unwrap();
    let row = |key: &str| {
        fig3.rows
            .iter()
            .find(|r| r[..4].join(",") == key)
            .unwrap_or_else(|| panic!("no row {key} in {:?}", fig3.rows))
    };
    let value = |row: &[String], column: &str| -> Option<f64> {
        row[fig3.col(column).unwrap_or_else(|| panic!("no {column}"))]
            .parse()
            .ok()
    };
    let close = |v: Option<f64>, x: f64| v.is_some_and(|v| (v - x).abs() < 1e-9);
    let real = row("lmcdqn,real,0.09,trained");
    assert_eq!(value(real, "n_seeds"), Some(2.0));
    assert!(close(value(real, "ei_mean"), 0.1) && close(value(real, "ei_se"), 0.01));
    // Student's t with one degree of freedom: 0.1 -+ 12.706 x 0.01.
    assert!(close(value(real, "ei_ci95_low"), 0.1 - 0.12706204736174698));
    assert!(close(
        value(real, "ei_ci95_high"),
        0.1 + 0.12706204736174698
    ));
    assert!(close(value(real, "ei_seed_1"), 0.09) && close(value(real, "ei_seed_2"), 0.11));
    let standard = row("dqn,standard,0.09,none");
    assert!(close(value(standard, "ei_mean"), 0.055), "{standard:?}");
    let untreated = row("untreated,none,,none");
    assert_eq!(value(untreated, "n_seeds"), Some(0.0));
    assert!(close(value(untreated, "ei_mean"), 0.4) && close(value(untreated, "ei_se"), 0.01));
    assert_eq!(value(untreated, "ei_seed_1"), None);
    let seeds = std::fs::read_to_string(tmp.path().join("tables/fig3-seeds.csv")).unwrap();
    // 3 strategies x (standard, REAL) x 2 tests x 2 seeds, and the header.
    assert_eq!(seeds.lines().count(), 25, "{seeds}");
    // Each seed's reward (-1 in every report) against the landscape: 0.2 below the best
    // constant policy, 0.09 above open loop.
    let first = seeds.lines().nth(1).unwrap();
    let tail: Vec<f64> = first
        .split(',')
        .rev()
        .take(5)
        .map(|c| c.parse().unwrap())
        .collect();
    let expected = [0.09, -0.91, 0.2, -0.8, 120.0];
    assert!(
        tail.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-9),
        "{first}"
    );
    assert!(
        close(value(standard, "regret_mean"), 0.2)
            && close(value(standard, "regret_130_mean"), 0.09)
    );
    let tuning = SweepTable::read(&tmp.path().join("tables/dbs-c.csv"))
        .unwrap()
        .unwrap();
    assert_eq!(tuning.rows.len(), 6);
    assert!(
        tuning.col("trained_hz_seed_2").is_some(),
        "{:?}",
        tuning.header
    );

    // The Fig. 1 table: per cell the solve counts and tests, then the pooled row.
    let fig1 = SweepTable::read(&tmp.path().join("tables/fig1.csv"))
        .unwrap()
        .unwrap();
    assert_eq!(fig1.rows.len(), FIG1_ALGOS.len() + 1);
    let first = &fig1.rows[0];
    let number = |row: &[String], c: &str| fig1.number(row, c).unwrap();
    assert_eq!(number(first, "standard_solved"), Some(1.0));
    assert_eq!(number(first, "real_solved"), Some(2.0));
    assert_eq!(number(first, "p_value"), Some(1.0));
    let pooled = fig1.rows.last().unwrap();
    assert_eq!(pooled[0], crate::fig1::POOLED);
    assert_eq!(number(pooled, "standard_solved"), Some(5.0));
    assert_eq!(number(pooled, "real_solved"), Some(10.0));
    // Exact: each stratum's REAL solves are 1 or 2 with probability 1/2, so 10 of 10 has
    // 1/32, and as probable only 5: p = 2/32. The asymptotic CMH test says 0.025.
    assert!(
        (number(pooled, "p_value").unwrap() - 0.0625).abs() < 1e-12,
        "{pooled:?}"
    );
    assert!((number(pooled, "cmh_p").unwrap() - 0.025347318676365246).abs() < 1e-12);

    // A sentence per claim, each ending in one of the three words.
    let protocol = crate::protocol::Protocol::load(&repo()).unwrap();
    crate::claims::delay_table(tmp.path(), 25).unwrap();
    let claims = crate::claims::sentences(tmp.path(), 25, &protocol).unwrap();
    let by_id = |id: &str| {
        claims
            .iter()
            .find(|s| s.claim.as_ref().is_some_and(|c| c.0 == id))
            .unwrap_or_else(|| panic!("no sentence for {id}: {claims:#?}"))
    };
    for s in claims.iter().filter(|s| s.verdict.is_some()) {
        let word = s.verdict.unwrap().word();
        assert!(s.text.contains(&format!(": {word}")), "{}", s.text);
    }
    // Five strategies, each 1/2 -> 2/2: the exact pooled test does not decide.
    let improves = by_id("fig1c-real-improves");
    assert_eq!(
        improves.verdict,
        Some(crate::verdict::Verdict::NotDecided),
        "{}",
        improves.text
    );
    assert!(
        improves.text.contains("exact stratified p = 0.062"),
        "{}",
        improves.text
    );
    let lmc = by_id("fig1c-real-lmcdqn");
    assert!(
        lmc.text.contains("N = 25: standard 1/2 -> REAL 2/2"),
        "{}",
        lmc.text
    );
    assert!(
        lmc.text
            .contains("not decided (at the Holm level it could detect no gain from 0.50"),
        "{}",
        lmc.text
    );
    // Two seeds per arm cannot place an interval of EI within 0.15.
    let ei = by_id("fig3-real-ei");
    assert!(
        ei.text
            .contains("Adam LMCDQN's mean EI 0.100 [-0.027, 0.227]"),
        "{}",
        ei.text
    );
    assert_eq!(ei.verdict, Some(crate::verdict::Verdict::NotDecided));
    let delay = by_id("delay-real-no-harm");
    assert!(
        delay.text.contains("lambda 1: 2/2") && delay.text.contains("lambda 5: 1/2"),
        "{}",
        delay.text
    );
    assert!(
        claims.iter().any(|s| s
            .text
            .starts_with("Fig. 3 with P_beta read from the GPi neurons' membrane")
            && s.text.contains("--only fig3-potential")),
        "{claims:#?}"
    );
    assert!(
        claims
            .iter()
            .any(|s| s.text.starts_with("DBS reward landscape: not run"))
    );
    // Regenerated where the runs are not (another machine), the delay table stays as it
    // was, and the sentences judged from it with it.
    for sweep in [
        "delay-lmcdqn",
        "delay-real-lmcdqn",
        "fig1b-lmcdqn",
        "fig1c-lmcdqn",
    ] {
        std::fs::remove_dir_all(tmp.path().join("sweeps").join(sweep)).unwrap();
    }
    crate::claims::delay_table(tmp.path(), 25).unwrap();
    let again = crate::claims::sentences(tmp.path(), 25, &protocol).unwrap();
    assert!(again.iter().any(|s| s.text == delay.text), "{again:#?}");
    let table = std::fs::read_to_string(tmp.path().join("tables/delay-seeds.csv")).unwrap();
    assert!(
        table.starts_with("training,lambda,seed,last_return\nreal,none,"),
        "{table}"
    );
    assert!(table.contains("\nstandard,5,2,0.03\n"), "{table}");

    // The README's time is the ledger's current invocations together.
    let entry = |wall_s: f64, fresh: bool| Entry {
        commit: "abc1234".into(),
        profile: "quick".into(),
        only: String::new(),
        started: "2026-12-16T12:00:00Z".into(),
        wall_s,
        cpu_s: 2.0 * wall_s,
        fresh,
        ended: true,
    };
    let invocations = [entry(3000.0, true), entry(612.0, false)];
    let protocol_change = ("abc1234".to_string(), "2026-12-16T11:00:00Z".to_string());
    // A decided claim after the others, to see it first in the README.
    let mut claims = claims.clone();
    claims.push(crate::claims::Sentence {
        claim: Some(("fig1a-drop".into(), String::new())),
        verdict: Some(crate::verdict::Verdict::Contradicted),
        text: "A decided sentence: contradicted.".into(),
    });
    write_readme(
        tmp.path(),
        Profile::Quick,
        &written,
        &invocations,
        &claims,
        Some(&protocol_change),
    )
    .unwrap();
    let readme = std::fs::read_to_string(tmp.path().join("README.md")).unwrap();
    assert!(
        readme.starts_with("# Results\n\n**This is the quick profile: a smoke test"),
        "{readme}"
    );
    assert!(readme.contains("fixed before the runs it judges began (2026-12-16T12:00:00Z)"));
    assert!(
        readme.contains("| `fig1c-real-improves` | p = 0.01 | not decided |"),
        "{readme}"
    );
    // Decided sentences come first.
    assert!(readme.find("A decided sentence").unwrap() < readme.find(&ei.text).unwrap());
    let later = ("def5678".to_string(), "2026-12-16T13:00:00Z".to_string());
    write_readme(
        tmp.path(),
        Profile::Full,
        &written,
        &invocations,
        &claims,
        Some(&later),
    )
    .unwrap();
    let readme = std::fs::read_to_string(tmp.path().join("README.md")).unwrap();
    assert!(
        readme.contains("**changed after the runs it judges began**"),
        "{readme}"
    );
    assert!(!readme.contains("smoke test"));
    assert!(
        readme.contains("from 2 invocation(s)")
            && readme.contains("took 1 h 0 min of wall time in total")
            && readme.contains("and 2 h 0 min of CPU time")
            && readme.contains("by experiment: all experiments 2 h 0 min)")
            && readme.contains("the last took 10 min 12 s"),
        "{readme}"
    );
    assert!(readme.contains("![fig3d](figures/fig3d.png)"));
}

#[test]
fn fig3_under_another_reading_has_its_own_folder_and_its_sentences_reach_the_main_readme() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, folder, set, description) = FIG3_READINGS[0];
    assert_eq!(set, ["env.beta_source=potential"]);
    let reading = tmp.path().join(folder);
    synthetic_results(&reading);
    let algos: Vec<String> = FIG3_ALGOS.iter().map(|a| a.to_string()).collect();
    let protocol = crate::protocol::Protocol::load(&repo()).unwrap();
    assert_eq!(
        crate::fig3::fig3_table(&reading, &algos, &protocol)
            .unwrap()
            .len(),
        3
    );

    let own = crate::claims::reading_sentences(&reading, description, &protocol).unwrap();
    assert!(
        own[0].text.contains("sensitivity analysis"),
        "{}",
        own[0].text
    );
    assert!(own[1].text.starts_with("Fig. 3 (a, b)"), "{own:#?}");
    let main = crate::claims::sentences(tmp.path(), 25, &protocol).unwrap();
    let shown: Vec<&crate::claims::Sentence> = main
        .iter()
        .filter(|s| s.text.starts_with("Sensitivity analysis"))
        .collect();
    assert_eq!(shown.len(), own.len() - 1, "{main:#?}");
    assert!(shown[0].text.ends_with(own[1].text.as_str()) && shown[0].text.contains(description));
    assert_eq!(shown[0].claim.as_ref().unwrap().1, ", fig3-potential");
    // The default reading's own Fig. 3 has not run there: its runs are another generation.
    assert!(
        shown[0]
            .text
            .contains("another generation of runs: 2 training seeds per controller against the default reading's 0"),
        "{}",
        shown[0].text
    );
    assert!(
        !main.iter().any(|s| s.text.starts_with("Fig. 3 (a, b)")),
        "{main:#?}"
    );
}
