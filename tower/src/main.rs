//! `tower`: the Tandem Remote Control Tower station.
use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use tandem_common::cli::{init_logging, ConfigArgs};
use tandem_common::lanelet2::LaneletMap;
use tandem_tower::config::TowerConfig;
use tandem_tower::input::keyboard::{Keyboard, HELP};
use tandem_tower::input::script::Script;
use tandem_tower::input::virtual_operator::VirtualOperator;
use tandem_tower::input::InputSource;
use tandem_tower::station::{self, StationOptions};

#[derive(Parser)]
#[command(name = "tower", version, about = "Tandem Remote Control Tower station")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum InputKind {
    /// Only watch: discover vehicles and print their status.
    None,
    /// Drive from the terminal keyboard (raw mode).
    Keyboard,
    /// Replay a script of timed commands (--script).
    Script,
    /// A simulated human driver: answers assistance requests (or, with
    /// --acquire-after-s, takes control) and follows the route.
    VirtualOperator,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the station.
    Run {
        #[command(flatten)]
        common: ConfigArgs,
        /// Vehicle to drive (default: the first discovered).
        #[arg(long)]
        vehicle: Option<String>,
        /// Driving source.
        #[arg(long, value_enum, default_value = "none")]
        input: InputKind,
        /// Script file for `--input script`: lines of `t_s steering_rad accel_mps2`.
        #[arg(long)]
        script: Option<PathBuf>,
        /// Request control this many seconds after discovery (default with a
        /// script: at once; the virtual operator answers assistance
        /// requests; keyboard: press g, or a to answer a request).
        #[arg(long)]
        acquire_after_s: Option<f64>,
        /// Release control this many seconds after it was granted.
        #[arg(long)]
        release_after_s: Option<f64>,
        /// On release, hand the vehicle back to autonomy instead of stopping it.
        #[arg(long)]
        resume_autonomy: bool,
        /// Exit once control was released.
        #[arg(long)]
        exit_after_release: bool,
        /// Exit after this many seconds.
        #[arg(long)]
        duration_s: Option<f64>,
        /// TEST ONLY: send drive commands without holding the grant, to check
        /// that the vehicle rejects them.
        #[arg(long)]
        send_without_grant: bool,
        /// No windows and no sound device: video is decoded and measured only.
        #[arg(long)]
        headless: bool,
        /// Record every camera (Matroska, as sent) and the cabin audio (WAV) here.
        #[arg(long)]
        record: Option<PathBuf>,
        /// Write the glass-to-glass latency report (JSON, Markdown, plot) here.
        #[arg(long)]
        media_report: Option<PathBuf>,
        /// Keep a bird's-eye view of the vehicle's objects and predictions
        /// in this PNG (rewritten every second and at exit).
        #[arg(long)]
        bev_png: Option<PathBuf>,
    },
}

fn main() -> anyhow::Result<()> {
    init_logging();
    let Cmd::Run {
        common,
        vehicle,
        input,
        script,
        acquire_after_s,
        release_after_s,
        resume_autonomy,
        exit_after_release,
        duration_s,
        send_without_grant,
        headless,
        record,
        media_report,
        bev_png,
    } = Cli::parse().cmd;
    let path = common.config_path("config/tower.toml");
    let mut cfg = TowerConfig::load(&path, &common.overrides_with_id("station.id"))?;
    if let Some(z) = &common.zenoh_config {
        cfg.station.zenoh_config = z.clone();
    }
    let mut line_end = "\n";
    let source: Option<Box<dyn InputSource>> = match input {
        InputKind::None => None,
        InputKind::Keyboard => {
            eprintln!("{HELP}");
            line_end = "\r\n";
            Some(Box::new(
                Keyboard::start(cfg.keyboard).context("keyboard input needs a terminal on stdin")?,
            ))
        }
        InputKind::Script => {
            let path = script.context("--input script needs --script <file>")?;
            Some(Box::new(Script::load(&path)?))
        }
        InputKind::VirtualOperator => {
            let vo = &cfg.virtual_operator;
            let (_, path) = LaneletMap::load(&vo.map, None)?.route_or_longest(&vo.route)?;
            Some(Box::new(VirtualOperator::new(vo.params, path)))
        }
    };
    let unattended = matches!(input, InputKind::Script | InputKind::VirtualOperator);
    // A script drives from the start; the virtual operator waits to be asked.
    let acquire_after_s = acquire_after_s.or((input == InputKind::Script).then_some(0.0));
    let auto_reacquire = cfg.station.auto_reacquire && unattended;
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let summary = rt.block_on(station::run(StationOptions {
        config: cfg,
        connect: common.connect.clone(),
        listen: common.listen.clone(),
        vehicle,
        input: source,
        acquire_after_s,
        release_after_s,
        resume_autonomy,
        exit_after_release,
        duration_s,
        send_without_grant,
        auto_reacquire,
        line_end,
        headless,
        record_dir: record,
        media_report_dir: media_report,
        bev_png,
    }))?;
    let json = serde_json::to_string(&summary)?;
    print!("SUMMARY {json}{line_end}");
    if let Some(p) = &common.summary_json {
        std::fs::write(p, &json).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
