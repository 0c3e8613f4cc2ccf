//! The names of a run's files and folders and of a sweep table's columns.
//!
//! A run folder (one seed) holds [`CONFIG`], [`EVALS`], [`EPISODES`], [`SUMMARY`], and as they apply
//! [`ATTACK`], [`DELAYS`] and the time lines [`timeline_stem`]`.{csv,json}`; the folder with
//! the checkpoint ([`CHECKPOINT`], [`ATTACKER`]) is the seed's own for one seed and a group
//! folder ([`group_dir_name`]) for seeds trained together. A sweep writes [`TABLE`] and
//! [`SWEEP`], and its runs under `runs/<combination>/`.

/// The resolved config of a run (in every seed folder, and in a group folder).
pub const CONFIG: &str = "config.toml";
/// The resumable state of a run.
pub const CHECKPOINT: &str = "checkpoint.bin";
/// The seeds of a run, written when it starts (so a run killed before its first checkpoint
/// can start over).
pub const SEEDS: &str = "seeds.json";
/// The trained attacker of the attack test.
pub const ATTACKER: &str = "attacker.bin";
/// One row per evaluation.
pub const EVALS: &str = "evals.csv";
/// What a finished (or failed) run reports.
pub const SUMMARY: &str = "summary.json";
/// The attack test's returns: one row per seed ([`attack_columns`]).
pub const ATTACK: &str = "attack.csv";
/// The fresh attacker's learning curve: one row per evaluation of its damage.
pub const ATTACKER_EVALS: &str = "attacker-evals.csv";
/// The realised episode delays.
pub const DELAYS: &str = "delays.csv";
/// Every training episode of the protagonist: env step at its end, return, length.
pub const EPISODES: &str = "episodes.csv";
/// A sweep's table: one row per combination.
pub const TABLE: &str = "table.csv";
/// A sweep's record of its grid.
pub const SWEEP: &str = "sweep.json";
/// A sweep's run folders, one per combination, live here.
pub const RUNS: &str = "runs";
/// What `real sweep` prints on stdout, followed by the table's path, as soon as a sweep's
/// last job has ended and its [`TABLE`] is written: the line a driver (xtask) waits for
/// before it plans work that depends on the table.
pub const TABLE_WRITTEN: &str = "table: ";

/// Folder of one seed's results.
pub fn seed_dir_name(name: &str, seed: u64) -> String {
    format!("{name}-seed{seed}")
}

/// Folder of the shared config and checkpoint of seeds trained together: `<name>-seeds1_2_5`,
/// or, where that would pass [`GROUP_NAME_MAX`] bytes (file systems allow 255), the range
/// `<name>-seeds1001-1050` of consecutive seeds, else the first, last, count and a stable
/// hash of the list.
pub fn group_dir_name(name: &str, seeds: &[u64]) -> String {
    let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
    let listed = format!("{name}-seeds{}", list.join("_"));
    let (Some(first), Some(last)) = (seeds.first(), seeds.last()) else {
        return listed;
    };
    if listed.len() <= GROUP_NAME_MAX {
        return listed;
    }
    let consecutive = seeds.windows(2).all(|w| w[1] == w[0] + 1);
    match consecutive {
        true => format!("{name}-seeds{first}-{last}"),
        false => format!(
            "{name}-seeds{first}-{last}-n{}-{:016x}",
            seeds.len(),
            crate::stable::fnv1a(list.join("_").bytes())
        ),
    }
}

/// The longest group folder name written as the list of its seeds.
pub const GROUP_NAME_MAX: usize = 200;

/// The label of a sweep combination, `key=value,key=value` in axis order (`base` for a sweep
/// without axes).
pub fn combination_label<K: AsRef<str>, V: AsRef<str>>(assignment: &[(K, V)]) -> String {
    if assignment.is_empty() {
        return "base".into();
    }
    let parts: Vec<String> = assignment
        .iter()
        .map(|(k, v)| format!("{}={}", k.as_ref(), v.as_ref()))
        .collect();
    parts.join(",")
}

