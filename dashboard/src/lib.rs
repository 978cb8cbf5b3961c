//! The live web dashboard: a run's telemetry from Zenoh kept in bounded series and served to
//! browsers. The only crate that speaks HTTP.
//!
//! A [`Dashboard`] is two threads beside the caller's:
//!
//! - **ingest** opens a Zenoh client (through `lac-transport`, so loopback rules and the
//!   retrying connect hold), subscribes to the telemetry, heartbeats and liveliness tokens of
//!   the runs it is given (`lac/<run>/telemetry/**`, `lac/<run>/actors/*/heartbeat`,
//!   `lac/<run>/actors/*/alive`, `lac/<run>/learner/alive`; every run with `*`), and files each
//!   message in the [`Store`]. A message that does not decode, or does not belong under its
//!   key, is counted by reason and dropped.
//! - **http** (axum on a small tokio runtime) serves the page and its charting library (uPlot,
//!   vendored under `assets/`), a JSON API with the same series, and server-sent events that
//!   push each accepted message to every browser.
//!
//! | route | what |
//! | --- | --- |
//! | `GET /` | the page (`assets/index.html`, `app.js`, uPlot) |
//! | `GET /api/runs` | the runs heard of, with their group and how many points each series holds |
//! | `GET /api/series[?run=a,b]` | `{"seq": N, "runs": {name: series}}`: every kept point of the runs ([`store::RunSeries`]) |
//! | `GET /api/stats` | messages received, accepted by type, dropped by reason; browsers connected |
//! | `GET /api/events` | server-sent events: `update` (one accepted message, with its `seq`), `resync` |
//!
//! Browsers never hold back the learner: telemetry is published with Zenoh's Drop congestion
//! control, so a slow dashboard loses messages rather than slowing their publisher, and a
//! browser that falls behind the server's push channel is told to `resync` (fetch the series
//! again) instead of holding the ingest thread.
//!
//! ```no_run
//! use dashboard::{Dashboard, DashboardConfig};
//!
//! # fn main() -> Result<(), dashboard::DashboardError> {
//! let dashboard = Dashboard::start(DashboardConfig::new(
//!     "127.0.0.1:8080".parse().expect("an address"),
//!     "tcp/127.0.0.1:7447",
//!     vec!["lac".to_owned()],
//! ))?;
//! println!("dashboard on {}", dashboard.url());
//! # Ok(())
//! # }
//! ```

mod http;
mod ingest;
pub mod store;

use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;

use lac_transport::{TransportConfig, TransportError};

pub use store::{Limits, Store};

/// The HTTP address the dashboard listens on by default: loopback only.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8080";

/// How many updates wait for a slow browser before it is told to resync.
const PUSH_CAPACITY: usize = 16_384;

/// Why a dashboard could not start.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// The HTTP address could not be bound (in use, not an address of this machine).
    #[error("cannot listen for HTTP on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The system's error.
        source: std::io::Error,
    },
    /// A thread or the HTTP runtime could not be started.
    #[error("cannot start the dashboard's {what}: {source}")]
    Start {
        /// What could not be started.
        what: &'static str,
        /// The system's error.
        source: std::io::Error,
    },
    /// The Zenoh config is refused (see `lac_transport::resolve`).
    #[error(transparent)]
    Transport(#[from] TransportError),
}

/// What a dashboard serves and where it listens.
#[derive(Debug, Clone)]
pub struct DashboardConfig {
    /// The HTTP address, [`DEFAULT_LISTEN`] by default. Any address may be given; only
    /// loopback is the default.
    pub listen: SocketAddr,
    /// How to reach the runs' Zenoh router: a client of it, usually.
    pub transport: TransportConfig,
    /// The runs to follow by name; empty follows every run (`lac/*/...`).
    pub runs: Vec<String>,
    /// How many points each series keeps.
    pub limits: Limits,
}

impl DashboardConfig {
    /// A dashboard on `listen` following `runs` (every run if empty) as a client of the router
    /// at `connect`, with the default limits.
    pub fn new(listen: SocketAddr, connect: &str, runs: Vec<String>) -> Self {
        DashboardConfig {
            listen,
            transport: TransportConfig::client(connect),
            runs,
            limits: Limits::default(),
        }
    }
}

