//! The `dme` command: parse arguments, dispatch to the library, report errors.

mod cli;

use std::process::ExitCode;

/// mimalloc keeps freed pages for the next allocation of the same size, where glibc returns
/// large blocks to the kernel and faults them in again: the edge solves and the likelihood
/// allocate many image-sized buffers (docs/DESIGN.md §12).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    cli::main()
}
