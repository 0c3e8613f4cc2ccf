//! `real bgm` end to end: the published model's EI on the golden inputs, and bad input files.

use crate::common::{real, repo};

fn fixture(name: &str) -> std::path::PathBuf {
    repo().join("tests/fixtures/bgm").join(name)
}

#[test]
fn reports_the_golden_error_index_and_writes_a_trace() {
    let tmp = tempfile::tempdir().unwrap();
    let trace = tmp.path().join("trace.csv");
    let out = real()
        .args(["bgm", "--condition", "pd", "--tmax-ms", "1000", "--init"])
        .arg(fixture("init_seed1.csv"))
        .arg("--smc")
        .arg(fixture("smc_seed1.csv"))
        .arg("--trace")
        .arg(&trace)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // expected_ei.csv: seed 1, Parkinsonian, no DBS.
    assert_eq!(report["ei"].as_f64(), Some(0.53));
    assert_eq!(report["sim_ms"].as_f64(), Some(1000.0));
    for nucleus in ["th", "stn", "gpe", "gpi"] {
        assert!(
            report["firing_rates_hz"][nucleus].as_f64().unwrap() > 0.0,
            "{nucleus}"
        );
    }
    let text = std::fs::read_to_string(&trace).unwrap();
    let header = text.lines().next().unwrap();
    assert_eq!(header.split(',').count(), 1 + 4 * 10);
    assert_eq!(
        text.lines().count(),
        1 + 10_001,
        "a row every 0.1 ms, 0 to 1000 ms"
    );
}

#[test]
fn a_bad_pulse_file_is_an_error_naming_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let smc = tmp.path().join("smc.csv");
    std::fs::write(&smc, "onset_ms\n5\n3\n").unwrap();
    let out = real()
        .args(["bgm", "--condition", "pd", "--init"])
        .arg(fixture("init_seed1.csv"))
        .arg("--smc")
        .arg(&smc)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(&format!("{}:3", smc.display())), "{stderr}");
}
