//! The run config: one TOML file composed of the sections each crate owns, plus `--set`
//! overrides by dotted path. Parsing is strict: unknown keys, wrong types and out-of-range
//! values are errors naming the key and the file.

use std::path::Path;

use anyhow::{Context, Result, anyhow, bail};
use real_agent::{AgentConfig, AgentError, BackendKind};
use real_env::{DbsConfig, EnvError, EnvLanes, EnvSpec, NChainConfig};
use real_robust::{DelayConfig, RobustConfig, RobustError, RunEnv, TimelineSpec, TrainConfig};
use serde::{Deserialize, Serialize};

/// A whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Run name: output goes to `results/runs/<name>-seed<N>/` by default.
    pub name: String,
    /// Seed of every random stream of the run (`--seed` overrides it).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Burn backend: "ndarray" (default) or "flex" (builds with the `flex` feature only).
    #[serde(default)]
    pub backend: BackendKind,
    pub env: EnvConfig,
    /// The protagonist (`[protagonist]` is accepted as the same section).
    #[serde(alias = "protagonist")]
    pub agent: AgentConfig,
    #[serde(default)]
    pub train: TrainConfig,
    /// REAL: adversarial training and the attack test. Absent: standard training.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robust: Option<RobustConfig>,
    /// The adversary's strategy, for REAL training and for the attacker; default: the
    /// protagonist's `[agent]` section.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adversary: Option<AgentConfig>,
    /// Episodic delayed feedback for the learners in training.
    #[serde(default)]
    pub delay: DelayConfig,
    /// DBS runs: the Fig. 3 time lines recorded after training (and by `real eval
    /// --timeline`); default [`TimelineSpec::default`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timeline: Option<TimelineSpec>,
}

fn default_seed() -> u64 {
    1
}

