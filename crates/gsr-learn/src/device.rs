//! Where networks run. The default build has burn's `flex` CPU backend only;
//! building with `--features cuda` or `--features wgpu` adds a GPU backend,
//! which burn then prefers (CUDA, then WGPU, then the CPU). The environment
//! variable `BURN_DEVICE` (`cuda`, `wgpu`, `flex`) picks one explicitly.

use burn::prelude::*;

use crate::error::LearnError;

/// The backends compiled into this build, in burn's order of preference.
pub fn compiled_backends() -> Vec<&'static str> {
    let mut names = Vec::new();
    if cfg!(feature = "cuda") {
        names.push("cuda");
    }
    if cfg!(feature = "wgpu") {
        names.push("wgpu");
    }
    names.push("flex");
    names
}

/// Checks `BURN_DEVICE` against the compiled backends (burn itself would
/// panic on an unknown or missing one).
pub fn check_device_env() -> Result<(), LearnError> {
    match std::env::var("BURN_DEVICE") {
        Ok(name) if !compiled_backends().contains(&name.to_lowercase().as_str()) => {
            Err(LearnError::Data(format!(
                "BURN_DEVICE={name}: this build has {} (GPU backends need `cargo build --features cuda` or `--features wgpu`)",
                compiled_backends().join(", ")
            )))
        }
        _ => Ok(()),
    }
}

/// The device networks train and act on.
pub fn compute_device() -> Device {
    Device::default()
}

/// Whether `device` is burn's CPU backend, where some inference runs on
/// gsr's own CPU path instead (`vision::resnet::CpuResNet`).
pub fn is_cpu(device: &Device) -> bool {
    *device == Device::flex()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_backend_is_always_there() {
        assert_eq!(compiled_backends().last(), Some(&"flex"));
        assert!(is_cpu(&Device::flex()));
    }
}
