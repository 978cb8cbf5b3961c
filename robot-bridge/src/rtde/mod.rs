//! The RTDE wire protocol, version 2, as Universal Robots' "Real-Time Data Exchange (RTDE) Guide"
//! documents it: its "Protocol" section (package header, the eight package types and their
//! payloads in each direction) and its "Data types" table.
//!
//! Every package is a header — `uint16` size in bytes **including** the 3-byte header, then a
//! `uint8` type — and a payload, all big-endian:
//!
//! | type | byte | client → controller | controller → client |
//! | --- | --- | --- | --- |
//! | `RTDE_REQUEST_PROTOCOL_VERSION` | `V` 86 | `uint16` version | `uint8` accepted |
//! | `RTDE_GET_URCONTROL_VERSION` | `v` 118 | — | 4 × `uint32` major, minor, bugfix, build |
//! | `RTDE_TEXT_MESSAGE` | `M` 77 | v2 text message | v2 text message |
//! | `RTDE_DATA_PACKAGE` | `U` 85 | `uint8` recipe id + packed inputs | `uint8` recipe id + packed outputs |
//! | `RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS` | `O` 79 | `double` frequency + names | `uint8` recipe id + types |
//! | `RTDE_CONTROL_PACKAGE_SETUP_INPUTS` | `I` 73 | names | `uint8` recipe id + types |
//! | `RTDE_CONTROL_PACKAGE_START` | `S` 83 | — | `uint8` accepted |
//! | `RTDE_CONTROL_PACKAGE_PAUSE` | `P` 80 | — | `uint8` accepted |
//!
//! Names and types are comma-separated ASCII lists filling the rest of the payload (a client may
//! end a name list with a comma). A v2 text message is `uint8` length + message, `uint8` length +
//! source, `uint8` warning level (0 exception, 1 error, 2 warning, 3 info). Protocol version 1's
//! text message and frequency-less output setup are not supported: a client here always asks
//! for version 2, and the emulator refuses any other.
//!
//! Decoding is strict: a package is whole or an error, never a panic. The guide bounds a package
//! only by its `uint16` size; this codec also refuses anything over [`MAX_PACKAGE_SIZE`], far above
//! the largest package the controller's own recipes produce, so a corrupt size field cannot make a
//! reader wait for 64 KiB of garbage. Recipe id 0 is the invalid recipe (a reply naming a
//! `NOT_FOUND` or `IN_USE` field); valid recipes are numbered from 1.
//!
//! This module knows nothing of sockets: bytes in, packages out; [`frame`] cuts a byte stream
//! from any [`std::io::Read`] into packages.

pub mod frame;
pub mod types;

pub use types::{DataType, FieldType, Recipe, Value};

use thiserror::Error;

/// Bytes in a package header.
pub const HEADER_LEN: usize = 3;

/// The largest package accepted or produced, header included, bytes.
pub const MAX_PACKAGE_SIZE: usize = 4096;

/// The protocol version this crate speaks.
pub const PROTOCOL_VERSION: u16 = 2;

/// The RTDE TCP port on a UR controller.
pub const RTDE_PORT: u16 = 30004;

/// A package type byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PackageType {
    /// `V`, RTDE_REQUEST_PROTOCOL_VERSION.
    RequestProtocolVersion = b'V',
    /// `v`, RTDE_GET_URCONTROL_VERSION.
    GetUrcontrolVersion = b'v',
    /// `M`, RTDE_TEXT_MESSAGE.
    TextMessage = b'M',
    /// `U`, RTDE_DATA_PACKAGE.
    DataPackage = b'U',
    /// `O`, RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS.
    SetupOutputs = b'O',
    /// `I`, RTDE_CONTROL_PACKAGE_SETUP_INPUTS.
    SetupInputs = b'I',
    /// `S`, RTDE_CONTROL_PACKAGE_START.
    Start = b'S',
    /// `P`, RTDE_CONTROL_PACKAGE_PAUSE.
    Pause = b'P',
}

impl PackageType {
    /// The type for a header's type byte.
    pub fn from_byte(b: u8) -> Option<PackageType> {
        Some(match b {
            b'V' => PackageType::RequestProtocolVersion,
            b'v' => PackageType::GetUrcontrolVersion,
            b'M' => PackageType::TextMessage,
            b'U' => PackageType::DataPackage,
            b'O' => PackageType::SetupOutputs,
            b'I' => PackageType::SetupInputs,
            b'S' => PackageType::Start,
            b'P' => PackageType::Pause,
            _ => return None,
        })
    }

