//! One arm as the bridge drives it: its RTDE connection (the state outputs streamed at the
//! controller's rate, the joint-target input registers), the URScript servo program sent to its
//! script port, and a dashboard-server client for what an operator does on the pendant (power
//! on, brake release, unlocking a protective stop).
//!
//! Reading and writing allocate nothing once connected, so both can sit on the control thread.

use crate::client::{
    ClientConfig, ClientError, RobotState, RtdeClient, STATE_OUTPUTS, TARGET_REGISTER_BASE,
    WATCHDOG_REGISTER, joint_target_inputs, joint_target_values,
};
use crate::rtde::{Recipe, Value};
use controller::ur::Joints;
use std::io::{self, BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::fd::{AsFd, BorrowedFd};
use std::time::Duration;
use thiserror::Error;

/// The three ports of one UR controller the bridge talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArmAddrs {
    /// The RTDE interface (30004 on a real controller).
    pub rtde: SocketAddr,
    /// The script port (the secondary interface, 30002).
    pub script: SocketAddr,
    /// The dashboard server (29999).
    pub dashboard: SocketAddr,
}

impl ArmAddrs {
    /// A controller on UR's standard ports at `ip`.
    pub fn standard(ip: std::net::IpAddr) -> Self {
        Self {
            rtde: SocketAddr::new(ip, 30004),
            script: SocketAddr::new(ip, 30002),
            dashboard: SocketAddr::new(ip, 29999),
        }
    }
}

/// What went wrong with one arm's link.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The RTDE connection failed.
    #[error("RTDE: {0}")]
    Rtde(#[from] ClientError),
    /// The script port or the dashboard server failed.
    #[error("{port} at {addr}: {source}")]
    Port {
        /// Which port.
        port: &'static str,
        /// Its address.
        addr: SocketAddr,
        /// Why.
        source: io::Error,
    },
    /// The dashboard server answered a command with something else than expected.
    #[error("dashboard command {command:?} answered {reply:?}")]
    Dashboard {
        /// The command.
        command: String,
        /// Its reply.
        reply: String,
    },
}

/// The URScript program the bridge runs on each controller: `servoj` towards the six input
/// double registers from [`TARGET_REGISTER_BASE`] every controller period (`t` = 1 / `rate`),
/// with the RTDE watchdog armed on the counter register ([`WATCHDOG_REGISTER`]): writes slower
/// than `watchdog_hz` stop the program, so a bridge that stops commanding stops the arm. Stop,
/// not pause: a paused program resumed from the pendant would servo to whatever stale target
/// the registers still hold.
pub fn servo_program(rate: f64, watchdog_hz: f64) -> String {
    let reads: Vec<String> = (0..6)
        .map(|j| format!("read_input_float_register({})", TARGET_REGISTER_BASE + j))
        .collect();
    format!(
        "def lac_servo():\n  \
         # joint targets from the LAC bridge, tracked at the controller's rate\n  \
         rtde_set_watchdog(\"input_int_register_{WATCHDOG_REGISTER}\", {watchdog_hz}, \"stop\")\n  \
         while True:\n    \
         q = [{}]\n    \
         servoj(q, 0, 0, {}, 0.1, 300)\n  \
         end\n\
         end\n",
        reads.join(", "),
        1.0 / rate
    )
}

/// Sends `program` to the script port at `addr` and closes the connection.
///
/// # Errors
/// The connection or the write failed.
pub fn send_program(addr: SocketAddr, program: &str, timeout: Duration) -> Result<(), LinkError> {
    let port_err = |source| LinkError::Port {
        port: "script port",
        addr,
        source,
    };
    let mut stream = TcpStream::connect_timeout(&addr, timeout).map_err(port_err)?;
    stream.set_write_timeout(Some(timeout)).map_err(port_err)?;
    stream.write_all(program.as_bytes()).map_err(port_err)?;
    stream.flush().map_err(port_err)
}

/// A dashboard-server connection: one command per line, one reply line each.
#[derive(Debug)]
pub struct Dashboard {
    addr: SocketAddr,
    writer: TcpStream,
    reader: BufReader<TcpStream>,
    greeting: String,
}

impl Dashboard {
    /// Connects and reads the greeting.
    ///
    /// # Errors
    /// The connection failed or no greeting came within `timeout`.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Dashboard, LinkError> {
        let port_err = |source| LinkError::Port {
            port: "dashboard server",
            addr,
            source,
        };
        let stream = TcpStream::connect_timeout(&addr, timeout).map_err(port_err)?;
        stream.set_read_timeout(Some(timeout)).map_err(port_err)?;
        stream.set_write_timeout(Some(timeout)).map_err(port_err)?;
        let mut dashboard = Dashboard {
            addr,
            writer: stream.try_clone().map_err(port_err)?,
            reader: BufReader::new(stream),
            greeting: String::new(),
        };
        dashboard.greeting = dashboard.line()?;
        Ok(dashboard)
    }

    /// The greeting the server sent on connecting.
    pub fn greeting(&self) -> &str {
        &self.greeting
    }

    fn line(&mut self) -> Result<String, LinkError> {
        let mut line = String::new();
        let n = self
            .reader
            .read_line(&mut line)
            .map_err(|source| LinkError::Port {
                port: "dashboard server",
                addr: self.addr,
                source,
            })?;
        if n == 0 {
            return Err(LinkError::Port {
                port: "dashboard server",
                addr: self.addr,
                source: io::ErrorKind::UnexpectedEof.into(),
            });
        }
        Ok(line.trim_end().to_owned())
    }

    /// Sends one command and returns its reply line.
    ///
    /// # Errors
    /// The connection failed.
    pub fn command(&mut self, command: &str) -> Result<String, LinkError> {
        self.writer
            .write_all(format!("{command}\n").as_bytes())
            .map_err(|source| LinkError::Port {
                port: "dashboard server",
                addr: self.addr,
                source,
            })?;
        self.line()
    }

    /// Powers the arm on and releases its brakes, as an operator does on the pendant, and
    /// checks that it is running.
    ///
    /// # Errors
    /// A reply that is not the documented one.
    pub fn power_up(&mut self) -> Result<(), LinkError> {
        for (command, expected) in [
            ("power on", "Powering on"),
            ("brake release", "Brake releasing"),
            ("robotmode", "Robotmode: RUNNING"),
        ] {
            let reply = self.command(command)?;
            if reply != expected {
                return Err(LinkError::Dashboard {
                    command: command.to_owned(),
                    reply,
                });
            }
        }
        Ok(())
    }
}

