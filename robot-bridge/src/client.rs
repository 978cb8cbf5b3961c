//! A blocking RTDE client over TCP, following the guide's two stages: the setup procedure
//! (protocol version, controller version, output and input recipes, start) and the
//! synchronisation loop (data packages both ways, text messages, pause).
//!
//! One client is one TCP connection; reconnecting is creating a new client. Every read is bounded
//! by the configured timeout, so a silent controller is an error, not a hang. The client runs on
//! the caller's thread and knows nothing of async runtimes; it also knows nothing of the control
//! law: it moves named, typed values.

use crate::rtde::frame::{FrameError, FrameReader};
use crate::rtde::{
    ClientPackage, ControllerVersion, DecodeError, EncodeError, FieldType, PROTOCOL_VERSION,
    PackageType, Recipe, ServerPackage, TextMessage, Value,
};
use std::collections::VecDeque;
use std::io::{self, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::fd::{AsFd, BorrowedFd};
use std::time::Duration;
use thiserror::Error;

/// The state outputs the bridge streams from each arm.
pub const STATE_OUTPUTS: [&str; 9] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "actual_TCP_pose",
    "actual_TCP_force",
    "robot_mode",
    "safety_mode",
    "runtime_state",
    "robot_status_bits",
];

/// The first input double register of the joint targets: the guide reserves registers 24-47 for
/// external RTDE clients (0-23 are for fieldbus and PLC interfaces).
pub const TARGET_REGISTER_BASE: usize = 24;

/// The input int register the bridge's watchdog counter is written to.
pub const WATCHDOG_REGISTER: usize = 24;

/// The input recipe for joint targets: six double registers from [`TARGET_REGISTER_BASE`], then the
/// watchdog int register.
pub fn joint_target_inputs() -> [String; 7] {
    std::array::from_fn(|i| {
        if i < 6 {
            format!("input_double_register_{}", TARGET_REGISTER_BASE + i)
        } else {
            format!("input_int_register_{WATCHDOG_REGISTER}")
        }
    })
}

/// Values for [`joint_target_inputs`]: the joint targets, then the watchdog counter.
pub fn joint_target_values(q: &[f64; 6], counter: i32) -> [Value; 7] {
    std::array::from_fn(|i| {
        if i < 6 {
            Value::Double(q[i])
        } else {
            Value::Int32(counter)
        }
    })
}

/// Timeouts of one client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientConfig {
    /// How long to wait for the TCP connection.
    pub connect_timeout: Duration,
    /// How long any one read may wait for bytes.
    pub read_timeout: Duration,
    /// How long any one write may block.
    pub write_timeout: Duration,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            connect_timeout: Duration::from_secs(1),
            read_timeout: Duration::from_secs(1),
            write_timeout: Duration::from_secs(1),
        }
    }
}