/// The registry of environments: every environment the `real` command runs, once, as
/// `Variant(Config)`, which `[env] kind = "<variant in lower case>"` selects. Each `Config`
/// implements [`EnvSpec`] and runs lane by lane ([`EnvLanes`]); the DBS gym, which simulates
/// its lanes as one batch, is the one environment written out below. The list generates
/// [`EnvConfig`], its checks and labels, and the dispatch of every command
/// ([`EnvConfig::with_env`]): adding an environment is its file in `crates/env` and one line
/// here.
macro_rules! lane_envs {
    ($( $(#[$doc:meta])* $variant:ident($config:ty), )*) => {
        /// The `[env]` section; `kind` picks the environment.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "kind", rename_all = "lowercase")]
        pub enum EnvConfig {
            $( $(#[$doc])* $variant($config), )*
            /// The basal-ganglia DBS gym (`kind = "dbs"`).
            Dbs(DbsConfig),
        }

        impl EnvConfig {
            /// A short name of the environment (`nchain-25`, `dbs`).
            pub fn label(&self) -> String {
                match self {
                    $( EnvConfig::$variant(c) => EnvSpec::label(c), )*
                    EnvConfig::Dbs(_) => "dbs".into(),
                }
            }

            fn validate(&self) -> Result<(), EnvError> {
                match self {
                    $( EnvConfig::$variant(c) => EnvSpec::validate(c), )*
                    EnvConfig::Dbs(c) => c.validate(),
                }
            }

            /// Runs `task` with this environment's vector-env type and a builder of it (one
            /// lane per seed).
            pub fn with_env<T: EnvTask>(&self, task: T) -> Result<T::Output> {
                match self {
                    $( EnvConfig::$variant(c) => task.run(&|lanes| {
                        Ok(EnvLanes::new(EnvSpec::build(c)?, lanes)?)
                    }), )*
                    EnvConfig::Dbs(c) => task.run(&|lanes| crate::dbs::calibrated_env(c, lanes)),
                }
            }
        }

        /// Deserialises the fields of an `[env]` table of `kind` on their own, so that an
        /// error names the key inside it (serde's tagged enums lose the path below the tag);
        /// `None` for an unknown kind.
        fn env_fields_error(kind: &str, fields: toml::Value) -> Option<Result<()>> {
            let check = |result: Result<(), serde_path_to_error::Error<toml::de::Error>>| {
                result.map_err(|e| {
                    let path = e.path().to_string();
                    anyhow!("`env.{path}`: {}", e.into_inner())
                })
            };
            $(
                if kind == stringify!($variant).to_lowercase() {
                    return Some(check(serde_path_to_error::deserialize::<_, $config>(fields).map(drop)));
                }
            )*
            (kind == "dbs")
                .then(|| check(serde_path_to_error::deserialize::<_, DbsConfig>(fields).map(drop)))
        }
    };
}

lane_envs! {
    /// N-Chain (Osband et al. 2016; `kind = "nchain"`).
    Nchain(NChainConfig),
    /// A gridworld (`kind = "gridworld"`): `docs/extending.md`'s example.
    Gridworld(real_env::GridworldConfig),
    /// Gymnasium's CartPole-v1 (`kind = "cartpole"`).
    Cartpole(real_env::CartPoleConfig),
    /// Gymnasium's Acrobot-v1 (`kind = "acrobot"`).
    Acrobot(real_env::AcrobotConfig),
    /// Gymnasium's MountainCar-v0 (`kind = "mountaincar"`).
    Mountaincar(real_env::MountainCarConfig),
}

/// Work on a run's vector env, whichever environment it is: [`EnvConfig::with_env`] calls
/// [`EnvTask::run`] with the env's type and a builder of it (lanes -> env).
pub trait EnvTask {
    type Output;
    fn run<E: RunEnv>(self, build: &dyn Fn(usize) -> Result<E>) -> Result<Self::Output>;
}

impl EnvConfig {
    /// N of an N-Chain run.
    pub fn chain_length(&self) -> Option<usize> {
        match self {
            EnvConfig::Nchain(c) => Some(c.n),
            _ => None,
        }
    }
}

/// Deserialises `[env]` on its own, as the config its `kind` names, so that an error names
/// the key inside it.
fn check_env_table(table: &toml::Table) -> Result<()> {
    let Some(toml::Value::Table(env)) = table.get("env") else {
        return Ok(()); // missing or not a table: the main pass says so
    };
    let mut fields = env.clone();
    let kind = fields.remove("kind");
    match kind.as_ref().and_then(toml::Value::as_str) {
        // An unknown or missing kind: the main pass names it.
        Some(kind) => env_fields_error(kind, toml::Value::Table(fields)).unwrap_or(Ok(())),
        None => Ok(()),
    }
}

impl RunConfig {
    /// Reads `path` (and the file it `extends`, if any), applies `overrides`
    /// (`key.path=value`), and validates.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self> {
        let table = load_table(path, 0)?;
        Self::from_table(table, overrides).with_context(|| format!("in config {}", path.display()))
    }

    /// Parses TOML text with overrides and validates it.
    #[cfg(test)]
    pub fn parse(text: &str, overrides: &[String]) -> Result<Self> {
        Self::from_table(parse_table(text)?, overrides)
    }

    fn from_table(mut table: toml::Table, overrides: &[String]) -> Result<Self> {
        for item in overrides {
            apply_override(&mut table, item)?;
        }
        check_env_table(&table)?;
        let de = toml::Value::Table(table);
        let config: RunConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            anyhow!("`{path}`: {}", e.into_inner())
        })?;
        config.validate()?;
        Ok(config)
    }

    fn validate(&self) -> Result<()> {
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            bail!("`name`: must be a non-empty file name, got {:?}", self.name);
        }
        self.backend.check_built()?;
        self.env
            .validate()
            .map_err(|e| keyed("env", env_key(&e), e))?;
        self.agent
            .validate()
            .map_err(|e| keyed("agent", agent_key(&e), e))?;
        self.train
            .validate()
            .map_err(|e| keyed("train", robust_key(&e), e))?;
        if let Some(robust) = &self.robust {
            robust
                .validate()
                .map_err(|e| keyed("robust", robust_key(&e), e))?;
        }
        if let Some(adversary) = &self.adversary {
            adversary
                .validate()
                .map_err(|e| keyed("adversary", agent_key(&e), e))?;
        }
        self.delay
            .validate()
            .map_err(|e| keyed("delay", robust_key(&e), e))?;
        match (&self.env, &self.timeline) {
            (EnvConfig::Dbs(dbs), timeline) => {
                timeline
                    .unwrap_or_default()
                    .steps(dbs)
                    .map_err(|e| keyed("timeline", robust_key(&e), e))?;
            }
            (_, Some(_)) => {
                bail!("`timeline`: only DBS runs (`env.kind = \"dbs\"`) have time lines")
            }
            (_, None) => {}
        }
        Ok(())
    }

    /// The Fig. 3 time lines of a DBS run: `[timeline]`, else the defaults.
    pub fn timeline_spec(&self) -> TimelineSpec {
        self.timeline.unwrap_or_default()
    }

    /// The adversary's (and attacker's) agent config: `[adversary]`, else the protagonist's.
    pub fn adversary_config(&self) -> AgentConfig {
        self.adversary.clone().unwrap_or_else(|| self.agent.clone())
    }

    /// The config with every optional value filled in, as written next to the results.
    pub fn resolved(&self) -> Self {
        let mut out = self.clone();
        out.agent = self.agent.resolved();
        if self.robust.is_some() {
            out.adversary = Some(self.adversary_config().resolved());
        }
        out
    }

    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(&self.resolved()).context("cannot serialise config")
    }
}

