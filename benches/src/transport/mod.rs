//! `tilt3d-bench transport`: iceoryx2 against a Unix-domain-socket baseline,
//! side by side in one run, between two real processes.
//!
//! For each placement (both processes on cpu0; parent cpu0 / child cpu1),
//! each payload ([`payload::Scan`] 864 B, [`payload::Tile`] ~29 KiB,
//! [`payload::Layer`] ~176 KiB) and each transport, the bench re-executes
//! itself as the child and runs a blocking ping-pong: the parent produces a
//! message, stamps it (CLOCK_MONOTONIC, the last write before sending) and
//! sends it; the child wakes, replies with a freshly produced message that
//! carries its receive stamp; the parent wakes and records the round trip
//! and both one-way times. Nobody spins (docs/iceoryx2-notes.md §2.2: two
//! spinning peers on one core took 8 ms per round trip).
//!
//! Transports:
//! - `iceoryx2`: the project's [`tilt3d_common::ipc`] producer and consumer:
//!   loan, produce in place, send, notify; the receiver sleeps in the
//!   listener and reads the sample in shared memory.
//! - `uds_serde`: a Unix stream socket with postcard-serialised serde
//!   structs, what a user would otherwise write.
//! - `uds_raw`: the same socket with the fixed-layout bytes, no serde: shows
//!   how much of the difference is serialisation and how much is copying.
//!
//! Rounds interleave the transports (rotating their order) so slow drifts of
//! the machine's load hit all of them alike; every round runs in a fresh
//! child. Every run uses its own iceoryx2 root path and prefix in a temp
//! dir, so runs never see each other.

pub mod link;
pub mod payload;

use std::os::fd::AsRawFd;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;
use tilt3d_common::ipc::Ipc;
use tilt3d_config::IpcConfig;

use crate::machine::MachineInfo;
use crate::stats::{Summary, ratio};
use link::{Budget, IoxLink, Link, Samples, UdsRawLink, UdsSerdeLink};
use payload::{Layer, Payload, Scan, Tile};

/// Which payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PayloadKind {
    /// ScanPacket, 864 B.
    Scan,
    /// GridTile, 100 × 100 cells, ~29 KiB.
    Tile,
    /// 300 × 300-cell map layer, ~176 KiB.
    Layer,
}

impl PayloadKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Scan => Scan::NAME,
            Self::Tile => Tile::NAME,
            Self::Layer => Layer::NAME,
        }
    }
}

/// Where the two processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Placement {
    /// Both pinned to cpu0.
    Same,
    /// Parent on cpu0, child on cpu1.
    Cross,
}

impl Placement {
    pub fn name(self) -> &'static str {
        match self {
            Self::Same => "same_core",
            Self::Cross => "cross_core",
        }
    }

    /// (parent cpu, child cpu).
    pub fn cpus(self) -> (usize, usize) {
        match self {
            Self::Same => (0, 0),
            Self::Cross => (0, 1),
        }
    }
}

/// The transport of one measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LinkKind {
    Iceoryx2,
    UdsSerde,
    UdsRaw,
}

impl LinkKind {
    pub const ALL: [LinkKind; 3] = [LinkKind::Iceoryx2, LinkKind::UdsSerde, LinkKind::UdsRaw];

    pub fn name(self) -> &'static str {
        match self {
            Self::Iceoryx2 => "iceoryx2",
            Self::UdsSerde => "uds_serde",
            Self::UdsRaw => "uds_raw",
        }
    }
}

/// `tilt3d-bench transport` options.
#[derive(Debug, Clone, Args)]
pub struct TransportArgs {
    /// Measured seconds per transport, payload and placement (split over the rounds).
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Rounds that interleave the transports.
    #[arg(long, default_value_t = 3)]
    pub rounds: u32,
    /// Round trips recorded at most per transport, payload and placement.
    #[arg(long, default_value_t = 200_000)]
    pub max_round_trips: usize,
    /// Payloads to run (repeatable); default all three.
    #[arg(long = "payload", value_enum)]
    pub payloads: Vec<PayloadKind>,
    /// Placements to run (repeatable); default both.
    #[arg(long = "placement", value_enum)]
    pub placements: Vec<Placement>,
    /// Write the JSON result here (default: <target>/tilt3d-bench/transport-<time>.json).
    #[arg(long)]
    pub json: Option<PathBuf>,
}

