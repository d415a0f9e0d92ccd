//! Panics of the format libraries on damaged files, turned into errors.
//!
//! The parquet and zarr decoders assert things about the bytes they read
//! (a dictionary page exists, a chunk fits its byte range) and panic when a
//! damaged file breaks them. Reads through them run in [`contained`]: such a
//! panic becomes an error naming the file, and its message is not printed
//! by the default panic hook (the command line keeps one line per error).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, Once};

/// Contained sections running now, on any thread (the decoders panic on
/// their rayon workers as well as on the caller's thread).
static ACTIVE: AtomicUsize = AtomicUsize::new(0);
/// The message of the last panic inside a contained section.
static MESSAGE: Mutex<Option<String>> = Mutex::new(None);
static HOOK: Once = Once::new();

/// Installs, once, a panic hook that records panics while a section is
/// contained and passes all others to the hook that was there before.
fn install_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if ACTIVE.load(Ordering::SeqCst) == 0 {
                return previous(info);
            }
            let text = info
                .payload()
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| info.payload().downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".into());
            if let Ok(mut slot) = MESSAGE.lock() {
                *slot = Some(text);
            }
        }));
    });
}

/// Runs `work`; a panic inside it becomes `Err(its message)`.
pub(crate) fn contained<T>(work: impl FnOnce() -> T) -> Result<T, String> {
    install_hook();
    ACTIVE.fetch_add(1, Ordering::SeqCst);
    let outcome = catch_unwind(AssertUnwindSafe(work));
    ACTIVE.fetch_sub(1, Ordering::SeqCst);
    outcome.map_err(|_| {
        MESSAGE
            .lock()
            .ok()
            .and_then(|mut m| m.take())
            .unwrap_or_else(|| "a panic".into())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_its_message() {
        assert_eq!(contained(|| 3), Ok(3));
        let err = contained(|| -> u8 { panic!("dictionary page missing") }).unwrap_err();
        assert_eq!(err, "dictionary page missing");
    }
}
