//! # gsr-cli: the `gsr` command line
//!
//! The flags of every subcommand ([`args`]), what each runs ([`commands`]),
//! result output that behaves in a pipe ([`output`]) and the frame of a gsr
//! binary ([`app`]). The `gsr` binary is this library's thin `main`; the
//! developer benchmarks (crates/gsr-bench, `gsr bench`) build on it with
//! their own binary, so the product carries none of their code.

pub mod app;
pub mod args;
pub mod commands;
pub mod output;
