//! The decision service over iceoryx2 shared memory.
//!
//! Request-response carries [`DecisionRequest`] / [`DecisionResponse`]; since
//! request-response cannot be waited on directly, each direction is paired
//! with an event service: the client notifies `<name>/requested` after
//! sending, the server notifies `<name>/answered` after responding, and a
//! side that [`Wait::Block`]s sleeps on its listener until then. A side that
//! [`Wait::Spin`]s has no listener and polls the shared memory instead: no
//! wake-up to wait for, one core busy (the server's all the time, a client's
//! while its request is out). Either side may spin whatever the other does.
//!
//! Beside the service: [`info`], what a served bundle takes, as the
//! service's attributes; [`control`], the client for control loops; and
//! [`recycled`], the allocation-free shared ownership the ports use.

mod compute_times;
pub mod control;
pub mod info;
pub mod recycled;

pub use info::ServiceInfo;

use crate::decision::backend::Backend;
use crate::decision::reranker::{DecideError, Reranker};
use crate::ipc::recycled::Recycled;
use compute_times::ComputeTimes;
use dpx_shared::manifest::ManifestError;
use dpx_shared::wire::{DecisionRequest, DecisionResponse, Status, MAX_N, WIRE_VERSION};
use dpx_shared::Manifest;
use iceoryx2::port::client::Client as RrClient;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server as RrServer;
use iceoryx2::prelude::*;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use std::boxed::Box;
use std::format;
use std::string::{String, ToString};
use std::time::{Duration, Instant};

/// iceoryx2 refused an operation (service names, shared memory, ports):
/// which operation, and iceoryx2's own error.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2, {0}")]
pub struct IceoryxError(String);

/// Why [`Server::new`] could not start serving.
#[derive(Debug, thiserror::Error)]
pub enum ServerCreateError {
    /// iceoryx2 refused a service or port.
    #[error(transparent)]
    Iceoryx(#[from] IceoryxError),
    /// The manifest does not fit this build's reranker.
    #[error("the bundle cannot be served: {0}")]
    Manifest(ManifestError),
    /// Another live server already serves this name.
    #[error("a decision service named '{0}' is already running: stop it, or serve under another --service")]
    AlreadyServed(String),
    /// Clients keep the service of a bundle with other dims, default N or
    /// environment ([`ServiceInfo`]).
    #[error("clients still hold the decision service '{0}' of a bundle with other dims, default N or environment: stop them, or serve under another --service")]
    OtherBundle(String),
}

/// Why [`Server::swap`] refused a bundle; the served one stays.
#[derive(Debug, thiserror::Error)]
pub enum SwapError {
    /// Clients send observations and goals of the served widths.
    #[error("bundle swap refused: dimensions (obs, goal, action) {new:?}, served {served:?}")]
    Dims {
        /// The new bundle's.
        new: (u32, u32, u32),
        /// The served bundle's.
        served: (u32, u32, u32),
    },
    /// Clients were told the served default N ([`ServiceInfo`]).
    #[error(
        "bundle swap refused: default N {new}, served {served} (clients were told the served one)"
    )]
    DefaultN {
        /// The new bundle's.
        new: u32,
        /// The served bundle's.
        served: u32,
    },
    /// The manifest does not fit this build's reranker.
    #[error("bundle swap refused: {0}")]
    Manifest(ManifestError),
}

