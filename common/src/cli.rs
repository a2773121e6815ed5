//! Command-line pieces both binaries share: the configuration and Zenoh
//! options of `run`, and logging set-up.
use std::path::PathBuf;

/// Options of `vehicle run` and `tower run` that locate and override the
/// configuration and the Zenoh endpoints.
#[derive(Debug, Clone, clap::Args)]
pub struct ConfigArgs {
    /// Configuration file (default: config/vehicle.toml or config/tower.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a configuration field: `section.field=value` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Id of this vehicle or tower (overrides the file's).
    #[arg(long)]
    pub id: Option<String>,
    /// Zenoh JSON5 configuration (overrides the file's).
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh listen endpoint, e.g. `udp/127.0.0.1:7447` (repeatable; replaces the file's).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh connect endpoint, e.g. `tcp/127.0.0.1:7447` (repeatable; replaces the file's).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Also write the run summary as JSON to this file.
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
}

impl ConfigArgs {
    /// The configuration file, or `default`.
    pub fn config_path(&self, default: &str) -> PathBuf {
        self.config.clone().unwrap_or_else(|| PathBuf::from(default))
    }

    /// The `--set` overrides plus `--id` as an override of `id_field`.
    pub fn overrides_with_id(&self, id_field: &str) -> Vec<String> {
        let mut o = self.overrides.clone();
        if let Some(id) = &self.id {
            o.push(format!("{id_field}=\"{id}\""));
        }
        o
    }
}

/// Logs to stderr with `RUST_LOG` (default `info,zenoh=warn`).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
}
