//! The crate's one error type.

use std::path::PathBuf;

use crate::Role;

/// What can go wrong opening a session or declaring on it.
///
/// Zenoh's own errors are carried as their message: Zenoh's error type is a boxed trait object
/// that says little more than its text.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The config file could not be read or is not a valid Zenoh config.
    #[error("zenoh config {}: {message}", path.display())]
    File {
        /// The file given.
        path: PathBuf,
        /// Zenoh's message (the unknown key, the JSON5 syntax error, ...).
        message: String,
    },
    /// A config key holds a value LAC does not allow.
    #[error("zenoh config key `{key}`: {problem}; allowed: {allowed}")]
    Config {
        /// The key, in Zenoh's slash-separated form (`scouting/multicast/enabled`).
        key: String,
        /// What is wrong with its value.
        problem: String,
        /// The values that are allowed.
        allowed: String,
    },
    /// Zenoh refused to open the session (a port already bound, an unreadable certificate, a
    /// router that could not be reached before the connect timeout).
    #[error(
        "cannot open the zenoh session as a {role} (listen {listen:?}, connect {connect:?}): {message}"
    )]
    Open {
        /// The role the session was opened in.
        role: Role,
        /// The endpoints it was to listen on.
        listen: Vec<String>,
        /// The endpoints it was to connect to.
        connect: Vec<String>,
        /// Zenoh's message.
        message: String,
    },
    /// A key or key expression is not valid Zenoh syntax.
    #[error("invalid zenoh key expression `{key}`: {message}")]
    KeyExpr {
        /// The key as given.
        key: String,
        /// Zenoh's message.
        message: String,
    },
    /// Declaring or querying on an open session failed.
    #[error("zenoh {operation} on `{key}` failed: {message}")]
    Zenoh {
        /// What was being done (`declare publisher`, `get`, ...).
        operation: &'static str,
        /// The key expression it was done on.
        key: String,
        /// Zenoh's message.
        message: String,
    },
}

impl TransportError {
    /// A [`TransportError::Zenoh`] from Zenoh's error.
    pub(crate) fn zenoh(operation: &'static str, key: &str, err: impl std::fmt::Display) -> Self {
        TransportError::Zenoh {
            operation,
            key: key.to_owned(),
            message: err.to_string(),
        }
    }
}
