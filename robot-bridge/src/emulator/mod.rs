//! A UR e-Series controller emulator: one arm's controller, with the servers a real one has on
//! its network interface, each on a loopback address of the caller's choice.
//!
//! - the RTDE server ([`rtde_server`], port 30004 on a real controller), the controller's side of
//!   the RTDE guide's protocol ([`crate::rtde`]): version 2 only, output recipes streamed at the
//!   requested frequency (1 Hz up to 500 Hz on e-Series, 125 Hz on CB3, by the configured
//!   version), input recipes of registers applied after a configurable command latency,
//!   `NOT_FOUND` for unknown variables and `IN_USE` for inputs another client writes;
//! - the script port ([`script`], 30002-style): accepts a URScript program and runs it if it has
//!   the one shape the emulator can execute, a `servoj` loop on input registers;
//! - the dashboard server ([`dashboard`], 29999): power, brakes, play and stop, modes.
//!
//! The arm itself is an [`arm::ArmModel`] stepped every 2 ms; [`arm::KinematicArm`] tracks servo
//! targets within the UR5e's joint speed limits with no contact, and [`coupled`] puts both arms
//! in one rapier scene holding the peg, so that two controllers feel each other through it.
//! `actual_TCP_pose` comes from `controller::ur` forward kinematics in the UR base frame (DH
//! frame 0 turned by π about z) to the configured TCP, the force sensor adds seeded Gaussian
//! noise to the model's wrench, and a protective stop trips on a joint target outside the UR5e's
//! limits, a measured force over the limit, a fault of the arm model, or on request.
//!
//! Every listener must be on a loopback address: anything else is refused before binding.

pub mod arm;
pub mod coupled;
pub mod dashboard;
pub mod rtde_server;
pub mod script;
mod state;
pub mod variables;

use crate::rtde::ControllerVersion;
use arm::{ArmModel, KinematicArm, KinematicArmParams};
use controller::ur::{JointLimits, Joints};
use nalgebra::Isometry3;
use state::ControllerState;
pub use state::{RobotMode, RuntimeState, SafetyMode};
use std::io;
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use thiserror::Error;

/// The controller's control period, s (500 Hz on e-Series).
pub const CONTROL_PERIOD: f64 = 0.002;

/// Why the emulator could not start.
#[derive(Debug, Error)]
pub enum EmulatorError {
    /// A listener address is not loopback.
    #[error(
        "{server} address {addr} is not a loopback address: the emulator listens on 127.0.0.0/8 or ::1 only"
    )]
    NotLoopback {
        /// Which server.
        server: &'static str,
        /// The address given.
        addr: SocketAddr,
    },
    /// A configured value is out of range.
    #[error("emulator config: {field} = {value} {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        reason: &'static str,
    },
    /// The system refused a thread.
    #[error("cannot start an emulator thread: {source}")]
    Thread {
        /// Why.
        source: io::Error,
    },
    /// The coupled scene could not be built.
    #[error("cannot build the coupled scene: {0}")]
    Scene(String),
    /// A listener could not be bound.
    #[error("cannot listen on {addr} for the {server}: {source}")]
    Bind {
        /// Which server.
        server: &'static str,
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: io::Error,
    },
}

/// Everything configurable about one emulated controller.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// RTDE server address (loopback; port 0 picks a free one).
    pub rtde: SocketAddr,
    /// Script port address.
    pub script: SocketAddr,
    /// Dashboard server address.
    pub dashboard: SocketAddr,
    /// The version the controller reports.
    pub version: ControllerVersion,
    /// Joint positions at start, rad.
    pub initial_q: [f64; 6],
    /// The tool centre point in the flange frame (what `set_tcp` sets on a real controller):
    /// `actual_TCP_pose` is this point's pose, and `actual_TCP_force` its torque is about it.
    pub tcp: Isometry3<f64>,
    /// The default arm model's parameters.
    pub arm: KinematicArmParams,
    /// Delay from an input data package's arrival to its registers changing.
    pub command_latency: Duration,
    /// Standard deviation of the force sensor's noise, force (N) then torque (N·m).
    pub force_noise: [f64; 2],
    /// A measured force above this norm trips a protective stop, N.
    pub force_limit: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Start powered on with brakes released (robot mode RUNNING) instead of powered off.
    pub start_running: bool,
}

