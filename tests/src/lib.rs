//! Harness for end-to-end tests, the demo and the benchmarks: starts the real
//! `vehicle` and `tower` binaries as processes on loopback with unique ports,
//! and talks to them through a Zenoh session of its own.
pub mod netem;
pub mod pcl;
pub mod pcl_ndt;
pub mod plot;
pub mod x11;

use anyhow::{anyhow, Context};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use tandem_common::codec;
use tandem_common::msg::{Status, VehicleState};
use tandem_common::{keys, session};

/// A file of the shared reference LiDAR data (`../shared/data/lidar`),
/// when the build found it (`cfg(shared_lidar)`); else just `name`, for
/// tests that are skipped then.
pub fn shared_lidar(name: &str) -> PathBuf {
    #[cfg(shared_lidar)]
    return Path::new(env!("TANDEM_SHARED_LIDAR")).join(name);
    #[cfg(not(shared_lidar))]
    return PathBuf::from(name);
}

/// Repository root (where `config/` lives).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_owned()
}

/// Path of a workspace binary: `$TANDEM_BIN_DIR/<name>`, else next to the
/// running executable's profile directory (`target/<profile>/<name>`).
pub fn bin_path(name: &str) -> anyhow::Result<PathBuf> {
    let dir = match std::env::var_os("TANDEM_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => {
            let exe = std::env::current_exe()?;
            let mut d = exe.parent().context("executable has a directory")?.to_owned();
            if d.ends_with("deps") {
                d.pop();
            }
            d
        }
    };
    let p = dir.join(name);
    if !p.exists() {
        return Err(anyhow!(
            "{} not found: build it first (cargo build --bins) or set TANDEM_BIN_DIR",
            p.display()
        ));
    }
    Ok(p)
}

