//! `gsr bench weights`: stage times and peak memory on synthetic demos, next
//! to one raw f32 GEMM of the vertex matrix with itself.

use std::time::Instant;

use anyhow::Result;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use gsr_core::{
    EdgeSearch, Episodes, Features, FrameBlocks, GsrError, GsrOutput, GsrParams, KnnMethod,
    NeighbourSearch, Progress, Vertices, compare_runs, compute_weights,
};
use gsr_data::npz::blocks::write_npz_streamed;
use gsr_data::npz::read_npz_blocks;
use gsr_env::synthetic::{DemoMix, SyntheticPlan};
use gsr_pipeline::Bars;

use gsr_cli::commands::{thread_pool, write_result};
use gsr_cli::output::say;

use crate::args::BenchWeightsArgs;

/// Rows of the output computed per GEMM call, so the `V x V` result is never held.
const GEMM_ROWS: usize = 4096;

/// Runs the weighting benchmark and prints a table.
pub fn run(args: &BenchWeightsArgs) -> Result<()> {
    let params = args.gsr.params();
    params.validate()?;
    if let Some(f) = args.update_added {
        anyhow::ensure!(
            f > 0.0 && f < 1.0,
            "--update-added {f}: give the share of episodes added, between 0 and 1"
        );
        anyhow::ensure!(
            params.knn != KnnMethod::Approx,
            "--update-added times the exact search; drop --knn approx"
        );
    }
    let pool = thread_pool(args.threads)?;
    let t = Instant::now();
    let mix = DemoMix {
        hesitation: args.hesitation,
        placements: args.placements,
        scenes: args.scenes,
    };
    let plan = SyntheticPlan::new(args.frames, args.dim, args.seed, &mix)?;
    let episodes = Episodes::new(&plan.episode_ends, args.frames, None)?;
    let about = format!(
        "synthetic demos: {} frames x {} dims, {} episodes (better/okay/worse), hesitation {}, placements {}, scenes {}",
        args.frames,
        args.dim,
        episodes.len(),
        args.hesitation,
        args.placements,
        args.scenes.max(1),
    );
    let out = if let Some(path) = &args.out_of_core {
        anyhow::ensure!(
            !path.exists(),
            "{}: already exists; choose a new file",
            path.display()
        );
        let rows = GEMM_ROWS * 16;
        let mut next = |start: usize| plan.features(start..(start + rows).min(args.frames));
        let success = vec![true; episodes.len()];
        pool.install(|| {
            write_npz_streamed(
                path,
                args.frames,
                args.dim,
                args.half,
                &mut next,
                &plan.episode_ends,
                &success,
            )
        })?;
        say!(
            "{about}, written block by block to {} ({}) in {:.2}s",
            path.display(),
            if args.half { "float16" } else { "float32" },
            t.elapsed().as_secs_f64()
        );
        drop(plan);
        let npz = read_npz_blocks(path)?;
        compare_with_exact(args, &pool, &npz.features, &episodes, &params)?
    } else {
        let demos = plan.into_demos();
        say!("{about}, generated in {:.2}s", t.elapsed().as_secs_f64());
        let features = Features::F32(demos.features.view());
        let out = compare_with_exact(args, &pool, features, &episodes, &params)?;
        if !args.no_gemm {
            let s = out.report.seconds;
            let gemm = pool.install(|| raw_gemm_seconds(&demos.features, &out.vertices, args.dim));
            say!(
                "\nraw f32 GEMM of the {} x {} vertex matrix with itself: {:.3}s\n\
                 GSR total / GEMM = {:.2}; neighbour search / GEMM = {:.2}",
                out.vertices.len(),
                args.dim,
                gemm,
                s.total / gemm,
                s.knn / gemm
            );
        }
        if let Some(share) = args.update_added {
            time_update(
                &pool,
                &demos.features,
                &demos.episode_ends,
                &params,
                share,
                &out,
            )?;
        }
        out
    };
    if let Some(path) = &args.report {
        write_result(path, &out.report, Vec::new())?;
    }
    Ok(())
}

/// The timed run of `args`'s settings and, with `--versus-exact` after an
/// approximate search, the exact run on the same features and how close the
/// two came.
fn compare_with_exact(
    args: &BenchWeightsArgs,
    pool: &rayon::ThreadPool,
    features: impl FrameBlocks + Copy + Send,
    episodes: &Episodes,
    params: &GsrParams,
) -> Result<GsrOutput> {
    let out = timed_run(pool, features, episodes, params)?;
    say!("\n{}", out.report.summary_text());
    let s = out.report.seconds;
    if args.versus_exact && out.report.knn != KnnMethod::Exact {
        // The comparison reads both edge lists.
        let exact_params = GsrParams {
            knn: KnnMethod::Exact,
            edges: EdgeSearch::Listed,
            ..params.clone()
        };
        say!("\nthe exact search on the same data:");
        let exact = timed_run(pool, features, episodes, &exact_params)?;
        let c = compare_runs(&exact, &out, params.neighbors, params.tol_neighbors)?;
        say!(
            "\n{} vs exact: recall@K {:.4}, recall@M {:.4}; edges: precision {:.4}, recall {:.4} ({} vs {}); \
             frame weights: max |dw| {:.3e}, mean |dw| {:.3e}, Spearman {:.5}; \
             time: neighbour search {:.2}x, total {:.2}x less",
            out.report.knn,
            c.recall_k,
            c.recall_m,
            c.edge_precision,
            c.edge_recall,
            out.report.augmented_edges,
            exact.report.augmented_edges,
            c.max_abs_dw,
            c.mean_abs_dw,
            c.spearman,
            exact.report.seconds.knn / s.knn,
            exact.report.seconds.total / s.total,
        );
    }
    Ok(out)
}

