//! Standard output that behaves at the end of a pipe: `gsr weight ... | head`
//! must not panic when `head` stops reading. A closed pipe ends the process
//! quietly (as `cat` does); other write errors are reported once.

use std::io::Write;

/// Writes `text` to standard output; on a closed pipe exits quietly.
pub fn write(text: std::fmt::Arguments<'_>) {
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_fmt(text).and_then(|()| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: cannot write to standard output: {e}");
        std::process::exit(1);
    }
}

/// `println!` for results: see [`write`].
#[macro_export]
macro_rules! say {
    () => {
        $crate::output::write(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::write(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` for results: see [`write`].
#[macro_export]
macro_rules! say_raw {
    ($($arg:tt)*) => {
        $crate::output::write(format_args!($($arg)*))
    };
}

pub use crate::{say, say_raw};

/// A run's summary on standard output, then what it says is wrong with the
/// input ([`gsr_core::Report::warnings`]) as warnings on standard error.
pub fn run_summary(report: &gsr_core::Report) {
    say!("{}", report.summary_text());
    input_warnings(report);
}

/// [`gsr_core::Report::warnings`] on standard error, each as `warning: ...`.
pub fn input_warnings(report: &gsr_core::Report) {
    for warning in report.warnings() {
        eprintln!("warning: {warning}");
    }
}
