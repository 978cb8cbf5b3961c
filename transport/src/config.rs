//! Zenoh configs and opening sessions: a role, endpoints, and the loopback-safety checks.

use std::fmt;
use std::net::{IpAddr, Ipv4Addr, TcpListener, ToSocketAddrs};
use std::path::PathBuf;
use std::time::Duration;

use serde_json::Value;
use zenoh::{Config, Session, Wait};

use crate::TransportError;

/// `configs/zenoh/local.json5`, the default for one machine, embedded: the learner's router on
/// `tcp/127.0.0.1:7447`, clients connecting there with a retrying connect, no scouting.
///
/// For a process that is given no config file of its own; write it out or parse it with
/// [`zenoh::Config::from_json5`].
pub const LOCAL_JSON5: &str = include_str!("../../configs/zenoh/local.json5");

/// `scouting/multicast/enabled`: UDP multicast discovery, which LAC never uses.
const MULTICAST_ENABLED: &str = "scouting/multicast/enabled";
/// `scouting/gossip/enabled`: learning endpoints from connected nodes, which LAC never uses.
const GOSSIP_ENABLED: &str = "scouting/gossip/enabled";
const LISTEN_ENDPOINTS: &str = "listen/endpoints";
const CONNECT_ENDPOINTS: &str = "connect/endpoints";

/// How a session takes part in the Zenoh network (Zenoh's `mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Routes for everyone connected to it and listens for them: the learner (or `zenohd`).
    Router,
    /// Connects to one router and goes through it for everything: actors, the dashboard, the
    /// robot bridge.
    Client,
    /// Connects to the endpoints it is given and talks to them directly, routing for no one.
    /// Like a router it needs listen endpoints of its own (Zenoh's default listens on every
    /// interface, which is refused), or a file giving peers none (`peer: []`).
    Peer,
}

impl Role {
    /// Zenoh's name for the mode.
    pub fn mode(self) -> &'static str {
        match self {
            Role::Router => "router",
            Role::Client => "client",
            Role::Peer => "peer",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.mode())
    }
}

/// What [`open`] needs: a config file (optional), the role, and endpoints that override the
/// file's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TransportConfig {
    /// A Zenoh config file (JSON5, JSON or YAML, by its extension); `None` starts from an empty
    /// config, i.e. Zenoh's defaults, which then need `listen` for a router.
    pub file: Option<PathBuf>,
    /// The session's mode; it overrides the file's `mode`.
    pub role: Role,
    /// Endpoints to listen on (`tcp/127.0.0.1:7447`); when not empty they replace the file's
    /// `listen/endpoints`.
    pub listen: Vec<String>,
    /// Endpoints to connect to; when not empty they replace the file's `connect/endpoints`.
    pub connect: Vec<String>,
}

impl TransportConfig {
    /// A router listening on `listen` (e.g. `tcp/127.0.0.1:7447`), from an empty config.
    pub fn router(listen: &str) -> Self {
        TransportConfig {
            file: None,
            role: Role::Router,
            listen: vec![listen.to_owned()],
            connect: Vec::new(),
        }
    }

    /// A client of the router at `connect` (e.g. `tcp/127.0.0.1:7447`), from an empty config.
    pub fn client(connect: &str) -> Self {
        TransportConfig {
            file: None,
            role: Role::Client,
            listen: Vec::new(),
            connect: vec![connect.to_owned()],
        }
    }
}

/// A checked config with the endpoints it resolves to for its role.
struct Resolved {
    config: Config,
    listen: Vec<String>,
    connect: Vec<String>,
}

/// The Zenoh config [`open`] would open `cfg` with, after every override and check.
///
/// Starts from `cfg.file` (or an empty config) and:
/// - refuses `scouting/multicast/enabled: true` and `scouting/gossip/enabled: true`, then sets
///   both to false (Zenoh's defaults are true);
/// - sets `mode` from `cfg.role` and replaces `listen/endpoints` and `connect/endpoints` with
///   `cfg.listen` and `cfg.connect` where those are not empty;
/// - makes listening fail `open` at once when an endpoint cannot be bound
///   (`listen/timeout_ms: 0`, `listen/exit_on_failure: true`);
/// - for a router, unless the file sets it, `scouting/delay: 0`: Zenoh's router `open` sleeps
///   that long (500 ms by default) after binding, for scouting, which is off;
/// - for a client, unless the file sets them: a connect that retries forever
///   (`connect/timeout_ms: -1`, `connect/exit_on_failure: false`) every 250 ms to 1 s
///   (`connect/retry`);
/// - refuses any listen endpoint, the file's, the override's or Zenoh's default, on an
///   unspecified (all-interfaces) address: `0.0.0.0`, `[::]`.
///
/// The error names the offending key and the allowed values.
pub fn resolve(cfg: &TransportConfig) -> Result<Config, TransportError> {
    resolve_checked(cfg).map(|resolved| resolved.config)
}

