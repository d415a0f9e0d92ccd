//! The provenance check of a results file, shared by the tests of the `gsr`
//! and `gsr-bench` binaries (gsr-bench's tests include this file).

/// Checks the provenance a results file carries: this build (version,
/// commit when built from git), a UTC date, the CPU, the threads, the
/// command (holding `subcommand`) and `datasets` dataset fingerprints.
#[allow(dead_code)] // each gsr-cli test file compiles this module; not all use it
pub fn assert_provenance(p: &serde_json::Value, subcommand: &str, datasets: usize) {
    assert_eq!(p["build"]["version"], env!("CARGO_PKG_VERSION"), "{p}");
    if let Some(commit) = p["build"]["commit"].as_str() {
        assert_eq!(commit.len(), 40, "{p}");
    }
    let date = p["date"].as_str().unwrap();
    assert!(date.len() == 20 && date.ends_with('Z'), "{p}");
    assert!(!p["cpu"].as_str().unwrap().is_empty(), "{p}");
    assert!(p["threads"].as_u64().unwrap() >= 1, "{p}");
    let command: Vec<&str> = p["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert!(command.contains(&subcommand), "{p}");
    let prints = p["datasets"].as_array().unwrap();
    assert_eq!(prints.len(), datasets, "{p}");
    for d in prints {
        assert_eq!(d["lengths_sha256"].as_str().unwrap().len(), 64, "{p}");
        assert!(
            d["frames"].as_u64().unwrap() > 0 && d["bytes"].as_u64().unwrap() > 0,
            "{p}"
        );
    }
}
