//! Flags of `gsr results`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// `gsr results ...`.
#[derive(Debug, Subcommand)]
pub enum ResultsCommand {
    /// Print the markdown table of a results.json: per method the runs n, SR and NP as
    /// mean ± sample std over the runs, the Wilson 95% interval of SR over all
    /// rollouts, and the paired difference from the baseline with its 95% t interval
    /// over the training seeds.
    Table(TableArgs),
    /// The many-dataset benchmark table: for each results file and training subset
    /// (a dataset), BC against one GSR method paired by training seed (SR and NP
    /// differences with 95% t intervals), the better-demos-only ceiling where the
    /// file has it, and the weights' waste AUC; then the win / tie / loss count
    /// (by interval) and the mean gains with their 95% intervals over the datasets.
    Benchmark(BenchmarkArgs),
    /// Join results files of one recording (other methods trained on the same
    /// demos, e.g. two studies of one dataset) into one, so their runs can be
    /// paired: refused unless task, policy, reference times and the fingerprints
    /// of the datasets of every shared subset agree, and no run repeats.
    Merge(MergeArgs),
    /// Check (or, with --write, regenerate) every table of markdown files that is
    /// marked as generated from a results file. A marked table is an HTML comment
    /// `<!-- gsr results table PATH [flags of gsr results table] -->` or `<!-- gsr
    /// results benchmark PATH... [flags] -->` (paths relative to the markdown file),
    /// the table, and `<!-- end of generated table -->`.
    Docs(DocsArgs),
}

/// Flags of `gsr results table` (also read from a docs marker).
#[derive(Debug, Clone, Parser)]
#[command(no_binary_name = true)]
pub struct TableArgs {
    /// A results.json (the schema of gsr demo, gsr study and the simulator suites).
    pub results: PathBuf,
    /// The training subset (filter key) to tabulate [default: the only one; required
    /// when the file has several].
    #[arg(long)]
    pub subset: Option<String>,
    /// The methods to show, in this order, comma-separated [default: every method, in
    /// the file's order].
    #[arg(long, value_delimiter = ',', value_name = "METHOD,METHOD")]
    pub methods: Option<Vec<String>>,
    /// The method the differences are taken from [default: BC if present, else the
    /// first method].
    #[arg(long)]
    pub baseline: Option<String>,
}

/// Flags of `gsr results docs`.
#[derive(Debug, Args)]
pub struct DocsArgs {
    /// Markdown files to check.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Rewrite the marked tables from their results files instead of checking them.
    #[arg(long)]
    pub write: bool,
}

/// Flags of `gsr results benchmark` (also read from a docs marker).
#[derive(Debug, Clone, Parser)]
#[command(no_binary_name = true)]
pub struct BenchmarkArgs {
    /// Results files (gsr study's results.json), one recording each.
    #[arg(required = true)]
    pub results: Vec<PathBuf>,
    /// The GSR method to compare (a method name of the files, e.g. `GSR a=1 b1=2
    /// b2=1`). Give it more than once for a setting whose runs carry another name
    /// on some datasets: each dataset takes the first of them it has, and its row
    /// says which (e.g. `... failed=exclude`, then the same setting without it,
    /// for datasets without failed episodes, where the two are one run).
    #[arg(long, required = true)]
    pub method: Vec<String>,
    /// The baseline [default: BC].
    #[arg(long, default_value = "BC")]
    pub baseline: String,
    /// Only these training subsets [default: every subset but the better-only
    /// ceilings `worse0_better*`].
    #[arg(long, value_delimiter = ',', value_name = "SUBSET,SUBSET")]
    pub subsets: Option<Vec<String>>,
}

/// Flags of `gsr results merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Results files of one recording, each with its provenance.
    #[arg(required = true, num_args = 2..)]
    pub results: Vec<PathBuf>,
    /// The merged file.
    #[arg(long)]
    pub out: PathBuf,
}