/// Opens a Zenoh session for `cfg`, with the config [`resolve`] makes of it.
///
/// A router or peer returns once its listeners are bound; one that cannot bind fails with an
/// error naming its endpoints. A client returns once it has reached a router: with the default
/// retrying connect it waits as long as that takes (run it on its own thread to bound the
/// wait), and it reconnects by itself whenever the router goes away and comes back.
pub fn open(cfg: &TransportConfig) -> Result<Session, TransportError> {
    open_resolved(cfg.role, resolve_checked(cfg)?)
}

/// Opens a client session of the router at `connect` (e.g. `tcp/127.0.0.1:7447`) that gives up
/// after `timeout` instead of retrying forever, with every other setting [`resolve`] makes.
///
/// For a caller whose router is already listening (a benchmark's, in its own process): there
/// a connect that never returns would hide a fault instead of reporting it.
///
/// # Errors
/// [`TransportError::Open`] when no router answered within `timeout`; the config errors of
/// [`resolve`].
pub fn open_client_within(connect: &str, timeout: Duration) -> Result<Session, TransportError> {
    let cfg = TransportConfig::client(connect);
    let mut resolved = resolve_checked(&cfg)?;
    let ms = u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX);
    set(&mut resolved.config, "connect/timeout_ms", &Value::from(ms))?;
    set(
        &mut resolved.config,
        "connect/exit_on_failure",
        &Value::Bool(true),
    )?;
    open_resolved(cfg.role, resolved)
}

fn open_resolved(role: Role, resolved: Resolved) -> Result<Session, TransportError> {
    let Resolved {
        config,
        listen,
        connect,
    } = resolved;
    zenoh::open(config)
        .wait()
        .map_err(|err| TransportError::Open {
            role,
            listen,
            connect,
            message: err.to_string(),
        })
}

fn resolve_checked(cfg: &TransportConfig) -> Result<Resolved, TransportError> {
    let mut config = match &cfg.file {
        Some(path) => Config::from_file(path).map_err(|err| TransportError::File {
            path: path.clone(),
            message: err.to_string(),
        })?,
        None => Config::default(),
    };

    refuse_true(&config, MULTICAST_ENABLED, "multicast scouting")?;
    refuse_true(&config, GOSSIP_ENABLED, "gossip scouting")?;

    set(&mut config, "mode", &Value::from(cfg.role.mode()))?;
    if !cfg.listen.is_empty() {
        set(
            &mut config,
            LISTEN_ENDPOINTS,
            &Value::from(cfg.listen.clone()),
        )?;
    }
    if !cfg.connect.is_empty() {
        set(
            &mut config,
            CONNECT_ENDPOINTS,
            &Value::from(cfg.connect.clone()),
        )?;
    }
    set(&mut config, MULTICAST_ENABLED, &Value::Bool(false))?;
    set(&mut config, GOSSIP_ENABLED, &Value::Bool(false))?;
    set(&mut config, "listen/timeout_ms", &Value::from(0))?;
    set(&mut config, "listen/exit_on_failure", &Value::Bool(true))?;
    if cfg.role == Role::Router && get(&config, "scouting/delay")?.is_null() {
        // A router's open otherwise sleeps this long (500 ms) for scouting that is off.
        set(&mut config, "scouting/delay", &Value::from(0))?;
    }
    if cfg.role == Role::Client {
        set_unless_given(&mut config, cfg.role, "connect/timeout_ms", Value::from(-1))?;
        set_unless_given(
            &mut config,
            cfg.role,
            "connect/exit_on_failure",
            Value::Bool(false),
        )?;
        if get(&config, "connect/retry")?.is_null() {
            let retry = serde_json::json!({
                "period_init_ms": 250,
                "period_max_ms": 1000,
                "period_increase_factor": 2.0,
            });
            set(&mut config, "connect/retry", &retry)?;
        }
    }

    let listen = endpoints(&config, LISTEN_ENDPOINTS, cfg.role)?;
    for endpoint in &listen {
        if listens_everywhere(endpoint) {
            let origin = if cfg.listen.is_empty() {
                " (from the config file, or Zenoh's default for a router or peer whose config \
                 names no listen endpoint)"
            } else {
                ""
            };
            return Err(TransportError::Config {
                key: LISTEN_ENDPOINTS.to_owned(),
                problem: format!("`{endpoint}` listens on every interface{origin}"),
                allowed: "endpoints on a loopback address (tcp/127.0.0.1:PORT, tcp/[::1]:PORT) \
                          or on one interface's own address"
                    .to_owned(),
            });
        }
    }
    let connect = endpoints(&config, CONNECT_ENDPOINTS, cfg.role)?;
    Ok(Resolved {
        config,
        listen,
        connect,
    })
}

/// A port on 127.0.0.1 that was free a moment ago, for tests: binds port 0, reads the port the
/// system chose, and closes the socket.
///
/// Racy by nature (another process may take the port before the caller binds it), which is fine
/// for tests on one machine; never use it to pick a production port.
///
/// # Panics
///
/// If no socket can be bound on 127.0.0.1 at all (no loopback interface).
pub fn free_loopback_port() -> u16 {
    TcpListener::bind((Ipv4Addr::LOCALHOST, 0))
        .and_then(|listener| listener.local_addr())
        .map(|addr| addr.port())
        .expect("a TCP socket can be bound on 127.0.0.1")
}

