//! `gsr gen`: demonstrations of a built-in task by scripted operators.

use anyhow::{Result, bail};
use gsr_pipeline::builtin::{generate_dataset, generate_lerobot};
use gsr_sim::TaskKind;
use gsr_sim::generate::Demo;

use super::thread_pool;
use crate::args::{GenArgs, GenFormatArg};

use crate::output::say;

/// Generates the demos and writes the file.
pub fn run(args: &GenArgs) -> Result<()> {
    let hdf5 = args.out.extension().and_then(|e| e.to_str()) == Some("hdf5");
    let images = args.render.spec();
    match args.format {
        GenFormatArg::Robomimic if !hdf5 => {
            bail!("{}: the output must be an .hdf5 file", args.out.display())
        }
        GenFormatArg::Lerobot if hdf5 => bail!(
            "{}: a LeRobot dataset is a directory; name one without .hdf5",
            args.out.display()
        ),
        GenFormatArg::Robomimic if args.video.is_some() => {
            bail!("--video is for --format lerobot (robomimic keeps frames as arrays)")
        }
        _ => {}
    }
    let kind: TaskKind = args.task.into();
    let pool = thread_pool(args.threads)?;
    let t = std::time::Instant::now();
    let demos = pool.install(|| match args.format {
        GenFormatArg::Robomimic => generate_dataset(
            kind,
            &args.operators,
            args.seed,
            args.keep_failed,
            images.as_ref(),
            &args.out,
        ),
        GenFormatArg::Lerobot => generate_lerobot(
            kind,
            &args.operators,
            args.seed,
            args.keep_failed,
            images.as_ref(),
            args.video.map(Into::into),
            &args.out,
        ),
    })?;
    let secs = t.elapsed().as_secs_f64();
    say!(
        "{:<8} {:>6} {:>10} {:>10}",
        "operator",
        "demos",
        "mean len",
        "failed"
    );
    for skill in gsr_sim::Skill::ALL {
        let mine: Vec<&Demo> = demos.iter().filter(|d| d.skill == skill).collect();
        if mine.is_empty() {
            continue;
        }
        let ok: Vec<&&Demo> = mine.iter().filter(|d| d.episode.success).collect();
        let mean = ok.iter().map(|d| d.episode.steps as f64).sum::<f64>() / ok.len().max(1) as f64;
        say!(
            "{:<8} {:>6} {:>10.1} {:>10}",
            skill.name(),
            ok.len(),
            mean,
            mine.len() - ok.len()
        );
    }
    let frames: usize = demos.iter().map(|d| d.episode.actions.len()).sum();
    say!(
        "wrote {} ({} demos, {frames} frames, task {}) in {secs:.2}s; {}: {}",
        args.out.display(),
        demos.len(),
        kind.name(),
        match args.format {
            GenFormatArg::Robomimic => "filter keys",
            GenFormatArg::Lerobot => "subsets (meta/gsr_subsets.json)",
        },
        gsr_env::subsets(&[])
            .iter()
            .map(|m| m.0.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
