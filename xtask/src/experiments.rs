//! The paper's experiments as the reproduction runs them: which can be run alone, the Fig. 1
//! settings and the readings of P_beta Fig. 3 is repeated under, and how their sweeps are
//! named. Every other module reads them from here.

/// Which experiments to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Only {
    Fig1,
    Fig3,
    Delay,
    /// The DBS reward landscape (`real dbs-landscape`).
    Landscape,
    /// Fig. 1 (b, c) at the stronger p = 0.1 (its own tables, `tables/fig1-p0.1*.csv`); not
    /// part of a reproduction without `--only`.
    #[value(name = "fig1-p0.1")]
    Fig1P01,
    /// Fig. 3 with P_beta read from the GPi membrane potentials ([`FIG3_READINGS`]), into
    /// its own results folder; not part of a reproduction without `--only`.
    #[value(name = "fig3-potential")]
    Fig3Potential,
}

/// Fig. 3 under another reading of the paper's unstated P_beta scale, a sensitivity analysis
/// of this project's choice (the default reading, GPi spikes normalised by untreated PD): the
/// experiment, the folder under the profile's results that holds its sweeps, tables, figures
/// and README, the overrides of every DBS run in it, and what the reading is. The reward
/// landscape chose it: among the readings whose optimum moves with C in the paper's range,
/// it is the one that also orders 130 Hz < 45 Hz < untreated PD.
pub const FIG3_READINGS: [(Only, &str, &[&str], &str); 1] = [(
    Only::Fig3Potential,
    "fig3-potential",
    &["env.beta_source=potential"],
    "P_beta read from the GPi neurons' membrane potentials (per-neuron periodograms \
     averaged), normalised by untreated PD",
)];

/// The Fig. 1 experiments: the sweeps' name prefix, the `robust.p` they override (none: the
/// configs' 0.01) and the experiment.
pub const FIG1_SETTINGS: [(&str, Option<&str>, Only); 2] = [
    ("fig1", None, Only::Fig1),
    ("fig1-p0.1", Some("0.1"), Only::Fig1P01),
];

/// The sweep of Fig. 1 setting `setting` ("b" or "c") of `algo` for the experiment whose
/// sweeps are named `prefix...` ([`FIG1_SETTINGS`]): `fig1b-dqn`, `fig1c-p0.1-dqn`.
pub fn fig1_sweep(prefix: &str, setting: &str, algo: &str) -> String {
    match prefix.strip_prefix("fig1") {
        Some(rest) => format!("fig1{setting}{rest}-{algo}"),
        None => format!("{prefix}{setting}-{algo}"),
    }
}