/// The JSON value of `key` in `config` (`null` when unset).
fn get(config: &Config, key: &str) -> Result<Value, TransportError> {
    let json = config.get_json(key).map_err(|err| TransportError::Config {
        key: key.to_owned(),
        problem: format!("cannot be read: {err}"),
        allowed: "a key of Zenoh 1.10's config".to_owned(),
    })?;
    serde_json::from_str(&json).map_err(|err| TransportError::Config {
        key: key.to_owned(),
        problem: format!("Zenoh returned unreadable JSON: {err}"),
        allowed: "a key of Zenoh 1.10's config".to_owned(),
    })
}

/// Sets `key` to `value`, or says why Zenoh would not take it.
fn set(config: &mut Config, key: &str, value: &Value) -> Result<(), TransportError> {
    config
        .insert_json5(key, &value.to_string())
        .map_err(|err| TransportError::Config {
            key: key.to_owned(),
            problem: format!("Zenoh refuses {value}: {err}"),
            allowed: "values of the type Zenoh 1.10 expects there (endpoints as `proto/address`)"
                .to_owned(),
        })
}

/// Sets the mode-dependent `key` to `value` unless the config already gives it for `role`.
fn set_unless_given(
    config: &mut Config,
    role: Role,
    key: &str,
    value: Value,
) -> Result<(), TransportError> {
    if for_role(get(config, key)?, role).is_null() {
        set(config, key, &value)?;
    }
    Ok(())
}

/// Refuses a config whose `key` is set to true.
fn refuse_true(config: &Config, key: &str, what: &str) -> Result<(), TransportError> {
    if get(config, key)? == Value::Bool(true) {
        return Err(TransportError::Config {
            key: key.to_owned(),
            problem: format!("true turns {what} on, and LAC sends nothing beyond named endpoints"),
            allowed: "false, or leave it out (lac-transport sets it false)".to_owned(),
        });
    }
    Ok(())
}

/// The value a mode-dependent setting takes for `role`: the value itself, or its `router`,
/// `peer` or `client` entry.
fn for_role(value: Value, role: Role) -> Value {
    match value {
        Value::Object(mut modes) => modes.remove(role.mode()).unwrap_or(Value::Null),
        value => value,
    }
}

/// The endpoints a mode-dependent endpoint list (`listen/endpoints`, `connect/endpoints`) holds
/// for `role`, groups flattened.
fn endpoints(config: &Config, key: &str, role: Role) -> Result<Vec<String>, TransportError> {
    let mut found = Vec::new();
    let mut pending = vec![for_role(get(config, key)?, role)];
    while let Some(value) = pending.pop() {
        match value {
            Value::Null => {}
            Value::String(endpoint) => found.push(endpoint),
            Value::Array(items) => pending.extend(items.into_iter().rev()),
            other => {
                return Err(TransportError::Config {
                    key: key.to_owned(),
                    problem: format!("unexpected value {other}"),
                    allowed: "a list of endpoints, or one per mode".to_owned(),
                });
            }
        }
    }
    Ok(found)
}

/// Whether listening on `endpoint` (`proto/host:port?config#metadata`) binds every interface:
/// an empty host or one that is (or numerically spells) `0.0.0.0` or `::`.
fn listens_everywhere(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, rest)| rest);
    let address = address.split(['?', '#']).next().unwrap_or(address);
    let host = match address.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or(rest),
        None => address.rsplit_once(':').map_or(address, |(host, _)| host),
    };
    if host.is_empty() {
        return true;
    }
    if let Ok(ip) = host.parse::<IpAddr>() {
        return ip.to_canonical().is_unspecified();
    }
    // Numeric shorthands (`0`, `0.0`, `0x0`) that the resolver reads as 0.0.0.0; host names with
    // letters are left to Zenoh (resolving them here could mean a DNS query).
    let numeric = host
        .chars()
        .all(|c| c.is_ascii_digit() || c == '.' || c == 'x' || c == 'X');
    numeric
        && (host, 0)
            .to_socket_addrs()
            .is_ok_and(|mut addrs| addrs.any(|addr| addr.ip().to_canonical().is_unspecified()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unspecified_hosts_are_spotted_in_every_spelling() {
        for endpoint in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tls/[::]:0",
            "tcp/:7447",
            "tcp/0:7447",
            "tcp/[::ffff:0.0.0.0]:7447",
            "tcp/0.0.0.0:7447#iface=lo",
            "tcp/0.0.0.0:7447?so_sndbuf=65536",
        ] {
            assert!(listens_everywhere(endpoint), "{endpoint}");
        }
        for endpoint in [
            "tcp/127.0.0.1:7447",
            "tcp/[::1]:7447",
            "tls/localhost:7447",
            "tcp/127.0.0.1:0",
        ] {
            assert!(!listens_everywhere(endpoint), "{endpoint}");
        }
    }
}