/// Folder of a sweep combination (under [`RUNS`]) from its label: anything but
/// `[A-Za-z0-9._=+-]` becomes `_`.
pub fn combination_dir_name(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._=+-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The names of the attack test's attackers, in `attack.csv`, summary.json, the time lines'
/// file stems and every table column built from them.
pub mod attackers {
    /// No attacker: the protagonist alone.
    pub const NONE: &str = "none";
    /// A uniformly random action on the attacked steps.
    pub const RANDOM: &str = "random";
    /// The attacker trained against the frozen protagonist.
    pub const TRAINED: &str = "trained";
    /// Per seed, the stronger of the trained attacker and the best constant one.
    pub const STRONGEST: &str = "strongest";
    /// The prefix of the constant attackers' names.
    pub const CONSTANT: &str = "constant-";

    /// The attacker that plays action `action` on every attacked step.
    pub fn constant(action: usize) -> String {
        format!("{CONSTANT}{action}")
    }

    /// The action of a constant attacker's name.
    pub fn constant_action(name: &str) -> Option<usize> {
        name.strip_prefix(CONSTANT)?.parse().ok()
    }
}

/// The file stem of a DBS time-line test: `timeline-<stimulation>`, plus
/// `-<adversary>-p<P>` when attacked (`adversary` is [`attackers::NONE`] for no attacker).
pub fn timeline_stem(stimulation: &str, adversary: &str, p: f64) -> String {
    match adversary {
        attackers::NONE => format!("timeline-{stimulation}"),
        adversary => format!("timeline-{stimulation}-{adversary}-p{p}"),
    }
}

/// [`ATTACK`] columns (after `seed`, `p`, `episodes`).
pub mod attack_columns {
    /// A seed's mean test return under `attacker` (a [`super::attackers`] name).
    pub fn mean_return(attacker: &str) -> String {
        format!("{attacker}_return")
    }

    /// Its standard error over the test episodes.
    pub fn std_err(attacker: &str) -> String {
        format!("{attacker}_se")
    }

    /// The exact values of an env with an oracle (N-Chain), no sampling noise: the
    /// protagonist's greedy policy alone; against the exact best-response attack; against
    /// the trained attacker's greedy policy; the PR-MDP's max-min value.
    pub const EXACT_UNATTACKED: &str = "exact_unattacked_return";
    pub const EXACT_BEST_RESPONSE: &str = "exact_best_response_return";
    pub const EXACT_TRAINED_ATTACKER: &str = "exact_trained_attacker_return";
    pub const ROBUST_OPTIMUM: &str = "robust_optimum_return";
    /// The four, in column order.
    pub const EXACT: [&str; 4] = [
        EXACT_UNATTACKED,
        EXACT_BEST_RESPONSE,
        EXACT_TRAINED_ATTACKER,
        ROBUST_OPTIMUM,
    ];
    /// The trained attacker's damage (exact unattacked minus attacked return) as a share of
    /// the best response's.
    pub const DAMAGE_RATIO: &str = "exact_damage_ratio";
}

/// `table.csv` columns.
pub mod columns {
    /// `ok`, `failed: ...`, `invalid: ...` or `incomplete: ...`.
    pub const STATUS: &str = "status";
    /// The statistics of the seeds' final returns.
    pub const SEEDS: &str = "seeds";
    pub const MEAN: &str = "mean";
    pub const SE: &str = "se";
    pub const CI95_LOW: &str = "ci95_low";
    pub const CI95_HIGH: &str = "ci95_high";
    pub const IQM: &str = "iqm";
    pub const ENV_STEPS_PER_CPU_S: &str = "env_steps_per_cpu_s";

    /// The statistics over seeds of the attack test's return under `attacker`: `stat` is
    /// one of [`MEAN`], [`SE`], [`CI95_LOW`], [`CI95_HIGH`].
    pub fn attack(attacker: &str, stat: &str) -> String {
        format!("attack_{attacker}_{stat}")
    }

    /// The DBS time-line metrics of [`timeline`] columns: the Error Index, the stimulation
    /// frequency (Hz), the normalised P_beta and the reward, after switch-on.
    pub const EI: &str = "ei";
    pub const HZ: &str = "hz";
    pub const BETA: &str = "beta";
    pub const REWARD: &str = "reward";

    /// A DBS time-line metric ([`EI`], [`HZ`], [`BETA`], [`REWARD`]) under `adversary`, over
    /// every time line of every seed: `stat` is [`MEAN`] or [`SE`].
    pub fn timeline(adversary: &str, metric: &str, stat: &str) -> String {
        format!("timeline_{adversary}_{metric}_{stat}")
    }

    /// The statistics over seeds of an [`super::attack_columns`] exact value (`stat`: [`MEAN`],
    /// [`SE`], or `"min"` for the damage ratio).
    pub fn exact(name: &str, stat: &str) -> String {
        format!("{name}_{stat}")
    }
    pub const MIN: &str = "min";

    /// One seed's final return.
    pub fn seed(seed: u64) -> String {
        format!("seed_{seed}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_ones_results_were_written_with() {
        assert_eq!(seed_dir_name("nchain-dqn", 3), "nchain-dqn-seed3");
        assert_eq!(group_dir_name("dbs", &[1, 2, 5]), "dbs-seeds1_2_5");
        // Fifty seeds from 1001 would make a name of 274 bytes: their range instead.
        let many: Vec<u64> = (1001..=1050).collect();
        assert_eq!(
            group_dir_name("nchain-real-lmcdqn", &many),
            "nchain-real-lmcdqn-seeds1001-1050"
        );
        let gaps: Vec<u64> = (1001..=1100).step_by(2).collect();
        let name = group_dir_name("nchain-real-lmcdqn", &gaps);
        assert!(
            name.starts_with("nchain-real-lmcdqn-seeds1001-1099-n50-") && name.len() < 80,
            "{name}"
        );
        let label = combination_label(&[("env.n", "25"), ("algo", "\"x y\"")]);
        assert_eq!(label, "env.n=25,algo=\"x y\"");
        assert_eq!(combination_dir_name(&label), "env.n=25_algo=_x_y_");
        assert_eq!(combination_label::<&str, &str>(&[]), "base");
        assert_eq!(timeline_stem("agent", "none", 0.0), "timeline-agent");
        assert_eq!(
            timeline_stem("agent", "trained", 0.1),
            "timeline-agent-trained-p0.1"
        );
        assert_eq!(
            columns::attack("trained", columns::MEAN),
            "attack_trained_mean"
        );
        assert_eq!(
            columns::timeline("none", "ei", columns::SE),
            "timeline_none_ei_se"
        );
        let metrics = [columns::EI, columns::HZ, columns::BETA, columns::REWARD];
        assert_eq!(metrics, ["ei", "hz", "beta", "reward"]);
        assert_eq!(
            columns::timeline("trained", columns::HZ, columns::MEAN),
            "timeline_trained_hz_mean"
        );
    }
}
