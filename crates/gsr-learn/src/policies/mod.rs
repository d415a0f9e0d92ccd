//! Policy networks. Each has a config (sizes, horizons; serialised into
//! checkpoints) and a burn module.

pub mod mlp;
