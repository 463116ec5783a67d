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
    cloudscape::volume::texture_cache::set_cache_dir(cache_dir());
    match cli::run() {
        Ok(code) => code,
        Err(e) => {
            // One line, no backtrace: the chain of contexts joined by ": ".
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::from(2)
        }
    }
}

/// Where baked noise textures are kept between runs: `CLOUDSCAPE_CACHE_DIR` (empty: nowhere),
/// else `$XDG_CACHE_HOME/cloudscape`, else `~/.cache/cloudscape`.
fn cache_dir() -> Option<std::path::PathBuf> {
    use std::path::PathBuf;
    match std::env::var_os("CLOUDSCAPE_CACHE_DIR") {
        Some(d) if d.is_empty() => None,
        Some(d) => Some(PathBuf::from(d)),
        None => std::env::var_os("XDG_CACHE_HOME")
            .filter(|d| !d.is_empty())
            .map(PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
            .map(|d| d.join("cloudscape")),
    }
}