    /// The guide's name, e.g. `RTDE_CONTROL_PACKAGE_START`.
    pub fn name(self) -> &'static str {
        match self {
            PackageType::RequestProtocolVersion => "RTDE_REQUEST_PROTOCOL_VERSION",
            PackageType::GetUrcontrolVersion => "RTDE_GET_URCONTROL_VERSION",
            PackageType::TextMessage => "RTDE_TEXT_MESSAGE",
            PackageType::DataPackage => "RTDE_DATA_PACKAGE",
            PackageType::SetupOutputs => "RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS",
            PackageType::SetupInputs => "RTDE_CONTROL_PACKAGE_SETUP_INPUTS",
            PackageType::Start => "RTDE_CONTROL_PACKAGE_START",
            PackageType::Pause => "RTDE_CONTROL_PACKAGE_PAUSE",
        }
    }
}

/// A package that cannot be decoded, and why.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The size field is below the header's own 3 bytes.
    #[error("package size {size} is below the 3-byte header")]
    SizeBelowHeader {
        /// The size field.
        size: usize,
    },
    /// The size field is over [`MAX_PACKAGE_SIZE`].
    #[error("package size {size} is over the maximum {max}")]
    Oversized {
        /// The size field.
        size: usize,
        /// The maximum.
        max: usize,
    },
    /// Fewer bytes than the header (or its size field) announces.
    #[error("package truncated: {got} of {needed} bytes")]
    Truncated {
        /// Bytes announced.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// More bytes than the size field announces.
    #[error("package size field says {size} bytes but {got} were given")]
    SizeMismatch {
        /// The size field.
        size: usize,
        /// Bytes given.
        got: usize,
    },
    /// The type byte is none of the eight package types.
    #[error("unknown package type {0:#04x}")]
    UnknownType(u8),
    /// A payload ends inside a field.
    #[error("{package}: payload ends inside its {field}")]
    PayloadTruncated {
        /// The package's guide name.
        package: &'static str,
        /// The field cut short.
        field: &'static str,
    },
    /// A fixed-size payload has bytes past its last field.
    #[error("{package}: {extra} bytes past the payload's end")]
    TrailingBytes {
        /// The package's guide name.
        package: &'static str,
        /// Extra bytes.
        extra: usize,
    },
    /// A string field is not UTF-8.
    #[error("{package}: {field} is not UTF-8")]
    NotUtf8 {
        /// The package's guide name.
        package: &'static str,
        /// The field.
        field: &'static str,
    },
    /// A comma-separated list has an empty entry (other than one trailing comma) or is empty.
    #[error("{package}: empty entry in the comma-separated list")]
    EmptyListEntry {
        /// The package's guide name.
        package: &'static str,
    },
    /// A setup reply names a type that is not in the guide's table.
    #[error("unknown data type {name:?} in a setup reply")]
    UnknownDataType {
        /// The name given.
        name: String,
    },
    /// A text message's warning level is not 0-3.
    #[error("text message warning level {0} is not 0-3")]
    BadWarningLevel(u8),
    /// A data package's values do not fill its recipe exactly.
    #[error(
        "data package for recipe {recipe_id}: {got} bytes of values, the recipe needs {expected}"
    )]
    RecipeSize {
        /// The recipe id.
        recipe_id: u8,
        /// Bytes the recipe needs.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
}

/// A package that cannot be encoded, and why.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// The package would be over [`MAX_PACKAGE_SIZE`].
    #[error("package of {size} bytes is over the maximum {max}")]
    TooLarge {
        /// Its size.
        size: usize,
        /// The maximum.
        max: usize,
    },
    /// A text message field is over 255 bytes.
    #[error("text message {field} of {len} bytes is over 255")]
    TextTooLong {
        /// `message` or `source`.
        field: &'static str,
        /// Its length.
        len: usize,
    },
    /// A name is empty or holds a comma.
    #[error("variable name {0:?} is empty or holds a comma")]
    BadName(String),
    /// A setup request with no names.
    #[error("a setup request needs at least one variable name")]
    NoNames,
    /// Values for a recipe: wrong count.
    #[error("{got} values for a recipe of {expected} fields")]
    ValueCount {
        /// Fields in the recipe.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// Values for a recipe: a value of the wrong type.
    #[error("field {field}: a {got:?} value for a {expected:?} field")]
    ValueType {
        /// The field.
        field: String,
        /// Its type.
        expected: DataType,
        /// The value's type.
        got: DataType,
    },
}

