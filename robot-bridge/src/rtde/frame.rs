//! Cutting a byte stream into RTDE packages (the guide's "package header": a `uint16` size that
//! includes the header), robust to reads of any length, one byte at a time included.
//!
//! [`FrameReader`] wraps any [`Read`]; it keeps a partial package across calls, so a read timeout
//! in the middle of a package loses nothing and the next call carries on.

use super::{DecodeError, HEADER_LEN, MAX_PACKAGE_SIZE, decode_header};
use std::io::{self, Read};
use thiserror::Error;

/// Why no package could be read.
#[derive(Debug, Error)]
pub enum FrameError {
    /// The peer closed the stream between packages.
    #[error("connection closed by the peer")]
    Closed,
    /// The peer closed the stream inside a package.
    #[error("connection closed by the peer {got} bytes into a package")]
    ClosedMidPackage {
        /// Bytes of the unfinished package received.
        got: usize,
    },
    /// The read timed out (the stream's own timeout); what was received so far is kept.
    #[error("read timed out")]
    Timeout,
    /// The header is invalid: the stream cannot be resynchronised.
    #[error("bad package header: {0}")]
    Header(#[from] DecodeError),
    /// Any other IO error.
    #[error("read failed: {0}")]
    Io(#[from] io::Error),
}

/// Reads whole packages from a byte stream.
#[derive(Debug)]
pub struct FrameReader<R> {
    inner: R,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    consume: usize,
}

impl<R: Read> FrameReader<R> {
    /// A reader over `inner`.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            buf: vec![0; 2 * MAX_PACKAGE_SIZE],
            start: 0,
            end: 0,
            consume: 0,
        }
    }

    /// The stream the packages are read from.
    pub fn get_ref(&self) -> &R {
        &self.inner
    }

    /// The next whole package, header included. Blocks as the underlying stream does.
    pub fn read_package(&mut self) -> Result<&[u8], FrameError> {
        self.start += std::mem::take(&mut self.consume);
        loop {
            let have = self.end - self.start;
            if have >= HEADER_LEN {
                let b = &self.buf[self.start..];
                let (size, _) = decode_header([b[0], b[1], b[2]])?;
                if have >= size {
                    self.consume = size;
                    return Ok(&self.buf[self.start..self.start + size]);
                }
            }
            if self.start > 0 {
                self.buf.copy_within(self.start..self.end, 0);
                self.end -= self.start;
                self.start = 0;
            }
            match self.inner.read(&mut self.buf[self.end..]) {
                Ok(0) if self.end == 0 => return Err(FrameError::Closed),
                Ok(0) => return Err(FrameError::ClosedMidPackage { got: self.end }),
                Ok(n) => self.end += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Err(FrameError::Timeout);
                }
                Err(e) => return Err(FrameError::Io(e)),
            }
        }
    }
}