/// How deep `extends` chains may go (a guard against cycles).
const MAX_EXTENDS: usize = 8;

fn parse_table(text: &str) -> Result<toml::Table> {
    text.parse()
        .map_err(|e: toml::de::Error| anyhow!("{}", e.message()))
}

/// Reads a config file as a table. `extends = "other.toml"` (relative to the file) takes that
/// file as the base and lays this one over it, table by table, so a REAL config is its
/// strategy's config plus a `[robust]` section.
fn load_table(path: &Path, depth: usize) -> Result<toml::Table> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read config {}", path.display()))?;
    let mut table = parse_table(&text).with_context(|| format!("in config {}", path.display()))?;
    let Some(base) = table.remove("extends") else {
        return Ok(table);
    };
    let base = base
        .as_str()
        .ok_or_else(|| anyhow!("`extends`: expected a file name"))
        .with_context(|| format!("in config {}", path.display()))?;
    if depth >= MAX_EXTENDS {
        bail!(
            "in config {}: `extends` nests more than {MAX_EXTENDS} deep",
            path.display()
        );
    }
    let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
    let mut merged = load_table(&base_path, depth + 1)?;
    overlay(&mut merged, table);
    Ok(merged)
}

/// Lays `top` over `base`: tables merge key by key, anything else replaces.
fn overlay(base: &mut toml::Table, top: toml::Table) {
    for (key, value) in top {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(below)), toml::Value::Table(above)) => overlay(below, above),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

fn keyed(section: &str, key: Option<String>, err: impl std::fmt::Display) -> anyhow::Error {
    match key {
        Some(key) => anyhow!("`{section}.{key}`: {err}"),
        None => anyhow!("`{section}`: {err}"),
    }
}

fn env_key(e: &EnvError) -> Option<String> {
    match e {
        EnvError::InvalidConfig { key, .. } => Some(key.clone()),
        _ => None,
    }
}

fn agent_key(e: &AgentError) -> Option<String> {
    match e {
        AgentError::InvalidConfig { key, .. } => Some(key.clone()),
        _ => None,
    }
}

fn robust_key(e: &RobustError) -> Option<String> {
    match e {
        RobustError::InvalidConfig { key, .. } => Some(key.clone()),
        _ => None,
    }
}