impl TransportArgs {
    /// Checks the ranges and fills the defaults of the lists.
    pub fn validated(mut self) -> Result<Self, String> {
        if !(self.seconds.is_finite() && (0.05..=600.0).contains(&self.seconds)) {
            return Err(format!("--seconds {} must be within 0.05..=600", self.seconds));
        }
        if !(1..=20).contains(&self.rounds) {
            return Err(format!("--rounds {} must be within 1..=20", self.rounds));
        }
        if self.seconds / f64::from(self.rounds) < 0.02 {
            return Err(format!(
                "--seconds {} over {} rounds leaves less than 20 ms per round",
                self.seconds, self.rounds
            ));
        }
        if !(100..=10_000_000).contains(&self.max_round_trips) {
            return Err(format!("--max-round-trips {} must be within 100..=10000000", self.max_round_trips));
        }
        if self.payloads.is_empty() {
            self.payloads = vec![PayloadKind::Scan, PayloadKind::Tile, PayloadKind::Layer];
        }
        if self.placements.is_empty() {
            self.placements = vec![Placement::Same, Placement::Cross];
        }
        self.payloads.dedup();
        self.placements.dedup();
        Ok(self)
    }
}

/// The hidden `transport-child` subcommand: the other end of one round.
#[derive(Debug, Clone, Args)]
pub struct ChildArgs {
    #[arg(long, value_enum)]
    pub link: LinkKind,
    #[arg(long, value_enum)]
    pub payload: PayloadKind,
    #[arg(long)]
    pub cpu: usize,
    /// Exit with an error after this long, whatever happens.
    #[arg(long)]
    pub max_seconds: f64,
    /// iceoryx2 root path and prefix of the run.
    #[arg(long)]
    pub root: Option<PathBuf>,
    #[arg(long)]
    pub prefix: Option<String>,
    /// iceoryx2: the parent's send service (our receive) and our send service.
    #[arg(long)]
    pub ping: Option<String>,
    #[arg(long)]
    pub pong: Option<String>,
    /// Unix socket to connect to.
    #[arg(long)]
    pub socket: Option<PathBuf>,
}

// ------------------------------------------------------------------- results

/// One transport's result for one payload and placement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkResult {
    pub link: &'static str,
    /// Bytes of one message on this transport.
    pub message_bytes: usize,
    pub round_trip: Summary,
    /// Both directions pooled.
    pub one_way: Summary,
}

/// iceoryx2 divided by a baseline (< 1: iceoryx2 is faster).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ratios {
    pub round_trip_p50: Option<f64>,
    pub round_trip_p99: Option<f64>,
    pub one_way_p50: Option<f64>,
    pub one_way_p99: Option<f64>,
}

impl Ratios {
    fn of(a: &LinkResult, b: &LinkResult) -> Self {
        Self {
            round_trip_p50: ratio(a.round_trip.p50_us, b.round_trip.p50_us),
            round_trip_p99: ratio(a.round_trip.p99_us, b.round_trip.p99_us),
            one_way_p50: ratio(a.one_way.p50_us, b.one_way.p50_us),
            one_way_p99: ratio(a.one_way.p99_us, b.one_way.p99_us),
        }
    }
}

/// One payload on one placement, every transport.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellResult {
    pub placement: &'static str,
    pub parent_cpu: usize,
    pub child_cpu: usize,
    pub payload: &'static str,
    pub links: Vec<LinkResult>,
    /// iceoryx2 / uds_serde: the ratio this bench exists for.
    pub ratio_iceoryx2_over_uds_serde: Option<Ratios>,
    pub ratio_iceoryx2_over_uds_raw: Option<Ratios>,
}

impl CellResult {
    /// Summarises the raw samples of every transport (sorting them).
    pub fn build(placement: Placement, payload: PayloadKind, measured: Vec<(LinkKind, usize, Samples)>) -> Self {
        let (parent_cpu, child_cpu) = placement.cpus();
        let links: Vec<LinkResult> = measured
            .into_iter()
            .map(|(kind, bytes, mut s)| LinkResult {
                link: kind.name(),
                message_bytes: bytes,
                round_trip: Summary::from_samples(&mut s.round_trip_ns),
                one_way: Summary::from_samples(&mut s.one_way_ns),
            })
            .collect();
        let find = |k: LinkKind| links.iter().find(|l| l.link == k.name() && l.round_trip.count > 0);
        let ice = find(LinkKind::Iceoryx2);
        let vs = |k| ice.zip(find(k)).map(|(a, b)| Ratios::of(a, b));
        Self {
            placement: placement.name(),
            parent_cpu,
            child_cpu,
            payload: payload.name(),
            ratio_iceoryx2_over_uds_serde: vs(LinkKind::UdsSerde),
            ratio_iceoryx2_over_uds_raw: vs(LinkKind::UdsRaw),
            links,
        }
    }
}

