//! `real show-config`: a config as a run would use it, its `extends` chain and overrides
//! applied, every default filled in, after the same checks `real train` makes; a bad key
//! or value is the same error naming it.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::RunConfig;

#[derive(clap::Args)]
pub struct ShowConfigArgs {
    /// The run config (TOML).
    #[arg(long)]
    config: PathBuf,
    /// Override a config key by its dotted path, as `real train --set`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

pub fn run(args: ShowConfigArgs) -> Result<()> {
    let config = RunConfig::load(&args.config, &args.overrides)?;
    print!("{}", config.to_toml()?);
    Ok(())
}
