//! Progress bars (indicatif, drawn on a terminal only) for the weighting's
//! stages and for training (steps, loss, rate), and the peak resident
//! memory of each weighting stage; shared by the CLI and the Python module.

use std::io::Write;
use std::sync::Mutex;

use gsr_core::Progress;
use indicatif::{ProgressBar, ProgressStyle};

use crate::observer::Observer;

/// Draws an indicatif bar for long stages and trainings, prints finished
/// runs' lines, and records the peak resident memory of each weighting stage
/// (Linux; `None` elsewhere).
///
/// Where stderr is not a terminal (logs, notebooks) a training still reports:
/// one line every quarter of its steps, with the loss and the rate.
#[derive(Default)]
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
    stage_peaks: Mutex<Vec<(&'static str, Option<f64>)>>,
    training: Mutex<Option<Training>>,
}

/// The training being shown.
struct Training {
    label: String,
    steps: usize,
    start: std::time::Instant,
}

impl Bars {
    /// Starts measuring: resets the resident-memory peak.
    pub fn new() -> Self {
        reset_peak_rss();
        Self::default()
    }

    /// Peak resident memory (MiB) of each finished stage, in order.
    pub fn stage_peaks(&self) -> Vec<(&'static str, Option<f64>)> {
        self.stage_peaks.lock().expect("not poisoned").clone()
    }

    /// The largest of [`Bars::stage_peaks`]: the run's peak resident memory
    /// (MiB), where it could be measured.
    pub fn peak_mib(&self) -> Option<f64> {
        self.stage_peaks()
            .iter()
            .filter_map(|p| p.1)
            .reduce(f64::max)
    }
}

impl Progress for Bars {
    fn begin(&self, stage: &'static str, total: u64) {
        let bar = ProgressBar::new(total).with_message(stage);
        bar.set_style(
            ProgressStyle::with_template("{msg:>18} [{bar:40}] {percent:>3}% {elapsed}/{duration}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        *self.bar.lock().expect("not poisoned") = Some(bar);
    }

    fn advance(&self, units: u64) {
        if let Some(bar) = self.bar.lock().expect("not poisoned").as_ref() {
            bar.inc(units);
        }
    }

    fn end(&self) {
        if let Some(bar) = self.bar.lock().expect("not poisoned").take() {
            bar.finish_and_clear();
        }
    }

    fn stage_done(&self, stage: &'static str) {
        let peak = peak_rss_mib();
        self.stage_peaks
            .lock()
            .expect("not poisoned")
            .push((stage, peak));
        reset_peak_rss();
    }
}

impl Observer for Bars {
    fn weights_progress(&self) -> &dyn Progress {
        self
    }

    fn training(&self, label: &str, steps: usize) {
        let bar = ProgressBar::new(steps as u64).with_message(format!("train {label}"));
        bar.set_style(
            ProgressStyle::with_template(
                "{msg:>24} [{bar:40}] {pos}/{len} loss {prefix} {per_sec} {elapsed}/{duration}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        *self.bar.lock().expect("not poisoned") = Some(bar);
        *self.training.lock().expect("not poisoned") = Some(Training {
            label: label.to_string(),
            steps,
            start: std::time::Instant::now(),
        });
    }

    fn step(&self, step: usize, loss: f32) {
        let bar = self.bar.lock().expect("not poisoned");
        let Some(bar) = bar.as_ref() else {
            return;
        };
        bar.inc(1);
        bar.set_prefix(format!("{loss:.4}"));
        if !bar.is_hidden() {
            return;
        }
        if let Some(t) = self.training.lock().expect("not poisoned").as_ref() {
            let done = step + 1;
            if done.is_multiple_of((t.steps / 4).max(1)) || done == t.steps {
                let rate = done as f64 / t.start.elapsed().as_secs_f64().max(1e-9);
                eprintln!(
                    "train {}: step {done}/{}, loss {loss:.4}, {rate:.0} steps/s",
                    t.label, t.steps
                );
            }
        }
    }

    fn trained(&self) {
        self.end();
        *self.training.lock().expect("not poisoned") = None;
    }

    fn line(&self, text: &str) {
        match self.bar.lock().expect("not poisoned").as_ref() {
            Some(bar) => bar.println(text),
            // A closed pipe must not end a long run; the line is only news.
            None => {
                let _ = writeln!(std::io::stdout(), "{text}");
            }
        }
    }
}

/// The process's peak resident set size (`VmHWM`) in MiB, where Linux
/// reports it ([`gsr_core::memory::peak_resident_bytes`]).
pub fn peak_rss_mib() -> Option<f64> {
    gsr_core::memory::peak_resident_bytes().map(|b| b as f64 / (1024.0 * 1024.0))
}

/// Resets `VmHWM` to the current resident size (Linux `clear_refs` code 5).
fn reset_peak_rss() {
    // Best effort: without it the peaks are cumulative, still upper bounds.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}
