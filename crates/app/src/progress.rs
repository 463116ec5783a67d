//! Progress bars of the long commands (indicatif): drawn on a terminal's stderr, nothing when
//! stderr is piped or with `--quiet`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cloudscape::render::FrameProgress;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of `len` steps with `template` (indicatif's syntax), hidden when `quiet`.
pub fn bar(len: u64, template: &str, quiet: bool) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr())
    };
    bar.set_style(
        ProgressStyle::with_template(template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar
}

/// A spinner with a message (work of unknown length), hidden when `quiet`.
pub fn spinner(quiet: bool) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr())
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {elapsed_precise} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.enable_steady_tick(Duration::from_millis(120));
    bar
}

/// Runs `work` while a bar follows `progress` from another thread; the bar appears only once
/// the work has taken `after` (a quick frame shows none).
pub fn watch<T>(
    progress: &FrameProgress,
    what: &str,
    quiet: bool,
    after: Duration,
    work: impl FnOnce() -> T,
) -> T {
    if quiet {
        return work();
    }
    let finished = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| {
            let started = Instant::now();
            let mut shown: Option<ProgressBar> = None;
            while !finished.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(50));
                let (done, total) = progress.counts();
                if shown.is_none() && started.elapsed() >= after && total > 0 {
                    shown = Some(bar(
                        total,
                        &format!(
                            "{{elapsed_precise}} [{{bar:30}}] {{percent}} % {what}, ETA {{eta}}"
                        ),
                        false,
                    ));
                }
                if let Some(b) = &shown {
                    b.set_length(total);
                    b.set_position(done);
                }
            }
            if let Some(b) = shown {
                b.finish_and_clear();
            }
        });
        let out = work();
        finished.store(true, Ordering::Relaxed);
        out
    })
}