/// Why [`Client::connect`] failed.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    /// iceoryx2 refused a service or port.
    #[error(transparent)]
    Iceoryx(#[from] IceoryxError),
    /// No server serves this name (within the timeout).
    #[error("no decision service named '{0}' is running")]
    NoServer(String),
    /// The service does not say what it serves as a dpx server does.
    #[error(transparent)]
    Info(#[from] info::BadAttribute),
}

/// Why [`Client::decide`] has no answer.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    /// iceoryx2 refused to send or receive: the ports are unusable.
    #[error(transparent)]
    Iceoryx(#[from] IceoryxError),
    /// No response came within the timeout (the server may be gone).
    #[error("no response within {0:?}")]
    Timeout(Duration),
}

/// The iceoryx2 service type of every port here: iceoryx2's `ipc::Service`
/// in all but the shared state of loaned requests and responses, which
/// lives in [`Recycled`] blocks instead of a fresh `Rc` per loan. Shared
/// memory, names and layout are `ipc::Service`'s, so that processes on
/// either type (the Python client's is `ipc::Service`) talk to each other.
#[derive(Debug, Clone)]
pub struct Service;

type Ipc = iceoryx2::service::ipc::Service;

impl iceoryx2::service::Service for Service {
    type ServiceNameHasher = <Ipc as iceoryx2::service::Service>::ServiceNameHasher;
    type StaticStorage = <Ipc as iceoryx2::service::Service>::StaticStorage;
    type ConfigSerializer = <Ipc as iceoryx2::service::Service>::ConfigSerializer;
    type PersistentDynamicStorage<T: core::fmt::Debug + Send + Sync + ZeroCopySend + 'static> =
        <Ipc as iceoryx2::service::Service>::PersistentDynamicStorage<T>;
    type Bag = <Ipc as iceoryx2::service::Service>::Bag;
    type DynamicStorage<T: core::fmt::Debug + Send + Sync + ZeroCopySend + 'static> =
        <Ipc as iceoryx2::service::Service>::DynamicStorage<T>;
    type SharedMemory = <Ipc as iceoryx2::service::Service>::SharedMemory;
    type ResizableSharedMemory = <Ipc as iceoryx2::service::Service>::ResizableSharedMemory;
    type Connection = <Ipc as iceoryx2::service::Service>::Connection;
    type Event = <Ipc as iceoryx2::service::Service>::Event;
    type Monitoring = <Ipc as iceoryx2::service::Service>::Monitoring;
    type Reactor = <Ipc as iceoryx2::service::Service>::Reactor;
    type ArcThreadSafetyPolicy<T: Send + core::fmt::Debug + Abandonable> = Recycled<T>;
    type BlackboardMgmt<T: Send + Sync + core::fmt::Debug + ZeroCopySend + 'static> =
        <Ipc as iceoryx2::service::Service>::BlackboardMgmt<T>;
    type BlackboardPayload = <Ipc as iceoryx2::service::Service>::BlackboardPayload;
    type UniqueId = <Ipc as iceoryx2::service::Service>::UniqueId;
}

impl iceoryx2::service::internal::ServiceInternal<Service> for Service {}

fn ice<E: core::fmt::Debug>(what: &str) -> impl FnOnce(E) -> IceoryxError + '_ {
    move |e| IceoryxError(format!("{what}: {e:?}"))
}

/// The three iceoryx2 service names behind one decision service name.
pub struct ServiceNames {
    /// Request-response service.
    pub decide: String,
    /// Event: a request was sent.
    pub requested: String,
    /// Event: a response was sent.
    pub answered: String,
}

impl ServiceNames {
    /// Names for the decision service `name`.
    pub fn new(name: &str) -> Self {
        Self {
            decide: format!("dpx/{name}/decide"),
            requested: format!("dpx/{name}/requested"),
            answered: format!("dpx/{name}/answered"),
        }
    }
}

fn service_name(s: &str) -> Result<ServiceName, IceoryxError> {
    s.try_into().map_err(ice("service name"))
}

/// Keeps iceoryx2 quiet about its defaults (no config file is the normal
/// case here) unless `IOX2_LOG_LEVEL` asks for more.
fn quiet_logs() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// How a server waits for requests, or a client for its response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wait {
    /// Sleep on the event until the other side notifies: no CPU while
    /// waiting; each wake-up costs the scheduler's latency (tens of
    /// microseconds on a busy machine).
    #[default]
    Block,
    /// Poll the shared memory in a loop: the lowest latency, a core kept busy.
    Spin,
}

impl Wait {
    /// Both, in `--wait`'s order.
    pub const ALL: [Self; 2] = [Self::Block, Self::Spin];

    /// The name `--wait` takes.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Block => "block",
            Self::Spin => "spin",
        }
    }
}

/// How often a spinning server looks up from polling: signals, the
/// `between` hook of [`Server::run_with`].
const SPIN_CHECK_EVERY: Duration = Duration::from_millis(1);

/// Clients one service takes at once (each in its own process or node),
/// and so ports and nodes per iceoryx2 service (plus the server's).
const MAX_PORTS: usize = 32;

/// How often a running server removes the resources of dead processes.
pub const CLEANUP_EVERY: Duration = Duration::from_secs(1);