/// A loopback port free for both TCP and UDP right now.
pub fn free_port() -> u16 {
    loop {
        let tcp = std::net::TcpListener::bind("127.0.0.1:0").expect("bind a loopback port");
        let port = tcp.local_addr().expect("local addr").port();
        if std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
}

/// The vehicle's loopback endpoints for one test.
#[derive(Debug, Clone)]
pub struct Endpoints {
    /// Address the vehicle listens on.
    pub host: String,
    /// TCP and UDP port the vehicle listens on.
    pub port: u16,
}

impl Endpoints {
    /// Fresh unique port on loopback.
    pub fn new() -> Self {
        Self {
            host: "127.0.0.1".into(),
            port: free_port(),
        }
    }
    /// `port` on `host` (e.g. the vehicle's address inside a test namespace).
    pub fn on(host: &str, port: u16) -> Self {
        Self {
            host: host.into(),
            port,
        }
    }
    /// `tcp/…` and `udp/…` locators of the vehicle.
    pub fn vehicle(&self) -> Vec<String> {
        vec![
            format!("tcp/{}:{}", self.host, self.port),
            format!("udp/{}:{}", self.host, self.port),
        ]
    }
}

impl Default for Endpoints {
    fn default() -> Self {
        Self::new()
    }
}

/// A child process killed when dropped, with its output in log files.
pub struct Proc {
    /// Name for messages.
    pub name: String,
    child: Child,
    /// The child's stdin when started with [`Proc::spawn_in_terminal`].
    pub stdin: Option<std::process::ChildStdin>,
    /// File receiving stdout.
    pub stdout_path: PathBuf,
    /// File receiving stderr.
    pub stderr_path: PathBuf,
    /// When it was started.
    pub started: Instant,
}

impl Proc {
    /// Starts `bin` with `args` in the repository root, output into `log_dir`.
    pub fn spawn(name: &str, bin: &Path, args: &[String], log_dir: &Path) -> anyhow::Result<Self> {
        Self::start(name, bin, args, log_dir, Stdio::null())
    }

    /// Starts `bin` inside a pseudo-terminal (util-linux `script`), so that
    /// raw-mode keyboard input can be typed into [`Proc::stdin`]. Everything
    /// the program prints (stdout and stderr) lands in `stdout_path`.
    pub fn spawn_in_terminal(name: &str, bin: &Path, args: &[String], log_dir: &Path) -> anyhow::Result<Self> {
        let cmd = std::iter::once(bin.display().to_string())
            .chain(args.iter().cloned())
            .map(|a| format!("'{}'", a.replace('\'', "'\\''")))
            .collect::<Vec<_>>()
            .join(" ");
        let script = PathBuf::from("/usr/bin/script");
        let args = ["-qfec".to_string(), cmd, "/dev/null".to_string()];
        let mut p = Self::start(name, &script, &args, log_dir, Stdio::piped())?;
        p.stdin = p.child.stdin.take();
        Ok(p)
    }

    /// Types `keys` into the terminal.
    pub fn type_keys(&mut self, keys: &str) -> anyhow::Result<()> {
        use std::io::Write;
        let stdin = self.stdin.as_mut().context("process has no terminal input")?;
        stdin.write_all(keys.as_bytes())?;
        stdin.flush()?;
        Ok(())
    }

    fn start(name: &str, bin: &Path, args: &[String], log_dir: &Path, stdin: Stdio) -> anyhow::Result<Self> {
        std::fs::create_dir_all(log_dir)?;
        let stdout_path = log_dir.join(format!("{name}.stdout"));
        let stderr_path = log_dir.join(format!("{name}.stderr"));
        let child = Command::new(bin)
            .args(args)
            .current_dir(repo_root())
            .env(
                "RUST_LOG",
                std::env::var("TANDEM_CHILD_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()),
            )
            .stdin(stdin)
            .stdout(std::fs::File::create(&stdout_path)?)
            .stderr(std::fs::File::create(&stderr_path)?)
            .spawn()
            .with_context(|| format!("starting {}", bin.display()))?;
        Ok(Self {
            name: name.to_owned(),
            child,
            stdin: None,
            stdout_path,
            stderr_path,
            started: Instant::now(),
        })
    }

    /// Process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// `kill -9`.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends SIGTERM (clean shutdown with a summary).
    pub fn terminate(&mut self) {
        let _ = Command::new("kill").arg("-TERM").arg(self.pid().to_string()).status();
    }

    /// `kill -INT` (Ctrl-C: a clean exit with its summary).
    pub fn interrupt(&mut self) {
        let _ = Command::new("kill").arg("-INT").arg(self.pid().to_string()).status();
    }

    /// Exit status if it exited.
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Waits up to `timeout` for the process to exit.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// Everything written to stdout so far.
    pub fn stdout(&self) -> String {
        std::fs::read_to_string(&self.stdout_path).unwrap_or_default()
    }

    /// Everything written to stderr so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// The `SUMMARY {json}` line printed at exit.
    pub fn summary(&self) -> Option<serde_json::Value> {
        self.stdout()
            .lines()
            .find_map(|l| l.trim_end().strip_prefix("SUMMARY "))
            .and_then(|j| serde_json::from_str(j).ok())
    }

    /// Waits until `needle` appears in stdout; returns the time since start.
    pub fn wait_for_stdout(&self, needle: &str, timeout: Duration) -> Option<Duration> {
        self.wait_for(&self.stdout_path, needle, timeout)
    }

    /// Waits until `needle` appears in stderr; returns the time since start.
    pub fn wait_for_log(&self, needle: &str, timeout: Duration) -> Option<Duration> {
        self.wait_for(&self.stderr_path, needle, timeout)
    }

    fn wait_for(&self, file: &Path, needle: &str, timeout: Duration) -> Option<Duration> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if std::fs::read_to_string(file).is_ok_and(|t| t.contains(needle)) {
                return Some(self.started.elapsed());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.try_wait().is_none() {
            self.kill9();
        }
    }
}

/// Directory for one test's process logs.
pub fn log_dir(test: &str) -> PathBuf {
    std::env::temp_dir()
        .join("tandem-e2e")
        .join(format!("{test}-{}", std::process::id()))
}

/// What the vehicle agent logs once it serves: its world, its point-cloud
/// map (a mapping drive at start by default, about 2 s on `track`) and its
/// Zenoh session are ready.
pub const VEHICLE_READY: &str = "vehicle agent running";

/// How long a vehicle may take to get ready.
const VEHICLE_READY_TIMEOUT: Duration = Duration::from_secs(120);

/// Returns `p` once it logged [`VEHICLE_READY`], exited, or took longer
/// than [`VEHICLE_READY_TIMEOUT`]: a tower started then meets a vehicle
/// that serves, as at a real desk (the tests' timelines start together).
fn when_ready(mut p: Proc) -> Proc {
    let deadline = Instant::now() + VEHICLE_READY_TIMEOUT;
    while Instant::now() < deadline && p.try_wait().is_none() {
        if p.wait_for_log(VEHICLE_READY, Duration::from_millis(50)).is_some() {
            break;
        }
    }
    p
}

/// Starts `vehicle run` on the simulated world, listening on `ep`, and
/// returns once it serves (or exited).
pub fn spawn_vehicle(ep: &Endpoints, vid: &str, extra: &[&str], logs: &Path) -> anyhow::Result<Proc> {
    Proc::spawn(vid, &bin_path("vehicle")?, &vehicle_args(ep, vid, extra), logs).map(when_ready)
}

/// Starts `vehicle run` inside the network namespace `ns`, and returns
/// once it serves (or exited).
pub fn spawn_vehicle_in(
    ns: &netem::netns::Netns,
    ep: &Endpoints,
    vid: &str,
    extra: &[&str],
    logs: &Path,
) -> anyhow::Result<Proc> {
    spawn_in(ns, vid, "vehicle", vehicle_args(ep, vid, extra), logs).map(when_ready)
}

/// Starts `tower run` inside the network namespace `ns`.
pub fn spawn_tower_in(
    ns: &netem::netns::Netns,
    ep: &Endpoints,
    tid: &str,
    extra: &[&str],
    logs: &Path,
) -> anyhow::Result<Proc> {
    spawn_in(ns, tid, "tower", tower_args(ep, tid, extra), logs)
}

/// Starts binary `bin` with `args` inside `ns` (`ip netns exec`, which execs it).
fn spawn_in(ns: &netem::netns::Netns, name: &str, bin: &str, args: Vec<String>, logs: &Path) -> anyhow::Result<Proc> {
    let mut a = ns.exec_prefix()[1..].to_vec();
    a.push(bin_path(bin)?.display().to_string());
    a.extend(args);
    Proc::spawn(name, Path::new("ip"), &a, logs)
}

fn vehicle_args(ep: &Endpoints, vid: &str, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "run".into(),
        "--config".into(),
        "config/vehicle.toml".into(),
        "--zenoh-config".into(),
        "config/zenoh/test.json5".into(),
        "--id".into(),
        vid.into(),
    ];
    for e in ep.vehicle() {
        args.push("--listen".into());
        args.push(e);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

/// Starts `tower run` connecting to the vehicle at `ep`.
pub fn spawn_tower(ep: &Endpoints, tid: &str, extra: &[&str], logs: &Path) -> anyhow::Result<Proc> {
    Proc::spawn(tid, &bin_path("tower")?, &tower_args(ep, tid, extra), logs)
}

/// Starts `tower run` in a pseudo-terminal, for keyboard driving.
pub fn spawn_tower_in_terminal(ep: &Endpoints, tid: &str, extra: &[&str], logs: &Path) -> anyhow::Result<Proc> {
    Proc::spawn_in_terminal(tid, &bin_path("tower")?, &tower_args(ep, tid, extra), logs)
}

fn tower_args(ep: &Endpoints, tid: &str, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "run".into(),
        "--config".into(),
        "config/tower.toml".into(),
        "--zenoh-config".into(),
        "config/zenoh/test.json5".into(),
        "--id".into(),
        tid.into(),
        // Media costs three encoders on the vehicle: only the media tests
        // (which pass `--set media.enabled=true` after this) ask for it.
        "--set".into(),
        "media.enabled=false".into(),
    ];
    for e in ep.vehicle() {
        args.push("--connect".into());
        args.push(e);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

/// The harness's own Zenoh peer, connected to the vehicle.
pub struct Client {
    /// The session.
    pub session: zenoh::Session,
}

impl Client {
    /// Opens a session connected to the vehicle at `ep`.
    pub async fn connect(ep: &Endpoints) -> anyhow::Result<Self> {
        let cfg = session::zenoh_config(&repo_root().join("config/zenoh/test.json5"), &[], &ep.vehicle())?;
        let session = zenoh::open(cfg).await.map_err(|e| anyhow!("{e}"))?;
        Ok(Self { session })
    }

    /// One status snapshot, or None within 1 s.
    pub async fn status(&self, vid: &str) -> Option<Status> {
        let replies = self
            .session
            .get(keys::status(vid).key)
            .timeout(Duration::from_secs(1))
            .await
            .ok()?;
        let reply = replies.recv_async().await.ok()?;
        let sample = reply.result().ok()?;
        codec::decode(
            &sample.payload().to_bytes(),
            Some(&session::encoding_str(sample.encoding())),
        )
        .ok()
    }

    /// Polls the status until `pred` holds, up to `timeout`.
    pub async fn wait_status(
        &self,
        vid: &str,
        timeout: Duration,
        pred: impl Fn(&Status) -> bool,
    ) -> anyhow::Result<Status> {
        let deadline = Instant::now() + timeout;
        let mut last = None;
        while Instant::now() < deadline {
            if let Some(s) = self.status(vid).await {
                if pred(&s) {
                    return Ok(s);
                }
                last = Some(s);
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        Err(anyhow!("condition not met within {timeout:?}; last status: {last:?}"))
    }

    /// Subscribes to the vehicle's state; samples arrive with their receipt time.
    pub async fn states(
        &self,
        vid: &str,
    ) -> anyhow::Result<tokio::sync::mpsc::UnboundedReceiver<(VehicleState, Instant)>> {
        self.subscribe(keys::state(vid).key).await
    }

    /// Subscribes to `key`; decoded samples arrive with their receipt time
    /// (undecodable ones are dropped).
    pub async fn subscribe<M: codec::WireMessage + Send + 'static>(
        &self,
        key: String,
    ) -> anyhow::Result<tokio::sync::mpsc::UnboundedReceiver<(M, Instant)>> {
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        self.session
            .declare_subscriber(key)
            .callback(move |s| {
                if let Ok(m) = codec::decode::<M>(&s.payload().to_bytes(), Some(&session::encoding_str(s.encoding()))) {
                    let _ = tx.send((m, Instant::now()));
                }
            })
            // Lives as long as the session.
            .background()
            .await
            .map_err(|e| anyhow!("{e}"))?;
        Ok(rx)
    }
}

/// Starts a vehicle on fresh ports and a harness client connected to it,
/// and waits until the vehicle answers its status queryable.
pub async fn vehicle_with_client(test: &str, vid: &str) -> anyhow::Result<(Endpoints, PathBuf, Proc, Client)> {
    vehicle_with_client_args(test, vid, &[]).await
}

/// [`vehicle_with_client`] with extra `vehicle run` arguments.
pub async fn vehicle_with_client_args(
    test: &str,
    vid: &str,
    extra: &[String],
) -> anyhow::Result<(Endpoints, PathBuf, Proc, Client)> {
    let ep = Endpoints::new();
    let logs = log_dir(test);
    let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
    let veh = spawn_vehicle(&ep, vid, &extra, &logs)?;
    let client = Client::connect(&ep).await?;
    client.wait_status(vid, Duration::from_secs(20), |_| true).await?;
    Ok((ep, logs, veh, client))
}

/// A rejection counter from a status snapshot.
pub fn rejected(s: &Status, reason: &str) -> u64 {
    s.diagnostics
        .as_ref()
        .and_then(|d| d.rejected_commands.iter().find(|c| c.name == reason))
        .map(|c| c.count)
        .unwrap_or(0)
}

/// A decode-error counter (`key:reason`) from a status snapshot.
pub fn decode_errors(s: &Status, name: &str) -> u64 {
    s.diagnostics
        .as_ref()
        .and_then(|d| d.decode_errors.iter().find(|c| c.name == name))
        .map(|c| c.count)
        .unwrap_or(0)
}
