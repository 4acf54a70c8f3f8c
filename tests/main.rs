//! The integration tests: one crate, a module per command or subject, all running the real
//! `dme` binary (or, for the library's end-to-end properties, the library it calls) on small
//! inputs in temporary folders. Helpers live in [`util`].

mod apps;
mod batch;
mod confidence;
mod edge;
mod estimate;
mod eval_apps;
mod golden;
mod hostile;
mod magnify;
mod mutation;
mod properties;
mod pyramid;
mod realistic;
mod realistic_cli;
mod rtf_model;
mod synth_eval;
mod tiling;
mod train;
mod util;