/// Settings of a run, as recorded in its JSON.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    pub seconds_per_measurement: f64,
    pub rounds: u32,
    pub max_round_trips: usize,
    pub warmup_round_trips_per_round: usize,
    pub iceoryx2: &'static str,
    pub serde_format: &'static str,
    pub wake_up: &'static str,
    pub one_way_definition: &'static str,
}

/// The whole transport run.
#[derive(Debug, Clone, Serialize)]
pub struct TransportReport {
    pub bench: &'static str,
    pub machine: MachineInfo,
    pub settings: Settings,
    pub results: Vec<CellResult>,
    /// Placements or payloads that could not run, and why.
    pub skipped: Vec<String>,
}

fn fmt_opt(r: Option<f64>) -> String {
    r.map(|v| format!("{v}")).unwrap_or_else(|| "-".into())
}

/// The console table of a report.
pub fn format_table(r: &TransportReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "transport: blocking ping-pong between two processes, event-driven wake-ups on both sides\n\
         iceoryx2 {} (publish_with in place + notify, listener.timed_wait) vs Unix stream socket ({} serde | raw bytes)\n{}",
        r.settings.iceoryx2,
        r.settings.serde_format,
        r.machine.line()
    );
    let _ = writeln!(
        s,
        "{:<11}{:<13}{:<10}{:>8}{:>9} | {:^40} | {:^40}",
        "", "", "", "", "", "round trip µs", "one way µs"
    );
    let _ = writeln!(
        s,
        "{:<11}{:<13}{:<10}{:>8}{:>9} | {:>10}{:>10}{:>10}{:>10} | {:>10}{:>10}{:>10}{:>10}",
        "placement", "payload", "link", "bytes", "n", "p50", "p99", "p99.9", "max", "p50", "p99", "p99.9", "max"
    );
    for c in &r.results {
        for (i, l) in c.links.iter().enumerate() {
            let (pl, pa) = if i == 0 { (c.placement, c.payload) } else { ("", "") };
            let _ = writeln!(
                s,
                "{:<11}{:<13}{:<10}{:>8}{:>9} | {:>10.2}{:>10.2}{:>10.2}{:>10.2} | {:>10.2}{:>10.2}{:>10.2}{:>10.2}",
                pl,
                pa,
                l.link,
                l.message_bytes,
                l.round_trip.count,
                l.round_trip.p50_us,
                l.round_trip.p99_us,
                l.round_trip.p999_us,
                l.round_trip.max_us,
                l.one_way.p50_us,
                l.one_way.p99_us,
                l.one_way.p999_us,
                l.one_way.max_us
            );
        }
        for (name, rat) in
            [("uds_serde", &c.ratio_iceoryx2_over_uds_serde), ("uds_raw", &c.ratio_iceoryx2_over_uds_raw)]
        {
            if let Some(x) = rat {
                let _ = writeln!(
                    s,
                    "{:<24}iceoryx2/{name:<9}: round trip p50 {} p99 {}, one way p50 {} p99 {}",
                    "",
                    fmt_opt(x.round_trip_p50),
                    fmt_opt(x.round_trip_p99),
                    fmt_opt(x.one_way_p50),
                    fmt_opt(x.one_way_p99)
                );
            }
        }
    }
    for k in &r.skipped {
        let _ = writeln!(s, "skipped: {k}");
    }
    s
}

// ---------------------------------------------------------------- the parent

/// Round trips run before recording, per round.
const WARMUP_ROUND_TRIPS: usize = 200;
/// Longest wait for one reply: far beyond any sane round trip, short enough
/// that a dead child ends the run quickly.
const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// Time for a child to start, connect and answer the handshake.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// Run-wide state: the temp dir holding the iceoryx2 root and the sockets,
/// and the parent's node.
struct Run {
    // Declared before `dir`: the node and its resources go before the directory.
    ipc: Ipc,
    ipc_cfg: IpcConfig,
    dir: tempfile::TempDir,
    next_id: u32,
}

