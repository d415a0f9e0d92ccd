//! Progress bars and per-stage memory for the CLI.

use std::sync::Mutex;

use gsr_core::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// Draws an indicatif bar for long stages (on a terminal only) and records the
/// peak resident memory of each pipeline stage (Linux; `None` elsewhere).
#[derive(Default)]
pub struct CliProgress {
    bar: Mutex<Option<ProgressBar>>,
    stage_peaks: Mutex<Vec<(&'static str, Option<f64>)>>,
}

impl CliProgress {
    /// Starts measuring: resets the resident-memory peak.
    pub fn new() -> Self {
        reset_peak_rss();
        Self::default()
    }

    /// Peak resident memory (MiB) of each finished stage, in order.
    pub fn stage_peaks(&self) -> Vec<(&'static str, Option<f64>)> {
        self.stage_peaks.lock().expect("not poisoned").clone()
    }
}

impl Progress for CliProgress {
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

/// The process's peak resident set size (`VmHWM`) in MiB, where Linux reports it.
///
/// Resident memory, not allocated bytes: the GEMM library reserves large
/// per-thread packing buffers that are never touched, and counting them would
/// overstate what the run really uses.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Resets `VmHWM` to the current resident size (Linux `clear_refs` code 5).
fn reset_peak_rss() {
    // Best effort: without it the peaks are cumulative, still upper bounds.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}
