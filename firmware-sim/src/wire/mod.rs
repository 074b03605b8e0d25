//! The firmware elsewhere: processor-in-the-loop over a pipe, a serial line or QEMU ([`pil`]).

pub mod pil;