/// The controller's software version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ControllerVersion {
    /// Major version: 3 for CB3, 5 for e-Series.
    pub major: u32,
    /// Minor version.
    pub minor: u32,
    /// Bugfix version.
    pub bugfix: u32,
    /// Build number.
    pub build: u32,
}

impl ControllerVersion {
    /// True for an e-Series (or later) controller, major version 5 or above.
    pub fn is_e_series(&self) -> bool {
        self.major >= 5
    }

    /// The highest output frequency the controller streams at: 500 Hz on e-Series, 125 Hz on CB3.
    pub fn max_frequency(&self) -> f64 {
        if self.is_e_series() { 500.0 } else { 125.0 }
    }
}

/// A text message's warning level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum WarningLevel {
    /// 0, EXCEPTION_MESSAGE.
    Exception = 0,
    /// 1, ERROR_MESSAGE.
    Error = 1,
    /// 2, WARNING_MESSAGE.
    Warning = 2,
    /// 3, INFO_MESSAGE.
    Info = 3,
}

/// A version 2 text message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TextMessage {
    /// The message, at most 255 bytes.
    pub message: String,
    /// Who sent it, at most 255 bytes.
    pub source: String,
    /// How serious it is.
    pub level: WarningLevel,
}

/// A package a client sends to the controller.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientPackage {
    /// Asks for a protocol version.
    RequestProtocolVersion {
        /// The version wanted.
        version: u16,
    },
    /// Asks for the controller's version.
    GetUrcontrolVersion,
    /// A text message for the controller's log.
    TextMessage(TextMessage),
    /// Asks for an output recipe streamed at `frequency` Hz.
    SetupOutputs {
        /// Output frequency, Hz.
        frequency: f64,
        /// Variable names, in order.
        names: Vec<String>,
    },
    /// Asks for an input recipe.
    SetupInputs {
        /// Variable names, in order.
        names: Vec<String>,
    },
    /// Starts synchronisation.
    Start,
    /// Pauses synchronisation.
    Pause,
    /// Input values for a recipe, packed (see [`Recipe::decode_values`]).
    Data {
        /// The input recipe's id.
        recipe_id: u8,
        /// Packed values.
        payload: Vec<u8>,
    },
}

/// A package the controller sends to a client.
#[derive(Debug, Clone, PartialEq)]
pub enum ServerPackage {
    /// Whether the protocol version was accepted.
    ProtocolVersion {
        /// Accepted.
        accepted: bool,
    },
    /// The controller's version.
    UrcontrolVersion(ControllerVersion),
    /// A text message from the controller.
    TextMessage(TextMessage),
    /// The reply to an output setup.
    SetupOutputs {
        /// The recipe id, 0 if invalid.
        recipe_id: u8,
        /// One type per requested name.
        types: Vec<FieldType>,
    },
    /// The reply to an input setup.
    SetupInputs {
        /// The recipe id, 0 if invalid.
        recipe_id: u8,
        /// One type per requested name.
        types: Vec<FieldType>,
    },
    /// Whether synchronisation started.
    Start {
        /// Accepted.
        accepted: bool,
    },
    /// Whether synchronisation paused.
    Pause {
        /// Accepted.
        accepted: bool,
    },
    /// Output values for a recipe, packed.
    Data {
        /// The output recipe's id.
        recipe_id: u8,
        /// Packed values.
        payload: Vec<u8>,
    },
}

/// Reads a header: the package's size (header included) and type byte, checked against
/// [`HEADER_LEN`] and [`MAX_PACKAGE_SIZE`]. The type byte is not checked here.
pub fn decode_header(header: [u8; HEADER_LEN]) -> Result<(usize, u8), DecodeError> {
    let size = usize::from(u16::from_be_bytes([header[0], header[1]]));
    if size < HEADER_LEN {
        return Err(DecodeError::SizeBelowHeader { size });
    }
    if size > MAX_PACKAGE_SIZE {
        return Err(DecodeError::Oversized {
            size,
            max: MAX_PACKAGE_SIZE,
        });
    }
    Ok((size, header[2]))
}

