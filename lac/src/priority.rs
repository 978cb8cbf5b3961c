//! Thread scheduling for the robot bridge and the emulator: the bridge's control thread and the
//! emulated controllers' threads real-time where the system allows it, the weights checker in
//! the background, so that checking a 300 KB policy never delays a control cycle on a machine
//! with few cores.
//!
//! Besides the learner's matrix-multiply views and the tests' counting allocators, these libc
//! calls are the project's only unsafe code: neither std nor nix wraps `sched_setscheduler`.

use std::io;

/// The bridge's control loop's `SCHED_FIFO` priority.
pub const BRIDGE: i32 = 80;

/// The emulated controllers' threads' priority: real-time, as a UR controller's control loop
/// is, below the bridge's loop so that on one machine the emulator never delays a bridge cycle
/// (the bridge computes for well under a period and then waits on the controllers).
pub const EMULATOR: i32 = 70;

/// Runs `f` on the calling thread under `SCHED_FIFO` at `priority`, then returns the thread
/// to normal scheduling. Every thread `f` starts inherits the policy (and every thread those
/// start), so this serves both to run a loop real-time and to start real-time threads. Where
/// real-time scheduling is refused, `f` runs at normal priority and the refusal comes back
/// beside its result.
///
/// # Errors
/// The calling thread could not return to normal scheduling (what `f` returned is dropped).
pub fn run_realtime<T>(priority: i32, f: impl FnOnce() -> T) -> io::Result<(T, Option<io::Error>)> {
    match realtime(priority) {
        Ok(()) => {
            let done = f();
            normal()?;
            Ok((done, None))
        }
        Err(refused) => Ok((f(), Some(refused))),
    }
}

/// Runs the calling thread under `SCHED_FIFO` at `priority` (1-99). Needs root or
/// `CAP_SYS_NICE` (a real-time kernel for guarantees); the error says why it was refused.
#[allow(unsafe_code)]
pub fn realtime(priority: i32) -> io::Result<()> {
    let param = nix::libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid, initialised sched_param that outlives the call; pid 0 is the
    // calling thread.
    let rc = unsafe { nix::libc::sched_setscheduler(0, nix::libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Moves the calling thread to `SCHED_IDLE`: it runs only on a CPU nothing else wants (a
/// thread spawned by a real-time one inherits `SCHED_FIFO`; this undoes that too).
#[allow(unsafe_code)]
pub fn background() -> io::Result<()> {
    let param = nix::libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `realtime`.
    let rc = unsafe { nix::libc::sched_setscheduler(0, nix::libc::SCHED_IDLE, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Returns the calling thread to the normal time-sharing policy (`SCHED_OTHER`), for threads it
/// starts from then on (threads inherit their creator's policy).
#[allow(unsafe_code)]
pub fn normal() -> io::Result<()> {
    let param = nix::libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `realtime`.
    let rc = unsafe { nix::libc::sched_setscheduler(0, nix::libc::SCHED_OTHER, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}