/// What went wrong talking to a controller.
#[derive(Debug, Error)]
pub enum ClientError {
    /// The TCP connection could not be made.
    #[error("cannot connect to {addr}: {source}")]
    Connect {
        /// The controller's address.
        addr: SocketAddr,
        /// Why.
        source: io::Error,
    },
    /// The controller closed the connection.
    #[error("the controller closed the connection")]
    Closed,
    /// The controller closed the connection inside a package.
    #[error("the controller closed the connection {got} bytes into a package")]
    ClosedMidPackage {
        /// Bytes of the unfinished package.
        got: usize,
    },
    /// Nothing arrived within the read timeout.
    #[error("no {waiting_for} from the controller within {timeout:?}")]
    Timeout {
        /// What was awaited.
        waiting_for: &'static str,
        /// The read timeout.
        timeout: Duration,
    },
    /// A read or write failed.
    #[error("connection failed: {0}")]
    Io(io::Error),
    /// The controller sent bytes that are not a valid package.
    #[error("invalid package from the controller: {0}")]
    Decode(#[from] DecodeError),
    /// A request could not be encoded.
    #[error("cannot encode the request: {0}")]
    Encode(#[from] EncodeError),
    /// The controller refused the protocol version.
    #[error("the controller refused RTDE protocol version {version}")]
    ProtocolRefused {
        /// The version asked for.
        version: u16,
    },
    /// A setup reply had an unexpected shape or refused fields.
    #[error("{setup} recipe refused: {reason}")]
    RecipeRefused {
        /// `outputs` or `inputs`.
        setup: &'static str,
        /// Which fields were refused and why, or what else was wrong.
        reason: String,
    },
    /// The controller answered `accepted = 0`.
    #[error("the controller refused {request}")]
    Refused {
        /// The request.
        request: &'static str,
    },
    /// A reply of another type than the request's arrived.
    #[error("expected a reply to {expected}, got {got}")]
    UnexpectedReply {
        /// The request's package type.
        expected: &'static str,
        /// The package type received.
        got: &'static str,
    },
    /// A data package for a recipe this client did not set up.
    #[error("data package for unknown output recipe {0}")]
    UnknownRecipe(u8),
    /// Receiving data before an output recipe was set up.
    #[error("no output recipe is set up")]
    NoOutputRecipe,
    /// A state field is missing from the output recipe or has another type.
    #[error("output recipe has no {field} of the expected type")]
    MissingField {
        /// The field.
        field: &'static str,
    },
}

impl ClientError {
    fn from_frame(e: FrameError, waiting_for: &'static str, timeout: Duration) -> ClientError {
        match e {
            FrameError::Closed => ClientError::Closed,
            FrameError::ClosedMidPackage { got } => ClientError::ClosedMidPackage { got },
            FrameError::Timeout => ClientError::Timeout {
                waiting_for,
                timeout,
            },
            FrameError::Header(d) => ClientError::Decode(d),
            FrameError::Io(e) if is_disconnect(&e) => ClientError::Closed,
            FrameError::Io(e) => ClientError::Io(e),
        }
    }
}

fn is_disconnect(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionReset
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::BrokenPipe
            | io::ErrorKind::UnexpectedEof
    )
}

/// One output data package, decoded against the output recipe.
#[derive(Debug, Clone, PartialEq)]
pub struct DataPackage {
    /// The recipe id.
    pub recipe_id: u8,
    /// Values in recipe order.
    pub values: Vec<Value>,
}

/// Data packages kept while a request waits for its reply; older ones are dropped.
const PENDING_DATA: usize = 64;

/// A connected RTDE client.
#[derive(Debug)]
pub struct RtdeClient {
    writer: TcpStream,
    reader: FrameReader<TcpStream>,
    config: ClientConfig,
    out: Vec<u8>,
    output: Option<Recipe>,
    pending: VecDeque<DataPackage>,
    texts: VecDeque<TextMessage>,
}

impl RtdeClient {
    /// Connects to the controller at `addr` and negotiates protocol version 2.
    pub fn connect(addr: SocketAddr, config: ClientConfig) -> Result<RtdeClient, ClientError> {
        let connect_err = |source| ClientError::Connect { addr, source };
        let stream =
            TcpStream::connect_timeout(&addr, config.connect_timeout).map_err(connect_err)?;
        stream.set_nodelay(true).map_err(connect_err)?;
        stream
            .set_read_timeout(Some(config.read_timeout))
            .map_err(connect_err)?;
        stream
            .set_write_timeout(Some(config.write_timeout))
            .map_err(connect_err)?;
        let reader = FrameReader::new(stream.try_clone().map_err(connect_err)?);
        let mut client = RtdeClient {
            writer: stream,
            reader,
            config,
            out: Vec::with_capacity(256),
            output: None,
            pending: VecDeque::new(),
            texts: VecDeque::new(),
        };
        let reply = client.request(
            &ClientPackage::RequestProtocolVersion {
                version: PROTOCOL_VERSION,
            },
            "protocol version reply",
        )?;
        match reply {
            ServerPackage::ProtocolVersion { accepted: true } => Ok(client),
            _ => Err(ClientError::ProtocolRefused {
                version: PROTOCOL_VERSION,
            }),
        }
    }

    /// The controller's software version.
    pub fn controller_version(&mut self) -> Result<ControllerVersion, ClientError> {
        match self.request(&ClientPackage::GetUrcontrolVersion, "controller version")? {
            ServerPackage::UrcontrolVersion(v) => Ok(v),
            other => Err(unexpected(PackageType::GetUrcontrolVersion, &other)),
        }
    }