/// Pins the calling process to `cpu` with the project's real-time helper
/// (affinity only: no SCHED_FIFO, no mlockall).
pub fn pin_self_to(cpu: usize) -> Result<()> {
    let cfg = tilt3d_config::RealtimeConfig {
        enabled: true,
        cpus: [("bench".to_string(), vec![cpu])].into_iter().collect(),
        fifo_priority: Default::default(),
        policy: Default::default(),
        lock_memory: false,
    };
    let out = tilt3d_common::realtime::apply("bench", &cfg);
    if out.pinned_to != [cpu] {
        bail!("cannot pin to cpu{cpu} (sched_setaffinity failed)");
    }
    Ok(())
}

fn spawn_child(args: &[String]) -> Result<Child> {
    let exe = std::env::current_exe().context("locating the bench binary to run the child")?;
    Command::new(&exe)
        .arg("transport-child")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting the child {}", exe.display()))
}

/// Waits for the child to exit; kills it (ours, by its handle) after `timeout`.
fn finish_child(mut child: Child, timeout: Duration) -> Result<()> {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait()? {
            if !status.success() {
                bail!("the child exited with {status}");
            }
            return Ok(());
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            bail!("the child did not exit within {:.1} s and was killed", timeout.as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Accepts one connection, waiting at most `timeout` (poll, then accept).
fn accept_within(listener: &UnixListener, timeout: Duration) -> Result<UnixStream> {
    let mut pfd = libc::pollfd { fd: listener.as_raw_fd(), events: libc::POLLIN, revents: 0 };
    // SAFETY: one valid pollfd for the duration of the call.
    let n = unsafe { libc::poll(&mut pfd, 1, timeout.as_millis().min(i32::MAX as u128) as i32) };
    if n <= 0 {
        bail!("the child did not connect to the socket within {:.1} s", timeout.as_secs_f64());
    }
    Ok(listener.accept().context("accepting the child's connection")?.0)
}

fn common_child_args(kind: LinkKind, payload: PayloadKind, cpu: usize, max_seconds: f64) -> Vec<String> {
    vec![
        "--link".into(),
        kind.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default(),
        "--payload".into(),
        payload.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default(),
        "--cpu".into(),
        cpu.to_string(),
        "--max-seconds".into(),
        format!("{max_seconds:.1}"),
    ]
}

/// One round of one transport: a fresh child, handshake, measurement, stop.
/// Returns the bytes per message.
fn run_round<P: Payload>(
    run: &mut Run,
    kind: LinkKind,
    payload: PayloadKind,
    child_cpu: usize,
    budget: &Budget,
    samples: &mut Samples,
) -> Result<usize> {
    let id = run.next_id;
    run.next_id += 1;
    let child_max_s = budget.duration.as_secs_f64() + 30.0;
    let mut args = common_child_args(kind, payload, child_cpu, child_max_s);
    let (mut link, child): (Box<dyn Link>, Child) = match kind {
        LinkKind::Iceoryx2 => {
            let ping = format!("tilt3d-bench/{}/{id}/ping", P::NAME);
            let pong = format!("tilt3d-bench/{}/{id}/pong", P::NAME);
            // Ports first, so the child opens services that already exist.
            let link = IoxLink::<P>::new(&run.ipc, &ping, &pong)?;
            args.extend([
                "--root".into(),
                run.ipc_cfg.root_path.display().to_string(),
                "--prefix".into(),
                run.ipc_cfg.prefix.clone(),
                "--ping".into(),
                ping,
                "--pong".into(),
                pong,
            ]);
            (Box::new(link), spawn_child(&args)?)
        }
        LinkKind::UdsSerde | LinkKind::UdsRaw => {
            let path = run.dir.path().join(format!("{id}.sock"));
            let listener = UnixListener::bind(&path).with_context(|| format!("binding {}", path.display()))?;
            args.extend(["--socket".into(), path.display().to_string()]);
            let child = spawn_child(&args)?;
            let stream = match accept_within(&listener, CONNECT_TIMEOUT) {
                Ok(s) => s,
                Err(e) => {
                    let _ = finish_child(child, Duration::from_secs(1));
                    return Err(e);
                }
            };
            let link: Box<dyn Link> = if kind == LinkKind::UdsSerde {
                Box::new(UdsSerdeLink::<P>::new(stream))
            } else {
                Box::new(UdsRawLink::<P>::new(stream))
            };
            (link, child)
        }
    };
    let measured =
        link::connect(link.as_mut(), CONNECT_TIMEOUT).and_then(|_| link::drive(link.as_mut(), budget, samples));
    let bytes = link.message_bytes();
    drop(link);
    let finished = finish_child(child, Duration::from_secs(10));
    measured.with_context(|| format!("{} {} round {id}", kind.name(), P::NAME))?;
    finished.with_context(|| format!("{} {} round {id}", kind.name(), P::NAME))?;
    Ok(bytes)
}

fn run_round_dyn(
    run: &mut Run,
    kind: LinkKind,
    payload: PayloadKind,
    child_cpu: usize,
    budget: &Budget,
    samples: &mut Samples,
) -> Result<usize> {
    match payload {
        PayloadKind::Scan => run_round::<Scan>(run, kind, payload, child_cpu, budget, samples),
        PayloadKind::Tile => run_round::<Tile>(run, kind, payload, child_cpu, budget, samples),
        PayloadKind::Layer => run_round::<Layer>(run, kind, payload, child_cpu, budget, samples),
    }
}

/// The per-run iceoryx2 group: a root path inside `dir` and a prefix with
/// this process's id.
pub fn run_ipc_config(dir: &Path) -> IpcConfig {
    IpcConfig {
        root_path: dir.join("iox2"),
        prefix: format!("{}{}_", crate::shm::RUN_PREFIX, std::process::id()),
        ..IpcConfig::default()
    }
}

/// Every placement × payload × transport, rounds interleaved.
fn measure_all(args: &TransportArgs, machine: &MachineInfo, run: &mut Run) -> Result<(Vec<CellResult>, Vec<String>)> {
    let per_round = Duration::from_secs_f64(args.seconds / f64::from(args.rounds));
    let budget = Budget {
        duration: per_round,
        max_round_trips: (args.max_round_trips / args.rounds as usize).max(1),
        warmup_round_trips: WARMUP_ROUND_TRIPS,
        reply_timeout: REPLY_TIMEOUT,
    };
    let mut results = Vec::new();
    let mut skipped = Vec::new();
    for &placement in &args.placements {
        let (parent_cpu, child_cpu) = placement.cpus();
        if child_cpu.max(parent_cpu) >= machine.nproc {
            skipped.push(format!(
                "{}: needs cpu{child_cpu}, this machine has {} CPU(s)",
                placement.name(),
                machine.nproc
            ));
            continue;
        }
        pin_self_to(parent_cpu)?;
        for &payload in &args.payloads {
            let mut measured: Vec<(LinkKind, usize, Samples)> = LinkKind::ALL
                .iter()
                .map(|&k| (k, 0, Samples::with_capacity(budget.max_round_trips * args.rounds as usize)))
                .collect();
            for round in 0..args.rounds as usize {
                for i in 0..measured.len() {
                    // Rotate the order per round: no transport always goes first.
                    let slot = (i + round) % measured.len();
                    let (kind, bytes, samples) = &mut measured[slot];
                    tracing::info!(
                        placement = placement.name(),
                        payload = payload.name(),
                        link = kind.name(),
                        "round {}/{}",
                        round + 1,
                        args.rounds
                    );
                    *bytes = run_round_dyn(run, *kind, payload, child_cpu, &budget, samples)?;
                }
            }
            results.push(CellResult::build(placement, payload, measured));
        }
    }
    Ok((results, skipped))
}

/// Runs the whole transport bench.
pub fn run(args: &TransportArgs) -> Result<TransportReport> {
    let machine = MachineInfo::detect();
    let dir = tempfile::Builder::new().prefix("tilt3d-bench-").tempdir().context("creating the run's temp dir")?;
    let ipc_cfg = run_ipc_config(dir.path());
    std::fs::create_dir_all(&ipc_cfg.root_path)?;
    let ipc = Ipc::new("bench-parent", &ipc_cfg)?;
    let prefix = ipc_cfg.prefix.clone();
    let mut run = Run { ipc, ipc_cfg, dir, next_id: 0 };
    let measured = measure_all(args, &machine, &mut run);
    drop(run);
    crate::shm::remove_run_shm(&prefix);
    let (results, skipped) = measured?;

    Ok(TransportReport {
        bench: "transport",
        machine,
        settings: Settings {
            seconds_per_measurement: args.seconds,
            rounds: args.rounds,
            max_round_trips: args.max_round_trips,
            warmup_round_trips_per_round: WARMUP_ROUND_TRIPS,
            iceoryx2: "0.10.0",
            serde_format: "postcard 1",
            wake_up: "iceoryx2: notifier.notify() -> listener.timed_wait; sockets: blocking read",
            one_way_definition: "sender's stamp after producing the message -> receiver holds a usable message \
                                 (iceoryx2: sample in place; uds_serde: read + decode; uds_raw: read)",
        },
        results,
        skipped,
    })
}

// ----------------------------------------------------------------- the child

fn serve_as<P: Payload>(args: &ChildArgs) -> Result<u64> {
    let max = Duration::from_secs_f64(args.max_seconds.clamp(1.0, 3600.0));
    let idle = Duration::from_secs(10);
    match args.link {
        LinkKind::Iceoryx2 => {
            let (Some(root), Some(prefix), Some(ping), Some(pong)) = (&args.root, &args.prefix, &args.ping, &args.pong)
            else {
                bail!("the iceoryx2 child needs --root, --prefix, --ping and --pong");
            };
            let cfg = IpcConfig { root_path: root.clone(), prefix: prefix.clone(), ..IpcConfig::default() };
            let ipc = Ipc::new("bench-child", &cfg)?;
            // The child sends on the parent's receive service and vice versa.
            let mut link = IoxLink::<P>::new(&ipc, pong, ping)?;
            link::serve(&mut link, max, idle)
        }
        LinkKind::UdsSerde | LinkKind::UdsRaw => {
            let Some(path) = &args.socket else { bail!("the socket child needs --socket") };
            let stream = UnixStream::connect(path).with_context(|| format!("connecting to {}", path.display()))?;
            if args.link == LinkKind::UdsSerde {
                link::serve(&mut UdsSerdeLink::<P>::new(stream), max, idle)
            } else {
                link::serve(&mut UdsRawLink::<P>::new(stream), max, idle)
            }
        }
    }
}

/// The child's main: pin, connect, echo until told to stop.
pub fn child_main(args: &ChildArgs) -> Result<()> {
    pin_self_to(args.cpu)?;
    match args.payload {
        PayloadKind::Scan => serve_as::<Scan>(args),
        PayloadKind::Tile => serve_as::<Tile>(args),
        PayloadKind::Layer => serve_as::<Layer>(args),
    }
    .with_context(|| format!("transport child ({} {})", args.link.name(), args.payload.name()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> TransportArgs {
        TransportArgs {
            seconds: 2.0,
            rounds: 3,
            max_round_trips: 1000,
            payloads: vec![],
            placements: vec![],
            json: None,
        }
    }

    #[test]
    fn defaults_fill_the_lists() {
        let a = args().validated().unwrap();
        assert_eq!(a.payloads, [PayloadKind::Scan, PayloadKind::Tile, PayloadKind::Layer]);
        assert_eq!(a.placements, [Placement::Same, Placement::Cross]);
    }

    #[test]
    fn bad_arguments_are_named() {
        let e = TransportArgs { seconds: f64::NAN, ..args() }.validated().unwrap_err();
        assert!(e.contains("--seconds"), "{e}");
        let e = TransportArgs { seconds: 0.0, ..args() }.validated().unwrap_err();
        assert!(e.contains("--seconds"), "{e}");
        let e = TransportArgs { rounds: 0, ..args() }.validated().unwrap_err();
        assert!(e.contains("--rounds"), "{e}");
        let e = TransportArgs { seconds: 0.1, rounds: 10, ..args() }.validated().unwrap_err();
        assert!(e.contains("20 ms per round"), "{e}");
        let e = TransportArgs { max_round_trips: 5, ..args() }.validated().unwrap_err();
        assert!(e.contains("--max-round-trips"), "{e}");
    }

    fn samples(rtt_us: &[u64], ow_us: &[u64]) -> Samples {
        Samples {
            round_trip_ns: rtt_us.iter().map(|u| u * 1000).collect(),
            one_way_ns: ow_us.iter().map(|u| u * 1000).collect(),
        }
    }

    #[test]
    fn cell_result_computes_the_ratios_against_both_baselines() {
        let c = CellResult::build(
            Placement::Cross,
            PayloadKind::Tile,
            vec![
                (LinkKind::Iceoryx2, 30_056, samples(&[10, 10, 10, 40], &[5, 5, 5, 20])),
                (LinkKind::UdsSerde, 20_123, samples(&[20, 20, 20, 80], &[10, 10, 10, 40])),
                (LinkKind::UdsRaw, 30_056, samples(&[5, 5, 5, 10], &[2, 2, 2, 5])),
            ],
        );
        assert_eq!((c.parent_cpu, c.child_cpu), (0, 1));
        assert_eq!(c.payload, "grid_tile");
        let serde = c.ratio_iceoryx2_over_uds_serde.unwrap();
        assert_eq!(serde.round_trip_p50, Some(0.5));
        assert_eq!(serde.round_trip_p99, Some(0.5));
        assert_eq!(serde.one_way_p50, Some(0.5));
        let raw = c.ratio_iceoryx2_over_uds_raw.unwrap();
        assert_eq!(raw.round_trip_p50, Some(2.0));
        assert_eq!(raw.round_trip_p99, Some(4.0));
        assert_eq!(raw.one_way_p50, Some(2.5));

        let j = serde_json::to_value(&c).unwrap();
        assert_eq!(j["placement"], "cross_core");
        assert_eq!(j["links"][1]["link"], "uds_serde");
        assert_eq!(j["links"][1]["message_bytes"], 20_123);
        assert_eq!(j["links"][0]["round_trip"]["p50_us"], 10.0);
        assert_eq!(j["ratio_iceoryx2_over_uds_serde"]["round_trip_p50"], 0.5);
    }

    #[test]
    fn a_transport_without_samples_gives_no_ratio() {
        let c = CellResult::build(
            Placement::Same,
            PayloadKind::Scan,
            vec![(LinkKind::Iceoryx2, 864, samples(&[10], &[5, 5])), (LinkKind::UdsSerde, 0, Samples::default())],
        );
        assert!(c.ratio_iceoryx2_over_uds_serde.is_none());
        assert!(c.ratio_iceoryx2_over_uds_raw.is_none());
    }

    #[test]
    fn child_arguments_parse_back() {
        #[derive(clap::Parser)]
        struct P {
            #[command(flatten)]
            a: ChildArgs,
        }
        let mut argv = vec!["x".to_string()];
        argv.extend(common_child_args(LinkKind::UdsSerde, PayloadKind::Layer, 1, 32.0));
        argv.extend(["--socket".into(), "/tmp/s".into()]);
        let p = <P as clap::Parser>::try_parse_from(argv).unwrap();
        assert_eq!(p.a.link, LinkKind::UdsSerde);
        assert_eq!(p.a.payload, PayloadKind::Layer);
        assert_eq!(p.a.cpu, 1);
        assert_eq!(p.a.max_seconds, 32.0);
    }

    #[test]
    fn table_names_every_link_and_ratio() {
        let report = TransportReport {
            bench: "transport",
            machine: MachineInfo { nproc: 2, cpu_model: "X".into(), kernel: "6.1".into(), loadavg: [0.0; 3] },
            settings: Settings {
                seconds_per_measurement: 1.0,
                rounds: 1,
                max_round_trips: 100,
                warmup_round_trips_per_round: 1,
                iceoryx2: "0.10.0",
                serde_format: "postcard 1",
                wake_up: "",
                one_way_definition: "",
            },
            results: vec![CellResult::build(
                Placement::Same,
                PayloadKind::Scan,
                vec![
                    (LinkKind::Iceoryx2, 864, samples(&[9], &[4, 5])),
                    (LinkKind::UdsSerde, 740, samples(&[6], &[3, 3])),
                ],
            )],
            skipped: vec!["cross_core: needs cpu1".into()],
        };
        let t = format_table(&report);
        assert!(t.contains("same_core") && t.contains("scan_packet"), "{t}");
        assert!(t.contains("iceoryx2/uds_serde") && t.contains("round trip p50 1.5 "), "{t}");
        assert!(t.contains("skipped: cross_core"), "{t}");
    }
}