/// `CLOCK_MONOTONIC` now, in nanoseconds: the clock of
/// [`DecisionRequest::deadline_ns`], the same in every process on the
/// machine (Python: `time.monotonic_ns()`).
pub fn monotonic_ns() -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec, which `t` is.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut t) };
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// Serves decisions for one bundle until the process is signalled.
pub struct Server<B: Backend> {
    node: Node<Service>,
    server: RrServer<Service, DecisionRequest, (), DecisionResponse, ()>,
    /// `None` when spinning: no notification is waited for.
    requested: Option<Listener<Service>>,
    /// Keeps `<name>/requested` in existence in both wait modes: clients
    /// open it and notify it whatever the server does (docs/wire.md).
    _requested_service: EventService,
    answered: Notifier<Service>,
    reranker: Box<Reranker<MAX_N>>,
    backend: B,
    /// Observation, goal and action dimensions of the served bundle.
    dims: (u32, u32, u32),
    default_n: usize,
    compute: ComputeTimes,
    served: u64,
    internal: InternalErrors,
}

/// The requests answered [`Status::Internal`] and why the last one was:
/// the wire carries only the status, the server's operator needs the cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InternalErrors {
    /// How many, since the server started.
    pub count: u64,
    /// The cause of the latest.
    pub last: Option<DecideError>,
}

impl<B: Backend> Server<B> {
    /// Creates the services for `name` and a reranker for `manifest`; the
    /// server waits for requests as `wait` says.
    pub fn new(
        name: &str,
        manifest: &Manifest,
        backend: B,
        wait: Wait,
    ) -> Result<Self, ServerCreateError> {
        quiet_logs();
        let node = NodeBuilder::new()
            .create::<Service>()
            .map_err(ice("node"))?;
        // Resources of crashed processes would otherwise hold ports forever.
        let _ = node.try_cleanup_dead_nodes();
        let names = ServiceNames::new(name);
        // The events first: a client that sees the server port may open them at once.
        let requested_service = event(&node, &names.requested)?;
        let requested = match wait {
            Wait::Block => Some(
                requested_service
                    .listener_builder()
                    .create()
                    .map_err(ice("listener"))?,
            ),
            Wait::Spin => None,
        };
        let answered = event(&node, &names.answered)?
            .notifier_builder()
            .create()
            .map_err(ice("notifier"))?;
        let info = ServiceInfo::of(manifest);
        let rr = node
            .service_builder(&service_name(&names.decide)?)
            .request_response::<DecisionRequest, DecisionResponse>()
            .max_clients(MAX_PORTS)
            .max_servers(1)
            .max_nodes(MAX_PORTS + 1)
            .open_or_create_with_attributes(&info.verifier().map_err(ice("attributes"))?)
            .map_err(|e| {
                use iceoryx2::service::builder::request_response::{
                    RequestResponseOpenError as Open, RequestResponseOpenOrCreateError as Either,
                };
                match e {
                    Either::RequestResponseOpenError(Open::IncompatibleAttributes) => {
                        ServerCreateError::OtherBundle(name.to_string())
                    }
                    e => ice("decision service")(e).into(),
                }
            })?;
        // One server per name: a second one would take every other request.
        // Dead servers' ports were cleaned up above, so a taken slot is a live one.
        let server = rr.server_builder().create().map_err(|e| {
            if rr.dynamic_config().number_of_servers() > 0 {
                ServerCreateError::AlreadyServed(name.to_string())
            } else {
                ice("server port")(e).into()
            }
        })?;
        let reranker = Box::new(Reranker::new(manifest).map_err(ServerCreateError::Manifest)?);
        Ok(Self {
            node,
            server,
            requested,
            _requested_service: requested_service,
            answered,
            reranker,
            backend,
            dims: (manifest.obs_dim, manifest.goal_dim, manifest.action_dim),
            default_n: manifest.default_n as usize,
            compute: ComputeTimes::new(),
            served: 0,
            internal: InternalErrors::default(),
        })
    }

    /// Answers requests until SIGINT/SIGTERM; returns how many were answered.
    pub fn run(&mut self) -> Result<u64, IceoryxError> {
        self.run_with(|_| {})
    }