    /// Sets up the output recipe streamed at `frequency` Hz. Every name must be known to the
    /// controller; the recipe replaces any earlier one.
    pub fn setup_outputs<S: AsRef<str>>(
        &mut self,
        names: &[S],
        frequency: f64,
    ) -> Result<Recipe, ClientError> {
        let names: Vec<String> = names.iter().map(|s| s.as_ref().to_owned()).collect();
        let reply = self.request(
            &ClientPackage::SetupOutputs {
                frequency,
                names: names.clone(),
            },
            "output setup reply",
        )?;
        let ServerPackage::SetupOutputs { recipe_id, types } = reply else {
            return Err(unexpected(PackageType::SetupOutputs, &reply));
        };
        let recipe = recipe_from_reply("outputs", names, recipe_id, &types)?;
        self.output = Some(recipe.clone());
        Ok(recipe)
    }

    /// Sets up an input recipe. Every name must be known and not written by another client.
    pub fn setup_inputs<S: AsRef<str>>(&mut self, names: &[S]) -> Result<Recipe, ClientError> {
        let names: Vec<String> = names.iter().map(|s| s.as_ref().to_owned()).collect();
        let reply = self.request(
            &ClientPackage::SetupInputs {
                names: names.clone(),
            },
            "input setup reply",
        )?;
        let ServerPackage::SetupInputs { recipe_id, types } = reply else {
            return Err(unexpected(PackageType::SetupInputs, &reply));
        };
        recipe_from_reply("inputs", names, recipe_id, &types)
    }

    /// Starts synchronisation: output data packages begin to arrive.
    pub fn start(&mut self) -> Result<(), ClientError> {
        match self.request(&ClientPackage::Start, "start reply")? {
            ServerPackage::Start { accepted: true } => Ok(()),
            ServerPackage::Start { accepted: false } => {
                Err(ClientError::Refused { request: "start" })
            }
            other => Err(unexpected(PackageType::Start, &other)),
        }
    }

    /// Pauses synchronisation. Data packages already sent are dropped.
    pub fn pause(&mut self) -> Result<(), ClientError> {
        let reply = self.request(&ClientPackage::Pause, "pause reply")?;
        self.pending.clear();
        match reply {
            ServerPackage::Pause { accepted: true } => Ok(()),
            ServerPackage::Pause { accepted: false } => {
                Err(ClientError::Refused { request: "pause" })
            }
            other => Err(unexpected(PackageType::Pause, &other)),
        }
    }

    /// Sends input values for `recipe` (one per field, of its type). The package is encoded into
    /// the client's own buffer, so once it has grown to the recipe's size, sending allocates
    /// nothing.
    pub fn send_inputs(&mut self, recipe: &Recipe, values: &[Value]) -> Result<(), ClientError> {
        self.out.clear();
        crate::rtde::write_package(&mut self.out, PackageType::DataPackage, |out| {
            out.push(recipe.id());
            recipe.encode_values(values, out)
        })?;
        self.write_out()
    }

    /// Sends a text message to the controller's log.
    pub fn send_text(&mut self, message: TextMessage) -> Result<(), ClientError> {
        self.send(&ClientPackage::TextMessage(message))
    }

    /// The next output data package, waiting at most the read timeout for it. Text messages that
    /// arrive meanwhile are kept for [`RtdeClient::take_text_messages`].
    pub fn receive(&mut self) -> Result<DataPackage, ClientError> {
        let mut values = Vec::new();
        let recipe_id = self.receive_into(&mut values)?;
        Ok(DataPackage { recipe_id, values })
    }

    /// As [`RtdeClient::receive`], decoding into `values` (cleared first) and returning the recipe
    /// id: once `values` has room for the recipe, receiving allocates nothing.
    pub fn receive_into(&mut self, values: &mut Vec<Value>) -> Result<u8, ClientError> {
        if let Some(p) = self.pending.pop_front() {
            values.clear();
            values.extend_from_slice(&p.values);
            return Ok(p.recipe_id);
        }
        let recipe = self.output.as_ref().ok_or(ClientError::NoOutputRecipe)?;
        let timeout = self.config.read_timeout;
        loop {
            let bytes = self
                .reader
                .read_package()
                .map_err(|e| ClientError::from_frame(e, "data package", timeout))?;
            if let Some((recipe_id, payload)) = crate::rtde::borrow_data_package(bytes)? {
                if recipe_id != recipe.id() {
                    return Err(ClientError::UnknownRecipe(recipe_id));
                }
                recipe.decode_values_into(payload, values)?;
                return Ok(recipe_id);
            }
            match ServerPackage::decode(bytes)? {
                ServerPackage::TextMessage(t) => self.texts.push_back(t),
                other => {
                    return Err(ClientError::UnexpectedReply {
                        expected: PackageType::DataPackage.name(),
                        got: other.package_type().name(),
                    });
                }
            }
        }
    }