/// A data package's recipe id and packed values, borrowed from `bytes` (one whole package), or
/// `None` if it is a well-framed package of another type. The allocation-free path for the
/// synchronisation loop; [`Recipe::decode_values_into`] unpacks the values.
pub fn borrow_data_package(bytes: &[u8]) -> Result<Option<(u8, &[u8])>, DecodeError> {
    let (ty, payload) = split(bytes)?;
    if ty != PackageType::DataPackage {
        return Ok(None);
    }
    let mut p = Payload::new(ty, payload);
    let recipe_id = p.u8("recipe id")?;
    Ok(Some((recipe_id, p.rest())))
}

/// Checks a whole package's framing and returns its type and payload.
fn split(bytes: &[u8]) -> Result<(PackageType, &[u8]), DecodeError> {
    if bytes.len() < HEADER_LEN {
        return Err(DecodeError::Truncated {
            needed: HEADER_LEN,
            got: bytes.len(),
        });
    }
    let (size, ty) = decode_header([bytes[0], bytes[1], bytes[2]])?;
    if bytes.len() < size {
        return Err(DecodeError::Truncated {
            needed: size,
            got: bytes.len(),
        });
    }
    if bytes.len() > size {
        return Err(DecodeError::SizeMismatch {
            size,
            got: bytes.len(),
        });
    }
    let ty = PackageType::from_byte(ty).ok_or(DecodeError::UnknownType(ty))?;
    Ok((ty, &bytes[HEADER_LEN..]))
}

/// A cursor over a payload that names the package in its errors.
struct Payload<'a> {
    bytes: &'a [u8],
    package: &'static str,
}

impl<'a> Payload<'a> {
    fn new(ty: PackageType, bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            package: ty.name(),
        }
    }

    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], DecodeError> {
        if self.bytes.len() < n {
            return Err(DecodeError::PayloadTruncated {
                package: self.package,
                field,
            });
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        Ok(self.take(1, field)?[0])
    }

    fn u16(&mut self, field: &'static str) -> Result<u16, DecodeError> {
        Ok(u16::from_be_bytes(
            self.take(2, field)?.try_into().expect("2"),
        ))
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_be_bytes(
            self.take(4, field)?.try_into().expect("4"),
        ))
    }

    fn f64(&mut self, field: &'static str) -> Result<f64, DecodeError> {
        Ok(f64::from_be_bytes(
            self.take(8, field)?.try_into().expect("8"),
        ))
    }

    fn str(&mut self, n: usize, field: &'static str) -> Result<String, DecodeError> {
        let b = self.take(n, field)?;
        String::from_utf8(b.to_vec()).map_err(|_| DecodeError::NotUtf8 {
            package: self.package,
            field,
        })
    }

    fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.bytes)
    }

    /// The rest of the payload as a comma-separated list (one trailing comma allowed).
    fn list(&mut self, field: &'static str) -> Result<Vec<String>, DecodeError> {
        let n = self.bytes.len();
        let text = self.str(n, field)?;
        let text = text.strip_suffix(',').unwrap_or(&text);
        let items: Vec<String> = text.split(',').map(str::to_owned).collect();
        if items.iter().any(String::is_empty) {
            return Err(DecodeError::EmptyListEntry {
                package: self.package,
            });
        }
        Ok(items)
    }

    fn end(self) -> Result<(), DecodeError> {
        if self.bytes.is_empty() {
            Ok(())
        } else {
            Err(DecodeError::TrailingBytes {
                package: self.package,
                extra: self.bytes.len(),
            })
        }
    }

    fn text_message(&mut self) -> Result<TextMessage, DecodeError> {
        let n = usize::from(self.u8("message length")?);
        let message = self.str(n, "message")?;
        let n = usize::from(self.u8("source length")?);
        let source = self.str(n, "source")?;
        let level = match self.u8("warning level")? {
            0 => WarningLevel::Exception,
            1 => WarningLevel::Error,
            2 => WarningLevel::Warning,
            3 => WarningLevel::Info,
            other => return Err(DecodeError::BadWarningLevel(other)),
        };
        Ok(TextMessage {
            message,
            source,
            level,
        })
    }

    fn types(&mut self) -> Result<Vec<FieldType>, DecodeError> {
        self.list("variable types")?
            .into_iter()
            .map(|name| FieldType::from_name(&name).ok_or(DecodeError::UnknownDataType { name }))
            .collect()
    }
}

