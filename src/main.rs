//! The `cloudscape` binary: a thin command line over the engine (and, with no arguments, the
//! viewer). It only parses arguments and builds commands; all work happens in the library.

mod cli;
mod viewer;

use std::process::ExitCode;

fn main() -> ExitCode {
    match cli::run() {
        Ok(code) => code,
        Err(e) => {
            // One line, no backtrace: the chain of contexts joined by ": ".
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