    /// The newest data package already received, without waiting: `None` if no whole one has
    /// arrived since the last receive. A control loop that fell behind by a package (or started
    /// behind) acts on the controller's latest state rather than on a queue of old ones. Returns
    /// the recipe id and how many older packages were skipped.
    ///
    /// # Errors
    /// As [`RtdeClient::receive_into`]; also the socket refusing to switch between blocking and
    /// non-blocking reads.
    pub fn try_receive_latest_into(
        &mut self,
        values: &mut Vec<Value>,
    ) -> Result<Option<(u8, usize)>, ClientError> {
        let socket = self.reader.get_ref();
        socket.set_nonblocking(true).map_err(ClientError::Io)?;
        let mut newest = None;
        let mut count = 0;
        let drained = loop {
            match self.receive_into(values) {
                Ok(id) => {
                    newest = Some(id);
                    count += 1;
                }
                Err(ClientError::Timeout { .. }) => break Ok(()),
                Err(e) => break Err(e),
            }
        };
        self.reader
            .get_ref()
            .set_nonblocking(false)
            .map_err(ClientError::Io)?;
        drained?;
        Ok(newest.map(|id| (id, count - 1)))
    }

    /// As [`RtdeClient::receive_into`], then on to the newest data package already received (see
    /// [`RtdeClient::try_receive_latest_into`]). Returns the recipe id and how many older
    /// packages were skipped.
    ///
    /// # Errors
    /// As [`RtdeClient::try_receive_latest_into`].
    pub fn receive_latest_into(
        &mut self,
        values: &mut Vec<Value>,
    ) -> Result<(u8, usize), ClientError> {
        let first = self.receive_into(values)?;
        Ok(match self.try_receive_latest_into(values)? {
            Some((id, skipped)) => (id, skipped + 1),
            None => (first, 0),
        })
    }

    /// Text messages received so far, oldest first.
    pub fn take_text_messages(&mut self) -> Vec<TextMessage> {
        self.texts.drain(..).collect()
    }

    /// The timeouts the client was connected with.
    pub fn config(&self) -> &ClientConfig {
        &self.config
    }

    /// The output recipe, once set up.
    pub fn output_recipe(&self) -> Option<&Recipe> {
        self.output.as_ref()
    }

    fn decode_data(&self, recipe_id: u8, payload: &[u8]) -> Result<DataPackage, ClientError> {
        let recipe = self.output.as_ref().ok_or(ClientError::NoOutputRecipe)?;
        if recipe.id() != recipe_id {
            return Err(ClientError::UnknownRecipe(recipe_id));
        }
        Ok(DataPackage {
            recipe_id,
            values: recipe.decode_values(payload)?,
        })
    }

    fn send(&mut self, package: &ClientPackage) -> Result<(), ClientError> {
        self.out.clear();
        package.encode(&mut self.out)?;
        self.write_out()
    }

    fn write_out(&mut self) -> Result<(), ClientError> {
        self.writer.write_all(&self.out).map_err(|e| {
            if is_disconnect(&e) {
                ClientError::Closed
            } else {
                ClientError::Io(e)
            }
        })
    }

    fn read(&mut self, waiting_for: &'static str) -> Result<ServerPackage, ClientError> {
        let timeout = self.config.read_timeout;
        let bytes = self
            .reader
            .read_package()
            .map_err(|e| ClientError::from_frame(e, waiting_for, timeout))?;
        Ok(ServerPackage::decode(bytes)?)
    }

