//! The `dme` command: parse arguments, dispatch to the library, report errors.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::main()
}
