//! The docs keep their promises: every table they mark as generated is what
//! its committed results file gives (and a changed number is caught), and
//! every relative link and image resolves.

mod common;
use common::gsr;

use std::path::{Path, PathBuf};

use gsr_env::{Results, RunResult};

/// The repository's root.
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// README.md and every markdown file under docs/.
fn markdown_files() -> Vec<PathBuf> {
    let mut files = vec![root().join("README.md"), root().join("CHANGELOG.md")];
    let mut pending = vec![root().join("docs")];
    while let Some(dir) = pending.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                pending.push(path);
            } else if path.extension().is_some_and(|e| e == "md") {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

#[test]
fn generated_tables_match_their_results_files() {
    let files: Vec<String> = markdown_files()
        .iter()
        .map(|f| f.to_str().unwrap().to_string())
        .collect();
    let mut args = vec!["results", "docs"];
    args.extend(files.iter().map(String::as_str));
    let res = gsr(&args);
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
}

fn run(method: &str, seed: u64, sr: f64) -> RunResult {
    RunResult {
        subset: None,
        method: method.into(),
        seed,
        success_rate: sr,
        time_to_success: Some(300.0),
        normalised_proficiency: Some(sr / 2.0),
        rollouts: 50,
        train_seconds: None,
        final_loss: None,
        checkpoint: None,
    }
}

#[test]
fn a_changed_number_in_a_generated_table_is_caught() {
    let dir = tempfile::tempdir().unwrap();
    let mut results = Results::new("maze", "mlp", None);
    results.runs = vec![
        run("BC", 0, 0.5),
        run("GSR", 0, 0.7),
        run("BC", 1, 0.4),
        run("GSR", 1, 0.8),
    ];
    std::fs::create_dir(dir.path().join("results")).unwrap();
    std::fs::write(dir.path().join("results/r.json"), results.to_json()).unwrap();
    let doc = dir.path().join("doc.md");
    std::fs::write(
        &doc,
        "# A page\n\n<!-- gsr results table results/r.json --methods GSR,BC -->\n<!-- end of generated table -->\n\nMore text.\n",
    )
    .unwrap();
    let d = doc.to_str().unwrap();
    let stale = gsr(&["results", "docs", d]);
    assert_eq!(stale.status.code(), Some(1), "an empty table is stale");
    common::ok(&["results", "docs", "--write", d]);
    let text = std::fs::read_to_string(&doc).unwrap();
    assert!(text.contains("| GSR | 2 | 0.75 ± 0.07 |"), "{text}");
    assert!(
        text.contains("+0.30 [-0.97, +1.57]") && text.ends_with("More text.\n"),
        "{text}"
    );
    common::ok(&["results", "docs", d]);
    // One digit changed: the check fails and names the table's line.
    std::fs::write(&doc, text.replace("0.75 ± 0.07", "0.76 ± 0.07")).unwrap();
    let res = gsr(&["results", "docs", d]);
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(1), "{err}");
    assert!(err.contains("doc.md:3"), "{err}");
}

/// The relative targets of markdown links and images, and of `src=` and
/// `href=` attributes, in `text`.
fn relative_targets(text: &str) -> Vec<String> {
    let link = regex::Regex::new(r#"\]\(([^)\s]+)\)|(?:src|href)="([^"]+)""#).unwrap();
    link.captures_iter(text)
        .filter_map(|c| c.get(1).or(c.get(2)).map(|m| m.as_str().to_string()))
        .filter(|t| !t.contains("://") && !t.starts_with('#') && !t.starts_with("mailto:"))
        .map(|t| t.split('#').next().unwrap_or_default().to_string())
        .filter(|t| !t.is_empty())
        .collect()
}

#[test]
fn relative_links_and_images_resolve() {
    let mut broken = Vec::new();
    for file in markdown_files() {
        let text = std::fs::read_to_string(&file).unwrap();
        // Code blocks show commands, not links.
        let prose: String = text.split("```").step_by(2).collect::<Vec<_>>().join("\n");
        for target in relative_targets(&prose) {
            if !file.parent().unwrap().join(&target).exists() {
                broken.push(format!("{}: {target}", file.display()));
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn results_of_one_recording_merge_and_others_are_refused() {
    use gsr_env::{DatasetFingerprint, Provenance};
    let dir = tempfile::tempdir().unwrap();
    let file = |name: &str, method: &str, lengths: &[usize]| {
        let mut r = Results::new("maze", "mlp", None);
        r.runs = vec![run(method, 0, 0.5), run(method, 1, 0.6)];
        let mut print = DatasetFingerprint::new(Path::new("demos.hdf5"), lengths);
        print.filter_key = None;
        r.provenance = Some(Provenance::now(vec!["test".into()], vec![print], 1));
        let path = dir.path().join(name);
        std::fs::write(&path, r.to_json()).unwrap();
        path.to_str().unwrap().to_string()
    };
    let (a, b, c) = (
        file("a.json", "BC", &[10, 20]),
        file("b.json", "GSR", &[10, 20]),
        file("c.json", "GSR", &[10, 21]),
    );
    let out = dir.path().join("ab.json");
    common::ok(&["results", "merge", &a, &b, "--out", out.to_str().unwrap()]);
    let merged = Results::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(merged.runs.len(), 4);
    assert!(merged.paired(None, "GSR", "BC").is_some());
    // Another recording (other demo lengths) or a run twice: refused.
    let res = gsr(&[
        "results",
        "merge",
        &a,
        &c,
        "--out",
        dir.path().join("x.json").to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&res.stderr).contains("other demos"),
        "{res:?}"
    );
    let res = gsr(&[
        "results",
        "merge",
        &a,
        &a,
        "--out",
        dir.path().join("y.json").to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&res.stderr).contains("in another file too"),
        "{res:?}"
    );
}

#[test]
fn eval_reports_carry_their_provenance() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("maze.hdf5");
    common::ok(&[
        "gen",
        "--task",
        "maze",
        "--operators",
        "better=2,worse=2",
        "--out",
        data.to_str().unwrap(),
    ]);
    let eval = dir.path().join("eval.json");
    common::ok(&[
        "eval",
        data.to_str().unwrap(),
        "--task",
        "maze",
        "--operator",
        "worse",
        "--rollouts",
        "2",
        "--report",
        eval.to_str().unwrap(),
    ]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&eval).unwrap()).unwrap();
    common::assert_provenance(&json["provenance"], "eval", 1);
}