    /// Sends a request and waits for the reply of the same package type, keeping data packages
    /// and text messages that arrive first.
    fn request(
        &mut self,
        package: &ClientPackage,
        waiting_for: &'static str,
    ) -> Result<ServerPackage, ClientError> {
        self.send(package)?;
        let want = package.package_type();
        loop {
            let reply = self.read(waiting_for)?;
            match reply {
                ServerPackage::TextMessage(t) => self.texts.push_back(t),
                ServerPackage::Data { recipe_id, payload } => {
                    let data = self.decode_data(recipe_id, &payload)?;
                    if self.pending.len() == PENDING_DATA {
                        self.pending.pop_front();
                    }
                    self.pending.push_back(data);
                }
                reply if reply.package_type() == want => return Ok(reply),
                other => return Err(unexpected(want, &other)),
            }
        }
    }
}

/// The connection's socket, to wait on with `poll(2)` beside other links. Readable means bytes
/// arrived, not necessarily a whole package: [`RtdeClient::try_receive_latest_into`] says.
impl AsFd for RtdeClient {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.reader.get_ref().as_fd()
    }
}

fn unexpected(want: PackageType, got: &ServerPackage) -> ClientError {
    ClientError::UnexpectedReply {
        expected: want.name(),
        got: got.package_type().name(),
    }
}

fn recipe_from_reply(
    setup: &'static str,
    names: Vec<String>,
    recipe_id: u8,
    types: &[FieldType],
) -> Result<Recipe, ClientError> {
    if types.len() != names.len() {
        return Err(ClientError::RecipeRefused {
            setup,
            reason: format!("{} types for {} names", types.len(), names.len()),
        });
    }
    let refused: Vec<String> = names
        .iter()
        .zip(types)
        .filter(|(_, t)| matches!(t, FieldType::NotFound | FieldType::InUse))
        .map(|(n, t)| format!("{n} {}", t.name()))
        .collect();
    if !refused.is_empty() {
        return Err(ClientError::RecipeRefused {
            setup,
            reason: refused.join(", "),
        });
    }
    Recipe::new(recipe_id, names, types).ok_or_else(|| ClientError::RecipeRefused {
        setup,
        reason: format!("invalid recipe id {recipe_id}"),
    })
}

/// One arm's state from a data package of a recipe holding [`STATE_OUTPUTS`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Controller time since boot, s.
    pub timestamp: f64,
    /// Joint positions, rad.
    pub actual_q: [f64; 6],
    /// Joint velocities, rad/s.
    pub actual_qd: [f64; 6],
    /// Tool pose in the base frame, `[x, y, z, rx, ry, rz]` (m, rotation vector).
    pub actual_tcp_pose: [f64; 6],
    /// Wrench at the tool, base frame, `[Fx, Fy, Fz, Tx, Ty, Tz]` (N, N·m).
    pub actual_tcp_force: [f64; 6],
    /// Robot mode (7 running).
    pub robot_mode: i32,
    /// Safety mode (1 normal, 3 protective stop).
    pub safety_mode: i32,
    /// Runtime state (1 stopped, 2 playing).
    pub runtime_state: u32,
    /// Robot status bits (bit 0 power on, bit 1 program running).
    pub robot_status_bits: u32,
}

impl RobotState {
    /// Reads the state fields from `values` of `recipe`, wherever they sit in it.
    pub fn from_values(recipe: &Recipe, values: &[Value]) -> Result<RobotState, ClientError> {
        let get = |field: &'static str| {
            recipe
                .index_of(field)
                .and_then(|i| values.get(i))
                .copied()
                .ok_or(ClientError::MissingField { field })
        };
        let vec6 = |field| match get(field)? {
            Value::Vector6d(v) => Ok(v),
            _ => Err(ClientError::MissingField { field }),
        };
        let int = |field| match get(field)? {
            Value::Int32(v) => Ok(v),
            _ => Err(ClientError::MissingField { field }),
        };
        let uint = |field| match get(field)? {
            Value::Uint32(v) => Ok(v),
            _ => Err(ClientError::MissingField { field }),
        };
        Ok(RobotState {
            timestamp: get("timestamp")?
                .as_f64()
                .ok_or(ClientError::MissingField { field: "timestamp" })?,
            actual_q: vec6("actual_q")?,
            actual_qd: vec6("actual_qd")?,
            actual_tcp_pose: vec6("actual_TCP_pose")?,
            actual_tcp_force: vec6("actual_TCP_force")?,
            robot_mode: int("robot_mode")?,
            safety_mode: int("safety_mode")?,
            runtime_state: uint("runtime_state")?,
            robot_status_bits: uint("robot_status_bits")?,
        })
    }
}
