//! `gsr embed`: camera frames to the feature file `gsr weight` reads.

use anyhow::{Result, bail};
use gsr_learn::vision::contrastive::ContrastiveConfig;
use gsr_pipeline::Bars;
use gsr_pipeline::embed::{EmbedJob, EncoderSpec, embed};

use super::thread_pool;
use crate::args::EmbedArgs;
use crate::output::say;

/// The job the flags describe.
fn job(args: &EmbedArgs) -> Result<EmbedJob> {
    let mut encoder = EncoderSpec::parse(&args.encoder)?;
    if let EncoderSpec::Tcn { train, .. } = &mut encoder {
        train.steps = args.tcn_steps;
        train.seed = args.seed;
    }
    Ok(EmbedJob {
        filter_key: args.filter_key.clone(),
        image_keys: args.image_keys.clone(),
        obs_keys: args.obs_keys.clone(),
        obs_norm: args.feature_norm.into(),
        adapter: args.adapter.then(|| ContrastiveConfig {
            steps: args.adapter_steps,
            seed: args.seed,
            ..ContrastiveConfig::default()
        }),
        batch_size: args.batch_size,
        ..EmbedJob::new(&args.dataset, encoder)
    })
}

/// Embeds and writes the `.npz`.
pub fn run(args: &EmbedArgs) -> Result<()> {
    if args.out.extension().and_then(|e| e.to_str()) != Some("npz") {
        bail!("{}: the output must be an .npz file", args.out.display());
    }
    let job = job(args)?;
    let mut inputs = vec![args.dataset.as_path()];
    inputs.extend(job.encoder.weights_file());
    gsr_atomic::refuse_clashes(&inputs, &[args.out.as_path()])?;
    let parent = args
        .out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    if !parent.is_dir() {
        bail!("{}: no such directory for --out", parent.display());
    }
    let pool = thread_pool(args.threads)?;
    let cache = args.cache.cache();
    let embedded = pool.install(|| embed(&job, cache.as_ref(), &Bars::new()))?;
    embedded.write(&args.out)?;
    let (frames, dim) = embedded.features.dim();
    let seconds = embedded.provenance["seconds"]
        .as_object()
        .map(|m| {
            m.iter()
                .map(|(k, v)| format!("{k} {:.1}s", v.as_f64().unwrap_or(0.0)))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default();
    say!(
        "wrote {} ({frames} frames x {dim} features, {} episodes; encoder {}); {seconds}",
        args.out.display(),
        embedded.episode_ends.len(),
        embedded.provenance["encoder"]["kind"]
            .as_str()
            .unwrap_or("?"),
    );
    Ok(())
}