impl EmulatorConfig {
    /// A controller on `ip` (a loopback address) with free ports, e-Series version 5.15.2,
    /// the UR5e at a bent home pose, the TCP at the flange, 0.3 N / 0.01 N·m sensor noise, no
    /// latency.
    pub fn on_loopback(ip: Ipv4Addr) -> Self {
        let addr = SocketAddr::from((ip, 0));
        Self {
            rtde: addr,
            script: addr,
            dashboard: addr,
            version: ControllerVersion {
                major: 5,
                minor: 15,
                bugfix: 2,
                build: 0,
            },
            initial_q: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0],
            tcp: Isometry3::identity(),
            arm: KinematicArmParams::default(),
            command_latency: Duration::ZERO,
            force_noise: [0.3, 0.01],
            force_limit: 150.0,
            seed: 0,
            start_running: false,
        }
    }

    /// Checks every address and number: every server on a loopback address, joints finite and
    /// inside the UR5e's limits, the TCP finite, rates and limits positive, noise non-negative,
    /// all finite.
    pub fn validate(&self) -> Result<(), EmulatorError> {
        for (server, addr) in [
            ("RTDE server", self.rtde),
            ("script port", self.script),
            ("dashboard server", self.dashboard),
        ] {
            if !addr.ip().is_loopback() {
                return Err(EmulatorError::NotLoopback { server, addr });
            }
        }
        let bad = |field, value: f64, reason| {
            Err(EmulatorError::InvalidConfig {
                field,
                value: value.to_string(),
                reason,
            })
        };
        let limits = JointLimits::UR5E;
        for (j, q) in self.initial_q.iter().enumerate() {
            if !(limits.min[j]..=limits.max[j]).contains(q) {
                return bad(
                    "initial_q",
                    *q,
                    "must be finite and inside the UR5e's joint limits",
                );
            }
        }
        let tcp = self.tcp.translation.vector.iter();
        if let Some(x) = tcp
            .chain(self.tcp.rotation.coords.iter())
            .find(|x| !x.is_finite())
        {
            return bad("tcp", *x, "must be finite");
        }
        let positive = [
            ("arm.time_constant", self.arm.time_constant),
            ("arm.max_acceleration", self.arm.max_acceleration),
            ("force_limit", self.force_limit),
        ];
        let velocities = self.arm.max_velocity.map(|v| ("arm.max_velocity", v));
        for (field, v) in positive.into_iter().chain(velocities) {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v, "must be finite and positive");
            }
        }
        for v in self.force_noise {
            if !(v.is_finite() && v >= 0.0) {
                return bad("force_noise", v, "must be finite and non-negative");
            }
        }
        Ok(())
    }

    /// The same on UR's standard ports: RTDE 30004, script 30002, dashboard 29999.
    pub fn on_standard_ports(ip: Ipv4Addr) -> Self {
        Self {
            rtde: SocketAddr::from((ip, crate::rtde::RTDE_PORT)),
            script: SocketAddr::from((ip, script::SCRIPT_PORT)),
            dashboard: SocketAddr::from((ip, dashboard::DASHBOARD_PORT)),
            ..Self::on_loopback(ip)
        }
    }
}

/// What the servers share: the controller state, the stop flag, open connections.
pub(crate) struct Shared {
    state: Mutex<ControllerState>,
    pub(crate) stop: AtomicBool,
    pub(crate) version: ControllerVersion,
    connections: Mutex<Vec<(u64, TcpStream)>>,
    threads: Mutex<Vec<JoinHandle<()>>>,
    next_session: std::sync::atomic::AtomicU64,
}

impl Shared {
    pub(crate) fn state(&self) -> MutexGuard<'_, ControllerState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(crate) fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Registers a connection so shutdown can close it, and gives it a session id.
    pub(crate) fn register(&self, stream: &TcpStream) -> u64 {
        let id = self.next_session.fetch_add(1, Ordering::Relaxed);
        if let Ok(clone) = stream.try_clone() {
            self.connections
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push((id, clone));
        }
        id
    }

