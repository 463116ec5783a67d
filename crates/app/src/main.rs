//! The `cloudscape` binary: a thin command line over the engine (and, with no arguments, the
//! viewer). It only parses arguments and builds commands; all work happens in the library.

mod animate;
mod cli;
mod progress;
mod report;
mod viewer;

use std::process::ExitCode;

/// mimalloc keeps freed pages for reuse: a frame's large buffers (tens of MB per frame) are not
/// page-faulted and zeroed afresh every frame as with glibc's `mmap` threshold, which the
/// interactive orbit felt.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    // `RUST_LOG=cloudscape=debug` shows each frame's passes and caches, and the viewer's rates.
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp_millis()
        .init();
    match cli::run() {
        Ok(code) => code,
        Err(e) => {
            // One line, no backtrace: the chain of contexts joined by ": ".
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