/// Writes a package: header, then `body` fills the payload; the size is patched in afterwards.
pub(crate) fn write_package(
    out: &mut Vec<u8>,
    ty: PackageType,
    body: impl FnOnce(&mut Vec<u8>) -> Result<(), EncodeError>,
) -> Result<(), EncodeError> {
    let start = out.len();
    out.extend_from_slice(&[0, 0, ty as u8]);
    if let Err(e) = body(out) {
        out.truncate(start);
        return Err(e);
    }
    let size = out.len() - start;
    if size > MAX_PACKAGE_SIZE {
        out.truncate(start);
        return Err(EncodeError::TooLarge {
            size,
            max: MAX_PACKAGE_SIZE,
        });
    }
    out[start..start + 2].copy_from_slice(&(size as u16).to_be_bytes());
    Ok(())
}

fn encode_text(out: &mut Vec<u8>, t: &TextMessage) -> Result<(), EncodeError> {
    for (field, s) in [("message", &t.message), ("source", &t.source)] {
        let len = u8::try_from(s.len()).map_err(|_| EncodeError::TextTooLong {
            field,
            len: s.len(),
        })?;
        out.push(len);
        out.extend_from_slice(s.as_bytes());
    }
    out.push(t.level as u8);
    Ok(())
}

fn encode_names(out: &mut Vec<u8>, names: &[String]) -> Result<(), EncodeError> {
    if names.is_empty() {
        return Err(EncodeError::NoNames);
    }
    for (i, name) in names.iter().enumerate() {
        if name.is_empty() || name.contains(',') {
            return Err(EncodeError::BadName(name.clone()));
        }
        if i > 0 {
            out.push(b',');
        }
        out.extend_from_slice(name.as_bytes());
    }
    Ok(())
}

fn encode_types(out: &mut Vec<u8>, recipe_id: u8, types: &[FieldType]) -> Result<(), EncodeError> {
    out.push(recipe_id);
    for (i, t) in types.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        out.extend_from_slice(t.name().as_bytes());
    }
    Ok(())
}

impl ClientPackage {
    /// This package's type.
    pub fn package_type(&self) -> PackageType {
        match self {
            ClientPackage::RequestProtocolVersion { .. } => PackageType::RequestProtocolVersion,
            ClientPackage::GetUrcontrolVersion => PackageType::GetUrcontrolVersion,
            ClientPackage::TextMessage(_) => PackageType::TextMessage,
            ClientPackage::SetupOutputs { .. } => PackageType::SetupOutputs,
            ClientPackage::SetupInputs { .. } => PackageType::SetupInputs,
            ClientPackage::Start => PackageType::Start,
            ClientPackage::Pause => PackageType::Pause,
            ClientPackage::Data { .. } => PackageType::DataPackage,
        }
    }

    /// Appends the encoded package to `out`; on error `out` is left as it was.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        write_package(out, self.package_type(), |out| match self {
            ClientPackage::RequestProtocolVersion { version } => {
                out.extend_from_slice(&version.to_be_bytes());
                Ok(())
            }
            ClientPackage::GetUrcontrolVersion | ClientPackage::Start | ClientPackage::Pause => {
                Ok(())
            }
            ClientPackage::TextMessage(t) => encode_text(out, t),
            ClientPackage::SetupOutputs { frequency, names } => {
                out.extend_from_slice(&frequency.to_be_bytes());
                encode_names(out, names)
            }
            ClientPackage::SetupInputs { names } => encode_names(out, names),
            ClientPackage::Data { recipe_id, payload } => {
                out.push(*recipe_id);
                out.extend_from_slice(payload);
                Ok(())
            }
        })
    }

    /// Decodes one whole package (header included).
    pub fn decode(bytes: &[u8]) -> Result<ClientPackage, DecodeError> {
        let (ty, payload) = split(bytes)?;
        let mut p = Payload::new(ty, payload);
        let package = match ty {
            PackageType::RequestProtocolVersion => ClientPackage::RequestProtocolVersion {
                version: p.u16("protocol version")?,
            },
            PackageType::GetUrcontrolVersion => ClientPackage::GetUrcontrolVersion,
            PackageType::TextMessage => ClientPackage::TextMessage(p.text_message()?),
            PackageType::SetupOutputs => ClientPackage::SetupOutputs {
                frequency: p.f64("output frequency")?,
                names: p.list("variable names")?,
            },
            PackageType::SetupInputs => ClientPackage::SetupInputs {
                names: p.list("variable names")?,
            },
            PackageType::Start => ClientPackage::Start,
            PackageType::Pause => ClientPackage::Pause,
            PackageType::DataPackage => ClientPackage::Data {
                recipe_id: p.u8("recipe id")?,
                payload: p.rest().to_vec(),
            },
        };
        p.end()?;
        Ok(package)
    }
}