    /// Closes a connection for good (every handle to it) and forgets it.
    pub(crate) fn close(&self, id: u64) {
        let mut connections = self.connections.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(at) = connections.iter().position(|(c, _)| *c == id) {
            let (_, stream) = connections.swap_remove(at);
            let _ = stream.shutdown(std::net::Shutdown::Both);
        }
    }

    /// Runs `f` on a new thread joined at shutdown; false if the system refused a thread (the
    /// closure, and the connection it owns, is then dropped).
    pub(crate) fn spawn(&self, name: String, f: impl FnOnce() + Send + 'static) -> bool {
        let Ok(handle) = std::thread::Builder::new().name(name).spawn(f) else {
            return false;
        };
        let mut threads = self.threads.lock().unwrap_or_else(|e| e.into_inner());
        threads.retain(|t| !t.is_finished());
        threads.push(handle);
        true
    }
}

/// Accepts connections on `listener` until shutdown, handing each to `serve` on its own thread.
fn accept_loop(
    shared: Arc<Shared>,
    listener: TcpListener,
    server: &'static str,
    serve: fn(Arc<Shared>, TcpStream),
) {
    while !shared.stopping() {
        match listener.accept() {
            Ok((stream, _)) => {
                if stream.set_nonblocking(false).is_err() {
                    continue;
                }
                let s = shared.clone();
                // A refused thread drops the connection with the closure: the client sees it close.
                shared.spawn(format!("ur-sim {server}"), move || serve(s, stream));
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

/// The body of one of the emulator's threads.
type ThreadBody = Box<dyn FnOnce() + Send>;

/// A snapshot of the emulated controller, for tests and the operator.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorStatus {
    /// Robot mode.
    pub robot_mode: RobotMode,
    /// Safety mode.
    pub safety_mode: SafetyMode,
    /// Program state.
    pub runtime: RuntimeState,
    /// A program is loaded.
    pub program_loaded: bool,
    /// Why the last program was refused or stopped, if it was.
    pub program_error: Option<String>,
    /// Why the last protective stop tripped.
    pub stop_reason: Option<String>,
    /// Joint positions, rad.
    pub q: [f64; 6],
}

/// A running emulated controller; dropping it shuts it down.
pub struct Emulator {
    shared: Arc<Shared>,
    rtde: SocketAddr,
    script: SocketAddr,
    dashboard: SocketAddr,
    main_threads: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("rtde", &self.rtde)
            .field("script", &self.script)
            .field("dashboard", &self.dashboard)
            .finish_non_exhaustive()
    }
}

/// A non-blocking listener on `addr` (loopback only) and the address it got.
fn bind(
    server: &'static str,
    addr: SocketAddr,
) -> Result<(TcpListener, SocketAddr), EmulatorError> {
    if !addr.ip().is_loopback() {
        return Err(EmulatorError::NotLoopback { server, addr });
    }
    let err = |source| EmulatorError::Bind {
        server,
        addr,
        source,
    };
    let listener = TcpListener::bind(addr).map_err(err)?;
    listener.set_nonblocking(true).map_err(err)?;
    let bound = listener.local_addr().map_err(err)?;
    Ok((listener, bound))
}

impl Emulator {
    /// Starts a controller with the kinematic arm model.
    pub fn start(config: EmulatorConfig) -> Result<Emulator, EmulatorError> {
        let arm = KinematicArm::new(config.arm, Joints::from_row_slice(&config.initial_q));
        Self::start_with_arm(config, Box::new(arm))
    }

    /// Starts a controller around any arm model.
    pub fn start_with_arm(
        config: EmulatorConfig,
        arm: Box<dyn ArmModel>,
    ) -> Result<Emulator, EmulatorError> {
        config.validate()?;
        let (rtde, rtde_addr) = bind("RTDE server", config.rtde)?;
        let (script, script_addr) = bind("script port", config.script)?;
        let (dashboard, dashboard_addr) = bind("dashboard server", config.dashboard)?;
        let shared = Arc::new(Shared {
            state: Mutex::new(ControllerState::new(&config, arm)),
            stop: AtomicBool::new(false),
            version: config.version,
            connections: Mutex::new(Vec::new()),
            threads: Mutex::new(Vec::new()),
            next_session: std::sync::atomic::AtomicU64::new(1),
        });
        let (s1, s2, s3, s4) = (
            shared.clone(),
            shared.clone(),
            shared.clone(),
            shared.clone(),
        );
        let threads: [(&str, ThreadBody); 4] = [
            ("ur-sim control", Box::new(move || control_loop(s1))),
            (
                "ur-sim rtde accept",
                Box::new(move || accept_loop(s2, rtde, "rtde", rtde_server::serve)),
            ),
            (
                "ur-sim script accept",
                Box::new(move || accept_loop(s3, script, "script", script::serve)),
            ),
            (
                "ur-sim dashboard accept",
                Box::new(move || accept_loop(s4, dashboard, "dashboard", dashboard::serve)),
            ),
        ];
        let mut main_threads = Vec::with_capacity(threads.len());
        for (name, f) in threads {
            match std::thread::Builder::new().name(name.into()).spawn(f) {
                Ok(handle) => main_threads.push(handle),
                Err(source) => {
                    shared.stop.store(true, Ordering::Relaxed);
                    for t in main_threads {
                        let _ = t.join();
                    }
                    return Err(EmulatorError::Thread { source });
                }
            }
        }
        Ok(Emulator {
            shared,
            rtde: rtde_addr,
            script: script_addr,
            dashboard: dashboard_addr,
            main_threads,
        })
    }

    /// The RTDE server's address.
    pub fn rtde_addr(&self) -> SocketAddr {
        self.rtde
    }

    /// All three ports, as the bridge addresses a controller.
    pub fn arm_addrs(&self) -> crate::link::ArmAddrs {
        crate::link::ArmAddrs {
            rtde: self.rtde,
            script: self.script,
            dashboard: self.dashboard,
        }
    }

    /// The script port's address.
    pub fn script_addr(&self) -> SocketAddr {
        self.script
    }

    /// The dashboard server's address.
    pub fn dashboard_addr(&self) -> SocketAddr {
        self.dashboard
    }

    /// Trips a protective stop, as the controller's safety system would.
    pub fn protective_stop(&self, reason: &str) {
        self.shared.state().protective_stop(reason.to_owned());
    }

    /// The controller's state now.
    pub fn status(&self) -> EmulatorStatus {
        let s = self.shared.state();
        let q = s.joints();
        EmulatorStatus {
            robot_mode: s.robot_mode,
            safety_mode: s.safety_mode,
            runtime: s.runtime,
            program_loaded: s.program.is_some(),
            program_error: s.program_error.clone(),
            stop_reason: s.stop_reason.clone(),
            q: std::array::from_fn(|i| q[i]),
        }
    }

    /// Stops every server, closes every connection mid-stream and joins every thread.
    pub fn shutdown(mut self) {
        self.stop_all();
    }

    fn stop_all(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for c in self
            .shared
            .connections
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .drain(..)
        {
            let _ = c.1.shutdown(std::net::Shutdown::Both);
        }
        for t in self.main_threads.drain(..) {
            let _ = t.join();
        }
        let threads: Vec<_> = self
            .shared
            .threads
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .drain(..)
            .collect();
        for t in threads {
            let _ = t.join();
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop_all();
    }
}

/// The 500 Hz control thread. It steps on absolute deadlines; after a stall of more than ten
/// periods it steps once and starts counting again rather than racing to catch up.
fn control_loop(shared: Arc<Shared>) {
    let period = Duration::from_secs_f64(CONTROL_PERIOD);
    let mut next = Instant::now() + period;
    while !shared.stopping() {
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        shared.state().tick(CONTROL_PERIOD);
        next += period;
        if Instant::now() > next + 10 * period {
            next = Instant::now() + period;
        }
    }
}
