//! The `dme` command: parse arguments, dispatch to the library, report errors.

mod cli;

use std::process::ExitCode;

/// mimalloc keeps freed pages for the next allocation of the same size, where glibc returns
/// large blocks to the kernel and faults them in again: the edge solves and the likelihood
/// allocate many image-sized buffers. Measured on a 360×360 photograph, default method:
/// system time 0.25 → 0.07 s, wall 10–20 % less; peak memory on 4000×3000 1.85 → 2.23 GB.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    cli::main()
}
