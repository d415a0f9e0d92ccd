//! `gsr bench embed`: frames per second of the pretrained encoders' networks.

use std::time::Instant;

use anyhow::Result;
use gsr_cli::commands::{thread_pool, write_result};
use gsr_cli::output::say;
use rayon::prelude::*;

use crate::args::{BenchEmbedArgs, EmbedModelArg};

/// One timed setting of `gsr bench embed`.
#[derive(serde::Serialize)]
struct EmbedTiming {
    model: EmbedModelArg,
    size: usize,
    threads: usize,
    batch: usize,
    frames_per_s: f64,
}

/// Times the pretrained encoders' networks at full size with fresh weights
/// (the arithmetic does not depend on the values) on random inputs, one
/// batch per thread at a time as `gsr embed` runs them.
pub fn run(args: &BenchEmbedArgs) -> Result<()> {
    use burn::prelude::*;
    use gsr_learn::vision::pretrained::PretrainedNet;
    use gsr_learn::vision::resnet::ResNetLayout;
    use gsr_learn::vision::vit::VitLayout;
    use ndarray::Array4;
    anyhow::ensure!(
        args.batch > 0 && args.batches > 0,
        "--batch and --batches must be at least 1"
    );
    let device = gsr_learn::device::compute_device();
    let mut results = Vec::new();
    for &model in &args.models {
        for &size in &args.sizes {
            anyhow::ensure!(size >= 32, "--sizes: {size} px is too small for {model}");
            for &threads in &args.threads {
                let pool = thread_pool(Some(threads))?;
                let seconds = pool.install(|| -> Result<f64> {
                    let frames = Array4::from_shape_vec(
                        (args.batch, 3, size, size),
                        Tensor::<4>::random(
                            [args.batch, 3, size, size],
                            burn::tensor::Distribution::Normal(0.0, 1.0),
                            &device,
                        )
                        .into_data()
                        .try_to_vec::<f32>()
                        .map_err(|e| anyhow::anyhow!("random frames: {e:?}"))?,
                    )?;
                    // As `gsr embed` runs them (on the CPU, their own paths).
                    let net = match model {
                        EmbedModelArg::Resnet18 => PretrainedNet::resnet(
                            ResNetLayout {
                                depth: 18,
                                width: 64,
                            }
                            .init(&device)?,
                            &device,
                        ),
                        EmbedModelArg::VitS14 => PretrainedNet::vit(
                            VitLayout {
                                width: 384,
                                depth: 12,
                                heads: 6,
                                patch: 14,
                                grid: 37,
                                registers: 0,
                            }
                            .init(&device)?,
                            &device,
                        ),
                    }?;
                    let run = || {
                        std::hint::black_box(net.forward(frames.view(), &device).ok());
                    };
                    run();
                    // One batch per thread at a time, as `gsr embed` runs them.
                    let t = Instant::now();
                    (0..args.batches).into_par_iter().for_each(|_| run());
                    Ok(t.elapsed().as_secs_f64())
                })?;
                let frames_per_s = (args.batch * args.batches) as f64 / seconds;
                say!(
                    "{model} {size} px, {threads} thread(s), batch {}: {frames_per_s:.1} frames/s",
                    args.batch
                );
                results.push(EmbedTiming {
                    model,
                    size,
                    threads,
                    batch: args.batch,
                    frames_per_s,
                });
            }
        }
    }
    if let Some(path) = &args.report {
        write_result(path, &results, Vec::new())?;
    }
    Ok(())
}