/// `--update-added`: saves the exact search of all but the last `share` of
/// the episodes, updates it with them, checks the weights against the fresh
/// run `fresh` and prints the update's stage table beside the fresh one's.
fn time_update(
    pool: &rayon::ThreadPool,
    features: &ndarray::Array2<f32>,
    ends: &[i64],
    params: &GsrParams,
    share: f64,
    fresh: &GsrOutput,
) -> Result<()> {
    let params = GsrParams {
        knn: KnnMethod::Exact,
        ..params.clone()
    };
    let added = ((ends.len() as f64 * share).round() as usize).clamp(1, ends.len() - 1);
    let kept = ends.len() - added;
    let cut = ends[kept - 1] as usize;
    let head = Episodes::new(&ends[..kept], cut, None)?;
    let all = Episodes::new(ends, features.nrows(), None)?;
    let t = Instant::now();
    let saved = pool.install(|| {
        let rows = Features::F32(features.slice(ndarray::s![..cut, ..]));
        NeighbourSearch::new(rows, &head, &params, &gsr_pipeline::Bars::new())?.saved()
    })?;
    say!(
        "\nsaved the exact search of the first {kept} episodes ({} vertices, {:.1} MiB of lists) \
         in {:.3}s; updating it with the last {added}:",
        saved.vertices(),
        (saved.keys.len() * 8) as f64 / (1u64 << 20) as f64,
        t.elapsed().as_secs_f64()
    );
    let update = timed(pool, |progress| {
        let rows = Features::F32(features.view());
        NeighbourSearch::update(rows, &all, &params, &saved, progress)?.weights(&params, progress)
    })?;
    anyhow::ensure!(
        update.frame_weights == fresh.frame_weights
            && update.distance_to_goal == fresh.distance_to_goal
            && update.edges == fresh.edges
            && update.report.augmented_edges == fresh.report.augmented_edges,
        "the updated weights differ from the fresh run's (a bug: please report it)"
    );
    let (u, f) = (update.report.seconds, fresh.report.seconds);
    say!(
        "update: the weights equal the fresh run's; neighbour search {:.3}s vs {:.3}s fresh ({:.2}x less), total {:.3}s vs {:.3}s ({:.2}x less)",
        u.knn,
        f.knn,
        f.knn / u.knn,
        u.total,
        f.total,
        f.total / u.total
    );
    Ok(())
}

/// One fresh weighting run with [`timed`].
fn timed_run(
    pool: &rayon::ThreadPool,
    features: impl FrameBlocks + Send,
    episodes: &Episodes,
    params: &GsrParams,
) -> Result<GsrOutput> {
    timed(pool, |progress| {
        compute_weights(features, episodes, params, progress)
    })
}

/// Runs `run` with a progress bar and prints its stage table (seconds and
/// peak memory after each stage).
fn timed(
    pool: &rayon::ThreadPool,
    run: impl FnOnce(&dyn Progress) -> Result<GsrOutput, GsrError> + Send,
) -> Result<GsrOutput> {
    let progress = Bars::new();
    let out = pool.install(|| run(&progress))?;
    let peaks = progress.stage_peaks();
    let mib = |p: Option<f64>| p.map_or("-".to_string(), |m| format!("{m:.1}"));
    say!(
        "\n{:<12} {:>10} {:>16}   ({} neighbour search)",
        "stage",
        "seconds",
        "peak RSS (MiB)",
        out.report.knn
    );
    let s = out.report.seconds;
    for ((stage, peak), (_, secs)) in peaks.iter().zip(s.stages()) {
        say!("{stage:<12} {secs:>10.3} {:>16}", mib(*peak));
    }
    say!(
        "{:<12} {:>10.3} {:>16}",
        "total",
        s.total,
        mib(progress.peak_mib())
    );
    Ok(out)
}

/// Seconds for `X X^T` with `X` the `V x D` vertex rows, in row blocks.
fn raw_gemm_seconds(features: &ndarray::Array2<f32>, vertices: &Vertices, dim: usize) -> f64 {
    let v = vertices.len();
    let mut x = Vec::with_capacity(v * dim);
    for &f in &vertices.frame {
        x.extend(features.row(f).iter().copied());
    }
    let all = MatRef::from_row_major_slice(&x, v, dim);
    let mut dst = Mat::<f32>::zeros(GEMM_ROWS.min(v), v);
    let par = Par::rayon(rayon::current_num_threads());
    let t = Instant::now();
    for start in (0..v).step_by(GEMM_ROWS) {
        let end = (start + GEMM_ROWS).min(v);
        let rows = all.subrows(start, end - start);
        matmul(
            dst.as_mut().subrows_mut(0, end - start),
            Accum::Replace,
            rows,
            all.transpose(),
            1.0f32,
            par,
        );
    }
    std::hint::black_box(&dst);
    t.elapsed().as_secs_f64()
}
