//! The fingerprint of a dataset as a job reads it ([`DatasetFingerprint`]):
//! what a results file records of every dataset, so that two results are
//! known to come from the same demos, or not.

use gsr_data::Format;
use gsr_env::DatasetFingerprint;

use crate::error::PipelineError;
use crate::job::DataSpec;

/// The fingerprint of the episodes `spec` selects (its filter key
/// applied): their frame counts in reading order, and the dataset's size.
/// Reads episode metadata only (the small arrays of an `.npz`), no frames.
pub fn fingerprint(spec: &DataSpec) -> Result<DatasetFingerprint, PipelineError> {
    let format = match spec.format {
        Some(f) => f,
        None => Format::detect(&spec.path)?,
    };
    let lengths: Vec<usize> = if format == Format::Npz {
        let npz = gsr_data::npz::read_npz_blocks(&spec.path)?;
        let mut previous = 0;
        npz.episode_ends
            .iter()
            .map(|&end| {
                let n = (end - previous).max(0) as usize;
                previous = end;
                n
            })
            .collect()
    } else {
        let (opened, episodes) =
            gsr_data::open::select(&spec.path, format, spec.filter_key.as_deref())?;
        let source = opened
            .source()
            .ok_or_else(|| PipelineError::Invalid("a dataset without episodes".into()))?;
        let infos = source.episodes();
        episodes.iter().map(|&e| infos[e].frames).collect()
    };
    let mut print = DatasetFingerprint::new(&spec.path, &lengths);
    print.filter_key = spec.filter_key.clone();
    Ok(print)
}
