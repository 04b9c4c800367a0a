//! `dpx-edge bench-ipc`: a control loop at a fixed rate against a served
//! bundle, reporting what the shared-memory round trip adds to the decision
//! (round trip minus the server's compute time), lost and late answers, and a
//! Unix-domain-socket round trip of the same payload sizes in the same loop,
//! to another process, as the baseline.

use anyhow::{bail, Context, Result};
use dpx_edge::bundle::{Bundle, EdgeBackend};
use dpx_edge::ipc::{monotonic_ns, Client, ConnectError, IceoryxError, RequestError, Wait};
use dpx_edge::kernel::Isa;
use dpx_host::affinity::pin_current_thread;
use dpx_host::StopOnDrop;
use dpx_shared::wire::{DecisionRequest, DecisionResponse, Selection, Status};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::ffi::OsString;
use std::io::{BufRead, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct Args {
    /// Bundle folder to serve.
    #[arg(long)]
    bundle: PathBuf,
    /// Control loop rate, periods per second (above 0, at most 100000).
    #[arg(long, default_value_t = 1000.0, value_parser = rate)]
    rate: f64,
    /// How long the loop runs, in seconds (above 0).
    #[arg(long, default_value_t = 60.0, value_parser = dpx_host::numbers::positive)]
    seconds: f64,
    /// Candidates per decision (0: the bundle's default); with --fit, the
    /// most.
    #[arg(long, default_value_t = 0)]
    n: u32,
    /// Ask for the most candidates, up to --n, whose decision fits the
    /// period, instead of --n exactly (the report counts the N used).
    #[arg(long)]
    fit: bool,
    /// Backend of the served bundle.
    #[arg(long, value_enum, default_value_t = EdgeBackend::NativeInt8)]
    backend: EdgeBackend,
    /// How the server and the loop wait for each other (see `serve --wait`);
    /// `spin` keeps two cores busy.
    #[arg(long, value_enum, default_value_t = Wait::Block)]
    wait: Wait,
    /// Pin the server's serving thread to this CPU.
    #[arg(long)]
    server_cpu: Option<usize>,
    /// Pin the control loop to this CPU.
    #[arg(long)]
    loop_cpu: Option<usize>,
    /// Run the control loop, the server and the socket's echo peer under
    /// SCHED_FIFO at this priority (1-99; see `serve --realtime`).
    #[arg(long, value_name = "PRIORITY", value_parser = dpx_host::realtime::parse_priority)]
    realtime: Option<u8>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// The fastest loop `--rate` takes: a period of 10 us, well under one round
/// trip, so that every faster rate is a typing error.
const MAX_RATE_HZ: f64 = 100_000.0;

fn rate(s: &str) -> Result<f64, String> {
    let v = dpx_host::numbers::positive(s)?;
    if v <= MAX_RATE_HZ {
        Ok(v)
    } else {
        Err(format!("must be at most {MAX_RATE_HZ} Hz, got {v}"))
    }
}

pub fn command(a: &Args) -> Result<()> {
    let b = Bundle::load(&a.bundle)
        .with_context(|| format!("loading bundle {}", a.bundle.display()))?;
    let id = std::process::id();
    let service = format!("dpx-bench-ipc-{id}");
    let dir = std::env::temp_dir().join(format!("dpx-bench-ipc-{id}"));
    std::fs::create_dir_all(&dir)?;
    let sock = dir.join("echo.sock");
    let backend = a.backend.name();
    let mut args: Vec<OsString> = ["serve", "--service", &service, "--backend", backend]
        .iter()
        .map(|s| s.into())
        .collect();
    args.extend(["--bundle".into(), a.bundle.clone().into()]);
    args.extend(["--wait".into(), a.wait.name().into()]);
    if let Some(cpu) = a.server_cpu {
        args.extend(["--cpu".into(), cpu.to_string().into()]);
    }
    if let Some(priority) = a.realtime {
        args.extend(["--realtime".into(), priority.to_string().into()]);
    }
    let _server = start(&args, "serving", true)?;
    let mut echo: Vec<OsString> = vec!["uds-echo".into(), "--path".into(), sock.clone().into()];
    if let Some(priority) = a.realtime {
        echo.extend(["--realtime".into(), priority.to_string().into()]);
    }
    let _echo = start(&echo, "listening", false)?;
    // After starting the echo process, which would inherit it.
    if let Some(cpu) = a.loop_cpu {
        pin_current_thread(cpu).with_context(|| format!("pinning the loop to CPU {cpu}"))?;
    }
    if let Some(priority) = a.realtime {
        dpx_host::realtime::run_fifo(priority).context("--realtime")?;
    }
    let norm = &b.manifest.normalization;
    let bar = indicatif::ProgressBar::new(a.seconds.ceil() as u64);
    let settings = LoopSettings {
        rate_hz: a.rate,
        seconds: a.seconds,
        n: a.n,
        fit: a.fit,
        wait: a.wait,
    };
    let report = run(
        &service,
        &sock,
        settings,
        (&norm.obs_mean, &norm.goal_mean),
        || bar.inc(1),
    );
    bar.finish_and_clear();
    std::fs::remove_dir_all(&dir).ok();
    let r = IpcBenchReport {
        realtime: a.realtime,
        // The server inherits DPX_KERNEL, so it runs the path this process
        // would.
        kernel: match a.backend {
            EdgeBackend::NativeF32 | EdgeBackend::NativeInt8 => Some(Isa::detect().kind().name()),
            EdgeBackend::TractF32 | EdgeBackend::TractInt8 => None,
        },
        ..report?
    };
    if a.json {
        return Ok(dpx_host::exit::println(&serde_json::to_string_pretty(&r)?)?);
    }
    let row = |name: &str, p: &Percentiles| {
        format!(
            "{name:<28} {:>9.1} {:>9.1} {:>9.1} {:>9.1}\n",
            p.p50, p.p99, p.p999, p.max
        )
    };
    let mut t = format!(
        "{} Hz, {} requests ({backend}, N {}{}, {}{}): {} lost, {} late ({} very late), {} refused\n",
        r.rate_hz,
        r.sent,
        r.n,
        if r.fit { " at most" } else { "" },
        r.wait,
        match r.realtime {
            Some(p) => format!(", SCHED_FIFO {p}"),
            None => String::new(),
        },
        r.lost,
        r.late,
        r.very_late,
        r.refused
    );
    if r.refused > 0 {
        let by: Vec<String> = r
            .refused_by_status
            .iter()
            .map(|(s, k)| format!("{s}: {k}"))
            .collect();
        t += &format!("refused by status: {}\n", by.join(", "));
    }
    let used: Vec<String> = r.n_used.iter().map(|(n, k)| format!("{n}: {k}")).collect();
    t += &format!("N used (N: answers): {}\n", used.join(", "));
    t += &format!(
        "{:<28} {:>9} {:>9} {:>9} {:>9}\n",
        "us", "p50", "p99", "p99.9", "max"
    );
    t += &row("iceoryx2 overhead", &r.overhead_us);
    t += &row("unix socket round trip", &r.uds_us);
    t += &row("server compute", &r.compute_us);
    t += &row("loop woke late by", &r.wake_late_us);
    t += &format!(
        "{} periods the loop itself woke more than a period late\n",
        r.stalls
    );
    Ok(dpx_host::exit::print(&t)?)
}

/// Starts this binary with `args` and waits for a stdout or stderr line
/// containing `ready`.
fn start(args: &[OsString], ready: &str, from_stderr: bool) -> Result<StopOnDrop> {
    let mut cmd = std::process::Command::new(std::env::current_exe()?);
    cmd.args(args);
    if from_stderr {
        cmd.stdout(Stdio::null()).stderr(Stdio::piped());
    } else {
        cmd.stdout(Stdio::piped()).stderr(Stdio::null());
    }
    let mut child = StopOnDrop::spawn(&mut cmd)?;
    let out: Box<dyn Read + Send> = if from_stderr {
        Box::new(child.stderr.take().context("child stderr")?)
    } else {
        Box::new(child.stdout.take().context("child stdout")?)
    };
    let mut lines = std::io::BufReader::new(out);
    let mut line = String::new();
    let mut said = String::new();
    while !line.contains(ready) {
        line.clear();
        if lines.read_line(&mut line)? == 0 {
            bail!("dpx-edge {:?} exited before it was ready: {said}", args);
        }
        said += &line;
    }
    // Keep draining, so that the child never writes into a closed pipe.
    std::thread::spawn(move || std::io::copy(&mut lines, &mut std::io::sink()));
    Ok(child)
}

/// Percentiles of one latency, in microseconds.
#[derive(Debug, Clone, Serialize)]
struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

impl Percentiles {
    fn of(h: &Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1000.0;
        Self {
            p50: us(h.value_at_quantile(0.5)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            max: us(h.max()),
        }
    }
}

/// What `bench-ipc --json` prints.
#[derive(Debug, Clone, Serialize)]
struct IpcBenchReport {
    /// The command that ran.
    pub command: String,
    /// The CPU the loop and the server ran on ([`dpx_host::machine::cpu`]).
    pub cpu: String,
    /// Loop rate.
    pub rate_hz: f64,
    /// Requests sent.
    pub sent: u64,
    /// Requests never answered: no answer within [`LOST_AFTER`].
    pub lost: u64,
    /// Requests answered after their period.
    pub late: u64,
    /// Of the late ones, those answered more than ten periods after they
    /// were sent: too late for any control loop to use.
    pub very_late: u64,
    /// Requests answered with a status other than Ok or Late (such as
    /// WouldMiss: the decision does not fit the period at this N).
    pub refused: u64,
    /// The refused ones by status (`WouldMiss`, `DeadlinePassed`: the
    /// request reached the server after its deadline, ...).
    pub refused_by_status: std::collections::BTreeMap<String, u64>,
    /// Candidates per decision asked for (the bundle's default when the
    /// loop asked for 0: the largest N answered), or with `fit` the most.
    pub n: u32,
    /// Whether the loop asked for the most candidates that fit the period.
    pub fit: bool,
    /// How many answers with an action used each N.
    pub n_used: std::collections::BTreeMap<u32, u64>,
    /// How the server and the loop waited (`block` or `spin`).
    pub wait: &'static str,
    /// The SCHED_FIFO priority the loop, the server and the echo peer ran
    /// at, if any.
    pub realtime: Option<u8>,
    /// The kernel path of a native backend (`avx512vnni`, `avx2`, ...).
    pub kernel: Option<&'static str>,
    /// Round trip minus the server's compute time.
    pub overhead_us: Percentiles,
    /// The server's compute time.
    pub compute_us: Percentiles,
    /// Unix-domain-socket round trip of a request-sized message and a
    /// response-sized answer.
    pub uds_us: Percentiles,
    /// How late the loop itself woke up for its periods: the machine's
    /// scheduling, which no IPC can do better than.
    pub wake_late_us: Percentiles,
    /// Periods for which the loop woke up more than a period late.
    pub stalls: u64,
}

/// How long the loop waits for an answer before it counts the request as
/// lost. Far longer than any period, so that an answer held up by the
/// machine (this VM stops its CPUs for up to about 0.1 s) counts as late,
/// and lost means what it says: the answer never came.
const LOST_AFTER: Duration = Duration::from_secs(1);

const REQUEST: usize = core::mem::size_of::<DecisionRequest>();
const RESPONSE: usize = core::mem::size_of::<DecisionResponse>();

/// Answers every request-sized message on `path` with a response-sized one,
/// until the peer closes; prints `listening` once bound. Runs under
/// SCHED_FIFO at `realtime`, if given, so that the socket's round trip is
/// timed under the same scheduling as the decision's.
pub fn uds_echo(path: &Path, realtime: Option<u8>) -> std::io::Result<()> {
    if let Some(priority) = realtime {
        dpx_host::realtime::run_fifo(priority)?;
    }
    let listener = UnixListener::bind(path)?;
    println!("listening");
    std::io::stdout().flush()?;
    let (mut s, _) = listener.accept()?;
    let (mut req, resp) = ([0u8; REQUEST], [0u8; RESPONSE]);
    while s.read_exact(&mut req).is_ok() {
        s.write_all(&resp)?;
    }
    Ok(())
}

/// The control loop `run` times.
#[derive(Debug, Clone, Copy)]
struct LoopSettings {
    /// Periods per second.
    pub rate_hz: f64,
    /// How long it runs.
    pub seconds: f64,
    /// Candidates per decision (0: the bundle's default).
    pub n: u32,
    /// Whether to ask for the most candidates, up to `n`, that fit.
    pub fit: bool,
    /// How it waits for each answer.
    pub wait: Wait,
}

/// Why [`run`] stopped.
#[derive(Debug, thiserror::Error)]
enum BenchIpcError {
    /// The decision service did not answer the connection.
    #[error(transparent)]
    Connect(#[from] ConnectError),
    /// iceoryx2 refused a request.
    #[error(transparent)]
    Iceoryx(#[from] IceoryxError),
    /// The echo socket failed.
    #[error("echo socket: {0}")]
    Io(#[from] std::io::Error),
    /// The observation or goal is wider than the wire.
    #[error("observation or goal too wide for the wire")]
    TooWide,
}

/// Runs the loop `settings` describe against the decision service `service`
/// and the echo socket `uds`; `obs` and `goal` are sent each time.
fn run(
    service: &str,
    uds: &Path,
    settings: LoopSettings,
    (obs, goal): (&[f32], &[f32]),
    mut progress: impl FnMut(),
) -> Result<IpcBenchReport, BenchIpcError> {
    let LoopSettings {
        rate_hz,
        seconds,
        n,
        fit,
        wait,
    } = settings;
    let mut client = Client::connect_with(service, Duration::from_secs(10), wait)?;
    let mut sock = UnixStream::connect(uds)?;
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let hist = || Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds");
    let (mut overhead, mut compute, mut uds_rtt, mut wake) = (hist(), hist(), hist(), hist());
    let (mut sent, mut lost, mut late, mut very_late, mut refused, mut stalls) = (0, 0, 0, 0, 0, 0);
    let ticks = (seconds * rate_hz).round() as u64;
    let (req_bytes, mut resp_bytes) = ([1u8; REQUEST], [0u8; RESPONSE]);
    let mut n_used = std::collections::BTreeMap::new();
    let mut refused_by = std::collections::BTreeMap::new();
    let start = Instant::now();
    for k in 0..ticks {
        let tick = start + period.mul_f64(k as f64);
        std::thread::sleep(tick.saturating_duration_since(Instant::now()));
        let woke = Instant::now().saturating_duration_since(tick);
        wake.saturating_record((woke.as_nanos() as u64).max(1));
        if woke > period {
            stalls += 1;
        }
        let t0 = monotonic_ns();
        let mut req = DecisionRequest::new(k, obs, goal, n, Selection::Critic, k)
            .ok_or(BenchIpcError::TooWide)?
            .with_deadline(t0 + period.as_nanos() as u64);
        if fit {
            req = req.fitting();
        }
        sent += 1;
        match client.decide(&req, LOST_AFTER) {
            Ok(resp) => {
                let rtt = monotonic_ns() - t0;
                if resp.status() == Status::Late || rtt > period.as_nanos() as u64 {
                    late += 1;
                }
                if rtt > 10 * period.as_nanos() as u64 {
                    very_late += 1;
                }
                if matches!(resp.status(), Status::Ok | Status::Late) {
                    *n_used.entry(resp.n).or_insert(0) += 1;
                } else {
                    refused += 1;
                    *refused_by
                        .entry(format!("{:?}", resp.status()))
                        .or_insert(0) += 1;
                }
                overhead.saturating_record(rtt.saturating_sub(resp.compute_ns).max(1));
                compute.saturating_record(resp.compute_ns.max(1));
            }
            Err(RequestError::Timeout(_)) => lost += 1,
            Err(RequestError::Iceoryx(e)) => return Err(e.into()),
        }
        let t1 = monotonic_ns();
        sock.write_all(&req_bytes)?;
        sock.read_exact(&mut resp_bytes)?;
        uds_rtt.saturating_record((monotonic_ns() - t1).max(1));
        if k % rate_hz.max(1.0) as u64 == 0 {
            progress();
        }
    }
    Ok(IpcBenchReport {
        command: dpx_host::machine::command(),
        cpu: dpx_host::machine::cpu(),
        rate_hz,
        sent,
        lost,
        late,
        very_late,
        refused,
        refused_by_status: refused_by,
        n: if n == 0 {
            n_used.keys().copied().max().unwrap_or(0)
        } else {
            n
        },
        fit,
        n_used,
        wait: wait.name(),
        realtime: None,
        kernel: None,
        overhead_us: Percentiles::of(&overhead),
        compute_us: Percentiles::of(&compute),
        uds_us: Percentiles::of(&uds_rtt),
        wake_late_us: Percentiles::of(&wake),
        stalls,
    })
}
