//! The firmware loop as a process of its own, the stand-in for a board in
//! `firmware-sim pil --child`: it reads [`firmware::wire`] frames on stdin and answers each on
//! stdout, running the same loop `firmware-sim run` runs in process.
//!
//! ```text
//! bctt-firmware ARGS_JSON   ARGS_JSON: the flight options (firmware_sim::cli::ChildArgs)
//! ```
//!
//! `firmware-sim pil --child` starts it; there is no reason to start it by hand.

use firmware_sim::cli::{child_firmware, ChildArgs};
use firmware_sim::pil::serve;
use firmware_sim::pil::SpinStream;
use std::io::{BufReader, BufWriter};
use std::os::fd::{AsFd, BorrowedFd};
use std::os::unix::net::UnixStream;
use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(json) = std::env::args().nth(1) else {
        eprintln!("usage: bctt-firmware ARGS_JSON (started by `firmware-sim pil --child`)");
        return ExitCode::from(2);
    };
    let args: ChildArgs = match serde_json::from_str(&json) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("bctt-firmware: bad arguments: {e}");
            return ExitCode::from(2);
        }
    };
    let result = match (
        spin(std::io::stdin().as_fd()),
        spin(std::io::stdout().as_fd()),
    ) {
        // Started by `pil --child`: stdin and stdout are one end of a socket pair.
        (Ok(r), Ok(w)) => serve(
            &mut BufReader::with_capacity(1 << 16, r),
            &mut BufWriter::with_capacity(1 << 12, w),
            &|hello| child_firmware(&args, hello),
        ),
        // Anything else (pipes, a terminal): plain blocking reads and writes.
        _ => serve(
            &mut BufReader::with_capacity(1 << 16, std::io::stdin().lock()),
            &mut BufWriter::with_capacity(1 << 12, std::io::stdout().lock()),
            &|hello| child_firmware(&args, hello),
        ),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bctt-firmware: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `fd` as a polled socket, when it is one.
fn spin(fd: BorrowedFd<'_>) -> std::io::Result<SpinStream> {
    let s = UnixStream::from(fd.try_clone_to_owned()?);
    // Only a socket has a peer address; a pipe or a terminal fails here.
    s.peer_addr()?;
    SpinStream::new(s)
}
