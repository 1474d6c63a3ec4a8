//! Training progress: a bar with the loss and samples per second (hidden when not a terminal).

use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A training progress bar.
pub struct TrainProgress {
    bar: ProgressBar,
    start: Instant,
    samples: u64,
}

impl TrainProgress {
    /// A bar for `total` steps labelled `what`; `visible: false` hides it (tests, scripts).
    pub fn new(what: &str, total: u64, visible: bool) -> Self {
        let bar = ProgressBar::new(total);
        if !visible {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        }
        if let Ok(style) = ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed_precise}, eta {eta})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(what.to_string());
        TrainProgress {
            bar,
            start: Instant::now(),
            samples: 0,
        }
    }

    /// Records one step of `batch` samples with its loss.
    pub fn step(&mut self, batch: usize, loss: f64) {
        self.samples += batch as u64;
        let rate = self.samples_per_second();
        self.bar
            .set_message(format!("loss {loss:.5}, {rate:.0} samples/s"));
        self.bar.inc(1);
    }

    /// Samples per second so far.
    pub fn samples_per_second(&self) -> f64 {
        self.samples as f64 / self.start.elapsed().as_secs_f64().max(1e-9)
    }

    /// Ends the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// Progress over a count of items (episodes, demonstrations) with a short message: a bar on
/// stderr when visible and stderr is a terminal, nothing otherwise. Cleared when dropped.
pub struct CountProgress(ProgressBar);

impl CountProgress {
    /// A bar for `n` items labelled `what`; `visible: false` draws nothing.
    pub fn new(what: &str, n: u64, visible: bool) -> Self {
        let bar = ProgressBar::new(n);
        if !visible {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        }
        if let Ok(style) = ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed_precise})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(what.to_string());
        CountProgress(bar)
    }

    /// One more item done, with `message` (what it was, or a running count).
    pub fn inc(&self, message: impl Into<String>) {
        self.0.set_message(message.into());
        self.0.inc(1);
    }

    /// Items done so far.
    pub fn position(&self) -> u64 {
        self.0.position()
    }
}

impl Drop for CountProgress {
    fn drop(&mut self) {
        self.0.finish_and_clear();
    }
}