/// What the ingest thread and the HTTP handlers share.
struct Shared {
    store: Mutex<Store>,
    /// Each accepted update as its JSON text, to every connected browser.
    push: tokio::sync::broadcast::Sender<Arc<str>>,
    /// Whether the Zenoh session is open.
    zenoh_connected: AtomicBool,
    /// Browsers connected to `/api/events` now.
    sse_clients: AtomicUsize,
    /// Times a browser fell behind and was told to resync.
    sse_resyncs: AtomicU64,
    /// Set when the dashboard stops.
    stop: AtomicBool,
}

impl Shared {
    /// The store, even if a thread panicked while holding it (its data stays consistent: every
    /// update is one `ingest` call).
    fn store(&self) -> MutexGuard<'_, Store> {
        self.store
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// A running dashboard; stopped by [`Dashboard::shutdown`] or when dropped.
pub struct Dashboard {
    addr: SocketAddr,
    shared: Arc<Shared>,
    shutdown: tokio::sync::watch::Sender<bool>,
    http: Option<JoinHandle<()>>,
    ingest: Option<JoinHandle<()>>,
}

impl Dashboard {
    /// Binds the HTTP address, then starts serving and following the runs.
    ///
    /// Returns as soon as the address is bound: the Zenoh client connects in the background
    /// (retrying until the router answers), and the page says whether it is connected.
    ///
    /// # Errors
    /// The address cannot be bound; the Zenoh config is refused; a thread cannot start.
    pub fn start(cfg: DashboardConfig) -> Result<Dashboard, DashboardError> {
        lac_transport::resolve(&cfg.transport)?;
        let listener = TcpListener::bind(cfg.listen).map_err(|source| DashboardError::Bind {
            addr: cfg.listen,
            source,
        })?;
        let addr = listener
            .local_addr()
            .and_then(|addr| listener.set_nonblocking(true).map(|()| addr))
            .map_err(|source| DashboardError::Bind {
                addr: cfg.listen,
                source,
            })?;
        let (push, _) = tokio::sync::broadcast::channel(PUSH_CAPACITY);
        let shared = Arc::new(Shared {
            store: Mutex::new(Store::new(cfg.limits)),
            push,
            zenoh_connected: AtomicBool::new(false),
            sse_clients: AtomicUsize::new(0),
            sse_resyncs: AtomicU64::new(0),
            stop: AtomicBool::new(false),
        });
        let (shutdown, shutdown_rx) = tokio::sync::watch::channel(false);
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("dashboard-http")
            .enable_all()
            .build()
            .map_err(|source| DashboardError::Start {
                what: "HTTP runtime",
                source,
            })?;
        let http_shared = Arc::clone(&shared);
        let http = std::thread::Builder::new()
            .name("dashboard-http".into())
            .spawn(move || runtime.block_on(http::serve(listener, http_shared, shutdown_rx)))
            .map_err(|source| DashboardError::Start {
                what: "HTTP thread",
                source,
            })?;
        let ingest_shared = Arc::clone(&shared);
        let ingest = std::thread::Builder::new()
            .name("dashboard-ingest".into())
            .spawn(move || ingest::run(&ingest_shared, &cfg.transport, &cfg.runs))
            .map_err(|source| DashboardError::Start {
                what: "ingest thread",
                source,
            })?;
        Ok(Dashboard {
            addr,
            shared,
            shutdown,
            http: Some(http),
            ingest: Some(ingest),
        })
    }

    /// The address the HTTP server is bound to (the real port when port 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's URL, `http://<address>/`.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// Stops serving: open event streams end, the HTTP thread is joined, and the ingest thread
    /// too once its Zenoh session is open (one still waiting for a router is left to end with
    /// the process).
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        let _ = self.shutdown.send(true);
        if let Some(http) = self.http.take() {
            let _ = http.join();
        }
        if let Some(ingest) = self.ingest.take()
            && self.shared.zenoh_connected.load(Ordering::SeqCst)
        {
            let _ = ingest.join();
        }
    }
}

impl Drop for Dashboard {
    fn drop(&mut self) {
        self.stop();
    }
}
