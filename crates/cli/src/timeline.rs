//! The files of the Fig. 3 time lines: `timeline-*.csv` (one row per control step) and a
//! [`TimelineReport`] (`timeline-*.json`, and in a DBS run's `summary.json`) with means and
//! standard errors over the evaluation time lines.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;
use real_robust::{Attacker, TimelineSpec, TimelineStep, TimelineSummary, stats};
use serde::{Deserialize, Serialize};

use crate::output::write_atomic;

/// A mean and its standard error over evaluation time lines.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanSe {
    pub mean: f64,
    pub se: f64,
}

impl MeanSe {
    pub fn of(values: &[f64]) -> Self {
        Self {
            mean: stats::mean(values),
            se: stats::standard_error(values),
        }
    }

    /// The mean and standard error of all samples of several groups together, from each
    /// group's sample count and `MeanSe`: what [`MeanSe::of`] gives on the concatenated
    /// samples.
    pub fn pooled(groups: &[(usize, MeanSe)]) -> Self {
        let total: usize = groups.iter().map(|(n, _)| n).sum();
        if total == 0 {
            return Self::of(&[]);
        }
        let mean = groups.iter().map(|(n, g)| *n as f64 * g.mean).sum::<f64>() / total as f64;
        if total == 1 {
            return Self { mean, se: 0.0 };
        }
        // Sum of squared deviations: within each group, (n - 1) s^2 = n (n - 1) se^2, plus
        // between groups, n (m_g - m)^2.
        let squares: f64 = groups
            .iter()
            .map(|&(n, g)| {
                let n = n as f64;
                // A group of one has no spread of its own (and maybe a NaN se).
                let within = if n > 1.0 {
                    n * (n - 1.0) * g.se * g.se
                } else {
                    0.0
                };
                within + n * (g.mean - mean).powi(2)
            })
            .sum();
        let variance = squares / (total - 1) as f64;
        Self {
            mean,
            se: (variance / total as f64).sqrt(),
        }
    }
}

impl std::fmt::Display for MeanSe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.4} (se {:.4})", self.mean, self.se)
    }
}

/// One time line's summary, labelled by its seed and episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LabelledSummary {
    pub seed: u64,
    pub episode: usize,
    #[serde(flatten)]
    pub summary: TimelineSummary,
}

/// The time lines of one stimulation under one attacker, summarised after switch-on. Every
/// time line (seed and episode) is one evaluation sample; the mean EI is over the time lines
/// that have an EI window wholly after switch-on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TimelineReport {
    pub stimulation: String,
    pub adversary: String,
    pub p: f64,
    pub off_ms: f64,
    pub on_ms: f64,
    pub ei_window_ms: f64,
    pub timelines: usize,
    /// `None` if no time line has an EI window with an SMC pulse after switch-on.
    pub error_index: Option<MeanSe>,
    pub beta_normalised: MeanSe,
    pub frequency_hz: MeanSe,
    pub reward: MeanSe,
    /// Each time line's means (left out of summary.json).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_timeline: Vec<LabelledSummary>,
}