/// One arm's RTDE link: its state streamed at the controller's rate, its joint targets written
/// to the servo program's registers.
#[derive(Debug)]
pub struct Link {
    client: RtdeClient,
    addrs: ArmAddrs,
    inputs: Recipe,
    outputs: Recipe,
    values: Vec<Value>,
    counter: i32,
    rate: f64,
    e_series: bool,
    skipped: u64,
}

impl Link {
    /// Connects to the controller at `addrs`, sets up the state outputs at its rate (500 Hz for
    /// an e-Series controller, 125 Hz for a CB3, by its version) and the joint-target inputs, and
    /// starts synchronisation.
    ///
    /// # Errors
    /// The connection or a setup step failed.
    pub fn connect(addrs: ArmAddrs, config: ClientConfig) -> Result<Link, LinkError> {
        let mut client = RtdeClient::connect(addrs.rtde, config)?;
        let e_series = client.controller_version()?.is_e_series();
        let rate = if e_series { 500.0 } else { 125.0 };
        let outputs = client.setup_outputs(&STATE_OUTPUTS, rate)?;
        let inputs = client.setup_inputs(&joint_target_inputs())?;
        client.start()?;
        Ok(Link {
            client,
            addrs,
            values: Vec::with_capacity(outputs.names().len()),
            inputs,
            outputs,
            counter: 0,
            rate,
            e_series,
            skipped: 0,
        })
    }

    /// The controller's ports.
    pub fn addrs(&self) -> &ArmAddrs {
        &self.addrs
    }

    /// The controller's rate, Hz: the rate state arrives and targets must be written at.
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Whether the controller is an e-Series one.
    pub fn is_e_series(&self) -> bool {
        self.e_series
    }

    /// The controller's newest state: waits at most the read timeout for a package, then skips
    /// to the newest one already received (see [`RtdeClient::receive_latest_into`]). A loop that
    /// read one package per arm per cycle would keep, forever, any backlog it once fell into.
    ///
    /// # Errors
    /// The connection failed, timed out or sent a package that does not decode.
    pub fn read(&mut self) -> Result<RobotState, LinkError> {
        let (_, skipped) = self.client.receive_latest_into(&mut self.values)?;
        self.skipped += skipped as u64;
        Ok(RobotState::from_values(&self.outputs, &self.values)?)
    }

    /// The newest state already received, without waiting: `None` if no whole package has
    /// arrived since the last read (see [`RtdeClient::try_receive_latest_into`]).
    ///
    /// # Errors
    /// The connection failed or sent a package that does not decode.
    pub fn poll(&mut self) -> Result<Option<RobotState>, LinkError> {
        match self.client.try_receive_latest_into(&mut self.values)? {
            Some((_, skipped)) => {
                self.skipped += skipped as u64;
                Ok(Some(RobotState::from_values(&self.outputs, &self.values)?))
            }
            None => Ok(None),
        }
    }

    /// How long [`Link::read`] waits for a package.
    pub fn read_timeout(&self) -> Duration {
        self.client.config().read_timeout
    }

    /// State packages [`Link::read`] and [`Link::poll`] skipped as older than a newer one
    /// already received, since the link connected.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Writes joint targets to the servo program's registers, with the next watchdog count.
    ///
    /// # Errors
    /// The connection failed.
    pub fn write(&mut self, q: &Joints) -> Result<(), LinkError> {
        self.counter = self.counter.wrapping_add(1);
        let q: [f64; 6] = std::array::from_fn(|j| q[j]);
        let values = joint_target_values(&q, self.counter);
        self.client.send_inputs(&self.inputs, &values)?;
        Ok(())
    }

    /// Sends the servo program to the controller's script port (call after writing the first
    /// targets: the program servos to whatever the registers hold).
    ///
    /// # Errors
    /// The script port failed.
    pub fn start_program(&self, timeout: Duration) -> Result<(), LinkError> {
        send_program(self.addrs.script, &servo_program(self.rate, 10.0), timeout)
    }
}

/// The link's socket, to wait on beside the other arm's (see [`RtdeClient`]'s `AsFd`).
impl AsFd for Link {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.client.as_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulator::script::{WatchdogAction, parse_program};

    #[test]
    fn the_servo_program_reads_the_target_registers_and_arms_the_watchdog() {
        let text = servo_program(500.0, 10.0);
        assert!(text.contains("servoj(q, 0, 0, 0.002, 0.1, 300)"), "{text}");
        let program = parse_program(&text).expect("the emulator runs it");
        assert_eq!(program.targets, [24, 25, 26, 27, 28, 29]);
        let watchdog = program.watchdog.expect("armed");
        assert_eq!(watchdog.frequency, 10.0);
        assert_eq!(watchdog.action, WatchdogAction::Stop);
    }
}