impl ServerPackage {
    /// This package's type.
    pub fn package_type(&self) -> PackageType {
        match self {
            ServerPackage::ProtocolVersion { .. } => PackageType::RequestProtocolVersion,
            ServerPackage::UrcontrolVersion(_) => PackageType::GetUrcontrolVersion,
            ServerPackage::TextMessage(_) => PackageType::TextMessage,
            ServerPackage::SetupOutputs { .. } => PackageType::SetupOutputs,
            ServerPackage::SetupInputs { .. } => PackageType::SetupInputs,
            ServerPackage::Start { .. } => PackageType::Start,
            ServerPackage::Pause { .. } => PackageType::Pause,
            ServerPackage::Data { .. } => PackageType::DataPackage,
        }
    }

    /// Appends the encoded package to `out`; on error `out` is left as it was.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        write_package(out, self.package_type(), |out| match self {
            ServerPackage::ProtocolVersion { accepted }
            | ServerPackage::Start { accepted }
            | ServerPackage::Pause { accepted } => {
                out.push(u8::from(*accepted));
                Ok(())
            }
            ServerPackage::UrcontrolVersion(v) => {
                for x in [v.major, v.minor, v.bugfix, v.build] {
                    out.extend_from_slice(&x.to_be_bytes());
                }
                Ok(())
            }
            ServerPackage::TextMessage(t) => encode_text(out, t),
            ServerPackage::SetupOutputs { recipe_id, types }
            | ServerPackage::SetupInputs { recipe_id, types } => {
                encode_types(out, *recipe_id, types)
            }
            ServerPackage::Data { recipe_id, payload } => {
                out.push(*recipe_id);
                out.extend_from_slice(payload);
                Ok(())
            }
        })
    }

    /// Decodes one whole package (header included).
    pub fn decode(bytes: &[u8]) -> Result<ServerPackage, DecodeError> {
        let (ty, payload) = split(bytes)?;
        let mut p = Payload::new(ty, payload);
        let package = match ty {
            PackageType::RequestProtocolVersion => ServerPackage::ProtocolVersion {
                accepted: p.u8("accepted")? != 0,
            },
            PackageType::GetUrcontrolVersion => {
                ServerPackage::UrcontrolVersion(ControllerVersion {
                    major: p.u32("major")?,
                    minor: p.u32("minor")?,
                    bugfix: p.u32("bugfix")?,
                    build: p.u32("build")?,
                })
            }
            PackageType::TextMessage => ServerPackage::TextMessage(p.text_message()?),
            PackageType::SetupOutputs => ServerPackage::SetupOutputs {
                recipe_id: p.u8("recipe id")?,
                types: p.types()?,
            },
            PackageType::SetupInputs => ServerPackage::SetupInputs {
                recipe_id: p.u8("recipe id")?,
                types: p.types()?,
            },
            PackageType::Start => ServerPackage::Start {
                accepted: p.u8("accepted")? != 0,
            },
            PackageType::Pause => ServerPackage::Pause {
                accepted: p.u8("accepted")? != 0,
            },
            PackageType::DataPackage => ServerPackage::Data {
                recipe_id: p.u8("recipe id")?,
                payload: p.rest().to_vec(),
            },
        };
        p.end()?;
        Ok(package)
    }
}