    /// [`Server::run`], calling `between` between requests and at least
    /// every 100 ms (spinning: every [`SPIN_CHECK_EVERY`]), where a bundle
    /// swap can happen without dropping a request. Every [`CLEANUP_EVERY`]
    /// it removes what dead processes left behind, so that killed clients
    /// do not hold client slots or shared memory. (With iceoryx2's default config every new node does
    /// that too; the server does not rely on a config it does not own.)
    pub fn run_with(&mut self, mut between: impl FnMut(&mut Self)) -> Result<u64, IceoryxError> {
        let mut cleaned = Instant::now();
        // Ends on SIGINT/SIGTERM, which iceoryx2 records for `wait`.
        while self.node.wait(Duration::ZERO).is_ok() {
            if cleaned.elapsed() >= CLEANUP_EVERY {
                let _ = self.node.try_cleanup_dead_nodes();
                cleaned = Instant::now();
            }
            between(self);
            match &self.requested {
                Some(listener) => {
                    match listener.timed_wait(|_| {}, Duration::from_millis(100)) {
                        // Any signal interrupts the wait; the loop test tells which.
                        Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                        Err(e) => return Err(ice("wait")(e)),
                    }
                    self.answer_pending()?;
                }
                None => {
                    let polled = Instant::now();
                    while polled.elapsed() < SPIN_CHECK_EVERY {
                        if !self.answer_pending()? {
                            core::hint::spin_loop();
                        }
                    }
                }
            }
        }
        Ok(self.served)
    }

    /// Serves `backend` for `manifest` from the next request on. Refused,
    /// and the current one kept, when its observation, goal or action
    /// dimension or its default N differs: clients are built for those, and
    /// the service's attributes ([`ServiceInfo`]) told them.
    pub fn swap(&mut self, manifest: &Manifest, backend: B) -> Result<(), SwapError> {
        let dims = (manifest.obs_dim, manifest.goal_dim, manifest.action_dim);
        if dims != self.dims {
            return Err(SwapError::Dims {
                new: dims,
                served: self.dims,
            });
        }
        if manifest.default_n as usize != self.default_n {
            return Err(SwapError::DefaultN {
                new: manifest.default_n,
                served: self.default_n as u32,
            });
        }
        let reranker = Reranker::new(manifest).map_err(SwapError::Manifest)?;
        *self.reranker = reranker;
        self.backend = backend;
        self.compute = ComputeTimes::new();
        Ok(())
    }

    /// Answers every request waiting now; returns whether there was one.
    pub fn answer_pending(&mut self) -> Result<bool, IceoryxError> {
        let mut any = false;
        while let Some(active) = self.server.receive().map_err(ice("receive"))? {
            let t0 = Instant::now();
            let req = *active.payload();
            let mut resp = self.respond(&req);
            resp.compute_ns = t0.elapsed().as_nanos() as u64;
            // A client that left mid-request is not an error of the server.
            let _ = active.send_copy(resp);
            self.served += 1;
            any = true;
        }
        if any {
            let _ = self.answered.notify();
        }
        Ok(any)
    }

    fn respond(&mut self, req: &DecisionRequest) -> DecisionResponse {
        let (od, gd) = (self.dims.0 as usize, self.dims.1 as usize);
        let checked = match req.validate(od, gd, self.default_n, MAX_N) {
            Ok(v) => v,
            Err(status) => return DecisionResponse::status_only(req.seq, status),
        };
        let (select, mut n) = (checked.select, checked.n);
        let deadline = req.deadline_ns;
        let start = monotonic_ns();
        if deadline != 0 {
            if start >= deadline {
                return DecisionResponse::status_only(req.seq, Status::DeadlinePassed);
            }
            let left = deadline - start;
            if checked.fit {
                match self.compute.fit(n, left) {
                    Some(fits) => n = fits,
                    None => return DecisionResponse::status_only(req.seq, Status::WouldMiss),
                }
            } else if self.compute.would_miss(n, left) {
                return DecisionResponse::status_only(req.seq, Status::WouldMiss);
            }
        }
        let (obs, goal) = (&req.obs[..od], &req.goal[..gd]);
        let decided = self
            .reranker
            .decide(&mut self.backend, obs, goal, n, select, req.noise_key);
        let done = monotonic_ns();
        match decided {
            Ok(d) => {
                self.compute.record(n, done - start);
                let late = deadline != 0 && done > deadline;
                DecisionResponse {
                    version: WIRE_VERSION,
                    status: if late { Status::Late } else { Status::Ok } as u32,
                    seq: req.seq,
                    action_len: d.action_len as u32,
                    chosen: d.chosen as u32,
                    n: d.n as u32,
                    score: d.score,
                    compute_ns: 0,
                    action: d.action,
                }
            }
            Err(e) => {
                let status = decide_status(e);
                if status == Status::Internal {
                    self.internal.count += 1;
                    self.internal.last = Some(e);
                }
                DecisionResponse::status_only(req.seq, status)
            }
        }
    }