impl TimelineReport {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        stimulation: &str,
        adversary: &str,
        p: f64,
        seeds: &[u64],
        timelines: &[Vec<Vec<TimelineStep>>],
        spec: &TimelineSpec,
        ei_window_ms: f64,
    ) -> Self {
        let mut per_timeline = Vec::new();
        for (&seed, episodes) in seeds.iter().zip(timelines) {
            for (episode, steps) in episodes.iter().enumerate() {
                per_timeline.push(LabelledSummary {
                    seed,
                    episode,
                    summary: TimelineSummary::of(steps, spec.off_ms, ei_window_ms),
                });
            }
        }
        let column = |f: fn(&TimelineSummary) -> f64| {
            let values: Vec<f64> = per_timeline.iter().map(|t| f(&t.summary)).collect();
            MeanSe::of(&values)
        };
        let ei: Vec<f64> = per_timeline
            .iter()
            .filter_map(|t| t.summary.error_index)
            .collect();
        Self {
            stimulation: stimulation.into(),
            adversary: adversary.into(),
            p,
            off_ms: spec.off_ms,
            on_ms: spec.on_ms,
            ei_window_ms,
            timelines: per_timeline.len(),
            error_index: (!ei.is_empty()).then(|| MeanSe::of(&ei)),
            beta_normalised: column(|s| s.beta_normalised),
            frequency_hz: column(|s| s.frequency_hz),
            reward: column(|s| s.reward),
            per_timeline,
        }
    }

    /// The file stem: `timeline-<stimulation>`, plus `-<adversary>-p<P>` when attacked.
    pub fn stem(&self) -> String {
        match self.adversary.as_str() {
            "none" => format!("timeline-{}", self.stimulation),
            adversary => format!("timeline-{}-{adversary}-p{}", self.stimulation, self.p),
        }
    }

    /// Writes `<stem>.csv` (the steps) and `<stem>.json` (this report) into `dir`.
    pub fn write(
        &self,
        dir: &Path,
        seeds: &[u64],
        timelines: &[Vec<Vec<TimelineStep>>],
    ) -> Result<()> {
        let stem = self.stem();
        write_atomic(
            &dir.join(format!("{stem}.csv")),
            timeline_csv(seeds, timelines).as_bytes(),
        )?;
        let json = serde_json::to_string_pretty(self)? + "\n";
        write_atomic(&dir.join(format!("{stem}.json")), json.as_bytes())
    }

    /// The report without the per-time-line rows, for summary.json.
    pub fn brief(&self) -> Self {
        Self {
            per_timeline: Vec::new(),
            ..self.clone()
        }
    }

    /// One line for a reader.
    pub fn line(&self) -> String {
        format!(
            "{}: after switch-on, over {} time lines: EI {}, P_beta {}, frequency {} Hz, \
             reward {}",
            self.stem(),
            self.timelines,
            self.error_index
                .map_or("none (no SMC pulse)".into(), |e| e.to_string()),
            self.beta_normalised,
            self.frequency_hz,
            self.reward
        )
    }
}

/// The adversary label and probability of a report: p is 0 when nobody attacks.
pub fn attack_label(attacker: Attacker, label: &str, p: f64) -> (String, f64) {
    match attacker {
        Attacker::None => ("none".into(), 0.0),
        _ => (label.into(), p),
    }
}

/// `seed,episode,time_ms,on,attacked,frequency_hz,beta_normalised,error_index,reward`: one
/// row per control step (error_index empty where no SMC pulse fell in the window).
fn timeline_csv(seeds: &[u64], timelines: &[Vec<Vec<TimelineStep>>]) -> String {
    let mut out = String::from(
        "seed,episode,time_ms,on,attacked,frequency_hz,beta_normalised,error_index,reward\n",
    );
    for (seed, episodes) in seeds.iter().zip(timelines) {
        for (episode, steps) in episodes.iter().enumerate() {
            for s in steps {
                let ei = s.error_index.map_or(String::new(), |e| e.to_string());
                let _ = writeln!(
                    out,
                    "{seed},{episode},{},{},{},{},{},{ei},{}",
                    s.time_ms,
                    u8::from(s.on),
                    u8::from(s.attacked),
                    s.frequency_hz,
                    s.beta_normalised,
                    s.reward
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pooled_groups_equal_the_concatenated_samples() {
        let a = [0.1, 0.4, 0.2];
        let b = [0.9, 0.3];
        let c = [0.5];
        let all: Vec<f64> = a.iter().chain(&b).chain(&c).copied().collect();
        let pooled = MeanSe::pooled(&[
            (a.len(), MeanSe::of(&a)),
            (b.len(), MeanSe::of(&b)),
            (c.len(), MeanSe::of(&c)),
        ]);
        let direct = MeanSe::of(&all);
        assert!((pooled.mean - direct.mean).abs() < 1e-12);
        assert!(
            (pooled.se - direct.se).abs() < 1e-12,
            "{pooled:?} vs {direct:?}"
        );
        // By hand: mean 2.4 / 6 = 0.4; squares 0.09 + 0 + 0.04 + 0.25 + 0.01 + 0.01 = 0.4,
        // variance 0.4 / 5 = 0.08, se = sqrt(0.08 / 6).
        assert!((pooled.mean - 0.4).abs() < 1e-12);
        assert!((pooled.se - (0.08f64 / 6.0).sqrt()).abs() < 1e-12);
    }
}