/// Sets `a.b.c = value` in `table`. The value is read as TOML (`3e-4`, `true`, `[32, 32]`,
/// `"flex"`), and as a bare string if it does not parse (`backend=flex`).
fn apply_override(table: &mut toml::Table, item: &str) -> Result<()> {
    let (path, raw) = item
        .split_once('=')
        .ok_or_else(|| anyhow!("--set {item:?}: expected key=value"))?;
    let keys: Vec<&str> = path.trim().split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        bail!("--set {item:?}: empty key in {path:?}");
    }
    let value = parse_value(raw.trim());
    let (last, parents) = keys.split_last().expect("split yields at least one key");
    let mut node = table;
    for (depth, key) in parents.iter().enumerate() {
        let entry = node
            .entry(key.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        node = entry.as_table_mut().ok_or_else(|| {
            anyhow!(
                "--set {item:?}: `{}` is not a table",
                keys[..=depth].join(".")
            )
        })?;
    }
    node.insert(last.to_string(), value);
    Ok(())
}

fn parse_value(raw: &str) -> toml::Value {
    format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
name = "t"
[env]
kind = "nchain"
n = 10
[agent]
algo = "lmcdqn"
"#;

    fn err(text: &str, overrides: &[&str]) -> String {
        let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        format!("{:#}", RunConfig::parse(text, &overrides).unwrap_err())
    }

    #[test]
    fn overrides_set_nested_keys_with_typed_values() {
        let overrides = [
            "env.n=50".to_string(),
            "agent.lr=3e-4".into(),
            "agent.lmcdqn.a=1".into(),
            "backend=ndarray".into(),
        ];
        let c = RunConfig::parse(BASE, &overrides).unwrap();
        assert_eq!(
            c.env,
            EnvConfig::Nchain(NChainConfig {
                n: 50,
                horizon: None
            })
        );
        assert_eq!(c.agent.lr, 3e-4);
        assert_eq!(c.agent.lmcdqn.a, 1.0);
        assert_eq!(c.backend, BackendKind::Ndarray);
    }

    #[test]
    fn the_flex_backend_needs_its_feature() {
        let overrides = ["backend=flex".to_string()];
        let parsed = RunConfig::parse(BASE, &overrides);
        if cfg!(feature = "flex") {
            assert_eq!(parsed.unwrap().backend, BackendKind::Flex);
        } else {
            let message = format!("{:#}", parsed.unwrap_err());
            assert!(
                message.contains("`backend`") && message.contains("--features flex"),
                "{message}"
            );
        }
    }

    #[test]
    fn errors_name_the_key() {
        assert!(
            err(BASE, &["agent.lrr=1"]).contains("agent"),
            "{}",
            err(BASE, &["agent.lrr=1"])
        );
        assert!(err(BASE, &["agent.lrr=1"]).contains("lrr"));
        assert!(err(BASE, &["env.n=1"]).contains("`env.n`"));
        assert!(err(BASE, &["agent.lr=0"]).contains("`agent.lr`"));
        assert!(err(BASE, &["agent.lr=\"fast\""]).contains("agent.lr"));
        assert!(err(BASE, &["agent.batch_size=20000"]).contains("`agent.batch_size`"));
        assert!(err(BASE, &["agent.lmcdqn.beta1=2"]).contains("`agent.lmcdqn.beta1`"));
        let heads = err(BASE, &["agent.bootstrapped.n_heads=0"]);
        assert!(heads.contains("`agent.bootstrapped.n_heads`"), "{heads}");
        let mask = err(BASE, &["agent.bootstrapped.p_mask=1.5"]);
        assert!(mask.contains("`agent.bootstrapped.p_mask`"), "{mask}");
        let sigma0 = err(BASE, &["agent.noisynet.sigma0=-0.5"]);
        assert!(sigma0.contains("`agent.noisynet.sigma0`"), "{sigma0}");
        let sigma = err(BASE, &["agent.phe.sigma=-1"]);
        assert!(sigma.contains("`agent.phe.sigma`"), "{sigma}");
        let unknown = err(BASE, &["agent.phe.copies=3"]);
        assert!(unknown.contains("copies"), "{unknown}");
        assert!(err(BASE, &["agent.algo=\"rainbow\""]).contains("agent.algo"));
        assert!(err(BASE, &["train.eval_every=0"]).contains("`train.eval_every`"));
        assert!(err(BASE, &["env.bogus=3"]).contains("bogus"));
        assert!(err(BASE, &["nope=3"]).contains("nope"));
    }

    #[test]
    fn a_bad_dbs_reading_names_its_key() {
        let dbs = BASE.replace("kind = \"nchain\"\nn = 10", "kind = \"dbs\"");
        let source = err(&dbs, &["env.beta_source=\"lfp\""]);
        assert!(source.contains("`env.beta_source`"), "{source}");
        assert!(
            source.contains("spikes") && source.contains("potential"),
            "{source}"
        );
        let normalisation = err(&dbs, &["env.beta_normalisation=\"max\""]);
        assert!(
            normalisation.contains("`env.beta_normalisation`"),
            "{normalisation}"
        );
        let c = RunConfig::parse(&dbs, &["env.beta_source=\"potential\"".into()]).unwrap();
        match c.env {
            EnvConfig::Dbs(dbs) => assert_eq!(dbs.beta_source, real_env::BetaSource::Potential),
            other => panic!("a DBS config, got {other:?}"),
        }
        let typed = err(&dbs, &["env.history_len=-1"]);
        assert!(typed.contains("`env.history_len`"), "{typed}");
    }

    #[test]
    fn robust_and_delay_sections_are_strict() {
        let robust =
            format!("{BASE}[robust]\np = 0.01\n[delay]\nkind = \"poisson\"\nlambda = 2.0\n");
        let c = RunConfig::parse(&robust, &[]).unwrap();
        assert_eq!(c.delay, DelayConfig::Poisson { lambda: 2.0 });
        assert_eq!(c.adversary_config(), c.agent);
        assert!(err(&robust, &["robust.p=2"]).contains("`robust.p`"));
        assert!(
            err(&robust, &["robust.episodes_per_phase=0"]).contains("`robust.episodes_per_phase`")
        );
        assert!(err(&robust, &["robust.bogus=1"]).contains("bogus"));
        assert!(err(&robust, &["delay.lambda=-1"]).contains("`delay.lambda`"));
        assert!(err(&robust, &["delay.kind=\"sometimes\""]).contains("sometimes"));
        assert!(
            err(&robust, &["adversary.algo=\"dqn\"", "adversary.lr=0"]).contains("`adversary.lr`")
        );
        let again = RunConfig::parse(&c.to_toml().unwrap(), &[]).unwrap();
        assert_eq!(again, c.resolved());
    }

    #[test]
    fn protagonist_is_another_name_for_agent() {
        let text = BASE.replace("[agent]", "[protagonist]");
        assert_eq!(
            RunConfig::parse(&text, &[]).unwrap().agent.algo.name(),
            "lmcdqn"
        );
    }

    #[test]
    fn extends_lays_a_file_over_its_base() {
        let tmp = std::env::temp_dir().join(format!("real-extends-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        std::fs::write(tmp.join("base.toml"), BASE).unwrap();
        std::fs::write(
            tmp.join("top.toml"),
            "extends = \"base.toml\"\nname = \"top\"\n[agent]\nlr = 0.5\n[robust]\n",
        )
        .unwrap();
        let c = RunConfig::load(&tmp.join("top.toml"), &[]).unwrap();
        assert_eq!((c.name.as_str(), c.agent.lr), ("top", 0.5));
        assert_eq!(c.agent.algo.name(), "lmcdqn", "kept from the base");
        assert!(c.robust.is_some());
        std::fs::remove_dir_all(&tmp).unwrap();
    }

    #[test]
    fn resolved_config_round_trips() {
        let c = RunConfig::parse(BASE, &[]).unwrap();
        let again = RunConfig::parse(&c.to_toml().unwrap(), &[]).unwrap();
        assert_eq!(again, c.resolved());
        assert_eq!(again.agent.grad_steps, Some(4));
    }
}