    /// The requests answered [`Status::Internal`] so far, and the last cause.
    pub fn internal_errors(&self) -> InternalErrors {
        self.internal
    }
}

fn decide_status(e: DecideError) -> Status {
    match e {
        DecideError::BadLength => Status::BadLength,
        DecideError::NonFinite => Status::NonFinite,
        DecideError::BadN => Status::BadN,
        DecideError::NonFiniteOutput | DecideError::Backend(_) => Status::Internal,
    }
}

/// An event service; it exists while a port factory or port of it does.
type EventService = iceoryx2::service::port_factory::event::PortFactory<Service>;

fn event(node: &Node<Service>, name: &str) -> Result<EventService, IceoryxError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_listeners(MAX_PORTS)
        .max_notifiers(MAX_PORTS)
        .max_nodes(MAX_PORTS + 1)
        .open_or_create()
        .map_err(ice("event service"))
}

/// A client of a running decision service.
pub struct Client {
    _node: Node<Service>,
    info: ServiceInfo,
    client: RrClient<Service, DecisionRequest, (), DecisionResponse, ()>,
    requested: Notifier<Service>,
    /// `None` when spinning.
    answered: Option<Listener<Service>>,
}

impl Client {
    /// Connects to the service `name`, retrying until `timeout` while the
    /// server starts; waits for responses as [`Wait::Block`] does.
    pub fn connect(name: &str, timeout: Duration) -> Result<Self, ConnectError> {
        Self::connect_with(name, timeout, Wait::Block)
    }

    /// [`Client::connect`], waiting for responses as `wait` says.
    pub fn connect_with(name: &str, timeout: Duration, wait: Wait) -> Result<Self, ConnectError> {
        quiet_logs();
        let node = NodeBuilder::new()
            .create::<Service>()
            .map_err(ice("node"))?;
        let names = ServiceNames::new(name);
        let start = Instant::now();
        let rr = loop {
            match node
                .service_builder(&service_name(&names.decide)?)
                .request_response::<DecisionRequest, DecisionResponse>()
                .open()
            {
                Ok(rr) if rr.dynamic_config().number_of_servers() > 0 => break rr,
                _ if start.elapsed() < timeout => std::thread::sleep(Duration::from_millis(20)),
                _ => return Err(ConnectError::NoServer(name.to_string())),
            }
        };
        let info = ServiceInfo::from_attributes(rr.attributes())?;
        let client = rr.client_builder().create().map_err(ice("client port"))?;
        let requested = event(&node, &names.requested)?
            .notifier_builder()
            .create()
            .map_err(ice("notifier"))?;
        let answered = match wait {
            Wait::Block => Some(
                event(&node, &names.answered)?
                    .listener_builder()
                    .create()
                    .map_err(ice("listener"))?,
            ),
            Wait::Spin => None,
        };
        Ok(Self {
            _node: node,
            info,
            client,
            requested,
            answered,
        })
    }

    /// What the server takes and answers: dims, default and largest N.
    pub fn info(&self) -> &ServiceInfo {
        &self.info
    }

    /// Sends one request and blocks until its response or `timeout`.
    pub fn decide(
        &mut self,
        req: &DecisionRequest,
        timeout: Duration,
    ) -> Result<DecisionResponse, RequestError> {
        let deadline = Instant::now() + timeout;
        let pending = self.client.send_copy(*req).map_err(ice("send"))?;
        self.requested.notify().map_err(ice("notify"))?;
        loop {
            // The clock before the poll: a stall between the two then makes
            // the poll late, not an answer that came in time look missing.
            let now = Instant::now();
            if let Some(resp) = pending.receive().map_err(ice("receive"))? {
                return Ok(*resp.payload());
            }
            if now >= deadline {
                return Err(RequestError::Timeout(timeout));
            }
            match &self.answered {
                Some(listener) => {
                    listener
                        .timed_wait(|_| {}, deadline - now)
                        .map_err(ice("wait"))?;
                }
                None => core::hint::spin_loop(),
            }
        }
    }
}
